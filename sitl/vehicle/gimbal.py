"""The gimbal: its manager (who is in control, the commands) and the device it drives.

The manager takes MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE / _PITCHYAW and the
GIMBAL_MANAGER_SET_* messages; what a command means, how the device moves and the
frame its report is in are the profile's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import physics
from sitl.physics import AxisTarget, CopterState, GimbalState
from sitl.vehicle.config import AUTOPILOT_COMPID, GIMBAL_COMPID
from sitl.vehicle.context import VehicleContext
from sitl.vehicle.profiles.base import GimbalCommand

#: GIMBAL_MANAGER_FLAGS_YAW_LOCK or GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME (64): the yaw
#: angle is in the earth frame.
_EARTH_YAW_FLAGS = mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK | 64


class GimbalService:
    """Gimbal manager and device: control ownership, targets, the device's motion."""

    def __init__(self, ctx: VehicleContext, copter: Callable[[], CopterState]) -> None:
        """``copter`` gives the vehicle's state now: the yaw frames turn with its heading."""
        self.ctx = ctx
        self._copter = copter
        self.profile = ctx.profile
        self.state = GimbalState()
        self.pitch = AxisTarget(angle_rad=0.0)
        self.yaw = AxisTarget(angle_rad=0.0)
        self.yaw_earth = False
        #: ArduPilot's earth-frame roll target of its servo mount (the roll servo takes the
        #: vehicle's lean off it); PX4's gimbal here has no roll axis.
        self.roll_target = 0.0
        self.primary = (0, 0)
        self.secondary = (0, 0)

    def builders(self) -> dict[int, tuple[int, Callable[[], Any]]]:
        """The messages this service sends: msgid -> (component, encoder)."""
        return {
            mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION: (
                AUTOPILOT_COMPID,
                self._msg_manager_info,
            ),
            mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: (AUTOPILOT_COMPID, self._msg_manager_status),
            mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: (
                self.profile.gimbal_report_component,
                self._msg_device_status,
            ),
        }

    # ---------------------------------------------------------------- device
    def body_yaw(self) -> AxisTarget:
        """The yaw target in the body frame (an earth-frame angle turned by the heading)."""
        yaw = self.yaw
        if self.yaw_earth and yaw.angle_rad is not None:
            body = physics.wrap_pi(yaw.angle_rad - self._copter().yaw_rad)
            return AxisTarget(angle_rad=body, rate_rad_s=yaw.rate_rad_s)
        return yaw

    def servo_demand(self) -> tuple[float, float]:
        """A servo mount's (earth-frame tilt, body-frame pan) demand. An angle target is
        demanded at once (AP_Mount_Servo writes it to the servos on every update, no
        slew), clamped to the mount's range; a rate target is integrated, which the
        gimbal state here does."""
        return physics.servo_demand(self.state, self.pitch, self.body_yaw(), self.ctx.config.gimbal)

    def step(self, dt_s: float) -> None:
        self.state = self.profile.step_gimbal(
            self.state, self.pitch, self.body_yaw(), self.ctx.config.gimbal, dt_s
        )

    # --------------------------------------------------------------- manager
    def in_control(self, sysid: int, compid: int) -> bool:
        # Unclaimed: anyone may steer (both autopilots accept it before a configure).
        if self.primary == (0, 0):
            return True
        return (sysid, compid) in (self.primary, self.secondary)

    def configure_command(self, p: list[float]) -> int:
        """MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: who is primary and secondary in control."""
        if not all(math.isfinite(v) for v in p[:4]):
            return int(mav.MAV_RESULT_DENIED)
        sender = self.ctx.current_sender
        self.ctx.bump(gimbal_commands=1)

        def resolve(sysid: float, compid: float, current: tuple[int, int]) -> tuple[int, int]:
            if sysid == -1.0:  # leave unchanged
                return current
            if sysid == -2.0:  # set myself in control
                return sender
            if sysid == -3.0:  # release if I am in control
                return (0, 0) if current == sender else current
            return (int(sysid), int(compid))

        self.primary = resolve(p[0], p[1], self.primary)
        self.secondary = resolve(p[2], p[3], self.secondary)
        return int(mav.MAV_RESULT_ACCEPTED)

    def pitchyaw_command(self, p: list[float]) -> int:
        """MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW (degrees, degrees per second)."""
        if not self.in_control(*self.ctx.current_sender):
            self.ctx.bump(gimbal_commands_ignored=1)
            return int(mav.MAV_RESULT_DENIED)
        ok = self._apply(
            math.radians(p[0]),
            math.radians(p[1]),
            math.radians(p[2]),
            math.radians(p[3]),
            int(p[4]) if math.isfinite(p[4]) else 0,
        )
        self.ctx.bump(gimbal_commands=int(ok), gimbal_commands_ignored=int(not ok))
        return int(mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED)

    def on_message(self, msg: Any) -> None:
        """GIMBAL_MANAGER_SET_ATTITUDE / GIMBAL_MANAGER_SET_PITCHYAW."""
        if msg.target_component not in (0, AUTOPILOT_COMPID):
            return
        if msg.gimbal_device_id not in (0, GIMBAL_COMPID, 1):
            return
        if not self.in_control(msg.get_srcSystem(), msg.get_srcComponent()):
            self.ctx.bump(gimbal_commands_ignored=1)
            return
        if msg.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW":
            if not self.profile.accepts_set_pitchyaw:
                self.ctx.bump(gimbal_commands_ignored=1)
                return
            ok = self._apply(msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, msg.flags)
        else:
            q = list(msg.q)
            roll = pitch = yaw = math.nan
            if all(math.isfinite(v) for v in q):
                roll, pitch, yaw = physics.euler_from_quaternion(q)
            ok = self._apply(
                pitch, yaw, msg.angular_velocity_y, msg.angular_velocity_z, msg.flags, roll
            )
        self.ctx.bump(gimbal_commands=int(ok), gimbal_commands_ignored=int(not ok))

    def _apply(
        self,
        pitch: float,
        yaw: float,
        pitch_rate: float,
        yaw_rate: float,
        flags: int,
        roll: float = 0.0,
    ) -> bool:
        """Apply one pitch/yaw command (rad, rad/s, NaN = unset) and the roll target of an
        attitude where the profile takes it; False if ignored."""
        if any(math.isinf(v) for v in (pitch, yaw, pitch_rate, yaw_rate)):
            return False
        earth = bool(flags & _EARTH_YAW_FLAGS)
        command = GimbalCommand(pitch, yaw, pitch_rate, yaw_rate, earth, roll)
        demand = self.profile.gimbal_demand(command)
        if demand is None:
            return False
        self.pitch = demand.pitch
        self.yaw = demand.yaw
        self.yaw_earth = demand.yaw_earth
        if demand.roll_rad is not None:
            self.roll_target = demand.roll_rad
        return True

    # -------------------------------------------------------------- messages
    def _msg_manager_info(self) -> Any:
        g = self.ctx.config.gimbal
        caps = (
            mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
            | mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
            | mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
            | mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
        )
        return self.ctx.autopilot.gimbal_manager_information_encode(
            self.ctx.time_boot_ms(),
            caps,
            self.profile.gimbal_manager_device_id,
            0.0,
            0.0,
            g.pitch_min_rad,
            g.pitch_max_rad,
            g.yaw_min_rad,
            g.yaw_max_rad,
        )

    def _msg_manager_status(self) -> Any:
        return self.ctx.autopilot.gimbal_manager_status_encode(
            self.ctx.time_boot_ms(),
            0,
            GIMBAL_COMPID,
            self.primary[0],
            self.primary[1],
            self.secondary[0],
            self.secondary[1],
        )

    def _msg_device_status(self) -> Any:
        return self.profile.gimbal_report(self, self._copter())
