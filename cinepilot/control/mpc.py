"""The CineMPC optimal-control problem (paper section IV), built once and solved often.

What the problem is (costs, constraints) is written here once as a CasADi NLP over the
stage-ordered variables x_0, u_0, x_1, u_1, ..., x_N. Which solver runs it is a setting:
fatrop (default; the structure is declared stage by stage) or Ipopt (the paper's solver),
both through ``casadi.nlpsol`` on the very same NLP, so they solve identical problems.

Everything that changes between ticks is a parameter or a bound: the initial state, home,
the target predictions, desired values and weights (parameters); lens, speed, altitude,
distance and geofence limits and the baseline's pinned lens (bounds). Nothing is rebuilt
at run time.

``solve`` never raises and never returns non-finite numbers: it returns a :class:`Plan`
or a :class:`SolveFailure` whose ``fallback`` is the rest of the previous plan, then a
hold (:mod:`cinepilot.control.fallback`).

By default the NLP's functions (objective, constraints, their Jacobians and the Hessian
of the Lagrangian) run as compiled C from the solver cache (:mod:`.codegen`); the
interpreted CasADi functions are the fallback without a compiler and give the same plan.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from cinepilot.control import codegen
from cinepilot.control.fallback import continue_plan, hold_plan, shifted_inputs
from cinepilot.control.plan import CostBreakdown, FailureReason, Plan, SolveFailure, SolveStats
from cinepilot.control.references import HorizonReference
from cinepilot.control.rti import RealTimeIteration, RtiResult
from cinepilot.control.settings import MpcSettings, SolverName
from cinepilot.core import costs, model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray, camera_pitch_sine, camera_roll_sine

_FOCUS_PARAMS = 5  # near*, 1/far*, far scale, w_near, w_far
_MOTION_PARAMS = 3  # velocity the camera is damped towards (the framed targets' mean), NED
_TARGET_PARAMS = 15  # position (3), d*, w_d, desired rotation (9, row-major), w_R
_POINT_PARAMS = 6  # position (3), desired pixel (2), weight
_PATH_FIXED = 4  # speed, geofence, pitch, roll
#: Rows of the horizontal acceleration's polygon per input (model.HORIZONTAL_FACES).
_ACCELERATION_ROWS = len(model.HORIZONTAL_ACCELERATION_DIRECTIONS)

#: Largest bound or constraint violation of an RTI iterate that is flown (m, m/s, rotation
#: entries, m^2 for the squared distances): well inside the safety margins.
_RTI_FEASIBILITY = 1e-3
#: A real-time iteration that has not met the constraints after its steps goes on for up
#: to this many times as many before the full solve takes over.
RTI_MAX_STEPS_FACTOR = 3

#: After the rescue solved what the main solver could not, it goes first this many ticks.
_RESCUE_FIRST_TICKS = 3

_log = logging.getLogger("cinepilot.solver")
#: The fallback to interpreted functions is said once per process, not once per build.
_said_interpreted = False


@dataclass(frozen=True)
class PinnedLens:
    """The baseline's preset lens (paper section V): intrinsics are not optimised."""

    focal_length_mm: float = 35.0
    focus_distance_m: float = 5.0
    f_number: float = 4.0


def reference_velocity(reference: HorizonReference, i: int, dt_s: float) -> FloatArray:
    """The mean velocity of the targets framed at step ``i`` (0-based) of ``reference``:
    the finite difference of their predicted positions to the neighbouring step (the
    predictions are the tracker's). Zero where nothing is framed or the horizon has one
    step: the camera is damped towards a hover."""
    return reference_velocities(reference, dt_s)[i]


def reference_velocities(reference: HorizonReference, dt_s: float) -> FloatArray:
    """:func:`reference_velocity` at every step (N x 3), in one pass."""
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


class _Layout:
    """Offsets of the parameter vector: globals, then one block per stage k = 1..N."""

    def __init__(self, settings: MpcSettings) -> None:
        self.n = settings.horizon
        self.max_targets = settings.max_targets
        self.max_points = settings.max_targets * settings.max_points_per_target
        self.stage_size = (
            _FOCUS_PARAMS
            + _MOTION_PARAMS
            + self.max_targets * _TARGET_PARAMS
            + self.max_points * _POINT_PARAMS
        )
        self.globals_size = model.NX + 3
        self.size = self.globals_size + self.n * self.stage_size

    def stage(self, k: int) -> int:
        """Offset of stage k's block (k = 1..N)."""
        return self.globals_size + (k - 1) * self.stage_size

    def target(self, k: int, i: int) -> int:
        return self.stage(k) + _FOCUS_PARAMS + _MOTION_PARAMS + i * _TARGET_PARAMS

    def motion(self, k: int) -> int:
        """Offset of stage k's reference velocity."""
        return self.stage(k) + _FOCUS_PARAMS

    def point(self, k: int, j: int) -> int:
        return self.target(k, self.max_targets) + j * _POINT_PARAMS


def _run_rti(iterate: Callable[[], RtiResult]) -> RtiResult | None:
    try:
        return iterate()
    except RuntimeError:
        return None


def _stage_ordered(states: FloatArray, inputs: FloatArray) -> FloatArray:
    """The decision vector x_0, u_0, x_1, ..., x_N of a plan's states and inputs."""
    n = inputs.shape[0]
    stride = model.NX + model.NU
    w = np.empty(n * stride + model.NX)
    for k in range(n):
        w[k * stride : k * stride + model.NX] = states[k]
        w[k * stride + model.NX : (k + 1) * stride] = inputs[k]
    w[n * stride :] = states[n]
    return w


