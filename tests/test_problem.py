"""The MPC problem declared once: the declared objective is the paper's cost functions,
one braking law for numbers and symbols, one fallback, offsets derived from the blocks,
and a keep-out kind added by one declaration."""

from __future__ import annotations

from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from cinepilot.control import fallback
from cinepilot.control.commands import VehicleSetpoint
from cinepilot.control.mpc import CineMpc
from cinepilot.control.plan import Plan
from cinepilot.control.problem.declare import FillContext
from cinepilot.control.problem.keepouts import KeepOut, People, Sphere, kinds, spheres_now
from cinepilot.control.problem.terms import reference_velocities
from cinepilot.control.problem.transcription import input_slice, state_slice
from cinepilot.control.safety import clamp_vehicle_setpoint
from cinepilot.control.settings import MpcSettings
from cinepilot.core import costs, model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import camera_roll_sine
from cinepilot.tools import bench

CAMERA = CameraModel()
SETTINGS = MpcSettings(rescue_solver=None, compiled=False)


def _problem(settings: MpcSettings):
    rng = np.random.default_rng(11)
    x = bench.initial_state()
    return x, bench.reference_for(5, x, 0.0, settings.horizon, settings.dt_s, rng)


@pytest.fixture(scope="module")
def mpc() -> CineMpc:
    return CineMpc(SETTINGS, CAMERA)


def _paper_cost(mpc: CineMpc, w: np.ndarray, ref, dt_s: float) -> list[float]:
    """dof, image, pose, regularisation written from core.costs directly."""
    s, reg = mpc.settings, mpc.settings.regularisation
    dof = image = pose = effort = 0.0
    velocities = reference_velocities(ref, dt_s)
    for k in range(mpc.horizon):
        u = w[input_slice(k)]
        effort += reg.acceleration * float(np.sum(u[model.ACC] ** 2))
        effort += reg.gimbal_rate * float(np.sum(u[model.OMEGA] ** 2))
        effort += reg.focal_rate * u[6] ** 2 + reg.focus_rate * u[7] ** 2
        effort += reg.f_number_rate * u[8] ** 2
        x = w[state_slice(k + 1)]
        step = ref.steps[k]
        rot, pos = model.rotation_of(x), x[model.P]
        fr = step.focus
        inv_far = 0.0 if np.isinf(fr.far_m) else 1.0 / fr.far_m
        scale = min(fr.far_m, 4.0 * max(fr.near_m, 1.0)) ** 2
        dof += costs.dof_cost(x[model.FOCAL], x[model.APERTURE], x[model.FOCUS], CAMERA.coc_mm,
                              fr.near_m, inv_far, scale, fr.near_weight, fr.far_weight)  # fmt: skip
        pose += reg.camera_roll * camera_roll_sine(rot) ** 2
        for t in step.targets:
            pose += costs.distance_cost(pos, np.asarray(t.position_ned_m), t.desired_distance_m,
                                        t.distance_weight)  # fmt: skip
            desired = np.asarray(t.desired_camera_rotation, dtype=float)
            pose += costs.rotation_cost(rot, desired, t.rotation_weight, s.rotation_norm_smoothing)
        for pt in step.points:
            point, px = np.asarray(pt.position_ned_m), np.asarray(pt.desired_px)
            f_mm = x[model.FOCAL]
            image += costs.image_cost(
                CAMERA, rot, pos, f_mm, point, px, pt.weight, s.image_huber_px
            )
        effort += reg.velocity_match * float(np.sum((x[model.V] - velocities[k]) ** 2))
    return [float(dof), float(image), float(pose), float(effort)]


def test_the_declared_objective_is_the_papers_cost_functions(mpc):
    x, ref = _problem(mpc.settings)
    p, _ = mpc.parameters(x, ref, np.zeros(3))
    rng = np.random.default_rng(4)
    for _ in range(3):
        w = mpc.initial_guess(x, None, 0.0) + rng.normal(0.0, 0.1, mpc.transcription.nw)
        declared = [float(v) for v in mpc.transcription.terms(w, p)]
        np.testing.assert_allclose(declared, _paper_cost(mpc, w, ref, mpc.settings.dt_s),
                                   rtol=1e-9)  # fmt: skip


def test_offsets_and_row_kinds_come_from_the_declarations(mpc):
    tr = mpc.transcription
    x, ref = _problem(mpc.settings)
    p, used = mpc.parameters(x, ref, np.zeros(3))
    lay = tr.layout
    assert lay.size == lay.globals_size + mpc.horizon * lay.stage_size == len(p)
    for k in range(1, mpc.horizon + 1):
        for i, t in enumerate(ref.steps[k - 1].targets):
            o = lay.offset("target", k, i)
            np.testing.assert_array_equal(p[o : o + 3], t.position_ned_m)
            o = lay.offset("keepout.people", k, i)
            np.testing.assert_array_equal(p[o : o + 3], t.position_ned_m)
            assert used[k - 1, i]
    kinds_1 = tr.row_kinds[1]
    assert kinds_1.count("keepout.people") == mpc.settings.max_targets
    for kind in ("speed", "geofence", "pitch", "roll", "acceleration"):
        assert kind in kinds_1
    assert sum(len(k) for k in tr.row_kinds) == tr.ng == len(tr.lbg)


