"""Compiled solver code: same plans as the interpreted functions and RTI, a cache that is
reused and invalidated by the problem shape, and a clear fallback without a compiler."""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from cinepilot.cli import main
from cinepilot.control import codegen
from cinepilot.control import mpc as mpc_module
from cinepilot.control import solvers as solvers_module
from cinepilot.control.mpc import CineMpc
from cinepilot.control.plan import Plan
from cinepilot.control.settings import MpcSettings
from cinepilot.core import model
from cinepilot.core.camera import CameraModel
from cinepilot.tools import bench

CAMERA = CameraModel()
#: A small shape: its code compiles in a few seconds (the cache tests build it twice).
SMALL = MpcSettings(horizon=2, max_targets=1, max_points_per_target=1, rescue_solver=None)


def _problem(settings: MpcSettings):
    """The bench's cowboy shot, or for a one-target shape the man alone."""
    rng = np.random.default_rng(11)
    x = bench.initial_state()
    ref = bench.reference_for(5, x, 0.0, settings.horizon, settings.dt_s, rng)
    if settings.max_targets == 1:
        steps = tuple(
            replace(st, targets=st.targets[:1], points=st.points[-1:]) for st in ref.steps
        )
        ref = replace(ref, steps=steps)
    return x, ref


def _plan(result: object) -> Plan:
    assert isinstance(result, Plan), getattr(result, "message", result)
    return result


def test_compiled_interpreted_and_rti_give_the_same_plan():
    settings = MpcSettings(tolerance=1e-8, rescue_solver=None, mode="full")
    compiled = CineMpc(settings, CAMERA)
    interpreted = CineMpc(replace(settings, compiled=False), CAMERA)
    rti = CineMpc(replace(settings, mode="rti", rti_iterations=20), CAMERA)
    assert compiled.library is not None and interpreted.library is None
    assert rti.library is not None and rti.library.path == compiled.library.path
    x, ref = _problem(settings)
    a = _plan(compiled.solve(x, ref, 0.0))
    b = _plan(interpreted.solve(x, ref, 0.0))
    np.testing.assert_allclose(a.states, b.states, atol=1e-5)
    np.testing.assert_allclose(a.inputs, b.inputs, atol=1e-5)
    # RTI iterates from the previous plan; from the optimum of this very problem it stays.
    c = _plan(rti.solve(x, ref, 0.0, warm_start=a))
    assert c.stats is not None and c.stats.iterations <= 20
    np.testing.assert_allclose(c.states, a.states, atol=1e-3)
    np.testing.assert_allclose(c.inputs, a.inputs, atol=1e-2)


def test_rti_takes_its_iterations_towards_the_next_ticks_optimum():
    # The next tick: the vehicle where the plan put it, the targets 0.3 s on. One
    # Gauss-Newton step from the shifted plan is feasible but not the optimum; the
    # iterations a tick is given must carry on towards it (an iterate that merely meets
    # the constraints is not the end of the iteration).
    settings = MpcSettings(tolerance=1e-8, rescue_solver=None, mode="full")
    full = CineMpc(settings, CAMERA)
    x, ref = _problem(settings)
    a = _plan(full.solve(x, ref, 0.0))
    x1 = a.states[1]
    ref1 = bench.reference_for(5, x1, 0.3, 5, 0.3, np.random.default_rng(12))
    best = _plan(full.solve(x1, ref1, 0.3, warm_start=a))
    errors = {}
    for steps in (1, 10):
        rti = CineMpc(replace(settings, mode="rti", rti_iterations=steps), CAMERA)
        plan = _plan(rti.solve(x1, ref1, 0.3, warm_start=a))
        assert plan.stats is not None and plan.stats.solver == "fatrop:rti"
        errors[steps] = float(np.max(np.abs(plan.inputs - best.inputs)))
        if steps == 10:
            assert 1 < plan.stats.iterations <= 10
    assert errors[10] < 0.05 * errors[1]
    assert errors[10] < 0.05


