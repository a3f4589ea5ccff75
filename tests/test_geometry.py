"""Frames, rotations and projection."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cinepilot.core import geometry as G
from cinepilot.core.camera import CameraModel, CameraModelError, project

angle = st.floats(-math.pi + 1e-3, math.pi - 1e-3)
pitch = st.floats(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)


def test_beta_of_the_paper_camera():
    cam = CameraModel()
    assert cam.pixels_per_mm == pytest.approx(960 / 23.76)
    assert cam.pixels_per_mm == pytest.approx(40.40, abs=0.01)


def test_swapped_sensor_sides_are_rejected():
    with pytest.raises(CameraModelError, match="swapped"):
        CameraModel(sensor_width_mm=13.365, sensor_height_mm=23.76)


@given(angle, pitch, angle, st.floats(1.0, 100.0), st.floats(12.0, 300.0))
def test_point_on_optical_axis_projects_to_principal_point(roll, pit, yaw, dist, f_mm):
    cam = CameraModel()
    rot = G.camera_rotation(roll, pit, yaw)
    pos = np.array([1.0, -2.0, -5.0])
    point = pos + dist * rot[:, 2]
    uv = project(cam, rot, pos, point, f_mm)
    assert uv[0] == pytest.approx(480.0, abs=1e-6)
    assert uv[1] == pytest.approx(270.0, abs=1e-6)


def test_projection_directions():
    cam = CameraModel()
    rot = G.camera_rotation(0.0, 0.0, 0.0)  # looking north, level
    pos = np.zeros(3)
    # East of the axis appears right, below it appears down.
    uv = project(cam, rot, pos, np.array([10.0, 1.0, 1.0]), 35.0)
    fx = cam.pixels_per_mm * 35.0
    assert uv[0] == pytest.approx(480.0 + fx * 0.1)
    assert uv[1] == pytest.approx(270.0 + fx * 0.1)


@given(angle, pitch, angle)
def test_rpy_rotation_quaternion_round_trips(roll, pit, yaw):
    r = G.rpy_to_rotation(roll, pit, yaw)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    back = G.rotation_to_rpy(r)
    assert np.allclose(G.rpy_to_rotation(*back), r, atol=1e-9)
    q = G.rotation_to_quaternion(r)
    assert np.allclose(G.quaternion_to_rotation(q), r, atol=1e-9)
    assert np.allclose(G.quaternion_to_rpy(G.rpy_to_quaternion(roll, pit, yaw)), (roll, pit, yaw),
                       atol=1e-7)  # fmt: skip


@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_so3_exp_log_round_trip(w):
    w = np.array(w)
    if np.linalg.norm(w) >= math.pi - 1e-3:
        w = w / np.linalg.norm(w) * (math.pi - 1e-3)
    r = G.so3_exp(w)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    assert np.allclose(G.so3_log(r), w, atol=1e-7)


def test_so3_log_near_pi():
    w = np.array([0.0, 0.0, math.pi - 1e-6])
    assert np.allclose(G.so3_log(G.so3_exp(w)), w, atol=1e-5)


def test_symbolic_exp_matches_numeric_within_a_step():
    w = ca.SX.sym("w", 3)
    fn = ca.Function("e", [w], [G.so3_exp(w)])
    for v in ([0.1, -0.2, 0.3], [0.0, 0.0, 0.0], [0.35, 0.2, -0.1]):
        assert np.allclose(np.array(fn(v)), G.so3_exp(np.array(v)), atol=1e-10)


def test_camera_frame_conventions():
    level_north = G.camera_rotation(0.0, 0.0, 0.0)
    assert np.allclose(level_north[:, 2], [1, 0, 0])  # optical z forward = north
    assert np.allclose(level_north[:, 0], [0, 1, 0])  # optical x right = east
    assert np.allclose(level_north[:, 1], [0, 0, 1])  # optical y down = down
    look_down = G.camera_rotation(0.0, -0.5, 0.0)
    assert G.camera_pitch_sine(look_down) == pytest.approx(math.sin(-0.5))
    assert G.camera_roll_sine(look_down) == pytest.approx(0.0)
    rolled = G.camera_rotation(0.2, 0.0, 0.0)
    assert abs(G.camera_roll_sine(rolled)) == pytest.approx(math.sin(0.2))
    assert G.camera_rpy(G.camera_rotation(0.1, -0.4, 2.0)) == pytest.approx((0.1, -0.4, 2.0))


def test_look_at_and_desired_rotation():
    r = G.look_at([0, 0, -3], [10, 10, -3])
    assert np.allclose(r[:, 2], np.array([1, 1, 0]) / math.sqrt(2))
    # Front shot of a target facing north: the camera looks south.
    front = G.desired_camera_rotation(0.0, math.pi, 0.0)
    assert np.allclose(front[:, 2], [-1, 0, 0], atol=1e-12)
    # Paper seq. 2: from the target's right (east of a north-facing target), looking west.
    side = G.desired_camera_rotation(0.0, -math.pi / 2, -0.3)
    assert np.allclose(side[:, 2], [0, -math.cos(0.3), math.sin(0.3)], atol=1e-12)


def test_wrap_angle():
    assert G.wrap_angle(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert G.wrap_angle(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    assert np.allclose(G.wrap_angle([0.0, 7.0]), [0.0, 7.0 - 2 * math.pi])


def test_servo_mount_target_points_the_optical_axis_through_the_mounts_subtraction():
    from cinepilot.core.geometry import rpy_to_rotation, servo_mount_output, servo_mount_target

    rng = np.random.default_rng(3)
    for _ in range(200):
        vehicle = (rng.uniform(-0.35, 0.35), rng.uniform(-0.35, 0.35), rng.uniform(-3.1, 3.1))
        pitch, yaw = rng.uniform(-1.3, 0.3), rng.uniform(-3.1, 3.1)
        servo = servo_mount_output(servo_mount_target(pitch, yaw, vehicle), vehicle)
        camera = rpy_to_rotation(*vehicle) @ rpy_to_rotation(*servo)
        np.testing.assert_allclose(camera, rpy_to_rotation(0.0, pitch, yaw), atol=1e-9)
        # Without a roll servo the optical axis is still exact.
        no_roll = rpy_to_rotation(*vehicle) @ rpy_to_rotation(0.0, servo[1], servo[2])
        np.testing.assert_allclose(no_roll[:, 0], camera[:, 0], atol=1e-9)
    # Sent as the plain (pitch, yaw) instead, the mount's first-order subtraction leaves
    # the axis off by about roll x sin(tilt): 0.13 x sin(0.3) = 0.038 rad, ~50 px at 50 mm.
    vehicle = (0.13, 0.0, 0.2)
    plain = rpy_to_rotation(*vehicle) @ rpy_to_rotation(
        *servo_mount_output((0.0, -0.3, 0.2), vehicle)
    )
    off = math.acos(float(plain[:, 0] @ rpy_to_rotation(0.0, -0.3, 0.2)[:, 0]))
    assert off == pytest.approx(0.13 * math.sin(0.3), rel=0.15)


def test_servo_mount_output_is_ardupilots_lean_subtraction():
    from cinepilot.core.geometry import servo_mount_output

    # Level vehicle: the servo angles are the target, yaw in the body frame.
    assert servo_mount_output((0.0, -0.3, 1.0), (0.0, 0.0, 0.4)) == pytest.approx((0.0, -0.3, 0.6))
    # Rolled right by 0.1 with the pan straight ahead: the roll servo takes it off.
    assert servo_mount_output((0.0, -0.3, 0.4), (0.1, 0.0, 0.4)) == pytest.approx((-0.1, -0.3, 0.0))
    # Panned 90 deg right, the vehicle's roll is the mount's pitch.
    out = servo_mount_output((0.0, -0.3, 0.4 + math.pi / 2), (0.1, 0.0, 0.4))
    assert out == pytest.approx((0.0, -0.3 + 0.1, math.pi / 2))
