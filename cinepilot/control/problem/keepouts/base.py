"""The keep-out family: spheres with a centre per stage over the horizon that the camera
must stay out of (people today; a tree, another drone's path next).

A kind declares only what is its own: its name, how many slots it has, its radius and
where its centres are at each stage (:meth:`KeepOut.centres`), and, for the independent
clamp, where they are now (:meth:`KeepOut.spheres`). The rows (squared distance to each
centre at least the radius squared), the parameter block of the centres, the unused
slots (no row bound) and the relaxation where the camera starts inside a sphere are the
family's, written here once. A kind registers itself by subclassing: every module of
this package is imported by :func:`cinepilot.control.problem.keepouts.kinds`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np
import numpy.typing as npt

from cinepilot.control.problem.declare import Block, Constraint, FillContext, Relaxed, Stage
from cinepilot.control.problem.limits import escape_m
from cinepilot.control.settings import MpcSettings, SafetyLimits
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray

#: Where an unused slot's centre sits, from the measured position: far away, so its row
#: (unbounded anyway) stays finite and well scaled.
UNUSED_OFFSET_M = np.array([1000.0, 0.0, 0.0])


@dataclass(frozen=True)
class Sphere:
    """One keep-out sphere at one moment, for the clamp."""

    centre_ned_m: FloatArray
    radius_m: float
    reason: str

    def push_out(self, p: FloatArray) -> tuple[FloatArray, FloatArray] | None:
        """``(p on the sphere, the outward direction)`` where ``p`` is inside, else None;
        straight up from a point at the centre."""
        d = p - self.centre_ned_m
        n = float(np.linalg.norm(d))
        if n >= self.radius_m:
            return None
        direction = d / n if n > 1e-6 else np.array([0.0, 0.0, -1.0])
        return self.centre_ned_m + direction * self.radius_m, direction


class KeepOut(Constraint):
    """A keep-out kind of ``slots`` spheres of ``radius_m`` (see the module)."""

    #: The kind's name: its parameter block is "keepout.<name>", its rows' kind the same.
    name: ClassVar[str] = ""
    #: What the clamp reports when it pushes a setpoint out of one of the spheres.
    reason: ClassVar[str] = ""
    _kinds: ClassVar[dict[str, type[KeepOut]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.name:
            KeepOut._kinds[cls.name] = cls

    def __init__(self, slots: int, radius_m: float) -> None:
        self.slots = slots
        self.radius_m = radius_m

    @property
    def kind(self) -> str:  # type: ignore[override]
        return f"keepout.{self.name}"

    @classmethod
    def from_settings(cls, settings: MpcSettings) -> KeepOut | None:
        """This kind in a problem of ``settings``; None: not in it."""
        raise NotImplementedError

    def centres(self, ctx: FillContext) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """``(centres (N, slots, 3), used (N, slots))`` at stages k = 1..N."""
        raise NotImplementedError

    @classmethod
    def spheres(cls, limits: SafetyLimits, now: Iterable[FloatArray]) -> list[Sphere]:
        """The spheres at the centres known now (finite ones only), for the clamp."""
        raise NotImplementedError

    # ---------------------------------------------------------------- the family's part
    def blocks(self) -> tuple[Block, ...]:
        return (Block(self.kind, 3, self._fill, self.slots),)

    def _centres(self, ctx: FillContext) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        return ctx.once((self.kind, "centres"), lambda: self.centres(ctx))

    def _fill(self, ctx: FillContext) -> FloatArray:
        centres, used = self._centres(ctx)
        return np.where(used[:, :, None], centres, ctx.x0[model.P] + UNUSED_OFFSET_M)

    def rows(self, stage: Stage) -> Any:
        pos = stage.x[model.P]
        return ca.vertcat(*[ca.sumsqr(pos - stage.param(self.kind, i)) for i in range(self.slots)])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return np.full(self.slots, self.radius_m**2), np.full(self.slots, math.inf)

    def relax(self, ctx: FillContext) -> Relaxed:
        """Per stage and slot: the radius squared, or the farthest the vehicle can get
        from the centre by step k where that is less (a person who walked into the
        margin); no bound on an unused slot."""
        centres, used = self._centres(ctx)
        x0, r = ctx.x0, self.radius_m
        coast = x0[model.P] + np.outer(ctx.settings.dt_s * np.arange(1, ctx.horizon + 1),
                                       x0[model.V])  # fmt: skip
        reach = np.linalg.norm(coast[:, None, :] - centres, axis=2) + escape_m(ctx)[:, None]
        lo = np.where(used & (reach < r), np.maximum(reach, 0.0) ** 2, r * r)
        lo[~used] = -math.inf
        return lo, None

    def fingerprint(self) -> dict[str, object]:
        return {"slots": self.slots}