def test_a_cold_start_is_iterated_from_the_zero_input_rollout_and_converges_over_ticks():
    # The engagement: nothing to shift. The real-time iteration starts from the rollout of
    # zero input (a hover), flies the first iterate that meets every constraint, and the
    # next ticks of the same problem carry on to the full solve's optimum.
    settings = MpcSettings(tolerance=1e-8, rescue_solver=None, mode="full")
    x, ref = _problem(settings)
    best = _plan(CineMpc(settings, CAMERA).solve(x, ref, 0.0))
    rti = CineMpc(replace(settings, mode="rti"), CAMERA)
    first = _plan(rti.solve(x, ref, 0.0))
    assert first.stats is not None and first.stats.solver == "fatrop:rti"
    steps = rti.settings.rti_iterations
    assert steps <= first.stats.iterations <= steps * mpc_module.RTI_MAX_STEPS_FACTOR
    plan = first
    for _ in range(10):
        plan = _plan(rti.solve(x, ref, 0.0, warm_start=plan))
    first_error = float(np.max(np.abs(first.inputs - best.inputs)))
    error = float(np.max(np.abs(plan.inputs - best.inputs)))
    assert error < 0.05 * first_error and error < 0.05


def test_an_iteration_that_ends_infeasible_is_tried_again_from_braking(monkeypatch):
    # Measured on a recorded problem (7.8 m/s under a 5 m/s limit, from a plan that did not
    # brake): every QP from the shifted plan stalled. The second attempt starts from the
    # rollout that brakes as hard as allowed, and its feasible iterate is flown.
    settings = MpcSettings(rescue_solver=None)
    mpc = CineMpc(settings, CAMERA)
    assert mpc._rti is not None
    x, ref = _problem(settings)
    x[model.V] = [0.0, -6.0, 0.0]
    starts: list[np.ndarray] = []
    real = mpc._rti.iterate

    def stalls_first(w0: np.ndarray, *args: object, **kwargs: object) -> object:
        starts.append(w0.copy())
        result = real(w0, *args, **kwargs)  # type: ignore[arg-type]
        return replace(result, feasible=False) if len(starts) == 1 else result

    monkeypatch.setattr(mpc._rti, "iterate", stalls_first)
    plan = _plan(mpc.solve(x, ref, 0.0))
    assert plan.stats is not None and plan.stats.solver == "fatrop:rti"
    assert len(starts) == 2
    stride = model.NX + model.NU
    east_acceleration, east_velocity = model.NX + 1, stride + model.V.start + 1
    # The plan's own bound along an axis: the face of its horizontal polygon.
    a_max = settings.safety.plan_acceleration_box_m_s2[1]
    # The second start's first input brakes the east velocity at the limit.
    assert starts[1][east_acceleration] == pytest.approx(a_max)
    assert starts[0][east_acceleration] == pytest.approx(0.0)
    assert starts[1][east_velocity] == pytest.approx(-6.0 + a_max * settings.dt_s)


@pytest.mark.parametrize("mode", ["rti", "full"])
def test_warm_up_repeats_the_last_solve_without_changing_the_next(mode):
    settings = MpcSettings(mode=mode)
    x, ref = _problem(settings)
    plain, warmed = CineMpc(settings, CAMERA), CineMpc(settings, CAMERA)
    assert not warmed.warm_up()  # nothing solved yet
    plans = []
    for mpc, warm in ((plain, False), (warmed, True)):
        a = _plan(mpc.solve(x, ref, 0.0))
        x1 = a.states[1]
        ref1 = bench.reference_for(5, x1, 0.3, 5, 0.3, np.random.default_rng(12))
        b = _plan(mpc.solve(x1, ref1, 0.3, warm_start=a))
        if warm:
            assert mpc.warm_up() and mpc.warm_up()
        c = mpc.solve(b.states[1], ref1, 0.6, warm_start=b)
        plans.append(_plan(c))
    np.testing.assert_array_equal(plans[0].inputs, plans[1].inputs)
    np.testing.assert_array_equal(plans[0].states, plans[1].states)
    warmed.forget()
    assert not warmed.warm_up()


