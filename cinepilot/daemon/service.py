"""The cinepilot service: one asyncio loop that owns every task and closes everything.

Tasks (all owned, all cancelled on shutdown):
- inputs: Zenoh samples (targets, lens state, shots) validated into the tracker and state;
- mpc: every dt, a snapshot of the state, a solve in the executor, a new plan to follow;
- stream: at the setpoint rate, the engagement decision and the commands it allows
  (vehicle setpoints, gimbal, lens), each through the independent clamp;
- status: the status and health on Zenoh and in the flight log, and sd_notify;
- optionally the simulator's autostart (arm, take off, guided) and a run duration.

The MPC never runs on the loop: solves go to a one-thread executor, and the plan they
return is stamped with the snapshot's time. SIGTERM/SIGINT stop commanding, release the
gimbal, flush the log and return 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import signal
import time
from collections import Counter, deque
from collections.abc import Awaitable, Callable, Coroutine
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cinepilot.adapters.vehicle import (
    GUIDED_LIMIT_PARAMETERS,
    ArmingReadiness,
    FlightMode,
    LinkSettings,
    LocalPositionNed,
    VehicleLink,
    VehicleLinkError,
    VehicleTelemetry,
    arming_readiness,
    identity_problem,
    limits_beyond_vehicle,
    open_vehicle_link,
)
from cinepilot.adapters.zenoh_bus import BusError, ZenohBus, session_config
from cinepilot.adapters.zenoh_session import ReceivedSample
from cinepilot.config.errors import ConfigError
from cinepilot.config.model import CinepilotConfig
from cinepilot.control.commands import GimbalCommand, LensSetpoint, VehicleSetpoint
from cinepilot.control.fallback import hold_plan
from cinepilot.control.mpc import PinnedLens
from cinepilot.control.plan import Plan, SolveFailure
from cinepilot.control.solver_process import SolverProcess, SolverProcessError
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray, camera_rpy
from cinepilot.daemon.controller import PlanMargins, TickController, plan_lead_s, state_vector
from cinepilot.daemon.engagement import Decision, Engagement, EngagementInputs, decide
from cinepilot.daemon.sdnotify import SdNotifier
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.messages.lens import LensCommand, LensState, MessageError, parse_lens_state
from cinepilot.messages.shots import parse_shot_message, shot_verdict_body
from cinepilot.recorder import channels as ch
from cinepilot.recorder.mcap_log import FlightRecorder
from cinepilot.shots.script import ShotScript


@dataclass(frozen=True)
class DaemonOptions:
    """How this run of the service behaves beyond the config file."""

    log_dir: Path = Path("cinepilot-logs")
    #: The daemon's clock is ``time.time() - epoch_s``; track stamps must use the same.
    epoch_s: float = 0.0
    #: Stop after this long (the simulator); None: until SIGTERM.
    duration_s: float | None = None
    #: Arm, take off and switch to the guided mode (only where the config allows it).
    autostart: bool = False
    #: Land when the duration is over (only where the config allows it).
    land_at_end: bool = False
    baseline: bool = False
    setpoint_hz: float = 20.0
    status_hz: float = 2.0
    state_max_age_s: float = 0.5
    lens_max_age_s: float = 1.0
    px4_takeover_lockout_s: float = 5.0
    # The plan's margins inside the limits (cinepilot.daemon.controller.PlanMargins says
    # what each is for); the offline evaluation flies PlanMargins' defaults too.
    distance_margin_m: float = PlanMargins.distance_margin_m
    vehicle_lag_s: float = PlanMargins.vehicle_lag_s
    altitude_margin_m: float = PlanMargins.altitude_margin_m
    #: Print events on stdout (the service's journal); always in the flight log.
    echo_events: bool = True


#: Seconds between two ``progress`` events (script time, sequence, state, last solve).
PROGRESS_PERIOD_S = 2.0


class DaemonError(RuntimeError):
    """The service could not start (config, link or bus)."""


def _within(bounds: Any, value: float, relative_tolerance: float) -> bool:
    """``value`` in the (positive) ``bounds``, each widened by a fraction of itself."""
    low = bounds.low * (1.0 - relative_tolerance)
    high = bounds.high * (1.0 + relative_tolerance)
    return bool(low <= value <= high)


def _f(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


class Daemon:
    def __init__(self, config: CinepilotConfig, options: DaemonOptions) -> None:
        self.config = config
        self.options = options
        self.settings = config.mpc_settings()
        self.camera = config.camera_model()
        self.tracker = TargetTracker(config.to_tracker_settings())
        # The tick, the plan following and the clamp, shared with the offline evaluation.
        # The plan keeps margins inside the limits (the vehicle lags its setpoints, the
        # targets are estimates); the clamp before every send keeps the limits themselves.
        margins = PlanMargins(options.distance_margin_m, options.vehicle_lag_s,
                              options.altitude_margin_m)  # fmt: skip
        self.controller = TickController(
            self.settings, self.camera, config.shot_script(), self.tracker, margins,
            drag_1_s=config.vehicle.drag_1_s, command_period_s=1.0 / self.options.setpoint_hz,
        )  # fmt: skip
        self.mpc_settings = self.controller.planning
        self.follower = self.controller.follower
        self.stop_event = asyncio.Event()
        self.decision = Decision(Engagement.PASSIVE, "starting")
        self.counters: Counter[str] = Counter()
        self.rejects: Counter[str] = Counter()
        self.clamps = self.controller.clamps
        self.solve_ms: deque[float] = deque(maxlen=200)
        self.solve_failures = 0
        self.script_start_s: float | None = None
        self.lens_state: LensState | None = None
        self.last_lens_command: LensSetpoint | None = None
        self.last_mpc_tick_s = -math.inf
        self.hold_setpoint: VehicleSetpoint | None = None
        self.left_guided_s = -math.inf
        self.gimbal_controlled = False
        self._autostart_failed = False
        self._identity_said: str | None = None
        self.last_plan_result: Plan | SolveFailure | None = None
        self._track_logged: dict[str, float] = {}
        self._tasks: list[asyncio.Task[None]] = []
        # Waits, off the loop, for the solver process to build its problem; the solves
        # themselves run in that process (cinepilot.control.solver_process).
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cinepilot-mpc")
        self.link: VehicleLink | None = None
        self.bus: ZenohBus | None = None
        self.session: Any = None
        self.recorder: FlightRecorder | None = None
        self.notifier = SdNotifier()
        self.mpc: SolverProcess | None = None
        self.foxglove: Any = None  # cinepilot.daemon.foxglove_live.FoxgloveOutput

    @property
    def script(self) -> ShotScript:
        """The shot script flown (replaced by a shot message)."""
        return self.controller.script

    @script.setter
    def script(self, script: ShotScript) -> None:
        self.controller.script = script

    @property
    def targets_fresh(self) -> bool:
        """Whether the last tick had a fresh estimate of any target."""
        return self.controller.targets_fresh

    # ------------------------------------------------------------------ time and logging
    def now(self) -> float:
        return time.time() - self.options.epoch_s

    def log(self, channel: str, payload: dict[str, Any]) -> None:
        if self.recorder is not None:
            self.recorder.write(channel, self.now(), payload)

    def event(self, kind: str, text: str) -> None:
        self.log(ch.EVENTS, {"stamp_s": self.now(), "kind": kind, "text": text})
        if self.options.echo_events:
            print(f"[cinepilot {self.now():7.2f}] {kind}: {text}", flush=True)

    # ----------------------------------------------------------------------------- run
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.stop_event.set)
        self.options.log_dir.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        # Foxglove's well-known schemas (3D scene, predicted frame) beside the JSON channels.
        encoded = _foxglove_channels() if self.config.foxglove.log_scene else {}
        self.recorder = FlightRecorder(
            self.options.log_dir / f"flight-{stamp}.mcap", encoded_channels=encoded
        )
        try:
            await self._start(loop)
            self.notifier.ready()
            self.event("start", f"engagement {self.decision.state.value}: {self.decision.reason}")
            planned, limits = self.mpc_settings.safety, self.settings.safety
            self.event("limits", (
                "the plan keeps margins inside the limits for the vehicle's lag: geofence "
                f"{planned.geofence_radius_m:.1f} m (limit {limits.geofence_radius_m:.1f} m), "
                f"altitude {planned.altitude_m.low:.2f}-{planned.altitude_m.high:.2f} m, "
                f"target distance >= {planned.min_target_distance_m:.1f} m; the clamp holds the "
                "limits themselves, with a braking envelope"))  # fmt: skip
            self._spawn(self._input_loop())
            # One clock for both loops: their phase is what sets the plan's latency.
            epoch = loop.time()
            self._spawn(self._mpc_loop(epoch))
            self._spawn(self._stream_loop(epoch))
            self._spawn(self._status_loop())
            if self.config.foxglove.listen is not None or self.config.foxglove.log_scene:
                from cinepilot.daemon.foxglove_live import FoxgloveOutput

                self.foxglove = FoxgloveOutput(self)
                self.foxglove.start()
                self._spawn(self.foxglove.run())
            self._spawn(self._check_vehicle_limits())
            if self.options.autostart:
                self._spawn(self._autostart())
            if self.options.duration_s is not None:
                self._spawn(self._stop_after(self.options.duration_s))
            await self.stop_event.wait()
        finally:
            await self._shutdown()
        return 0

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> None:
        task = asyncio.create_task(coro)
        task.add_done_callback(self._task_done)
        self._tasks.append(task)

    def _task_done(self, task: asyncio.Task[None]) -> None:
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            # A task that dies takes the service down: systemd restarts it passive.
            self.event("error", f"task {task.get_coro()!r} failed: {exc!r}")
            self.stop_event.set()

    async def _start(self, loop: asyncio.AbstractEventLoop) -> None:
        pinned = PinnedLens() if self.options.baseline else None

        # The MPC runs in its own process, so nothing in this one slows a solve. Building
        # it loads the compiled solver code from the cache, or compiles it the first time
        # (seconds; `cinepilot build-solver` does it ahead): said with its time.
        def progress(line: str) -> None:
            # A first build compiles for seconds to minutes (a Pi, a long horizon): systemd
            # is told to wait for it rather than kill the start at TimeoutStartSec.
            self.notifier.notify("EXTEND_TIMEOUT_USEC=900000000", f"STATUS=solver: {line}")
            loop.call_soon_threadsafe(self.event, "solver", line)

        mpc = SolverProcess(
            self.mpc_settings,
            self.camera,
            pinned_lens=pinned,
            progress=progress,
            nice=self.config.mpc.solver_nice,
        )
        t0 = time.perf_counter()
        try:
            await loop.run_in_executor(self._executor, mpc.start)
        except SolverProcessError as exc:
            raise DaemonError(str(exc)) from exc
        self.mpc = mpc
        self.event(
            "solver",
            f"ready in {time.perf_counter() - t0:.1f} s: {mpc.code_status}; {mpc.priority}",
        )
        v = self.config.vehicle
        if v.backend == "mavsdk":
            connection = v.mavsdk_address()
        elif v.is_serial:
            connection = f"{v.connection},{v.baud_rate}"
        else:
            connection = v.connection
        settings = LinkSettings(
            connection=connection,
            flavour=v.autopilot,
            target_system=v.target_system_id,
            target_component=v.target_component_id,
            source_system=v.system_id,
            source_component=v.component_id,
            signing_key_file=v.signing_key_file,
            allow_flight_commands=bool(v.allow_arming or v.allow_takeoff or v.allow_mode_change),
            # The link adds angle feedback to the planned rates: it must respect the limit too.
            gimbal_max_rate_rad_s=self.settings.safety.max_gimbal_rate_rad_s,
            gimbal_report_frame=v.gimbal_report_frame,
        )
        try:
            self.link = open_vehicle_link(v.backend, settings)
            await self.link.start()
        except (VehicleLinkError, OSError) as exc:
            raise DaemonError(f"vehicle link {v.connection!r}: {exc}") from exc
        z = self.config.zenoh
        import zenoh

        try:
            zc = session_config(z.mode, z.listen, z.connect, z.multicast_scouting, z.config_file)
            self.session = await loop.run_in_executor(None, zenoh.open, zc)
            self.bus = ZenohBus(self.session, self.config.key_prefix())
            self.bus.start(loop)
        except (BusError, zenoh.ZError, OSError) as exc:
            raise DaemonError(f"zenoh: {exc}") from exc

    async def _stop_after(self, duration_s: float) -> None:
        """Stop ``duration_s`` into the shot script (land first where allowed).

        The script starts when cinepilot first flies the vehicle; a vehicle that takes a
        minute to become ready (ArduPilot's EKF) must not eat the script's time. If it
        never starts, the run ends once the autostart gave up or after the arming wait.
        """
        limit_s = self.config.vehicle.arming_wait_s + 120.0
        await self._wait(lambda: self.script_start_s is not None or self._autostart_failed, limit_s)
        if self.script_start_s is not None:
            await asyncio.sleep(max(0.0, self.script_start_s + duration_s - self.now()))
            self.event("stop", f"duration {duration_s:.0f} s of shot script reached")
        else:
            self.event("stop", "the shot script never started: stopping")
        if self.options.land_at_end and self.config.vehicle.allow_mode_change and self.link:
            with contextlib.suppress(VehicleLinkError):
                result = await self.link.land()
                self.event("land", result.describe())
                await self._wait(lambda: not self._airborne(), 60.0)
        self.stop_event.set()

    async def _shutdown(self) -> None:
        self.notifier.stopping()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        if self.foxglove is not None:
            self.foxglove.close()
        if self.link is not None:
            if self.gimbal_controlled:
                with contextlib.suppress(VehicleLinkError, asyncio.TimeoutError):
                    await asyncio.wait_for(self.link.release_gimbal_control(), 2.0)
            await self.link.close()
        if self.bus is not None:
            self.bus.close()
        if self.session is not None:
            self.session.close()
        if self.mpc is not None:
            await self.mpc.close()
        self._executor.shutdown(wait=True, cancel_futures=True)
        self.event("exit", "stopped commanding, gimbal released, log flushed")
        if self.recorder is not None:
            self.recorder.close()

    # --------------------------------------------------------------------------- inputs
    async def _input_loop(self) -> None:
        bus = self.bus
        if bus is None:
            raise DaemonError("bus not open")
        while True:
            self.handle_sample(await bus.next_sample())

    def handle_sample(self, sample: ReceivedSample) -> None:
        """Validate one Zenoh sample into the tracker, the lens state or the shot script.

        Never raises: whatever is wrong with a sample is counted by reason and logged at
        a limited rate, and nothing invalid reaches the controller.
        """
        if self.bus is None:
            return
        kind, ident = self.bus.classify(sample.key)
        now = self.now()
        if kind == "targets":
            result = self.tracker.update_payload(sample.payload, now, expected_id=ident)
            ok = result.reason is None
            self.counters["tracks_accepted" if ok else "tracks_rejected"] += 1
            if not ok:
                self._reject(f"target:{result.reason.value if result.reason else '?'}")
            self._log_track(ident, now, ok, result.reason.value if result.reason else None)
        elif kind == "lens_state":
            self._handle_lens_state(sample.payload, now)
        elif kind == "shot":
            try:
                shots = parse_shot_message(sample.payload)
                config = self.config.replace_shots(dict(shots))
            except (MessageError, ConfigError) as exc:
                self._reject("shot:invalid")
                why = exc.detail if isinstance(exc, MessageError) else str(exc)
                self.event("shot", f"rejected: {why[:300]}")
                issues = (
                    [(i.path, i.value, i.message) for i in exc.issues]
                    if isinstance(exc, ConfigError)
                    else [("(message)", "(the shot message)", exc.detail)]
                )
                self._publish_shot_verdict(sample.payload, None, issues)
                return
            self.config = config
            self.script = config.shot_script()
            self.script_start_s = self.now()
            self.counters["shots_accepted"] += 1
            self.event("shot", f"new shot script {self.script.name!r}")
            self._publish_shot_verdict(sample.payload, self.script.name, [])
        else:
            self._reject("unknown_key")

    def _publish_shot_verdict(
        self, payload: bytes, name: str | None, issues: list[tuple[str, str, str]]
    ) -> None:
        """Answer a shot message on ``shot/verdict`` (ground tools wait for it)."""
        if self.bus is not None:
            self.bus.publish_shot_verdict(shot_verdict_body(payload, self.now(), name, issues))

    def _log_track(self, target_id: str | None, now: float, ok: bool, reason: str | None) -> None:
        """What validation made of a track, with the filter's estimate it led to."""
        position: list[float | None] = [None, None, None]
        yaw: float | None = None
        # The estimate is logged at most at 10 Hz per target: a flood must stay cheap.
        if ok and target_id is not None and now - self._track_logged.get(target_id, -1.0) >= 0.1:
            self._track_logged[target_id] = now
            p = self.tracker.predict(target_id, [now], now)
            position = [float(v) for v in p.positions_ned_m[0]]
            yaw = float(p.heading_rad[0])
        self.log(ch.INPUTS_TARGETS, {"stamp_s": now, "target_id": target_id or "?",
                                     "position_ned_m": position, "velocity_ned_m_s": None,
                                     "yaw_rad": yaw, "accepted": ok,
                                     "reject_reason": reason})  # fmt: skip

    def _handle_lens_state(self, payload: bytes, now: float) -> None:
        try:
            state = parse_lens_state(payload)
        except MessageError as exc:
            self._reject(f"lens:{exc.reason.value}")
            return
        if state.stamp_s > now + 0.2:
            self._reject("lens:future")
            return
        if state.stamp_s < now - self.options.lens_max_age_s or (
            self.lens_state is not None and state.stamp_s <= self.lens_state.stamp_s
        ):
            self._reject("lens:stale")
            return
        # The lens cannot be outside its own range: a report that is, is not believed.
        lens = self.settings.lens
        tol = 0.1
        if not (
            _within(lens.focal_length_mm, state.focal_length_mm, tol)
            and _within(lens.focus_distance_m, state.focus_distance_m, tol)
            and _within(lens.f_number, state.f_number, tol)
        ):
            self._reject("lens:out_of_range")
            return
        self.lens_state = state
        self.counters["lens_states"] += 1
        self.log(ch.INPUTS_LENS, {"stamp_s": state.stamp_s,
                                  "focal_length_mm": state.focal_length_mm,
                                  "focus_distance_m": state.focus_distance_m,
                                  "f_number": state.f_number})  # fmt: skip

    def _reject(self, reason: str) -> None:
        self.rejects[reason] += 1
        n = self.rejects[reason]
        if n & (n - 1) == 0:  # 1, 2, 4, 8...: a rate-limited log line
            self.event("reject", f"{reason} (x{n})")

    # --------------------------------------------------------------------------- state
    def _airborne(self) -> bool:
        tel = self.link.telemetry if self.link else None
        return bool(tel and tel.airborne)

    def _fresh_local_position(self) -> tuple[LocalPositionNed, float] | None:
        """The latest local position and its age (s), or None when there is none or it is
        older than ``state_max_age_s``."""
        tel = self.link.telemetry if self.link else None
        lp = tel.local_position if tel is not None else None
        if tel is None or lp is None:
            return None
        age = tel.now_s - lp.received_s
        return (lp, age) if 0.0 <= age <= self.options.state_max_age_s else None

    def _state(self) -> tuple[FloatArray, float] | None:
        """The MPC state from the latest telemetry, or None when it is not fresh."""
        fresh = self._fresh_local_position()
        if self.link is None or fresh is None:
            return None
        lp = fresh[0]
        att, gim = self.link.telemetry.attitude, self.link.telemetry.gimbal
        if att is None:
            return None
        if gim is not None and gim.yaw_earth_rad is not None:
            pitch, yaw = gim.pitch_rad, gim.yaw_earth_rad
        else:
            pitch, yaw = 0.0, att.yaw_rad
        x = state_vector(np.array(lp.position_ned_m), np.array(lp.velocity_ned_m_s), pitch, yaw,
                         self._lens_now())  # fmt: skip
        if x is None:
            return None
        return x, self.now()

    def _measured_position(self) -> FloatArray | None:
        """The vehicle's position now (NED, m): the latest fresh local position carried
        forward by its velocity over its age; None when it is stale or not finite."""
        fresh = self._fresh_local_position()
        if fresh is None:
            return None
        lp, age = fresh
        p = np.array(lp.position_ned_m, dtype=float) + age * np.array(lp.velocity_ned_m_s, float)
        return p if bool(np.all(np.isfinite(p))) else None

    def _lens_now(self) -> tuple[float, float, float]:
        fresh = self.lens_state is not None and (
            self.now() - self.lens_state.stamp_s <= self.options.lens_max_age_s
        )
        if fresh and self.lens_state is not None:
            s = self.lens_state
            return s.focal_length_mm, s.focus_distance_m, s.f_number
        # Lens telemetry lost: keep commanding from what was last commanded (flagged).
        if self.last_lens_command is not None:
            c = self.last_lens_command
            return c.focal_length_mm, c.focus_distance_m, c.f_number
        p = PinnedLens()
        return p.focal_length_mm, p.focus_distance_m, p.f_number

    @property
    def lens_lost(self) -> bool:
        return self.lens_state is None or (
            self.now() - self.lens_state.stamp_s > self.options.lens_max_age_s
        )

    # ----------------------------------------------------------------------------- mpc
    async def _mpc_loop(self, epoch: float) -> None:
        """An MPC tick every dt, ``plan_lead_s`` before a setpoint tick: a plan solved in
        less than that reaches the vehicle with that setpoint (on the same phase as the
        stream, as before, every plan waited a whole stream period: measured snapshot ->
        first setpoint of the plan p50 51 / p99 53 ms for a 6 ms solve)."""
        loop = asyncio.get_running_loop()
        dt = self.settings.dt_s
        next_t = epoch - self.plan_lead_s
        while True:
            next_t += dt
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            if loop.time() - next_t > dt:
                # Fell behind (a long solve): do not burst; keep the phase.
                next_t += dt * math.floor((loop.time() - next_t) / dt)
            snap = self._state()
            # On the ground the altitude floor makes every plan infeasible: nothing to solve.
            if snap is None or self.mpc is None or not self._airborne():
                continue
            x, t = snap
            await self._tick(loop, x, t)

    async def _tick(self, loop: asyncio.AbstractEventLoop, x: FloatArray, t: float) -> None:
        mpc = self.mpc
        if mpc is None:
            return
        plan = self.controller.warm_start
        script_t0 = self.script_start_s if self.script_start_s is not None else t
        try:
            ref = self.controller.reference(x, t, script_t0)
        except ValueError as exc:
            self._reject("reference")
            self.event("reference", str(exc)[:200])
            return
        asked = time.perf_counter()
        result = await mpc.solve(x, ref, t, plan)
        # What the tick waited for: the solve, the pipe and any warm-up it came during.
        waited_s = time.perf_counter() - asked
        self.last_mpc_tick_s = self.now()
        self.last_plan_result = result
        if result.stats is not None:
            self.solve_ms.append(result.stats.solve_time_s * 1e3)
        if isinstance(result, SolveFailure):
            self.solve_failures += 1
            self.counters[f"solve_{result.reason.value}"] += 1
        else:
            c = result.costs
            self.log(ch.COSTS, {"stamp_s": t, "dof": c.dof, "image": c.image, "pose": c.pose,
                                "total": c.total})  # fmt: skip
        # The plan takes effect now, when its solve finished (stamped with the snapshot).
        new_plan = self.controller.adopt(result, self.now(), ref)
        self._log_plan(new_plan, result, waited_s)

    def _log_plan(self, plan: Plan, result: Plan | SolveFailure, waited_s: float) -> None:
        rpy = [list(camera_rpy(s[model.ROT].reshape(3, 3))) for s in plan.states]
        body = {
            "stamp_s": plan.stamp_s, "dt_s": plan.dt_s, "kind": plan.kind,
            "position_ned_m": plan.states[:, model.P].tolist(),
            "velocity_ned_m_s": plan.states[:, model.V].tolist(),
            "camera_rpy_rad": rpy,
            "focal_length_mm": plan.states[:, model.FOCAL].tolist(),
            "focus_distance_m": plan.states[:, model.FOCUS].tolist(),
            "f_number": plan.states[:, model.APERTURE].tolist(),
            "solve_time_s": result.stats.solve_time_s if result.stats else None,
            "solve_cpu_s": result.stats.cpu_time_s if result.stats else None,
            "solve_wait_s": waited_s,
            "success": not isinstance(result, SolveFailure),
        }  # fmt: skip
        self.log(ch.PLAN, body)
        if self.bus is not None:
            self.bus.publish_plan(body)

    # -------------------------------------------------------------------------- stream
    def _inputs(self) -> EngagementInputs:
        tel = self.link.telemetry if self.link else None
        plan = self.follower.plan
        now = self.now()
        plan_fresh = plan is not None and now < plan.end_s
        return EngagementInputs(
            link_alive=bool(self.link and self.link.link_alive),
            guided=bool(tel and tel.flight_mode is FlightMode.GUIDED),
            armed=bool(tel and tel.armed),
            airborne=bool(tel and tel.airborne),
            state_fresh=self._state() is not None,
            targets_fresh=self.targets_fresh,
            plan_fresh=plan_fresh,
            plan_is_hold=plan is not None and plan.kind == "hold",
        )

    @property
    def plan_lead_s(self) -> float:
        """How long before a setpoint tick an MPC tick starts (controller.plan_lead_s)."""
        return plan_lead_s(self.options.setpoint_hz)

    async def _stream_loop(self, epoch: float) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.options.setpoint_hz
        next_t = epoch
        while True:
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            if loop.time() - next_t > period:
                next_t += period * math.floor((loop.time() - next_t) / period)
            await self._stream_once()

    async def _stream_once(self) -> None:
        link = self.link
        if link is None:
            return
        self.counters["stream_ticks"] += 1
        if self.counters["stream_ticks"] % 2 == 0:
            self._log_vehicle()
        previous = self.decision
        self.decision = decide(self._inputs())
        if self.decision.state is not previous.state:
            self.event("engagement", f"{previous.state.value} -> {self.decision.state.value}: "
                       f"{self.decision.reason}")  # fmt: skip
            await self._on_transition(previous, self.decision)
        now = self.now()
        state = self.decision.state
        if state is Engagement.ENGAGED:
            commands = self.controller.commands(now, self._measured_position())
            await self._emit_vehicle(commands.vehicle)
            await self._emit_gimbal(commands.gimbal)
            await self._emit_lens(commands.lens)
        elif state is Engagement.HOLDING:
            if self.hold_setpoint is not None:
                await self._send_vehicle(replace(self.hold_setpoint, stamp_s=now))
            await self._hold_gimbal(now)
            if self.last_lens_command is not None:
                await self._send_lens(replace(self.last_lens_command, stamp_s=now,
                                              focal_rate_mm_s=0.0, focus_rate_m_s=0.0,
                                              f_number_rate_1_s=0.0))  # fmt: skip
        elif state is Engagement.READY and self._px4_prestream(now):
            sp = self._hold_here(now)
            if sp is not None:
                await self._send_vehicle(sp)

    def _log_vehicle(self) -> None:
        tel = self.link.telemetry if self.link else None
        if tel is None or tel.local_position is None:
            return
        att, gim = tel.attitude, tel.gimbal
        cam = (
            [gim.roll_rad, gim.pitch_rad, gim.yaw_earth_rad]
            if gim is not None and gim.yaw_earth_rad is not None
            else None
        )
        self.log(ch.VEHICLE_STATE, {
            "stamp_s": self.now(), "armed": tel.armed, "mode": tel.flight_mode.value,
            "airborne": tel.airborne,
            "position_ned_m": list(tel.local_position.position_ned_m),
            "velocity_ned_m_s": list(tel.local_position.velocity_ned_m_s),
            "attitude_rpy_rad": [att.roll_rad, att.pitch_rad, att.yaw_rad] if att else None,
            "camera_rpy_rad": cam,
        })  # fmt: skip

    def _px4_prestream(self, now: float) -> bool:
        # PX4 enters OFFBOARD only on a live stream; after the pilot left it, stop.
        return (
            self.config.vehicle.autopilot == "px4"
            and now - self.left_guided_s > self.options.px4_takeover_lockout_s
        )

    def _hold_here(self, now: float) -> VehicleSetpoint | None:
        tel = self.link.telemetry if self.link else None
        if tel is None or tel.local_position is None or tel.attitude is None:
            return None
        p = np.array(tel.local_position.position_ned_m)
        return VehicleSetpoint(now, p, np.zeros(3), np.zeros(3), tel.attitude.yaw_rad)

    async def _on_transition(self, old: Decision, new: Decision) -> None:
        now = self.now()
        if new.state is Engagement.HOLDING:
            self.hold_setpoint = self._hold_here(now)
        if new.commands_vehicle and self.script_start_s is None:
            self.script_start_s = now
            self.event("shot", f"script {self.script.name!r} starts")
        if old.commands_vehicle and not new.commands_vehicle:
            # Pilot took over, link lost or disarmed: nothing more goes to the vehicle.
            self.left_guided_s = now
            if self.gimbal_controlled and self.link is not None:
                self.gimbal_controlled = False
                with contextlib.suppress(VehicleLinkError):
                    await self.link.release_gimbal_control()
        if new.commands_vehicle and not self.gimbal_controlled and self.link is not None:
            with contextlib.suppress(VehicleLinkError):
                result = await self.link.take_gimbal_control()
                self.gimbal_controlled = result.accepted
                self.event("gimbal", result.describe())

    async def _send_vehicle(self, sp: VehicleSetpoint) -> None:
        await self._emit_vehicle(self.controller.clamp_vehicle(sp)[0])

    async def _emit_vehicle(self, out: VehicleSetpoint | None) -> None:
        """Send a setpoint that went through the clamp (None: nothing to send)."""
        if out is None or self.link is None:
            return
        await self.link.send_setpoint(out)
        self.counters["setpoints_sent"] += 1
        self.log(ch.COMMANDS_SETPOINT, {"stamp_s": out.stamp_s,
                                        "position_ned_m": out.position_ned_m.tolist(),
                                        "velocity_ned_m_s": out.velocity_ned_m_s.tolist(),
                                        "acceleration_ned_m_s2": out.acceleration_ned_m_s2.tolist(),
                                        "yaw_rad": out.yaw_rad})  # fmt: skip

    async def _send_gimbal(self, cmd: GimbalCommand) -> None:
        await self._emit_gimbal(self.controller.clamp_gimbal(cmd)[0])

    async def _emit_gimbal(self, out: GimbalCommand | None) -> None:
        if out is None or self.link is None:
            return
        await self.link.set_gimbal(out)
        self.counters["gimbal_commands_sent"] += 1
        self.log(ch.COMMANDS_GIMBAL, {"stamp_s": out.stamp_s, "pitch_rad": out.pitch_rad,
                                      "yaw_rad": out.yaw_rad,
                                      "pitch_rate_rad_s": out.pitch_rate_rad_s,
                                      "yaw_rate_rad_s": out.yaw_rate_rad_s})  # fmt: skip

    async def _hold_gimbal(self, now: float) -> None:
        tel = self.link.telemetry if self.link else None
        if tel is None or tel.gimbal is None or tel.gimbal.yaw_earth_rad is None:
            return
        await self._send_gimbal(GimbalCommand(now, tel.gimbal.pitch_rad, tel.gimbal.yaw_earth_rad,
                                              0.0, 0.0))  # fmt: skip

    async def _send_lens(self, cmd: LensSetpoint) -> None:
        await self._emit_lens(self.controller.clamp_lens(cmd)[0])

    async def _emit_lens(self, out: LensSetpoint | None) -> None:
        if out is None:
            return
        self.last_lens_command = out
        backend = self.config.lens.backend
        if backend == "zenoh" and self.bus is not None:
            self.bus.publish_lens_command(LensCommand(
                stamp_s=out.stamp_s, focal_length_mm=out.focal_length_mm,
                focus_distance_m=out.focus_distance_m, f_number=out.f_number,
                focal_rate_mm_s=out.focal_rate_mm_s, focus_rate_m_s=out.focus_rate_m_s,
                f_number_rate_1_s=out.f_number_rate_1_s,
            ))  # fmt: skip
        elif backend == "mavlink_camera" and self.link is not None:
            # Camera commands are acknowledged: a few per second, not the stream rate.
            if self.counters["lens_ticks"] % 10 == 0:
                await self.link.set_camera_zoom_focus(out.focal_length_mm, out.focus_distance_m)
            self.counters["lens_ticks"] += 1
        else:
            return
        self.counters["lens_commands_sent"] += 1
        self.log(ch.COMMANDS_LENS, {"stamp_s": out.stamp_s, "focal_length_mm": out.focal_length_mm,
                                    "focus_distance_m": out.focus_distance_m,
                                    "f_number": out.f_number})  # fmt: skip

    # -------------------------------------------------------------------------- status
    def status(self) -> dict[str, Any]:
        now = self.now()
        tel = self.link.telemetry if self.link else None
        readiness = self.readiness()
        identity = self._check_identity()
        solves = list(self.solve_ms)
        result = self.last_plan_result
        costs = (
            {"dof": result.costs.dof, "image": result.costs.image, "pose": result.costs.pose,
             "total": result.costs.total}
            if isinstance(result, Plan) else None
        )  # fmt: skip
        targets = {}
        for tid in self.tracker.target_ids:
            targets[tid] = {"age_s": _f(self.tracker.age_s(tid, now)),
                            "stale": self.tracker.is_stale(tid, now)}  # fmt: skip
        return {
            "stamp_s": now,
            "engaged": self.decision.state is Engagement.ENGAGED,
            "state": self.decision.state.value,
            "reason": self.decision.reason,
            "shot": self.script.name,
            # Seconds into the shot script (None before it starts): the ground tools' timeline.
            "script_time_s": None if self.script_start_s is None else now - self.script_start_s,
            "position_ned_m": (
                list(tel.local_position.position_ned_m) if tel and tel.local_position else None
            ),
            "link": {
                "alive": bool(self.link and self.link.link_alive),
                "heartbeat_age_s": _f(tel.heartbeat_age_s) if tel else None,
                "mode": tel.flight_mode.value if tel else None,
                "armed": bool(tel and tel.armed),
                "airborne": bool(tel and tel.airborne),
                # Why the vehicle cannot be armed yet (EKF, pre-arm), as the autopilot says.
                "ready_to_arm": readiness.ready,
                "waiting_for": readiness.waiting_for or None,
                "identity_problem": identity,
                "gimbal_frame": tel.gimbal_frame_note if tel else None,
            },
            "inputs": {
                "targets": targets,
                "lens_lost": self.lens_lost,
                "bus_dropped": self.bus.dropped if self.bus else 0,
            },
            "rejects": dict(self.rejects),
            "clamps": dict(self.clamps),
            "solve": {
                "last_ms": solves[-1] if solves else None,
                "p99_ms": float(np.percentile(solves, 99)) if solves else None,
                "failures": self.solve_failures,
            },
            "costs": costs,
            "counters": dict(self.counters),
        }

    def _check_identity(self) -> str | None:
        """The configured-vs-heard vehicle mismatch, said once each time it changes."""
        link = self.link
        if link is None:
            return None
        problem = identity_problem(link.telemetry, link.settings)
        if problem != self._identity_said:
            self._identity_said = problem
            if problem is not None:
                self.event("link", problem)
        return problem

    def _progress(self, st: dict[str, Any]) -> str:
        """One compact line: script time, sequence, engagement state, last solve time."""
        script_t = st["script_time_s"]
        seq = (
            "-" if script_t is None else self.script.sequences[self.script.index_at(script_t)].name
        )
        last = st["solve"]["last_ms"]
        return (f"t={'-' if script_t is None else f'{script_t:.1f}'} s seq={seq} "
                f"state={st['state']} solve={'-' if last is None else f'{last:.0f}'} ms "
                f"failures={st['solve']['failures']}")  # fmt: skip

    async def _status_loop(self) -> None:
        period = 1.0 / self.options.status_hz
        watchdog = self.notifier.watchdog_interval_s()
        progress_at = -math.inf
        while True:
            await asyncio.sleep(min(period, watchdog) if watchdog else period)
            st = self.status()
            # A progress line every PROGRESS_PERIOD_S (cinepilot sim shows it while flying).
            if st["stamp_s"] - progress_at >= PROGRESS_PERIOD_S:
                progress_at = st["stamp_s"]
                self.event("progress", self._progress(st))
            if self.bus is not None:
                self.bus.publish_status(st)
            self.log(ch.STATUS, {"stamp_s": st["stamp_s"], "engaged": st["engaged"],
                                 "reason": st["reason"], "state": st["state"]})  # fmt: skip
            self.log(ch.HEALTH, {"stamp_s": st["stamp_s"], "inputs": st["inputs"],
                                 "link": st["link"], "solve": st["solve"]})  # fmt: skip
            self.notifier.status(f"{st['state']}: {st['reason']}")
            # The watchdog is fed from the control loop's health, not from a timer.
            if self.now() - self.last_mpc_tick_s < 5.0 * self.settings.dt_s + 1.0 or (
                self._state() is None
            ):
                self.notifier.watchdog()
            if self.recorder is not None:
                self.recorder.flush_if_due()

    # ---------------------------------------------------------------------- autostart
    async def _wait(self, predicate: Callable[[], bool], timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(0.05)
        return True

    async def _check_vehicle_limits(self) -> None:
        """Once the autopilot is heard: are the plan's limits within its own controller's?

        ArduPilot shapes GUIDED targets with its WPNAV limits and PX4 limits offboard
        control with its MPC ones; a plan faster than those is followed late, which is what
        rocked the vehicle on the firmware. Said as an event with the keys to change.
        """
        link = self.link
        if link is None:
            return
        await self._wait(lambda: link.link_alive, math.inf)
        s = self.settings.safety
        climb, descent = s.vertical_speed_m_s
        planned = {
            "horizontal_acceleration": s.max_acceleration_m_s2,
            "vertical_acceleration": s.acceleration_box_m_s2[2],
            "horizontal_speed": s.max_speed_m_s,
            "climb_rate": climb,
            "descent_rate": descent,
        }
        vehicle: dict[str, float] = {}
        names: dict[str, str] = {}
        for name, scale, limit in GUIDED_LIMIT_PARAMETERS[link.settings.autopilot]:
            try:
                value = await link.read_parameter(name)
            except VehicleLinkError as exc:
                self.event("limits", f"autopilot limits not checked: {exc}")
                return
            if math.isfinite(value) and value > 0.0:
                vehicle[limit], names[limit] = value * scale, name
        problems = limits_beyond_vehicle(planned, vehicle, names)
        for line in problems:
            self.event("limits", line)
        if not problems:
            self.event("limits", "the plan's limits are within the autopilot's own: "
                       + ", ".join(f"{names[k]} {v:g}" for k, v in vehicle.items()))  # fmt: skip

    async def _retry(self, what: str, call: Callable[[], Awaitable[Any]], tries: int = 20) -> bool:
        for _ in range(tries):
            try:
                result = await call()
            except VehicleLinkError as exc:
                self.event("autostart", f"{what}: {exc}")
                await asyncio.sleep(0.5)
                continue
            if getattr(result, "accepted", False):
                self.event("autostart", f"{what}: accepted")
                return True
            text = self.link.telemetry.prearm_text if self.link else None
            self.event("autostart", f"{what}: {result.describe()}"
                       + (f"; autopilot says {text!r}" if text else ""))  # fmt: skip
            await asyncio.sleep(0.5)
        return False

    def readiness(self) -> ArmingReadiness:
        link = self.link
        if link is None:
            return ArmingReadiness(False, "the vehicle link")
        return arming_readiness(link.telemetry, link.settings.autopilot)

    async def _wait_until_ready(self, timeout_s: float) -> bool:
        """Wait until the vehicle can be armed, saying what it waits for and how long.

        Woken by the telemetry (a new EKF status, a pre-arm text) rather than a timer; a
        line when the reason changes, and a reminder every 10 s while it stays the same.
        """
        link = self.link
        if link is None:
            return False
        flavour = link.settings.autopilot
        t0 = time.monotonic()
        said: str | None = None
        while True:
            r = self.readiness()
            waited = time.monotonic() - t0
            if r.ready:
                self.event("autostart", f"vehicle ready to arm after {waited:.1f} s")
                return True
            if waited > timeout_s:
                self.event("autostart", f"gave up after {waited:.0f} s (vehicle.arming_wait_s): "
                           f"still waiting for {r.waiting_for}")  # fmt: skip
                return False
            if r.waiting_for != said:
                said = r.waiting_for
                self.event("autostart", f"waiting {waited:.0f} s of {timeout_s:.0f} s for "
                           f"{r.waiting_for}")  # fmt: skip

            def changed(t: VehicleTelemetry, reason: str = r.waiting_for) -> bool:
                return arming_readiness(t, flavour).waiting_for != reason

            try:
                await link.wait_for(changed, min(10.0, max(timeout_s - waited, 0.0) + 0.01))
            except asyncio.TimeoutError:
                said = None  # the same reason for 10 s: say it again

    async def _autostart(self) -> None:
        """The simulator's way in: wait until ready, guided, arm, take off. Only where allowed.

        Arming and the takeoff follow each other at once: both autopilots disarm an armed
        vehicle that does not take off within a few seconds. A refused step is retried while
        the vehicle stays ready, up to three rounds; the run then says it gave up, and why.
        """
        link = self.link
        v = self.config.vehicle
        if link is None or not (v.allow_arming and v.allow_takeoff and v.allow_mode_change):
            self.event("autostart", "not allowed by the config: waiting for the pilot")
            return
        px4 = v.autopilot == "px4"
        deadline = time.monotonic() + v.arming_wait_s
        for _round in range(3):
            if not await self._wait_until_ready(max(1.0, deadline - time.monotonic())):
                break
            if not px4 and not await self._retry("guided mode", link.set_guided_mode, 5):
                continue
            if not await self._retry("arm", link.arm, 5):
                continue
            if await self._retry("takeoff", lambda: link.takeoff(v.takeoff_altitude_m), 5):
                break
        else:
            self._autostart_failed = True
            self.event("autostart", "gave up: the vehicle refused to arm and take off")
            return

        def climbed() -> bool:
            # At the asked altitude, or settled at the autopilot's own takeoff altitude.
            lp = link.telemetry.local_position
            if lp is None:
                return False
            alt, vz = -lp.position_ned_m[2], lp.velocity_ned_m_s[2]
            return alt > 0.9 * v.takeoff_altitude_m or (alt > 1.5 and abs(vz) < 0.1)

        reached = await self._wait(climbed, 60.0)
        self.event("autostart", f"takeoff altitude {'reached' if reached else 'not reached'}")
        if not reached and not self._airborne():
            self._autostart_failed = True
            self.event("autostart", "gave up: the vehicle did not climb after the takeoff")
            return
        if px4:
            # Setpoints are streaming (READY on PX4), so OFFBOARD will be accepted.
            await asyncio.sleep(1.5)
            await self._retry("offboard", link.set_guided_mode)


def _foxglove_channels() -> dict[str, Any]:
    from cinepilot.recorder.foxglove import encoded_channels

    return dict(encoded_channels())


def hold_plan_from(x: FloatArray, now_s: float, settings: Any) -> Plan:
    return hold_plan(
        x, now_s, settings.dt_s, settings.horizon, settings.safety.plan_acceleration_box_m_s2
    )


def status_json(status: dict[str, Any]) -> str:
    return json.dumps(status)
