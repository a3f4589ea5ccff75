"""The vehicle interface: one abstract link to an autopilot, implementations chosen by name.

Everything above this module speaks in domain verbs (``send_setpoint``, ``set_gimbal``,
``take_gimbal_control``) and reads a frozen :class:`VehicleTelemetry` snapshot; the wire
(pymavlink or MAVSDK) stays inside the implementations. Frames: positions and velocities
in the autopilot's local NED frame, angles in radians, yaw clockwise from north.

Two invariants hold for every backend: nothing non-finite ever leaves the process (every
outgoing value is checked and refused with :class:`NonFiniteValueError` before it reaches
the transport), and the asyncio event loop never blocks.
"""

from __future__ import annotations

import abc
import asyncio
import dataclasses
import time
from collections.abc import AsyncGenerator, Callable, Sequence
from types import TracebackType
from typing import TypeVar

from cinepilot.adapters.autopilot import AutopilotProfile, autopilot_profile
from cinepilot.adapters.errors import (
    BackendUnavailableError,
    FlightCommandsNotAllowedError,
    LinkClosedError,
    NonFiniteValueError,
    UnknownBackendError,
)
from cinepilot.adapters.settings import LinkSettings
from cinepilot.adapters.telemetry import (
    CameraResult,
    CommandResult,
    LinkCounters,
    VehicleTelemetry,
)
from cinepilot.control.commands import GimbalCommand, VehicleSetpoint

Clock = Callable[[], float]
_T = TypeVar("_T")


