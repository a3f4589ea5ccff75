"""The NLP of a declared :class:`~.definition.Problem` (multiple shooting, stage-ordered
variables x_0, u_0, x_1, u_1, ..., x_N), and its bounds at a tick.

Rows, stage by stage (k = 0..N): the dynamics ``x_{k+1} - f(x_k, u_k)`` (k < N), the
initial rows ``x_0 - p_x0`` (k = 0) or the state constraints in declaration order
(k >= 1), then the input constraints (k < N). Every row's kind, every declaration's row
and variable indices and every parameter offset are derived here from the declarations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from cinepilot.control.problem.declare import (
    CATEGORIES,
    Constraint,
    FillContext,
    Residual,
    Stage,
    VariableBound,
)
from cinepilot.control.problem.definition import Problem
from cinepilot.control.problem.layout import ParameterLayout
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray

STRIDE = model.NX + model.NU
IndexArray = npt.NDArray[np.int64]


def state_slice(k: int) -> slice:
    """x_k in the stage-ordered vector."""
    return slice(k * STRIDE, k * STRIDE + model.NX)


def input_slice(k: int) -> slice:
    """u_k in the stage-ordered vector."""
    return slice(k * STRIDE + model.NX, (k + 1) * STRIDE)


def stage_ordered(states: FloatArray, inputs: FloatArray) -> FloatArray:
    """The decision vector x_0, u_0, x_1, ..., x_N of a plan's states and inputs."""
    n = inputs.shape[0]
    w = np.empty(n * STRIDE + model.NX)
    for k in range(n):
        w[state_slice(k)] = states[k]
        w[input_slice(k)] = inputs[k]
    w[n * STRIDE :] = states[n]
    return w


