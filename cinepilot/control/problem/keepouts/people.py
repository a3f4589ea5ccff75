"""People keep-out: the camera stays the minimum target distance from every framed
target's predicted position (the tracker's predictions in the reference)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import numpy.typing as npt

from cinepilot.control.problem.declare import FillContext
from cinepilot.control.problem.keepouts.base import KeepOut, Sphere
from cinepilot.control.settings import MpcSettings, SafetyLimits
from cinepilot.core.geometry import FloatArray


class People(KeepOut):
    name = "people"
    reason = "min_target_distance"

    @classmethod
    def from_settings(cls, settings: MpcSettings) -> KeepOut:
        return cls(settings.max_targets, settings.safety.min_target_distance_m)

    def centres(self, ctx: FillContext) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        n = ctx.horizon
        centres = np.zeros((n, self.slots, 3))
        used = np.zeros((n, self.slots), dtype=bool)
        for k, step in enumerate(ctx.reference.steps):
            for i, tr in enumerate(step.targets[: self.slots]):
                centres[k, i] = tr.position_ned_m
                used[k, i] = True
        return centres, used

    @classmethod
    def spheres(cls, limits: SafetyLimits, now: Iterable[FloatArray]) -> list[Sphere]:
        out = []
        for t in now:
            t = np.asarray(t, dtype=float)
            if np.all(np.isfinite(t)):
                out.append(Sphere(t, limits.min_target_distance_m, cls.reason))
        return out
