"""What the console draws, computed from the tracks, the plan and the shot script.

Pure functions of numbers (no I/O, no clock): the page gets plain JSON and only draws.

- :func:`camera_pose_at`: the plan's camera (position, gimbal angles, lens) at a time,
  interpolated between horizon nodes;
- :func:`target_points_ned`: a target's body points in local NED at a time, from its
  latest track (its own body points if it carried any, else the config's offsets turned
  by its heading), extrapolated with its velocity for at most a second;
- :func:`frame_view`: the predicted camera frame: every body point projected with the
  same pinhole model as the MPC, the composition targets of the active sequence, the
  depth of field (near and far limits of the planned lens) and each target's depth;
- :func:`map_view`: the top-down map in north/east metres: home, geofence, vehicle,
  targets, planned path, camera field of view;
- :func:`timeline_view`: the sequences, the current one and the time left in it.

Image positions are normalised (0..1 from the top-left corner), as in the shot script.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cinepilot.config.model import CinepilotConfig
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import (
    FloatArray,
    body_to_world,
    camera_rotation,
    heading_rotation,
    quaternion_to_rpy,
    world_to_camera,
)
from cinepilot.core.optics import OpticsError, depth_of_field, field_of_view_rad
from cinepilot.messages.targets import PositionNed, TargetTrack
from cinepilot.shots.script import ShotScript
from cinepilot.shots.targets import TargetGeometry

#: Tracks are extrapolated with their velocity for at most this long, seconds.
MAX_EXTRAPOLATION_S = 1.0
#: Points closer to the camera than this along its axis are not drawn, metres.
MIN_DEPTH_M = 0.1


@dataclass(frozen=True)
class CameraPose:
    """The camera of a plan at one time: NED position [m], gimbal angles [rad], lens."""

    position_ned_m: FloatArray
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    focal_length_mm: float
    focus_distance_m: float
    f_number: float

    @property
    def rotation(self) -> FloatArray:
        """Optical-to-NED rotation."""
        return np.asarray(camera_rotation(self.roll_rad, self.pitch_rad, self.yaw_rad))


def _series(plan: Mapping[str, Any], key: str) -> list[Any] | None:
    value = plan.get(key)
    return value if isinstance(value, list) and value else None


def camera_pose_at(plan: Mapping[str, Any], t_s: float) -> CameraPose | None:
    """The plan's camera at daemon time ``t_s``, clamped to its horizon; None if unusable."""
    stamp, dt = plan.get("stamp_s"), plan.get("dt_s")
    pos = _series(plan, "position_ned_m")
    rpy = _series(plan, "camera_rpy_rad")
    focal = _series(plan, "focal_length_mm")
    focus = _series(plan, "focus_distance_m")
    aperture = _series(plan, "f_number")
    if not isinstance(stamp, int | float) or not isinstance(dt, int | float) or dt <= 0:
        return None
    if pos is None or rpy is None or focal is None or focus is None or aperture is None:
        return None
    n = min(len(pos), len(rpy), len(focal), len(focus), len(aperture))
    try:
        p = np.array(pos[:n], dtype=float)
        a = np.array(rpy[:n], dtype=float)
        lens = np.array([focal[:n], focus[:n], aperture[:n]], dtype=float)
    except (TypeError, ValueError):
        return None
    if (
        p.shape != (n, 3)
        or a.shape != (n, 3)
        or not (np.all(np.isfinite(p)) and np.all(np.isfinite(a)) and np.all(np.isfinite(lens)))
    ):
        return None
    x = min(max((t_s - float(stamp)) / float(dt), 0.0), n - 1.0)
    k = min(int(x), n - 2) if n > 1 else 0
    w = x - k if n > 1 else 0.0
    j = min(k + 1, n - 1)
    # Angles interpolate along the short way round.
    d_angle = (a[j] - a[k] + math.pi) % (2 * math.pi) - math.pi
    angles = a[k] + w * d_angle
    lens_now = lens[:, k] + w * (lens[:, j] - lens[:, k])
    return CameraPose(
        position_ned_m=p[k] + w * (p[j] - p[k]),
        roll_rad=float(angles[0]),
        pitch_rad=float(angles[1]),
        yaw_rad=float(angles[2]),
        focal_length_mm=float(lens_now[0]),
        focus_distance_m=float(lens_now[1]),
        f_number=float(lens_now[2]),
    )


