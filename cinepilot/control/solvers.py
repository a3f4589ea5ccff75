"""The NLP solvers of one transcribed problem: the main solver (fatrop or Ipopt, warm and
cold), the rescue, their compiled functions from the solver cache (:mod:`.codegen`), and
the interpreted CasADi functions where no compiler is found (the same plan)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca

from cinepilot.control import codegen
from cinepilot.control.problem.transcription import Transcription
from cinepilot.control.settings import MpcSettings, SolverName
from cinepilot.core import model

_log = logging.getLogger("cinepilot.solver")
#: The fallback to interpreted functions is said once per process, not once per build.
_said_interpreted = False


def _options(s: MpcSettings, solver: SolverName, tr: Transcription) -> dict[str, Any]:
    if solver == "fatrop":
        n = tr.n
        return {
            "expand": True,
            "structure_detection": "manual",
            "N": n,
            "nx": [model.NX] * (n + 1),
            "nu": [model.NU] * n + [0],
            "ng": tr.stage_rows(),
            "fatrop": {
                "print_level": 0,
                "max_iter": s.max_iterations,
                "tol": s.tolerance,
                "mu_init": s.barrier_init,
            },
            "print_time": False,
            "error_on_fail": False,
        }
    return {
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


class Solvers:
    """``main`` (warm starts), ``cold`` (no previous plan: more iterations) and ``rescue``
    (None: none configured) for ``tr``; ``fingerprint(plugin)`` keys the compiled code.
    ``compile_rescue`` compiles the rescue's functions as well (the daemon does: its
    rescues are its tail; elsewhere the rescue runs interpreted)."""

    def __init__(
        self,
        tr: Transcription,
        settings: MpcSettings,
        solver: SolverName,
        fingerprint: Callable[[str], dict[str, object]],
        cache_dir: Path | None,
        progress: Callable[[str], object] | None,
        compile_rescue: bool,
    ) -> None:
        s = settings
        self._tr, self._settings, self.name = tr, settings, solver
        self._fingerprint, self._cache_dir, self._progress = fingerprint, cache_dir, progress
        #: The compiled library in use (None: interpreted functions) and why, in words.
        self.library: codegen.CompiledLibrary | None = None
        self.code_status = "interpreted (compiled = false)"
        nlp = tr.nlp
        opts = _options(s, solver, tr)
        inner = "fatrop" if solver == "fatrop" else "ipopt"
        cold_opts = dict(opts)
        cold_opts[inner] = {**opts[inner], "max_iter": s.max_iterations_cold}
        self.main = ca.nlpsol("cinempc", solver, nlp, opts)
        source: Any = nlp
        if s.compiled:
            library = self._compiled_library(self.main, solver)
            if library is not None:
                source = str(library.path)
                # The library holds the expanded functions already.
                opts = {k: v for k, v in opts.items() if k != "expand"}
                cold_opts = {k: v for k, v in cold_opts.items() if k != "expand"}
                self.main = ca.nlpsol("cinempc", solver, source, opts)
                self._check_loaded(self.main, library)
        self.cold = ca.nlpsol("cinempc_cold", solver, source, cold_opts)
        self.rescue: ca.Function | None = None
        self.rescue_library: codegen.CompiledLibrary | None = None
        if s.rescue_solver is not None and s.rescue_solver != solver:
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
            self.rescue = ca.nlpsol("cinempc_rescue", s.rescue_solver, nlp, rescue_opts)
            # The daemon's rescue runs on the hard problems (engagement, turns) where
            # every millisecond shows in the tail: compiled too, where asked.
            if s.compiled and self.library is not None and compile_rescue:
                lib = self._compiled_library(self.rescue, s.rescue_solver)
                if lib is not None:
                    self.rescue_library = lib
                    rescue_opts.pop("expand")
                    self.rescue = ca.nlpsol(
                        "cinempc_rescue", s.rescue_solver, str(lib.path), rescue_opts
                    )
                    self._check_loaded(self.rescue, lib)

    def _compiled_library(self, solver: ca.Function, plugin: str) -> codegen.CompiledLibrary | None:
        """The compiled library of ``solver`` (a ``plugin`` nlpsol of this NLP); None:
        keep the interpreted functions. Only the main solver's library sets
        :attr:`library` and :attr:`code_status`."""
        global _said_interpreted
        main = plugin == self.name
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
                f"cinempc_{plugin}_n{self._settings.horizon}",
                self._fingerprint(plugin),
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
        nw, n_p = self._tr.nw, self._tr.layout.size
        if solver.size_in("x0") != (nw, 1) or solver.size_in("p") != (n_p, 1):
            raise codegen.CodegenError(
                f"{library.path} does not match this problem: {solver.size_in('x0')} "
                f"variables, expected {nw}; delete it to rebuild"
            )
