"""The shot script at a time, given the predicted targets: references for every MPC step.

Pure: numbers in, :class:`~cinepilot.control.references.HorizonReference` out; no clock.

Per step ``k`` (script time ``tau_k``) the active sequence(s) are resolved into
:class:`ShotValues` with the targets and camera position predicted for that step
("distance" always means from the camera to the target's origin), then blended
(:mod:`cinepilot.shots.script` explains the timing):

- weights linearly, desired values along the smoothstep;
- the relative yaw along the shorter way round, pitch and roll as angles. Angles rather
  than a geodesic on SO(3): the geodesic between two level orientations of different
  yaw and pitch tilts the horizon mid-blend, which the MPC's roll term would then fight;
  blending the angles keeps the roll exactly as the director set it (normally 0);
- the near limit in metres and the far limit in inverse metres, so that a far limit at
  infinity (1/Df* = 0) blends continuously into a finite one, as the MPC penalises it;
- a term present on one side only keeps that side's desired value while its weight
  ramps from or to zero.

Physical floors: a near limit below :data:`MIN_NEAR_M` is raised to it and the far limit
is kept at least :data:`MIN_FOCUS_DEPTH_M` beyond the near one; they only bind when the
camera is closer to a target than the focus offsets reach.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from cinepilot.control.references import (
    FocusReference,
    HorizonReference,
    PointReference,
    StepReference,
    TargetReference,
)
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import (
    FloatArray,
    body_to_world,
    camera_rotation,
    desired_camera_rotation,
    heading_rotation,
    wrap_angle,
)
from cinepilot.estimation.types import TargetPrediction
from cinepilot.shots.errors import ShotReferenceError
from cinepilot.shots.script import (
    BlendPhase,
    DeepFocus,
    ExplicitFocus,
    FocusShot,
    RackFocus,
    RelativeFocus,
    ShotScript,
    ShotSequence,
    TargetShot,
)
from cinepilot.shots.targets import TargetGeometry

#: Lowest desired near limit, metres (below any lens's closest focus).
MIN_NEAR_M = 0.5
#: Least gap between the desired near and far limits, metres.
MIN_FOCUS_DEPTH_M = 0.1
#: Below this horizontal camera-target distance the bearing is undefined, metres.
_MIN_BEARING_DISTANCE_M = 1e-3
#: Step times of a prediction must match the horizon's to this, seconds.
_TIME_TOLERANCE_S = 1e-6


@dataclass(frozen=True)
class TargetAtStep:
    """A target's predicted state at one step: origin (NED, m), heading (rad), body points.

    ``body_points_ned_m`` holds the points the estimator predicted (name, NED position);
    other points come from the geometry's FRD offsets, the position and the heading.
    """

    geometry: TargetGeometry
    position_ned_m: FloatArray
    heading_rad: float
    body_points_ned_m: tuple[tuple[str, FloatArray], ...] = ()

    @property
    def target_id(self) -> str:
        return self.geometry.target_id

    def point_ned_m(self, name: str) -> FloatArray:
        for point_name, position in self.body_points_ned_m:
            if point_name == name:
                return position
        return np.asarray(
            body_to_world(
                heading_rotation(self.heading_rad),
                self.position_ned_m,
                self.geometry.offset_frd_m(name),
            ),
            dtype=float,
        )


@dataclass(frozen=True)
class PointValue:
    """A body point's desired normalised image position and its weight."""

    point_name: str
    x: float
    y: float
    weight: float


@dataclass(frozen=True)
class TargetValues:
    """Resolved desired values and weights for one target at one step.

    ``None``: the sequence does not control that quantity. ``rotation_rad`` is
    (relative yaw, pitch, roll) with an unset yaw already resolved to the bearing.
    """

    target_id: str
    points: tuple[PointValue, ...] = ()
    distance_m: float | None = None
    distance_weight: float = 0.0
    rotation_rad: tuple[float, float, float] | None = None
    rotation_weight: float = 0.0
    #: 1 when the yaw keeps the camera's side (resolved to the bearing), blended in [0, 1].
    keep_side: float = 0.0

    def point(self, name: str) -> PointValue | None:
        for p in self.points:
            if p.point_name == name:
                return p
        return None


