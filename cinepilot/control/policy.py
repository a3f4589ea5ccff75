"""The solve policy: which solver runs a tick's problem, in what order, and when a plan
counts as solved. Apart from the problem (what is solved) and its transcription (how it
is written down): this decides only the sequence.

1. Real-time iteration (rti.py, ``mode = "rti"``): ``rti_iterations`` Gauss-Newton SQP
   steps from the shifted previous plan (fewer once converged), then on to the first
   iterate that meets every constraint, up to RTI_MAX_STEPS_FACTOR times as many; a cold
   start (the engagement) iterates from the zero-input rollout, and the next ticks go on
   from its plan. Where that ends on no feasible iterate, once more from braking as hard
   as allowed (measured: a plan that did not brake, from 7.8 m/s under a 5 m/s limit,
   stalled every QP and both full solvers; from the braking rollout 3 steps gave a
   feasible plan).
2. The rescue first, for RESCUE_FIRST_TICKS ticks after it solved what the main solver
   could not: hard problems come in runs (an engagement, a turn).
3. The full solve (the main solver warm, or its cold variant without a previous plan).
4. The rescue, in what is left of the budget, where the full solve did not converge.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from cinepilot.control.plan import FailureReason, SolveStats
from cinepilot.control.rti import RealTimeIteration, RtiResult
from cinepilot.control.settings import MpcSettings
from cinepilot.control.solvers import Solvers
from cinepilot.core.geometry import FloatArray

#: Largest bound or constraint violation of an RTI iterate that is flown (m, m/s, rotation
#: entries, m^2 for the squared distances): well inside the safety margins.
RTI_FEASIBILITY = 1e-3
#: A real-time iteration that has not met the constraints after its steps goes on for up
#: to this many times as many before the full solve takes over.
RTI_MAX_STEPS_FACTOR = 3
#: After the rescue solved what the main solver could not, it goes first this many ticks.
RESCUE_FIRST_TICKS = 3


@dataclass(frozen=True)
class Outcome:
    """What the policy ended on: the solution (``x``, ``g``) and its stats, or the
    reason nothing usable came out (then ``sol`` is None)."""

    sol: Any
    stats: SolveStats | None
    failure: tuple[FailureReason, str] | None = None


def _run_rti(iterate: Callable[[], RtiResult]) -> RtiResult | None:
    try:
        return iterate()
    except RuntimeError:
        return None


class SolvePolicy:
    """The sequence above over ``solvers`` and ``rti`` (None: full solves only)."""

    def __init__(
        self, settings: MpcSettings, solvers: Solvers, rti: RealTimeIteration | None
    ) -> None:
        self.settings = settings
        self.solvers = solvers
        self.rti = rti
        #: Ticks left on which the rescue solver goes first.
        self.rescue_first = 0

    def run(
        self,
        args: dict[str, FloatArray],
        warm: bool,
        braking_start: Callable[[], FloatArray],
        t0: float,
        c0: float,
        budget_s: float,
    ) -> Outcome:
        """Solve ``args`` (nlpsol's x0, p, lbx, ubx, lbg, ubg); ``warm``: the guess comes
        from a previous plan; ``braking_start``: the RTI's second start; ``t0``/``c0``: the
        solve's wall and thread clocks at its start, against ``budget_s``."""
        s = self.settings
        name = self.solvers.name
        sol: Any = None
        stats: SolveStats | None = None
        rti_iterations = 0
        rti = self.rti
        if rti is not None:
            lbw, ubw, lbg, ubg = args["lbx"], args["ubx"], args["lbg"], args["ubg"]

            def iterate_from(w_start: FloatArray) -> Callable[[], RtiResult]:
                return functools.partial(
                    rti.iterate, w_start, args["p"], lbw, ubw, lbg, ubg,
                    s.rti_iterations * RTI_MAX_STEPS_FACTOR, RTI_FEASIBILITY,
                    settle=s.rti_iterations,
                )  # fmt: skip

            it = _run_rti(iterate_from(args["x0"]))
            rti_iterations = it.iterations if it is not None else 0
            if it is None or not it.feasible:
                again = _run_rti(iterate_from(braking_start()))
                if again is not None:
                    rti_iterations += again.iterations
                    it = again
            if it is not None and it.feasible:
                sol = {"x": it.w, "g": it.g}
                stats = _stats(f"{name}:rti", True, rti_iterations, t0, c0, "rti")
        rescue = self.solvers.rescue
        rescue_tried = False
        if stats is None and self.rescue_first > 0 and rescue is not None and warm:
            self.rescue_first -= 1
            rescue_tried = True
            try:
                tried = _nlpsol(rescue, args, f"{s.rescue_solver}", 0, t0, c0, "rescue first: ")
                if tried[1].success:
                    sol, stats = tried
                else:
                    self.rescue_first = 0
            except RuntimeError:
                self.rescue_first = 0
        if stats is None:
            solver = self.solvers.main if warm else self.solvers.cold
            label = name if not rti_iterations else f"{name}:rti+full"
            try:
                sol, stats = _nlpsol(solver, args, label, rti_iterations, t0, c0)
            except RuntimeError as exc:
                return Outcome(None, None, (FailureReason.SOLVER_ERROR, f"{name} raised: {exc}"))
        left = budget_s - stats.solve_time_s
        if not stats.success and rescue is not None and left > 0.0 and not rescue_tried:
            label = f"{name}+{s.rescue_solver}"
            try:
                sol, stats = _nlpsol(rescue, args, label, stats.iterations, t0, c0)
            except RuntimeError as exc:
                return Outcome(None, stats, (FailureReason.SOLVER_ERROR, f"rescue raised: {exc}"))
            if stats.success and warm:
                self.rescue_first = RESCUE_FIRST_TICKS
        return Outcome(sol, stats)


def _nlpsol(
    solver: Any,
    args: dict[str, FloatArray],
    label: str,
    iterations_before: int,
    t0: float,
    c0: float,
    status_prefix: str = "",
) -> tuple[Any, SolveStats]:
    """One nlpsol call and its stats (iterations counted on from ``iterations_before``);
    raises RuntimeError as the solver does."""
    sol = solver(**args)
    st = solver.stats()
    status = f"{status_prefix}{st.get('return_status', '')}"
    iterations = iterations_before + int(st.get("iter_count", -1))
    return sol, _stats(label, bool(st.get("success", False)), iterations, t0, c0, status)


def _stats(solver: str, success: bool, iterations: int, t0: float, c0: float, status: str
           ) -> SolveStats:  # fmt: skip
    return SolveStats(
        solver=solver,
        success=success,
        iterations=iterations,
        solve_time_s=time.perf_counter() - t0,
        cpu_time_s=time.thread_time() - c0,
        status=status,
    )
