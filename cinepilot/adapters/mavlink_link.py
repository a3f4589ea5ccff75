"""The pymavlink backend of :class:`VehicleLink` (the default), for ArduPilot and PX4.

The connection's file descriptor is read with ``loop.add_reader`` and drained until
empty on every wake-up, so the loop never blocks and a command's ack is seen within a
fraction of a millisecond (polling ``recv_match`` would add the poll period). All writes
happen on the loop thread: pymavlink's sequence counter is not locked.

Acks are matched to commands with one future per (command id, target component); a
command waits on a per-key lock first, because COMMAND_ACK carries only the command id
and two concurrent identical commands could not be told apart.
"""

from __future__ import annotations

import asyncio
import functools
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.adapters.autopilot.profile import REPORT_FRAME_SETTINGS
from cinepilot.adapters.backend import LinkBackend
from cinepilot.adapters.checks import (
    check_gimbal_command,
    check_lens,
    check_setpoint,
    require_finite,
)
from cinepilot.adapters.errors import CommandTimeoutError, LinkClosedError
from cinepilot.adapters.gimbal_frames import (
    GimbalReportFrame,
    gimbal_angle_target,
    quaternion_from_euler,
)
from cinepilot.adapters.link import Clock
from cinepilot.adapters.mavlink_records import text
from cinepilot.adapters.settings import LinkSettings, load_signing_key
from cinepilot.adapters.telemetry import (
    MAV_RESULT_IN_PROGRESS,
    CameraResult,
    CommandResult,
)
from cinepilot.control.commands import GimbalCommand, VehicleSetpoint

# One wake-up reads at most this many messages, so a flood cannot starve the loop.
_MAX_MESSAGES_PER_WAKEUP = 1000

_SETPOINT_MASK = mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
_GIMBAL_EARTH_YAW = mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK | mav.GIMBAL_MANAGER_FLAGS_YAW_IN_EARTH_FRAME
# Unsigned messages accepted even with signing required: radios cannot sign their status.
_UNSIGNED_ALWAYS_OK = frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS})


def command_name(command_id: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command_id)
    return entry.name if entry is not None else f"MAV_CMD_{command_id}"


