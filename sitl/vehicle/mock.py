"""A mock vehicle speaking MAVLink 2 over loopback UDP: autopilot, gimbal and camera.

One socket bound to 127.0.0.1 carries three components (autopilot 1, gimbal
device 154, camera 100) of system 1. It sends to the ground side's ``udpin``
port and to every address it has heard from, like a real autopilot's UDP link.
A single worker thread owns the socket, the parser and the services (the pymavlink
encoders' sequence counters are not locked); the public methods only touch state
under a lock. The vehicle wires one service per MAVLink protocol to the firmware
profile of its flavour and routes each received message to its service.
"""

from __future__ import annotations

import random
import select
import socket
import threading
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import physics
from sitl.vehicle.camera import CameraService
from sitl.vehicle.commands import CommandService
from sitl.vehicle.config import (
    AUTOPILOT_COMPID,
    LOOPBACK,
    SYSTEM_ID,
    Clock,
    MonotonicClock,
    SitlError,
    VehicleConfig,
)
from sitl.vehicle.context import VehicleContext
from sitl.vehicle.gimbal import GimbalService
from sitl.vehicle.heartbeat import HeartbeatService
from sitl.vehicle.link import Link, setup_signing
from sitl.vehicle.params import ParameterService
from sitl.vehicle.position import PositionControl
from sitl.vehicle.profiles import profile_for
from sitl.vehicle.records import VehicleState
from sitl.vehicle.telemetry import AutopilotTelemetry, MessageStreams

_MAX_CATCH_UP_STEPS = 200