def unpack(w: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """The states (N+1 x NX) and inputs (N x NU) of a stage-ordered vector."""
    states = np.stack([w[state_slice(k)] for k in range(n + 1)])
    inputs = np.stack([w[input_slice(k)] for k in range(n)])
    return states, inputs


@dataclass(frozen=True)
class _Placed:
    """A declaration and where its rows (or variables) sit: (stages, entries)."""

    declaration: Constraint | VariableBound
    index: IndexArray


class Transcription:
    """The NLP ``{x, p, f, g}`` of ``problem`` and everything derived from it."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        n = self.n = problem.horizon
        self.layout = ParameterLayout(problem.blocks(), n)
        self._sizes = {b.name: b.size for b in self.layout.blocks}
        self.nw = n * STRIDE + model.NX
        w = ca.vertcat(*[ca.SX.sym(f"{'x' if i % 2 == 0 else 'u'}{i // 2}",
                                   model.NX if i % 2 == 0 else model.NU)
                         for i in range(2 * n + 1)])  # fmt: skip
        p = ca.SX.sym("p", self.layout.size)
        step = model.symbolic_step(problem.dt_s)
        states = [c for c in problem.constraints if c.where == "state"]
        inputs = [c for c in problem.constraints if c.where == "input"]
        g: list[Any] = []
        kinds: list[list[str]] = []
        placed: dict[int, list[list[int]]] = {id(c): [] for c in problem.constraints}
        row = 0
        for k in range(n + 1):
            # (rows, kind, the declaration they are placed for) in the stage's order.
            parts: list[tuple[Any, str, Constraint | None]] = []
            if k < n:
                dyn = w[state_slice(k + 1)] - step(w[state_slice(k)], w[input_slice(k)])
                parts.append((dyn, "dynamics", None))
            if k == 0:
                parts.append(
                    (w[state_slice(0)] - self.layout.global_(p, "x_init"), "initial", None)
                )
            else:
                parts += [(c.rows(self._stage(w, p, k)), c.kind, c) for c in states]
            if k < n:
                parts += [(c.rows(self._stage(w, p, k)), c.kind, c) for c in inputs]
            stage_kinds: list[str] = []
            for expr, kind, c in parts:
                count = int(expr.shape[0])
                g.append(expr)
                stage_kinds += [kind] * count
                if c is not None:
                    placed[id(c)].append(list(range(row, row + count)))
                row += count
            kinds.append(stage_kinds)
        self.row_kinds = kinds
        self._rows = [_Placed(c, np.array(placed[id(c)], dtype=np.int64))
                      for c in problem.constraints]  # fmt: skip
        self.ng = row
        f, categories = self.objective(w, p)
        self.nlp = {"x": w, "p": p, "f": f, "g": ca.vertcat(*g)}
        self.terms = ca.Function("terms", [w, p], categories)
        self._templates()

    def _stage(self, w: Any, p: Any, k: int) -> Stage:
        lay = self.layout
        blocks = lay.stage_blocks(p, k) if k >= 1 else {}
        u = w[input_slice(k)] if k < self.n else None
        return Stage(w[state_slice(k)], u, lay.global_(p, "home"), blocks, self._sizes)

    def residuals(self, w: Any, p: Any) -> list[list[Residual]]:
        """The cost terms' residuals at ``w``, grouped by (stage, input or state) in the
        order k = 0..N, u_k before x_k: the one source of the NLP's objective and the
        real-time iteration's Gauss-Newton model."""
        groups: list[list[Residual]] = []
        inputs = [t for t in self.problem.terms if t.where == "input"]
        states = [t for t in self.problem.terms if t.where == "state"]
        for k in range(self.n + 1):
            stage = self._stage(w, p, k)
            if k < self.n:
                groups.append([r for t in inputs for r in t.residuals(stage)])
            if k >= 1:
                groups.append([r for t in states for r in t.residuals(stage)])
        return groups

    def objective(self, w: Any, p: Any) -> tuple[Any, list[Any]]:
        """``(f, [dof, image, pose, regularisation])`` at ``w``: each residual's value,
        summed per group and category, then over the horizon."""
        per: dict[str, list[Any]] = {c: [] for c in CATEGORIES}
        for group in self.residuals(w, p):
            for c in CATEGORIES:
                values = [r.value() for r in group if r.category == c]
                if values:
                    total = values[0]
                    for v in values[1:]:
                        total = total + v
                    per[c].append(total)
        sums = [ca.sum1(ca.vertcat(*per[c])) for c in CATEGORIES]
        return sums[0] + sums[1] + sums[2] + sums[3], sums

    # --------------------------------------------------------------------------- bounds
    def _templates(self) -> None:
        n = self.n
        lbw, ubw = np.full(self.nw, -math.inf), np.full(self.nw, math.inf)
        self._bounds: list[_Placed] = []
        for b in self.problem.bounds:
            lo, hi = b.bounds()
            if b.where == "state":
                index = np.array([[k * STRIDE + i for i in b.index] for k in range(1, n + 1)])
            else:
                index = np.array([[k * STRIDE + model.NX + i for i in b.index] for k in range(n)])
            lbw[index] = lo
            ubw[index] = hi
            self._bounds.append(_Placed(b, index))
        lbg, ubg = np.zeros(self.ng), np.zeros(self.ng)
        for placed in self._rows:
            lo, hi = placed.declaration.bounds()
            lbg[placed.index] = lo
            ubg[placed.index] = hi
        self.lbw, self.ubw, self.lbg, self.ubg = lbw, ubw, lbg, ubg

    def bounds(self, ctx: FillContext) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(lbw, ubw, lbg, ubg)`` at a tick: the static bounds, relaxed where a
        declaration relaxes them from ``ctx``."""
        out = (self.lbw.copy(), self.ubw.copy(), self.lbg.copy(), self.ubg.copy())
        for places, lo_at, hi_at in ((self._bounds, 0, 1), (self._rows, 2, 3)):
            for placed in places:
                lo, hi = placed.declaration.relax(ctx)
                if lo is not None:
                    out[lo_at][placed.index] = lo
                if hi is not None:
                    out[hi_at][placed.index] = hi
        return out

    def fill(self, ctx: FillContext) -> FloatArray:
        return self.layout.fill(ctx)

    def stage_rows(self) -> list[int]:
        """Rows per stage (k = 0..N), as fatrop's structure wants them (without the
        dynamics)."""
        return [sum(1 for kind in ks if kind != "dynamics") for ks in self.row_kinds]