def test_compiled_cache_is_reused_and_invalidated_by_the_shape(tmp_path):
    first = CineMpc(SMALL, CAMERA, cache_dir=tmp_path)
    assert first.library is not None and first.library.built
    second = CineMpc(SMALL, CAMERA, cache_dir=tmp_path)
    assert second.library is not None and not second.library.built
    assert second.library.path == first.library.path
    # Limits and solver options are not in the code: the same library serves them.
    looser = CineMpc(replace(SMALL, max_iterations=40, tolerance=1e-3), CAMERA, cache_dir=tmp_path)
    assert looser.library is not None and not looser.library.built
    longer = CineMpc(replace(SMALL, horizon=3), CAMERA, cache_dir=tmp_path)
    assert longer.library is not None and longer.library.built
    assert longer.library.path != first.library.path
    x, ref = _problem(longer.settings)
    _plan(longer.solve(x, ref, 0.0))


def test_a_missing_compiler_falls_back_with_one_message(monkeypatch, caplog, tmp_path):
    monkeypatch.setenv("CC", "")
    monkeypatch.setattr(solvers_module, "_said_interpreted", False)
    assert codegen.find_compiler() is None
    with caplog.at_level(logging.WARNING, logger="cinepilot.solver"):
        a = CineMpc(SMALL, CAMERA, cache_dir=tmp_path)
        b = CineMpc(SMALL, CAMERA, cache_dir=tmp_path)
    assert a.library is None and b.library is None
    assert a.code_status.startswith("interpreted: no C compiler")
    messages = [r.getMessage() for r in caplog.records if r.name == "cinepilot.solver"]
    assert len(messages) == 1 and "no C compiler" in messages[0]
    assert not list(tmp_path.glob("*.so"))
    x, ref = _problem(SMALL)
    _plan(a.solve(x, ref, 0.0))


def test_a_build_killed_midway_is_swept_away_by_the_next(tmp_path):
    # A service stopped while it compiled leaves its source folder and partial library in
    # the cache (not in /tmp); the next build removes those of processes that are gone.
    compiler = codegen.find_compiler()
    if compiler is None:
        pytest.skip("no C compiler on this machine")
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead = int(gone.stdout)
    (tmp_path / f".build-{dead}-x1y2").mkdir()
    (tmp_path / f".build-{dead}-x1y2" / "cinempc.c").write_text("/* cut short */")
    (tmp_path / f".cinempc-abc.so.{dead}.tmp").write_bytes(b"\0")
    alive = tmp_path / f".build-{os.getppid()}-z9"  # a build still running elsewhere
    alive.mkdir()

    def generate(c_path: str) -> None:
        with open(c_path, "w") as f:
            f.write("double twice(double x) { return 2.0 * x; }\n")

    lib = codegen.ensure_library("tiny", {"shape": 1}, generate, compiler, directory=tmp_path)
    assert lib is not None and lib.built and lib.path.exists()
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("."))
    assert left == [alive.name]


