"""ArduCopter 4.7 as its SITL runs it (copter, servo mount MNT1_TYPE 1, companion.parm)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.core.geometry import servo_mount_output
from sitl import physics
from sitl.physics import AxisTarget, CopterLimits, CopterState
from sitl.vehicle.config import AUTOPILOT_COMPID, Flavour, VehicleConfig
from sitl.vehicle.profiles.base import FirmwareProfile, GimbalCommand, GimbalDemand, ModeKind

if TYPE_CHECKING:
    from sitl.vehicle.gimbal import GimbalService
    from sitl.vehicle.position import PositionControl

ARDUPILOT_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
}

# Modes ArduPilot only enters with a position estimate.
POSITION_MODES = frozenset({"GUIDED", "LOITER", "BRAKE", "AUTO", "RTL", "POSHOLD"})


class ArduPilotProfile(FirmwareProfile):
    """ArduCopter: its mode numbers, the EKF's late position, GUIDED's takeoff, the servo
    mount's command semantics and body-frame report."""

    flavour = Flavour.ARDUPILOT
    mav_autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA
    modes: ClassVar = ARDUPILOT_MODES
    initial_mode = "STABILIZE"
    land_mode = "LAND"
    hold_mode = "LOITER"
    mode_kinds: ClassVar = {"GUIDED": ModeKind.GUIDED, "LAND": ModeKind.LAND}
    #: Drag-free: ArduPilot's SITL copter tracks the default as closely.
    copter_limits = CopterLimits()
    # No default streams: ArduPilot sends nothing but HEARTBEAT until asked.
    reports_ekf = True
    local_position_needs_estimate = True  # none before its EKF uses GPS
    flies_guided_on_ground = False  # GUIDED targets are flown only after a takeoff
    acks_set_mode = True  # with the message id as the command
    # The servo mount reports from the autopilot itself (device id 1).
    gimbal_report_component = AUTOPILOT_COMPID
    gimbal_manager_device_id = 1
    # The firmware's defaults for what cinepilot reads.
    int_params: ClassVar = {"MNT1_TYPE": 1}
    int_param_type = mav.MAV_PARAM_TYPE_INT8
    float_params: ClassVar = {"WPNAV_ACCEL": 250.0, "WPNAV_ACCEL_Z": 100.0,
                              "WPNAV_SPEED": 1000.0, "WPNAV_SPEED_UP": 250.0,
                              "WPNAV_SPEED_DN": 150.0}  # fmt: skip

    def requested_number(self, custom: int, main: int, sub: int) -> int:
        return custom

    def mode_refusal(self, flight: PositionControl, mode: str) -> int | None:
        if flight.armed and mode in POSITION_MODES and not flight.ctx.position_valid:
            # ArduCopter checks a mode's needs only when armed (disarmed, GUIDED is taken
            # at once on the firmware; the arm in it is then refused).
            return int(mav.MAV_RESULT_FAILED)
        return None

    def guided_entry_target(
        self, hold: physics.CopterTarget, last_setpoint: physics.CopterTarget | None
    ) -> physics.CopterTarget | None:
        return hold  # GUIDED starts by holding where it is

    def position_valid(self, flag: bool, booted_s: float, config: VehicleConfig) -> bool:
        return flag and booted_s >= config.position_estimate_after_s

    def arm_refusal(self, flight: PositionControl) -> tuple[int, str] | None:
        if flight.mode in POSITION_MODES and not flight.ctx.position_valid:
            # ArduPilot arms in STABILIZE without a position, not in GUIDED.
            return int(mav.MAV_RESULT_FAILED), "Arm: Need Position Estimate"
        return None

    def prearm_bits(self, prearm_ok: bool) -> tuple[int, int]:
        # Present, not enabled: ARMING_CHECK 0 (the SITL's companion.parm).
        return int(mav.MAV_SYS_STATUS_PREARM_CHECK), 0

    def on_setpoint_age(self, flight: PositionControl, age_s: float) -> None:
        target = flight.guided_target
        if (
            flight.mode == "GUIDED"
            and age_s > flight.ctx.config.guid_timeout_s
            and target is not None
            and target.has_velocity_or_accel
        ):
            # GUID_TIMEOUT: velocity/accel targets expire; like ArduPilot, brake and
            # hold the stopping point rather than snapping back to where it was.
            flight.guided_target = physics.hold_target(
                physics.stopping_point(flight.copter, flight.ctx.copter_limits),
                flight.copter.yaw_rad,
            )

    def takeoff(self, flight: PositionControl, altitude: float) -> int:
        # param7 is metres above home, only in GUIDED and armed.
        if flight.mode != "GUIDED" or not flight.armed or not math.isfinite(altitude):
            return int(mav.MAV_RESULT_FAILED)
        if not flight.landed:
            return int(mav.MAV_RESULT_FAILED)
        flight.hold_here()
        flight.takeoff_down_m = -altitude
        return int(mav.MAV_RESULT_ACCEPTED)

    def after_takeoff(self, flight: PositionControl) -> None:
        flight.guided_target = flight.hold

    def gimbal_demand(self, command: GimbalCommand) -> GimbalDemand | None:
        c = command
        pitch, yaw = c.pitch_rad, c.yaw_rad
        # Angles win (the servo mount takes an attitude's roll too); rates only when
        # both angles are NaN, and a rate's yaw is in the body frame.
        if not math.isnan(pitch) and not math.isnan(yaw):
            return GimbalDemand(
                pitch=AxisTarget(angle_rad=pitch),
                yaw=AxisTarget(angle_rad=yaw),
                yaw_earth=c.yaw_earth,
                roll_rad=c.roll_rad if math.isfinite(c.roll_rad) else 0.0,
            )
        rates = not math.isnan(c.pitch_rate_rad_s) and not math.isnan(c.yaw_rate_rad_s)
        if math.isnan(pitch) and math.isnan(yaw) and rates:
            return GimbalDemand(
                pitch=AxisTarget(rate_rad_s=c.pitch_rate_rad_s),
                yaw=AxisTarget(rate_rad_s=c.yaw_rate_rad_s),
                yaw_earth=False,
            )
        return None

    def gimbal_report(self, gimbal: GimbalService, copter: CopterState) -> Any:
        # The servo mount (MNT1_TYPE 1): from the autopilot, device id 1, flags ROLL_LOCK
        # | PITCH_LOCK | YAW_IN_VEHICLE_FRAME (44), and a quaternion of the servo angles it
        # demands in the body frame: the earth-frame target (roll as sent, pitch as the
        # mount has slewed to) minus the vehicle's lean, rotated into the mount's yaw
        # (AP_Mount_Servo::update_angle_outputs).
        c = copter
        roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
        tilt, pan = gimbal.servo_demand()
        target = (gimbal.roll_target, tilt, pan + c.yaw_rad)
        q = physics.quaternion_from_euler(*servo_mount_output(target, (roll, pitch, c.yaw_rad)))
        flags = (
            mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
            | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
            | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
        )
        return gimbal.ctx.autopilot.gimbal_device_attitude_status_encode(
            0, 0, gimbal.ctx.time_boot_ms(), flags, q, math.nan, math.nan, math.nan, 0,
            math.nan, math.nan, 1,
        )  # fmt: skip
