"""ArduPilot (ArduCopter): GUIDED mode, EKF_STATUS_REPORT, WPNAV limits, servo mounts."""

from __future__ import annotations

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
from cinepilot.adapters.gimbal_frames import GimbalReportFrame
from cinepilot.adapters.telemetry import AutopilotFlavour, FlightMode, VehicleTelemetry

ARDUPILOT_GUIDED_MODE = 4
ARDUPILOT_LAND_MODE = 9

_ARDUCOPTER_MODES: dict[int, FlightMode] = {
    0: FlightMode.MANUAL,  # STABILIZE
    1: FlightMode.MANUAL,  # ACRO
    2: FlightMode.MANUAL,  # ALT_HOLD
    3: FlightMode.MISSION,  # AUTO
    4: FlightMode.GUIDED,
    5: FlightMode.HOLD,  # LOITER
    6: FlightMode.RETURN,  # RTL
    9: FlightMode.LAND,
    16: FlightMode.HOLD,  # POSHOLD
    17: FlightMode.HOLD,  # BRAKE
    21: FlightMode.RETURN,  # SMART_RTL
    27: FlightMode.RETURN,  # AUTO_RTL
}

# EKF_STATUS_REPORT flags (EKF_STATUS_FLAGS).
EKF_POS_HORIZ_ABS = 16
EKF_CONST_POS_MODE = 128
EKF_PRED_POS_HORIZ_ABS = 512
EKF_GPS_GLITCHING = 32768
EKF_UNINITIALIZED = 1024

#: GUIDED position targets are shaped with these (kinematic shaping: a faster plan is
#: followed late); the values are in cm, cm/s and cm/s^2.
ARDUPILOT_GUIDED_LIMITS = (
    GuidedLimit("WPNAV_ACCEL", 0.01, "horizontal_acceleration"),
    GuidedLimit("WPNAV_ACCEL_Z", 0.01, "vertical_acceleration"),
    GuidedLimit("WPNAV_SPEED", 0.01, "horizontal_speed"),
    GuidedLimit("WPNAV_SPEED_UP", 0.01, "climb_rate"),
    GuidedLimit("WPNAV_SPEED_DN", 0.01, "descent_rate"),
)


@dataclass(frozen=True)
class ArduPilotProfile(AutopilotProfile):
    """ArduCopter: GUIDED is entered before arming, then arm and take off in it.

    GUIDED takes setpoints whenever they come, so nothing streams before the switch.
    Arming in GUIDED needs the EKF's absolute position (else "Need Position Estimate").
    A mount on the autopilot's own component is most often a servo mount (MNTx_TYPE 1),
    which reports body-frame servo angles and subtracts the lean to first order only.
    """

    flavour: AutopilotFlavour = AutopilotFlavour.ARDUPILOT
    mav_autopilot: int = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
    guided_mode_params: tuple[int, ...] = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_GUIDED_MODE)
    guided_mode_name: str = "GUIDED"
    land_mode_params: tuple[int, ...] = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_LAND_MODE)
    streams_before_guided: bool = False
    takeover_lockout_s: float = 5.0
    autostart_order: tuple[AutostartStep, ...] = (
        AutostartStep.GUIDED,
        AutostartStep.ARM,
        AutostartStep.TAKEOFF,
        AutostartStep.CLIMB,
    )
    guided_settle_s: float = 0.0
    guided_limits: tuple[GuidedLimit, ...] = field(default=ARDUPILOT_GUIDED_LIMITS)
    servo_mount_first_order: bool = True
    unread_mount_frame: GimbalReportFrame = GimbalReportFrame.BODY
    prearm_bit_only_when_enabled: bool = True
    needs_home_to_arm: bool = False

    def decode_mode(self, custom_mode: int) -> FlightMode:
        return _ARDUCOPTER_MODES.get(custom_mode, FlightMode.OTHER)

    def estimator_wait(self, t: VehicleTelemetry, max_age_s: float) -> str | None:
        """EKF_STATUS_REPORT: an absolute horizontal position, not in constant-position
        mode, no GPS glitch; without these GUIDED arming fails."""
        if t.ekf is None or not t.now_s - t.ekf.received_s <= max_age_s:
            return "the EKF status (EKF_STATUS_REPORT)"
        flags = t.ekf.flags
        if flags & EKF_UNINITIALIZED or not flags & EKF_POS_HORIZ_ABS:
            return f"the EKF to use GPS (no absolute position yet, flags {flags:#x})"
        if flags & EKF_CONST_POS_MODE or not flags & EKF_PRED_POS_HORIZ_ABS:
            return f"the EKF to leave constant-position mode (flags {flags:#x})"
        if flags & EKF_GPS_GLITCHING:
            return f"the GPS glitch to clear (EKF flags {flags:#x})"
        return None

    def mount_parameters(self, device: int) -> tuple[str, ...]:
        return (f"MNT{device if device in (1, 2) else 1}_TYPE",)

    def mount_frame(self, values: Mapping[str, float]) -> ReportFrame:
        name, mount_type = next(iter(values.items()))  # MNTx_TYPE
        if int(mount_type) == 1:  # Servo: the servo angles, lean subtracted
            return ReportFrame(GimbalReportFrame.BODY, f"{name} 1 (servo): body frame")
        return ReportFrame(
            GimbalReportFrame.PROTOCOL, f"{name} {int(mount_type)}: gimbal protocol v2 frames"
        )

    def takeoff_command(self, altitude_m: float, t: VehicleTelemetry) -> TakeoffCommand:
        # param7 in metres above home; lat/lon/yaw ignored by copter.
        return TakeoffCommand((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, altitude_m))


ARDUPILOT = ArduPilotProfile()
