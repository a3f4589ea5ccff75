"""The mock's firmware profiles: pure decisions, checked without a socket."""

from __future__ import annotations

import math
import struct

import pytest

from sitl import physics
from sitl.vehicle import (
    ARDUPILOT_MODES,
    PX4_MODES,
    Flavour,
    UnknownModeError,
    copter_limits_for,
    profile_for,
    px4_custom_mode,
)
from sitl.vehicle.profiles.base import GimbalCommand

NAN = math.nan


@pytest.mark.parametrize("flavour", list(Flavour))
def test_every_flavour_has_its_profile(flavour: Flavour) -> None:
    profile = profile_for(flavour)
    assert profile.flavour is flavour
    assert profile.initial_mode in profile.modes
    assert profile.land_mode in profile.modes
    assert profile.hold_mode in profile.modes
    assert set(profile.mode_kinds) <= set(profile.modes)


@pytest.mark.parametrize("flavour", list(Flavour))
def test_heartbeat_mode_numbers_read_back_as_set_mode(flavour: Flavour) -> None:
    profile = profile_for(flavour)
    for name in profile.modes:
        custom = profile.custom_mode(name)
        assert (
            profile.mode_from_numbers(custom, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF) == name
        )


def test_mode_tables_are_the_firmwares() -> None:
    ap, px4 = profile_for(Flavour.ARDUPILOT), profile_for(Flavour.PX4)
    assert ap.custom_mode("GUIDED") == ARDUPILOT_MODES["GUIDED"] == 4
    assert px4.custom_mode("OFFBOARD") == px4_custom_mode(*PX4_MODES["OFFBOARD"]) == 6 << 16
    # DO_SET_MODE: ArduPilot's param2 is the mode number, PX4's the main mode with a sub mode.
    assert ap.mode_from_numbers(9, 9, 0) == "LAND"
    assert px4.mode_from_numbers(4, 4, 3) == "AUTO.LOITER"
    assert px4.mode_from_numbers(4 + 256, 4 + 256, 1) is None  # not a byte: no mode
    assert ap.mode_from_numbers(99, 99, 0) is None
    with pytest.raises(UnknownModeError):
        px4.check_mode_name("GUIDED")


def test_ardupilot_gimbal_angles_win_and_rates_need_both_angles_unset() -> None:
    ap = profile_for(Flavour.ARDUPILOT)
    angles = ap.gimbal_demand(GimbalCommand(-0.5, 0.2, 1.0, 1.0, True, 0.1))
    assert angles is not None
    assert angles.pitch == physics.AxisTarget(angle_rad=-0.5)
    assert angles.yaw_earth and angles.roll_rad == 0.1
    rates = ap.gimbal_demand(GimbalCommand(NAN, NAN, 0.3, -0.2, True))
    assert rates is not None
    assert rates.yaw == physics.AxisTarget(rate_rad_s=-0.2)
    assert not rates.yaw_earth and rates.roll_rad is None
    assert ap.gimbal_demand(GimbalCommand(-0.5, NAN, 0.3, 0.3, False)) is None


def test_px4_gimbal_takes_each_axis_on_its_own() -> None:
    px4 = profile_for(Flavour.PX4)
    demand = px4.gimbal_demand(GimbalCommand(-0.5, NAN, NAN, 0.4, True, 0.3))
    assert demand is not None
    assert demand.pitch == physics.AxisTarget(angle_rad=-0.5)
    assert demand.yaw == physics.AxisTarget(rate_rad_s=0.4)
    assert demand.roll_rad is None  # no roll axis
    assert px4.direct_mount_output and not profile_for(Flavour.ARDUPILOT).direct_mount_output


def test_parameters_in_each_firmwares_encoding() -> None:
    ap, px4 = profile_for(Flavour.ARDUPILOT), profile_for(Flavour.PX4)
    assert ap.int_param_value(ap.int_params["MNT1_TYPE"]) == 1.0
    raw = px4.int_param_value(px4.int_params["MNT_MODE_IN"])
    assert struct.unpack("<i", struct.pack("<f", raw))[0] == 4


def test_copter_response_is_the_firmwares_sitl_vehicle() -> None:
    assert copter_limits_for(Flavour.PX4) == physics.PX4_SIH_COPTER
    assert copter_limits_for(Flavour.ARDUPILOT) == physics.CopterLimits()
    assert copter_limits_for(Flavour.ARDUPILOT).drag_1_s == 0.0


def test_the_services_ask_the_profile_they_are_given() -> None:
    # The seam a third firmware plugs into: position control with a profile of its own.
    import socket

    from pymavlink.dialects.v20 import ardupilotmega as mav

    from sitl.vehicle.config import VehicleConfig
    from sitl.vehicle.context import VehicleContext
    from sitl.vehicle.link import Link
    from sitl.vehicle.position import PositionControl
    from sitl.vehicle.profiles import Px4Profile

    class NeverArms(Px4Profile):
        land_mode = "AUTO.RTL"

        def arm_refusal(self, flight: PositionControl) -> tuple[int, str] | None:
            return int(mav.MAV_RESULT_DENIED), "not today"

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        ctx = VehicleContext(VehicleConfig(), NeverArms(), Link(sock, ("127.0.0.1", 9)), 0.0)
        flight = PositionControl(ctx)
        assert flight.mode == "POSCTL"
        assert flight.arm_command([1.0, 0.0]) == mav.MAV_RESULT_DENIED
        assert not flight.armed
        assert flight.arm_command([1.0, 21196.0]) == mav.MAV_RESULT_ACCEPTED  # forced
        assert flight.land_command() == mav.MAV_RESULT_ACCEPTED
        assert flight.mode == "AUTO.RTL"
