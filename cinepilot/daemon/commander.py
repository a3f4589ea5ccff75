"""The commander: at the setpoint rate, the engagement decision and the commands it allows.

Every stream tick decides the engagement (:mod:`cinepilot.daemon.engagement`) from the
link, the vehicle's snapshot, the targets and the plan, and acts on it within that tick:
ENGAGED follows the plan (vehicle, gimbal, lens); HOLDING holds where it was when it
started holding; READY streams the hold setpoint where the autopilot needs a live stream
to enter its guided mode (its profile's ``should_prestream``: not within the takeover
lockout after the pilot left that mode). The transitions take and release the gimbal
(the daemon owns it only while it flies the vehicle) and start the shot script. Every
command goes through the controller's independent clamp; only a clamped one is sent.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from cinepilot.adapters.autopilot import AutopilotProfile
from cinepilot.adapters.vehicle import FlightMode, VehicleLinkError
from cinepilot.config.model import LensConfig
from cinepilot.control.commands import GimbalCommand, LensSetpoint, VehicleSetpoint
from cinepilot.daemon.engagement import Decision, Engagement, EngagementInputs, decide
from cinepilot.daemon.shared import FlightPart, Shared
from cinepilot.messages.lens import LensCommand
from cinepilot.recorder import channels as ch


class Commander(FlightPart):
    """Owns the engagement, the gimbal's ownership and the emission of commands."""

    def __init__(
        self,
        shared: Shared,
        profile: AutopilotProfile,
        lens: LensConfig,
        setpoint_hz: float,
        takeover_lockout_s: float | None = None,
    ) -> None:
        super().__init__(shared)
        #: The autopilot's rules for the guided switch (pre-stream, takeover lockout).
        self.profile = profile
        self.takeover_lockout_s = takeover_lockout_s
        self.lens_backend = lens.backend
        self.period_s = 1.0 / setpoint_hz
        self.decision = Decision(Engagement.PASSIVE, "starting")
        self.hold_setpoint: VehicleSetpoint | None = None
        self.left_guided_s = -math.inf
        self.gimbal_controlled = False

    # --------------------------------------------------------------------------- loop
    async def run(self, epoch: float) -> None:
        loop = asyncio.get_running_loop()
        next_t = epoch
        while True:
            next_t += self.period_s
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            if loop.time() - next_t > self.period_s:
                next_t += self.period_s * math.floor((loop.time() - next_t) / self.period_s)
            await self.tick()

    def inputs(self) -> EngagementInputs:
        tel = self.state.telemetry
        plan = self.controller.follower.plan
        return EngagementInputs(
            link_alive=self.state.link_alive,
            guided=bool(tel and tel.flight_mode is FlightMode.GUIDED),
            armed=bool(tel and tel.armed),
            airborne=bool(tel and tel.airborne),
            state_fresh=self.state.snapshot() is not None,
            targets_fresh=self.controller.targets_fresh,
            plan_fresh=plan is not None and self.host.now() < plan.end_s,
            plan_is_hold=plan is not None and plan.kind == "hold",
        )

    async def tick(self) -> None:
        """One stream tick: decide, act on a transition, send what the state allows."""
        if self.host.link is None:
            return
        self.counters["stream_ticks"] += 1
        self.state.record(self.host.now())
        if self.counters["stream_ticks"] % 2 == 0:
            self.state.log_vehicle()
        previous = self.decision
        self.decision = decide(self.inputs())
        if self.decision.state is not previous.state:
            self.host.event("engagement", f"{previous.state.value} -> "
                            f"{self.decision.state.value}: {self.decision.reason}")  # fmt: skip
            await self._on_transition(previous, self.decision)
        now = self.host.now()
        state = self.decision.state
        if state is Engagement.ENGAGED:
            commands = self.controller.commands(now, self.state.measured_position())
            await self._emit_vehicle(commands.vehicle)
            await self._emit_gimbal(commands.gimbal)
            await self._emit_lens(commands.lens)
        elif state is Engagement.HOLDING:
            if self.hold_setpoint is not None:
                await self._emit_vehicle(
                    self._clamped_vehicle(replace(self.hold_setpoint, stamp_s=now))
                )
            await self._hold_gimbal(now)
            last = self.state.last_lens_command
            if last is not None:
                held = replace(last, stamp_s=now, focal_rate_mm_s=0.0, focus_rate_m_s=0.0,
                               f_number_rate_1_s=0.0)  # fmt: skip
                await self._emit_lens(self.controller.clamp_lens(held)[0])
        elif state is Engagement.READY and self.profile.should_prestream(
            now, self.left_guided_s, self.takeover_lockout_s
        ):
            sp = self._hold_here(now)
            if sp is not None:
                await self._emit_vehicle(self._clamped_vehicle(sp))

    # -------------------------------------------------------------------- transitions
    async def _on_transition(self, old: Decision, new: Decision) -> None:
        now = self.host.now()
        link = self.host.link
        if new.state is Engagement.HOLDING:
            self.hold_setpoint = self._hold_here(now)
        if new.commands_vehicle and self.script.start(now):
            self.host.event("shot", f"script {self.script.script.name!r} starts")
        if old.commands_vehicle and not new.commands_vehicle:
            # Pilot took over, link lost or disarmed: nothing more goes to the vehicle.
            self.left_guided_s = now
            if self.gimbal_controlled and link is not None:
                self.gimbal_controlled = False
                with contextlib.suppress(VehicleLinkError):
                    await link.release_gimbal_control()
        if new.commands_vehicle and not self.gimbal_controlled and link is not None:
            with contextlib.suppress(VehicleLinkError):
                result = await link.take_gimbal_control()
                self.gimbal_controlled = result.accepted
                self.host.event("gimbal", result.describe())

    async def release(self) -> None:
        """On the way out: give the gimbal back if it was taken (bounded: 2 s)."""
        link = self.host.link
        if link is not None and self.gimbal_controlled:
            self.gimbal_controlled = False
            with contextlib.suppress(VehicleLinkError, asyncio.TimeoutError):
                await asyncio.wait_for(link.release_gimbal_control(), 2.0)

    def _hold_here(self, now: float) -> VehicleSetpoint | None:
        tel = self.state.telemetry
        if tel is None or tel.local_position is None or tel.attitude is None:
            return None
        p = np.array(tel.local_position.position_ned_m)
        return VehicleSetpoint(now, p, np.zeros(3), np.zeros(3), tel.attitude.yaw_rad)

    async def _hold_gimbal(self, now: float) -> None:
        tel = self.state.telemetry
        if tel is None or tel.gimbal is None or tel.gimbal.yaw_earth_rad is None:
            return
        hold = GimbalCommand(now, tel.gimbal.pitch_rad, tel.gimbal.yaw_earth_rad, 0.0, 0.0)
        await self._emit_gimbal(self.controller.clamp_gimbal(hold)[0])

    def _clamped_vehicle(self, sp: VehicleSetpoint) -> VehicleSetpoint | None:
        return self.controller.clamp_vehicle(sp)[0]

    # ----------------------------------------------------------------------- emission
    def _sent(self, counter: str, channel: str, body: dict[str, Any]) -> None:
        self.counters[counter] += 1
        self.host.log(channel, body)

    async def _emit_vehicle(self, out: VehicleSetpoint | None) -> None:
        """Send a setpoint that went through the clamp (None: nothing to send)."""
        link = self.host.link
        if out is not None and link is not None:
            await link.send_setpoint(out)
            self._sent("setpoints_sent", ch.COMMANDS_SETPOINT, _setpoint_body(out))

    async def _emit_gimbal(self, out: GimbalCommand | None) -> None:
        link = self.host.link
        if out is not None and link is not None:
            await link.set_gimbal(out)
            self._sent("gimbal_commands_sent", ch.COMMANDS_GIMBAL, asdict(out))

    async def _emit_lens(self, out: LensSetpoint | None) -> None:
        if out is None:
            return
        self.state.last_lens_command = out
        bus, link = self.host.bus, self.host.link
        if self.lens_backend == "zenoh" and bus is not None:
            bus.publish_lens_command(LensCommand(
                stamp_s=out.stamp_s, focal_length_mm=out.focal_length_mm,
                focus_distance_m=out.focus_distance_m, f_number=out.f_number,
                focal_rate_mm_s=out.focal_rate_mm_s, focus_rate_m_s=out.focus_rate_m_s,
                f_number_rate_1_s=out.f_number_rate_1_s,
            ))  # fmt: skip
        elif self.lens_backend == "mavlink_camera" and link is not None:
            # Camera commands are acknowledged: a few per second, not the stream rate.
            if self.counters["lens_ticks"] % 10 == 0:
                await link.set_camera_zoom_focus(out.focal_length_mm, out.focus_distance_m)
            self.counters["lens_ticks"] += 1
        else:
            return
        self._sent("lens_commands_sent", ch.COMMANDS_LENS, {
            "stamp_s": out.stamp_s, "focal_length_mm": out.focal_length_mm,
            "focus_distance_m": out.focus_distance_m, "f_number": out.f_number,
        })  # fmt: skip


def _setpoint_body(sp: VehicleSetpoint) -> dict[str, Any]:
    return {"stamp_s": sp.stamp_s, "position_ned_m": sp.position_ned_m.tolist(),
            "velocity_ned_m_s": sp.velocity_ned_m_s.tolist(),
            "acceleration_ned_m_s2": sp.acceleration_ned_m_s2.tolist(),
            "yaw_rad": sp.yaw_rad}  # fmt: skip
