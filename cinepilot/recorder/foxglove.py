"""The flight as Foxglove's well-known schemas: 3D scene, transforms, plan, predicted frame.

Written into the flight log beside the JSON channels (protobuf, the schemas the
``foxglove-sdk`` package ships) and published live by the daemon's Foxglove WebSocket
(:mod:`cinepilot.daemon.foxglove_live`). Foxglove's 3D panel then shows the vehicle, the
camera frustum, the targets with their body points and minimum distance, the planned
path and the geofence; its image panel the predicted camera frame.

Channels (all timestamps on the daemon's clock, like the log time):

- ``/foxglove/tf`` (``foxglove.FrameTransforms``): ``local_enu`` -> ``vehicle`` (body,
  FLU) and ``local_enu`` -> ``camera`` (optical: x right, y down, z along the axis);
- ``/foxglove/scene`` (``foxglove.SceneUpdate``): entities ``vehicle``, ``frustum``
  (in ``camera``, out to the focus distance), ``plan``, ``geofence``, ``home`` and one
  ``target/<id>`` per target;
- ``/foxglove/plan`` (``foxglove.PosesInFrame``): the planned camera poses x_0..x_N;
- ``/foxglove/camera/calibration`` (``foxglove.CameraCalibration``): the pinhole model at
  the planned focal length, so the image lines up with the 3D scene;
- ``/foxglove/camera/image`` (``foxglove.CompressedImage``, PNG): the predicted frame,
  drawn from the tracks and the plan like the console's (thirds, composition targets,
  body points, depth of field), at a low rate.

Foxglove's 3D view is z-up, so the world frame is ``local_enu``: east, north, up of the
autopilot's local origin (the JSON channels stay in NED).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from foxglove import messages as fm

from cinepilot.console.view import CameraPose, TargetNow, frame_view
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray, rotation_to_quaternion, rpy_to_rotation
from cinepilot.recorder.mcap_log import EncodedSchema
from cinepilot.shots.script import ShotScript

WORLD = "local_enu"
VEHICLE = "vehicle"
CAMERA = "camera"

TRANSFORMS = "/foxglove/tf"
SCENE = "/foxglove/scene"
PLAN_POSES = "/foxglove/plan"
CALIBRATION = "/foxglove/camera/calibration"
IMAGE = "/foxglove/camera/image"

#: topic -> the SDK's message class (its schema is the channel's).
CHANNELS: Mapping[str, Any] = {
    TRANSFORMS: fm.FrameTransforms,
    SCENE: fm.SceneUpdate,
    PLAN_POSES: fm.PosesInFrame,
    CALIBRATION: fm.CameraCalibration,
    IMAGE: fm.CompressedImage,
}

#: ENU from NED (a proper rotation: swaps north/east, flips down).
R_ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FRD body axes to FLU (Foxglove's, ROS's body convention).
R_FRD_FROM_FLU = np.diag([1.0, -1.0, -1.0])


def encoded_channels() -> dict[str, EncodedSchema]:
    """The Foxglove channels for :class:`~cinepilot.recorder.mcap_log.FlightRecorder`."""
    out = {}
    for topic, cls in CHANNELS.items():
        schema = cls.get_schema()
        out[topic] = EncodedSchema(schema.name, schema.encoding, bytes(schema.data), "protobuf")
    return out


@dataclass(frozen=True)
class SceneInputs:
    """What one scene shows, in the daemon's numbers (NED metres, radians)."""

    stamp_s: float
    camera_model: CameraModel
    coc_mm: float
    geofence_radius_m: float
    min_target_distance_m: float
    vehicle_ned_m: FloatArray | None = None
    vehicle_rpy_rad: tuple[float, float, float] | None = None
    #: The camera now: the plan's, else the gimbal's from telemetry.
    camera: CameraPose | None = None
    #: The plan's camera positions (N+1, 3) and optical-to-NED rotations.
    plan_positions_ned_m: FloatArray | None = None
    plan_rotations: Sequence[FloatArray] = ()
    targets: Sequence[TargetNow] = field(default_factory=tuple)


def _time(stamp_s: float) -> fm.Timestamp:
    stamp = max(stamp_s, 0.0)
    sec = int(stamp)
    return fm.Timestamp(sec, min(round((stamp - sec) * 1e9), 999_999_999))