@dataclass(frozen=True)
class FocusValues:
    """Desired near limit (m) and inverse far limit (1/m, 0: at infinity) with weights."""

    near_m: float
    inverse_far_per_m: float
    near_weight: float
    far_weight: float

    @property
    def far_m(self) -> float:
        return math.inf if self.inverse_far_per_m <= 0.0 else 1.0 / self.inverse_far_per_m


@dataclass(frozen=True)
class ShotValues:
    """Everything one step asks for, before conversion to MPC references."""

    focus: FocusValues | None = None
    targets: tuple[TargetValues, ...] = field(default_factory=tuple)

    def target(self, target_id: str) -> TargetValues | None:
        for t in self.targets:
            if t.target_id == target_id:
                return t
        return None


def _distance_m(camera_ned_m: FloatArray, state: TargetAtStep) -> float:
    return float(np.linalg.norm(state.position_ned_m - camera_ned_m))


def _bearing_relative_yaw(camera_ned_m: FloatArray, state: TargetAtStep) -> float:
    """Relative yaw that keeps the camera on its current side of the target."""
    d = state.position_ned_m - camera_ned_m
    if math.hypot(float(d[0]), float(d[1])) < _MIN_BEARING_DISTANCE_M:
        # Straight above or below: no side to keep, so film from the front.
        return math.pi
    bearing = math.atan2(float(d[1]), float(d[0]))
    return float(wrap_angle(bearing - state.heading_rad))


def _focus_limits(
    shot: FocusShot, time_s: float, distances: dict[str, float]
) -> tuple[float, float] | None:
    """(near m, far m) of a focus objective, or None when a target it needs is missing."""
    o = shot.objective
    if isinstance(o, ExplicitFocus):
        return o.near_m, o.far_m
    if isinstance(o, RelativeFocus):
        if o.target_id not in distances:
            return None
        d = distances[o.target_id]
        return d + o.near_offset_m, d + o.far_offset_m
    if isinstance(o, DeepFocus):
        seen = [distances[t] for t in o.target_ids if t in distances]
        if not seen:
            return None
        return min(seen) - o.near_margin_m, math.inf
    if isinstance(o, RackFocus):
        if o.from_target_id not in distances or o.to_target_id not in distances:
            return None
        s = o.progress(time_s)
        d = (1.0 - s) * distances[o.from_target_id] + s * distances[o.to_target_id]
        return d + o.near_offset_m, d + o.far_offset_m
    raise ShotReferenceError(f"unknown focus objective {o!r}")


def _focus_values(
    shot: FocusShot, time_s: float, distances: dict[str, float]
) -> FocusValues | None:
    limits = _focus_limits(shot, time_s, distances)
    if limits is None:
        return None
    near, far = limits
    near = max(near, MIN_NEAR_M)
    inverse_far = 0.0 if math.isinf(far) else 1.0 / max(far, near + MIN_FOCUS_DEPTH_M)
    return FocusValues(near, inverse_far, shot.near_weight, shot.far_weight)


def _target_values(
    shot: TargetShot, time_s: float, state: TargetAtStep, camera_ned_m: FloatArray
) -> TargetValues:
    rotation: tuple[float, float, float] | None = None
    if shot.rotation_active:
        yaw = shot.relative_yaw_rad
        rotation = (
            _bearing_relative_yaw(camera_ned_m, state) if yaw is None else float(wrap_angle(yaw)),
            shot.relative_pitch_rad or 0.0,
            shot.relative_roll_rad or 0.0,
        )
    return TargetValues(
        target_id=shot.target_id,
        points=tuple(PointValue(p.point_name, p.x, p.y, shot.image_weight) for p in shot.points),
        distance_m=shot.desired_distance_m(time_s),
        distance_weight=shot.distance_weight if shot.distance_m is not None else 0.0,
        rotation_rad=rotation,
        rotation_weight=shot.rotation_weight if rotation is not None else 0.0,
        keep_side=1.0 if rotation is not None and shot.relative_yaw_rad is None else 0.0,
    )


