"""The CineMPC optimal-control problem (paper section IV), built once and solved often.

What the problem is (dynamics, cost terms, constraints, bounds and how they relax) is
declared once in :mod:`cinepilot.control.problem`; its transcription there is the CasADi
NLP over the stage-ordered variables x_0, u_0, x_1, u_1, ..., x_N. Which solver runs it
is a setting: fatrop (default; the structure is declared stage by stage) or Ipopt (the
paper's solver), both through ``casadi.nlpsol`` on the very same NLP (:mod:`.solvers`),
and the order they run in is the solve policy (:mod:`.policy`).

Everything that changes between ticks is a parameter or a bound: the initial state, home,
the target predictions, desired values and weights (parameters); lens, speed, altitude,
distance and geofence limits and the baseline's pinned lens (bounds). Nothing is rebuilt
at run time.

``solve`` never raises and never returns non-finite numbers: it returns a :class:`Plan`
or a :class:`SolveFailure` whose ``fallback`` is the rest of the previous plan, then a
hold (:func:`cinepilot.control.fallback.fallback_plan`).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cinepilot.control import codegen
from cinepilot.control.fallback import continue_plan, fallback_plan, hold_plan, shifted_inputs
from cinepilot.control.plan import CostBreakdown, FailureReason, Plan, SolveFailure, SolveStats
from cinepilot.control.policy import RTI_MAX_STEPS_FACTOR, SolvePolicy
from cinepilot.control.problem.declare import FillContext
from cinepilot.control.problem.definition import cinempc_problem
from cinepilot.control.problem.keepouts import People
from cinepilot.control.problem.limits import horizontal_acceleration_rows
from cinepilot.control.problem.terms import reference_velocities
from cinepilot.control.problem.transcription import Transcription, stage_ordered, unpack
from cinepilot.control.references import HorizonReference
from cinepilot.control.rti import RealTimeIteration
from cinepilot.control.settings import MpcSettings, SolverName
from cinepilot.control.solvers import Solvers
from cinepilot.core import model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray

__all__ = [
    "RTI_MAX_STEPS_FACTOR",
    "CineMpc",
    "PinnedLens",
    "horizontal_acceleration_rows",
    "reference_velocities",
    "reference_velocity",
]


@dataclass(frozen=True)
class PinnedLens:
    """The baseline's preset lens (paper section V): intrinsics are not optimised."""

    focal_length_mm: float = 35.0
    focus_distance_m: float = 5.0
    f_number: float = 4.0


def reference_velocity(reference: HorizonReference, i: int, dt_s: float) -> FloatArray:
    """The mean velocity of the targets framed at step ``i`` (0-based) of ``reference``
    (:func:`~cinepilot.control.problem.terms.reference_velocities`)."""
    return reference_velocities(reference, dt_s)[i]


