"""The CineMPC problem as data: the dynamics (cinepilot.core.model) plus the list of cost
terms, constraints and variable bounds, from the settings. This is the one place that
says what the problem is; the transcriptions only read it."""

from __future__ import annotations

from dataclasses import dataclass

from cinepilot.control.problem import keepouts
from cinepilot.control.problem.declare import Block, Constraint, CostTerm, VariableBound
from cinepilot.control.problem.limits import (
    AccelerationPolygon,
    AltitudeBand,
    CameraAngle,
    Geofence,
    InputBox,
    LensRange,
    Speed,
    VelocityBox,
)
from cinepilot.control.problem.terms import (
    CameraRoll,
    DepthOfField,
    Framing,
    InputEffort,
    TargetPose,
    VelocityMatch,
)
from cinepilot.control.settings import MpcSettings
from cinepilot.core.camera import CameraModel


@dataclass(frozen=True)
class Problem:
    """Dynamics at ``dt_s`` over ``horizon`` steps, and the declarations (in order: the
    order of a stage's rows and of the parameter blocks)."""

    dt_s: float
    horizon: int
    terms: tuple[CostTerm, ...]
    constraints: tuple[Constraint, ...]
    bounds: tuple[VariableBound, ...]

    def blocks(self) -> tuple[Block, ...]:
        declared: list[CostTerm | Constraint] = [*self.terms, *self.constraints]
        return tuple(b for d in declared for b in d.blocks())

    def fingerprint(self) -> dict[str, object]:
        """The declarations' shape, for the generated code's cache key."""
        return {
            "terms": [[type(t).__name__, t.fingerprint()] for t in self.terms],
            "constraints": [[c.kind, c.fingerprint()] for c in self.constraints],
            "blocks": [[b.name, b.size, b.slots] for b in self.blocks()],
        }


def cinempc_problem(settings: MpcSettings, camera: CameraModel, pinned_lens: bool) -> Problem:
    """The CineMPC problem (paper section IV) of ``settings``; ``pinned_lens``: the
    baseline's preset lens (no lens bounds, lens rates held at zero)."""
    s = settings
    reg, lim = s.regularisation, s.safety
    terms: tuple[CostTerm, ...] = (
        InputEffort(
            (reg.acceleration, reg.gimbal_rate, reg.focal_rate, reg.focus_rate, reg.f_number_rate)
        ),
        DepthOfField(camera.coc_mm),
        CameraRoll(reg.camera_roll),
        TargetPose(s.max_targets, s.rotation_norm_smoothing),
        Framing(
            camera,
            s.max_points_per_target,
            s.max_targets * s.max_points_per_target,
            s.image_huber_px,
        ),
        VelocityMatch(reg.velocity_match),
    )
    keep_outs = [k for kind in keepouts.kinds() if (k := kind.from_settings(s)) is not None]
    constraints: tuple[Constraint, ...] = (
        *keep_outs,
        Speed(lim),
        Geofence(lim),
        CameraAngle(lim, "pitch"),
        CameraAngle(lim, "roll"),
        AccelerationPolygon(lim),
    )
    bounds: tuple[VariableBound, ...] = (
        AltitudeBand(lim),
        VelocityBox(lim),
        *(() if pinned_lens else (LensRange(s.lens),)),
        InputBox(lim, s.lens, pinned_lens),
    )
    return Problem(s.dt_s, s.horizon, terms, constraints, bounds)


__all__ = ["Problem", "cinempc_problem"]
