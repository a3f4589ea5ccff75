"""The CineMPC problem: each term does what it says, limits hold, failures are safe."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cinepilot.control.mpc import CineMpc, PinnedLens
from cinepilot.control.plan import FailureReason, Plan, SolveFailure
from cinepilot.control.references import (
    FocusReference,
    HorizonReference,
    PointReference,
    StepReference,
    TargetReference,
)
from cinepilot.control.settings import Bounds, MpcSettings, RegularisationWeights, SafetyLimits
from cinepilot.core import model, optics
from cinepilot.core.camera import CameraModel, project
from cinepilot.core.geometry import look_at
from cinepilot.tools import bench

CAMERA = CameraModel()
#: The regularisation with neither the acceleration penalty nor the velocity damping that
#: the defaults add (see RegularisationWeights): the cost terms on their own.
UNDAMPED = RegularisationWeights(acceleration=1.0, velocity_match=0.0)
TARGET = np.array([8.0, 0.0, 0.0])


def start_state(f_mm=35.0, focus_m=6.0, f_number=4.0) -> np.ndarray:
    cam = np.array([0.0, 0.0, -3.0])
    rot = look_at(cam, TARGET + np.array([0.0, 0.0, -1.0]))
    return model.DroneState(cam, np.zeros(3), rot, f_mm, focus_m, f_number).to_vector()


def constant_reference(n: int, step: StepReference) -> HorizonReference:
    return HorizonReference(tuple([step] * n))


def fly(mpc: CineMpc, x: np.ndarray, reference: HorizonReference, ticks: int):
    """Closed loop on the model itself; returns final state and every plan."""
    plan = None
    plans = []
    for i in range(ticks):
        result = mpc.solve(x, reference, i * mpc.settings.dt_s, plan)
        assert isinstance(result, Plan), getattr(result, "message", "")
        plan = result
        plans.append(plan)
        x = plan.states[1]
    return x, plans


@pytest.fixture(scope="module")
def mpc() -> CineMpc:
    return CineMpc(MpcSettings(), CAMERA)


def test_dof_term_alone_reaches_desired_near_and_far(mpc):
    # Only the depth-of-field term: the lens must produce Dn = 4 m and Df = 7 m.
    step = StepReference(focus=FocusReference(4.0, 7.0, near_weight=10.0, far_weight=10.0))
    x, _ = fly(mpc, start_state(), constant_reference(mpc.horizon, step), ticks=40)
    dof = optics.depth_of_field(x[model.FOCAL], x[model.APERTURE], x[model.FOCUS])
    assert dof.near_m == pytest.approx(4.0, abs=0.05)
    assert dof.far_m == pytest.approx(7.0, abs=0.05)


@pytest.mark.parametrize("mode", ["rti", "full"])
def test_a_solve_reports_its_cpu_time_beside_its_wall_time(mode):
    # The daemon tells a solver that waited for a CPU from one that worked by these two.
    mpc = CineMpc(MpcSettings(mode=mode), CAMERA)
    step = StepReference(focus=FocusReference(4.0, 7.0, near_weight=10.0, far_weight=10.0))
    _, plans = fly(mpc, start_state(), constant_reference(mpc.horizon, step), ticks=3)
    for plan in plans:
        st = plan.stats
        assert st is not None and st.cpu_time_s is not None
        # One thread: its CPU time within the wall time (the clocks' resolution aside).
        assert 0.0 < st.cpu_time_s <= st.solve_time_s + 1e-3


def test_composition_term_alone_puts_the_point_on_its_pixel(mpc):
    nose = TARGET + np.array([0.0, 0.0, -1.65])
    step = StepReference(points=(PointReference("man", "nose", nose, (640.0, 180.0), 1.0),))
    x, _ = fly(mpc, start_state(), constant_reference(mpc.horizon, step), ticks=30)
    uv = project(CAMERA, model.rotation_of(x), x[model.P], nose, x[model.FOCAL])
    assert uv[0] == pytest.approx(640.0, abs=2.0)
    assert uv[1] == pytest.approx(180.0, abs=2.0)


def test_distance_and_rotation_terms():
    from cinepilot.core.geometry import desired_camera_rotation

    # The terms alone: the default velocity damping (tested below) slows an approach that
    # only the distance term (weight 1) pulls.
    mpc = CineMpc(MpcSettings(regularisation=UNDAMPED), CAMERA)
    want = desired_camera_rotation(0.0, math.pi, -0.2)  # front shot of a north-facing man
    step = StepReference(targets=(TargetReference("man", TARGET, 6.0, 1.0, want, 5000.0),))
    x, _ = fly(mpc, start_state(), constant_reference(mpc.horizon, step), ticks=60)
    assert np.linalg.norm(x[model.P] - TARGET) == pytest.approx(6.0, abs=0.3)
    assert np.linalg.norm(model.rotation_of(x) - want) < 0.1


def test_velocity_damping_makes_the_camera_move_with_the_framed_targets():
    # A man walking east at 1.2 m/s, nothing else asked: the camera picks up his velocity.
    settings = MpcSettings()
    mpc = CineMpc(settings, CAMERA)
    walk = np.array([0.0, 1.2, 0.0])
    x = start_state()
    plan = None
    for i in range(20):
        now = i * settings.dt_s
        steps = tuple(
            StepReference(targets=(TargetReference("man", TARGET + walk * (now + k * 0.3)),))
            for k in range(1, mpc.horizon + 1)
        )
        result = mpc.solve(x, HorizonReference(steps), now, plan)
        assert isinstance(result, Plan)
        plan = result
        x = plan.states[1]
    np.testing.assert_allclose(x[model.V], walk, atol=0.05)


def test_reference_velocity_is_the_framed_targets_mean():
    from cinepilot.control.mpc import reference_velocity

    def step(t):
        return StepReference(
            targets=(
                TargetReference("man", np.array([t * 1.0, 0.0, 0.0])),
                TargetReference("woman", np.array([0.0, t * 2.0, 0.0])),
            )
        )

    ref = HorizonReference(tuple(step(0.3 * k) for k in range(1, 6)))
    for i in range(5):
        np.testing.assert_allclose(reference_velocity(ref, i, 0.3), [0.5, 1.0, 0.0], atol=1e-9)
    # The same targets listed in another order at one step, or one of them missing there:
    # the velocity is still each step's common targets' mean.
    swapped = StepReference(targets=step(0.9).targets[::-1])
    ref_swapped = HorizonReference((*ref.steps[:2], swapped, *ref.steps[3:]))
    for i in range(5):
        np.testing.assert_allclose(
            reference_velocity(ref_swapped, i, 0.3), [0.5, 1.0, 0.0], atol=1e-9
        )
    alone = StepReference(targets=step(0.9).targets[:1])
    ref_alone = HorizonReference((*ref.steps[:2], alone, *ref.steps[3:]))
    for i, want in enumerate([[0.5, 1.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1.0, 0.0]]):
        np.testing.assert_allclose(reference_velocity(ref_alone, i, 0.3), want, atol=1e-9)
    # Nothing framed, or a one-step horizon: damped towards a hover.
    np.testing.assert_array_equal(
        reference_velocity(HorizonReference((StepReference(),) * 5), 2, 0.3), 0
    )
    np.testing.assert_array_equal(reference_velocity(HorizonReference((step(0.3),)), 0, 0.3), 0)


def _within(value, low, high, tol=1e-4):
    return low - tol <= value <= high + tol


def test_limits_hold_over_a_closed_loop():
    safety = SafetyLimits(
        max_speed_m_s=3.0,
        max_acceleration_m_s2=2.0,
        min_target_distance_m=3.0,
        altitude_m=Bounds(2.0, 20.0),
        geofence_radius_m=40.0,
    )
    settings = MpcSettings(safety=safety)
    mpc = CineMpc(settings, CAMERA)
    rng = np.random.default_rng(3)
    x = bench.initial_state()
    plan = None
    for i in range(40):
        ref = bench.reference_for(5, x, i * settings.dt_s, settings.horizon, settings.dt_s, rng)
        result = mpc.solve(x, ref, i * settings.dt_s, plan)
        plan = result.fallback if isinstance(result, SolveFailure) else result
        lens = settings.lens
        for k in range(1, plan.horizon + 1):
            s = plan.states[k]
            assert np.linalg.norm(s[model.V]) <= safety.max_speed_m_s + 1e-4
            assert _within(-s[2], safety.altitude_m.low, safety.altitude_m.high)
            assert np.hypot(s[0], s[1]) <= safety.geofence_radius_m + 1e-4
            assert _within(s[model.FOCAL], lens.focal_length_mm.low, lens.focal_length_mm.high)
            assert _within(s[model.FOCUS], lens.focus_distance_m.low, lens.focus_distance_m.high)
            assert _within(s[model.APERTURE], lens.f_number.low, lens.f_number.high)
            for tr in ref.steps[k - 1].targets:
                assert np.linalg.norm(s[model.P] - tr.position_ned_m) >= 3.0 - 1e-3
        u = plan.inputs
        assert np.all(np.hypot(u[:, 0], u[:, 1]) <= safety.max_acceleration_m_s2 + 1e-6)
        assert np.all(np.abs(u[:, 2]) <= safety.acceleration_box_m_s2[2] + 1e-6)
        assert np.all(np.abs(u[:, model.OMEGA]) <= safety.max_gimbal_rate_rad_s + 1e-6)
        assert np.all(np.abs(u[:, 6]) <= lens.focal_rate_mm_s + 1e-6)
        x = plan.states[1]


def test_baseline_never_changes_the_intrinsics():
    pinned = PinnedLens(35.0, 5.0, 4.0)
    mpc = CineMpc(MpcSettings(), CAMERA, pinned_lens=pinned)
    nose = TARGET + np.array([0.0, 0.0, -1.65])
    step = StepReference(
        points=(PointReference("man", "nose", nose, (640.0, 180.0), 1.0),),
        focus=FocusReference(4.0, 7.0, 50.0, 50.0),
    )
    # The lens reports other values: the baseline presets it and never moves it.
    _, plans = fly(mpc, start_state(80.0, 9.0, 2.0), constant_reference(mpc.horizon, step), 15)
    for plan in plans:
        assert np.allclose(plan.states[:, model.LENS], [35.0, 5.0, 4.0])
        assert np.allclose(plan.inputs[:, model.LENS_RATES], 0.0)


def test_fatrop_and_ipopt_agree_on_the_same_problem():
    step = StepReference(
        points=(
            PointReference("man", "nose", TARGET + np.array([0, 0, -1.65]), (600.0, 200.0), 1.0),
        ),
        focus=FocusReference(5.0, 9.0, 10.0, 10.0),
        targets=(TargetReference("man", TARGET, 6.0, 1.0),),
    )
    ref = constant_reference(5, step)
    a = CineMpc(MpcSettings(solver="fatrop", tolerance=1e-8), CAMERA).solve(start_state(), ref, 0.0)
    b = CineMpc(MpcSettings(solver="ipopt", tolerance=1e-8), CAMERA).solve(start_state(), ref, 0.0)
    assert isinstance(a, Plan) and isinstance(b, Plan)
    assert a.costs.total == pytest.approx(b.costs.total, rel=1e-4)
    assert np.allclose(a.states, b.states, atol=1e-3)


def test_infeasible_bounds_give_a_typed_failure_and_a_safe_fallback(mpc):
    step = StepReference(focus=FocusReference(4.0, 7.0, 10.0, 10.0))
    ref = constant_reference(mpc.horizon, step)
    good = mpc.solve(start_state(), ref, 0.0)
    assert isinstance(good, Plan)
    # The camera looks down and may only look up, with a gimbal too slow to get there
    # within the horizon: no plan can satisfy it. (A state outside the altitude, speed,
    # geofence or distance limits is not infeasible: the plan recovers, see below.)
    safety = replace(SafetyLimits(), gimbal_pitch_rad=Bounds(0.45, 0.5), max_gimbal_rate_rad_s=0.05)
    tight = CineMpc(MpcSettings(safety=safety, max_iterations=50, rescue_solver=None), CAMERA)
    x = start_state()
    result = tight.solve(x, ref, 0.1, warm_start=good)
    assert isinstance(result, SolveFailure)
    assert result.reason in (FailureReason.NOT_CONVERGED, FailureReason.TIMEOUT)
    assert result.fallback.kind == "previous"
    assert np.all(np.isfinite(result.fallback.states))
    assert np.all(np.abs(result.fallback.inputs[:, model.ACC]) <= 0.2 + 1e-9 + 3.0)


def test_a_state_outside_the_limits_recovers_at_full_authority(mpc):
    # The vehicle lags its setpoints: it sank below the floor while descending, overshot
    # the speed limit and a target walked into the minimum distance. Each limit is
    # unreachable at the first steps; the plan comes back as fast as it can.
    safety = mpc.settings.safety
    x = start_state()
    x[2] = -(safety.altitude_m.low - 0.4)  # 0.4 m below the floor
    x[model.V] = [5.2, 0.0, 1.0]  # above the speed limit, and sinking
    near = x[model.P] + np.array([1.5, 1.0, 0.0])  # inside the 2 m minimum distance
    step = StepReference(targets=(TargetReference("man", near),))
    result = mpc.solve(x, constant_reference(mpc.horizon, step), 0.0)
    assert isinstance(result, Plan), getattr(result, "message", "")
    altitude = -result.states[:, 2]
    speed = np.linalg.norm(result.states[:, model.V], axis=1)
    distance = np.linalg.norm(result.states[:, model.P] - near, axis=1)
    assert altitude[-1] >= safety.altitude_m.low - 1e-3
    assert speed[-1] <= safety.max_speed_m_s + 1e-3
    assert distance[-1] >= safety.min_target_distance_m - 1e-3
    # Full authority upwards from the first step on.
    assert result.inputs[0, 2] == pytest.approx(-safety.max_acceleration_m_s2, abs=1e-3)


@pytest.mark.parametrize("mode", ["rti", "full"])
def test_an_axis_faster_than_one_step_can_brake_recovers(mode):
    # Measured in flight: 6.6 m/s east under a 5 m/s limit. Braking at 3 m/s^2 needs two
    # 0.3 s steps to bring that axis inside; with the limit on every stage from the first
    # every solve was infeasible. The plan brakes as hard as allowed, from a previous plan
    # that did not brake at all.
    mpc = CineMpc(MpcSettings(mode=mode), CAMERA)
    x = start_state()
    x[model.V] = [0.0, -6.6, 1.4]
    target = x[model.P] + np.array([8.0, 0.0, 1.5])
    step = StepReference(targets=(TargetReference("man", target),))
    n = mpc.horizon
    states = np.zeros((n + 1, model.NX))
    states[0] = x
    for k in range(n):
        states[k + 1] = model.step(states[k], np.zeros(model.NU), mpc.settings.dt_s)
    coasting = Plan(
        stamp_s=-0.1, dt_s=mpc.settings.dt_s, states=states, inputs=np.zeros((n, model.NU))
    )
    result = mpc.solve(x, constant_reference(n, step), 0.0, warm_start=coasting)
    assert isinstance(result, Plan), getattr(result, "message", "")
    assert result.stats is not None
    if mode == "rti":
        assert result.stats.solver == "fatrop:rti"
    speed = np.linalg.norm(result.states[:, model.V], axis=1)
    assert np.all(np.diff(speed) < 0.0)
    assert speed[-1] <= mpc.settings.safety.max_speed_m_s + 1e-3
    assert result.inputs[0, 1] == pytest.approx(mpc.settings.safety.max_acceleration_m_s2, abs=0.1)


def test_the_horizontal_polygon_lies_within_the_norm_and_close_to_it():
    # Support radius of the polygon (axis faces: the input bounds; the others: the rows)
    # in every direction: never over the norm bound, and within 2 % of it.
    a = 1.5
    face = model.horizontal_face_m_s2(a)
    normals = np.vstack([np.eye(2), model.HORIZONTAL_ACCELERATION_DIRECTIONS])
    normals = np.vstack([normals, -normals])
    for t in np.linspace(0.0, 2.0 * math.pi, 3601):
        d = np.array([math.cos(t), math.sin(t)])
        along = normals @ d
        radius = float(np.min(face / along[along > 1e-12]))
        assert 0.98 * a <= radius <= a + 1e-12


@pytest.mark.parametrize(("mode", "solver"), [("rti", "fatrop"), ("full", "ipopt")])
def test_diagonal_braking_keeps_the_horizontal_norm(mode, solver):
    # Too fast along a diagonal: the plan brakes at full authority, and the horizontal
    # acceleration's norm (the tilt) stays within max_acceleration_m_s2. With a box of
    # +-a per axis the first input was (-a, -a), sqrt(2) times the limit. (fatrop's full
    # solve, cold, does not converge on this one in 600 iterations; the daemon's RTI
    # does, and its Ipopt rescue.)
    safety = SafetyLimits(max_speed_m_s=3.0, max_acceleration_m_s2=2.0)
    mpc = CineMpc(MpcSettings(mode=mode, solver=solver, safety=safety), CAMERA)
    x = start_state()
    x[model.V] = [3.0, 3.0, 0.0]
    target = x[model.P] + np.array([-8.0, -8.0, 1.5])
    step = StepReference(targets=(TargetReference("man", target),))
    result = mpc.solve(x, constant_reference(mpc.horizon, step), 0.0)
    assert isinstance(result, Plan), getattr(result, "message", "")
    a = result.inputs[:, model.ACC]
    horizontal = np.hypot(a[:, 0], a[:, 1])
    assert np.all(horizontal <= safety.max_acceleration_m_s2 + 1e-6)
    assert horizontal[0] >= 0.98 * safety.max_acceleration_m_s2
    assert a[0, 0] < 0.0 and a[0, 1] < 0.0


def test_zero_time_budget_flies_the_rest_of_the_previous_plan(mpc):
    step = StepReference(focus=FocusReference(4.0, 7.0, 10.0, 10.0))
    ref = constant_reference(mpc.horizon, step)
    good = mpc.solve(start_state(), ref, 0.0)
    assert isinstance(good, Plan)
    result = mpc.solve(good.states[1], ref, 0.3, warm_start=good, time_budget_s=0.0)
    assert isinstance(result, SolveFailure)
    assert result.reason is FailureReason.NO_TIME
    fb = result.fallback
    assert fb.kind == "previous"
    # The fallback starts where the previous plan is at that time and replays its inputs.
    assert np.allclose(fb.states[0], good.states[1], atol=1e-9)
    assert np.allclose(fb.inputs[0], good.inputs[1])
    # Beyond the end of the previous plan: braking within the acceleration limit.
    late = mpc.solve(good.states[1], ref, 10.0, warm_start=good, time_budget_s=0.0)
    assert isinstance(late, SolveFailure) and late.fallback.kind == "hold"
    a_max = mpc.settings.safety.max_acceleration_m_s2
    assert np.all(np.abs(late.fallback.inputs[:, model.ACC]) <= a_max + 1e-12)


def test_non_finite_inputs_never_reach_the_solver(mpc):
    x = start_state()
    x[0] = math.nan
    step = StepReference(focus=FocusReference(4.0, 7.0, 10.0, 10.0))
    result = mpc.solve(x, constant_reference(mpc.horizon, step), 0.0)
    assert isinstance(result, SolveFailure) and result.reason is FailureReason.INVALID_INPUT
    assert np.all(np.isfinite(result.fallback.states))
    bad_step = StepReference(focus=FocusReference(math.nan, 7.0, 10.0, 10.0))
    result = mpc.solve(start_state(), constant_reference(mpc.horizon, bad_step), 0.0)
    assert isinstance(result, SolveFailure) and result.reason is FailureReason.INVALID_INPUT
    short = HorizonReference((step,))
    result = mpc.solve(start_state(), short, 0.0)
    assert isinstance(result, SolveFailure) and result.reason is FailureReason.INVALID_INPUT


def test_braking_fallback_stops_the_vehicle():
    from cinepilot.control.fallback import hold_plan

    x = start_state()
    x[model.V] = [3.0, -2.0, 0.5]
    plan = hold_plan(x, 0.0, 0.3, 10, 2.0)
    assert np.allclose(plan.states[-1][model.V], 0.0, atol=1e-9)
    assert np.allclose(plan.states[:, model.LENS], x[model.LENS])
    a = plan.inputs[:, model.ACC]
    assert np.all(np.hypot(a[:, 0], a[:, 1]) <= 2.0 + 1e-12)
    assert np.all(np.abs(a[:, 2]) <= 2.0 + 1e-12)
    # A straight stop: the horizontal braking opposes the velocity at the limit.
    assert np.hypot(a[0, 0], a[0, 1]) == pytest.approx(2.0)
    v = x[model.V]
    # The 2-D cross product (parallel vectors: zero), written out (NumPy 2 deprecates
    # np.cross of 2-vectors).
    assert a[0, 0] * v[1] - a[0, 1] * v[0] == pytest.approx(0.0, abs=1e-12)
    # With per-axis limits (north, east, down): the vertical one holds on its own.
    plan = hold_plan(x, 0.0, 0.3, 10, (2.0, 2.0, 1.0))
    assert np.allclose(plan.states[-1][model.V], 0.0, atol=1e-9)
    assert np.all(np.abs(plan.inputs[:, 2]) <= 1.0 + 1e-12)


def test_plan_sampling_is_continuous():
    mpc = CineMpc(MpcSettings(), CAMERA)
    step = StepReference(
        points=(
            PointReference("man", "nose", TARGET + np.array([0, 0, -1.65]), (600.0, 200.0), 1.0),
        )
    )
    plan = mpc.solve(start_state(), constant_reference(5, step), 0.0)
    assert isinstance(plan, Plan)
    for k in range(1, plan.horizon):
        t = k * plan.dt_s
        before, _ = plan.sample(t - 1e-7)
        after, _ = plan.sample(t)
        assert np.allclose(before[:6], after[:6], atol=1e-5)
        assert np.allclose(after, plan.states[k], atol=1e-9)
