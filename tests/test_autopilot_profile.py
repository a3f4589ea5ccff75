"""The autopilot profiles: each firmware's rules, checked against hand-derived answers.

The numbers are the firmware's own (ArduCopter's mode table, PX4's custom_mode bytes,
MAV_CMD_DO_SET_MODE params), so a test here fails when a rule drifts from the firmware.
"""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest

from cinepilot.adapters.autopilot import (
    ARDUPILOT,
    PROFILES,
    PX4,
    AutostartStep,
    UnknownAutopilotError,
    autopilot_profile,
    profile_for_heartbeat,
)
from cinepilot.adapters.autopilot.px4 import px4_custom_mode
from cinepilot.adapters.vehicle import (
    GUIDED_LIMIT_PARAMETERS,
    AttitudeEuler,
    AutopilotFlavour,
    EkfStatus,
    FlightMode,
    GeoPoint,
    GimbalReportFrame,
    GlobalPosition,
    LinkSettings,
    LinkSettingsError,
    LocalPositionNed,
    MissingTelemetryError,
    SysStatus,
    VehicleTelemetry,
    arming_readiness,
    decode_flight_mode,
)

PREARM = 0x10000000


def ready_telemetry(**changes: object) -> VehicleTelemetry:
    """What both firmwares report once they can arm (ArduPilot's EKF flags 0x33f)."""
    base = VehicleTelemetry(
        now_s=100.0,
        heartbeat_s=99.5,
        local_position=LocalPositionNed(99.9, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        sys_status=SysStatus(99.5, PREARM, PREARM, PREARM),
        ekf=EkfStatus(99.5, 0x33F),
        home=GeoPoint(99.0, 47.0, 8.0, 500.0),
        global_position=GlobalPosition(99.9, 47.1, 8.2, 510.0, 10.0, None),
        attitude=AttitudeEuler(99.9, 0.0, 0.0, math.pi / 2, 0.0),
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


# ---------------------------------------------------------------------- the registry
def test_profiles_are_chosen_by_name_by_flavour_and_by_heartbeat() -> None:
    assert autopilot_profile("ardupilot") is ARDUPILOT
    assert autopilot_profile(AutopilotFlavour.PX4) is PX4
    assert set(PROFILES) == set(AutopilotFlavour)
    assert profile_for_heartbeat(3) is ARDUPILOT  # MAV_AUTOPILOT_ARDUPILOTMEGA
    assert profile_for_heartbeat(12) is PX4  # MAV_AUTOPILOT_PX4
    assert profile_for_heartbeat(8) is None  # MAV_AUTOPILOT_INVALID: a GCS or companion
    with pytest.raises(UnknownAutopilotError, match="'ardupilot', 'px4'"):
        autopilot_profile("inav")
    assert [p.name for p in PROFILES.values()] == ["ardupilot", "px4"]


def test_settings_name_the_configured_profile_and_refuse_an_unknown_one() -> None:
    assert LinkSettings(connection="udpin:127.0.0.1:1", flavour="px4").profile is PX4
    with pytest.raises(LinkSettingsError, match="is not one of 'ardupilot', 'px4'"):
        LinkSettings(connection="udpin:127.0.0.1:1", flavour="inav")


def test_profiles_are_frozen_and_a_changed_rule_is_a_replace() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        PX4.takeover_lockout_s = 1.0  # type: ignore[misc]
    quick = dataclasses.replace(PX4, takeover_lockout_s=1.0)
    assert quick.should_prestream(10.0, 8.5) and not PX4.should_prestream(10.0, 8.5)


# ------------------------------------------------------------------------- the modes
def test_ardupilot_modes_are_arducopters_numbers() -> None:
    assert ARDUPILOT.decode_mode(4) is FlightMode.GUIDED
    assert ARDUPILOT.decode_mode(5) is FlightMode.HOLD  # LOITER
    assert ARDUPILOT.decode_mode(9) is FlightMode.LAND
    assert ARDUPILOT.decode_mode(0) is FlightMode.MANUAL  # STABILIZE
    assert ARDUPILOT.decode_mode(6) is FlightMode.RETURN  # RTL
    assert ARDUPILOT.decode_mode(13) is FlightMode.OTHER  # SPORT: not one cinepilot knows
    # DO_SET_MODE: custom-mode flag, then the mode number.
    assert ARDUPILOT.guided_mode_params == (1, 4)
    assert ARDUPILOT.land_mode_params == (1, 9)
    assert ARDUPILOT.guided_mode_name == "GUIDED"


def test_px4_modes_are_main_and_sub_mode_bytes() -> None:
    assert px4_custom_mode(6) == 0x060000
    assert px4_custom_mode(4, 6) == 0x06040000
    assert PX4.decode_mode(px4_custom_mode(6)) is FlightMode.GUIDED  # OFFBOARD
    assert PX4.decode_mode(px4_custom_mode(4, 6)) is FlightMode.LAND  # AUTO.LAND
    assert PX4.decode_mode(px4_custom_mode(4, 3)) is FlightMode.HOLD  # AUTO.LOITER
    assert PX4.decode_mode(px4_custom_mode(4, 2)) is FlightMode.TAKEOFF
    assert PX4.decode_mode(px4_custom_mode(3)) is FlightMode.MANUAL  # POSCTL
    assert PX4.decode_mode(px4_custom_mode(4, 42)) is FlightMode.OTHER
    assert PX4.decode_mode(px4_custom_mode(9)) is FlightMode.OTHER
    assert PX4.guided_mode_params == (1, 6)
    assert PX4.land_mode_params == (1, 4, 6)
    assert PX4.guided_mode_name == "OFFBOARD"
    # The flavour-keyed function the daemon imports asks the same profile.
    assert decode_flight_mode(AutopilotFlavour.PX4, px4_custom_mode(6)) is FlightMode.GUIDED


# ----------------------------------------------------------------- the guided switch
def test_px4_prestreams_except_within_the_takeover_lockout() -> None:
    assert PX4.streams_before_guided and PX4.takeover_lockout_s == 5.0
    assert PX4.should_prestream(100.0, -math.inf)  # never left the guided mode
    assert not PX4.should_prestream(100.0, 96.0)  # the pilot left it 4 s ago
    assert PX4.should_prestream(100.0, 94.9)
    assert PX4.should_prestream(100.0, 96.0, lockout_s=3.0)  # the daemon's option
    assert not ARDUPILOT.streams_before_guided
    assert not ARDUPILOT.should_prestream(100.0, -math.inf)


def test_autostart_order_per_firmware() -> None:
    guided, arm, takeoff = AutostartStep.GUIDED, AutostartStep.ARM, AutostartStep.TAKEOFF
    # ArduPilot arms and takes off in GUIDED; PX4 switches to OFFBOARD once airborne,
    # after setpoints have streamed for a while.
    assert ARDUPILOT.autostart_before_climb == (guided, arm, takeoff)
    assert ARDUPILOT.autostart_after_climb == ()
    assert PX4.autostart_before_climb == (arm, takeoff)
    assert PX4.autostart_after_climb == (guided,)
    assert PX4.guided_settle_s == 1.5 and ARDUPILOT.guided_settle_s == 0.0


# ------------------------------------------------------------------------------ arming
def test_readiness_reads_each_firmwares_reports() -> None:
    t = ready_telemetry()
    assert ARDUPILOT.arming_readiness(t).ready and PX4.arming_readiness(t).ready
    # Only ArduPilot reports (and needs) EKF_STATUS_REPORT.
    no_ekf = ready_telemetry(ekf=None)
    assert "EKF_STATUS_REPORT" in ARDUPILOT.arming_readiness(no_ekf).waiting_for
    assert PX4.arming_readiness(no_ekf).ready
    # Constant-position mode (no PRED_POS_HORIZ_ABS) and a GPS glitch are ArduPilot's.
    const_pos = ready_telemetry(ekf=EkfStatus(99.5, 0x33F & ~512))
    assert "constant-position" in ARDUPILOT.arming_readiness(const_pos).waiting_for
    glitch = ready_telemetry(ekf=EkfStatus(99.5, 0x33F | 32768))
    assert "glitch" in ARDUPILOT.arming_readiness(glitch).waiting_for
    # The pre-arm bit: ArduPilot only where enabled, PX4 always by its health bit.
    unchecked = ready_telemetry(sys_status=SysStatus(99.5, PREARM, 0, 0))
    assert ARDUPILOT.arming_readiness(unchecked).ready
    assert "pre-arm" in PX4.arming_readiness(unchecked).waiting_for
    # PX4's takeoff needs a home and a global position; ArduPilot's does not.
    homeless = ready_telemetry(home=None)
    assert ARDUPILOT.arming_readiness(homeless).ready
    assert "home position" in PX4.arming_readiness(homeless).waiting_for
    # A report older than max_age_s counts as missing.
    stale = ready_telemetry(sys_status=SysStatus(90.0, PREARM, PREARM, PREARM))
    assert "SYS_STATUS" in PX4.arming_readiness(stale).waiting_for
    assert PX4.arming_readiness(stale, max_age_s=20.0).ready
    # The flavour-keyed function the daemon imports gives the profile's answer.
    assert arming_readiness(homeless, AutopilotFlavour.PX4) == PX4.arming_readiness(homeless)


# --------------------------------------------------------------------------- the gimbal
def test_gimbal_report_frame_is_one_rule() -> None:
    protocol, body = GimbalReportFrame.PROTOCOL, GimbalReportFrame.BODY
    for profile in (ARDUPILOT, PX4):
        # A fixed setting wins; a gimbal device on its own component speaks the protocol.
        assert profile.gimbal_report_frame("body", False).frame is body
        assert profile.gimbal_report_frame("protocol", True).frame is protocol
        assert profile.gimbal_report_frame("auto", False).frame is protocol
        assert profile.gimbal_report_frame("auto", False).note is None
    # The autopilot's own mount with its parameters unread.
    unread = ARDUPILOT.gimbal_report_frame("auto", True)
    assert unread.frame is body and unread.note is not None and "unreadable" in unread.note
    assert PX4.gimbal_report_frame("auto", True).frame is protocol
    # ... and read: ArduPilot's MNTx_TYPE 1 is a servo mount.
    assert ARDUPILOT.mount_parameters(1) == ("MNT1_TYPE",)
    assert ARDUPILOT.mount_parameters(2) == ("MNT2_TYPE",)
    assert ARDUPILOT.mount_parameters(154) == ("MNT1_TYPE",)  # a device id, not an index
    servo = ARDUPILOT.gimbal_report_frame("auto", True, {"MNT2_TYPE": 1.0})
    assert servo.frame is body and servo.note == "MNT2_TYPE 1 (servo): body frame"
    brushless = ARDUPILOT.gimbal_report_frame("auto", True, {"MNT1_TYPE": 6.0})
    assert brushless.frame is protocol and brushless.note is not None
    # PX4: AUX output (MNT_MODE_OUT 0) stabilised by PX4 reports body-frame angles.
    assert PX4.mount_parameters(1) == ("MNT_MODE_OUT", "MNT_DO_STAB")
    aux = PX4.gimbal_report_frame("auto", True, {"MNT_MODE_OUT": 0.0, "MNT_DO_STAB": 1.0})
    assert aux.frame is body
    v2 = PX4.gimbal_report_frame("auto", True, {"MNT_MODE_OUT": 2.0, "MNT_DO_STAB": 1.0})
    assert v2.frame is protocol
    # Only ArduPilot's servo mount gets lean-compensated targets.
    assert ARDUPILOT.precompensates_servo_mount(body)
    assert not ARDUPILOT.precompensates_servo_mount(protocol)
    assert not PX4.precompensates_servo_mount(body)


# -------------------------------------------------------------- parameters and commands
def test_px4_integer_parameters_are_bytes_in_the_float_field() -> None:
    as_float = struct.unpack("<f", struct.pack("<i", 42))[0]  # what PX4 sends for 42
    assert PX4.decode_parameter(as_float, 6) == 42.0  # MAV_PARAM_TYPE_INT32
    assert PX4.decode_parameter(2.5, 9) == 2.5  # MAV_PARAM_TYPE_REAL32
    assert ARDUPILOT.decode_parameter(42.0, 6) == 42.0  # ArduPilot casts


def test_takeoff_commands_per_firmware() -> None:
    t = ready_telemetry()
    ap = ARDUPILOT.takeoff_command(12.0, t)
    assert ap.params == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 12.0) and not ap.global_frame
    px4 = PX4.takeoff_command(12.0, t)
    # Yaw in degrees, the vehicle's own latitude/longitude, altitude AMSL over home.
    assert px4.global_frame
    assert px4.params == (0.0, 0.0, 0.0, 90.0, 47.1, 8.2, 512.0)
    with pytest.raises(MissingTelemetryError, match="PX4 needs home"):
        PX4.takeoff_command(12.0, ready_telemetry(global_position=None))


def test_guided_limits_are_the_profiles() -> None:
    for flavour, profile in PROFILES.items():
        assert GUIDED_LIMIT_PARAMETERS[flavour] == profile.guided_limits
        assert [g.limit for g in profile.guided_limits] == [
            "horizontal_acceleration",
            "vertical_acceleration",
            "horizontal_speed",
            "climb_rate",
            "descent_rate",
        ]
    name, scale, _limit = ARDUPILOT.guided_limits[2]
    assert (name, scale) == ("WPNAV_SPEED", 0.01)  # cm/s
    assert PX4.guided_limits[0].parameter == "MPC_ACC_HOR" and PX4.guided_limits[0].scale == 1.0