class MockVehicle:
    """The mock autopilot + gimbal + camera. Use as a context manager or start()/stop()."""

    def __init__(self, config: VehicleConfig, clock: Clock | None = None) -> None:
        self.config = config
        self.profile = profile_for(config.flavour)
        self._clock: Clock = clock if clock is not None else MonotonicClock()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((LOOPBACK, config.bind_port))
        self._sock.setblocking(False)
        self._link = Link(self._sock, (LOOPBACK, config.gcs_port))
        self._link.now_s = self._clock.now_s
        ctx = VehicleContext(config, self.profile, self._link, self._clock.now_s())
        self._ctx = ctx
        self._parser = mav.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=AUTOPILOT_COMPID)
        self._parser.robust_parsing = True
        if config.signing_key is not None:
            setup_signing(
                ctx.enc.values(), self._parser, config.signing_key, config.signing_allow_unsigned
            )
        self._dt_s = 1.0 / config.physics_rate_hz

        self._flight = PositionControl(ctx)
        self._gimbal = GimbalService(ctx, lambda: self._flight.copter)
        self._camera = CameraService(ctx)
        self._params = ParameterService(ctx)
        self._heartbeat = HeartbeatService(ctx, self._flight)
        telemetry = AutopilotTelemetry(ctx, self._flight)
        self._streams = MessageStreams(
            ctx,
            {**telemetry.builders(), **self._gimbal.builders(), **self._camera.builders()},
            telemetry.withheld,
        )
        self._commands = CommandService(
            ctx, self._flight, self._heartbeat, self._gimbal, self._camera, self._streams
        )

    # ----------------------------------------------------------------- lifecycle
    @property
    def port(self) -> int:
        """The vehicle's own UDP port on 127.0.0.1."""
        return int(self._sock.getsockname()[1])

    def start(self) -> None:
        if self._thread is not None:
            raise SitlError("mock vehicle already started")
        self._thread = threading.Thread(target=self._run, name="sitl-vehicle", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._sock.close()

    def __enter__(self) -> MockVehicle:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --------------------------------------------------------------- test state
    @property
    def state(self) -> VehicleState:
        with self._lock:
            ctx, flight = self._ctx, self._flight
            c = flight.copter
            roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
            return VehicleState(
                time_s=ctx.since_boot_s(),
                flavour=self.config.flavour,
                mode=flight.mode,
                armed=flight.armed,
                landed=flight.landed,
                position_ned_m=c.position_ned_m,
                velocity_ned_m_s=c.velocity_ned_m_s,
                roll_rad=roll,
                pitch_rad=pitch,
                yaw_rad=c.yaw_rad,
                gimbal_pitch_rad=self._gimbal.state.pitch_rad,
                gimbal_yaw_rad=self._gimbal.state.yaw_rad,
                gimbal_primary_control=self._gimbal.primary,
                focal_length_mm=self._camera.focal_length_mm,
                focus_distance_m=self._camera.focus_distance_m,
                last_setpoint=flight.last_setpoint,
                counters=ctx.counters,
                commands=tuple(ctx.log),
                position_estimate_valid=ctx.position_valid,
            )

    @property
    def signature_rejects(self) -> int:
        """Incoming messages dropped for a missing or wrong signature."""
        sig = self._parser.signing
        return int(sig.badsig_count + sig.reject_count)

    # -------------------------------------------------------------- fault hooks
    def drop_heartbeats(self, drop: bool = True) -> None:
        """Stop (or resume) HEARTBEAT from every component; other messages continue."""
        with self._lock:
            self._heartbeat.dropped = drop

    def set_packet_loss(self, rate: float, seed: int = 0) -> None:
        """Drop this fraction of packets in both directions, repeatably for a seed."""
        if not 0.0 <= rate <= 1.0:
            raise ValueError(f"packet loss rate must be in [0, 1], got {rate}")
        with self._lock:
            self._link.loss_rate = rate
            self._link.rng = random.Random(seed)

    def set_latency(self, latency_s: float) -> None:
        """Delay every outgoing packet by latency_s vehicle seconds."""
        if not latency_s >= 0.0:
            raise ValueError(f"latency must be >= 0, got {latency_s}")
        with self._lock:
            self._link.latency_s = latency_s

    def pilot_set_mode(self, mode: str) -> None:
        """A mode change by the pilot (RC switch): no checks, takes effect at once."""
        with self._lock:
            self.profile.check_mode_name(mode)
            self._flight.enter_mode(mode)

    def pilot_disarm(self) -> None:
        """The pilot disarms (kill switch), even in the air."""
        with self._lock:
            self._flight.armed = False

    def set_position_estimate_valid(self, valid: bool) -> None:
        """Make the EKF report (in)valid position; arming and position modes then refuse."""
        with self._lock:
            self._ctx.position_flag = valid

    # ------------------------------------------------------------------- worker
    def _run(self) -> None:
        # Poll the socket with a short timeout; physics catches up with the clock
        # in fixed steps, so a scaled clock just runs more steps per wake-up.
        ctx = self._ctx
        while not self._stop.is_set():
            try:
                readable, _, _ = select.select([self._sock], [], [], 0.002)
            except (OSError, ValueError):
                return
            with self._lock:
                if readable:
                    self._drain()
                now = self._clock.now_s()
                steps = 0
                while ctx.sim_s + self._dt_s <= now and steps < _MAX_CATCH_UP_STEPS:
                    ctx.sim_s += self._dt_s
                    self._step_physics()
                    steps += 1
                if steps == _MAX_CATCH_UP_STEPS:
                    ctx.sim_s = now  # far behind (debugger, overloaded CI): do not spiral
                self._heartbeat.send_due()
                self._streams.send_due()
                self._link.flush_due(ctx.sim_s)

    def _step_physics(self) -> None:
        self._flight.step(self._dt_s)
        self._gimbal.step(self._dt_s)
        self._camera.step(self._dt_s)

    def _drain(self) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except OSError:
                return
            if self._link.lost():
                continue
            if addr not in self._link.peers:
                self._link.peers.append(addr)
            try:
                msgs = self._parser.parse_buffer(data)
            except mav.MAVError:
                continue
            for msg in msgs or []:
                try:
                    self._handle(msg)
                except (ValueError, OverflowError, TypeError):
                    # A field no handler expected (NaN where an id belongs, ...): a real
                    # autopilot drops such a message and keeps flying, so does the mock.
                    self._ctx.bump(malformed=1)

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        target_system = getattr(msg, "target_system", SYSTEM_ID)
        if target_system not in (0, SYSTEM_ID):
            return
        ctx = self._ctx
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            ctx.record(msg, f"{kind}:{msg.command}")
            self._commands.on_command(msg, kind == "COMMAND_INT")
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            ctx.record(msg)
            self._flight.on_setpoint(msg)
        elif kind in ("GIMBAL_MANAGER_SET_ATTITUDE", "GIMBAL_MANAGER_SET_PITCHYAW"):
            ctx.record(msg)
            self._gimbal.on_message(msg)
        elif kind == "PARAM_REQUEST_READ":
            self._params.on_request(msg)
        elif kind == "SET_MODE":
            ctx.record(msg)
            self._heartbeat.on_set_mode(msg)