class CineMpc:
    """CineMPC over drone, gimbal and lens. Build once; call :meth:`solve` every tick."""

    def __init__(
        self,
        settings: MpcSettings,
        camera: CameraModel,
        solver: SolverName | None = None,
        pinned_lens: PinnedLens | None = None,
        cache_dir: Path | None = None,
        progress: Callable[[str], object] | None = None,
        compile_rescue: bool = False,
    ) -> None:
        """Build the problem; with ``settings.compiled``, load its compiled functions from
        ``cache_dir`` (default :func:`codegen.cache_dir`), compiling them first if they are
        not there (``progress`` hears one line before that and one after).
        ``compile_rescue`` compiles the rescue solver's functions as well (the daemon
        does: its rescues are its tail; elsewhere the rescue runs interpreted)."""
        self.settings = settings
        self.camera = camera
        self.solver_name: SolverName = solver or settings.solver
        self.pinned_lens = pinned_lens
        self.problem = cinempc_problem(settings, camera, pinned_lens is not None)
        self.transcription = tr = Transcription(self.problem)
        self._nw, self._ng = tr.nw, tr.ng
        self._nlp = tr.nlp
        self._terms = tr.terms
        self._lbw, self._ubw, self._lbg, self._ubg = tr.lbw, tr.ubw, tr.lbg, tr.ubg
        self._solvers = Solvers(
            tr, settings, self.solver_name, self.fingerprint, cache_dir, progress, compile_rescue
        )
        #: The compiled library in use (None: interpreted functions) and why, in words.
        self.library: codegen.CompiledLibrary | None = self._solvers.library
        self.code_status = self._solvers.code_status
        self.rescue_library = self._solvers.rescue_library
        self._rti: RealTimeIteration | None = None
        if settings.mode == "rti":
            compiled = settings.compiled and self.library is not None
            self._rti = RealTimeIteration(tr, self.fingerprint(), compiled, cache_dir, progress)
        self._policy = SolvePolicy(settings, self._solvers, self._rti)
        # The solver's last finite iterate (converged or not): the next solve starts from
        # it when the caller has no better plan (e.g. after a failure).
        self._last_iterate: Plan | None = None
        #: The last solve's first call, for warm_up().
        self._warm_up_call: Callable[[], object] | None = None

    def fingerprint(self, plugin: str | None = None) -> dict[str, object]:
        """Everything of this problem that enters the generated code: its shape and the
        settings written into expressions (limits and weights given per call are not),
        the declarations and the solver plugin (fatrop and Ipopt evaluate differently
        shaped functions)."""
        s = self.settings
        tr = self.transcription
        return {
            "plugin": plugin or self.solver_name,
            "nx": model.NX,
            "nu": model.NU,
            "horizon": s.horizon,
            "dt_s": s.dt_s,
            "max_targets": s.max_targets,
            "max_points_per_target": s.max_points_per_target,
            "rotation_norm_smoothing": s.rotation_norm_smoothing,
            "image_huber_px": s.image_huber_px,
            "regularisation": asdict(s.regularisation),
            "camera": asdict(self.camera),
            "problem": self.problem.fingerprint(),
            "nw": tr.nw,
            "ng": tr.ng,
            "np": tr.layout.size,
        }

    @property
    def horizon(self) -> int:
        return self.settings.horizon

    def forget(self) -> None:
        """Forget the last iterate and which solver went first: the next solve starts
        only from what it is given."""
        self._last_iterate = None
        self._policy.rescue_first = 0
        self._warm_up_call = None

    def initial_guess(self, x0: FloatArray, warm_start: Plan | None, now_s: float) -> FloatArray:
        """Stage-ordered guess: the previous plan shifted to ``now_s``, else a rollout of
        zero input from the current state (never zeros: the aperture would be 0). With
        the real-time iteration, one compiled call (rti.guess_function): the inputs
        ``continue_plan`` would fly (fallback.shifted_inputs) and the braking after them,
        rolled out from ``x0``."""
        n = self.horizon
        s = self.settings
        usable = warm_start is not None and warm_start.dt_s == s.dt_s and now_s < warm_start.end_s
        box = s.safety.plan_acceleration_box_m_s2
        if self._rti is not None:
            if usable and warm_start is not None:
                inputs, kept = shifted_inputs(warm_start, now_s, n)
                return self._rti.guess(x0, inputs, kept.astype(float), np.asarray(box))
            return self._rti.guess(x0, np.zeros((n, model.NU)), np.ones(n), np.asarray(box))
        if usable and warm_start is not None:
            guess_plan = continue_plan(warm_start, now_s, n, box)
            states = guess_plan.states.copy()
            inputs = guess_plan.inputs.copy()
        else:
            states = np.zeros((n + 1, model.NX))
            inputs = np.zeros((n, model.NU))
        # Anchored on the measured state: the shifted (or zero) inputs rolled out from it.
        states[0] = x0
        for k in range(n):
            states[k + 1] = model.step(states[k], inputs[k], s.dt_s)
        return stage_ordered(states, inputs)

    def _context(
        self, x0: FloatArray, reference: HorizonReference, home_ned_m: FloatArray
    ) -> FillContext:
        if len(reference.steps) != self.horizon:
            raise ValueError(
                f"reference has {len(reference.steps)} steps, the horizon is {self.horizon}"
            )
        return FillContext(x0, reference, np.asarray(home_ned_m, dtype=float), self.settings)

    def parameters(
        self, x0: FloatArray, reference: HorizonReference, home_ned_m: FloatArray
    ) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        """(parameter vector, mask of target slots in use per stage (N x max_targets))."""
        ctx = self._context(x0, reference, home_ned_m)
        return self.transcription.fill(ctx), People.from_settings(self.settings).centres(ctx)[1]

    def solve(
        self,
        state: FloatArray,
        reference: HorizonReference,
        now_s: float,
        warm_start: Plan | None = None,
        home_ned_m: FloatArray | None = None,
        time_budget_s: float | None = None,
    ) -> Plan | SolveFailure:
        """Plan from ``state`` (the snapshot at ``now_s``) towards ``reference``.

        Never raises. On any failure the result carries a fallback plan: the rest of
        ``warm_start`` (the previous plan) from ``now_s``, then a hold.
        """
        # The solve's time is the whole call's: the problem's parameters, bounds and
        # guess are part of what the caller waits for.
        t0 = time.perf_counter()
        c0 = time.thread_time()
        # What warm_up() repeats: this whole call, its set-up as much as its solvers.
        self._warm_up_call = functools.partial(
            self.solve, state, reference, now_s, warm_start, home_ned_m, time_budget_s
        )
        s = self.settings
        budget = s.time_budget_s if time_budget_s is None else time_budget_s
        x0 = np.array(state, dtype=float).reshape(-1)
        home = np.zeros(3) if home_ned_m is None else np.asarray(home_ned_m, dtype=float)

        def fail(
            reason: FailureReason, message: str, stats: SolveStats | None = None
        ) -> SolveFailure:
            return SolveFailure(reason, message, self.fallback(x0, now_s, warm_start), stats)

        if x0.shape != (model.NX,) or not np.all(np.isfinite(x0)) or not np.all(np.isfinite(home)):
            return SolveFailure(
                FailureReason.INVALID_INPUT,
                "state or home is not a finite vector",
                self._fallback(None, now_s, warm_start),
            )
        x0 = model.renormalise(x0)
        if self.pinned_lens is not None:
            pl = self.pinned_lens
            x0[model.LENS] = [pl.focal_length_mm, pl.focus_distance_m, pl.f_number]
        if not (budget > 0.0):
            return fail(FailureReason.NO_TIME, f"time budget {budget} s leaves no time to solve")
        try:
            ctx = self._context(x0, reference, home)
            p = self.transcription.fill(ctx)
        except (ValueError, TypeError) as exc:
            return fail(FailureReason.INVALID_INPUT, f"reference rejected: {exc}")
        if not np.all(np.isfinite(p)):
            return fail(FailureReason.INVALID_INPUT, "reference holds non-finite numbers")
        lbw, ubw, lbg, ubg = self.transcription.bounds(ctx)
        guess = warm_start
        if (guess is None or guess.kind == "hold") and self._last_iterate is not None:
            guess = self._last_iterate
        if guess is not None and not (guess.stamp_s <= now_s < guess.end_s):
            guess = None
        w0 = np.clip(self.initial_guess(x0, guess, now_s), lbw, ubw)

        def braking_start() -> FloatArray:
            box = s.safety.plan_acceleration_box_m_s2
            braking = hold_plan(x0, now_s, s.dt_s, self.horizon, box)
            return np.clip(self.initial_guess(x0, braking, now_s), lbw, ubw)

        args = {"x0": w0, "p": p, "lbx": lbw, "ubx": ubw, "lbg": lbg, "ubg": ubg}
        out = self._policy.run(args, guess is not None, braking_start, t0, c0, budget)
        stats = out.stats
        if out.failure is not None:
            return fail(*out.failure, stats)
        assert stats is not None
        w = np.asarray(out.sol["x"], dtype=float).reshape(-1)
        if not np.all(np.isfinite(w)):
            self._last_iterate = None
            return fail(FailureReason.NON_FINITE, "solver returned non-finite numbers", stats)
        states, inputs = unpack(w, self.horizon)
        self._last_iterate = Plan(stamp_s=now_s, dt_s=s.dt_s, states=states, inputs=inputs)
        if not stats.success:
            return fail(FailureReason.NOT_CONVERGED, f"{self.solver_name}: {stats.status}", stats)
        if stats.solve_time_s > budget:
            return fail(
                FailureReason.TIMEOUT,
                f"solve took {stats.solve_time_s * 1e3:.1f} ms, budget {budget * 1e3:.1f} ms",
                stats,
            )
        if self._rti is not None:
            terms = [float(v) for v in self._rti.terms(w, p)]
        else:
            terms = [float(v) for v in self._terms(w, p)]
        if not all(math.isfinite(v) for v in terms):
            return fail(FailureReason.NON_FINITE, "cost terms are not finite", stats)
        return Plan(
            stamp_s=now_s,
            dt_s=s.dt_s,
            states=states,
            inputs=inputs,
            costs=CostBreakdown(*terms),
            stats=stats,
            kind="mpc",
        )

    def warm_up(self) -> bool:
        """Repeat the last solve (the whole call: its parameters, bounds and guess, and
        the solvers it ran) and discard its result: nothing this object keeps changes,
        the next solve is the same. For a process that sleeps between ticks: after ~0.3 s
        idle the same solve takes twice as long here (cold caches, the CPU's wake-up), so
        calling this just before the next tick is due keeps the tick's own solve fast.
        False: nothing to repeat yet or the call raised."""
        call = self._warm_up_call
        if call is None:
            return False
        kept = (self._last_iterate, self._policy.rescue_first, self._warm_up_call)
        try:
            call()
        except RuntimeError:
            return False
        finally:
            self._last_iterate, self._policy.rescue_first, self._warm_up_call = kept
        return True

    def fallback(self, x0: FloatArray, now_s: float, previous: Plan | None) -> Plan:
        """The rest of the previous plan from ``now_s``, then a hold (braking)."""
        return self._fallback(x0, now_s, previous)

    def _fallback(self, x0: FloatArray | None, now_s: float, previous: Plan | None) -> Plan:
        s = self.settings
        box = s.safety.plan_acceleration_box_m_s2
        return fallback_plan(x0, now_s, previous, s.dt_s, self.horizon, box)