def horizontal_acceleration_rows(u: Any) -> Any:
    """The input's horizontal acceleration along the polygon's non-axis face normals
    (model.HORIZONTAL_ACCELERATION_DIRECTIONS), each bounded by +-the face distance."""
    d = model.HORIZONTAL_ACCELERATION_DIRECTIONS
    return ca.vertcat(*[float(c) * u[0] + float(e) * u[1] for c, e in d])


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
        self._layout = _Layout(settings)
        self._n_path = settings.max_targets + _PATH_FIXED
        self._cache_dir = cache_dir
        self._progress = progress
        self._compile_rescue = compile_rescue
        #: The compiled library in use (None: interpreted functions) and why, in words.
        self.library: codegen.CompiledLibrary | None = None
        self.code_status = "interpreted (compiled = false)"
        self._build()

    # ----------------------------------------------------------------------------- build
    def _build(self) -> None:
        s = self.settings
        n = s.horizon
        lay = self._layout
        g_step = model.symbolic_step(s.dt_s)

        xs = [ca.SX.sym(f"x{k}", model.NX) for k in range(n + 1)]
        us = [ca.SX.sym(f"u{k}", model.NU) for k in range(n)]
        p = ca.SX.sym("p", lay.size)
        x_init = p[0 : model.NX]
        home = p[model.NX : model.NX + 3]

        dof_terms: list[Any] = []
        image_terms: list[Any] = []
        pose_terms: list[Any] = []
        reg_terms: list[Any] = []
        g: list[Any] = []
        ng: list[int] = []

        for k in range(n + 1):
            rows = 0
            if k < n:
                g.append(xs[k + 1] - g_step(xs[k], us[k]))
                rows += model.NX
                reg_terms.append(self._regularisation(us[k]))
            if k == 0:
                g.append(xs[0] - x_init)
                rows += model.NX
            else:
                path = self._path_constraints(xs[k], p, k, home)
                g.append(path)
                rows += path.shape[0]
                dof, image, pose = self._stage_costs(xs[k], p, k)
                reg_terms.append(self._velocity_damping(xs[k], p, k))
                dof_terms.append(dof)
                image_terms.append(image)
                pose_terms.append(pose)
            if k < n:
                g.append(horizontal_acceleration_rows(us[k]))
                rows += _ACCELERATION_ROWS
            ng.append(rows)

        w = []
        for k in range(n):
            w += [xs[k], us[k]]
        w.append(xs[n])
        w_all = ca.vertcat(*w)
        j_dof = ca.sum1(ca.vertcat(*dof_terms))
        j_image = ca.sum1(ca.vertcat(*image_terms))
        j_pose = ca.sum1(ca.vertcat(*pose_terms))
        j_reg = ca.sum1(ca.vertcat(*reg_terms))
        objective = j_dof + j_image + j_pose + j_reg
        g_all = ca.vertcat(*g)

        self._nw = int(w_all.shape[0])
        self._ng = int(g_all.shape[0])
        self._equality = np.zeros(self._ng, dtype=bool)
        self._terms = ca.Function("terms", [w_all, p], [j_dof, j_image, j_pose, j_reg])

        nlp = {"x": w_all, "p": p, "f": objective, "g": g_all}
        self._nlp = nlp
        if self.solver_name == "fatrop":
            opts: dict[str, Any] = {
                "expand": True,
                "structure_detection": "manual",
                "N": n,
                "nx": [model.NX] * (n + 1),
                "nu": [model.NU] * n + [0],
                "ng": [rows - (model.NX if k < n else 0) for k, rows in enumerate(ng)],
                "fatrop": {
                    "print_level": 0,
                    "max_iter": s.max_iterations,
                    "tol": s.tolerance,
                    "mu_init": s.barrier_init,
                },
                "print_time": False,
                "error_on_fail": False,
            }
        else:
            opts = {
                "expand": True,
                "ipopt": {
                    "print_level": 0,
                    "sb": "yes",
                    "max_iter": s.max_iterations,
                    "tol": s.tolerance,
                    "max_wall_time": max(s.time_budget_s, 1e-3),
                    "mu_init": s.barrier_init,
                },
                "print_time": False,
                "error_on_fail": False,
            }
        inner = "fatrop" if self.solver_name == "fatrop" else "ipopt"
        cold_opts = dict(opts)
        cold_opts[inner] = {**opts[inner], "max_iter": s.max_iterations_cold}
        self._solver = ca.nlpsol("cinempc", self.solver_name, nlp, opts)
        source: Any = nlp
        if s.compiled:
            library = self._compiled_library(self._solver)
            if library is not None:
                source = str(library.path)
                # The library holds the expanded functions already.
                opts = {k: v for k, v in opts.items() if k != "expand"}
                cold_opts = {k: v for k, v in cold_opts.items() if k != "expand"}
                self._solver = ca.nlpsol("cinempc", self.solver_name, source, opts)
                self._check_loaded(self._solver, library)
        self._cold_solver = ca.nlpsol("cinempc_cold", self.solver_name, source, cold_opts)
        self._rti: RealTimeIteration | None = None
        if s.mode == "rti":
            self._rti = RealTimeIteration(
                self, s.compiled and self.library is not None, self._cache_dir, self._progress
            )
        self._rescue: ca.Function | None = None
        self.rescue_library: codegen.CompiledLibrary | None = None
        if s.rescue_solver is not None and s.rescue_solver != self.solver_name:
            rescue_opts: dict[str, Any] = {
                "expand": True,
                "ipopt": {
                    "print_level": 0,
                    "sb": "yes",
                    "max_iter": s.max_iterations_cold,
                    "tol": s.tolerance,
                    "mu_init": s.barrier_init,
                    # The whole solve is checked against the budget afterwards; this
                    # bounds how far past it a rescue can run.
                    "max_wall_time": max(s.time_budget_s, 1e-3),
                },
                "print_time": False,
                "error_on_fail": False,
            }
            self._rescue = ca.nlpsol("cinempc_rescue", s.rescue_solver, nlp, rescue_opts)
            # The daemon's rescue runs on the hard problems (engagement, turns) where
            # every millisecond shows in the tail: compiled too, where asked.
            if s.compiled and self.library is not None and self._compile_rescue:
                lib = self._compiled_library(self._rescue, s.rescue_solver)
                if lib is not None:
                    self.rescue_library = lib
                    rescue_opts.pop("expand")
                    self._rescue = ca.nlpsol(
                        "cinempc_rescue", s.rescue_solver, str(lib.path), rescue_opts
                    )
                    self._check_loaded(self._rescue, lib)
        # The solver's last finite iterate (converged or not) and its time: the next solve
        # starts from it when the caller has no better plan (e.g. after a failure).
        self._last_iterate: Plan | None = None
        #: Ticks left on which the rescue solver goes first (see solve()).
        self._rescue_first = 0
        #: The last solve's first call, for warm_up().
        self._warm_up_call: Callable[[], object] | None = None
        self._build_bounds_template()

    def fingerprint(self, plugin: str | None = None) -> dict[str, object]:
        """Everything of this problem that enters the generated code: its shape and the
        settings written into expressions (limits and weights given per call are not),
        and the solver plugin (fatrop and Ipopt evaluate differently shaped functions)."""
        s = self.settings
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
            "nw": self._nw,
            "ng": self._ng,
            "np": self._layout.size,
        }

    def _compiled_library(
        self, solver: ca.Function, plugin: str | None = None
    ) -> codegen.CompiledLibrary | None:
        """The compiled library of ``solver`` (a ``plugin`` nlpsol of this NLP); None:
        keep the interpreted functions. Only the main solver's library sets
        :attr:`library` and :attr:`code_status`."""
        global _said_interpreted
        plugin = plugin or self.solver_name
        main = plugin == self.solver_name
        compiler = codegen.find_compiler()
        if compiler is None:
            if main:
                self.code_status = "interpreted: no C compiler found (set CC or install gcc)"
            if not _said_interpreted:
                _said_interpreted = True
                _log.warning(
                    "no C compiler found (CC unset and no cc/gcc/clang on PATH): the MPC "
                    "runs on CasADi's interpreted functions, about twice as slow"
                )
            return None
        progress = self._progress
        try:
            library = codegen.ensure_library(
                f"cinempc_{plugin}_n{self.settings.horizon}",
                self.fingerprint(plugin),
                lambda path: codegen.write_solver_source(solver, path),
                compiler,
                self._cache_dir,
                progress,
            )
        except codegen.CodegenError as exc:
            _log.warning("%s: interpreted: compiling failed: %s", plugin, exc)
            if main:
                self.code_status = f"interpreted: compiling failed: {exc}"
            return None
        if library is None or not main:
            return library
        self.library = library
        if library.built:
            self.code_status = f"compiled in {library.build_time_s:.1f} s: {library.path}"
            if progress is not None:
                progress(f"solver compiled in {library.build_time_s:.1f} s")
        else:
            self.code_status = f"compiled, loaded from the cache: {library.path}"
        return library

    def _check_loaded(self, solver: ca.Function, library: codegen.CompiledLibrary) -> None:
        # A stale or foreign library of another shape must not be flown.
        if solver.size_in("x0") != (self._nw, 1) or solver.size_in("p") != (self._layout.size, 1):
            raise codegen.CodegenError(
                f"{library.path} does not match this problem: {solver.size_in('x0')} "
                f"variables, expected {self._nw}; delete it to rebuild"
            )

    def _velocity_damping(self, x: Any, p: Any, k: int) -> Any:
        """The camera's velocity against the framed targets' (stage k's reference
        velocity): without it a horizon of 1.5 s ends wherever its last image error is
        least, at any speed, and the next plan brakes what this one sped up (a bang-bang
        plan at the acceleration limit)."""
        o = self._layout.motion(k)
        return self.settings.regularisation.velocity_match * ca.sumsqr(x[model.V] - p[o : o + 3])

    def _regularisation(self, u: Any) -> Any:
        r = self.settings.regularisation
        return (
            r.acceleration * ca.sumsqr(u[model.ACC])
            + r.gimbal_rate * ca.sumsqr(u[model.OMEGA])
            + r.focal_rate * u[6] ** 2
            + r.focus_rate * u[7] ** 2
            + r.f_number_rate * u[8] ** 2
        )

    def _stage_costs(self, x: Any, p: Any, k: int) -> tuple[Any, Any, Any]:
        s = self.settings
        lay = self._layout
        rot = model.rotation_of(x)
        pos = x[model.P]
        f_mm, focus_m, f_number = x[model.FOCAL], x[model.FOCUS], x[model.APERTURE]
        o = lay.stage(k)
        dof = costs.dof_cost(
            f_mm,
            f_number,
            focus_m,
            self.camera.coc_mm,
            p[o],
            p[o + 1],
            p[o + 2],
            p[o + 3],
            p[o + 4],
        )
        pose: Any = s.regularisation.camera_roll * camera_roll_sine(rot) ** 2
        for i in range(lay.max_targets):
            t = lay.target(k, i)
            target_pos = p[t : t + 3]
            pose += costs.distance_cost(pos, target_pos, p[t + 3], p[t + 4])
            desired = ca.reshape(p[t + 5 : t + 14], 3, 3).T  # row-major in the vector
            pose += costs.rotation_cost(rot, desired, p[t + 14], s.rotation_norm_smoothing)
        image: Any = 0
        for j in range(lay.max_points):
            q = lay.point(k, j)
            image += costs.image_cost(
                self.camera,
                rot,
                pos,
                f_mm,
                p[q : q + 3],
                p[q + 3 : q + 5],
                p[q + 5],
                s.image_huber_px,
            )
        return dof, image, pose

    def _path_constraints(self, x: Any, p: Any, k: int, home: Any) -> Any:
        lay = self._layout
        pos = x[model.P]
        rot = model.rotation_of(x)
        rows = []
        for i in range(lay.max_targets):
            t = lay.target(k, i)
            rows.append(ca.sumsqr(pos - p[t : t + 3]))
        rows.append(ca.sumsqr(x[model.V]))
        rows.append(ca.sumsqr(pos[0:2] - home[0:2]))
        rows.append(camera_pitch_sine(rot))
        rows.append(camera_roll_sine(rot))
        return ca.vertcat(*rows)

    def _build_bounds_template(self) -> None:
        s = self.settings
        n = s.horizon
        inf = math.inf
        lim, lens = s.safety, s.lens
        face = lim.plan_acceleration_box_m_s2[0]
        u_lo = np.array(
            [-a for a in lim.plan_acceleration_box_m_s2]
            + [-lim.max_gimbal_rate_rad_s] * 3
            + [-lens.focal_rate_mm_s, -lens.focus_rate_m_s, -lens.f_number_rate_1_s]
        )
        if self.pinned_lens is not None:
            u_lo[model.LENS_RATES] = 0.0
        x_lo = np.full(model.NX, -inf)
        x_hi = np.full(model.NX, inf)
        x_lo[model.V] = -lim.max_speed_m_s
        x_hi[model.V] = lim.max_speed_m_s
        # No bounds on the rotation entries: the dynamics keep R on SO(3), and entries at
        # exactly +-1 against a bound would pin the interior-point barrier.
        if self.pinned_lens is None:
            x_lo[model.LENS] = [
                lens.focal_length_mm.low,
                lens.focus_distance_m.low,
                lens.f_number.low,
            ]
            x_hi[model.LENS] = [
                lens.focal_length_mm.high,
                lens.focus_distance_m.high,
                lens.f_number.high,
            ]
        lbw, ubw = [], []
        for k in range(n + 1):
            if k == 0:
                lbw.append(np.full(model.NX, -inf))
                ubw.append(np.full(model.NX, inf))
            else:
                lbw.append(x_lo.copy())
                ubw.append(x_hi.copy())
            if k < n:
                lbw.append(u_lo.copy())
                ubw.append(-u_lo.copy())
        self._lbw = np.concatenate(lbw)
        self._ubw = np.concatenate(ubw)
        # Index of the down position of every x_k, k >= 1, for the altitude bounds per call.
        stride = model.NX + model.NU
        self._down_index = np.array([k * stride + 2 for k in range(1, n + 1)])
        # And of every x_k's velocity (k >= 1, N x 3), for the recoverable speed box.
        self._velocity_index = np.array(
            [[k * stride + model.V.start + i for i in range(3)] for k in range(1, n + 1)]
        )

        lbg, ubg = [], []
        path_lo = np.concatenate(
            [
                np.full(s.max_targets, lim.min_target_distance_m**2),
                [
                    -inf,
                    -inf,
                    math.sin(lim.gimbal_pitch_rad.low),
                    -math.sin(lim.max_camera_roll_rad),
                ],
            ]
        )
        path_hi = np.concatenate(
            [
                np.full(s.max_targets, inf),
                [
                    lim.max_speed_m_s**2,
                    lim.geofence_radius_m**2,
                    math.sin(lim.gimbal_pitch_rad.high),
                    math.sin(lim.max_camera_roll_rad),
                ],
            ]
        )
        self._target_rows: list[int] = []
        row = 0
        for k in range(n + 1):
            if k < n:
                lbg.append(np.zeros(model.NX))
                ubg.append(np.zeros(model.NX))
                row += model.NX
            if k == 0:
                lbg.append(np.zeros(model.NX))
                ubg.append(np.zeros(model.NX))
                row += model.NX
            else:
                lbg.append(path_lo.copy())
                ubg.append(path_hi.copy())
                self._target_rows.append(row)
                row += self._n_path
            if k < n:
                lbg.append(np.full(_ACCELERATION_ROWS, -face))
                ubg.append(np.full(_ACCELERATION_ROWS, face))
                row += _ACCELERATION_ROWS
        self._lbg = np.concatenate(lbg)
        self._ubg = np.concatenate(ubg)

    # ----------------------------------------------------------------------------- solve
    @property
    def horizon(self) -> int:
        return self.settings.horizon

    def forget(self) -> None:
        """Forget the last iterate and which solver went first: the next solve starts
        only from what it is given."""
        self._last_iterate = None
        self._rescue_first = 0
        self._warm_up_call = None

    def initial_guess(self, x0: FloatArray, warm_start: Plan | None, now_s: float) -> FloatArray:
        """Stage-ordered guess: the previous plan shifted to ``now_s``, else a rollout of
        zero input from the current state (never zeros: the aperture would be 0)."""
        n = self.horizon
        s = self.settings
        if self._rti is not None:
            return self._rti_guess(x0, warm_start, now_s)
        if warm_start is not None and warm_start.dt_s == s.dt_s and now_s < warm_start.end_s:
            guess_plan = continue_plan(warm_start, now_s, n, s.safety.plan_acceleration_box_m_s2)
            states = guess_plan.states.copy()
            inputs = guess_plan.inputs.copy()
        else:
            states = np.zeros((n + 1, model.NX))
            inputs = np.zeros((n, model.NU))
        # Anchored on the measured state: the shifted (or zero) inputs rolled out from it.
        states[0] = x0
        for k in range(n):
            states[k + 1] = model.step(states[k], inputs[k], s.dt_s)
        return _stage_ordered(states, inputs)

    def _rti_guess(self, x0: FloatArray, warm_start: Plan | None, now_s: float) -> FloatArray:
        """:meth:`initial_guess` through the compiled rollout (rti.guess_function): the
        inputs ``continue_plan`` would fly from ``warm_start`` (fallback.shifted_inputs)
        and the braking after them, rolled out from ``x0`` in one call instead of 2N numpy
        model steps (the braking from the states of that rollout, not of the previous
        plan's sample). No usable plan: the zero input."""
        assert self._rti is not None
        n = self.horizon
        s = self.settings
        box = np.asarray(s.safety.plan_acceleration_box_m_s2, dtype=float)
        if warm_start is not None and warm_start.dt_s == s.dt_s and now_s < warm_start.end_s:
            inputs, kept = shifted_inputs(warm_start, now_s, n)
            return self._rti.guess(x0, inputs, kept.astype(float), box)
        return self._rti.guess(x0, np.zeros((n, model.NU)), np.ones(n), box)

    def parameters(
        self, x0: FloatArray, reference: HorizonReference, home_ned_m: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """(parameter vector, mask of target slots in use per stage (N x max_targets))."""
        lay = self._layout
        if len(reference.steps) != self.horizon:
            raise ValueError(
                f"reference has {len(reference.steps)} steps, the horizon is {self.horizon}"
            )
        n = self.horizon
        n_targets, n_points = lay.max_targets, lay.max_points
        p = np.zeros(lay.size)
        p[0 : model.NX] = x0
        p[model.NX : model.NX + 3] = home_ned_m
        used = np.zeros((n, n_targets), dtype=bool)
        per_target = self.settings.max_points_per_target
        focus = np.empty((n, _FOCUS_PARAMS))
        # Unused target slots sit far away with zero weight and no distance constraint.
        targets = np.zeros((n, n_targets, _TARGET_PARAMS))
        targets[:, :, 0:3] = x0[model.P] + np.array([1000.0, 0.0, 0.0])
        targets[:, :, 5:14] = np.eye(3).reshape(9)
        points = np.zeros((n, n_points, _POINT_PARAMS))
        for k, step in enumerate(reference.steps):
            fr = step.focus
            # The inverse-distance far error is scaled by Df*^2 (see costs.dof_cost), capped
            # at four times the desired near limit: continuous as Df* blends to infinity.
            inv_far = 0.0 if math.isinf(fr.far_m) else 1.0 / fr.far_m
            scale = min(fr.far_m, 4.0 * max(fr.near_m, 1.0)) ** 2
            focus[k] = (fr.near_m, inv_far, scale, fr.near_weight, fr.far_weight)
            if len(step.targets) > n_targets:
                raise ValueError(
                    f"{len(step.targets)} targets, the problem was built for {n_targets}"
                )
            for i, tr in enumerate(step.targets):
                row = targets[k, i]
                row[0:3] = tr.position_ned_m
                row[3] = tr.desired_distance_m
                row[4] = tr.distance_weight
                row[5:14] = np.asarray(tr.desired_camera_rotation, dtype=float).reshape(9)
                row[14] = tr.rotation_weight
                used[k, i] = True
            counts: dict[str, int] = {}
            # Zero-weight points (e.g. the outgoing shot's points at the end of a blend)
            # contribute nothing: they take no slot.
            active_points = [pr for pr in step.points if pr.weight != 0.0]
            for j, pr in enumerate(active_points):
                if j >= n_points or counts.get(pr.target_id, 0) >= per_target:
                    raise ValueError(
                        f"too many image points: the problem was built for {per_target} per "
                        f"target and {n_points} in all"
                    )
                counts[pr.target_id] = counts.get(pr.target_id, 0) + 1
                row = points[k, j]
                row[0:3] = pr.position_ned_m
                row[3:5] = pr.desired_px
                row[5] = pr.weight
        # Stage k's block (k = 1..N): focus, motion, target slots, point slots (_Layout).
        stages = p[lay.globals_size :].reshape(n, lay.stage_size)
        stages[:, 0:_FOCUS_PARAMS] = focus
        o = _FOCUS_PARAMS + _MOTION_PARAMS
        stages[:, _FOCUS_PARAMS:o] = reference_velocities(reference, self.settings.dt_s)
        stages[:, o : o + n_targets * _TARGET_PARAMS] = targets.reshape(n, -1)
        stages[:, o + n_targets * _TARGET_PARAMS :] = points.reshape(n, -1)
        return p, used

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
        # guess are part of what the caller waits for (before: from the solver's start,
        # 0.5-1.5 ms less at N = 5-20 with the numpy rollout of the guess).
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
                self._fallback_without_state(now_s, warm_start),
            )
        x0 = model.renormalise(x0)
        if self.pinned_lens is not None:
            pl = self.pinned_lens
            x0[model.LENS] = [pl.focal_length_mm, pl.focus_distance_m, pl.f_number]
        if not (budget > 0.0):
            return fail(FailureReason.NO_TIME, f"time budget {budget} s leaves no time to solve")
        try:
            p, used = self.parameters(x0, reference, home)
        except (ValueError, TypeError) as exc:
            return fail(FailureReason.INVALID_INPUT, f"reference rejected: {exc}")
        if not np.all(np.isfinite(p)):
            return fail(FailureReason.INVALID_INPUT, "reference holds non-finite numbers")

        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        alt = s.safety.altitude_m
        lo_down, hi_down = self._recoverable_down(x0, home[2] - alt.high, home[2] - alt.low)
        lbw[self._down_index] = lo_down
        ubw[self._down_index] = hi_down
        lo_v, hi_v = self._recoverable_velocity(x0)
        lbw[self._velocity_index] = lo_v
        ubw[self._velocity_index] = hi_v
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        speed_sq = self._recoverable_speed_sq(x0)
        fence_sq = self._recoverable_fence_sq(x0, home)
        dist_sq = self._recoverable_distance_sq(x0, reference)
        for k, row in enumerate(self._target_rows):
            free = ~used[k]
            lbg[row : row + s.max_targets] = np.minimum(lbg[row : row + s.max_targets], dist_sq[k])
            lbg[row : row + s.max_targets][free] = -math.inf
            ubg[row + s.max_targets] = speed_sq[k]
            ubg[row + s.max_targets + 1] = fence_sq[k]
        guess = warm_start
        if (guess is None or guess.kind == "hold") and self._last_iterate is not None:
            guess = self._last_iterate
        if guess is not None and not (guess.stamp_s <= now_s < guess.end_s):
            guess = None
        w0 = self.initial_guess(x0, guess, now_s)
        w0 = np.clip(w0, lbw, ubw)
        solver = self._solver if guess is not None else self._cold_solver
        args = {"x0": w0, "p": p, "lbx": lbw, "ubx": ubw, "lbg": lbg, "ubg": ubg}
        sol: Any = None
        stats: SolveStats | None = None
        rti_iterations = 0
        rti = self._rti
        if rti is not None:
            # Real-time iteration (rti.py): s.rti_iterations Gauss-Newton SQP steps from the
            # shifted previous plan (fewer once converged), then on to the first iterate
            # that meets every constraint, up to RTI_MAX_STEPS_FACTOR times as many; a
            # cold start (the engagement) iterates from the zero-input rollout, and the
            # next ticks go on from its plan. Where that ends on no feasible iterate, once
            # more from braking as hard as allowed (measured: a plan that did not brake,
            # from 7.8 m/s under a 5 m/s limit, stalled every QP and both full solvers;
            # from the braking rollout 3 steps gave a feasible plan). Otherwise the full
            # solve below runs in what is left of the budget.
            def iterate_from(w_start: FloatArray) -> Callable[[], RtiResult]:
                return functools.partial(
                    rti.iterate,
                    w_start,
                    p,
                    lbw,
                    ubw,
                    lbg,
                    ubg,
                    s.rti_iterations * RTI_MAX_STEPS_FACTOR,
                    _RTI_FEASIBILITY,
                    settle=s.rti_iterations,
                )

            it = _run_rti(iterate_from(w0))
            rti_iterations = it.iterations if it is not None else 0
            if it is None or not it.feasible:
                a_max = s.safety.plan_acceleration_box_m_s2
                braking = hold_plan(x0, now_s, s.dt_s, self.horizon, a_max)
                w_brake = np.clip(self.initial_guess(x0, braking, now_s), lbw, ubw)
                again = _run_rti(iterate_from(w_brake))
                if again is not None:
                    rti_iterations += again.iterations
                    it = again
            if it is not None and it.feasible:
                sol = {"x": it.w, "g": it.g}
                stats = SolveStats(
                    solver=f"{self.solver_name}:rti",
                    success=True,
                    iterations=rti_iterations,
                    solve_time_s=time.perf_counter() - t0,
                    cpu_time_s=time.thread_time() - c0,
                    status="rti",
                )
        rescue_tried = False
        sticky = self._rescue_first > 0 and self._rescue is not None and guess is not None
        if stats is None and sticky and self._rescue is not None:
            # The main solver gave up a tick ago and the rescue did not: hard problems
            # come in runs (an engagement, a turn), so the rescue goes first for a few
            # ticks instead of after a main solve that is likely to fail again.
            self._rescue_first -= 1
            rescue_tried = True
            try:
                sol = self._rescue(**args)
                st = self._rescue.stats()
                if bool(st.get("success", False)):
                    stats = SolveStats(
                        solver=f"{self.settings.rescue_solver}",
                        success=True,
                        iterations=int(st.get("iter_count", -1)),
                        solve_time_s=time.perf_counter() - t0,
                        cpu_time_s=time.thread_time() - c0,
                        status=f"rescue first: {st.get('return_status', '')}",
                    )
                else:
                    self._rescue_first = 0
            except RuntimeError:
                self._rescue_first = 0
        if stats is None:
            try:
                sol = solver(**args)
            except RuntimeError as exc:
                return fail(FailureReason.SOLVER_ERROR, f"{self.solver_name} raised: {exc}")
            st = solver.stats()
            stats = SolveStats(
                solver=self.solver_name if not rti_iterations else f"{self.solver_name}:rti+full",
                success=bool(st.get("success", False)),
                iterations=rti_iterations + int(st.get("iter_count", -1)),
                solve_time_s=time.perf_counter() - t0,
                cpu_time_s=time.thread_time() - c0,
                status=str(st.get("return_status", "")),
            )
        elapsed = stats.solve_time_s
        left = budget - elapsed
        if not stats.success and self._rescue is not None and left > 0.0 and not rescue_tried:
            try:
                sol = self._rescue(**args)
            except RuntimeError as exc:
                return fail(FailureReason.SOLVER_ERROR, f"rescue raised: {exc}", stats)
            elapsed = time.perf_counter() - t0
            st = self._rescue.stats()
            stats = SolveStats(
                solver=f"{self.solver_name}+{self.settings.rescue_solver}",
                success=bool(st.get("success", False)),
                iterations=stats.iterations + int(st.get("iter_count", -1)),
                solve_time_s=elapsed,
                status=str(st.get("return_status", "")),
                cpu_time_s=time.thread_time() - c0,
            )
            if stats.success and guess is not None:
                self._rescue_first = _RESCUE_FIRST_TICKS
        w = np.asarray(sol["x"], dtype=float).reshape(-1)
        if not np.all(np.isfinite(w)):
            self._last_iterate = None
            return fail(FailureReason.NON_FINITE, "solver returned non-finite numbers", stats)
        states, inputs = self._unpack(w)
        self._last_iterate = Plan(stamp_s=now_s, dt_s=s.dt_s, states=states, inputs=inputs)
        if not stats.success:
            return fail(FailureReason.NOT_CONVERGED, f"{self.solver_name}: {stats.status}", stats)
        if elapsed > budget:
            return fail(
                FailureReason.TIMEOUT,
                f"solve took {elapsed * 1e3:.1f} ms, budget {budget * 1e3:.1f} ms",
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
        kept = (self._last_iterate, self._rescue_first, self._warm_up_call)
        try:
            call()
        except RuntimeError:
            return False
        finally:
            self._last_iterate, self._rescue_first, self._warm_up_call = kept
        return True

    # A state already outside a limit (the vehicle lags its setpoints: it sinks below the
    # altitude floor the plan keeps, overshoots the speed limit) makes the stage-k limits
    # unreachable for the first steps, and every solve infeasible until the autopilot
    # happens to bring it back: failures, fallbacks, a hold at the wrong place. Instead,
    # each stage's limit is relaxed to what is reachable from x0 at full authority (plus
    # a little), so the plan returns inside as fast as the vehicle can and the limit holds
    # again from the first stage that can meet it. Within the limits nothing changes, and
    # the independent clamp still holds the configured limits on every setpoint.
    _RECOVERY_MARGIN_M = 0.05
    # For the velocity limits, a third of one step's braking: at 0.05 m/s the plan had
    # to brake within 2 % of full authority on the axis that was over, and the QP's
    # interior point stalled on the sliver left (HPIPM "minimum step", Ipopt "infeasible").
    _SPEED_RECOVERY_MARGIN_FRACTION = 1.0 / 3.0

    def _recoverable_down(
        self, x0: FloatArray, low: float, high: float
    ) -> tuple[FloatArray, FloatArray]:
        """Per-stage bounds on the down position (k = 1..N): [low, high], widened where
        the best climb (or descent) from x0 cannot get there by step k."""
        s = self.settings
        a, dt, vmax = s.safety.acceleration_box_m_s2[2], s.dt_s, s.safety.max_speed_m_s
        n = self.horizon
        lo = np.full(n, low)
        hi = np.full(n, high)
        for sign, bound in ((-1.0, hi), (1.0, lo)):
            # sign -1: climbing as hard as allowed (down decreasing) towards the floor.
            z, v = float(x0[2]), float(x0[5])
            for k in range(n):
                acc = sign * a
                v_next = v + acc * dt
                if abs(v_next) > vmax and np.sign(v_next) == sign:
                    v_next = sign * vmax  # the speed limit caps the climb
                    acc = (v_next - v) / dt
                z = z + v * dt + 0.5 * acc * dt * dt
                v = v_next
                if sign < 0 and z > bound[k]:
                    bound[k] = z + self._RECOVERY_MARGIN_M
                elif sign > 0 and z < bound[k]:
                    bound[k] = z - self._RECOVERY_MARGIN_M
        return lo, hi

    def _recoverable_velocity(self, x0: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per-stage, per-axis bounds on the velocity (N x 3): +-the speed limit, widened
        on an axis where x0 is faster along it than braking at that axis's acceleration
        bound can undo by step k (measured: 6.6 m/s east under a 5 m/s limit, 3 m/s^2 took
        two steps, and every solve from it was infeasible)."""
        s = self.settings
        vmax, dt = s.safety.max_speed_m_s, s.dt_s
        box = np.array(s.safety.plan_acceleration_box_m_s2)
        k = np.arange(1, self.horizon + 1)[:, None]
        v0 = np.asarray(x0[model.V], dtype=float)[None, :]
        reach = np.abs(v0) - box[None, :] * dt * (k - self._SPEED_RECOVERY_MARGIN_FRACTION)
        bound = np.maximum(vmax, reach)
        hi = np.where(v0 > 0.0, bound, vmax)
        lo = np.where(v0 < 0.0, -bound, -vmax)
        return lo, hi

    def _recoverable_speed_sq(self, x0: FloatArray) -> FloatArray:
        """Per-stage bound on the squared speed: the limit, or the slowest speed braking
        from x0 reaches by step k where x0 is faster than the limit (braking along the
        velocity at the acceleration box's best rate, at most the acceleration limit)."""
        s = self.settings
        vmax, dt = s.safety.max_speed_m_s, s.dt_s
        speed = float(np.linalg.norm(x0[model.V]))
        direction = np.abs(x0[model.V]) / speed if speed > 0.0 else np.zeros(3)
        box = np.array(s.safety.plan_acceleration_box_m_s2)
        a = min(float(box[0]), float(box @ direction))
        k = np.arange(1, self.horizon + 1)
        reachable = speed - a * dt * (k - self._SPEED_RECOVERY_MARGIN_FRACTION)
        return np.asarray(np.maximum(vmax, reachable) ** 2, dtype=float)

    def _escape_m(self) -> FloatArray:
        """How far full acceleration can move the vehicle off its coasting path by step k
        (k = 1..N), metres, less the recovery margin."""
        s = self.settings
        t = s.dt_s * np.arange(1, self.horizon + 1)
        a = s.safety.plan_acceleration_box_m_s2[0]
        return np.asarray(0.5 * a * t * t - self._RECOVERY_MARGIN_M, dtype=float)

    def _recoverable_fence_sq(self, x0: FloatArray, home: FloatArray) -> FloatArray:
        """Per-stage bound on the squared horizontal distance from home: the geofence, or
        the closest the vehicle can get back by step k where it is (or will be) outside."""
        s = self.settings
        t = s.dt_s * np.arange(1, self.horizon + 1)
        coast = x0[0:2] + np.outer(t, x0[3:5]) - home[0:2]
        reach = np.linalg.norm(coast, axis=1) - self._escape_m()
        radius = s.safety.geofence_radius_m
        return np.asarray(np.maximum(radius, reach) ** 2, dtype=float)

    def _recoverable_distance_sq(self, x0: FloatArray, reference: HorizonReference) -> FloatArray:
        """Per-stage, per-slot bound on the squared distance to each target: the minimum
        distance, or the farthest the vehicle can get from the target's predicted position
        by step k where that is less (a target that walked into the margin)."""
        s = self.settings
        dmin = s.safety.min_target_distance_m
        out = np.full((self.horizon, s.max_targets), dmin * dmin)
        escape = self._escape_m()
        # Where the vehicle coasts to by step k, and each slot's target there.
        coast = x0[model.P] + np.outer(s.dt_s * np.arange(1, self.horizon + 1), x0[model.V])
        targets = np.zeros((self.horizon, s.max_targets, 3))
        filled = np.zeros((self.horizon, s.max_targets), dtype=bool)
        for k, step in enumerate(reference.steps):
            for i, tr in enumerate(step.targets[: s.max_targets]):
                targets[k, i] = tr.position_ned_m
                filled[k, i] = True
        reach = np.linalg.norm(coast[:, None, :] - targets, axis=2) + escape[:, None]
        return np.where(filled & (reach < dmin), np.maximum(reach, 0.0) ** 2, out)

    def _unpack(self, w: FloatArray) -> tuple[FloatArray, FloatArray]:
        n = self.horizon
        stride = model.NX + model.NU
        states = np.zeros((n + 1, model.NX))
        inputs = np.zeros((n, model.NU))
        for k in range(n + 1):
            states[k] = w[k * stride : k * stride + model.NX]
            if k < n:
                inputs[k] = w[k * stride + model.NX : (k + 1) * stride]
        return states, inputs

    def fallback(self, x0: FloatArray, now_s: float, previous: Plan | None) -> Plan:
        """The rest of the previous plan from ``now_s``, then a hold (braking)."""
        a_max = self.settings.safety.plan_acceleration_box_m_s2
        if previous is not None and now_s < previous.end_s:
            return continue_plan(previous, now_s, self.horizon, a_max)
        return hold_plan(x0, now_s, self.settings.dt_s, self.horizon, a_max)

    def _fallback_without_state(self, now_s: float, previous: Plan | None) -> Plan:
        a_max = self.settings.safety.plan_acceleration_box_m_s2
        if previous is not None:
            if now_s < previous.end_s:
                return continue_plan(previous, now_s, self.horizon, a_max)
            return hold_plan(previous.states[-1], now_s, self.settings.dt_s, self.horizon, a_max)
        # No state and no plan: a zero plan is the only finite answer. Callers that get
        # here have no vehicle state at all and must not be commanding (the daemon's
        # state machine is passive without fresh state).
        zeros = np.zeros((self.horizon + 1, model.NX))
        zeros[:, model.ROT] = np.eye(3).reshape(9)
        return Plan(
            stamp_s=now_s,
            dt_s=self.settings.dt_s,
            states=zeros,
            inputs=np.zeros((self.horizon, model.NU)),
            kind="hold",
        )