def _enu(p_ned: Sequence[float] | FloatArray) -> fm.Vector3:
    e = R_ENU_FROM_NED @ np.asarray(p_ned, dtype=float)
    return fm.Vector3(x=float(e[0]), y=float(e[1]), z=float(e[2]))


def _point(p_ned: Sequence[float] | FloatArray) -> fm.Point3:
    e = R_ENU_FROM_NED @ np.asarray(p_ned, dtype=float)
    return fm.Point3(x=float(e[0]), y=float(e[1]), z=float(e[2]))


def _quat(rotation_enu: FloatArray) -> fm.Quaternion:
    w, x, y, z = (float(c) for c in rotation_to_quaternion(rotation_enu))
    return fm.Quaternion(x=x, y=y, z=z, w=w)


def _pose(p_ned: Sequence[float] | FloatArray, rotation_enu: FloatArray | None = None) -> fm.Pose:
    q = fm.Quaternion(w=1.0) if rotation_enu is None else _quat(rotation_enu)
    v = _enu(p_ned)
    return fm.Pose(position=v, orientation=q)


def _color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def transforms(inp: SceneInputs) -> fm.FrameTransforms:
    """``local_enu`` -> ``vehicle`` and ``local_enu`` -> ``camera``, where known."""
    out = []
    ts = _time(inp.stamp_s)
    if inp.vehicle_ned_m is not None:
        r = np.eye(3)
        if inp.vehicle_rpy_rad is not None:
            r = R_ENU_FROM_NED @ np.asarray(rpy_to_rotation(*inp.vehicle_rpy_rad)) @ R_FRD_FROM_FLU
        out.append(
            fm.FrameTransform(
                timestamp=ts,
                parent_frame_id=WORLD,
                child_frame_id=VEHICLE,
                translation=_enu(inp.vehicle_ned_m),
                rotation=_quat(r),
            )
        )
    if inp.camera is not None:
        r = R_ENU_FROM_NED @ inp.camera.rotation
        out.append(
            fm.FrameTransform(
                timestamp=ts,
                parent_frame_id=WORLD,
                child_frame_id=CAMERA,
                translation=_enu(inp.camera.position_ned_m),
                rotation=_quat(r),
            )
        )
    return fm.FrameTransforms(transforms=out)


def _circle(center_ned: Sequence[float] | FloatArray, radius_m: float, n: int = 48) -> list[Any]:
    c = np.asarray(center_ned, dtype=float)
    return [
        _point(c + radius_m * np.array([math.cos(a), math.sin(a), 0.0]))
        for a in np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ]


def _frustum(inp: SceneInputs) -> fm.SceneEntity | None:
    cam = inp.camera
    if cam is None:
        return None
    m = inp.camera_model
    depth = min(max(cam.focus_distance_m, 1.0), 50.0)
    # Image corners on the plane at ``depth`` along the axis, in the optical frame.
    half_w = depth * m.sensor_width_mm / (2.0 * cam.focal_length_mm)
    half_h = depth * m.sensor_height_mm / (2.0 * cam.focal_length_mm)
    corners = [(-half_w, -half_h), (half_w, -half_h), (half_w, half_h), (-half_w, half_h)]
    origin = fm.Point3()
    pts: list[Any] = []
    for x, y in corners:
        pts += [origin, fm.Point3(x=x, y=y, z=depth)]
    for i in range(4):
        (x0, y0), (x1, y1) = corners[i], corners[(i + 1) % 4]
        pts += [fm.Point3(x=x0, y=y0, z=depth), fm.Point3(x=x1, y=y1, z=depth)]
    line = fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineList,
        thickness=0.04,
        points=pts,
        color=_color(1.0, 0.84, 0.31),
        pose=fm.Pose(position=fm.Vector3(), orientation=fm.Quaternion(w=1.0)),
    )
    return fm.SceneEntity(
        timestamp=_time(inp.stamp_s), frame_id=CAMERA, id="frustum", frame_locked=True, lines=[line]
    )