def sequence_values(
    sequence: ShotSequence,
    sequence_time_s: float,
    scene: Sequence[TargetAtStep],
    camera_ned_m: FloatArray,
) -> ShotValues:
    """One sequence's desired values at ``sequence_time_s`` (seconds since it started)."""
    states = {s.target_id: s for s in scene}
    distances = {tid: _distance_m(camera_ned_m, s) for tid, s in states.items()}
    focus = None
    if sequence.focus is not None:
        focus = _focus_values(sequence.focus, sequence_time_s, distances)
    targets = tuple(
        _target_values(shot, sequence_time_s, states[shot.target_id], camera_ned_m)
        for shot in sequence.targets
        if shot.target_id in states
    )
    return ShotValues(focus=focus, targets=targets)


def _lerp(a: float, b: float, alpha: float) -> float:
    return a + (b - a) * alpha


def _blend_value(a: float | None, b: float | None, alpha: float) -> float | None:
    if a is None:
        return b
    if b is None:
        return a
    return _lerp(a, b, alpha)


def _blend_focus(
    a: FocusValues | None, b: FocusValues | None, wa: float, va: float
) -> FocusValues | None:
    if a is None:
        # Focus starts being controlled: the new limits, weights ramping in.
        return None if b is None else _scaled(b, wa)
    if b is None:
        return _scaled(a, 1.0 - wa)
    return FocusValues(
        near_m=_lerp(a.near_m, b.near_m, va),
        inverse_far_per_m=_lerp(a.inverse_far_per_m, b.inverse_far_per_m, va),
        near_weight=_lerp(a.near_weight, b.near_weight, wa),
        far_weight=_lerp(a.far_weight, b.far_weight, wa),
    )


def _scaled(focus: FocusValues, scale: float) -> FocusValues:
    return FocusValues(
        focus.near_m, focus.inverse_far_per_m, focus.near_weight * scale, focus.far_weight * scale
    )


def _blend_rotation(
    a: tuple[float, float, float] | None, b: tuple[float, float, float] | None, va: float
) -> tuple[float, float, float] | None:
    if a is None:
        return b
    if b is None:
        return a
    yaw = float(wrap_angle(a[0] + va * float(wrap_angle(b[0] - a[0]))))
    return yaw, _lerp(a[1], b[1], va), _lerp(a[2], b[2], va)


def _blend_target(
    target_id: str, a: TargetValues | None, b: TargetValues | None, wa: float, va: float
) -> TargetValues:
    empty = TargetValues(target_id)
    a = a or empty
    b = b or empty
    names = [p.point_name for p in a.points]
    names += [p.point_name for p in b.points if p.point_name not in names]
    points = []
    for name in names:
        pa, pb = a.point(name), b.point(name)
        x = _blend_value(pa.x if pa else None, pb.x if pb else None, va)
        y = _blend_value(pa.y if pa else None, pb.y if pb else None, va)
        weight = _lerp(pa.weight if pa else 0.0, pb.weight if pb else 0.0, wa)
        if x is not None and y is not None:
            points.append(PointValue(name, x, y, weight))
    return TargetValues(
        target_id=target_id,
        points=tuple(points),
        distance_m=_blend_value(a.distance_m, b.distance_m, va),
        distance_weight=_lerp(a.distance_weight, b.distance_weight, wa),
        rotation_rad=_blend_rotation(a.rotation_rad, b.rotation_rad, va),
        rotation_weight=_lerp(a.rotation_weight, b.rotation_weight, wa),
        keep_side=_lerp(a.keep_side, b.keep_side, va),
    )


def blend_values(previous: ShotValues, current: ShotValues, phase: BlendPhase) -> ShotValues:
    """``previous`` turning into ``current`` at the phase's alphas (1: ``current`` only)."""
    wa, va = phase.weight_alpha, phase.value_alpha
    ids = [t.target_id for t in previous.targets]
    ids += [t.target_id for t in current.targets if t.target_id not in ids]
    return ShotValues(
        focus=_blend_focus(previous.focus, current.focus, wa, va),
        targets=tuple(
            _blend_target(tid, previous.target(tid), current.target(tid), wa, va) for tid in ids
        ),
    )


def shot_values_at(
    script: ShotScript,
    script_time_s: float,
    scene: Sequence[TargetAtStep],
    camera_ned_m: ArrayLike,
) -> ShotValues:
    """The blended desired values and weights at one script time."""
    cam = np.asarray(camera_ned_m, dtype=float).reshape(3)
    phase = script.phase_at(script_time_s)
    current = sequence_values(phase.current, phase.current_time_s, scene, cam)
    if phase.previous is None:
        return current
    previous = sequence_values(phase.previous, phase.previous_time_s, scene, cam)
    return blend_values(previous, current, phase)


