"""What the daemon does about the autopilot: readiness, identity, guided limits, autostart.

The firmware's quirks that the daemon has to respect are gathered here (one place, one
object per firmware, :class:`AutopilotQuirks`):
- PX4 enters OFFBOARD only on a live setpoint stream, so the hold setpoint is streamed
  while READY, except for a lockout after the pilot left OFFBOARD (they took over: stop);
- ArduPilot arms in GUIDED and takes off in it; PX4 takes off in its own mode, and is
  switched to OFFBOARD once airborne and streaming;
- each limits guided control with its own parameters (``GUIDED_LIMIT_PARAMETERS``),
  which the plan's limits should stay within.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from cinepilot.adapters.vehicle import (
    GUIDED_LIMIT_PARAMETERS,
    ArmingReadiness,
    VehicleLinkError,
    VehicleTelemetry,
    arming_readiness,
    identity_problem,
    limits_beyond_vehicle,
)
from cinepilot.config.model import VehicleConfig
from cinepilot.daemon.host import wait_until
from cinepilot.daemon.shared import FlightPart, Shared


@dataclass(frozen=True)
class AutopilotQuirks:
    """How one firmware wants to be flown by a companion computer."""

    #: Setpoints must already stream before the switch to the guided mode (PX4 OFFBOARD).
    prestream_before_guided: bool
    #: Seconds after the pilot left the guided mode during which nothing is streamed.
    takeover_lockout_s: float
    #: The guided mode is entered before arming (ArduPilot GUIDED), else once airborne.
    guided_before_arming: bool

    @classmethod
    def for_autopilot(cls, autopilot: str, takeover_lockout_s: float) -> AutopilotQuirks:
        px4 = autopilot == "px4"
        return cls(prestream_before_guided=px4, takeover_lockout_s=takeover_lockout_s,
                   guided_before_arming=not px4)  # fmt: skip

    def prestream(self, now_s: float, left_guided_s: float) -> bool:
        """Whether to stream the hold setpoint while READY at ``now_s``."""
        return self.prestream_before_guided and now_s - left_guided_s > self.takeover_lockout_s


class Autopilot(FlightPart):
    """Readiness and identity for the status; the limits check and autostart as tasks."""

    def __init__(self, shared: Shared, vehicle: VehicleConfig, quirks: AutopilotQuirks) -> None:
        super().__init__(shared)
        self.vehicle = vehicle
        self.quirks = quirks
        self.autostart_failed = False
        self._identity_said: str | None = None

    def readiness(self) -> ArmingReadiness:
        link = self.host.link
        if link is None:
            return ArmingReadiness(False, "the vehicle link")
        return arming_readiness(link.telemetry, link.settings.autopilot)

    def identity(self) -> str | None:
        """The configured-vs-heard vehicle mismatch, said once each time it changes."""
        link = self.host.link
        if link is None:
            return None
        problem = identity_problem(link.telemetry, link.settings)
        if problem != self._identity_said:
            self._identity_said = problem
            if problem is not None:
                self.host.event("link", problem)
        return problem

    async def check_limits(self) -> None:
        """Once the autopilot is heard: are the plan's limits within its own controller's?

        ArduPilot shapes GUIDED targets with its WPNAV limits and PX4 limits offboard
        control with its MPC ones; a plan faster than those is followed late, which is what
        rocked the vehicle on the firmware. Said as an event with the keys to change.
        """
        link = self.host.link
        if link is None:
            return
        await wait_until(lambda: link.link_alive, math.inf)
        s = self.controller.limits.safety
        climb, descent = s.vertical_speed_m_s
        planned = {
            "horizontal_acceleration": s.max_acceleration_m_s2,
            "vertical_acceleration": s.acceleration_box_m_s2[2],
            "horizontal_speed": s.max_speed_m_s,
            "climb_rate": climb,
            "descent_rate": descent,
        }
        vehicle: dict[str, float] = {}
        names: dict[str, str] = {}
        for name, scale, limit in GUIDED_LIMIT_PARAMETERS[link.settings.autopilot]:
            try:
                value = await link.read_parameter(name)
            except VehicleLinkError as exc:
                self.host.event("limits", f"autopilot limits not checked: {exc}")
                return
            if math.isfinite(value) and value > 0.0:
                vehicle[limit], names[limit] = value * scale, name
        problems = limits_beyond_vehicle(planned, vehicle, names)
        for line in problems:
            self.host.event("limits", line)
        if not problems:
            own = ", ".join(f"{names[k]} {v:g}" for k, v in vehicle.items())
            self.host.event("limits", f"the plan's limits are within the autopilot's own: {own}")

    # ---------------------------------------------------------------------- autostart
    async def _retry(self, what: str, call: Callable[[], Awaitable[Any]], tries: int = 20) -> bool:
        for _ in range(tries):
            try:
                result = await call()
            except VehicleLinkError as exc:
                self.host.event("autostart", f"{what}: {exc}")
                await asyncio.sleep(0.5)
                continue
            if getattr(result, "accepted", False):
                self.host.event("autostart", f"{what}: accepted")
                return True
            link = self.host.link
            text = link.telemetry.prearm_text if link else None
            self.host.event("autostart", f"{what}: {result.describe()}"
                            + (f"; autopilot says {text!r}" if text else ""))  # fmt: skip
            await asyncio.sleep(0.5)
        return False

    async def _wait_until_ready(self, timeout_s: float) -> bool:
        """Wait until the vehicle can be armed, saying what it waits for and how long.

        Woken by the telemetry (a new EKF status, a pre-arm text) rather than a timer; a
        line when the reason changes, and a reminder every 10 s while it stays the same.
        """
        link = self.host.link
        if link is None:
            return False
        flavour = link.settings.autopilot
        t0 = time.monotonic()
        said: str | None = None
        while True:
            r = self.readiness()
            waited = time.monotonic() - t0
            if r.ready:
                self.host.event("autostart", f"vehicle ready to arm after {waited:.1f} s")
                return True
            if waited > timeout_s:
                self.host.event("autostart", f"gave up after {waited:.0f} s (vehicle."
                                f"arming_wait_s): still waiting for {r.waiting_for}")  # fmt: skip
                return False
            if r.waiting_for != said:
                said = r.waiting_for
                self.host.event("autostart", f"waiting {waited:.0f} s of {timeout_s:.0f} s "
                                f"for {r.waiting_for}")  # fmt: skip

            def changed(t: VehicleTelemetry, reason: str = r.waiting_for) -> bool:
                return arming_readiness(t, flavour).waiting_for != reason

            try:
                await link.wait_for(changed, min(10.0, max(timeout_s - waited, 0.0) + 0.01))
            except asyncio.TimeoutError:
                said = None  # the same reason for 10 s: say it again

    async def autostart(self) -> None:
        """The simulator's way in: wait until ready, guided, arm, take off. Only where allowed.

        Arming and the takeoff follow each other at once: both autopilots disarm an armed
        vehicle that does not take off within a few seconds. A refused step is retried while
        the vehicle stays ready, up to three rounds; the run then says it gave up, and why.
        """
        link = self.host.link
        v = self.vehicle
        if link is None or not (v.allow_arming and v.allow_takeoff and v.allow_mode_change):
            self.host.event("autostart", "not allowed by the config: waiting for the pilot")
            return
        guided_first = self.quirks.guided_before_arming
        deadline = time.monotonic() + v.arming_wait_s
        for _round in range(3):
            if not await self._wait_until_ready(max(1.0, deadline - time.monotonic())):
                break
            if guided_first and not await self._retry("guided mode", link.set_guided_mode, 5):
                continue
            if not await self._retry("arm", link.arm, 5):
                continue
            if await self._retry("takeoff", lambda: link.takeoff(v.takeoff_altitude_m), 5):
                break
        else:
            self._give_up("the vehicle refused to arm and take off")
            return

        def climbed() -> bool:
            # At the asked altitude, or settled at the autopilot's own takeoff altitude.
            lp = link.telemetry.local_position
            if lp is None:
                return False
            alt, vz = -lp.position_ned_m[2], lp.velocity_ned_m_s[2]
            return alt > 0.9 * v.takeoff_altitude_m or (alt > 1.5 and abs(vz) < 0.1)

        reached = await wait_until(climbed, 60.0)
        self.host.event("autostart", f"takeoff altitude {'reached' if reached else 'not reached'}")
        if not reached and not self.state.airborne():
            self._give_up("the vehicle did not climb after the takeoff")
            return
        if not guided_first:
            # Setpoints are streaming (READY, quirks.prestream), so the switch is accepted.
            await asyncio.sleep(1.5)
            await self._retry("offboard", link.set_guided_mode)

    def _give_up(self, why: str) -> None:
        self.autostart_failed = True
        self.host.event("autostart", f"gave up: {why}")
