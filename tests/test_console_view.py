"""What the console draws, against hand-derived answers (no network)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cinepilot.config.loader import parse_config
from cinepilot.console.view import (
    CameraPose,
    TargetNow,
    add_geometry_points,
    camera_pose_at,
    frame_view,
    map_view,
    target_points_ned,
    timeline_view,
)
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray
from cinepilot.core.optics import depth_of_field
from cinepilot.messages.targets import PositionNed, TargetTrack
from cinepilot.shots.targets import BodyPoint, TargetGeometry
from sitl.system import sim_config_text

CONFIG = parse_config(sim_config_text(14550, 17447))
SCRIPT = CONFIG.shot_script()


def plan(stamp: float = 10.0) -> dict[str, object]:
    # Two nodes 1 s apart: north 0 -> 2 m, yaw 3.0 -> -3.0 rad (the short way: through pi).
    return {
        "stamp_s": stamp, "dt_s": 1.0,
        "position_ned_m": [[0.0, 0.0, -5.0], [2.0, 0.0, -5.0]],
        "camera_rpy_rad": [[0.0, 0.0, 3.0], [0.0, 0.0, -3.0]],
        "focal_length_mm": [20.0, 40.0], "focus_distance_m": [5.0, 5.0], "f_number": [4.0, 4.0],
    }  # fmt: skip


def test_plan_camera_is_interpolated_and_clamped() -> None:
    half = camera_pose_at(plan(), 10.5)
    assert half is not None
    assert half.position_ned_m.tolist() == [1.0, 0.0, -5.0]
    assert half.focal_length_mm == pytest.approx(30.0)
    # Half-way from 3.0 to -3.0 the short way round is pi, not 0.
    assert abs(abs(half.yaw_rad) - (3.0 + (2 * math.pi - 6.0) / 2)) < 1e-9
    assert camera_pose_at(plan(), 3.0).position_ned_m.tolist() == [0.0, 0.0, -5.0]  # type: ignore[union-attr]
    assert camera_pose_at(plan(), 99.0).position_ned_m.tolist() == [2.0, 0.0, -5.0]  # type: ignore[union-attr]
    broken = plan()
    broken["focal_length_mm"] = [20.0, None]
    assert camera_pose_at(broken, 10.5) is None
    assert camera_pose_at({"stamp_s": 1.0}, 1.0) is None


def test_a_point_on_the_optical_axis_is_at_the_centre_and_depth_decides_sharpness() -> None:
    camera = CameraModel()
    # Level camera 5 m up looking north; a point 10 m north at the camera's height.
    pose = CameraPose(np.array([0.0, 0.0, -5.0]), 0.0, 0.0, 0.0, 35.0, 10.0, 4.0)
    target = TargetNow("man", np.array([10.0, 0.0, 0.0]), 0.0,
                       {"nose": np.array([10.0, 0.0, -5.0]),
                        "behind": np.array([-3.0, 0.0, -5.0]),
                        "right": np.array([10.0, 1.0, -5.0])}, 0.0)  # fmt: skip
    view = frame_view(camera, SCRIPT, 0.0, pose, [target], 0.03)
    points = {p["point"]: p for p in view["targets"][0]["points"]}
    assert points["nose"]["x"] == pytest.approx(0.5) and points["nose"]["y"] == pytest.approx(0.5)
    assert points["nose"]["depth_m"] == pytest.approx(10.0)
    assert "behind" not in points  # behind the camera: not drawn
    # 1 m to the right at 10 m: beta f / 10 pixels right of the centre.
    dx_px = camera.pixels_per_mm * 35.0 * 1.0 / 10.0
    assert points["right"]["x"] == pytest.approx(0.5 + dx_px / camera.width_px, abs=1e-4)
    dof = depth_of_field(35.0, 4.0, 10.0, 0.03)
    assert view["dof"]["near_m"] == pytest.approx(dof.near_m, abs=1e-3)
    assert points["nose"]["sharp"] is (dof.near_m <= 10.0 <= dof.far_m)
    # The composition targets are the first sequence's (the man's nose, centred).
    assert view["composition"] == [{"target": "man", "point": "nose", "x": 0.5, "y": 0.5}]
    assert view["thirds"] == [1 / 3, 2 / 3]


def test_target_points_come_from_the_track_or_the_config_turned_by_its_heading() -> None:
    geometry = SCRIPT.target("man")
    track = TargetTrack("man", 1.0, PositionNed(5.0, 0.0, 0.0), velocity_ned_m_s=(1.0, 0.0, 0.0),
                        heading_rad=math.pi / 2)  # fmt: skip
    got = target_points_ned(track, geometry, 1.5)
    assert got is not None
    origin, heading, points = got
    assert origin.tolist() == [5.5, 0.0, 0.0]  # 0.5 s at 1 m/s
    assert heading == pytest.approx(math.pi / 2)
    # The configured nose is 0.10 m forward: facing east, forward is +east.
    assert points["nose"] == pytest.approx(np.array([5.5, 0.10, -1.65]))
    # Extrapolation stops after a second.
    far = target_points_ned(track, geometry, 100.0)
    assert far is not None and far[0].tolist() == [6.0, 0.0, 0.0]


def test_geometry_points_fill_only_the_missing_ones_turned_by_the_heading() -> None:
    geometry = TargetGeometry("box", 1.0, "object", (BodyPoint("a", (1.0, 0.0, -1.0)),
                                                    BodyPoint("b", (0.0, 2.0, 0.0))))  # fmt: skip
    measured = np.array([9.0, 9.0, 9.0])
    points = {"a": measured}
    origin = np.array([10.0, 20.0, 0.0])
    add_geometry_points(points, geometry, origin, math.pi / 2)
    assert points["a"] is measured  # what the track carried is kept
    # Facing east: right (+y FRD) is south, so b sits 2 m south of the origin.
    assert points["b"] == pytest.approx(np.array([8.0, 20.0, 0.0]))
    unknown: dict[str, FloatArray] = {}
    add_geometry_points(unknown, geometry, origin, None)  # no heading: facing north
    assert unknown["a"] == pytest.approx(np.array([11.0, 20.0, -1.0]))
    assert unknown["b"] == pytest.approx(np.array([10.0, 22.0, 0.0]))


def test_map_and_timeline() -> None:
    pose = camera_pose_at(plan(), 10.0)
    m = map_view(CONFIG, plan(), pose, [1.0, 2.0, -5.0], [])
    assert m["vehicle"] == [1.0, 2.0, -5.0]
    assert m["path"] == [[0.0, 0.0], [2.0, 0.0]]
    assert m["geofence_radius_m"] == CONFIG.safety.geofence_radius_m
    half = math.atan(CONFIG.camera.sensor_width_mm / (2 * 20.0))
    assert m["fov"]["half_angle_rad"] == pytest.approx(half, abs=1e-4)
    t = timeline_view(SCRIPT, 20.0)
    assert t["current"] == 1 and t["time_left_s"] == pytest.approx(10.0)
    assert timeline_view(SCRIPT, None)["current"] is None
    assert timeline_view(SCRIPT, 1e4)["finished"] is True
