"""What every link backend shares: owned tasks, the HEARTBEAT watchdog, who was heard, and
how decoded reports and command outcomes enter the snapshot.

A backend (:mod:`.mavlink_link`, :mod:`.mavsdk_link`) only turns its transport's messages
into calls of these methods, so both read the autopilot the same way: the same rule for
which HEARTBEAT is the autopilot's, the same link-loss watchdog, the same pre-arm texts,
the same gimbal frames and the same command checks.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Coroutine, Sequence
from typing import Any

from cinepilot.adapters.autopilot import profile_for_heartbeat
from cinepilot.adapters.checks import require_finite
from cinepilot.adapters.errors import CommandParamsError
from cinepilot.adapters.gimbal_frames import GimbalReportFrame, gimbal_attitude_from_status
from cinepilot.adapters.link import Clock, VehicleLink
from cinepilot.adapters.mavlink_records import RECORDS, Fields
from cinepilot.adapters.readiness import is_prearm_text
from cinepilot.adapters.settings import LinkSettings
from cinepilot.adapters.telemetry import MAV_RESULT_ACCEPTED, CommandResult, HeardComponent

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_TYPE_GCS = 6
#: The snapshot's list of heard components is refreshed at most this often per sender (s):
#: it is for diagnosis, and a refresh wakes every telemetry waiter.
HEARD_REFRESH_S = 1.0


class LinkBackend(VehicleLink):
    """The state and the bookkeeping common to the backends (see the module docstring).

    All methods run on the loop that started the link; ``_loop`` is set by ``start()``.
    """

    #: Names the backend's tasks (``<prefix>-<name>``), for debugging.
    task_prefix = "link"

    def __init__(self, settings: LinkSettings, clock: Clock = time.monotonic) -> None:
        super().__init__(settings, clock)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._closed = False
        self._tasks: set[asyncio.Task[None]] = set()
        self._watchdog: asyncio.TimerHandle | None = None
        self._alive = False
        self._heard: dict[tuple[int, int], HeardComponent] = {}

    # tasks ------------------------------------------------------------------------------
    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> asyncio.Task[None]:
        """Run ``coro`` as a task the link owns: cancelled by :meth:`_stop_tasks`."""
        assert self._loop is not None
        task: asyncio.Task[None] = self._loop.create_task(coro, name=f"{self.task_prefix}-{name}")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _stop_tasks(self) -> None:
        """Mark the link closed, stop the watchdog and cancel every owned task."""
        self._closed = True
        if self._watchdog is not None:
            self._watchdog.cancel()
        tasks = list(self._tasks)
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    # heartbeats -------------------------------------------------------------------------
    def _note_heard(
        self, system: int, component: int, mav_type: int, autopilot: int, now: float
    ) -> bool:
        """Remember every sender of HEARTBEATs (it names a misconfigured vehicle); True when
        the snapshot's list changed."""
        key = (system, component)
        known = self._heard.get(key)
        self._heard[key] = HeardComponent(system, component, mav_type, autopilot, now)
        if known is None or now - known.last_s >= HEARD_REFRESH_S:
            self._set(heard=tuple(self._heard.values()))
            return True
        return False

    def _heartbeat_from(self, component: int, f: Fields, now: float) -> bool:
        """A HEARTBEAT of the target system: the autopilot's (from the target component,
        not a GCS) updates the mode, the arming state and the watchdog. True when the link
        has just come alive (first contact, or back after a loss)."""
        if component not in self._t.components:
            self._set(components=self._t.components | {component})
        if component != self.settings.target_component or int(f.get("type", 0)) == MAV_TYPE_GCS:
            return False
        profile = profile_for_heartbeat(int(f["autopilot"])) or self.settings.profile
        custom = int(f["custom_mode"])
        self._set(
            heartbeat_s=now,
            autopilot=profile.flavour,
            custom_mode=custom,
            flight_mode=profile.decode_mode(custom),
            armed=bool(int(f["base_mode"]) & MAV_MODE_FLAG_SAFETY_ARMED),
        )
        assert self._loop is not None
        if self._watchdog is not None:
            self._watchdog.cancel()
        self._watchdog = self._loop.call_later(
            self.settings.heartbeat_timeout_s, self._on_heartbeat_timeout
        )
        came_alive = not self._alive
        self._alive = True
        return came_alive

    def _on_heartbeat_timeout(self) -> None:
        self._watchdog = None
        if self._alive:
            self._alive = False
            self._bump("link_losses")
            self._notify()  # waiters see link_alive turn false without polling

    # reports ----------------------------------------------------------------------------
    def _apply_record(self, kind: str, f: Fields, now: float, component: int) -> bool:
        """Decode a message with :data:`mavlink_records.RECORDS` into the snapshot; False
        when no decoder knows it."""
        entry = RECORDS.get(kind)
        if entry is None:
            return False
        name, decode = entry
        value = decode(f, now, component)
        if value is not None:
            self._set(**{name: value})
        return True

    def _status_text(self, text: str) -> None:
        self._set(last_status_text=text)
        if is_prearm_text(text):
            self._set(prearm_text=text)

    def _gimbal_status(
        self,
        now: float,
        device: int,
        q_wxyz: Sequence[float],
        flags: int,
        frame: GimbalReportFrame,
    ) -> None:
        """GIMBAL_DEVICE_ATTITUDE_STATUS read in ``frame`` with the newest vehicle attitude."""
        att = self._t.attitude
        attitude = gimbal_attitude_from_status(
            now,
            device,
            q_wxyz,
            flags,
            att.yaw_rad if att is not None else None,
            frame,
            (att.roll_rad, att.pitch_rad, att.yaw_rad) if att is not None else None,
        )
        if attitude is not None:
            self._set(gimbal=attitude)

    # commands ---------------------------------------------------------------------------
    def _command_params(self, name: str, params: Sequence[float]) -> list[float]:
        """COMMAND_LONG's seven params, zero-padded; refused if more or not finite."""
        p = [float(v) for v in params]
        if len(p) > 7:
            raise CommandParamsError(f"{name}: {len(p)} params given, COMMAND_LONG carries 7")
        p += [0.0] * (7 - len(p))
        self._checked(lambda: require_finite(name, params=p))
        return p

    def _result(
        self,
        command_id: int,
        name: str,
        code: int,
        component: int,
        params: Sequence[float],
        progress: int = 0,
        detail: str = "",
    ) -> CommandResult:
        """A command's final outcome, also kept as the snapshot's ``last_ack``."""
        result = CommandResult(
            command=command_id,
            command_name=name,
            result_code=code,
            accepted=code == MAV_RESULT_ACCEPTED,
            target_component=component,
            params=tuple(params),
            progress=progress,
            detail=detail,
        )
        self._set(last_ack=result)
        return result
