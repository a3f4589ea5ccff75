"""MAVLink fields to telemetry records: units and frames, from hand-made messages.

Both backends feed these decoders (pymavlink's ``to_dict()``, MAVSDK's JSON fields), so a
message built with pymavlink is decoded the way either link would decode it.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.adapters import mavlink_records as records
from cinepilot.adapters.telemetry import LandedState


def decode(msg: mav.MAVLink_message, component: int = 1) -> Any:
    _field, decoder = records.RECORDS[msg.get_type()]
    return decoder(msg.to_dict(), 10.0, component)


def test_every_record_names_a_telemetry_field() -> None:
    from cinepilot.adapters.telemetry import VehicleTelemetry

    fields = set(VehicleTelemetry.__dataclass_fields__)
    assert {name for name, _ in records.RECORDS.values()} <= fields


def test_global_position_is_si() -> None:
    msg = mav.MAVLink_global_position_int_message(
        0, 471234567, 85000000, 512345, 12345, 0, 0, 0, 9000
    )
    g = decode(msg)
    assert g.latitude_deg == pytest.approx(47.1234567)
    assert g.longitude_deg == pytest.approx(8.5)
    assert g.altitude_amsl_m == pytest.approx(512.345)
    assert g.relative_altitude_m == pytest.approx(12.345)
    assert g.heading_rad == pytest.approx(math.pi / 2)
    unknown = mav.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 65535)
    assert decode(unknown).heading_rad is None


def test_attitude_quaternion_and_its_non_finite_refusal() -> None:
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)  # yaw 90 degrees
    att = decode(mav.MAVLink_attitude_quaternion_message(0, c, 0.0, 0.0, s, 0, 0, 0.2))
    assert att.yaw_rad == pytest.approx(math.pi / 2)
    assert att.yaw_rate_rad_s == pytest.approx(0.2)
    nan = mav.MAVLink_attitude_quaternion_message(0, math.nan, 0.0, 0.0, 0.0, 0, 0, 0)
    assert decode(nan) is None


def test_home_landed_state_and_camera() -> None:
    home = decode(mav.MAVLink_home_position_message(-353632621, 1491652374, 584000, 0, 0, 0,
                                                    [1, 0, 0, 0], 0, 0, 0))  # fmt: skip
    assert home.latitude_deg == pytest.approx(-35.3632621)
    assert home.altitude_amsl_m == pytest.approx(584.0)
    assert decode(mav.MAVLink_extended_sys_state_message(0, 2)) is LandedState.IN_AIR
    assert decode(mav.MAVLink_extended_sys_state_message(0, 9)) is LandedState.UNDEFINED
    cam = decode(mav.MAVLink_camera_information_message(0, b"Sony", b"A7", 1, 50.0, 36.0, 24.0,
                                                        1920, 1080, 0, 0, 0, b""), 100)  # fmt: skip
    assert cam.component_id == 100 and cam.vendor_name == "Sony"
    assert cam.resolution_px == (1920, 1080)


def test_text_reads_every_form_of_a_char_array() -> None:
    assert records.text("PreArm: GPS\0junk") == "PreArm: GPS"
    assert records.text(b"Arm: x\0\0") == "Arm: x"
    assert records.text([80, 88, 52, 0, 65]) == "PX4"
