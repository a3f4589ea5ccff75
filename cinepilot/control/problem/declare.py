"""The vocabulary the MPC problem is declared in (acados / rockit style).

A problem is the dynamics plus a list of cost terms and constraints. Each declaration
names the parameter blocks it reads (and how they are filled from the tick's inputs),
gives its residuals or rows on one stage's variables, its bounds, and how those bounds
relax when the measured state starts outside them. The transcriptions (the NLP in
:mod:`.transcription`, the real-time iteration's QP in :mod:`cinepilot.control.rti`)
derive every offset, row index and row kind from these declarations: nothing else
knows where a block or a row sits.

Invariant: a cost term is a weighted convex function of a residual, ``w |r|^2`` or
``w g (sqrt(|r|^2 + eps^2) - eps)``. The NLP's objective is that value; the
Gauss-Newton model of the same residual (``J_r`` and the shape's curvature) is the
RTI's Hessian, so the two cannot drift apart.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from cinepilot.control.references import HorizonReference
from cinepilot.control.settings import MpcSettings
from cinepilot.core import backend as B
from cinepilot.core import costs
from cinepilot.core.geometry import FloatArray

#: Where a declaration applies: the states x_1..x_N ("state") or the inputs u_0..u_{N-1}
#: ("input"). x_0 is the measured state, fixed by the initial rows.
Where = Literal["state", "input"]
#: The cost breakdown a residual's value is added to (:class:`~.plan.CostBreakdown`).
Category = Literal["dof", "image", "pose", "regularisation"]
CATEGORIES: tuple[Category, ...] = ("dof", "image", "pose", "regularisation")


@dataclass(frozen=True)
class FillContext:
    """What a tick gives the problem: the numbers its parameters and relaxations use."""

    x0: FloatArray
    reference: HorizonReference
    home_ned_m: FloatArray
    settings: MpcSettings
    _memo: dict[object, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def horizon(self) -> int:
        return self.settings.horizon

    def once(self, key: object, compute: Callable[[], Any]) -> Any:
        """``compute()``, evaluated once per tick for ``key`` (a block's filler and its
        declaration's relaxation read the same numbers)."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]


#: Fills a block for every stage k = 1..N: an array (N, slots, size) or (N, slots * size).
Filler = Callable[[FillContext], FloatArray]


class Block:
    """A named per-stage parameter block of ``slots`` x ``size`` numbers and its filler
    (``width``: the block's numbers at one stage)."""

    def __init__(self, name: str, size: int, fill: Filler, slots: int = 1) -> None:
        self.name, self.size, self.fill, self.slots = name, size, fill, slots
        self.width = size * slots


class Stage:
    """One stage's symbols as a declaration sees them: x_k (state declarations) or u_k
    (input declarations, None at k = N), home and the stage's parameter blocks by name
    (per stage k = 1..N: an input declaration at k = 0 sees none)."""

    def __init__(self, x: Any, u: Any, home: Any, blocks: dict[str, Any], sizes: dict[str, int]
                 ) -> None:  # fmt: skip
        self.x, self.u, self.home = x, u, home
        self._blocks, self._sizes = blocks, sizes

    def param(self, name: str, slot: int = 0) -> Any:
        """Slot ``slot`` of block ``name`` at this stage."""
        size = self._sizes[name]
        return self._blocks[name][slot * size : (slot + 1) * size]


@dataclass(frozen=True)
class Residual:
    """``weight * shape(|r|^2)``: the square (``huber_eps`` None) or ``gain`` times the
    smooth norm ``sqrt(|r|^2 + eps^2) - eps``, in the breakdown ``category``."""

    category: Category
    r: Any
    weight: Any
    huber_eps: float | None = None
    gain: float = 1.0

    def value(self) -> Any:
        """The objective's share of this residual (what the NLP minimises)."""
        e2 = B.sum_squares(self.r) if self.r.shape[0] > 1 else self.r**2
        if self.huber_eps is None:
            return self.weight * e2
        if self.gain == 1.0:
            return self.weight * costs.smooth_norm_minus_eps(e2, self.huber_eps)
        return self.weight * (self.gain * costs.smooth_norm_minus_eps(e2, self.huber_eps))

    def curvature_weight(self) -> Any:
        """The weight of a smooth-norm residual's Gauss-Newton curvature, ``gain * weight``
        (over the norm; see rti.qp_function)."""
        return self.weight if self.gain == 1.0 else self.gain * self.weight


class CostTerm:
    """A cost term: its parameter blocks and its residuals at one stage."""

    where: Where = "state"

    def blocks(self) -> tuple[Block, ...]:
        return ()

    def residuals(self, stage: Stage) -> list[Residual]:
        raise NotImplementedError

    def fingerprint(self) -> dict[str, object]:
        """What of this term enters the generated code beyond the settings."""
        return {}


#: Per-stage bounds of a declaration's rows or variables: arrays (N, rows), or None where
#: the static bounds hold.
Relaxed = tuple[FloatArray | None, FloatArray | None]


class Constraint:
    """Rows ``lo <= rows(stage) <= hi`` at every stage of ``where``; ``relax`` gives the
    tick's per-stage bounds where a state outside them must be recoverable."""

    where: Where = "state"
    kind: str = "path"

    def blocks(self) -> tuple[Block, ...]:
        return ()

    def rows(self, stage: Stage) -> Any:
        raise NotImplementedError

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        raise NotImplementedError

    def relax(self, ctx: FillContext) -> Relaxed:
        return None, None

    def fingerprint(self) -> dict[str, object]:
        return {}


class VariableBound:
    """Bounds on entries ``index`` of every x_k (k = 1..N, ``where`` "state") or u_k;
    ``relax`` gives the tick's per-stage bounds (N, len(index)) where they move."""

    where: Where = "state"
    index: tuple[int, ...] = ()

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        raise NotImplementedError

    def relax(self, ctx: FillContext) -> Relaxed:
        return None, None


def infinite(n: int) -> tuple[FloatArray, FloatArray]:
    """Bounds of ``n`` free entries."""
    return np.full(n, -np.inf), np.full(n, np.inf)