class MavlinkLink(LinkBackend):
    """:class:`VehicleLink` over pymavlink (serial, UDP or TCP connection strings)."""

    task_prefix = "mavlink-link"

    def __init__(self, settings: LinkSettings, clock: Clock = time.monotonic) -> None:
        super().__init__(settings, clock)
        # Read the key now: a bad key file must fail before anything is sent.
        self._signing_key = (
            load_signing_key(settings.signing_key_file)
            if settings.signing_key_file is not None
            else None
        )
        self._conn: Any = None
        self._fd: int | None = None
        self._stream_task: asyncio.Task[None] | None = None
        self._pending: dict[tuple[int, int], asyncio.Future[Any]] = {}
        self._in_progress: set[tuple[int, int]] = set()
        self._locks: dict[tuple[int, int], asyncio.Lock] = {}
        self._start_s = clock()
        self._stream_results: dict[tuple[int, int], CommandResult | None] = {}
        self._param_waiters: dict[str, asyncio.Future[float]] = {}
        # How the gimbal's attitude reports are to be read; None until resolved.
        self._gimbal_frame: GimbalReportFrame | None = REPORT_FRAME_SETTINGS.get(
            settings.gimbal_report_frame
        )
        self._gimbal_frame_task: asyncio.Task[None] | None = None

    # ----------------------------------------------------------------- lifecycle
    async def start(self) -> None:
        if self._conn is not None or self._closed:
            raise LinkClosedError("link already started or closed; make a new one")
        s = self.settings
        self._loop = asyncio.get_running_loop()
        # Opening blocks (a TCP connect, retried with pauses while the autopilot is not
        # listening yet): off the event loop.
        conn = await self._loop.run_in_executor(
            None,
            functools.partial(
                mavutil.mavlink_connection,
                s.connection,
                source_system=s.own_system,
                source_component=s.source_component,
            ),
        )
        if self._closed:  # closed while it was connecting
            conn.close()
            raise LinkClosedError("link closed while it was opening")
        # Our own MAVLink 2 encoder, whatever dialect and version mavutil picked from the
        # environment: v1 framing cannot carry message ids > 255 (gimbal, camera). With
        # first_byte cleared mavutil never swaps the encoder behind our back.
        conn.mav = mav.MAVLink(conn, srcSystem=s.own_system, srcComponent=s.source_component)
        conn.mav.robust_parsing = True
        conn.WIRE_PROTOCOL_VERSION = "2.0"
        conn.first_byte = False
        if self._signing_key is not None:
            allow: Callable[[Any, int], bool] = (
                (lambda _mav, _msgid: True)
                if s.signing_allow_unsigned
                else (lambda _mav, msgid: msgid in _UNSIGNED_ALWAYS_OK)
            )
            conn.setup_signing(self._signing_key, sign_outgoing=True, allow_unsigned_callback=allow)
        fd = getattr(conn, "fd", None)
        if fd is None:
            conn.close()
            raise LinkClosedError(f"connection {s.connection!r} has no file descriptor to watch")
        self._conn = conn
        self._fd = int(fd)
        self._loop.add_reader(self._fd, self._on_readable)
        self._spawn(self._heartbeat_loop(), "heartbeat")

    async def close(self) -> None:
        if self._closed:
            return
        if self._loop is not None and self._fd is not None:
            self._loop.remove_reader(self._fd)
        await self._stop_tasks()
        for future in self._pending.values():
            if not future.done():
                future.set_exception(LinkClosedError("link closed while waiting for an ack"))
        if self._conn is not None:
            self._conn.close()
        self._notify()

    def _require_conn(self) -> Any:
        if self._conn is None or self._closed:
            raise LinkClosedError("vehicle link is not open")
        return self._conn

    # ----------------------------------------------------------------- telemetry

    @property
    def stream_results(self) -> dict[tuple[int, int], CommandResult | None]:
        """Ack of each stream request by (command id, message id); None: no ack."""
        return dict(self._stream_results)

    def _on_readable(self) -> None:
        conn = self._conn
        if conn is None:
            return
        changed = False
        for _ in range(_MAX_MESSAGES_PER_WAKEUP):
            before = conn.mav.buf_len()
            try:
                msg = conn.recv_msg()
            except OSError:
                break  # a transient socket error: the next readable event retries
            except mav.MAVError:
                continue  # a corrupt packet; robust parsing normally absorbs these
            if msg is None:
                if conn.mav.buf_len() == before:
                    break
                continue
            if self._handle(msg):
                changed = True
        if changed:
            self._notify()

    def _handle(self, msg: Any) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return False
        system, component, now = msg.get_srcSystem(), msg.get_srcComponent(), self._clock()
        noted = kind == "HEARTBEAT" and self._note_heard(
            system, component, int(msg.type), int(msg.autopilot), now
        )
        if system != self.settings.target_system:
            return noted  # another vehicle: only what was heard of it changed
        self._bump("messages_received")
        handler = self._handlers.get(kind)
        if handler is None:
            return self._apply_record(kind, msg.to_dict(), now, component)
        handler(self, msg, now)
        return True

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if self._heartbeat_from(msg.get_srcComponent(), msg.to_dict(), now):
            # First contact or the link is back: the autopilot may have rebooted and
            # forgotten our stream rates, so ask again.
            if self._stream_task is not None:
                self._stream_task.cancel()
            self._stream_task = self._spawn(self._request_streams(), "streams")

    def _on_gimbal_device(self, msg: Any, now: float) -> None:
        comp = msg.get_srcComponent()
        device = int(msg.gimbal_device_id) or comp  # 0: the sender is the device itself
        info = self._t.gimbal_manager
        if info is not None and info.gimbal_device_id not in (0, device, comp):
            return  # another gimbal than the one the manager reports
        frame = self._gimbal_frame
        if frame is None:
            if comp != self.settings.target_component:
                frame = self.profile.gimbal_report_frame("auto", from_autopilot=False).frame
                self._gimbal_frame = frame
            else:
                # The autopilot drives this mount itself: its parameters say how it reports.
                if self._gimbal_frame_task is None:
                    self._gimbal_frame_task = self._spawn(
                        self._resolve_gimbal_frame(device), "gimbal-frame"
                    )
                return
        self._gimbal_status(now, device, msg.q, int(msg.flags), frame)

    async def _resolve_gimbal_frame(self, device: int) -> None:
        """Read the mount's parameters to learn whether it reports body-frame angles."""
        profile = self.profile
        mount: dict[str, float] | None
        try:
            mount = {
                name: await self.read_parameter(name) for name in profile.mount_parameters(device)
            }
        except (CommandTimeoutError, LinkClosedError):
            mount = None
        decided = profile.gimbal_report_frame("auto", from_autopilot=True, mount=mount)
        self._gimbal_frame = decided.frame
        self._set(gimbal_frame_note=decided.note)
        self._notify()

    async def read_parameter(self, name: str, timeout_s: float | None = None) -> float:
        """One parameter's value (PARAM_REQUEST_READ); integers decoded per autopilot."""
        conn = self._require_conn()
        assert self._loop is not None
        timeout = self.settings.command_timeout_s if timeout_s is None else timeout_s
        for _attempt in range(self.settings.command_retries + 1):
            future = self._param_waiters.get(name)
            if future is None or future.done():
                future = self._loop.create_future()
                self._param_waiters[name] = future
            conn.mav.param_request_read_send(
                self.settings.target_system,
                self.settings.target_component,
                name.encode("ascii"),
                -1,
            )
            try:
                return await asyncio.wait_for(asyncio.shield(future), timeout)
            except asyncio.TimeoutError:
                continue
        self._param_waiters.pop(name, None)
        raise CommandTimeoutError(f"parameter {name}: no PARAM_VALUE after retries")

    def _on_param_value(self, msg: Any, now: float) -> None:
        name = text(msg.param_id)
        future = self._param_waiters.pop(name, None)
        if future is None or future.done():
            return
        future.set_result(
            self.profile.decode_parameter(float(msg.param_value), int(msg.param_type))
        )

    def _on_status_text(self, msg: Any, now: float) -> None:
        self._status_text(text(msg.text))

    def _on_ack(self, msg: Any, now: float) -> None:
        s = self.settings
        if int(msg.target_system) not in (0, s.own_system) or int(msg.target_component) not in (
            0,
            s.source_component,
        ):
            return  # an ack for another client on the same link
        self._bump("acks_received")
        cmd, comp = int(msg.command), msg.get_srcComponent()
        key = (cmd, comp) if (cmd, comp) in self._pending else (cmd, 0)
        future = self._pending.get(key)
        if int(msg.result) == MAV_RESULT_IN_PROGRESS:
            self._in_progress.add(key)  # alive and working: keep waiting, do not resend
            return
        if future is not None and not future.done():
            future.set_result(msg)

    _handlers: ClassVar[dict[str, Callable[[MavlinkLink, Any, float], None]]] = {
        "HEARTBEAT": _on_heartbeat,
        "GIMBAL_DEVICE_ATTITUDE_STATUS": _on_gimbal_device,
        "STATUSTEXT": _on_status_text,
        "COMMAND_ACK": _on_ack,
        "PARAM_VALUE": _on_param_value,
    }
    """Messages with more to do than a record (:data:`mavlink_records.RECORDS` has those)."""

    # ----------------------------------------------------------------- streams
    async def _request_streams(self) -> None:
        s = self.settings
        fast_us = 1e6 / s.fast_stream_rate_hz
        slow_us = 1e6 / s.slow_stream_rate_hz
        ap, cam, gim = s.target_component, s.camera_component, s.gimbal_component
        # (command, message id, interval, components to try in order). ArduPilot sends
        # the gimbal status from the autopilot, a MAVLink gimbal from its own component.
        interval = mav.MAV_CMD_SET_MESSAGE_INTERVAL
        once = mav.MAV_CMD_REQUEST_MESSAGE
        requests: list[tuple[int, int, float, tuple[int, ...]]] = [
            (interval, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, fast_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_ATTITUDE, fast_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS, fast_us, (ap, gim)),
            (interval, mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, slow_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, slow_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_SYS_STATUS, slow_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, slow_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS, slow_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_HOME_POSITION, slow_us, (ap,)),
            (interval, mav.MAVLINK_MSG_ID_CAMERA_SETTINGS, slow_us, (cam,)),
            (once, mav.MAVLINK_MSG_ID_HOME_POSITION, 0.0, (ap,)),
            (once, mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0.0, (ap,)),
            (once, mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, 0.0, (ap,)),
            (once, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, 0.0, (cam,)),
        ]

        async def one(cmd: int, msgid: int, value: float, comps: tuple[int, ...]) -> None:
            result: CommandResult | None = None
            for comp in comps:
                self._bump("stream_requests")
                try:
                    result = await self._command(cmd, (msgid, value), comp, retries=1)
                except CommandTimeoutError:
                    continue  # absent component (no camera): not an error for the link
                if result.accepted:
                    break
            self._stream_results[(cmd, msgid)] = result

        # Different commands may run concurrently; identical keys serialise on their lock.
        await asyncio.gather(*(one(*r) for r in requests))

    # ---------------------------------------------------------------- commands
    async def _command_to(
        self, command_id: int, params: Sequence[float], component: int
    ) -> CommandResult:
        return await self._command(command_id, params, component, self.settings.command_retries)

    async def _command(
        self,
        command_id: int,
        params: Sequence[float],
        component: int,
        retries: int,
        global_frame: int | None = None,
    ) -> CommandResult:
        """Send and wait for the final ack. With ``global_frame`` the command goes as
        COMMAND_INT, params 5/6 being latitude/longitude in degrees (float32 params of
        COMMAND_LONG would round them to ~0.5 m)."""
        conn = self._require_conn()
        assert self._loop is not None
        name = command_name(command_id)
        p = self._command_params(name, params)
        key = (command_id, component)
        lock = self._locks.setdefault(key, asyncio.Lock())
        timeout_s = self.settings.command_timeout_s
        async with lock:
            future: asyncio.Future[Any] = self._loop.create_future()
            self._pending[key] = future
            self._in_progress.discard(key)
            try:
                attempt = 0
                while attempt <= retries:
                    if key not in self._in_progress:
                        self._send_command(conn, command_id, component, attempt, p, global_frame)
                        self._bump("commands_sent")
                        attempt += 1
                    self._in_progress.discard(key)
                    try:
                        ack = await asyncio.wait_for(asyncio.shield(future), timeout_s)
                    except asyncio.TimeoutError:
                        continue
                    return self._result(
                        command_id, name, int(ack.result), component, p, int(ack.progress)
                    )
            finally:
                self._pending.pop(key, None)
                self._in_progress.discard(key)
                if not future.done():
                    future.cancel()
        self._bump("command_timeouts")
        raise CommandTimeoutError(
            f"{name}{tuple(p)} to {self.settings.target_system}/{component}: no COMMAND_ACK "
            f"after {retries + 1} attempts of {timeout_s} s"
        )

    def _send_command(
        self,
        conn: Any,
        command_id: int,
        component: int,
        attempt: int,
        p: list[float],
        global_frame: int | None,
    ) -> None:
        target = self.settings.target_system
        if global_frame is None:
            conn.mav.command_long_send(target, component, command_id, min(attempt, 255), *p)
            return
        conn.mav.command_int_send(
            target,
            component,
            global_frame,
            command_id,
            0,
            0,
            *p[:4],
            round(p[4] * 1e7),
            round(p[5] * 1e7),
            p[6],
        )

    # ------------------------------------------------------------ domain verbs
    def _time_boot_ms(self) -> int:
        return int((self._clock() - self._start_s) * 1000.0) & 0xFFFFFFFF

    async def _heartbeat_loop(self) -> None:
        while True:
            await self.send_heartbeat()
            await asyncio.sleep(self.settings.heartbeat_period_s)

    async def send_heartbeat(self) -> None:
        conn = self._require_conn()
        conn.mav.heartbeat_send(
            mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )
        self._bump("heartbeats_sent")

    async def send_setpoint(self, setpoint: VehicleSetpoint, include_yaw: bool = True) -> None:
        conn = self._require_conn()
        pos, vel, acc, yaw = self._checked(lambda: check_setpoint(setpoint))
        mask = _SETPOINT_MASK | (0 if include_yaw else mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        conn.mav.set_position_target_local_ned_send(
            self._time_boot_ms(),
            self.settings.target_system,
            self.settings.target_component,
            mav.MAV_FRAME_LOCAL_NED,
            mask,
            *pos,
            *vel,
            *acc,
            yaw if include_yaw else 0.0,
            0.0,
        )
        self._bump("setpoints_sent")

    def _gimbal_device_id(self) -> int:
        info = self._t.gimbal_manager
        return info.gimbal_device_id if info is not None else 0

    async def take_gimbal_control(self) -> CommandResult:
        s = self.settings
        self._bump("gimbal_commands_sent")
        params = (s.own_system, s.source_component, -1, -1, 0, 0, self._gimbal_device_id())
        return await self.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, params)

    async def release_gimbal_control(self) -> CommandResult:
        # -3: "remove control if currently in control"; -1 leaves the secondary alone.
        self._bump("gimbal_commands_sent")
        params = (-3, -3, -1, -1, 0, 0, self._gimbal_device_id())
        return await self.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, params)

    async def set_gimbal(self, command: GimbalCommand) -> None:
        conn = self._require_conn()
        self._checked(lambda: check_gimbal_command(command))
        s = self.settings
        # One message both autopilots apply: GIMBAL_MANAGER_SET_ATTITUDE, an angle target
        # with an earth-frame yaw and the rates unset. A mount points at an angle target
        # directly (a servo mount at once), so the reported attitude follows the plan with
        # no loop closed here; ArduPilot ignores angles sent with rates, a rate-only target
        # drifts, and PX4 1.16 ignores the GIMBAL_MANAGER_SET_PITCHYAW message.
        frame = self._gimbal_frame
        servo_mount = frame is not None and self.profile.precompensates_servo_mount(frame)
        roll, pitch, yaw = gimbal_angle_target(
            command, servo_mount, self._t.attitude, self._clock()
        )
        conn.mav.gimbal_manager_set_attitude_send(
            s.target_system,
            s.target_component,
            _GIMBAL_EARTH_YAW,
            self._gimbal_device_id(),
            quaternion_from_euler(roll, pitch, yaw),
            math.nan,
            math.nan,
            math.nan,
        )
        self._bump("gimbal_commands_sent")

    async def set_camera_zoom_focus(
        self, focal_length_mm: float, focus_distance_m: float
    ) -> CameraResult:
        self._require_conn()
        self._checked(lambda: check_lens(focal_length_mm, focus_distance_m))
        cam = self.settings.camera_component
        self._bump("camera_commands_sent", 2)
        zoom, focus = await asyncio.gather(
            self.command(
                mav.MAV_CMD_SET_CAMERA_ZOOM, (mav.ZOOM_TYPE_FOCAL_LENGTH, focal_length_mm), cam
            ),
            self.command(
                mav.MAV_CMD_SET_CAMERA_FOCUS, (mav.FOCUS_TYPE_METERS, focus_distance_m), cam
            ),
        )
        return CameraResult(zoom=zoom, focus=focus)

    async def arm(self) -> CommandResult:
        self._require_flight_commands("arm")
        return await self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (1,))

    async def disarm(self) -> CommandResult:
        self._require_flight_commands("disarm")
        return await self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, (0,))

    async def _set_mode(self, verb: str, params: tuple[int, ...]) -> CommandResult:
        self._require_flight_commands(verb)
        return await self.command(mav.MAV_CMD_DO_SET_MODE, params)

    async def set_guided_mode(self) -> CommandResult:
        return await self._set_mode("set_guided_mode", self.profile.guided_mode_params)

    async def land(self) -> CommandResult:
        # A mode change rather than NAV_LAND: it lands where the vehicle is, with no
        # latitude/longitude parameters that would need NaN ("here") to mean that.
        return await self._set_mode("land", self.profile.land_mode_params)

    async def takeoff(self, altitude_m: float) -> CommandResult:
        self._require_flight_commands("takeoff")
        require_finite("takeoff", altitude_m=altitude_m)
        takeoff = self.profile.takeoff_command(altitude_m, self._t)
        return await self._command(
            mav.MAV_CMD_NAV_TAKEOFF,
            takeoff.params,
            self.settings.target_component,
            self.settings.command_retries,
            global_frame=mav.MAV_FRAME_GLOBAL if takeoff.global_frame else None,
        )
