"""Position control: modes, arming, takeoff and landing, the setpoint stream, the copter.

Owns the flight state (mode, armed, landed, what the controller tracks) and steps the
copter's physics. Where the firmwares differ it asks the vehicle's profile.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import physics
from sitl.physics import CopterState, CopterTarget
from sitl.vehicle.config import AUTOPILOT_COMPID, FORCE_ARM_MAGIC
from sitl.vehicle.context import VehicleContext
from sitl.vehicle.profiles.base import ModeKind

_POS_BITS = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE, 2, 4)
_VEL_BITS = (8, 16, 32)
_ACC_BITS = (64, 128, 256)
_FORCE_BIT = 512
_YAW_BIT = 1024
_YAW_RATE_BIT = 2048


def target_from_setpoint(msg: Any) -> CopterTarget:
    """Decode SET_POSITION_TARGET_LOCAL_NED honouring its type_mask."""
    mask = int(msg.type_mask)

    def pick(bits: tuple[int, int, int], values: tuple[float, float, float]) -> physics.OptVec3:
        a, b, c = (None if mask & bit else float(v) for bit, v in zip(bits, values, strict=True))
        return (a, b, c)

    accel: physics.OptVec3 = (None, None, None)
    if not mask & _FORCE_BIT:
        accel = pick(_ACC_BITS, (msg.afx, msg.afy, msg.afz))
    return CopterTarget(
        position_ned_m=pick(_POS_BITS, (msg.x, msg.y, msg.z)),
        velocity_ned_m_s=pick(_VEL_BITS, (msg.vx, msg.vy, msg.vz)),
        accel_ned_m_s2=accel,
        yaw_rad=None if mask & _YAW_BIT else float(msg.yaw),
        yaw_rate_rad_s=None if mask & _YAW_RATE_BIT else float(msg.yaw_rate),
    )


def target_finite(target: CopterTarget) -> bool:
    values = [
        *target.position_ned_m,
        *target.velocity_ned_m_s,
        *target.accel_ned_m_s2,
        target.yaw_rad,
        target.yaw_rate_rad_s,
    ]
    return all(v is None or math.isfinite(v) for v in values)


class PositionControl:
    """The flight state and what the position controller tracks in each mode."""

    def __init__(self, ctx: VehicleContext) -> None:
        self.ctx = ctx
        self.profile = ctx.profile
        self.copter = CopterState()
        self.armed = False
        self.landed = True
        self.mode = self.profile.initial_mode
        self.hold_ned_m: physics.Vec3 = physics.ZERO3
        self.hold = physics.hold_target(physics.ZERO3, 0.0)
        self.guided_target: CopterTarget | None = None
        self.last_setpoint: CopterTarget | None = None
        self.last_setpoint_s: float | None = None
        self.setpoint_stream_start_s: float | None = None
        self.takeoff_down_m: float | None = None
        self.armed_on_ground_s: float | None = None

    @property
    def kind(self) -> ModeKind:
        return self.profile.mode_kind(self.mode)

    def hold_here(self) -> None:
        """Capture the current position (and heading) as the hold target."""
        pos = self.copter.position_ned_m
        self.hold_ned_m = pos
        self.hold = physics.hold_target(pos, self.copter.yaw_rad)

    # ----------------------------------------------------------------- modes
    def enter_mode(self, mode: str) -> None:
        self.mode = mode
        self.takeoff_down_m = None
        self.hold_here()
        kind = self.kind
        if kind is ModeKind.GUIDED:
            self.guided_target = self.profile.guided_entry_target(self.hold, self.last_setpoint)
        elif kind is ModeKind.TAKEOFF:
            self.takeoff_down_m = -self.ctx.config.px4_default_takeoff_alt_m

    def request_mode(self, mode: str | None) -> int:
        """A mode change asked for over MAVLink: its MAV_RESULT."""
        if mode is None:
            return int(mav.MAV_RESULT_DENIED)
        refusal = self.profile.mode_refusal(self, mode)
        if refusal is not None:
            return refusal
        self.enter_mode(mode)
        return int(mav.MAV_RESULT_ACCEPTED)

    def offboard_available(self) -> bool:
        """A setpoint stream fresh now and long enough to count as alive."""
        if self.last_setpoint_s is None or self.setpoint_stream_start_s is None:
            return False
        cfg = self.ctx.config
        now = self.ctx.sim_s
        fresh = now - self.last_setpoint_s <= cfg.offboard_loss_timeout_s
        long_enough = now - self.setpoint_stream_start_s >= cfg.offboard_proof_of_life_s
        return fresh and long_enough

    def landed_state(self) -> int:
        if self.landed:
            return int(mav.MAV_LANDED_STATE_ON_GROUND)
        if self.takeoff_down_m is not None:
            return int(mav.MAV_LANDED_STATE_TAKEOFF)
        if self.kind is ModeKind.LAND:
            return int(mav.MAV_LANDED_STATE_LANDING)
        return int(mav.MAV_LANDED_STATE_IN_AIR)

    # -------------------------------------------------------------- commands
    def arm_command(self, p: list[float]) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM."""
        forced = p[1] == FORCE_ARM_MAGIC
        if p[0] == 1.0:
            refusal = None if forced else self.profile.arm_refusal(self)
            if refusal is not None:
                result, text = refusal
                self.ctx.status_text(mav.MAV_SEVERITY_CRITICAL, text)
                return result
            if not self.armed:
                self.armed_on_ground_s = self.ctx.sim_s if self.landed else None
            self.armed = True
            return int(mav.MAV_RESULT_ACCEPTED)
        if p[0] == 0.0:
            if not self.landed and not forced:
                return int(mav.MAV_RESULT_DENIED)
            self.armed = False
            return int(mav.MAV_RESULT_ACCEPTED)
        return int(mav.MAV_RESULT_DENIED)

    def takeoff_command(self, altitude: float) -> int:
        return self.profile.takeoff(self, altitude)

    def land_command(self) -> int:
        if not self.armed:
            return int(mav.MAV_RESULT_DENIED)
        self.enter_mode(self.profile.land_mode)
        return int(mav.MAV_RESULT_ACCEPTED)

    def on_setpoint(self, msg: Any) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: the setpoint stream GUIDED/OFFBOARD follows."""
        if msg.target_component not in (0, AUTOPILOT_COMPID):
            return
        target = target_from_setpoint(msg)
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED or not target_finite(target):
            self.ctx.bump(setpoints_rejected=1)
            return
        now = self.ctx.sim_s
        if (
            self.last_setpoint_s is None
            or now - self.last_setpoint_s > self.ctx.config.offboard_loss_timeout_s
        ):
            self.setpoint_stream_start_s = now
        self.last_setpoint_s = now
        self.last_setpoint = target
        self.ctx.bump(setpoints=1)
        if self.kind is ModeKind.GUIDED:
            self.takeoff_down_m = None if not self.landed else self.takeoff_down_m
            self.guided_target = target

    # --------------------------------------------------------------- physics
    def control_target(self) -> CopterTarget:
        kind = self.kind
        pos = self.copter.position_ned_m
        if self.takeoff_down_m is not None:
            n, e, _ = self.hold_ned_m
            return physics.hold_target((n, e, self.takeoff_down_m), self.hold.yaw_rad)
        if kind is ModeKind.LAND:
            return CopterTarget(
                position_ned_m=(self.hold_ned_m[0], self.hold_ned_m[1], None),
                velocity_ned_m_s=(None, None, self.ctx.config.land_speed_m_s),
            )
        if kind is ModeKind.GUIDED and self.guided_target is not None:
            if self.landed and not self.profile.flies_guided_on_ground:
                return physics.hold_target((pos[0], pos[1], 0.0))
            return self.guided_target
        return self.hold

    def step(self, dt_s: float) -> None:
        """One physics step of the flight: timeouts, disarm delay, copter, touchdown."""
        now = self.ctx.sim_s
        cfg = self.ctx.config
        # Setpoint timeouts first: they change what the controller tracks this step.
        if self.last_setpoint_s is not None:
            self.profile.on_setpoint_age(self, now - self.last_setpoint_s)

        if self.armed and self.landed and self.takeoff_down_m is None:
            # Armed on the ground with no takeoff: both autopilots disarm after a delay.
            if self.armed_on_ground_s is None:
                self.armed_on_ground_s = now
            elif now - self.armed_on_ground_s >= cfg.disarm_delay_s:
                self.armed = False
                self.armed_on_ground_s = None
                self.ctx.status_text(mav.MAV_SEVERITY_INFO, "Disarming motors")
        else:
            self.armed_on_ground_s = None
        self.copter = physics.step_copter(
            self.copter, self.control_target(), self.ctx.copter_limits, dt_s, self.armed
        )
        pos = self.copter.position_ned_m
        if self.takeoff_down_m is not None and abs(pos[2] - self.takeoff_down_m) < 0.2:
            self.hold_here()
            self.takeoff_down_m = None
            self.profile.after_takeoff(self)
        if self.landed and pos[2] < -0.3:
            self.landed = False
        elif not self.landed and self.copter.on_ground and self.copter.velocity_ned_m_s[2] >= 0:
            self.landed = True
            if self.kind is ModeKind.LAND:
                self.armed = False  # both autopilots disarm after touchdown in LAND
