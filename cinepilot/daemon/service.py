"""The cinepilot service: one asyncio loop that wires the parts, owns their tasks, closes all.

The parts, one job each (this module only wires and supervises them):
- :mod:`~cinepilot.daemon.inputs`: Zenoh samples routed by key to a parser and a sink
  (targets into the tracker, lens state, shots), with one set of reject counters;
- :mod:`~cinepilot.daemon.vehicle_state`: telemetry into the MPC's snapshot, and the
  camera's recent history;
- :mod:`~cinepilot.daemon.planner`: every dt a snapshot, a solve in the solver process,
  a new plan to follow;
- :mod:`~cinepilot.daemon.commander`: at the setpoint rate, the engagement and the commands
  it allows (vehicle, gimbal, lens), each through the independent clamp;
- :mod:`~cinepilot.daemon.autopilot`: readiness, identity, the guided-limits check and the
  simulator's autostart, as the autopilot's profile has them;
- :mod:`~cinepilot.daemon.status`: the status composed from the parts' sections, on Zenoh,
  in the flight log and to systemd.

Every task is owned; one that dies stops the service (systemd restarts it, passive).
SIGTERM/SIGINT stop commanding, release the gimbal, flush the log and return 0.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from collections import Counter
from collections.abc import Coroutine
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from cinepilot.adapters.autopilot import autopilot_profile
from cinepilot.adapters.vehicle import (
    LinkSettings,
    VehicleLink,
    VehicleLinkError,
    open_vehicle_link,
)
from cinepilot.adapters.zenoh_bus import BusError, ZenohBus, session_config
from cinepilot.adapters.zenoh_session import ReceivedSample
from cinepilot.config.model import CinepilotConfig
from cinepilot.control.solver_process import SolverProcess
from cinepilot.daemon.autopilot import Autopilot
from cinepilot.daemon.commander import Commander
from cinepilot.daemon.controller import PlanMargins, TickController
from cinepilot.daemon.engagement import Decision
from cinepilot.daemon.host import DaemonError, DaemonOptions, wait_until
from cinepilot.daemon.inputs import InputRegistry, ShotInput, TargetInput, lens_route
from cinepilot.daemon.planner import Planner
from cinepilot.daemon.script_run import ScriptRun
from cinepilot.daemon.sdnotify import SdNotifier
from cinepilot.daemon.shared import Shared
from cinepilot.daemon.status import PROGRESS_PERIOD_S, StatusReporter
from cinepilot.daemon.vehicle_state import VehicleState
from cinepilot.estimation.tracker import TargetTracker
from cinepilot.messages.lens import LensState
from cinepilot.messages.status import Status
from cinepilot.recorder import channels as ch
from cinepilot.recorder.mcap_log import FlightRecorder
from cinepilot.shots.script import ShotScript

__all__ = ["PROGRESS_PERIOD_S", "Daemon", "DaemonError", "DaemonOptions"]


class Daemon:
    """The service: the :class:`~cinepilot.daemon.host.Host` of its parts."""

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
            drag_1_s=config.vehicle.drag_1_s, command_period_s=1.0 / options.setpoint_hz,
        )  # fmt: skip
        self.follower = self.controller.follower
        self.stop_event = asyncio.Event()
        self.counters: Counter[str] = Counter()
        self.link: VehicleLink | None = None
        self.bus: ZenohBus | None = None
        self.session: Any = None
        self.recorder: FlightRecorder | None = None
        self.notifier = SdNotifier()
        self.foxglove: Any = None  # cinepilot.daemon.foxglove_live.FoxgloveOutput
        self._tasks: list[asyncio.Task[None]] = []
        # Waits, off the loop, for the solver process to build its problem; the solves
        # themselves run in that process (cinepilot.control.solver_process).
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cinepilot-mpc")

        # The parts.
        self.run_script = ScriptRun(self.controller)
        self.state = VehicleState(self, options)
        self.inputs = InputRegistry(self)
        self.targets = TargetInput(self, self.tracker, self.counters, self.state.origin)
        self.inputs.register("targets", self.targets.route())
        self.inputs.register("lens_state", lens_route(self.settings.lens, options.lens_max_age_s,
                                                      lambda: self.state.lens_state,
                                                      self._lens_accepted))  # fmt: skip
        shots = ShotInput(self, self.counters, lambda: self.config, self._adopt_shots)
        self.inputs.register("shot", shots.route())
        shared = Shared(self, self.controller, self.state, self.run_script, self.counters)
        # The configured firmware's rules (the heard one must match: identity_problem).
        profile = autopilot_profile(config.vehicle.autopilot)
        self.autopilot = Autopilot(shared, config.vehicle, profile)
        self.planner = Planner(shared, self.inputs.reject, options.setpoint_hz)
        self.commander = Commander(shared, profile, config.lens, options.setpoint_hz,
                                   options.px4_takeover_lockout_s)  # fmt: skip
        self.reporter = StatusReporter(
            shared, autopilot=self.autopilot, targets=self.targets, inputs=self.inputs,
            planner=self.planner, commander=self.commander, notifier=self.notifier,
        )  # fmt: skip

    # ----------------------------------------------------- the parts' state, for readers
    @property
    def script(self) -> ShotScript:
        """The shot script flown (replaced by a shot message)."""
        return self.run_script.script

    @property
    def decision(self) -> Decision:
        return self.commander.decision

    @property
    def rejects(self) -> Counter[str]:
        return self.inputs.rejects

    @property
    def mpc(self) -> SolverProcess | None:
        return self.planner.mpc

    def status(self) -> Status:
        return self.reporter.compose()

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
            planned, limits = self.controller.planning.safety, self.settings.safety
            self.event("limits", (
                "the plan keeps margins inside the limits for the vehicle's lag: geofence "
                f"{planned.geofence_radius_m:.1f} m (limit {limits.geofence_radius_m:.1f} m), "
                f"altitude {planned.altitude_m.low:.2f}-{planned.altitude_m.high:.2f} m, "
                f"target distance >= {planned.min_target_distance_m:.1f} m; the clamp holds the "
                "limits themselves, with a braking envelope"))  # fmt: skip
            self._spawn(self._input_loop())
            # One clock for both loops: their phase is what sets the plan's latency.
            epoch = loop.time()
            self._spawn(self.planner.run(epoch))
            self._spawn(self.commander.run(epoch))
            self._spawn(self.reporter.run(self.options.status_hz, self.recorder))
            if self.config.foxglove.listen is not None or self.config.foxglove.log_scene:
                from cinepilot.daemon.foxglove_live import FoxgloveOutput

                self.foxglove = FoxgloveOutput(self)
                self.foxglove.start()
                self._spawn(self.foxglove.run())
            self._spawn(self.autopilot.check_limits())
            if self.options.autostart:
                self._spawn(self.autopilot.autostart())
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
        def progress(line: str) -> None:
            # A first build compiles for seconds to minutes (a Pi, a long horizon): systemd
            # is told to wait for it rather than kill the start at TimeoutStartSec.
            self.notifier.notify("EXTEND_TIMEOUT_USEC=900000000", f"STATUS=solver: {line}")
            loop.call_soon_threadsafe(self.event, "solver", line)

        # The MPC runs in its own process, so nothing in this one slows a solve.
        await self.planner.start(self.camera, self._executor, self.options.baseline,
                                 self.config.mpc.solver_nice, progress)  # fmt: skip
        v = self.config.vehicle
        try:
            self.link = open_vehicle_link(v.backend, self._link_settings())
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

    def _link_settings(self) -> LinkSettings:
        v = self.config.vehicle
        if v.backend == "mavsdk":
            connection = v.mavsdk_address()
        elif v.is_serial:
            connection = f"{v.connection},{v.baud_rate}"
        else:
            connection = v.connection
        return LinkSettings(
            connection=connection, flavour=v.autopilot,
            target_system=v.target_system_id, target_component=v.target_component_id,
            source_system=v.system_id, source_component=v.component_id,
            signing_key_file=v.signing_key_file,
            allow_flight_commands=bool(v.allow_arming or v.allow_takeoff or v.allow_mode_change),
            # The link adds angle feedback to the planned rates: it must respect the limit too.
            gimbal_max_rate_rad_s=self.settings.safety.max_gimbal_rate_rad_s,
            gimbal_report_frame=v.gimbal_report_frame,
        )  # fmt: skip

    async def _stop_after(self, duration_s: float) -> None:
        """Stop ``duration_s`` into the shot script (land first where allowed).

        The script starts when cinepilot first flies the vehicle; a vehicle that takes a
        minute to become ready (ArduPilot's EKF) must not eat the script's time. If it
        never starts, the run ends once the autostart gave up or after the arming wait.
        """
        limit_s = self.config.vehicle.arming_wait_s + 120.0
        await wait_until(
            lambda: self.run_script.start_s is not None or self.autopilot.autostart_failed, limit_s
        )
        start = self.run_script.start_s
        if start is not None:
            await asyncio.sleep(max(0.0, start + duration_s - self.now()))
            self.event("stop", f"duration {duration_s:.0f} s of shot script reached")
        else:
            self.event("stop", "the shot script never started: stopping")
        if self.options.land_at_end and self.config.vehicle.allow_mode_change and self.link:
            with contextlib.suppress(VehicleLinkError):
                result = await self.link.land()
                self.event("land", result.describe())
                await wait_until(lambda: not self.state.airborne(), 60.0)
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
            await self.commander.release()
            await self.link.close()
        if self.bus is not None:
            self.bus.close()
        if self.session is not None:
            self.session.close()
        await self.planner.close()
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
        """Route one Zenoh sample to its input (never raises: see :mod:`.inputs`)."""
        if self.bus is None:
            return
        kind, ident = self.bus.classify(sample.key)
        self.inputs.handle(kind, ident, sample.payload, self.now())

    def _lens_accepted(self, state: LensState, now_s: float) -> None:
        self.state.set_lens(state, now_s)
        self.counters["lens_states"] += 1

    def _adopt_shots(self, config: CinepilotConfig) -> str:
        """Fly the shot script of ``config`` (a shot message's) from now; its name."""
        self.config = config
        self.run_script.replace(config.shot_script(), self.now())
        return self.script.name


def _foxglove_channels() -> dict[str, Any]:
    from cinepilot.recorder.foxglove import encoded_channels

    return dict(encoded_channels())