class VehicleLink(abc.ABC):
    """One connection to one autopilot (and its gimbal and camera components).

    Lifecycle: ``await link.start()`` (or ``async with``), then ``await link.close()``,
    which cancels every task the link owns. All methods must be called from the event
    loop that started the link.
    """

    def __init__(self, settings: LinkSettings, clock: Clock = time.monotonic) -> None:
        self.settings = settings
        self._clock = clock
        self._subscribers: set[asyncio.Event] = set()
        # The state both backends keep: the telemetry snapshot and the counters.
        self._t = VehicleTelemetry(now_s=clock())
        self._counts: dict[str, int] = {f.name: 0 for f in dataclasses.fields(LinkCounters)}

    # lifecycle ---------------------------------------------------------------
    @abc.abstractmethod
    async def start(self) -> None:
        """Open the transport and start the link's own tasks; does not wait for the vehicle."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Cancel every owned task and close the transport; idempotent."""

    async def __aenter__(self) -> VehicleLink:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    # telemetry ---------------------------------------------------------------
    @property
    def telemetry(self) -> VehicleTelemetry:
        """The latest snapshot, stamped with the clock's now."""
        return dataclasses.replace(self._t, now_s=self._clock())

    @property
    def counters(self) -> LinkCounters:
        return LinkCounters(**self._counts)

    @property
    def profile(self) -> AutopilotProfile:
        """The rules of the autopilot heard on the link, or before the first HEARTBEAT of
        the configured one (:mod:`cinepilot.adapters.autopilot`)."""
        return autopilot_profile(self._t.autopilot or self.settings.autopilot)

    def _set(self, **changes: object) -> None:
        self._t = dataclasses.replace(self._t, **changes)  # type: ignore[arg-type]

    @property
    def link_alive(self) -> bool:
        """True while the autopilot's HEARTBEAT is younger than ``heartbeat_timeout_s``."""
        return self.telemetry.heartbeat_age_s <= self.settings.heartbeat_timeout_s

    def _notify(self) -> None:
        """Wake every ``telemetry_updates`` iterator (called by implementations)."""
        for event in self._subscribers:
            event.set()

    async def telemetry_updates(self) -> AsyncGenerator[VehicleTelemetry, None]:
        """Yield a snapshot after every change (link loss included); skips to the latest."""
        event = asyncio.Event()
        self._subscribers.add(event)
        try:
            while True:
                await event.wait()
                event.clear()
                yield self.telemetry
        finally:
            self._subscribers.discard(event)

    async def wait_for(
        self, predicate: Callable[[VehicleTelemetry], bool], timeout_s: float
    ) -> VehicleTelemetry:
        """Wait until ``predicate(telemetry)`` holds; ``TimeoutError`` after ``timeout_s``."""
        snapshot = self.telemetry
        if predicate(snapshot):
            return snapshot

        async def watch() -> VehicleTelemetry:
            updates = self.telemetry_updates()
            try:
                async for t in updates:
                    if predicate(t):
                        return t
            finally:
                await updates.aclose()
            raise LinkClosedError("telemetry stream ended")

        return await asyncio.wait_for(watch(), timeout_s)

    # domain verbs ------------------------------------------------------------
    @abc.abstractmethod
    async def send_heartbeat(self) -> None:
        """One onboard-controller HEARTBEAT (the link also sends them at 1 Hz itself)."""

    @abc.abstractmethod
    async def send_setpoint(self, setpoint: VehicleSetpoint, include_yaw: bool = True) -> None:
        """Position + velocity + acceleration (+ yaw) target in local NED; yaw rate ignored.

        Raises :class:`NonFiniteValueError` before sending if any value is not finite.
        """

    @abc.abstractmethod
    async def take_gimbal_control(self) -> CommandResult:
        """Become the gimbal manager's primary controller."""

    @abc.abstractmethod
    async def release_gimbal_control(self) -> CommandResult:
        """Give up primary control of the gimbal (if held)."""

    @abc.abstractmethod
    async def set_gimbal(self, command: GimbalCommand) -> None:
        """Steer the camera to an earth-frame pitch/yaw with feed-forward rates."""

    @abc.abstractmethod
    async def set_camera_zoom_focus(
        self, focal_length_mm: float, focus_distance_m: float
    ) -> CameraResult:
        """Zoom to a focal length and focus at a distance on the MAVLink camera."""

    async def command(
        self,
        command_id: int,
        params: Sequence[float] = (),
        target_component: int | None = None,
    ) -> CommandResult:
        """COMMAND_LONG with retries (to the autopilot unless ``target_component`` is
        given); the final COMMAND_ACK as a result.

        Raises :class:`CommandTimeoutError` when no ack arrives after every retry.
        """
        component = self.settings.target_component if target_component is None else target_component
        return await self._command_to(command_id, params, component)

    @abc.abstractmethod
    async def _command_to(
        self, command_id: int, params: Sequence[float], component: int
    ) -> CommandResult:
        """:meth:`command` to ``component``, the backend's own way."""

    @abc.abstractmethod
    async def arm(self) -> CommandResult: ...

    @abc.abstractmethod
    async def disarm(self) -> CommandResult: ...

    @abc.abstractmethod
    async def set_guided_mode(self) -> CommandResult:
        """ArduPilot GUIDED or PX4 OFFBOARD.

        PX4 accepts OFFBOARD only while setpoints already stream (for about a second):
        the caller must stream ``send_setpoint`` first and keep streaming.
        """

    @abc.abstractmethod
    async def takeoff(self, altitude_m: float) -> CommandResult:
        """Take off to ``altitude_m`` above home (ArduPilot: in GUIDED, armed)."""

    @abc.abstractmethod
    async def land(self) -> CommandResult:
        """Switch to the autopilot's land mode (lands where it is)."""

    async def read_parameter(self, name: str, timeout_s: float | None = None) -> float:
        """One autopilot parameter's value; backends that cannot read them raise
        :class:`BackendUnavailableError`."""
        raise BackendUnavailableError(f"parameter {name}: this backend cannot read parameters")

    def _bump(self, name: str, by: int = 1) -> None:
        """Add ``by`` to the counter ``name`` (see :class:`LinkCounters`)."""
        self._counts[name] += by

    def _checked(self, check: Callable[[], _T]) -> _T:
        """Run an outgoing-value check; a refusal is counted before it propagates."""
        try:
            return check()
        except NonFiniteValueError:
            self._bump("refused_non_finite")
            raise

    def _require_flight_commands(self, verb: str) -> None:
        if not self.settings.allow_flight_commands:
            raise FlightCommandsNotAllowedError(
                f"{verb}: refused, settings.allow_flight_commands is false"
            )


BACKENDS: tuple[str, ...] = ("pymavlink", "mavsdk")


def open_vehicle_link(
    backend: str, settings: LinkSettings, clock: Clock = time.monotonic
) -> VehicleLink:
    """Build (not start) the link implementation named ``backend``.

    Imports the backend lazily so that a missing optional dependency only matters to the
    backend that needs it.
    """
    if backend == "pymavlink":
        from cinepilot.adapters.mavlink_link import MavlinkLink

        return MavlinkLink(settings, clock)
    if backend == "mavsdk":
        from cinepilot.adapters.mavsdk_link import MavsdkLink

        return MavsdkLink(settings, clock)
    raise UnknownBackendError(f"vehicle backend {backend!r}: choose one of {', '.join(BACKENDS)}")
