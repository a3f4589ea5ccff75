"""PX4 1.16 as its SITL runs it (SIH copter, its own gimbal output MNT_MODE_OUT 0)."""

from __future__ import annotations

import math
import struct
from typing import TYPE_CHECKING, Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import physics
from sitl.physics import AxisTarget, CopterState
from sitl.vehicle.config import GIMBAL_COMPID, ORIGIN_ALT_M, Flavour
from sitl.vehicle.profiles.base import FirmwareProfile, GimbalCommand, GimbalDemand, ModeKind

if TYPE_CHECKING:
    from sitl.vehicle.gimbal import GimbalService
    from sitl.vehicle.position import PositionControl


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode as carried in HEARTBEAT: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "OFFBOARD": (6, 0),
}


class Px4Profile(FirmwareProfile):
    """PX4: main/sub mode numbers, health checks before arming, OFFBOARD's proof of
    life and loss, its own takeoff mode, a direct gimbal output reported earth-frame."""

    flavour = Flavour.PX4
    mav_autopilot = mav.MAV_AUTOPILOT_PX4
    modes: ClassVar = {name: px4_custom_mode(*numbers) for name, numbers in PX4_MODES.items()}
    initial_mode = "POSCTL"
    land_mode = "AUTO.LAND"
    hold_mode = "AUTO.LOITER"
    mode_kinds: ClassVar = {
        "OFFBOARD": ModeKind.GUIDED,
        "AUTO.LAND": ModeKind.LAND,
        "AUTO.TAKEOFF": ModeKind.TAKEOFF,
    }
    copter_limits = physics.PX4_SIH_COPTER
    # PX4 streams by default.
    default_streams_hz: ClassVar = {
        mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
        mav.MAVLINK_MSG_ID_ATTITUDE: 20.0,
        mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
        mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
        mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
        mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.5,
        mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
        mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 1.0,
        mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 10.0,
    }
    # The gimbal is its own component, and the manager names it.
    gimbal_report_component = GIMBAL_COMPID
    gimbal_manager_device_id = GIMBAL_COMPID
    # PX4 1.16 ignores GIMBAL_MANAGER_SET_PITCHYAW (it applies the command and
    # SET_ATTITUDE).
    accepts_set_pitchyaw = False
    # PX4's own gimbal output (MNT_MODE_OUT 0, as the firmware here runs it; no gimbal
    # device): every update its angle outputs are the setpoint's angles, the vehicle's
    # yaw taken off for an earth-frame yaw, and that is what it reports (src/modules/
    # gimbal output.cpp _calculate_angle_output, output_rc.cpp; PX4 SITL reports the
    # commanded attitude). Rate-only axes integrate the rate. A slew towards angle
    # targets trails a turning vehicle by its yaw rate / 5 1/s.
    direct_mount_output = True
    # The firmware's defaults for what cinepilot reads.
    int_params: ClassVar = {"MNT_MODE_OUT": 0, "MNT_DO_STAB": 0, "MNT_MODE_IN": 4}
    int_param_type = mav.MAV_PARAM_TYPE_INT32
    float_params: ClassVar = {"MPC_ACC_HOR": 3.0, "MPC_ACC_UP_MAX": 4.0,
                              "MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0,
                              "MPC_Z_VEL_MAX_DN": 1.5}  # fmt: skip

    def requested_number(self, custom: int, main: int, sub: int) -> int:
        if not (0 <= main <= 0xFF and 0 <= sub <= 0xFF):
            return -1  # no mode: a byte each
        return px4_custom_mode(main, sub)

    def mode_refusal(self, flight: PositionControl, mode: str) -> int | None:
        if mode == "OFFBOARD" and not flight.offboard_available():
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        if mode == "AUTO.TAKEOFF" and not flight.armed:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        return None

    def arm_refusal(self, flight: PositionControl) -> tuple[int, str] | None:
        if not flight.ctx.prearm_ok:
            return (
                int(mav.MAV_RESULT_TEMPORARILY_REJECTED),
                "Arming denied: Resolve system health failures",
            )
        return None

    def prearm_bits(self, prearm_ok: bool) -> tuple[int, int]:
        # Only the health bit, once the checks pass.
        return 0, int(mav.MAV_SYS_STATUS_PREARM_CHECK) if prearm_ok else 0

    def on_setpoint_age(self, flight: PositionControl, age_s: float) -> None:
        if flight.mode == "OFFBOARD" and age_s > flight.ctx.config.offboard_loss_timeout_s:
            flight.enter_mode(self.hold_mode)

    def takeoff(self, flight: PositionControl, altitude: float) -> int:
        if not flight.armed:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        # param7 is AMSL; NaN means MIS_TAKEOFF_ALT above home.
        down_m = -(altitude - ORIGIN_ALT_M) if math.isfinite(altitude) else None
        if down_m is not None and down_m > flight.copter.position_ned_m[2] - 0.5:
            return int(mav.MAV_RESULT_DENIED)  # at or below where it is: a relative altitude?
        flight.enter_mode("AUTO.TAKEOFF")
        if down_m is not None:
            flight.takeoff_down_m = down_m
        return int(mav.MAV_RESULT_ACCEPTED)

    def after_takeoff(self, flight: PositionControl) -> None:
        flight.enter_mode(self.hold_mode)

    def gimbal_demand(self, command: GimbalCommand) -> GimbalDemand | None:
        # Each axis on its own: an angle where one is set, its rate where one is set.
        def axis(angle: float, rate: float) -> AxisTarget:
            return AxisTarget(
                angle_rad=None if math.isnan(angle) else angle,
                rate_rad_s=None if math.isnan(rate) else rate,
            )

        c = command
        return GimbalDemand(
            axis(c.pitch_rad, c.pitch_rate_rad_s), axis(c.yaw_rad, c.yaw_rate_rad_s), c.yaw_earth
        )

    def gimbal_report(self, gimbal: GimbalService, copter: CopterState) -> Any:
        # From the gimbal component, the attitude in the earth frame.
        g = gimbal.state
        earth_yaw = physics.wrap_pi(copter.yaw_rad + g.yaw_rad)
        q = physics.quaternion_from_euler(0.0, g.pitch_rad, earth_yaw)
        return gimbal.ctx.enc[GIMBAL_COMPID].gimbal_device_attitude_status_encode(
            0,
            0,
            gimbal.ctx.time_boot_ms(),
            mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME,
            q,
            0.0,
            g.pitch_rate_rad_s,
            g.yaw_rate_rad_s,
            0,
            g.yaw_rad,
            math.nan,
            0,
        )

    def int_param_value(self, value: int) -> float:
        # PX4 puts an integer's bytes in the float field.
        return float(struct.unpack("<f", struct.pack("<i", value))[0])
