"""The CineMPC cost terms (paper eqs. 9, 12, 13, plus the regularisation), each with its
parameter blocks and its residuals: the one declaration both transcriptions use."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from cinepilot.control.problem.declare import Block, CostTerm, FillContext, Residual, Stage
from cinepilot.control.references import HorizonReference
from cinepilot.core import costs, model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray, camera_roll_sine
from cinepilot.core.optics import inverse_far_limit_per_m, near_limit_m

#: A target slot: position (3), d*, w_d, desired rotation (9, row-major), w_R.
TARGET_SIZE = 15
#: An image point slot: position (3), desired pixel (2), weight.
POINT_SIZE = 6


def reference_velocities(reference: HorizonReference, dt_s: float) -> FloatArray:
    """The mean velocity of the targets framed at every step (N x 3): the finite
    difference of their predicted positions to the neighbouring step (the predictions
    are the tracker's). Zero where nothing is framed or the horizon has one step: the
    camera is damped towards a hover."""
    steps = reference.steps
    n = len(steps)
    out = np.zeros((n, 3))
    if n < 2:
        return out
    ids = [tuple(t.target_id for t in step.targets) for step in steps]
    if ids[0] and all(i == ids[0] for i in ids):
        # The same targets in the same order at every step (the usual case): one
        # difference over the stacked positions.
        pos = np.array([[t.position_ned_m for t in step.targets] for step in steps], dtype=float)
        diff = np.mean(pos[1:] - pos[:-1], axis=1) / dt_s  # (N-1) x 3
        out[:-1] = diff
        out[-1] = diff[-1]
    else:
        for i in range(n):
            j = i + 1 if i + 1 < n else i - 1
            here = {t.target_id: t.position_ned_m for t in steps[i].targets}
            there = {t.target_id: t.position_ned_m for t in steps[j].targets}
            common = [tid for tid in here if tid in there]
            if common:
                d = [np.asarray(there[tid], dtype=float) - here[tid] for tid in common]
                out[i] = np.mean(d, axis=0) / ((j - i) * dt_s)
    out[~np.all(np.isfinite(out), axis=1)] = 0.0
    return out


class InputEffort(CostTerm):
    """The inputs' regularisation: acceleration, gimbal rate and lens rates."""

    where = "input"

    def __init__(self, weights: tuple[float, float, float, float, float]) -> None:
        self.weights = weights

    def residuals(self, stage: Stage) -> list[Residual]:
        u = stage.u
        acc, gimbal, focal, focus, f_number = self.weights
        parts = ((acc, u[model.ACC]), (gimbal, u[model.OMEGA]), (focal, u[6]), (focus, u[7]),
                 (f_number, u[8]))  # fmt: skip
        return [Residual("regularisation", r, w) for w, r in parts]


def _focus_fill(ctx: FillContext) -> FloatArray:
    out = np.empty((ctx.horizon, 5))
    for k, step in enumerate(ctx.reference.steps):
        fr = step.focus
        # The inverse-distance far error is scaled by Df*^2 (see costs.dof_cost), capped
        # at four times the desired near limit: continuous as Df* blends to infinity.
        inv_far = 0.0 if math.isinf(fr.far_m) else 1.0 / fr.far_m
        scale = min(fr.far_m, 4.0 * max(fr.near_m, 1.0)) ** 2
        out[k] = (fr.near_m, inv_far, scale, fr.near_weight, fr.far_weight)
    return out


class DepthOfField(CostTerm):
    """J_DoF (costs.dof_cost): the near limit's error and the far limit's, in inverse
    distance scaled by Df*^2. Block "focus": near*, 1/far*, far scale, w_near, w_far."""

    def __init__(self, coc_mm: float) -> None:
        self.coc_mm = coc_mm

    def blocks(self) -> tuple[Block, ...]:
        return (Block("focus", 5, _focus_fill),)

    def residuals(self, stage: Stage) -> list[Residual]:
        x, f = stage.x, stage.param("focus")
        args = (x[model.FOCAL], x[model.APERTURE], x[model.FOCUS], self.coc_mm)
        near_err = near_limit_m(*args) - f[0]
        far_err = f[2] * (inverse_far_limit_per_m(*args) - f[1])
        return [Residual("dof", near_err, f[3]), Residual("dof", far_err, f[4])]


class VelocityMatch(CostTerm):
    """The camera's velocity against the framed targets' (block "motion", NED): without
    it a horizon of 1.5 s ends wherever its last image error is least, at any speed, and
    the next plan brakes what this one sped up (a bang-bang plan at the acceleration
    limit)."""

    def __init__(self, weight: float) -> None:
        self.weight = weight

    def blocks(self) -> tuple[Block, ...]:
        def fill(ctx: FillContext) -> FloatArray:
            return reference_velocities(ctx.reference, ctx.settings.dt_s)

        return (Block("motion", 3, fill),)

    def residuals(self, stage: Stage) -> list[Residual]:
        r = stage.x[model.V] - stage.param("motion")
        return [Residual("regularisation", r, self.weight)]


class CameraRoll(CostTerm):
    """The camera's roll (its sine), kept level."""

    def __init__(self, weight: float) -> None:
        self.weight = weight

    def residuals(self, stage: Stage) -> list[Residual]:
        rot = model.rotation_of(stage.x)
        return [Residual("pose", camera_roll_sine(rot), self.weight)]


class TargetPose(CostTerm):
    """Per target slot: the distance to d* (costs.distance_cost) and the camera's rotation
    against the desired one (costs.rotation_cost, pseudo-Huber Frobenius error). Block
    "target" (TARGET_SIZE per slot); unused slots sit far away with zero weight."""

    def __init__(self, slots: int, rotation_smoothing: float) -> None:
        self.slots = slots
        self.smoothing = rotation_smoothing

    def blocks(self) -> tuple[Block, ...]:
        return (Block("target", TARGET_SIZE, self._fill, self.slots),)

    def _fill(self, ctx: FillContext) -> FloatArray:
        n, x0 = ctx.horizon, ctx.x0
        out = np.zeros((n, self.slots, TARGET_SIZE))
        out[:, :, 0:3] = x0[model.P] + np.array([1000.0, 0.0, 0.0])
        out[:, :, 5:14] = np.eye(3).reshape(9)
        for k, step in enumerate(ctx.reference.steps):
            if len(step.targets) > self.slots:
                raise ValueError(
                    f"{len(step.targets)} targets, the problem was built for {self.slots}"
                )
            for i, tr in enumerate(step.targets):
                row = out[k, i]
                row[0:3] = tr.position_ned_m
                row[3] = tr.desired_distance_m
                row[4] = tr.distance_weight
                row[5:14] = np.asarray(tr.desired_camera_rotation, dtype=float).reshape(9)
                row[14] = tr.rotation_weight
        return out

    def residuals(self, stage: Stage) -> list[Residual]:
        x = stage.x
        rot, pos = model.rotation_of(x), x[model.P]
        out: list[Residual] = []
        for i in range(self.slots):
            t = stage.param("target", i)
            distance = costs.distance_m(pos, t[0:3]) - t[3]
            out.append(Residual("pose", distance, t[4]))
            desired = ca.reshape(t[5:14], 3, 3).T  # row-major in the vector
            out.append(Residual("pose", ca.vec(rot - desired), t[14], self.smoothing))
        return out

    def fingerprint(self) -> dict[str, object]:
        return {"slots": self.slots, "smoothing": self.smoothing}


class Framing(CostTerm):
    """J_im: per image point slot, the bearing error (costs.image_point_error_px), in
    squares or pseudo-Huber with ``huber_px``. Block "point" (POINT_SIZE per slot);
    zero-weight points (the outgoing shot's at the end of a blend) take no slot."""

    def __init__(
        self, camera: CameraModel, per_target: int, slots: int, huber_px: float | None
    ) -> None:
        self.camera = camera
        self.per_target = per_target
        self.slots = slots
        self.huber_px = huber_px

    def blocks(self) -> tuple[Block, ...]:
        return (Block("point", POINT_SIZE, self._fill, self.slots),)

    def _fill(self, ctx: FillContext) -> FloatArray:
        out = np.zeros((ctx.horizon, self.slots, POINT_SIZE))
        for k, step in enumerate(ctx.reference.steps):
            counts: dict[str, int] = {}
            active = [pr for pr in step.points if pr.weight != 0.0]
            for j, pr in enumerate(active):
                if j >= self.slots or counts.get(pr.target_id, 0) >= self.per_target:
                    raise ValueError(
                        f"too many image points: the problem was built for {self.per_target} "
                        f"per target and {self.slots} in all"
                    )
                counts[pr.target_id] = counts.get(pr.target_id, 0) + 1
                out[k, j, 0:3] = pr.position_ned_m
                out[k, j, 3:5] = pr.desired_px
                out[k, j, 5] = pr.weight
        return out

    def residuals(self, stage: Stage) -> list[Residual]:
        x = stage.x
        rot, pos, f_mm = model.rotation_of(x), x[model.P], x[model.FOCAL]
        out: list[Residual] = []
        for j in range(self.slots):
            q = stage.param("point", j)
            e = costs.image_point_error_px(self.camera, rot, pos, f_mm, q[0:3], q[3:5])
            d = self.huber_px
            if d is None:
                out.append(Residual("image", e, q[5]))
            else:
                out.append(Residual("image", e, q[5], d, 2.0 * d))
        return out

    def fingerprint(self) -> dict[str, object]:
        return {"slots": self.slots, "per_target": self.per_target, "huber_px": self.huber_px}