def test_cache_directory_follows_the_platform(monkeypatch, tmp_path):
    monkeypatch.delenv("CINEPILOT_SOLVER_CACHE", raising=False)
    monkeypatch.delenv("CACHE_DIRECTORY", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert codegen.cache_dir() == tmp_path / "xdg" / "cinepilot"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert codegen.cache_dir() == tmp_path / "home" / ".cache" / "cinepilot"
    # systemd's CacheDirectory= sets CACHE_DIRECTORY for the service.
    monkeypatch.setenv("CACHE_DIRECTORY", "/var/cache/cinepilot")
    assert codegen.cache_dir() == tmp_path.root / codegen.Path("var/cache/cinepilot")
    monkeypatch.setenv("CINEPILOT_SOLVER_CACHE", str(tmp_path / "explicit"))
    assert codegen.cache_dir() == tmp_path / "explicit"


def test_build_solver_compiles_the_config_once(capsys):
    # The session's cache (tests/conftest.py): the daemon tests load what this builds.
    assert main(["build-solver"]) == 0
    assert main(["build-solver"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert any("loaded from the cache" in line for line in out[len(out) // 2 :])


def test_bench_rows_name_their_variant_and_one_default_per_horizon():
    result = bench.benchmark((5,), 6, seed=3)
    runs = result["runs"]
    assert isinstance(runs, list)
    assert {r["variant"] for r in runs} >= {"interpreted", "compiled", "rti"}
    assert [r["horizon"] for r in runs if r.get("default")] == [5]
    for r in runs:
        assert {"solver", "horizon", "p50_ms", "p99_ms", "max_ms", "success_rate",
                "mean_iterations"} <= set(r)  # fmt: skip
    assert set(result["speedup_vs_ipopt"]) == {"5"}  # type: ignore[arg-type]
    # The recorded hard problems of cinepilot sim are part of every run.
    shipped = len(bench.hard_problems(5))
    assert shipped >= 20
    assert all(r["hard_problems"] == shipped and r["solves"] == 6 + shipped for r in runs)


def test_shipped_hard_problems_cover_both_bench_horizons():
    from cinepilot.control.problems import shipped_hard_problems

    for n in (5, 20):
        problems = shipped_hard_problems(n)
        assert problems and all(p.horizon == n for p in problems)
        assert any(p.warm_start is None for p in problems)  # an engagement
        assert all(p.safety is not None for p in problems)  # the daemon's limits


def test_rti_residuals_describe_the_nlps_objective():
    import casadi as ca

    from cinepilot.control import rti

    mpc = CineMpc(MpcSettings(rescue_solver=None), CAMERA)
    w, p = mpc._nlp["x"], mpc._nlp["p"]
    f = ca.Function("f", [w, p], [mpc._nlp["f"]])
    # Both come from the one declaration (problem/declare.py): the NLP's objective is the
    # residuals' value, the Gauss-Newton model their squares and smooth norms.
    f_gn = ca.Function(
        "f_gn", [w, p], [rti.gauss_newton_objective(mpc.transcription.residuals(w, p))]
    )
    x, ref = _problem(mpc.settings)
    p_num, _ = mpc.parameters(x, ref, np.zeros(3))
    rng = np.random.default_rng(2)
    for _ in range(5):
        w_num = mpc.initial_guess(x, None, 0.0) + rng.normal(0.0, 0.2, mpc._nw)
        a, b = float(f(w_num, p_num)), float(f_gn(w_num, p_num))
        assert b == pytest.approx(a, rel=1e-9)


def test_rti_mode_is_a_validated_config_key():
    from cinepilot.config import ConfigError, parse_config
    from cinepilot.config.shipped import shipped_config_path

    text = shipped_config_path("paper").read_text()
    assert 'solver = "fatrop"' in text
    full = parse_config(text.replace('solver = "fatrop"', 'solver = "fatrop"\nmode = "full"'))
    assert full.mpc_settings().mode == "full"
    assert parse_config(text).mpc_settings().mode == "rti"  # the default
    with pytest.raises(ConfigError) as info:
        parse_config(text.replace('solver = "fatrop"', 'solver = "fatrop"\nmode = "fast"'))
    assert info.value.issues[0].path == "mpc.mode"


def test_hard_problems_are_recorded_and_read_back(tmp_path):
    from cinepilot.control.plan import SolveFailure
    from cinepilot.control.problems import ProblemRecorder, read_problems

    mpc = CineMpc(MpcSettings(rescue_solver=None), CAMERA)
    x, ref = _problem(mpc.settings)
    recorder = ProblemRecorder(tmp_path / "hard.jsonl", slow_ms=1e9)
    cold = _plan(mpc.solve(x, ref, 0.0))
    recorder.observe(x, ref, 0.0, None, cold)  # no previous plan: an engagement
    warm = _plan(mpc.solve(x, ref, 0.3, cold))
    recorder.observe(x, ref, 0.3, cold, warm)  # neither slow nor failed: not kept
    starved = mpc.solve(x, ref, 0.6, warm, time_budget_s=0.0)
    assert isinstance(starved, SolveFailure)
    recorder.observe(x, ref, 0.6, warm, starved)
    problems = read_problems(tmp_path / "hard.jsonl")
    assert [p.label.split()[0] for p in problems] == ["cold", "failed"]
    again = problems[1]
    assert again.warm_start is not None
    np.testing.assert_array_equal(again.warm_start.states, warm.states)
    np.testing.assert_array_equal(again.state, x)
    assert again.reference.steps[0].points[0].desired_px == ref.steps[0].points[0].desired_px
    first = problems[0]
    assert first.warm_start is None
    mpc.forget()
    replay = _plan(mpc.solve(first.state, first.reference, first.now_s, first.warm_start))
    np.testing.assert_allclose(replay.states, cold.states, atol=1e-6)


def test_the_buffered_iteration_takes_the_step_the_functions_compute():
    # The iteration evaluates its compiled functions and HPIPM through buffers bound to
    # fixed arrays. HPIPM's conic rewrites its result pointers: once left unbound, every QP
    # after the first returned the first one's step. Each of three steps must be the one
    # the plain function calls give from the same iterate.
    import casadi as ca

    from cinepilot.control import rti

    mpc = CineMpc(MpcSettings(rescue_solver=None), CAMERA)
    it = mpc._rti
    assert it is not None
    x, ref = _problem(mpc.settings)
    p, _ = mpc.parameters(x, ref, np.zeros(3))
    lbw, ubw, lbg, ubg = mpc._lbw, mpc._ubw, mpc._lbg, mpc._ubg
    # The QP's rows: the dynamics (equal to zero) and the NLP's other rows but the initial
    # ones; its variables: every input, every state but x_0 in the step's coordinates.
    lay = it.layout
    dyn = lay.row_source < 0
    assert dyn.sum() == rti.NXI * mpc.horizon
    assert len(lay.row_source) - dyn.sum() == len(lbg) - (mpc.horizon + 1) * model.NX
    lo, hi = np.zeros(len(dyn)), np.zeros(len(dyn))
    lo[~dyn], hi[~dyn] = lbg[lay.row_source[~dyn]], ubg[lay.row_source[~dyn]]
    bounded = lay.w_index >= 0
    w = np.clip(mpc.initial_guess(x, None, 0.0), lbw, ubw)
    steps = []
    for _ in range(3):
        h, grad, g, jg = it._fn(w, p)
        g = np.asarray(g).ravel()
        lbx, ubx = np.full(len(bounded), -np.inf), np.full(len(bounded), np.inf)
        lbx[bounded] = (lbw - w)[lay.w_index[bounded]]
        ubx[bounded] = (ubw - w)[lay.w_index[bounded]]
        qp = it._qp(h=h, g=grad, a=jg, lba=lo - g, uba=hi - g, lbx=lbx, ubx=ubx)
        assert it._qp.stats()["success"]
        stepped = w.copy()
        stepped[lay.input_w] += np.asarray(qp["x"]).ravel()[lay.input_qp]
        expected = np.asarray(it._rollout(stepped)).ravel()
        got = it.iterate(w, p, lbw, ubw, lbg, ubg, steps=1, tol=1e-3).w
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        steps.append(float(np.max(np.abs(got - w))))
        w = got
    assert steps[0] > 0.0 and steps[1] > 0.0 and steps[1] != steps[0]
    assert isinstance(it._fn, ca.Function)


def test_the_compiled_guess_shifts_the_plan_and_brakes_after_it():
    # The RTI's guess is one compiled call: the previous plan's inputs shifted to now,
    # rolled out from the measured state, and braking (fallback.braking_input, from the
    # state reached) where the plan has run out. The full solve's numpy guess must agree
    # where no braking is needed, and the cost terms of a plan agree with the NLP's own.
    from cinepilot.control import fallback

    settings = MpcSettings(rescue_solver=None)
    rti = CineMpc(settings, CAMERA)
    full = CineMpc(replace(settings, mode="full"), CAMERA)
    assert rti._rti is not None and full._rti is None
    x, ref = _problem(settings)
    plan = _plan(rti.solve(x, ref, 0.0))
    n, dt, stride = rti.horizon, settings.dt_s, model.NX + model.NU
    x_now = x.copy()
    x_now[model.P] += [0.1, -0.2, 0.05]
    # Within the plan's first step: every input comes from the plan.
    np.testing.assert_allclose(
        rti.initial_guess(x_now, plan, 0.1), full.initial_guess(x_now, plan, 0.1), atol=1e-9
    )
    # Two and a half steps on: the last three steps brake from the rolled-out states.
    now = 2.5 * dt
    w = rti.initial_guess(x_now, plan, now)
    np.testing.assert_allclose(w[: model.NX], x_now)
    box = settings.safety.plan_acceleration_box_m_s2
    for k in range(n):
        xk = w[k * stride : k * stride + model.NX]
        uk = w[k * stride + model.NX : (k + 1) * stride]
        if now + k * dt < plan.end_s:
            np.testing.assert_array_equal(uk, plan.inputs[plan.step_index(now + k * dt)])
        else:
            np.testing.assert_allclose(uk, fallback.braking_input(xk, dt, box), atol=1e-12)
        np.testing.assert_allclose(
            w[(k + 1) * stride : (k + 1) * stride + model.NX], model.step(xk, uk, dt), atol=1e-9
        )
    # A hold (or no plan left) brakes from the first step; no plan is the zero input.
    hold = fallback.hold_plan(x, 0.0, dt, n, box)
    w_hold = rti.initial_guess(x_now, hold, 0.1)
    np.testing.assert_allclose(
        w_hold[model.NX : stride], fallback.braking_input(x_now, dt, box), atol=1e-12
    )
    w_zero = rti.initial_guess(x_now, None, 0.0)
    assert not np.any(w_zero[model.NX : stride])
    # The plan's cost breakdown: the compiled terms are the NLP's.
    p, _ = rti.parameters(x, ref, np.zeros(3))
    w_plan = np.concatenate(
        [np.concatenate([plan.states[k], plan.inputs[k]]) for k in range(n)] + [plan.states[n]]
    )
    expected = [float(v) for v in rti._terms(w_plan, p)]
    np.testing.assert_allclose(rti._rti.terms(w_plan, p), expected, rtol=1e-12)
    assert plan.costs is not None
    np.testing.assert_allclose(
        [plan.costs.dof, plan.costs.image, plan.costs.pose, plan.costs.regularisation],
        expected,
        rtol=1e-9,
    )


def test_the_qp_steps_states_in_the_tangent_and_sees_no_defect_on_a_rollout():
    # The QP's states step in 12 coordinates (position, velocity, the rotation's tangent,
    # lens) with no step for x_0: at an iterate rolled out from x_0 its dynamics rows are
    # zero, and a state moved off the rollout shows as the defect of the two stages it is
    # in (negated, HPIPM's sign: A x_k + B u_k - x_{k+1}).
    from cinepilot.control import rti

    mpc = CineMpc(MpcSettings(rescue_solver=None), CAMERA)
    it = mpc._rti
    assert it is not None
    n, stride = mpc.horizon, model.NX + model.NU
    lay = it.layout
    assert lay.nx == (0,) + (rti.NXI,) * n and lay.nu == (model.NU,) * n + (0,)
    assert len(lay.w_index) == it._fn.sparsity_out(1).numel() == n * (rti.NXI + model.NU)
    x, ref = _problem(mpc.settings)
    p, _ = mpc.parameters(x, ref, np.zeros(3))
    w = mpc.initial_guess(x, None, 0.0)
    dyn = lay.row_source < 0
    g = np.asarray(it._fn(w, p)[2]).ravel()
    assert np.max(np.abs(g[dyn])) < 1e-12
    moved = w.copy()
    moved[2 * stride : 2 * stride + 3] += [0.5, 0.0, 0.0]  # x_2's position
    g_moved = np.asarray(it._fn(moved, p)[2]).ravel()[dyn].reshape(n, rti.NXI)
    np.testing.assert_allclose(g_moved[1, 0:3], [-0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g_moved[2, 0:3], [0.5, 0.0, 0.0], atol=1e-12)
    g_moved[1:3, 0] = 0.0
    assert np.max(np.abs(g_moved)) < 1e-12
