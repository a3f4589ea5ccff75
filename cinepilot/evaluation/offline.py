"""The offline closed loop: the daemon's own tick and command path, in simulated time.

scene -> tracker -> :class:`~cinepilot.daemon.controller.TickController` (the daemon's
reference, plan adoption, plan following and clamp) -> the link's gimbal law -> the mock
vehicle's physics (:mod:`sitl.physics`) and the simulated lens. Time advances in fixed
physics steps; the tracker is fed at the perception rate, commands are streamed at the
setpoint rate, and the MPC ticks every dt on a snapshot of the state taken
:func:`~cinepilot.daemon.controller.plan_lead_s` before a stream tick, as the daemon does.
A plan takes effect when its solve would have finished: the snapshot's time plus the
solve's measured latency (rounded up to the physics step), or a fixed ``latency_s``.
Everything else is seeded: with a fixed latency, two runs with the same arguments are
identical.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from cinepilot.config.model import CinepilotConfig
from cinepilot.control.commands import GimbalCommand
from cinepilot.control.mpc import CineMpc, PinnedLens
from cinepilot.control.plan import Plan, SolveFailure
from cinepilot.control.references import HorizonReference, StepReference
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray, camera_rotation, look_at
from cinepilot.daemon.controller import PlanMargins, TickController, plan_lead_s, state_vector
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.estimation.types import TargetPrediction
from cinepilot.messages.lens import LensCommand, LensState
from cinepilot.shots.references import horizon_reference
from sitl import physics
from sitl.lens import LensSim
from sitl.scene import PersonTruth, Scene
from sitl.vehicle import Flavour as VehicleFlavour
from sitl.vehicle import copter_limits_for

Controller = Literal["cinempc", "baseline"]
#: Where a flight starts: hovering 6 m in front of the first target (one sequence alone),
#: or where ``cinepilot sim`` engages, over home at the take-off altitude (the script).
Start = Literal["in_front", "takeoff"]
Flavour = Literal["ardupilot", "px4"]

#: The paper's baseline: intrinsics a camera operator would preset (SPEC section 2); the
#: daemon's ``--baseline`` flies the same.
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
    #: When this tick's plan took effect, s after the snapshot (None: not recorded).
    latency_s: float | None = None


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


def link_gimbal_targets(
    command: GimbalCommand, flavour: Flavour
) -> tuple[physics.AxisTarget, physics.AxisTarget]:
    """The link's gimbal control law as the mock's gimbal takes it: (pitch, earth-frame yaw).

    Both flavours' links send angle targets with an earth-frame yaw and the rates unset
    (NaN) in GIMBAL_MANAGER_SET_ATTITUDE
    (:meth:`cinepilot.adapters.mavlink_link.MavlinkLink.set_gimbal`). The mock's ArduPilot
    takes the angles (angles win over rates), its PX4 each axis's angle with no rate (each
    firmware profile's ``gimbal_demand`` in ``sitl.vehicle.profiles``); the yaw is turned
    into the body frame at every physics step (:func:`gimbal_body_targets`).
    """
    if flavour not in ("ardupilot", "px4"):
        raise ValueError(f"no gimbal law for the autopilot {flavour!r}")
    return (physics.AxisTarget(angle_rad=command.pitch_rad),
            physics.AxisTarget(angle_rad=command.yaw_rad))  # fmt: skip


def gimbal_body_targets(
    pitch: physics.AxisTarget, yaw_earth: physics.AxisTarget, vehicle_yaw_rad: float
) -> tuple[physics.AxisTarget, physics.AxisTarget]:
    """An earth-frame yaw target in the gimbal's (body) frame, as the mock does each step."""
    if yaw_earth.angle_rad is None:
        return pitch, yaw_earth
    body = physics.wrap_pi(yaw_earth.angle_rad - vehicle_yaw_rad)
    return pitch, physics.AxisTarget(angle_rad=body, rate_rad_s=yaw_earth.rate_rad_s)


def step_mount(
    gimbal: physics.GimbalState,
    pitch: physics.AxisTarget,
    yaw: physics.AxisTarget,
    limits: physics.GimbalLimits,
    dt_s: float,
    flavour: Flavour,
) -> physics.GimbalState:
    """One physics step of the camera mount as the mock has it per flavour (body-frame
    targets). ArduPilot's servo mount and PX4's own gimbal output (MNT_MODE_OUT 0) both put
    the camera on its angle targets at once, as the firmware reports it; an axis with only
    a rate target integrates it (physics.step_direct_mount). With a slewing model here
    the offline camera trailed the live one by ~0.2 s at every turn (seq. 5 image 21.7 px
    offline against 15.1 in `cinepilot sim`, 18.5 with the servo mount)."""
    if flavour not in ("ardupilot", "px4"):
        raise ValueError(f"no camera mount for the autopilot {flavour!r}")
    return physics.step_direct_mount(gimbal, pitch, yaw, limits, dt_s)


