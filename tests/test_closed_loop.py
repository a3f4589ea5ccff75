"""Shot script + tracker + MPC together, closed on the model: the paper's seq. 3 and 5.

Not the simulator (that is `cinepilot evaluate`): the plant here is the MPC's own model
and the targets are the bench's two walkers, observed at 10 Hz with the paper's noise.
Errors are measured against the true scene, never against the estimates.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cinepilot.config.loader import load_config
from cinepilot.config.shipped import shipped_config_path
from cinepilot.control.mpc import CineMpc
from cinepilot.control.plan import SolveFailure
from cinepilot.core import model, optics
from cinepilot.core.camera import project
from cinepilot.core.geometry import body_to_world, heading_rotation, look_at
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.messages.targets import PositionNed, TargetTrack
from cinepilot.shots.references import horizon_reference
from cinepilot.tools.bench import scene_at


def fly_sequence(start_in_script_s: float, duration_s: float, seed: int):
    config = load_config(shipped_config_path("paper"))
    # Offline: no real-time budget (timing is the bench's business, not a test's).
    settings = replace(config.mpc_settings(), time_budget_s=10.0)
    camera = config.camera_model()
    script = config.shot_script()
    mpc = CineMpc(settings, camera)
    tracker = TargetTracker(config.to_tracker_settings())
    rng = np.random.default_rng(seed)
    cam0 = np.array([2.0, -3.0, -3.0])
    x = model.DroneState(cam0, np.zeros(3), look_at(cam0, [8.0, 0.5, -1.2]), 35.0, 6.0, 4.0)
    x = x.to_vector()
    dt = settings.dt_s
    plan = None
    log = []
    failures = 0
    t = 0.0
    next_track = 0.0
    while t < duration_s:
        # Perception at 10 Hz between ticks.
        while next_track <= t + 1e-9:
            for name, (p, h) in scene_at(next_track).items():
                noisy = p + rng.normal(0.0, 0.04, 3)
                track = TargetTrack(
                    target_id=name,
                    stamp_s=next_track,
                    position=PositionNed(*map(float, noisy)),
                    heading_rad=float(h + rng.normal(0.0, 0.01)),
                )
                tracker.update(track, next_track)
            next_track += 0.1
        times = t + dt * np.arange(1, settings.horizon + 1)
        predictions = tracker.predict_all(times, t).values()
        ref = horizon_reference(
            script,
            script_start_s=-start_in_script_s,
            step_times_s=times,
            predictions=predictions,
            camera_position_ned_m=x[model.P],
            camera=camera,
            # Distances in the focus references are taken from where the last plan puts
            # the camera at each step, as the daemon does.
            predicted_camera_positions_ned_m=(
                None if plan is None else np.array([plan.sample(tk)[0][model.P] for tk in times])
            ),
        )
        result = mpc.solve(x, ref, t, plan)
        if isinstance(result, SolveFailure):
            failures += 1
            plan = result.fallback
        else:
            plan = result
        x = plan.states[1]
        t += dt
        log.append((t, x.copy(), scene_at(t), ref.steps[0]))
    return config, camera, log, failures


def test_seq3_focus_follows_the_man():
    # Seq. 3 lasts 30 s -> 45 s in paper.toml; as in the paper's metric, measure its
    # second half, after the transition.
    _, _, log, failures = fly_sequence(30.0, 15.0, seed=1)
    assert failures == 0
    near_err, far_err = [], []
    for t, x, scene, _ in log:
        if t < 7.5:
            continue
        d_man = float(np.linalg.norm(scene["man"][0] - x[model.P]))
        dof = optics.depth_of_field(x[model.FOCAL], x[model.APERTURE], x[model.FOCUS])
        near_err.append(dof.near_m - (d_man - 2.5))
        far_err.append((dof.far_m if math.isfinite(dof.far_m) else 1e3) - (d_man + 1.0))
    assert np.sqrt(np.mean(np.square(near_err))) < 0.3
    assert np.sqrt(np.mean(np.square(far_err))) < 0.5


def test_seq5_cowboy_composition():
    config, camera, log, failures = fly_sequence(60.0, 15.0, seed=2)
    assert failures == 0
    offsets = {t.id: t for t in config.targets}
    errors = []
    for t, x, scene, step in log:
        if t < 7.5:
            continue
        rot = model.rotation_of(x)
        for point in step.points:
            p, h = scene[point.target_id]
            offset = np.asarray(offsets[point.target_id].body_points_frd_m[point.point_name])
            true_point = body_to_world(heading_rotation(h), p, offset)
            uv = project(camera, rot, x[model.P], true_point, x[model.FOCAL])
            errors.append(np.subtract(uv, point.desired_px))
    assert errors, "seq. 5 controls image points"
    rmse = float(np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))
    assert rmse < 25.0, rmse


@pytest.mark.parametrize("start", [15.0])
def test_seq2_high_angle_runs_without_failures(start):
    _, _, log, failures = fly_sequence(start, 6.0, seed=3)
    assert failures == 0
    for _, x, scene, _ in log:
        assert np.linalg.norm(scene["man"][0] - x[model.P]) >= 2.0 - 1e-3
