"""Per-sequence metrics of a flight, against the ground truth (issue 5's definitions).

Errors are taken over the second half of the sequence (after the transition); the image
error over the points the sequence controls; ``None`` where a term is inactive. The
desired values are the shot script's, evaluated on the true scene and the true camera.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from cinepilot.core import optics
from cinepilot.core.camera import CameraModel, project
from cinepilot.evaluation.offline import FlightLog, TickRecord


@dataclass(frozen=True)
class SequenceMetrics:
    focus_near_rmse_m: float | None
    focus_far_rmse_m: float | None
    image_rmse_px: float | None
    rotation_error_final: float | None
    distance_rmse_m: float | None
    min_target_distance_m: float
    track_rmse_m: float | None
    raw_track_rmse_m: float | None
    solve_p99_ms: float | None
    solve_failures: int

    def as_dict(self) -> dict[str, float | int | None]:
        return {k: (None if v is None else (round(v, 4) if isinstance(v, float) else v))
                for k, v in asdict(self).items()}  # fmt: skip


def _rms(values: list[float]) -> float | None:
    return float(math.sqrt(np.mean(np.square(values)))) if values else None


#: A far limit at infinity is compared as this many metres (beyond any scene).
FAR_CAP_M = 1000.0


def _far(value: float) -> float:
    return min(value, FAR_CAP_M)


def dof_of(tick: TickRecord, camera: CameraModel) -> optics.DepthOfField:
    return optics.depth_of_field(
        tick.focal_length_mm, tick.f_number, tick.focus_distance_m, camera.coc_mm
    )


def image_errors_px(tick: TickRecord, camera: CameraModel) -> list[float]:
    """Pixel error norms of every controlled point (weight > 0), true camera and scene."""
    out = []
    for pr in tick.true_reference.points:
        if pr.weight <= 0.0:
            continue
        uv = project(camera, tick.camera_rotation, tick.camera_ned_m, pr.position_ned_m,
                     tick.focal_length_mm)  # fmt: skip
        out.append(float(np.hypot(uv[0] - pr.desired_px[0], uv[1] - pr.desired_px[1])))
    return out


def j_image(tick: TickRecord, camera: CameraModel) -> float:
    """The paper's J_im at this tick: sum of w * |im - im*|^2 over controlled points."""
    total = 0.0
    for pr in tick.true_reference.points:
        if pr.weight <= 0.0:
            continue
        uv = project(camera, tick.camera_rotation, tick.camera_ned_m, pr.position_ned_m,
                     tick.focal_length_mm)  # fmt: skip
        total += pr.weight * float(
            (uv[0] - pr.desired_px[0]) ** 2 + (uv[1] - pr.desired_px[1]) ** 2
        )
    return total


def rotation_errors(tick: TickRecord) -> list[float]:
    """||R - R_t R*^T||_F = ||R_dt^T - R*||_F for every target whose rotation is controlled."""
    return [
        float(np.linalg.norm(tick.camera_rotation - tr.desired_camera_rotation))
        for tr in tick.true_reference.targets
        if tr.rotation_weight > 0.0
    ]


def sequence_metrics(
    log: FlightLog, camera: CameraModel, start_s: float, end_s: float
) -> SequenceMetrics:
    """Metrics of ``log`` over the second half of the sequence [start_s, end_s)."""
    half = start_s + 0.5 * (end_s - start_s)
    window = [t for t in log.ticks if half <= t.t_s < end_s]
    whole = [t for t in log.ticks if start_s <= t.t_s < end_s]
    near_err, far_err, img_err, dist_err, trk, raw = [], [], [], [], [], []
    for tick in window:
        fr = tick.true_reference.focus
        dof = dof_of(tick, camera)
        if fr.near_weight > 0.0:
            near_err.append(dof.near_m - fr.near_m)
        if fr.far_weight > 0.0:
            far_err.append(_far(dof.far_m) - _far(fr.far_m))
        img_err += image_errors_px(tick, camera)
        for tr in tick.true_reference.targets:
            if tr.distance_weight > 0.0:
                d = float(np.linalg.norm(tick.camera_ned_m - tr.position_ned_m))
                dist_err.append(d - tr.desired_distance_m)
        for tid, truth in tick.truth.items():
            p = np.asarray(truth.position_ned_m)
            if tid in tick.estimates_ned_m:
                trk.append(float(np.linalg.norm(tick.estimates_ned_m[tid] - p)))
            if tid in tick.raw_ned_m:
                raw.append(float(np.linalg.norm(tick.raw_ned_m[tid] - p)))
    final = rotation_errors(whole[-1]) if whole else []
    dmin = min(
        (float(np.linalg.norm(t.camera_ned_m - np.asarray(p.position_ned_m)))
         for t in whole for p in t.truth.values()),
        default=math.inf,
    )  # fmt: skip
    solves = [t.solve_ms for t in whole if t.solve_ms is not None]
    return SequenceMetrics(
        focus_near_rmse_m=_rms(near_err),
        focus_far_rmse_m=_rms(far_err),
        image_rmse_px=_rms(img_err),
        rotation_error_final=max(final) if final else None,
        distance_rmse_m=_rms(dist_err),
        min_target_distance_m=dmin,
        track_rmse_m=_rms(trk),
        raw_track_rmse_m=_rms(raw),
        solve_p99_ms=float(np.percentile(solves, 99)) if solves else None,
        solve_failures=sum(1 for t in whole if t.failed),
    )