def _world_line(
    ts: fm.Timestamp,
    entity_id: str,
    kind: fm.LinePrimitiveLineType,
    thickness: float,
    points: list[fm.Point3],
    color: fm.Color,
) -> fm.SceneEntity:
    """One line primitive in the world frame, as its own entity."""
    identity = fm.Pose(position=fm.Vector3(), orientation=fm.Quaternion(w=1.0))
    line = fm.LinePrimitive(
        type=kind, thickness=thickness, pose=identity, points=points, color=color
    )
    return fm.SceneEntity(timestamp=ts, frame_id=WORLD, id=entity_id, lines=[line])


def scene(inp: SceneInputs) -> fm.SceneUpdate:
    """Vehicle, camera frustum, targets, planned path, geofence and home."""
    ts = _time(inp.stamp_s)
    entities = []
    identity = fm.Pose(position=fm.Vector3(), orientation=fm.Quaternion(w=1.0))
    entities.append(
        _world_line(
            ts, "geofence", fm.LinePrimitiveLineType.LineLoop, 0.08,
            _circle([0.0, 0.0, 0.0], inp.geofence_radius_m), _color(0.94, 0.33, 0.31),
        )
    )  # fmt: skip
    entities.append(
        fm.SceneEntity(
            timestamp=ts,
            frame_id=WORLD,
            id="home",
            cubes=[
                fm.CubePrimitive(
                    pose=_pose([0.0, 0.0, 0.0]),
                    size=fm.Vector3(x=0.4, y=0.4, z=0.05),
                    color=_color(1, 1, 1),
                )
            ],
        )
    )
    if inp.vehicle_ned_m is not None:
        entities.append(
            fm.SceneEntity(
                timestamp=ts,
                frame_id=VEHICLE,
                id="vehicle",
                frame_locked=True,
                cubes=[
                    fm.CubePrimitive(
                        pose=identity,
                        size=fm.Vector3(x=0.5, y=0.5, z=0.15),
                        color=_color(0.31, 0.76, 0.97),
                    )
                ],
            )
        )
    frustum = _frustum(inp)
    if frustum is not None:
        entities.append(frustum)
    if inp.plan_positions_ned_m is not None and len(inp.plan_positions_ned_m):
        entities.append(
            _world_line(
                ts, "plan", fm.LinePrimitiveLineType.LineStrip, 0.06,
                [_point(p) for p in inp.plan_positions_ned_m], _color(0.31, 0.76, 0.97),
            )
        )  # fmt: skip
    for t in inp.targets:
        spheres = [
            fm.SpherePrimitive(
                pose=_pose(p),
                size=fm.Vector3(x=0.12, y=0.12, z=0.12),
                color=_color(0.4, 0.73, 0.42),
            )
            for p in t.points_ned_m.values()
        ]
        ground = np.asarray(t.origin_ned_m, dtype=float)
        text = fm.TextPrimitive(
            pose=_pose(ground + np.array([0.0, 0.0, -2.1])),
            billboard=True,
            font_size=14.0,
            scale_invariant=True,
            text=t.target_id,
            color=_color(1, 0.72, 0.3),
        )
        ring = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineLoop,
            thickness=0.04,
            pose=identity,
            color=_color(1, 0.72, 0.3),
            points=_circle(ground, inp.min_target_distance_m),
        )
        arrows = []
        if t.heading_rad is not None:
            # Arrow along +x of its pose: the heading, turned into ENU.
            r = R_ENU_FROM_NED @ np.asarray(rpy_to_rotation(0.0, 0.0, t.heading_rad))
            arrows.append(
                fm.ArrowPrimitive(
                    pose=fm.Pose(position=_enu(ground), orientation=_quat(r @ R_FRD_FROM_FLU)),
                    shaft_length=0.6,
                    shaft_diameter=0.05,
                    head_length=0.2,
                    head_diameter=0.15,
                    color=_color(1, 0.72, 0.3),
                )
            )
        entities.append(
            fm.SceneEntity(
                timestamp=ts,
                frame_id=WORLD,
                id=f"target/{t.target_id}",
                spheres=spheres,
                texts=[text],
                lines=[ring],
                arrows=arrows,
            )
        )
    return fm.SceneUpdate(entities=entities)


