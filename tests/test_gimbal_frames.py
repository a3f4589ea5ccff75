"""How a GIMBAL_DEVICE_ATTITUDE_STATUS is read, per frame flag, against hand-derived angles."""

from __future__ import annotations

import math

import pytest

from cinepilot.adapters.gimbal_frames import (
    GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME,
    GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
    GIMBAL_DEVICE_FLAGS_YAW_LOCK,
    GimbalReportFrame,
    gimbal_attitude_from_status,
    quaternion_from_euler,
)

# The camera tilted 0.4 rad down with a yaw of 0.5 rad in the quaternion's own frame;
# the vehicle heads 1.0 rad east of north.
Q = quaternion_from_euler(0.0, -0.4, 0.5)
VEHICLE_YAW = 1.0


def test_an_earth_frame_yaw_is_the_camera_heading() -> None:
    g = gimbal_attitude_from_status(2.0, 1, Q, GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME, VEHICLE_YAW)
    assert g is not None and g.yaw_in_earth_frame
    assert g.pitch_rad == pytest.approx(-0.4)
    assert g.yaw_earth_rad == pytest.approx(0.5)
    assert g.yaw_body_rad == pytest.approx(0.5 - VEHICLE_YAW)
    assert (g.received_s, g.gimbal_device_id, g.flags) == (2.0, 1, 64)


def test_a_vehicle_frame_yaw_adds_the_vehicles_heading() -> None:
    g = gimbal_attitude_from_status(
        2.0, 1, Q, GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, VEHICLE_YAW
    )
    assert g is not None and not g.yaw_in_earth_frame
    assert g.yaw_body_rad == pytest.approx(0.5)
    assert g.yaw_earth_rad == pytest.approx(0.5 + VEHICLE_YAW)
    # Before the vehicle's attitude arrived the earth yaw is unknown, not guessed.
    early = gimbal_attitude_from_status(2.0, 1, Q, GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, None)
    assert early is not None and early.yaw_earth_rad is None


def test_old_devices_without_frame_flags_use_yaw_lock() -> None:
    locked = gimbal_attitude_from_status(2.0, 1, Q, GIMBAL_DEVICE_FLAGS_YAW_LOCK, VEHICLE_YAW)
    free = gimbal_attitude_from_status(2.0, 1, Q, 0, VEHICLE_YAW)
    assert locked is not None and locked.yaw_in_earth_frame
    assert free is not None and not free.yaw_in_earth_frame


def test_body_frame_reports_are_composed_with_the_vehicle_attitude() -> None:
    # A level vehicle: the body-frame mount angles plus the heading.
    g = gimbal_attitude_from_status(
        2.0, 1, Q, 44, VEHICLE_YAW, GimbalReportFrame.BODY, (0.0, 0.0, VEHICLE_YAW)
    )
    assert g is not None and not g.yaw_in_earth_frame
    assert g.pitch_rad == pytest.approx(-0.4)
    assert g.yaw_earth_rad == pytest.approx(1.5)
    assert g.yaw_body_rad == pytest.approx(0.5)
    # Wrapped to (-pi, pi].
    back = gimbal_attitude_from_status(2.0, 1, Q, 44, 3.0, GimbalReportFrame.BODY, (0.0, 0.0, 3.0))
    assert back is not None and back.yaw_earth_rad == pytest.approx(3.5 - 2 * math.pi)


def test_a_bad_quaternion_gives_no_attitude() -> None:
    assert gimbal_attitude_from_status(2.0, 1, [math.nan, 0, 0, 0], 64, 0.0) is None
    assert gimbal_attitude_from_status(2.0, 1, [1.0, 0.0, 0.0], 64, 0.0) is None
