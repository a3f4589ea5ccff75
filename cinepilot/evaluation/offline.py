"""The offline closed loop: scene -> tracker -> shot script -> MPC -> follower -> physics.

Time advances in fixed physics steps; the tracker is fed at the perception rate, setpoints
are streamed at the setpoint rate, the MPC ticks every dt on a snapshot of the state, as
the daemon does. Everything is seeded: two runs with the same arguments are identical.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from cinepilot.config.model import CinepilotConfig
from cinepilot.control.commands import PlanFollower
from cinepilot.control.mpc import CineMpc, PinnedLens
from cinepilot.control.plan import Plan, SolveFailure
from cinepilot.control.references import StepReference
from cinepilot.control.safety import (
    clamp_gimbal_command,
    clamp_lens_setpoint,
    clamp_vehicle_setpoint,
)
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray, camera_rotation, look_at, wrap_angle
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.estimation.types import TargetPrediction
from cinepilot.messages.lens import LensCommand, LensState
from cinepilot.shots.references import horizon_reference
from sitl import physics
from sitl.lens import LensSim
from sitl.scene import PersonTruth, Scene

Controller = Literal["cinempc", "baseline"]

#: The paper's baseline: intrinsics a camera operator would preset (SPEC section 2).
BASELINE_LENS = PinnedLens(focal_length_mm=35.0, focus_distance_m=5.0, f_number=4.0)


@dataclass(frozen=True)
class LoopRates:
    physics_dt_s: float = 0.01
    setpoint_hz: float = 20.0
    perception_hz: float = 10.0


@dataclass
class TickRecord:
    """What happened at one MPC tick, true world and controller side by side."""

    t_s: float
    camera_ned_m: FloatArray
    camera_rotation: FloatArray
    focal_length_mm: float
    focus_distance_m: float
    f_number: float
    truth: dict[str, PersonTruth]
    estimates_ned_m: dict[str, FloatArray]
    raw_ned_m: dict[str, FloatArray]
    true_reference: StepReference  # desired values computed from the truth at t_s
    solve_ms: float | None
    failed: bool
    inputs: FloatArray  # the first planned input (a, Omega, lens rates)


@dataclass
class FlightLog:
    controller: Controller
    t_start_s: float
    t_end_s: float
    ticks: list[TickRecord] = field(default_factory=list)
    solve_failures: int = 0
    clamps: dict[str, int] = field(default_factory=dict)


def _truth_predictions(truth: dict[str, PersonTruth], t_s: float) -> list[TargetPrediction]:
    out = []
    for tid, p in truth.items():
        out.append(
            TargetPrediction(
                target_id=tid,
                times_s=np.array([t_s]),
                positions_ned_m=np.asarray(p.position_ned_m, dtype=float).reshape(1, 3),
                velocities_ned_m_s=np.asarray(p.velocity_ned_m_s, dtype=float).reshape(1, 3),
                heading_rad=np.array([p.heading_rad]),
                body_points_ned_m={
                    n: np.asarray(v, dtype=float).reshape(1, 3)
                    for n, v in p.body_points_ned_m.items()
                },
            )
        )
    return out


def park_scene(config: CinepilotConfig, seed: int) -> Scene:
    """The paper's park scene with the config's body points on each person."""
    points = {t.id: dict(t.body_points_frd_m) for t in config.targets if t.body_points_frd_m}
    return Scene(scenario="park", seed=seed, body_points_frd_m=points)


def initial_camera(truth: dict[str, PersonTruth], focus_id: str) -> tuple[FloatArray, FloatArray]:
    """A hover 6 m in front of ``focus_id`` and 3 m up, looking at its chest."""
    p = truth[focus_id]
    h = p.heading_rad
    pos = np.asarray(p.position_ned_m) + np.array([6.0 * math.cos(h), 6.0 * math.sin(h), -3.0])
    rot = look_at(pos, np.asarray(p.position_ned_m) + np.array([0.0, 0.0, -1.2]))
    return pos, rot


def fly(
    config: CinepilotConfig,
    controller: Controller,
    t_start_s: float,
    t_end_s: float,
    seed: int = 0,
    scene: Scene | None = None,
    rates: LoopRates | None = None,
    time_budget_s: float = 10.0,
) -> FlightLog:
    """Fly the config's shot script from ``t_start_s`` to ``t_end_s`` (script time).

    ``time_budget_s`` is generous on purpose: offline, the loop waits for the solver; the
    solve times it records are the real ones and go into the report as such.
    """
    rates = rates or LoopRates()
    settings = replace(config.mpc_settings(), time_budget_s=time_budget_s)
    camera = config.camera_model()
    script = config.shot_script()
    pinned = BASELINE_LENS if controller == "baseline" else None
    mpc = CineMpc(settings, camera, pinned_lens=pinned)
    tracker = TargetTracker(config.to_tracker_settings())
    scene = scene or park_scene(config, seed)
    follower = PlanFollower(blend_s=settings.dt_s)
    safety = settings.safety
    lens_limits = settings.lens
    home = np.zeros(3)

    truth0 = scene.truth(t_start_s)
    focus_id = sorted(truth0)[0] if "man" not in truth0 else "man"
    cam_pos, cam_rot = initial_camera(truth0, focus_id)
    _, pitch0, yaw0 = _rpy(cam_rot)
    copter = physics.CopterState(position_ned_m=tuple(cam_pos), yaw_rad=yaw0)
    gimbal = physics.GimbalState(pitch_rad=pitch0, yaw_rad=0.0)
    gimbal_limits = physics.GimbalLimits(
        pitch_min_rad=safety.gimbal_pitch_rad.low, pitch_max_rad=safety.gimbal_pitch_rad.high,
        max_rate_rad_s=safety.max_gimbal_rate_rad_s * 1.5,
    )  # fmt: skip
    copter_limits = physics.CopterLimits()
    lens0 = BASELINE_LENS
    lens = LensSim(
        lens_limits,
        initial=LensState(t_start_s, lens0.focal_length_mm, lens0.focus_distance_m, lens0.f_number),
    )
    target = physics.hold_target(tuple(cam_pos), yaw0)
    gimbal_pitch = physics.AxisTarget(angle_rad=pitch0)
    gimbal_yaw = physics.AxisTarget(angle_rad=0.0)

    log = FlightLog(controller=controller, t_start_s=t_start_s, t_end_s=t_end_s)
    dt = rates.physics_dt_s
    steps_per_tick = round(settings.dt_s / dt)
    steps_per_setpoint = round(1.0 / (rates.setpoint_hz * dt))
    steps_per_track = round(1.0 / (rates.perception_hz * dt))
    n_steps = round((t_end_s - t_start_s) / dt)
    last_raw: dict[str, FloatArray] = {}
    plan: Plan | None = None

    for i in range(n_steps + 1):
        t = t_start_s + i * dt
        if i % steps_per_track == 0:
            for track in scene.observe(t):
                last_raw[track.target_id] = np.asarray(track.position.as_array(), dtype=float)  # type: ignore[union-attr]
                tracker.update(track, t)
        cam_rot = camera_rotation(0.0, gimbal.pitch_rad, copter.yaw_rad + gimbal.yaw_rad)
        lens_state = lens.state()
        if i % steps_per_tick == 0:
            x = model.DroneState(
                np.array(copter.position_ned_m), np.array(copter.velocity_ned_m_s), cam_rot,
                lens_state.focal_length_mm, lens_state.focus_distance_m, lens_state.f_number,
            ).to_vector()  # fmt: skip
            times = t + settings.dt_s * np.arange(1, settings.horizon + 1)
            predictions = tracker.predict_all(times, t)
            predicted_cam = (
                None if plan is None else np.array([plan.sample(tk)[0][model.P] for tk in times])
            )
            ref = horizon_reference(
                script, script_start_s=0.0, step_times_s=times,
                predictions=predictions.values(), camera_position_ned_m=x[model.P],
                camera=camera, predicted_camera_positions_ned_m=predicted_cam,
                focal_length_mm=lens_state.focal_length_mm,
            )  # fmt: skip
            result = mpc.solve(x, ref, t, plan, home_ned_m=home)
            failed = isinstance(result, SolveFailure)
            if isinstance(result, SolveFailure):
                log.solve_failures += 1
                plan = result.fallback
            else:
                plan = result
            follower.update(plan, t)
            truth = scene.truth(t)
            true_ref = horizon_reference(
                script, script_start_s=0.0, step_times_s=[t],
                predictions=_truth_predictions(truth, t), camera_position_ned_m=x[model.P],
                camera=camera, focal_length_mm=lens_state.focal_length_mm,
            ).steps[0]  # fmt: skip
            stats = result.stats
            log.ticks.append(
                TickRecord(
                    t_s=t,
                    camera_ned_m=np.array(copter.position_ned_m),
                    camera_rotation=cam_rot,
                    focal_length_mm=lens_state.focal_length_mm,
                    focus_distance_m=lens_state.focus_distance_m,
                    f_number=lens_state.f_number,
                    truth=truth,
                    estimates_ned_m={k: v.positions_ned_m[0] - v.velocities_ned_m_s[0]
                                     * (v.times_s[0] - t) for k, v in predictions.items()},
                    raw_ned_m=dict(last_raw),
                    true_reference=true_ref,
                    solve_ms=None if stats is None else stats.solve_time_s * 1e3,
                    failed=failed,
                    inputs=plan.inputs[0].copy(),
                )
            )  # fmt: skip
        if i % steps_per_setpoint == 0 and follower.plan is not None:
            estimates = [v.positions_ned_m[0] for v in tracker.predict_all([t], t).values()]
            sp, why = clamp_vehicle_setpoint(follower.vehicle_setpoint(t), safety, home, estimates)
            _count(log, why)
            if sp is not None:
                target = physics.CopterTarget(
                    position_ned_m=tuple(sp.position_ned_m),
                    velocity_ned_m_s=tuple(sp.velocity_ned_m_s),
                    accel_ned_m_s2=tuple(sp.acceleration_ned_m_s2),
                    yaw_rad=sp.yaw_rad,
                )
            gc, why = clamp_gimbal_command(follower.gimbal_command(t), safety)
            _count(log, why)
            if gc is not None:
                gimbal_pitch = physics.AxisTarget(gc.pitch_rad, gc.pitch_rate_rad_s)
                rel_yaw = float(wrap_angle(gc.yaw_rad - copter.yaw_rad))
                gimbal_yaw = physics.AxisTarget(rel_yaw, gc.yaw_rate_rad_s - copter.yaw_rate_rad_s)
            ls, why = clamp_lens_setpoint(follower.lens_setpoint(t), lens_limits)
            _count(log, why)
            if ls is not None:
                lens.command(
                    LensCommand(
                        stamp_s=t, focal_length_mm=ls.focal_length_mm,
                        focus_distance_m=ls.focus_distance_m, f_number=ls.f_number,
                        focal_rate_mm_s=ls.focal_rate_mm_s, focus_rate_m_s=ls.focus_rate_m_s,
                        f_number_rate_1_s=ls.f_number_rate_1_s,
                    )
                )  # fmt: skip
        copter = physics.step_copter(copter, target, copter_limits, dt, motors_on=True)
        gimbal = physics.step_gimbal(gimbal, gimbal_pitch, gimbal_yaw, gimbal_limits, dt)
        lens.step(dt)
    return log


def _count(log: FlightLog, reasons: Iterable[str]) -> None:
    for r in reasons:
        log.clamps[r] = log.clamps.get(r, 0) + 1


def _rpy(rot: FloatArray) -> tuple[float, float, float]:
    from cinepilot.core.geometry import camera_rpy

    return camera_rpy(rot)


def sequence_window(config: CinepilotConfig, index: int) -> tuple[float, float]:
    """(start, end) in script time of the script's sequence ``index`` (0-based)."""
    seq = config.shot_script().sequences[index]
    # The last sequence may run "until replaced" (end = inf): evaluate 15 s of it.
    end = seq.end_s if math.isfinite(seq.end_s) else seq.start_s + 15.0
    return seq.start_s, end


def find_sequence(config: CinepilotConfig, number: int) -> int:
    """Index of the paper's sequence ``number`` (2, 3, 5...) in the script by name."""
    names: Sequence[str] = [s.name for s in config.shot_script().sequences]
    for i, n in enumerate(names):
        if n.startswith(f"seq{number}_") or n == f"seq{number}":
            return i
    raise KeyError(f"no sequence named seq{number}_* in the script ({', '.join(names)})")