def track_heading_rad(track: TargetTrack) -> float | None:
    if track.heading_rad is not None:
        return float(track.heading_rad)
    if track.orientation_wxyz is not None:
        return float(quaternion_to_rpy(track.orientation_wxyz)[2])
    return None


def target_points_ned(
    track: TargetTrack, geometry: TargetGeometry | None, t_s: float
) -> tuple[FloatArray, float | None, dict[str, FloatArray]] | None:
    """(origin, heading, {point name: NED position}) of a target at ``t_s``.

    Only tracks in the local NED frame are drawn (WGS84 ones need the autopilot's origin,
    which the ground does not get); None for those.
    """
    if not isinstance(track.position, PositionNed):
        return None
    dt = min(max(t_s - track.stamp_s, 0.0), MAX_EXTRAPOLATION_S)
    shift = np.zeros(3) if track.velocity_ned_m_s is None else dt * np.array(track.velocity_ned_m_s)
    origin = np.array(track.position.as_array(), dtype=float) + shift
    heading = track_heading_rad(track)
    points: dict[str, FloatArray] = {}
    for name, pos in track.body_points.items():
        if isinstance(pos, PositionNed):
            points[name] = np.array(pos.as_array(), dtype=float) + shift
    if geometry is not None:
        add_geometry_points(points, geometry, origin, heading)
    return origin, heading, points


def add_geometry_points(
    points: dict[str, FloatArray],
    geometry: TargetGeometry,
    origin_ned_m: FloatArray,
    heading_rad: float | None,
) -> None:
    """Fill in, in place, the body points of ``geometry`` that ``points`` lacks.

    Each is the config's body offset turned by the heading (0 where none is known) and
    placed at the origin; points the track carried itself are kept, as they were measured.
    """
    turn = heading_rotation(heading_rad if heading_rad is not None else 0.0)
    for name in geometry.point_names():
        if name not in points:
            points[name] = np.asarray(
                body_to_world(turn, origin_ned_m, geometry.offset_frd_m(name)), dtype=float
            )


@dataclass(frozen=True)
class TargetNow:
    target_id: str
    origin_ned_m: FloatArray
    heading_rad: float | None
    points_ned_m: Mapping[str, FloatArray]
    age_s: float


def _r(v: float, digits: int = 4) -> float | None:
    return round(float(v), digits) if math.isfinite(v) else None


def frame_view(
    camera: CameraModel,
    script: ShotScript,
    script_time_s: float | None,
    pose: CameraPose | None,
    targets: Sequence[TargetNow],
    coc_mm: float,
) -> dict[str, Any]:
    """The predicted frame: projected points, composition targets, depth of field."""
    out: dict[str, Any] = {
        "width_px": camera.width_px,
        "height_px": camera.height_px,
        "thirds": [1 / 3, 2 / 3],
        "camera": None,
        "targets": [],
        "composition": [],
        "dof": None,
    }
    seq = script.sequences[script.index_at(script_time_s)] if script_time_s is not None else None
    if seq is None:
        seq = script.sequences[0]
    for shot in seq.targets:
        for p in shot.points:
            out["composition"].append(
                {"target": shot.target_id, "point": p.point_name, "x": p.x, "y": p.y}
            )
    if pose is None:
        return out
    out["camera"] = {
        "position_ned_m": [_r(v, 3) for v in pose.position_ned_m],
        "roll_rad": _r(pose.roll_rad), "pitch_rad": _r(pose.pitch_rad),
        "yaw_rad": _r(pose.yaw_rad), "focal_length_mm": _r(pose.focal_length_mm, 2),
        "focus_distance_m": _r(pose.focus_distance_m, 3), "f_number": _r(pose.f_number, 2),
    }  # fmt: skip
    near = far = math.nan
    try:
        dof = depth_of_field(pose.focal_length_mm, pose.f_number, pose.focus_distance_m, coc_mm)
        near, far = dof.near_m, dof.far_m
        out["dof"] = {"near_m": _r(near, 3), "far_m": None if math.isinf(far) else _r(far, 3),
                      "focus_m": _r(pose.focus_distance_m, 3)}  # fmt: skip
    except OpticsError:
        pass
    rotation = pose.rotation
    fx = camera.pixels_per_mm * pose.focal_length_mm
    cu, cv = camera.principal_point_px
    for t in targets:
        drawn = []
        for name, world in t.points_ned_m.items():
            c = np.asarray(world_to_camera(rotation, pose.position_ned_m, world), dtype=float)
            if c[2] < MIN_DEPTH_M:
                continue
            u = (fx * c[0] / c[2] + cu) / camera.width_px
            v = (fx * c[1] / c[2] + cv) / camera.height_px
            sharp = bool(near <= c[2] <= far) if math.isfinite(near) else None
            drawn.append({"point": name, "x": _r(u), "y": _r(v), "depth_m": _r(c[2], 3),
                          "sharp": sharp})  # fmt: skip
        origin_c = np.asarray(
            world_to_camera(rotation, pose.position_ned_m, t.origin_ned_m), dtype=float
        )
        out["targets"].append({
            "id": t.target_id, "points": drawn, "depth_m": _r(origin_c[2], 3),
            "distance_m": _r(float(np.linalg.norm(origin_c)), 3),
        })  # fmt: skip
    return out