def plan_poses(inp: SceneInputs) -> fm.PosesInFrame:
    """The planned camera poses x_0..x_N (optical frame orientation, in ``local_enu``)."""
    poses = []
    if inp.plan_positions_ned_m is not None:
        for p, r in zip(inp.plan_positions_ned_m, inp.plan_rotations, strict=False):
            poses.append(_pose(p, R_ENU_FROM_NED @ np.asarray(r)))
    return fm.PosesInFrame(timestamp=_time(inp.stamp_s), frame_id=WORLD, poses=poses)


def calibration(inp: SceneInputs, scale: float = 1.0) -> fm.CameraCalibration | None:
    """The pinhole model of the image channel (``scale`` of the sensor's pixels)."""
    if inp.camera is None:
        return None
    m = inp.camera_model
    fx = m.pixels_per_mm * inp.camera.focal_length_mm * scale
    w, h = round(m.width_px * scale), round(m.height_px * scale)
    cx, cy = w / 2.0, h / 2.0
    return fm.CameraCalibration(
        timestamp=_time(inp.stamp_s),
        frame_id=CAMERA,
        width=w,
        height=h,
        distortion_model="plumb_bob",
        D=[0.0] * 5,
        K=[fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[fx, 0.0, cx, 0.0, 0.0, fx, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )


def frame_png(
    inp: SceneInputs, script: ShotScript, script_time_s: float | None, scale: float = 0.5
) -> bytes:
    """The predicted frame as a PNG (``scale`` of the sensor's pixels): thirds, composition
    targets, each target's body points (green sharp, grey soft) and the depth of field."""
    from PIL import Image, ImageDraw

    m = inp.camera_model
    w, h = round(m.width_px * scale), round(m.height_px * scale)
    view = frame_view(m, script, script_time_s, inp.camera, inp.targets, inp.coc_mm)
    img = Image.new("RGB", (w, h), (42, 47, 54))
    d = ImageDraw.Draw(img)
    for t in (1 / 3, 2 / 3):
        d.line([(t * w, 0), (t * w, h)], fill=(86, 96, 107))
        d.line([(0, t * h), (w, t * h)], fill=(86, 96, 107))
    for c in view["composition"]:
        x, y = c["x"] * w, c["y"] * h
        d.ellipse([x - 6, y - 6, x + 6, y + 6], outline=(255, 213, 79))
        d.text((x + 8, y - 12), f"{c['target']}.{c['point']}", fill=(255, 213, 79))
    for t in view["targets"]:
        pts = sorted((p for p in t["points"] if p["x"] is not None), key=lambda p: p["y"])
        if len(pts) > 1:
            d.line([(p["x"] * w, p["y"] * h) for p in pts], fill=(144, 202, 249), width=2)
        for p in pts:
            x, y = p["x"] * w, p["y"] * h
            fill = (120, 144, 156) if p["sharp"] is False else (102, 187, 106)
            d.ellipse([x - 3, y - 3, x + 3, y + 3], fill=fill)
        if pts:
            d.text(
                (pts[0]["x"] * w + 6, pts[0]["y"] * h),
                f"{t['id']} {t['distance_m']} m",
                fill=(227, 242, 253),
            )
    dof = view["dof"]
    cam = view["camera"]
    if cam is None:
        d.text((10, 10), "no plan yet", fill=(200, 200, 200))
    else:
        far = "inf" if dof is None or dof["far_m"] is None else f"{dof['far_m']:.1f}"
        near = "-" if dof is None else f"{dof['near_m']:.1f}"
        d.text(
            (8, h - 16),
            f"f {cam['focal_length_mm']:.0f} mm  f/{cam['f_number']:.1f}  sharp {near}-{far} m",
            fill=(230, 230, 230),
        )
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False, compress_level=1)
    return buf.getvalue()


def image(inp: SceneInputs, png: bytes) -> fm.CompressedImage:
    return fm.CompressedImage(timestamp=_time(inp.stamp_s), frame_id=CAMERA, data=png, format="png")


__all__ = [
    "CALIBRATION",
    "CAMERA",
    "CHANNELS",
    "IMAGE",
    "PLAN_POSES",
    "SCENE",
    "TRANSFORMS",
    "VEHICLE",
    "WORLD",
    "SceneInputs",
    "calibration",
    "encoded_channels",
    "frame_png",
    "image",
    "plan_poses",
    "scene",
    "transforms",
]