def test_one_braking_law_for_numbers_and_symbols():
    v = ca.SX.sym("v", 3)
    box = ca.SX.sym("box", 3)
    symbolic = ca.Function("brake", [v, box], [fallback.braking_acceleration(v, 0.3, box)])
    rng = np.random.default_rng(0)
    for _ in range(20):
        velocity = rng.normal(0.0, 3.0, 3)
        limits = np.array([3.0, 3.0, rng.uniform(0.5, 3.0)])
        x = np.zeros(model.NX)
        x[model.V] = velocity
        numeric = fallback.braking_input(x, 0.3, limits)[model.ACC]
        np.testing.assert_allclose(np.asarray(symbolic(velocity, limits)).ravel(), numeric,
                                   rtol=0, atol=1e-12)  # fmt: skip
        assert np.hypot(numeric[0], numeric[1]) <= limits[0] + 1e-12
        assert abs(numeric[2]) <= limits[2] + 1e-12


def test_one_fallback_for_every_case():
    x = bench.initial_state()
    x[model.V] = [2.0, 0.0, 0.0]
    box = (3.0, 3.0, 3.0)
    hold = fallback.fallback_plan(x, 0.0, None, 0.3, 5, box)
    assert hold.kind == "hold" and abs(hold.states[-1][3]) < 1e-9
    previous = Plan(0.0, 0.3, hold.states, hold.inputs, kind="mpc")
    assert fallback.fallback_plan(x, 0.4, previous, 0.3, 5, box).kind == "previous"
    # No usable state: braking from the end of the previous plan, else a zero plan.
    late = fallback.fallback_plan(np.full(3, np.nan), 9.0, previous, 0.3, 5, box)
    np.testing.assert_allclose(late.states[0], model.renormalise(previous.states[-1]))
    zero = fallback.fallback_plan(None, 9.0, None, 0.3, 5, box)
    assert zero.kind == "hold" and not np.any(zero.inputs)
    np.testing.assert_array_equal(zero.states[:, model.ROT], np.tile(np.eye(3).reshape(9), (6, 1)))


def test_the_people_are_the_keep_out_family_instance():
    assert People in kinds()
    sphere = People.spheres(SETTINGS.safety, [np.zeros(3), np.full(3, np.nan)])
    assert len(sphere) == 1 and sphere[0].radius_m == SETTINGS.safety.min_target_distance_m
    pushed = sphere[0].push_out(np.array([0.5, 0.0, 0.0]))
    assert pushed is not None
    np.testing.assert_allclose(pushed[0], [SETTINGS.safety.min_target_distance_m, 0.0, 0.0])
    assert sphere[0].push_out(np.array([5.0, 0.0, 0.0])) is None


def test_a_new_kind_of_keep_out_is_one_declaration(monkeypatch):
    # A tree where the unconstrained plan ends: declared here as a new module would
    # declare it, the problem keeps its plan out of it and relaxes for a start inside.
    monkeypatch.setattr(KeepOut, "_kinds", dict(KeepOut._kinds))
    settings = replace(SETTINGS, mode="full")
    x, ref = _problem(settings)
    free = CineMpc(settings, CAMERA).solve(x, ref, 0.0, time_budget_s=30.0)
    assert isinstance(free, Plan)
    centre = free.states[-1][model.P].copy()
    radius = 1.0
    assert np.linalg.norm(centre - x[model.P]) > radius + 0.5

    class Tree(KeepOut):
        name = "tree"
        reason = "tree"

        @classmethod
        def from_settings(cls, settings: MpcSettings) -> KeepOut:
            return cls(1, radius)

        def centres(self, ctx: FillContext):
            n = ctx.horizon
            return np.tile(centre, (n, 1, 1)), np.ones((n, 1), dtype=bool)

        @classmethod
        def spheres(cls, limits, now):
            return [Sphere(centre, radius, cls.reason)]

    assert Tree in kinds()
    mpc = CineMpc(settings, CAMERA)
    assert mpc.transcription.row_kinds[1].count("keepout.tree") == 1
    plan = mpc.solve(x, ref, 0.0, time_budget_s=30.0)
    assert isinstance(plan, Plan)
    gaps = np.linalg.norm(plan.states[1:, model.P] - centre, axis=1)
    assert np.all(gaps >= radius - 1e-3)
    # Starting inside: the bound relaxes to what full authority can reach, so the solve
    # is not infeasible from the first stage.
    inside = x.copy()
    inside[model.P] = centre + np.array([0.2, 0.0, 0.0])
    ctx = mpc._context(inside, ref, np.zeros(3))
    lbg = mpc.transcription.bounds(ctx)[2]
    rows = [i for i, kind in enumerate(k for ks in mpc.transcription.row_kinds for k in ks)
            if kind == "keepout.tree"]  # fmt: skip
    assert lbg[rows[0]] < radius**2 and lbg[rows[-1]] == pytest.approx(radius**2)
    # The independent clamp takes the new kind's spheres from the same family.
    assert [s.reason for s in spheres_now(settings.safety, {})] == ["tree"]
    zero = np.zeros(3)
    sp = VehicleSetpoint(0.0, inside[model.P], zero, zero, yaw_rad=0.0)
    clamped, reasons = clamp_vehicle_setpoint(sp, settings.safety, np.zeros(3))
    assert clamped is not None and "tree" in reasons
    assert np.linalg.norm(clamped.position_ned_m - centre) == pytest.approx(radius)