def _desired_rotation(heading_rad: float, rotation_rad: tuple[float, float, float]) -> FloatArray:
    yaw, pitch, roll = rotation_rad
    if roll == 0.0:
        return desired_camera_rotation(heading_rad, yaw, pitch)
    # A rolled (Dutch) angle: the same construction with the roll about the optical axis.
    return np.asarray(camera_rotation(roll, pitch, heading_rad + yaw), dtype=float)


def _framing_yaw_offset_rad(
    tv: TargetValues, camera: CameraModel, focal_length_mm: float | None
) -> float:
    """Yaw by which the camera looks past a target so that it sits at its desired column.

    Without it, a "keep your side" rotation objective (the camera looking straight at the
    target) fights a rule-of-thirds composition of the same target.
    """
    if focal_length_mm is None or not tv.points:
        return 0.0
    weights = [pv.weight for pv in tv.points]
    if sum(weights) <= 0.0:
        return 0.0
    u = sum(pv.weight * pv.x for pv in tv.points) / sum(weights) * camera.width_px
    fx = camera.pixels_per_mm * focal_length_mm
    return math.atan((u - camera.principal_point_px[0]) / fx)


def to_step_reference(
    values: ShotValues,
    scene: Sequence[TargetAtStep],
    camera_ned_m: ArrayLike,
    camera: CameraModel,
    focal_length_mm: float | None = None,
) -> StepReference:
    """Convert resolved values to the MPC's step reference (pixels, rotation matrices).

    Every target of the scene gets a :class:`TargetReference` (the MPC keeps its minimum
    distance to all of them); image points with zero weight are left out. With the lens's
    ``focal_length_mm``, a target whose side is kept (no yaw given) is looked at past its
    desired column, so the rotation and composition objectives agree.
    """
    cam = np.asarray(camera_ned_m, dtype=float).reshape(3)
    targets: list[TargetReference] = []
    points: list[PointReference] = []
    for state in scene:
        tv = values.target(state.target_id) or TargetValues(state.target_id)
        rotation = tv.rotation_rad or (_bearing_relative_yaw(cam, state), 0.0, 0.0)
        if tv.keep_side > 0.0:
            offset = tv.keep_side * _framing_yaw_offset_rad(tv, camera, focal_length_mm)
            rotation = (float(wrap_angle(rotation[0] - offset)), rotation[1], rotation[2])
        targets.append(
            TargetReference(
                target_id=state.target_id,
                position_ned_m=np.array(state.position_ned_m, dtype=float),
                desired_distance_m=tv.distance_m if tv.distance_m is not None else 5.0,
                distance_weight=tv.distance_weight,
                desired_camera_rotation=_desired_rotation(state.heading_rad, rotation),
                rotation_weight=tv.rotation_weight,
            )
        )
        for pv in tv.points:
            if pv.weight <= 0.0:
                continue
            points.append(
                PointReference(
                    target_id=state.target_id,
                    point_name=pv.point_name,
                    position_ned_m=np.array(state.point_ned_m(pv.point_name), dtype=float),
                    desired_px=camera.normalised_to_pixels(pv.x, pv.y),
                    weight=pv.weight,
                )
            )
    focus = FocusReference()
    if values.focus is not None:
        fv = values.focus
        focus = FocusReference(fv.near_m, fv.far_m, fv.near_weight, fv.far_weight)
    return StepReference(targets=tuple(targets), points=tuple(points), focus=focus)


