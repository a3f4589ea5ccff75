"""Real-time iteration (RTI) of the CineMPC NLP: one or a few Gauss-Newton SQP steps per
tick from the shifted previous solution, the way acados' SQP_RTI works.

Each step linearises the NLP at the current iterate ``w`` and solves the structured QP

    min_dw  1/2 dw' H dw + grad f(w)' dw
    s.t.    lbg - g(w) <= J_g(w) dw <= ubg - g(w),   lbw - w <= dw <= ubw - w

with HPIPM (a Riccati interior-point QP solver for the stage structure u0, x1, u1, ...),
then steps the inputs by ``du`` and rolls the states out from x_0 again. The step ``dw``
is taken in the coordinates of :func:`qp_function`: no step of x_0 (the measured state)
and each other state's rotation turned in its tangent (3 numbers, not the 9 entries the
NLP holds). The gradient and the constraints are exact, so a fixed point of the
iteration is a KKT point of the very NLP the full solve converges on; only the Hessian
is approximated (generalised Gauss-Newton): every cost
term is written as a convex function of a residual (squares, and the pseudo-Huber
rotation error), H = sum J_r' (d2 phi / dr2) J_r, positive semidefinite by construction
and without the multipliers an exact Hessian would need. The constraints' curvature is
dropped, as in acados' GN-RTI.

The Gauss-Newton model comes from the problem's declared residuals (problem/declare.py),
the very ones the NLP's objective is the value of: the two cannot describe different
objectives.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import numpy.typing as npt

from cinepilot.control import codegen
from cinepilot.control.fallback import braking_acceleration
from cinepilot.control.problem.declare import Residual
from cinepilot.control.problem.transcription import Transcription
from cinepilot.control.rti_buffers import Bound, Buffers, within
from cinepilot.core import costs, model
from cinepilot.core.geometry import FloatArray

#: Levenberg term on the Gauss-Newton Hessian: the state blocks are only semidefinite.
_LEVENBERG = 1e-6
#: HPIPM in its "speed_abs" mode: the QP solved in absolute form, no residuals computed,
#: done when the complementarity (the barrier parameter) is below this on the normalised QP
#: (gradient scaled to at most 1). An SQP step needs no more: the next step (or tick)
#: linearises again, and the states flown are the model's rollout of the inputs. Measured
#: (`cinepilot bench`, interleaved runs, the buffered iteration): N = 5 p50 1.32-1.34 ms
#: against 1.46-2.06 in the "speed" mode with residuals of 1e-5, N = 20 p50 5.2-5.3 against
#: 6.5-6.7; the offline whole script (sim.toml) the same to 0.1 px and 0.01 m. With 1e-5 in
#: this mode the steps were visibly coarser (seq. 3 11 -> 17 px offline). Before, the
#: "speed" mode's residuals: 1e-8 for all four p99 5.0-8.1 ms, 1e-5 3.3-3.6 ms; 1e-2 lost
#: seq. 5 (166 px).
_QP_COMPLEMENTARITY_MAX = 1e-7
#: Infinite bounds become +-1e4 in the QP (no variable or step comes near): HPIPM's default
#: 1e8 leaves a complementarity residual it never gets under.
_QP_INF = 1e4
#: HPIPM's iteration limit. Over the bench's problems (`cinepilot bench`'s seeded and
#: recorded ones, N = 5 and 20, 2585 QPs) every QP that converged took at most 18
#: iterations (p99 14-15); the one that did not ran to the limit, then failed: at 50 that
#: cost 25 ms at N = 20 before the iteration went on from braking.
_QP_ITER_MAX = 25


@dataclass(frozen=True)
class RtiResult:
    w: FloatArray
    g: FloatArray
    iterations: int
    qp_ok: bool
    feasible: bool


def gauss_newton_objective(residuals: list[list[Residual]]) -> Any:
    """The objective as its Gauss-Newton model sees it: ``sum w |r|^2`` over the squares
    (stacked as ``sqrt(w) r``) plus ``gain w (sqrt(|e|^2 + eps^2) - eps)`` over the smooth
    norms. The same value as the NLP's objective (one declaration): kept for the test
    that checks the identity numerically."""
    r, huber = _split(residuals)
    f = ca.sumsqr(r)
    for e, weight, eps in huber:
        f += weight * costs.smooth_norm_minus_eps(ca.sumsqr(e), eps)
    return f


def _split(residuals: list[list[Residual]]) -> tuple[Any, list[tuple[Any, Any, float]]]:
    """The squares stacked as ``sqrt(w) r`` and the smooth norms as ``(e, gain w, eps)``."""
    sq: list[Any] = []
    huber: list[tuple[Any, Any, float]] = []
    for group in residuals:
        for res in group:
            if res.huber_eps is None:
                sq.append(ca.sqrt(res.weight) * res.r)
            else:
                huber.append((res.r, res.curvature_weight(), res.huber_eps))
    return ca.vertcat(*sq), huber


#: A state's step in the QP: position, velocity, the rotation's tangent (R (I + [d]x), body
#: axes) and lens, 12 numbers for the state's 18 (its rotation's 9 entries).
NXI = 12
#: Where a state's non-rotation step entries sit in the state vector (P, V, then LENS).
_STATE_FLAT = (*range(0, 6), *range(15, 18))


@dataclass(frozen=True)
class QpLayout:
    """The QP's variables and rows against the NLP's (see :func:`qp_function`).

    Variables, stage by stage: ``u_0``, then ``(xi_k, u_k)`` for k = 1..N-1, then
    ``xi_N``; rows, stage by stage: the dynamics in the step's coordinates (NXI, k < N),
    the path rows (k >= 1), the acceleration rows (k < N)."""

    #: Per QP variable, the NLP variable it steps (-1: a rotation tangent, no bound).
    w_index: npt.NDArray[np.int64]
    #: The QP's input variables and the NLP's inputs they step.
    input_qp: npt.NDArray[np.int64]
    input_w: npt.NDArray[np.int64]
    #: Per QP row, the NLP row whose bounds it has (-1: a dynamics row, equal to zero).
    row_source: npt.NDArray[np.int64]
    nx: tuple[int, ...]
    nu: tuple[int, ...]
    ng: tuple[int, ...]


def qp_layout(tr: Transcription) -> QpLayout:
    n = tr.n
    stride = model.NX + model.NU
    w_index: list[int] = []
    input_qp: list[int] = []
    input_w: list[int] = []
    for k in range(n + 1):
        if k > 0:
            flat = [k * stride + i for i in _STATE_FLAT]
            w_index += [*flat[:6], -1, -1, -1, *flat[6:]]
        if k < n:
            u = [k * stride + model.NX + i for i in range(model.NU)]
            input_qp += list(range(len(w_index), len(w_index) + model.NU))
            input_w += u
            w_index += u
    row_source: list[int] = []
    ng: list[int] = []
    at = 0
    for k, kinds in enumerate(tr.row_kinds):
        if k < n:
            row_source += [-1] * NXI
        rows = [at + i for i, kind in enumerate(kinds) if kind not in ("dynamics", "initial")]
        row_source += rows
        ng.append(len(rows))
        at += len(kinds)
    return QpLayout(
        np.array(w_index),
        np.array(input_qp),
        np.array(input_w),
        np.array(row_source),
        nx=(0,) + (NXI,) * n,
        nu=(model.NU,) * n + (0,),
        ng=tuple(ng),
    )


def _stepped_state(x: Any, xi: Any) -> Any:
    """The state ``x`` moved by the step ``xi`` (NXI): position, velocity and lens added,
    the rotation turned by ``R (I + [d]x)`` (first order: the QP needs the derivative)."""
    rot = model.rotation_of(x) @ (ca.SX.eye(3) + ca.skew(xi[6:9]))
    return ca.vertcat(x[0:6] + xi[0:6], ca.reshape(rot.T, 9, 1), x[15:18] + xi[9:12])


def qp_function(tr: Transcription) -> ca.Function:
    """``(w, p) -> (H, grad f, g, J_g)`` of the Gauss-Newton QP at ``w``, over the step of
    every input and of every state but x_0 in the step's coordinates (:data:`NXI`, see
    :class:`QpLayout`).

    x_0 is the measured state, fixed by the NLP's initial rows, and every iterate holds it
    (the guess and each step are rolled out from it), so its step is zero: left in, it cost
    HPIPM 18 variables and 18 two-sided equality rows. The other states' rotation steps in
    the rotation's tangent (3 numbers, not its 9 entries): the dynamics keep R on SO(3),
    and the linearised dynamics only ever moved the 9 entries along the tangent; a Riccati
    stage of 12 + 9 instead of 18 + 9. The dynamics rows are the defect in the same
    coordinates, ``x_{k+1} - f(x_k, u_k)`` for position, velocity and lens and
    ``vee(skew(F' R_{k+1})) + d_{k+1}`` for the rotation (F: f's rotation; zero at a rolled
    out iterate), negated: HPIPM reads a stage's dynamics as ``A x_k + B u_k - x_{k+1}``.
    Only the inputs' step is taken: the states are rolled out from x_0 again."""
    n = tr.n
    stride = model.NX + model.NU
    nlp = tr.nlp
    w, p = nlp["x"], nlp["p"]
    lay = qp_layout(tr)
    q = ca.SX.sym("q", len(lay.w_index))
    # The NLP's variables moved by the QP's step q.
    parts: list[Any] = [w[0 : model.NX]]
    at = 0
    xis: list[Any] = [None]
    for k in range(n + 1):
        if k > 0:
            xi = q[at : at + NXI]
            at += NXI
            xis.append(xi)
            parts.append(_stepped_state(w[k * stride : k * stride + model.NX], xi))
        if k < n:
            parts.append(w[k * stride + model.NX : (k + 1) * stride] + q[at : at + model.NU])
            at += model.NU
    w_q = ca.vertcat(*parts)
    zero = ca.DM.zeros(q.shape[0])

    def at_zero(expr: Any) -> Any:
        return ca.substitute(expr, q, zero)

    r, huber = _split(tr.residuals(w_q, p))
    jr = at_zero(ca.jacobian(r, q))
    h = 2.0 * ca.mtimes(jr.T, jr)
    for e, weight, eps in huber:
        e0 = at_zero(e)
        je = at_zero(ca.jacobian(e, q))
        norm = ca.sqrt(ca.sumsqr(e0) + eps * eps)
        # Curvature of w (|e|_eps - eps) in e: w I / s, the iteratively reweighted least
        # squares majoriser, not the exact w (I/s - e e'/s^3): far from zero (|e| >> eps)
        # the exact one is flat along e (the cost is linear there), and a Gauss-Newton step
        # along a flat direction is bounded by nothing but the other terms (measured: the
        # image error's pseudo-Huber diverged in two steps). w I / s lies above the cost
        # along every direction, so each step descends.
        h += (ca.substitute(weight, q, zero) / norm) * ca.mtimes(je.T, je)
    h += _LEVENBERG * ca.SX.eye(q.shape[0])
    f_q = ca.Function("f", [w, p], [nlp["f"]])(w_q, p)
    grad = at_zero(ca.gradient(f_q, q))
    # The cost's scale (pixels squared times weights: 1e6 and more) is not the minimiser's
    # business; normalised (gradient at most 1), HPIPM's absolute tolerances mean something.
    scale = 1.0 / ca.fmax(1.0, ca.mmax(ca.fabs(grad)))
    g_nlp = ca.Function("g", [w, p], [nlp["g"]])(w_q, p)
    step = model.symbolic_step(tr.problem.dt_s)
    # Stage by stage: the dynamics rows in the step's coordinates, then the NLP's path and
    # acceleration rows of the stage.
    ordered: list[Any] = []
    i = 0
    for k in range(n + 1):
        if k < n:
            x_k = w_q[k * stride : k * stride + model.NX]
            u_k = w_q[k * stride + model.NX : (k + 1) * stride]
            x_next = w[(k + 1) * stride : (k + 1) * stride + model.NX]
            f = step(x_k, u_k)
            xi_next = xis[k + 1]
            turn = model.rotation_of(f).T @ model.rotation_of(x_next)
            defect = ca.vertcat(
                x_next[0:6] + xi_next[0:6] - f[0:6],
                0.5 * ca.vertcat(turn[2, 1] - turn[1, 2], turn[0, 2] - turn[2, 0],
                                 turn[1, 0] - turn[0, 1]) + xi_next[6:9],
                x_next[15:18] + xi_next[9:12] - f[15:18],
            )  # fmt: skip
            ordered.append(-defect)
            i += NXI
        count = lay.ng[k]
        ordered.append(g_nlp[[int(j) for j in lay.row_source[i : i + count]]])
        i += count
    g = ca.vertcat(*ordered)
    g0 = at_zero(g)
    jg = at_zero(ca.jacobian(g, q))
    return ca.Function(
        "rti_qp",
        [w, p],
        [scale * h, ca.densify(scale * grad), ca.densify(g0), jg],
        ["w", "p"],
        ["h", "grad", "g", "jg"],
    )


def rollout_function(tr: Transcription) -> ca.Function:
    """``w -> w`` with the states re-simulated from x_0 through the model under w's
    inputs: the plan flown is always a trajectory of the model (the QP's linearised
    dynamics leave a defect where the rotation turns)."""
    n = tr.n
    stride = model.NX + model.NU
    w = ca.SX.sym("w", tr.nw)
    step = model.symbolic_step(tr.problem.dt_s)
    x = w[0 : model.NX]
    out = []
    for k in range(n):
        u = w[k * stride + model.NX : (k + 1) * stride]
        out += [x, u]
        x = step(x, u)
    out.append(x)
    return ca.Function("rti_rollout", [w], [ca.densify(ca.vertcat(*out))], ["w"], ["w_model"])


def guess_function(tr: Transcription) -> ca.Function:
    """``(x0, u, keep, box) -> w``: the model's rollout from ``x0`` under the inputs
    ``u`` (N x NU, row-major), where ``keep[k]`` is 0 the input at step k replaced by the
    braking input from the state reached there (``fallback.braking_acceleration``, within
    the acceleration box ``box``): a shifted plan and the braking after its end, in one
    call."""
    n = tr.n
    dt = tr.problem.dt_s
    x0 = ca.SX.sym("x0", model.NX)
    u_all = ca.SX.sym("u", n * model.NU)
    keep = ca.SX.sym("keep", n)
    box = ca.SX.sym("box", 3)
    step = model.symbolic_step(dt)
    x = x0
    out = []
    for k in range(n):
        u_given = u_all[k * model.NU : (k + 1) * model.NU]
        brake = ca.vertcat(braking_acceleration(x[model.V], dt, box), ca.SX.zeros(model.NU - 3))
        u = keep[k] * u_given + (1.0 - keep[k]) * brake
        out += [x, u]
        x = step(x, u)
    out.append(x)
    return ca.Function(
        "rti_guess",
        [x0, u_all, keep, box],
        [ca.densify(ca.vertcat(*out))],
        ["x0", "u", "keep", "box"],
        ["w"],
    )


def terms_function(tr: Transcription) -> ca.Function:
    """``(w, p) -> terms``: the objective's four terms (dof, image, pose, regularisation),
    stacked, for the plan's cost breakdown."""
    nlp = tr.nlp
    stacked = ca.densify(ca.vertcat(*tr.terms(nlp["x"], nlp["p"])))
    return ca.Function("rti_terms", [nlp["x"], nlp["p"]], [stacked], ["w", "p"], ["terms"])


def constraint_function(tr: Transcription) -> ca.Function:
    """``(w, p) -> g``: the constraints alone, to check the iterate a step ends on."""
    nlp = tr.nlp
    return ca.Function("rti_g", [nlp["x"], nlp["p"]], [ca.densify(nlp["g"])], ["w", "p"], ["g"])


class RealTimeIteration:
    """The compiled QP data function and the HPIPM QP of one transcribed problem;
    ``fingerprint`` keys its compiled library (the NLP's, see CineMpc.fingerprint)."""

    def __init__(
        self,
        tr: Transcription,
        fingerprint: dict[str, object],
        compiled: bool,
        cache_dir: Path | None,
        progress: Callable[[str], object] | None,
    ) -> None:
        fn = qp_function(tr)
        g_fn = constraint_function(tr)
        roll_fn = rollout_function(tr)
        guess_fn = guess_function(tr)
        terms_fn = terms_function(tr)
        functions = [fn, g_fn, roll_fn, guess_fn, terms_fn]
        self.library: codegen.CompiledLibrary | None = None
        if compiled:
            compiler = codegen.find_compiler()
            if compiler is not None:
                fp = {**fingerprint, "rti": "gauss-newton-5"}

                def write(path: str) -> None:
                    cg = ca.CodeGenerator(Path(path).name)
                    for f in functions:
                        cg.add(f)
                    cg.generate(str(Path(path).parent) + "/")

                self.library = codegen.ensure_library(
                    f"cinempc_rti_n{tr.n}",
                    fp,
                    write,
                    compiler,
                    cache_dir,
                    progress,
                )
        if self.library is not None:
            lib = str(self.library.path)
            fn, g_fn, roll_fn, guess_fn, terms_fn = (ca.external(f.name(), lib) for f in functions)
        self._fn, self._g, self._rollout = fn, g_fn, roll_fn
        n = tr.n
        self.layout = lay = qp_layout(tr)
        self._dynamics_rows = lay.row_source < 0
        self._path_rows = np.flatnonzero(~self._dynamics_rows)
        self._path_source = lay.row_source[self._path_rows]
        self._rotation_step = lay.w_index < 0
        self._bounded = np.flatnonzero(~self._rotation_step)
        self._bounded_w = lay.w_index[self._bounded]
        self._lo = np.zeros(len(lay.row_source))
        self._hi = np.zeros(len(lay.row_source))
        h_sp = fn.sparsity_out(0)
        a_sp = fn.sparsity_out(3)
        self._qp = ca.conic(
            "rti_hpipm",
            "hpipm",
            {"h": h_sp, "a": a_sp},
            {
                "N": n,
                # x_0 is not a QP variable, the others step in NXI coordinates (see
                # qp_function).
                "nx": list(lay.nx),
                "nu": list(lay.nu),
                "ng": list(lay.ng),
                "error_on_fail": False,
                "inf": _QP_INF,
                # See _QP_COMPLEMENTARITY_MAX.
                "hpipm": {
                    "iter_max": _QP_ITER_MAX,
                    "mode": "speed_abs",
                    "res_m_max": _QP_COMPLEMENTARITY_MAX,
                },
            },
        )
        self._buffers = Buffers(
            self._fn, self._qp, self._rollout, self._g, lay.input_qp, lay.input_w
        )
        self._guess_in = (
            np.zeros(model.NX),
            np.zeros(n * model.NU),
            np.zeros(n),
            np.zeros(3),
        )
        self._guess_out = np.zeros(tr.nw)
        self._guess = Bound(guess_fn, list(self._guess_in), [self._guess_out])
        self._terms_out = np.zeros(4)
        self._terms = Bound(terms_fn, [self._buffers.w, self._buffers.p], [self._terms_out])

    def guess(
        self, x0: FloatArray, inputs: FloatArray, keep: FloatArray, box: FloatArray
    ) -> FloatArray:
        """:func:`guess_function` at these arrays: the stage-ordered rollout from ``x0``
        of ``inputs`` (N x NU) where ``keep`` is true, of braking where it is not."""
        x_in, u_in, keep_in, box_in = self._guess_in
        x_in[:] = x0
        u_in[:] = inputs.reshape(-1)
        keep_in[:] = keep
        box_in[:] = box
        self._guess.run()
        return self._guess_out.copy()

    def terms(self, w: FloatArray, p: FloatArray) -> FloatArray:
        """The objective's four terms at ``(w, p)`` (see :func:`terms_function`)."""
        b = self._buffers
        b.w[:] = w
        b.p[:] = p
        self._terms.run()
        return self._terms_out.copy()

    def iterate(
        self,
        w0: FloatArray,
        p: FloatArray,
        lbw: FloatArray,
        ubw: FloatArray,
        lbg: FloatArray,
        ubg: FloatArray,
        steps: int,
        tol: float,
        step_tol: float = 1e-3,
        settle: int | None = None,
    ) -> RtiResult:
        """Up to ``steps`` Gauss-Newton steps from ``w0``; stops early at an iterate that
        meets every bound and constraint within ``tol`` (``feasible``) once the step that
        led to it is below ``step_tol`` in every variable (converged), or once ``settle``
        steps are done (default ``steps``). After ``steps``, the last iterate is
        returned, ``feasible`` if it meets the constraints."""
        settle = steps if settle is None else min(settle, steps)
        b = self._buffers
        b.w[:] = w0
        b.p[:] = p
        # The dynamics rows are equalities at zero; the others have the NLP's bounds.
        self._lo[self._path_rows] = lbg[self._path_source]
        self._hi[self._path_rows] = ubg[self._path_source]
        lbw_qp, ubw_qp = lbw[self._bounded_w], ubw[self._bounded_w]
        b.lbx[self._rotation_step] = -np.inf
        b.ubx[self._rotation_step] = np.inf
        feasible = False
        for done in range(1, steps + 1):
            b.qp_data()
            np.subtract(self._lo, b.g_qp, out=b.lba)
            np.subtract(self._hi, b.g_qp, out=b.uba)
            w_qp = b.w[self._bounded_w]
            b.lbx[self._bounded] = lbw_qp - w_qp
            b.ubx[self._bounded] = ubw_qp - w_qp
            if not (b.solve_qp() and np.all(np.isfinite(b.dw))):
                return RtiResult(b.w.copy(), b.g_qp.copy(), done, qp_ok=False, feasible=False)
            b.roll_out()  # b.w: the model's trajectory under the stepped inputs
            converged = float(np.max(np.abs(b.dw))) <= step_tol
            if not (converged or done >= settle):
                continue  # neither the end nor converged: the feasibility check can wait
            # The NLP's own constraint vector (not negated): the plan must meet it.
            b.constraints()
            feasible = within(b.w, b.g, lbw, ubw, lbg, ubg, tol)
            if feasible:
                return RtiResult(b.w.copy(), b.g.copy(), done, qp_ok=True, feasible=True)
        # The last step is always checked (settle <= steps): g is the NLP's at w.
        return RtiResult(b.w.copy(), b.g.copy(), steps, qp_ok=True, feasible=feasible)