def fly(
    config: CinepilotConfig,
    controller: Controller,
    t_start_s: float,
    t_end_s: float,
    seed: int = 0,
    scene: Scene | None = None,
    rates: LoopRates | None = None,
    latency_s: float | None = None,
    time_budget_s: float | None = None,
    start: Start = "in_front",
    gimbal_law: Flavour | None = None,
) -> FlightLog:
    """Fly the config's shot script from ``t_start_s`` to ``t_end_s`` (script time, s).

    The daemon's tick and command path (:class:`TickController`, built as the daemon
    builds it) in simulated time. ``latency_s``: when a plan takes effect after its
    snapshot; None: the solve's measured time (the wall time of the call), rounded up to
    the physics step. ``time_budget_s``: the solver's budget (None: the config's, as in
    the daemon). ``gimbal_law``: the flavour flown, whose link steers the gimbal and
    whose SITL vehicle the mock copter responds as (None: the config's autopilot).
    """
    rates = rates or LoopRates()
    limits = config.mpc_settings()
    camera = config.camera_model()
    tracker = TargetTracker(config.to_tracker_settings())
    # The daemon's default margins (DaemonOptions takes its defaults from PlanMargins).
    ctl = TickController(limits, camera, config.shot_script(), tracker, PlanMargins(),
                         drag_1_s=config.vehicle.drag_1_s,
                         command_period_s=1.0 / rates.setpoint_hz)  # fmt: skip
    planning = ctl.planning
    if time_budget_s is not None:
        planning = replace(planning, time_budget_s=time_budget_s)
    pinned = BASELINE_LENS if controller == "baseline" else None
    mpc = CineMpc(planning, camera, pinned_lens=pinned)
    law: Flavour = gimbal_law or config.vehicle.autopilot
    scene = scene or park_scene(config, seed)

    truth0 = scene.truth(t_start_s)
    if start == "in_front":
        focus_id = sorted(truth0)[0] if "man" not in truth0 else "man"
        cam_pos, cam_rot = initial_camera(truth0, focus_id)
        _, pitch0, yaw0 = _rpy(cam_rot)
    else:
        cam_pos = np.array([0.0, 0.0, -config.vehicle.takeoff_altitude_m])
        pitch0, yaw0 = 0.0, 0.0
    copter = physics.CopterState(position_ned_m=tuple(cam_pos), yaw_rad=yaw0)
    gimbal = physics.GimbalState(pitch_rad=pitch0, yaw_rad=0.0)
    # The mock vehicle's own models (sitl.vehicle.VehicleConfig's defaults for the flavour).
    gimbal_limits = physics.GimbalLimits()
    copter_limits = copter_limits_for(VehicleFlavour(law))
    lens0 = BASELINE_LENS
    lens = LensSim(
        limits.lens,
        initial=LensState(t_start_s, lens0.focal_length_mm, lens0.focus_distance_m, lens0.f_number),
    )
    target = physics.hold_target(tuple(cam_pos), yaw0)
    gimbal_pitch = physics.AxisTarget(angle_rad=pitch0)
    gimbal_yaw_earth = physics.AxisTarget(angle_rad=yaw0)

    log = FlightLog(controller=controller, t_start_s=t_start_s, t_end_s=t_end_s)
    dt = rates.physics_dt_s
    steps_per_tick = round(limits.dt_s / dt)
    steps_per_setpoint = round(1.0 / (rates.setpoint_hz * dt))
    # The daemon's phase: each MPC tick's snapshot is taken plan_lead_s before a stream
    # tick (to the physics step), not at one, where the camera's last command is a whole
    # stream period old.
    lead_steps = round(plan_lead_s(rates.setpoint_hz) / dt)
    steps_per_track = round(1.0 / (rates.perception_hz * dt))
    n_steps = round((t_end_s - t_start_s) / dt)
    last_raw: dict[str, FloatArray] = {}
    #: A solve that has not finished yet: (the step it takes effect at, its result, the
    #: reference it was solved for).
    pending: tuple[int, Plan | SolveFailure, HorizonReference] | None = None

    for i in range(n_steps + 1):
        t = t_start_s + i * dt
        if pending is not None and i >= pending[0]:
            ctl.adopt(pending[1], t, pending[2])
            pending = None
        if i % steps_per_track == 0:
            for track in scene.observe(t):
                last_raw[track.target_id] = np.asarray(track.position.as_array(), dtype=float)  # type: ignore[union-attr]
                tracker.update(track, t)
        camera_yaw = copter.yaw_rad + gimbal.yaw_rad
        cam_rot = camera_rotation(0.0, gimbal.pitch_rad, camera_yaw)
        lens_state = lens.state()
        lens_now = (lens_state.focal_length_mm, lens_state.focus_distance_m, lens_state.f_number)
        # The daemon's tick: a snapshot, the reference, a solve (skipped while one runs).
        if i % steps_per_tick == 0 and pending is None:
            x = state_vector(np.array(copter.position_ned_m), np.array(copter.velocity_ned_m_s),
                             gimbal.pitch_rad, camera_yaw, lens_now)  # fmt: skip
            if x is None:
                raise ValueError(f"non-finite simulated state at t = {t:.2f} s")
            ref = ctl.reference(x, t, script_start_s=0.0)
            tic = time.perf_counter()
            result = mpc.solve(x, ref, t, ctl.warm_start, home_ned_m=ctl.home_ned_m)
            took_s = time.perf_counter() - tic if latency_s is None else latency_s
            delay_steps = max(0, math.ceil(took_s / dt - 1e-9))
            if delay_steps == 0:
                ctl.adopt(result, t, ref)
            else:
                pending = (i + delay_steps, result, ref)
            failed = isinstance(result, SolveFailure)
            log.solve_failures += int(failed)
            plan = result.fallback if isinstance(result, SolveFailure) else result
            truth = scene.truth(t)
            true_ref = horizon_reference(
                ctl.script, script_start_s=0.0, step_times_s=[t],
                predictions=_truth_predictions(truth, t), camera_position_ned_m=x[model.P],
                camera=camera, focal_length_mm=lens_state.focal_length_mm,
            ).steps[0]  # fmt: skip
            stats = result.stats
            estimates = tracker.predict_all([t], t)
            log.ticks.append(
                TickRecord(
                    t_s=t,
                    camera_ned_m=np.array(copter.position_ned_m),
                    camera_rotation=cam_rot,
                    focal_length_mm=lens_state.focal_length_mm,
                    focus_distance_m=lens_state.focus_distance_m,
                    f_number=lens_state.f_number,
                    truth=truth,
                    estimates_ned_m={k: v.positions_ned_m[0] for k, v in estimates.items()},
                    raw_ned_m=dict(last_raw),
                    true_reference=true_ref,
                    solve_ms=None if stats is None else stats.solve_time_s * 1e3,
                    failed=failed,
                    inputs=plan.inputs[0].copy(),
                    latency_s=delay_steps * dt,
                )
            )
        # The daemon's engaged stream tick: the followed plan's commands through the clamp.
        if (i - lead_steps) % steps_per_setpoint == 0 and ctl.follower.plan is not None:
            commands = ctl.commands(t, np.array(copter.position_ned_m))
            _count(log, commands.reasons)
            sp = commands.vehicle
            if sp is not None:
                target = physics.CopterTarget(
                    position_ned_m=tuple(sp.position_ned_m),
                    velocity_ned_m_s=tuple(sp.velocity_ned_m_s),
                    accel_ned_m_s2=tuple(sp.acceleration_ned_m_s2),
                    yaw_rad=sp.yaw_rad,
                )
            if commands.gimbal is not None:
                gimbal_pitch, gimbal_yaw_earth = link_gimbal_targets(commands.gimbal, law)
            ls = commands.lens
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
        pitch_t, yaw_t = gimbal_body_targets(gimbal_pitch, gimbal_yaw_earth, copter.yaw_rad)
        gimbal = step_mount(gimbal, pitch_t, yaw_t, gimbal_limits, dt, law)
        lens.step(dt)
    return log


def _count(log: FlightLog, reasons: Iterable[str]) -> None:
    for r in reasons:
        log.clamps[r] = log.clamps.get(r, 0) + 1


def _rpy(rot: FloatArray) -> tuple[float, float, float]:
    from cinepilot.core.geometry import camera_rpy

    return camera_rpy(rot)


def script_window(config: CinepilotConfig) -> tuple[float, float]:
    """(0, end) in script time of the whole script (its last sequence as in ``sequence_window``)."""
    script = config.shot_script()
    return 0.0, sequence_window(config, len(script.sequences) - 1)[1]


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