def _check_prediction(prediction: TargetPrediction, step_times_s: FloatArray) -> None:
    n = len(step_times_s)
    tid = prediction.target_id
    times = np.asarray(prediction.times_s, dtype=float).reshape(-1)
    if times.shape != (n,) or not np.allclose(
        times, step_times_s, rtol=0.0, atol=_TIME_TOLERANCE_S
    ):
        raise ShotReferenceError(
            f"prediction of {tid!r} is for times {times.tolist()}, the horizon steps are at "
            f"{step_times_s.tolist()}: predict the targets at the step times"
        )
    arrays = {
        "positions_ned_m": (np.asarray(prediction.positions_ned_m, dtype=float), (n, 3)),
        "heading_rad": (np.asarray(prediction.heading_rad, dtype=float).reshape(-1), (n,)),
    }
    for name, points in prediction.body_points_ned_m.items():
        arrays[f"body_points_ned_m[{name!r}]"] = (np.asarray(points, dtype=float), (n, 3))
    for name, (array, shape) in arrays.items():
        if array.shape != shape:
            raise ShotReferenceError(
                f"prediction of {tid!r}: {name} has shape {array.shape}, want {shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ShotReferenceError(f"prediction of {tid!r}: {name} is not finite")


def scene_at_step(
    script: ShotScript, predictions: Sequence[TargetPrediction], k: int
) -> tuple[TargetAtStep, ...]:
    """The targets of the script that have a prediction, at row ``k``, in script order."""
    by_id = {p.target_id: p for p in predictions}
    scene = []
    for geometry in script.targets:
        prediction = by_id.get(geometry.target_id)
        if prediction is None:
            continue
        scene.append(
            TargetAtStep(
                geometry=geometry,
                position_ned_m=np.asarray(prediction.positions_ned_m, dtype=float)[k],
                heading_rad=float(np.asarray(prediction.heading_rad, dtype=float).reshape(-1)[k]),
                body_points_ned_m=tuple(
                    (name, np.asarray(points, dtype=float)[k])
                    for name, points in prediction.body_points_ned_m.items()
                ),
            )
        )
    return tuple(scene)


def horizon_reference(
    script: ShotScript,
    *,
    script_start_s: float,
    step_times_s: ArrayLike,
    predictions: Iterable[TargetPrediction],
    camera_position_ned_m: ArrayLike,
    camera: CameraModel,
    predicted_camera_positions_ned_m: ArrayLike | None = None,
    focal_length_mm: float | None = None,
) -> HorizonReference:
    """What the MPC should achieve at each step x_1 .. x_N of its horizon.

    ``step_times_s`` are the times of the steps and ``script_start_s`` the time the script
    started, both on the caller's clock (seconds); every prediction must be at exactly the
    step times. Distances in focus references are measured from the camera: from
    ``predicted_camera_positions_ned_m[k]`` (N x 3, NED, m) when given (e.g. the previous
    plan), else from the current ``camera_position_ned_m``. Targets without a prediction
    get no references at that step (a focus that needs one is switched off). The lens's
    ``focal_length_mm``, when given, lets a side-keeping rotation objective agree with the
    target's desired column (see :func:`to_step_reference`).
    """
    times = np.asarray(step_times_s, dtype=float).reshape(-1)
    if times.size == 0 or not np.all(np.isfinite(times)):
        raise ShotReferenceError(f"step times must be finite and non-empty, got {times.tolist()}")
    if not math.isfinite(script_start_s):
        raise ShotReferenceError(f"script_start_s must be finite, got {script_start_s}")
    n = times.size
    current = np.asarray(camera_position_ned_m, dtype=float).reshape(-1)
    if current.shape != (3,) or not np.all(np.isfinite(current)):
        raise ShotReferenceError(
            f"camera position must be 3 finite numbers, got {current.tolist()}"
        )
    if predicted_camera_positions_ned_m is None:
        cameras = np.tile(current, (n, 1))
    else:
        cameras = np.asarray(predicted_camera_positions_ned_m, dtype=float)
        if cameras.shape != (n, 3) or not np.all(np.isfinite(cameras)):
            raise ShotReferenceError(
                f"predicted camera positions must be finite, shape {(n, 3)}; got {cameras.shape}"
            )
    known = {g.target_id for g in script.targets}
    used: list[TargetPrediction] = []
    for prediction in predictions:
        if prediction.target_id not in known:
            continue  # a track the script does not film: nothing to ask of it
        if any(p.target_id == prediction.target_id for p in used):
            raise ShotReferenceError(f"two predictions for target {prediction.target_id!r}")
        _check_prediction(prediction, times)
        used.append(prediction)
    steps = []
    for k in range(n):
        scene = scene_at_step(script, used, k)
        values = shot_values_at(script, float(times[k] - script_start_s), scene, cameras[k])
        steps.append(to_step_reference(values, scene, cameras[k], camera, focal_length_mm))
    shot_name = script.phase_at(float(times[0] - script_start_s)).current.name
    return HorizonReference(steps=tuple(steps), shot_name=shot_name)