def map_view(
    config: CinepilotConfig,
    plan: Mapping[str, Any] | None,
    pose: CameraPose | None,
    vehicle_ned_m: Sequence[float] | None,
    targets: Sequence[TargetNow],
) -> dict[str, Any]:
    """The top-down map in metres north/east of home (the local NED origin)."""
    path: list[list[float | None]] = []
    series = _series(plan, "position_ned_m") if plan is not None else None
    for p in series or []:
        if isinstance(p, list) and len(p) == 3 and all(isinstance(v, int | float) for v in p):
            path.append([_r(p[0], 3), _r(p[1], 3)])
    vehicle = None
    if vehicle_ned_m is not None and len(vehicle_ned_m) == 3:
        vehicle = [_r(vehicle_ned_m[0], 3), _r(vehicle_ned_m[1], 3), _r(vehicle_ned_m[2], 3)]
    elif pose is not None:
        vehicle = [_r(v, 3) for v in pose.position_ned_m]
    fov = None
    if pose is not None:
        half = float(field_of_view_rad(pose.focal_length_mm, config.camera.sensor_width_mm)) / 2
        fov = {"origin": [_r(pose.position_ned_m[0], 3), _r(pose.position_ned_m[1], 3)],
               "yaw_rad": _r(pose.yaw_rad), "half_angle_rad": _r(half),
               "range_m": _r(min(max(pose.focus_distance_m * 1.5, 5.0), 60.0), 2)}  # fmt: skip
    return {
        "home": [0.0, 0.0],
        "geofence_radius_m": config.safety.geofence_radius_m,
        "min_target_distance_m": config.safety.min_target_distance_m,
        "vehicle": vehicle,
        "path": path,
        "fov": fov,
        "targets": [
            {
                "id": t.target_id,
                "north_m": _r(t.origin_ned_m[0], 3),
                "east_m": _r(t.origin_ned_m[1], 3),
                "heading_rad": None if t.heading_rad is None else _r(t.heading_rad),
                "age_s": _r(t.age_s, 2),
            }
            for t in targets
        ],
    }


def timeline_view(script: ShotScript, script_time_s: float | None) -> dict[str, Any]:
    """The sequences, which one is active and how long it has left (None: not started)."""
    seqs = [
        {"name": s.name, "start_s": s.start_s, "end_s": None if math.isinf(s.end_s) else s.end_s}
        for s in script.sequences
    ]
    current = left = None
    if script_time_s is not None:
        current = script.index_at(script_time_s)
        end = script.sequences[current].end_s
        left = None if math.isinf(end) else max(end - script_time_s, 0.0)
        if script.finished(script_time_s):
            left = 0.0
    return {
        "name": script.name,
        "sequences": seqs,
        "current": current,
        "script_time_s": None if script_time_s is None else _r(script_time_s, 2),
        "time_left_s": None if left is None else _r(left, 2),
        "finished": script_time_s is not None and script.finished(script_time_s),
        "end_s": None if math.isinf(script.end_s) else script.end_s,
    }


__all__ = [
    "CameraPose",
    "TargetNow",
    "camera_pose_at",
    "frame_view",
    "map_view",
    "target_points_ned",
    "timeline_view",
    "track_heading_rad",
]
