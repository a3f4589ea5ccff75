"""PX4: OFFBOARD mode on a live setpoint stream, MPC limits, integer parameters as bytes."""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field

from cinepilot.adapters.autopilot.profile import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    AutopilotProfile,
    AutostartStep,
    GuidedLimit,
    ReportFrame,
    TakeoffCommand,
)
from cinepilot.adapters.errors import MissingTelemetryError
from cinepilot.adapters.gimbal_frames import GimbalReportFrame
from cinepilot.adapters.telemetry import AutopilotFlavour, FlightMode, VehicleTelemetry

PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LAND = 6
_PX4_AUTO_SUB: dict[int, FlightMode] = {
    2: FlightMode.TAKEOFF,
    3: FlightMode.HOLD,  # LOITER
    4: FlightMode.MISSION,
    5: FlightMode.RETURN,
    6: FlightMode.LAND,
    9: FlightMode.LAND,  # PRECLAND
    10: FlightMode.TAKEOFF,  # VTOL takeoff
}
_PX4_MANUAL_MAIN = {1, 2, 3, 5, 7, 8}  # MANUAL ALTCTL POSCTL ACRO STABILIZED RATTITUDE
# Integer MAV_PARAM_TYPEs (PX4 sends their bytes in the float field).
_INT_PARAM_TYPES = frozenset({1, 2, 3, 4, 5, 6})

#: Offboard position control is limited by these (SI units already).
PX4_GUIDED_LIMITS = (
    GuidedLimit("MPC_ACC_HOR", 1.0, "horizontal_acceleration"),
    GuidedLimit("MPC_ACC_UP_MAX", 1.0, "vertical_acceleration"),
    GuidedLimit("MPC_XY_VEL_MAX", 1.0, "horizontal_speed"),
    GuidedLimit("MPC_Z_VEL_MAX_UP", 1.0, "climb_rate"),
    GuidedLimit("MPC_Z_VEL_MAX_DN", 1.0, "descent_rate"),
)


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 HEARTBEAT custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


@dataclass(frozen=True)
class Px4Profile(AutopilotProfile):
    """PX4: arm and take off first, then OFFBOARD once setpoints stream.

    PX4 accepts OFFBOARD only on a live setpoint stream (about a second of it), and leaves
    it for a failsafe when the stream stops: setpoints stream from READY on, except for a
    lockout after the pilot took over. Its takeoff is a COMMAND_INT with the vehicle's own
    position and an AMSL altitude; integer parameters arrive as bytes in the float field.
    """

    flavour: AutopilotFlavour = AutopilotFlavour.PX4
    mav_autopilot: int = 12  # MAV_AUTOPILOT_PX4
    guided_mode_params: tuple[int, ...] = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_OFFBOARD)
    guided_mode_name: str = "OFFBOARD"
    land_mode_params: tuple[int, ...] = (
        MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        PX4_MAIN_AUTO,
        PX4_SUB_AUTO_LAND,
    )
    streams_before_guided: bool = True
    takeover_lockout_s: float = 5.0
    autostart_order: tuple[AutostartStep, ...] = (
        AutostartStep.ARM,
        AutostartStep.TAKEOFF,
        AutostartStep.CLIMB,
        AutostartStep.GUIDED,
    )
    guided_settle_s: float = 1.5
    guided_limits: tuple[GuidedLimit, ...] = field(default=PX4_GUIDED_LIMITS)
    servo_mount_first_order: bool = False
    # PX4's gimbal manager reports the commanded earth attitude.
    unread_mount_frame: GimbalReportFrame = GimbalReportFrame.PROTOCOL
    prearm_bit_only_when_enabled: bool = False
    needs_home_to_arm: bool = True

    def decode_mode(self, custom_mode: int) -> FlightMode:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        if main == PX4_MAIN_OFFBOARD:
            return FlightMode.GUIDED
        if main == PX4_MAIN_AUTO:
            return _PX4_AUTO_SUB.get(sub, FlightMode.OTHER)
        if main in _PX4_MANUAL_MAIN:
            return FlightMode.MANUAL
        return FlightMode.OTHER

    def mount_parameters(self, device: int) -> tuple[str, ...]:
        return ("MNT_MODE_OUT", "MNT_DO_STAB")

    def mount_frame(self, values: Mapping[str, float]) -> ReportFrame:
        out, stab = int(values["MNT_MODE_OUT"]), int(values["MNT_DO_STAB"])
        if out == 0 and stab != 0:  # AUX output, stabilised by PX4
            return ReportFrame(GimbalReportFrame.BODY, f"MNT_DO_STAB {stab}: body frame")
        return ReportFrame(
            GimbalReportFrame.PROTOCOL, f"MNT_MODE_OUT {out}, MNT_DO_STAB {stab}: protocol frames"
        )

    def decode_parameter(self, value: float, param_type: int) -> float:
        if param_type in _INT_PARAM_TYPES:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return value

    def takeoff_command(self, altitude_m: float, t: VehicleTelemetry) -> TakeoffCommand:
        # param7 is AMSL, and lat/lon/yaw are used when finite, so give them the vehicle's
        # own (NaN, PX4's "here", is never sent).
        if t.home is None or t.global_position is None or t.attitude is None:
            raise MissingTelemetryError(
                f"takeoff({altitude_m}): PX4 needs home, global position and attitude first"
            )
        params = (
            0.0,
            0.0,
            0.0,
            math.degrees(t.attitude.yaw_rad),
            t.global_position.latitude_deg,
            t.global_position.longitude_deg,
            t.home.altitude_amsl_m + altitude_m,
        )
        return TakeoffCommand(params, global_frame=True)


PX4 = Px4Profile()
