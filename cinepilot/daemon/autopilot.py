"""What the daemon does about the autopilot: readiness, identity, guided limits, autostart.

Where the firmwares differ, the autopilot's profile
(:mod:`cinepilot.adapters.autopilot`, the configured one) says how: its arming readiness,
its guided controller's limit parameters, the order of the autostart and how long setpoints
stream before a guided switch made after the climb. The pre-stream and the takeover lockout
are the commander's (:meth:`AutopilotProfile.should_prestream`).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Awaitable, Callable
from typing import Any

from cinepilot.adapters.autopilot import AutopilotProfile, AutostartStep
from cinepilot.adapters.vehicle import (
    ArmingReadiness,
    VehicleLink,
    VehicleLinkError,
    VehicleTelemetry,
    identity_problem,
    limits_beyond_vehicle,
)
from cinepilot.config.model import VehicleConfig
from cinepilot.daemon.host import wait_until
from cinepilot.daemon.shared import FlightPart, Shared

#: Tries of each autostart step before the climb (the round is retried), and after it.
TRIES_BEFORE_CLIMB = 5
TRIES_AFTER_CLIMB = 20


class Autopilot(FlightPart):
    """Readiness and identity for the status; the limits check and autostart as tasks."""

    def __init__(self, shared: Shared, vehicle: VehicleConfig, profile: AutopilotProfile) -> None:
        super().__init__(shared)
        self.vehicle = vehicle
        self.profile = profile
        self.autostart_failed = False
        self._identity_said: str | None = None

    def readiness(self) -> ArmingReadiness:
        link = self.host.link
        if link is None:
            return ArmingReadiness(False, "the vehicle link")
        return self.profile.arming_readiness(link.telemetry)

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
        for name, scale, limit in self.profile.guided_limits:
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
        profile = self.profile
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
                return profile.arming_readiness(t).waiting_for != reason

            try:
                await link.wait_for(changed, min(10.0, max(timeout_s - waited, 0.0) + 0.01))
            except asyncio.TimeoutError:
                said = None  # the same reason for 10 s: say it again

    async def autostart(self) -> None:
        """The simulator's way in: wait until ready, then the profile's steps. Only where
        the config allows it.

        The steps before the climb (guided, arm, takeoff, in the firmware's order) follow
        each other at once: both autopilots disarm an armed vehicle that does not take off
        within a few seconds. A refused step retries the round while the vehicle stays
        ready, up to three rounds; the run then says it gave up, and why. A guided switch
        after the climb waits ``guided_settle_s`` first, while the hold setpoint streams.
        """
        link = self.host.link
        v = self.vehicle
        if link is None or not (v.allow_arming and v.allow_takeoff and v.allow_mode_change):
            self.host.event("autostart", "not allowed by the config: waiting for the pilot")
            return
        deadline = time.monotonic() + v.arming_wait_s
        for _round in range(3):
            if not await self._wait_until_ready(max(1.0, deadline - time.monotonic())):
                break
            if await self._steps(link, self.profile.autostart_before_climb, TRIES_BEFORE_CLIMB):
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
        await self._steps(link, self.profile.autostart_after_climb, TRIES_AFTER_CLIMB,
                          settle_s=self.profile.guided_settle_s)  # fmt: skip

    async def _steps(
        self,
        link: VehicleLink,
        steps: tuple[AutostartStep, ...],
        tries: int,
        settle_s: float = 0.0,
    ) -> bool:
        """Each step in turn, each retried up to ``tries`` times; whether all were accepted.

        ``settle_s`` before a guided switch: the setpoints streaming meanwhile (READY) are
        what the firmware's guided mode needs to accept it.
        """
        calls: dict[AutostartStep, Callable[[], Awaitable[Any]]] = {
            AutostartStep.GUIDED: link.set_guided_mode,
            AutostartStep.ARM: link.arm,
            AutostartStep.TAKEOFF: lambda: link.takeoff(self.vehicle.takeoff_altitude_m),
        }
        for step in steps:
            if step is AutostartStep.GUIDED and settle_s > 0.0:
                await asyncio.sleep(settle_s)
            if step in calls and not await self._retry(step.value, calls[step], tries):
                return False
        return True

    def _give_up(self, why: str) -> None:
        self.autostart_failed = True
        self.host.event("autostart", f"gave up: {why}")
