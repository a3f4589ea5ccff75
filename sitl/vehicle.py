"""A mock vehicle speaking MAVLink 2 over loopback UDP: autopilot, gimbal and camera.

One socket bound to 127.0.0.1 carries three components (autopilot 1, gimbal
device 154, camera 100) of system 1. It sends to the ground side's ``udpin``
port and to every address it has heard from, like a real autopilot's UDP link.
A single worker thread owns the socket, the parser and the physics, so the
pymavlink encoders (whose sequence counters are not locked) are used from one
thread only; the public methods only touch state under a lock.
"""

from __future__ import annotations

import enum
import math
import random
import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.core.geometry import servo_mount_output
from sitl import physics
from sitl.physics import (
    AxisTarget,
    CopterLimits,
    CopterState,
    CopterTarget,
    GimbalLimits,
    GimbalState,
    LensLimits,
    LensState,
)

LOOPBACK = "127.0.0.1"
SYSTEM_ID = 1
AUTOPILOT_COMPID = mav.MAV_COMP_ID_AUTOPILOT1
GIMBAL_COMPID = mav.MAV_COMP_ID_GIMBAL  # 154
CAMERA_COMPID = mav.MAV_COMP_ID_CAMERA  # 100
COMPONENTS = (AUTOPILOT_COMPID, GIMBAL_COMPID, CAMERA_COMPID)

# Origin of the local frame, as in PX4 SITL.
ORIGIN_LAT_DEG = 47.397742
ORIGIN_LON_DEG = 8.545594
ORIGIN_ALT_M = 488.0
EARTH_RADIUS_M = 6_378_137.0

FORCE_ARM_MAGIC = 21196.0


class SitlError(RuntimeError):
    """Base of the mock vehicle's errors."""


class UnknownModeError(SitlError, ValueError):
    """A mode name that the selected flavour does not have."""


class Flavour(enum.Enum):
    ARDUPILOT = "ardupilot"
    PX4 = "px4"


class ModeKind(enum.Enum):
    """What the position controller does in a mode."""

    GUIDED = "guided"  # follow external setpoints (GUIDED / OFFBOARD)
    HOLD = "hold"  # hold the position captured on entry
    TAKEOFF = "takeoff"
    LAND = "land"


ARDUPILOT_MODES: dict[str, int] = {
    "STABILIZE": 0,
    "ALT_HOLD": 2,
    "AUTO": 3,
    "GUIDED": 4,
    "LOITER": 5,
    "RTL": 6,
    "LAND": 9,
    "POSHOLD": 16,
    "BRAKE": 17,
}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode as carried in HEARTBEAT: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


PX4_MODES: dict[str, tuple[int, int]] = {
    "MANUAL": (1, 0),
    "ALTCTL": (2, 0),
    "POSCTL": (3, 0),
    "AUTO.TAKEOFF": (4, 2),
    "AUTO.LOITER": (4, 3),
    "AUTO.RTL": (4, 5),
    "AUTO.LAND": (4, 6),
    "OFFBOARD": (6, 0),
}

_MODE_KINDS: dict[str, ModeKind] = {
    "GUIDED": ModeKind.GUIDED,
    "OFFBOARD": ModeKind.GUIDED,
    "LAND": ModeKind.LAND,
    "AUTO.LAND": ModeKind.LAND,
    "AUTO.TAKEOFF": ModeKind.TAKEOFF,
}

# Modes ArduPilot only enters with a position estimate.
_AP_POSITION_MODES = {"GUIDED", "LOITER", "BRAKE", "AUTO", "RTL", "POSHOLD"}


class Clock(Protocol):
    def now_s(self) -> float: ...


class MonotonicClock:
    """Wall-clock time, optionally sped up so tests can run faster than real time."""

    def __init__(self, scale: float = 1.0) -> None:
        if not scale > 0.0:
            raise ValueError(f"clock scale must be > 0, got {scale}")
        self._scale = scale
        self._start = time.monotonic()

    @property
    def scale(self) -> float:
        return self._scale

    def now_s(self) -> float:
        return (time.monotonic() - self._start) * self._scale


@dataclass(frozen=True)
class VehicleConfig:
    """Settings of the mock; times are in (possibly scaled) vehicle seconds."""

    flavour: Flavour = Flavour.ARDUPILOT
    gcs_port: int = 14550  # the ground side's udpin port on 127.0.0.1
    bind_port: int = 0  # 0: any free port
    physics_rate_hz: float = 100.0
    heartbeat_rate_hz: float = 1.0
    guid_timeout_s: float = 3.0  # ArduPilot GUID_TIMEOUT
    offboard_loss_timeout_s: float = 0.5  # PX4 COM_OF_LOSS_T
    offboard_proof_of_life_s: float = 1.0  # PX4 wants the stream for > 1 s first
    px4_default_takeoff_alt_m: float = 2.5  # PX4 MIS_TAKEOFF_ALT
    #: ArduPilot: the EKF uses GPS this long after boot; before, no LOCAL_POSITION_NED,
    #: EKF_STATUS_REPORT in constant-position mode and GUIDED arming refused ("Need
    #: Position Estimate"). The firmware takes ~41 s; the mock's default is short so that
    #: fast tests stay fast, but never zero, so the wait is always exercised.
    position_estimate_after_s: float = 3.0
    #: PX4: arming is TEMPORARILY_REJECTED and SYS_STATUS's pre-arm health bit clear until
    #: its health checks pass (~3.5 s after boot on the firmware).
    prearm_after_s: float = 2.0
    #: Both autopilots disarm an armed vehicle still on the ground after this long
    #: (ArduPilot DISARM_DELAY, PX4 COM_DISARM_PRFLT: 10 s).
    disarm_delay_s: float = 10.0
    land_speed_m_s: float = 0.7
    #: The copter's response; None: the flavour's (PX4: :data:`physics.PX4_SIH_COPTER`,
    #: the firmware's SITL vehicle; ArduPilot: the drag-free default, which its SITL
    #: tracks as closely).
    copter: CopterLimits | None = None
    gimbal: GimbalLimits = field(default_factory=GimbalLimits)
    lens: LensLimits = field(default_factory=LensLimits)
    #: MAVLink 2 signing: with a 32-byte key the mock signs what it sends and drops
    #: incoming messages that are not signed with it (unless unsigned ones are allowed).
    signing_key: bytes | None = None
    signing_allow_unsigned: bool = False

    @property
    def copter_limits(self) -> CopterLimits:
        return self.copter if self.copter is not None else copter_limits_for(self.flavour)


def copter_limits_for(flavour: Flavour) -> CopterLimits:
    """The mock copter's response for a flavour: as that autopilot's SITL vehicle flies."""
    return physics.PX4_SIH_COPTER if flavour is Flavour.PX4 else CopterLimits()


#: For unit tests of other behaviour: a mock that is ready to arm from its first moment.
INSTANT_READINESS: dict[str, float] = {"position_estimate_after_s": 0.0, "prearm_after_s": 0.0}


@dataclass(frozen=True)
class ReceivedCommand:
    """One received command or setpoint message, with every numeric field."""

    time_s: float
    source_system: int
    source_component: int
    target_component: int
    name: str  # message type, or "COMMAND_LONG:<id>" / "COMMAND_INT:<id>"
    values: tuple[tuple[str, float], ...]

    @property
    def all_finite(self) -> bool:
        return all(math.isfinite(v) for _, v in self.values)


@dataclass(frozen=True)
class Counters:
    setpoints: int = 0
    setpoints_rejected: int = 0
    gimbal_commands: int = 0
    gimbal_commands_ignored: int = 0
    camera_commands: int = 0
    commands: int = 0
    malformed: int = 0
    heartbeats_sent: int = 0


@dataclass(frozen=True)
class VehicleState:
    """A consistent snapshot of the mock for test assertions."""

    time_s: float
    flavour: Flavour
    mode: str
    armed: bool
    landed: bool
    position_ned_m: physics.Vec3
    velocity_ned_m_s: physics.Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    gimbal_pitch_rad: float
    gimbal_yaw_rad: float  # relative to the vehicle body
    gimbal_primary_control: tuple[int, int]
    focal_length_mm: float
    focus_distance_m: float
    last_setpoint: CopterTarget | None
    counters: Counters
    commands: tuple[ReceivedCommand, ...]
    position_estimate_valid: bool


_POS_BITS = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE, 2, 4)
_VEL_BITS = (8, 16, 32)
_ACC_BITS = (64, 128, 256)
_FORCE_BIT = 512
_YAW_BIT = 1024
_YAW_RATE_BIT = 2048


def target_from_setpoint(msg: Any) -> CopterTarget:
    """Decode SET_POSITION_TARGET_LOCAL_NED honouring its type_mask."""
    mask = int(msg.type_mask)

    def pick(bits: tuple[int, int, int], values: tuple[float, float, float]) -> physics.OptVec3:
        a, b, c = (None if mask & bit else float(v) for bit, v in zip(bits, values, strict=True))
        return (a, b, c)

    accel: physics.OptVec3 = (None, None, None)
    if not mask & _FORCE_BIT:
        accel = pick(_ACC_BITS, (msg.afx, msg.afy, msg.afz))
    return CopterTarget(
        position_ned_m=pick(_POS_BITS, (msg.x, msg.y, msg.z)),
        velocity_ned_m_s=pick(_VEL_BITS, (msg.vx, msg.vy, msg.vz)),
        accel_ned_m_s2=accel,
        yaw_rad=None if mask & _YAW_BIT else float(msg.yaw),
        yaw_rate_rad_s=None if mask & _YAW_RATE_BIT else float(msg.yaw_rate),
    )


def _target_finite(target: CopterTarget) -> bool:
    values = [
        *target.position_ned_m,
        *target.velocity_ned_m_s,
        *target.accel_ned_m_s2,
        target.yaw_rad,
        target.yaw_rate_rad_s,
    ]
    return all(v is None or math.isfinite(v) for v in values)


def _numeric_fields(msg: Any) -> tuple[tuple[str, float], ...]:
    out: list[tuple[str, float]] = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, (int, float)):
            out.append((name, float(value)))
        elif isinstance(value, (list, tuple)):
            out.extend((f"{name}[{i}]", float(v)) for i, v in enumerate(value))
    return tuple(out)


class _Link:
    """Outgoing datagrams with the loss and latency faults applied."""

    def __init__(self, sock: socket.socket, first_peer: tuple[str, int]) -> None:
        self.sock = sock
        self.peers: list[tuple[str, int]] = [first_peer]
        self.loss_rate = 0.0
        self.latency_s = 0.0
        self.rng = random.Random(0)
        self.queue: list[tuple[float, bytes]] = []
        self.now_s: Callable[[], float] = lambda: 0.0

    def write(self, buf: bytes) -> None:
        # pymavlink's encoder calls this with one packed message.
        if self.loss_rate > 0.0 and self.rng.random() < self.loss_rate:
            return
        if self.latency_s > 0.0:
            self.queue.append((self.now_s() + self.latency_s, bytes(buf)))
            return
        self._send(bytes(buf))

    def flush_due(self, now_s: float) -> None:
        if not self.queue:
            return
        due = [b for t, b in self.queue if t <= now_s]
        self.queue = [(t, b) for t, b in self.queue if t > now_s]
        for buf in due:
            self._send(buf)

    def _send(self, buf: bytes) -> None:
        for peer in self.peers:
            try:
                self.sock.sendto(buf, peer)
            except OSError:
                # Nobody listening yet (ICMP port unreachable): a real link drops it too.
                continue


class MockVehicle:
    """The mock autopilot + gimbal + camera. Use as a context manager or start()/stop()."""

    def __init__(self, config: VehicleConfig, clock: Clock | None = None) -> None:
        self.config = config
        self._clock: Clock = clock if clock is not None else MonotonicClock()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((LOOPBACK, config.bind_port))
        self._sock.setblocking(False)
        self._link = _Link(self._sock, (LOOPBACK, config.gcs_port))
        self._link.now_s = self._clock.now_s
        self._enc = {
            c: mav.MAVLink(self._link, srcSystem=SYSTEM_ID, srcComponent=c) for c in COMPONENTS
        }
        self._parser = mav.MAVLink(None, srcSystem=SYSTEM_ID, srcComponent=AUTOPILOT_COMPID)
        self._parser.robust_parsing = True
        if config.signing_key is not None:
            self._setup_signing(config.signing_key, config.signing_allow_unsigned)
        self._boot_s = self._clock.now_s()
        self._sim_s = self._boot_s
        self._dt_s = 1.0 / config.physics_rate_hz

        self._copter = CopterState()
        self._armed = False
        self._landed = True
        self._mode = "STABILIZE" if config.flavour is Flavour.ARDUPILOT else "POSCTL"
        self._hold_ned_m: physics.Vec3 = physics.ZERO3
        self._hold = physics.hold_target(physics.ZERO3, 0.0)
        self._guided_target: CopterTarget | None = None
        self._last_setpoint: CopterTarget | None = None
        self._last_setpoint_s: float | None = None
        self._setpoint_stream_start_s: float | None = None
        self._takeoff_down_m: float | None = None
        self._position_flag = True
        self._armed_on_ground_s: float | None = None
        self._drop_heartbeats = False

        self._gimbal = GimbalState()
        self._gimbal_pitch = AxisTarget(angle_rad=0.0)
        self._gimbal_yaw = AxisTarget(angle_rad=0.0)
        self._gimbal_yaw_earth = False
        #: ArduPilot's earth-frame roll target of its servo mount (the roll servo takes the
        #: vehicle's lean off it); PX4's gimbal here has no roll axis.
        self._gimbal_roll_target = 0.0
        self._gimbal_primary = (0, 0)
        self._gimbal_secondary = (0, 0)
        self._lens = LensState()
        self._zoom_goal = self._lens.zoom_pos
        self._focus_goal = self._lens.focus_pos

        self._counters = Counters()
        self._log: list[ReceivedCommand] = []
        self._next_heartbeat_s = self._sim_s
        self._streams: dict[int, tuple[float, float]] = {}  # msgid -> (interval_s, next_s)
        self._builders: dict[int, tuple[int, Callable[[], Any]]] = {
            mav.MAVLINK_MSG_ID_SYS_STATUS: (AUTOPILOT_COMPID, self._msg_sys_status),
            mav.MAVLINK_MSG_ID_ATTITUDE: (AUTOPILOT_COMPID, self._msg_attitude),
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (AUTOPILOT_COMPID, self._msg_attitude_q),
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (AUTOPILOT_COMPID, self._msg_local_position),
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (AUTOPILOT_COMPID, self._msg_global_position),
            mav.MAVLINK_MSG_ID_HOME_POSITION: (AUTOPILOT_COMPID, self._msg_home),
            mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: (AUTOPILOT_COMPID, self._msg_origin),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (AUTOPILOT_COMPID, self._msg_ext_state),
            mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION: (
                AUTOPILOT_COMPID,
                self._msg_gimbal_manager_info,
            ),
            mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: (
                AUTOPILOT_COMPID,
                self._msg_gimbal_manager_status,
            ),
            mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: (
                GIMBAL_COMPID,
                self._msg_gimbal_device_status,
            ),
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: (AUTOPILOT_COMPID, self._msg_version),
            mav.MAVLINK_MSG_ID_CAMERA_INFORMATION: (CAMERA_COMPID, self._msg_camera_info),
            mav.MAVLINK_MSG_ID_CAMERA_SETTINGS: (CAMERA_COMPID, self._msg_camera_settings),
        }
        if config.flavour is Flavour.ARDUPILOT:
            self._builders[mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT] = (
                AUTOPILOT_COMPID,
                self._msg_ekf_status,
            )
            # ArduPilot's servo mount reports from the autopilot itself (device id 1).
            self._builders[mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS] = (
                AUTOPILOT_COMPID,
                self._msg_gimbal_device_status,
            )
        if config.flavour is Flavour.PX4:
            # PX4 streams by default; ArduPilot sends nothing but HEARTBEAT until asked.
            defaults_hz = {
                mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
                mav.MAVLINK_MSG_ID_ATTITUDE: 20.0,
                mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20.0,
                mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
                mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
                mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
                mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: 0.5,
                mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
                mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS: 1.0,
                mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS: 10.0,
            }
            for msgid, hz in defaults_hz.items():
                self._streams[msgid] = (1.0 / hz, self._sim_s)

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
            c = self._copter
            roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
            return VehicleState(
                time_s=self._sim_s - self._boot_s,
                flavour=self.config.flavour,
                mode=self._mode,
                armed=self._armed,
                landed=self._landed,
                position_ned_m=c.position_ned_m,
                velocity_ned_m_s=c.velocity_ned_m_s,
                roll_rad=roll,
                pitch_rad=pitch,
                yaw_rad=c.yaw_rad,
                gimbal_pitch_rad=self._gimbal.pitch_rad,
                gimbal_yaw_rad=self._gimbal.yaw_rad,
                gimbal_primary_control=self._gimbal_primary,
                focal_length_mm=physics.focal_mm_from_pos(self._lens.zoom_pos, self.config.lens),
                focus_distance_m=physics.focus_m_from_pos(self._lens.focus_pos, self.config.lens),
                last_setpoint=self._last_setpoint,
                counters=self._counters,
                commands=tuple(self._log),
                position_estimate_valid=self._position_valid,
            )

    # -------------------------------------------------------------- fault hooks
    def drop_heartbeats(self, drop: bool = True) -> None:
        """Stop (or resume) HEARTBEAT from every component; other messages continue."""
        with self._lock:
            self._drop_heartbeats = drop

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
            self._check_mode_name(mode)
            self._enter_mode(mode)

    def pilot_disarm(self) -> None:
        """The pilot disarms (kill switch), even in the air."""
        with self._lock:
            self._armed = False

    def set_position_estimate_valid(self, valid: bool) -> None:
        """Make the EKF report (in)valid position; arming and position modes then refuse."""
        with self._lock:
            self._position_flag = valid

    @property
    def _position_valid(self) -> bool:
        """The EKF has an absolute position (ArduPilot: only some seconds after boot)."""
        booted = self._sim_s - self._boot_s
        if self.config.flavour is Flavour.ARDUPILOT:
            return self._position_flag and booted >= self.config.position_estimate_after_s
        return self._position_flag

    @property
    def _prearm_ok(self) -> bool:
        """PX4's health checks pass (and it has a position): arming is allowed."""
        booted = self._sim_s - self._boot_s
        return self._position_valid and booted >= self.config.prearm_after_s

    def _status_text(self, severity: int, text: str) -> None:
        self._enc[AUTOPILOT_COMPID].statustext_send(severity, text.encode()[:50])

    # ------------------------------------------------------------------- worker
    def _run(self) -> None:
        # Poll the socket with a short timeout; physics catches up with the clock
        # in fixed steps, so a scaled clock just runs more steps per wake-up.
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
                while self._sim_s + self._dt_s <= now and steps < 200:
                    self._sim_s += self._dt_s
                    self._step_physics()
                    steps += 1
                if steps == 200:
                    self._sim_s = now  # far behind (debugger, overloaded CI): do not spiral
                self._send_periodic()
                self._link.flush_due(self._sim_s)

    def _setup_signing(self, key: bytes, allow_unsigned: bool) -> None:
        if len(key) != 32:
            raise SitlError(f"signing key must be 32 bytes, got {len(key)}")
        # MAVLink 2 signing timestamps: 10 us units since 2015-01-01 (as mavutil does).
        stamp = int((time.time() - 1420070400) * 100000)
        for encoder in self._enc.values():
            encoder.signing.secret_key = key
            encoder.signing.sign_outgoing = True
            encoder.signing.timestamp = stamp
        self._parser.signing.secret_key = key
        self._parser.signing.allow_unsigned_callback = lambda _mav, _msg_id: allow_unsigned

    @property
    def signature_rejects(self) -> int:
        """Incoming messages dropped for a missing or wrong signature."""
        sig = self._parser.signing
        return int(sig.badsig_count + sig.reject_count)

    def _drain(self) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if self._link.loss_rate > 0.0 and self._link.rng.random() < self._link.loss_rate:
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
                    self._bump(malformed=1)

    # ------------------------------------------------------------------ physics
    def _control_target(self) -> CopterTarget:
        kind = _MODE_KINDS.get(self._mode, ModeKind.HOLD)
        pos = self._copter.position_ned_m
        if self._takeoff_down_m is not None:
            n, e, _ = self._hold_ned_m
            return physics.hold_target((n, e, self._takeoff_down_m), self._hold.yaw_rad)
        if kind is ModeKind.LAND:
            return CopterTarget(
                position_ned_m=(self._hold_ned_m[0], self._hold_ned_m[1], None),
                velocity_ned_m_s=(None, None, self.config.land_speed_m_s),
            )
        if kind is ModeKind.GUIDED and self._guided_target is not None:
            if self._landed and self.config.flavour is Flavour.ARDUPILOT:
                # ArduPilot flies GUIDED targets only after a takeoff command.
                return physics.hold_target((pos[0], pos[1], 0.0))
            return self._guided_target
        return self._hold

    def _step_physics(self) -> None:
        now = self._sim_s
        cfg = self.config
        # Setpoint timeouts first: they change what the controller tracks this step.
        if self._last_setpoint_s is not None:
            age = now - self._last_setpoint_s
            if (
                cfg.flavour is Flavour.PX4
                and self._mode == "OFFBOARD"
                and age > cfg.offboard_loss_timeout_s
            ):
                self._enter_mode("AUTO.LOITER")
            if (
                cfg.flavour is Flavour.ARDUPILOT
                and self._mode == "GUIDED"
                and age > cfg.guid_timeout_s
                and self._guided_target is not None
                and self._guided_target.has_velocity_or_accel
            ):
                # GUID_TIMEOUT: velocity/accel targets expire; like ArduPilot, brake and
                # hold the stopping point rather than snapping back to where it was.
                self._guided_target = physics.hold_target(
                    physics.stopping_point(self._copter, cfg.copter_limits), self._copter.yaw_rad
                )

        if self._armed and self._landed and self._takeoff_down_m is None:
            # Armed on the ground with no takeoff: both autopilots disarm after a delay.
            if self._armed_on_ground_s is None:
                self._armed_on_ground_s = now
            elif now - self._armed_on_ground_s >= cfg.disarm_delay_s:
                self._armed = False
                self._armed_on_ground_s = None
                self._status_text(mav.MAV_SEVERITY_INFO, "Disarming motors")
        else:
            self._armed_on_ground_s = None
        self._copter = physics.step_copter(
            self._copter, self._control_target(), cfg.copter_limits, self._dt_s, self._armed
        )
        pos = self._copter.position_ned_m
        if self._takeoff_down_m is not None and abs(pos[2] - self._takeoff_down_m) < 0.2:
            self._hold_ned_m = pos
            self._hold = physics.hold_target(pos, self._copter.yaw_rad)
            self._takeoff_down_m = None
            if cfg.flavour is Flavour.PX4:
                self._enter_mode("AUTO.LOITER")
            else:
                self._guided_target = self._hold
        if self._landed and pos[2] < -0.3:
            self._landed = False
        elif not self._landed and self._copter.on_ground and self._copter.velocity_ned_m_s[2] >= 0:
            self._landed = True
            if _MODE_KINDS.get(self._mode) is ModeKind.LAND:
                self._armed = False  # both autopilots disarm after touchdown in LAND

        body_yaw = self._gimbal_body_yaw()
        if cfg.flavour is Flavour.PX4:
            # PX4's own gimbal output (MNT_MODE_OUT 0, as the firmware here runs it; no
            # gimbal device): every update its angle outputs are the setpoint's angles, the
            # vehicle's yaw taken off for an earth-frame yaw, and that is what it reports
            # (src/modules/gimbal output.cpp _calculate_angle_output, output_rc.cpp; PX4
            # SITL reports the commanded attitude). Rate-only axes integrate the rate. This
            # mock slewed towards angle targets instead, and trailed a turning vehicle by
            # its yaw rate / 5 1/s (0.5 degree, ~10 px of seq. 5's 22 px at 130 mm).
            self._gimbal = physics.step_direct_mount(
                self._gimbal, self._gimbal_pitch, body_yaw, cfg.gimbal, self._dt_s
            )
        else:
            self._gimbal = physics.step_gimbal(
                self._gimbal, self._gimbal_pitch, body_yaw, cfg.gimbal, self._dt_s
            )
        self._lens = physics.step_lens(
            self._lens, self._zoom_goal, self._focus_goal, cfg.lens, self._dt_s
        )

    # -------------------------------------------------------------------- modes
    def _check_mode_name(self, mode: str) -> None:
        names = ARDUPILOT_MODES if self.config.flavour is Flavour.ARDUPILOT else PX4_MODES
        if mode not in names:
            raise UnknownModeError(f"{self.config.flavour.value} has no mode {mode!r}")

    def _enter_mode(self, mode: str) -> None:
        pos = self._copter.position_ned_m
        self._mode = mode
        self._takeoff_down_m = None
        self._hold_ned_m = pos
        self._hold = physics.hold_target(pos, self._copter.yaw_rad)
        kind = _MODE_KINDS.get(mode, ModeKind.HOLD)
        if kind is ModeKind.GUIDED and self.config.flavour is Flavour.ARDUPILOT:
            # ArduPilot starts GUIDED by holding where it is.
            self._guided_target = self._hold
        elif kind is ModeKind.GUIDED:
            self._guided_target = self._last_setpoint
        elif kind is ModeKind.TAKEOFF:
            self._takeoff_down_m = -self.config.px4_default_takeoff_alt_m

    def _custom_mode(self) -> int:
        if self.config.flavour is Flavour.ARDUPILOT:
            return ARDUPILOT_MODES[self._mode]
        main, sub = PX4_MODES[self._mode]
        return px4_custom_mode(main, sub)

    def _mode_from_numbers(self, custom: int, main: int, sub: int) -> str | None:
        if self.config.flavour is Flavour.ARDUPILOT:
            for name, number in ARDUPILOT_MODES.items():
                if number == custom:
                    return name
            return None
        for name, (m, s) in PX4_MODES.items():
            if (m, s) == (main, sub):
                return name
        return None

    def _offboard_available(self) -> bool:
        if self._last_setpoint_s is None or self._setpoint_stream_start_s is None:
            return False
        now = self._sim_s
        fresh = now - self._last_setpoint_s <= self.config.offboard_loss_timeout_s
        long_enough = now - self._setpoint_stream_start_s >= self.config.offboard_proof_of_life_s
        return fresh and long_enough

    def _request_mode(self, mode: str | None) -> int:
        if mode is None:
            return int(mav.MAV_RESULT_DENIED)
        ap = self.config.flavour is Flavour.ARDUPILOT
        if ap and self._armed and mode in _AP_POSITION_MODES and not self._position_valid:
            # ArduCopter checks a mode's needs only when armed (disarmed, GUIDED is taken
            # at once on the firmware; the arm in it is then refused).
            return int(mav.MAV_RESULT_FAILED)
        if not ap and mode == "OFFBOARD" and not self._offboard_available():
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        if not ap and mode == "AUTO.TAKEOFF" and not self._armed:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        self._enter_mode(mode)
        return int(mav.MAV_RESULT_ACCEPTED)

    # ----------------------------------------------------------------- messages
    def _record(self, msg: Any, name: str | None = None) -> None:
        target_comp = int(getattr(msg, "target_component", 0))
        self._log.append(
            ReceivedCommand(
                time_s=self._sim_s - self._boot_s,
                source_system=msg.get_srcSystem(),
                source_component=msg.get_srcComponent(),
                target_component=target_comp,
                name=name or msg.get_type(),
                values=_numeric_fields(msg),
            )
        )

    def _bump(self, **deltas: int) -> None:
        current = self._counters
        values = {k: getattr(current, k) + v for k, v in deltas.items()}
        self._counters = Counters(**{**current.__dict__, **values})

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        target_system = getattr(msg, "target_system", SYSTEM_ID)
        if target_system not in (0, SYSTEM_ID):
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._record(msg, f"{kind}:{msg.command}")
            self._on_command(msg, kind == "COMMAND_INT")
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._record(msg)
            self._on_setpoint(msg)
        elif kind in ("GIMBAL_MANAGER_SET_ATTITUDE", "GIMBAL_MANAGER_SET_PITCHYAW"):
            self._record(msg)
            self._on_gimbal_message(msg)
        elif kind == "PARAM_REQUEST_READ":
            self._on_param_request(msg)
        elif kind == "SET_MODE":
            self._record(msg)
            custom = int(msg.custom_mode)
            mode = self._mode_from_numbers(custom, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
            result = self._request_mode(mode)
            if self.config.flavour is Flavour.ARDUPILOT:
                # ArduPilot acks the legacy message with its message id as the command.
                self._enc[AUTOPILOT_COMPID].command_ack_send(
                    mav.MAVLINK_MSG_ID_SET_MODE,
                    result,
                    0,
                    0,
                    msg.get_srcSystem(),
                    msg.get_srcComponent(),
                )

    def _on_param_request(self, msg: Any) -> None:
        """The mount parameters cinepilot reads, with each autopilot's encoding."""
        if msg.target_component not in (0, AUTOPILOT_COMPID):
            return
        name = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode()
        name = name.split("\0", 1)[0]
        # The firmware's defaults (ArduCopter 4.7, PX4 1.16) for what cinepilot reads.
        floats: dict[str, float]
        if self.config.flavour is Flavour.ARDUPILOT:
            values = {"MNT1_TYPE": 1}
            ptype = mav.MAV_PARAM_TYPE_INT8
            floats = {"WPNAV_ACCEL": 250.0, "WPNAV_ACCEL_Z": 100.0, "WPNAV_SPEED": 1000.0,
                      "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0}  # fmt: skip
        else:
            values = {"MNT_MODE_OUT": 0, "MNT_DO_STAB": 0, "MNT_MODE_IN": 4}
            ptype = mav.MAV_PARAM_TYPE_INT32
            floats = {"MPC_ACC_HOR": 3.0, "MPC_ACC_UP_MAX": 4.0, "MPC_XY_VEL_MAX": 12.0,
                      "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5}  # fmt: skip
        if name in floats:
            count = len(values) + len(floats)
            self._enc[AUTOPILOT_COMPID].param_value_send(
                name.encode(), floats[name], mav.MAV_PARAM_TYPE_REAL32, count,
                len(values) + list(floats).index(name),
            )  # fmt: skip
            return
        if name not in values:
            return  # both autopilots stay silent about a parameter they do not have
        value = float(values[name])
        if self.config.flavour is Flavour.PX4:
            # PX4 puts an integer's bytes in the float field.
            value = struct.unpack("<f", struct.pack("<i", values[name]))[0]
        self._enc[AUTOPILOT_COMPID].param_value_send(
            name.encode(), value, ptype, len(values), list(values).index(name)
        )

    def _on_setpoint(self, msg: Any) -> None:
        if msg.target_component not in (0, AUTOPILOT_COMPID):
            return
        target = target_from_setpoint(msg)
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED or not _target_finite(target):
            self._bump(setpoints_rejected=1)
            return
        now = self._sim_s
        if (
            self._last_setpoint_s is None
            or now - self._last_setpoint_s > self.config.offboard_loss_timeout_s
        ):
            self._setpoint_stream_start_s = now
        self._last_setpoint_s = now
        self._last_setpoint = target
        self._bump(setpoints=1)
        if _MODE_KINDS.get(self._mode) is ModeKind.GUIDED:
            self._takeoff_down_m = None if not self._landed else self._takeoff_down_m
            self._guided_target = target

    def _ack(self, msg: Any, component: int, result: int) -> None:
        self._enc[component].command_ack_send(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _on_command(self, msg: Any, is_int: bool) -> None:
        self._bump(commands=1)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            p += [float(msg.x), float(msg.y), float(msg.z)]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        component = int(msg.target_component)
        cmd = int(msg.command)
        if component == 0:
            component = self._owner_of_command(cmd, p)
        if component not in COMPONENTS:
            return
        if component == CAMERA_COMPID:
            result = self._camera_command(cmd, p)
        elif component == GIMBAL_COMPID:
            result = self._stream_command(cmd, p, GIMBAL_COMPID)
        else:
            result = self._autopilot_command(cmd, p)
        self._ack(msg, component, result)
        if result == mav.MAV_RESULT_ACCEPTED and cmd in (
            mav.MAV_CMD_REQUEST_MESSAGE,
            mav.MAV_CMD_REQUEST_CAMERA_INFORMATION,
            mav.MAV_CMD_REQUEST_CAMERA_SETTINGS,
        ):
            msgid = {
                mav.MAV_CMD_REQUEST_CAMERA_INFORMATION: mav.MAVLINK_MSG_ID_CAMERA_INFORMATION,
                mav.MAV_CMD_REQUEST_CAMERA_SETTINGS: mav.MAVLINK_MSG_ID_CAMERA_SETTINGS,
            }.get(cmd, int(p[0]))
            self._send_message(msgid)

    def _owner_of_command(self, cmd: int, p: list[float]) -> int:
        if cmd in (mav.MAV_CMD_SET_CAMERA_ZOOM, mav.MAV_CMD_SET_CAMERA_FOCUS):
            return CAMERA_COMPID
        if cmd in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_SET_MESSAGE_INTERVAL):
            owner = self._builders.get(int(p[0]))
            return owner[0] if owner else AUTOPILOT_COMPID
        return AUTOPILOT_COMPID

    def _stream_command(self, cmd: int, p: list[float], component: int) -> int:
        """REQUEST_MESSAGE and SET_MESSAGE_INTERVAL for the messages this component owns."""
        if cmd not in (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_SET_MESSAGE_INTERVAL):
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if not math.isfinite(p[0]):
            return int(mav.MAV_RESULT_DENIED)
        owner = self._builders.get(int(p[0]))
        if owner is None or owner[0] != component:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            interval_us = p[1]
            if not math.isfinite(interval_us):
                return int(mav.MAV_RESULT_DENIED)
            if interval_us < 0:
                self._streams.pop(int(p[0]), None)
            elif interval_us == 0:
                self._streams[int(p[0])] = (1.0, self._sim_s)  # "default rate": 1 Hz
            else:
                self._streams[int(p[0])] = (interval_us * 1e-6, self._sim_s)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _autopilot_command(self, cmd: int, p: list[float]) -> int:
        ap = self.config.flavour is Flavour.ARDUPILOT
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                forced = p[1] == FORCE_ARM_MAGIC
                needs_position = ap and self._mode in _AP_POSITION_MODES
                if needs_position and not self._position_valid and not forced:
                    # ArduPilot arms in STABILIZE without a position, not in GUIDED.
                    self._status_text(mav.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
                    return int(mav.MAV_RESULT_FAILED)
                if not ap and not self._prearm_ok and not forced:
                    self._status_text(
                        mav.MAV_SEVERITY_CRITICAL, "Arming denied: Resolve system health failures"
                    )
                    return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
                if not self._armed:
                    self._armed_on_ground_s = self._sim_s if self._landed else None
                self._armed = True
                return int(mav.MAV_RESULT_ACCEPTED)
            if p[0] == 0.0:
                if not self._landed and p[1] != FORCE_ARM_MAGIC:
                    return int(mav.MAV_RESULT_DENIED)
                self._armed = False
                return int(mav.MAV_RESULT_ACCEPTED)
            return int(mav.MAV_RESULT_DENIED)
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            return self._takeoff(p[6])
        if cmd == mav.MAV_CMD_NAV_LAND:
            if not self._armed:
                return int(mav.MAV_RESULT_DENIED)
            self._enter_mode("LAND" if ap else "AUTO.LAND")
            return int(mav.MAV_RESULT_ACCEPTED)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not all(math.isfinite(v) for v in p[:3]):
                return int(mav.MAV_RESULT_DENIED)
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return int(mav.MAV_RESULT_UNSUPPORTED)
            return self._request_mode(self._mode_from_numbers(int(p[1]), int(p[1]), int(p[2])))
        if cmd == mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            return self._gimbal_configure(p)
        if cmd == mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            return self._gimbal_pitchyaw_command(p)
        return self._stream_command(cmd, p, AUTOPILOT_COMPID)

    def _takeoff(self, altitude: float) -> int:
        pos = self._copter.position_ned_m
        if self.config.flavour is Flavour.ARDUPILOT:
            # ArduPilot: param7 is metres above home, only in GUIDED and armed.
            if self._mode != "GUIDED" or not self._armed or not math.isfinite(altitude):
                return int(mav.MAV_RESULT_FAILED)
            if not self._landed:
                return int(mav.MAV_RESULT_FAILED)
            self._hold_ned_m = pos
            self._hold = physics.hold_target(pos, self._copter.yaw_rad)
            self._takeoff_down_m = -altitude
            return int(mav.MAV_RESULT_ACCEPTED)
        if not self._armed:
            return int(mav.MAV_RESULT_TEMPORARILY_REJECTED)
        # PX4: param7 is AMSL; NaN means MIS_TAKEOFF_ALT above home.
        down_m = -(altitude - ORIGIN_ALT_M) if math.isfinite(altitude) else None
        if down_m is not None and down_m > pos[2] - 0.5:
            return int(mav.MAV_RESULT_DENIED)  # at or below where it is: a relative altitude?
        self._enter_mode("AUTO.TAKEOFF")
        if down_m is not None:
            self._takeoff_down_m = down_m
        return int(mav.MAV_RESULT_ACCEPTED)

    # ------------------------------------------------------------------- gimbal
    def _in_control(self, sysid: int, compid: int) -> bool:
        # Unclaimed: anyone may steer (both autopilots accept it before a configure).
        if self._gimbal_primary == (0, 0):
            return True
        return (sysid, compid) in (self._gimbal_primary, self._gimbal_secondary)

    def _gimbal_configure(self, p: list[float]) -> int:
        if not all(math.isfinite(v) for v in p[:4]):
            return int(mav.MAV_RESULT_DENIED)
        sender = self._current_sender
        self._bump(gimbal_commands=1)

        def resolve(sysid: float, compid: float, current: tuple[int, int]) -> tuple[int, int]:
            if sysid == -1.0:  # leave unchanged
                return current
            if sysid == -2.0:  # set myself in control
                return sender
            if sysid == -3.0:  # release if I am in control
                return (0, 0) if current == sender else current
            return (int(sysid), int(compid))

        self._gimbal_primary = resolve(p[0], p[1], self._gimbal_primary)
        self._gimbal_secondary = resolve(p[2], p[3], self._gimbal_secondary)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _set_gimbal(
        self,
        pitch: float,
        yaw: float,
        pitch_rate: float,
        yaw_rate: float,
        flags: int,
        roll: float = 0.0,
    ) -> bool:
        """Apply one pitch/yaw command (rad, rad/s, NaN = unset) and, on ArduPilot, the
        roll target of an attitude (its servo mount takes it); False if ignored."""
        values = (pitch, yaw, pitch_rate, yaw_rate)
        if any(math.isinf(v) for v in values):
            return False
        angles = not math.isnan(pitch) and not math.isnan(yaw)
        no_angles = math.isnan(pitch) and math.isnan(yaw)
        earth = bool(flags & (mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK | 64))
        if self.config.flavour is Flavour.ARDUPILOT:
            # ArduPilot: angles win; rates only when both angles are NaN.
            if angles:
                self._gimbal_pitch = AxisTarget(angle_rad=pitch)
                self._gimbal_yaw = AxisTarget(angle_rad=yaw)
                self._gimbal_roll_target = roll if math.isfinite(roll) else 0.0
            elif no_angles and not math.isnan(pitch_rate) and not math.isnan(yaw_rate):
                self._gimbal_pitch = AxisTarget(rate_rad_s=pitch_rate)
                self._gimbal_yaw = AxisTarget(rate_rad_s=yaw_rate)
                earth = False
            else:
                return False
        else:

            def axis(angle: float, rate: float) -> AxisTarget:
                return AxisTarget(
                    angle_rad=None if math.isnan(angle) else angle,
                    rate_rad_s=None if math.isnan(rate) else rate,
                )

            self._gimbal_pitch = axis(pitch, pitch_rate)
            self._gimbal_yaw = axis(yaw, yaw_rate)
        self._gimbal_yaw_earth = earth
        return True

    def _on_gimbal_message(self, msg: Any) -> None:
        if msg.target_component not in (0, AUTOPILOT_COMPID):
            return
        if msg.gimbal_device_id not in (0, GIMBAL_COMPID, 1):
            return
        if not self._in_control(msg.get_srcSystem(), msg.get_srcComponent()):
            self._bump(gimbal_commands_ignored=1)
            return
        if msg.get_type() == "GIMBAL_MANAGER_SET_PITCHYAW":
            if self.config.flavour is Flavour.PX4:
                # PX4 1.16 ignores this message (it applies the command and SET_ATTITUDE).
                self._bump(gimbal_commands_ignored=1)
                return
            ok = self._set_gimbal(msg.pitch, msg.yaw, msg.pitch_rate, msg.yaw_rate, msg.flags)
        else:
            q = list(msg.q)
            roll = pitch = yaw = math.nan
            if all(math.isfinite(v) for v in q):
                roll, pitch, yaw = physics.euler_from_quaternion(q)
            ok = self._set_gimbal(
                pitch, yaw, msg.angular_velocity_y, msg.angular_velocity_z, msg.flags, roll
            )
        self._bump(gimbal_commands=int(ok), gimbal_commands_ignored=int(not ok))

    def _gimbal_pitchyaw_command(self, p: list[float]) -> int:
        if not self._in_control(*self._current_sender):
            self._bump(gimbal_commands_ignored=1)
            return int(mav.MAV_RESULT_DENIED)
        ok = self._set_gimbal(
            math.radians(p[0]),
            math.radians(p[1]),
            math.radians(p[2]),
            math.radians(p[3]),
            int(p[4]) if math.isfinite(p[4]) else 0,
        )
        self._bump(gimbal_commands=int(ok), gimbal_commands_ignored=int(not ok))
        return int(mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED)

    @property
    def _current_sender(self) -> tuple[int, int]:
        last = self._log[-1]
        return (last.source_system, last.source_component)

    # ------------------------------------------------------------------- camera
    def _camera_command(self, cmd: int, p: list[float]) -> int:
        lens = self.config.lens
        if cmd == mav.MAV_CMD_SET_CAMERA_ZOOM:
            self._bump(camera_commands=1)
            kind, value = p[0], p[1]
            if not math.isfinite(value):
                return int(mav.MAV_RESULT_DENIED)
            if kind == mav.ZOOM_TYPE_FOCAL_LENGTH:
                self._zoom_goal = physics.pos_from_focal_mm(value, lens)
            elif kind == mav.ZOOM_TYPE_RANGE:
                self._zoom_goal = min(max(value / 100.0, 0.0), 1.0)
            elif kind == mav.ZOOM_TYPE_CONTINUOUS:
                self._zoom_goal = self._lens.zoom_pos if value == 0 else float(value > 0)
            else:
                return int(mav.MAV_RESULT_UNSUPPORTED)
            return int(mav.MAV_RESULT_ACCEPTED)
        if cmd == mav.MAV_CMD_SET_CAMERA_FOCUS:
            self._bump(camera_commands=1)
            kind, value = p[0], p[1]
            if not math.isfinite(value):
                return int(mav.MAV_RESULT_DENIED)
            if kind == mav.FOCUS_TYPE_METERS:
                if value <= 0:
                    return int(mav.MAV_RESULT_DENIED)
                self._focus_goal = physics.pos_from_focus_m(value, lens)
            elif kind == mav.FOCUS_TYPE_RANGE:
                self._focus_goal = min(max(value / 100.0, 0.0), 1.0)
            elif kind == mav.FOCUS_TYPE_CONTINUOUS:
                self._focus_goal = self._lens.focus_pos if value == 0 else float(value > 0)
            else:
                return int(mav.MAV_RESULT_UNSUPPORTED)
            return int(mav.MAV_RESULT_ACCEPTED)
        if cmd in (mav.MAV_CMD_REQUEST_CAMERA_INFORMATION, mav.MAV_CMD_REQUEST_CAMERA_SETTINGS):
            return int(mav.MAV_RESULT_ACCEPTED)
        return self._stream_command(cmd, p, CAMERA_COMPID)

    # ---------------------------------------------------------------- telemetry
    def _time_boot_ms(self) -> int:
        return int((self._sim_s - self._boot_s) * 1000.0) & 0xFFFFFFFF

    def _send_periodic(self) -> None:
        now = self._sim_s
        if now >= self._next_heartbeat_s:
            self._next_heartbeat_s = now + 1.0 / self.config.heartbeat_rate_hz
            if not self._drop_heartbeats:
                self._send_heartbeats()
        for msgid, (interval_s, next_s) in list(self._streams.items()):
            if now >= next_s:
                # Keep the phase, but never try to catch up a backlog of sends.
                self._streams[msgid] = (interval_s, max(next_s + interval_s, now))
                self._send_message(msgid)

    def _send_heartbeats(self) -> None:
        ap = self.config.flavour is Flavour.ARDUPILOT
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self._armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if _MODE_KINDS.get(self._mode) is ModeKind.GUIDED:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mav.MAV_STATE_ACTIVE if self._armed else mav.MAV_STATE_STANDBY
        autopilot = mav.MAV_AUTOPILOT_ARDUPILOTMEGA if ap else mav.MAV_AUTOPILOT_PX4
        self._enc[AUTOPILOT_COMPID].heartbeat_send(
            mav.MAV_TYPE_QUADROTOR, autopilot, base, self._custom_mode(), status
        )
        self._enc[GIMBAL_COMPID].heartbeat_send(
            mav.MAV_TYPE_GIMBAL, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )
        self._enc[CAMERA_COMPID].heartbeat_send(
            mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )
        self._bump(heartbeats_sent=3)

    def _send_message(self, msgid: int) -> None:
        owner = self._builders.get(msgid)
        if owner is None:
            return
        if (
            msgid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
            and self.config.flavour is Flavour.ARDUPILOT
            and not self._position_valid
        ):
            return  # ArduPilot sends no local position before its EKF uses GPS
        component, build = owner
        self._enc[component].send(build())

    def _global(self) -> tuple[int, int, float]:
        n, e, d = self._copter.position_ned_m
        lat = ORIGIN_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
        lon = ORIGIN_LON_DEG + math.degrees(
            e / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG)))
        )
        return round(lat * 1e7), round(lon * 1e7), ORIGIN_ALT_M - d

    def _msg_sys_status(self) -> Any:
        sensors = (
            mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_GPS
        )
        health = sensors if self._position_valid else sensors & ~mav.MAV_SYS_STATUS_SENSOR_GPS
        present, enabled = sensors, sensors
        prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
        if self.config.flavour is Flavour.ARDUPILOT:
            present |= prearm  # present, not enabled: ARMING_CHECK 0 (the SITL's companion.parm)
        elif self._prearm_ok:
            health |= prearm  # PX4 sets only the health bit, once its checks pass
        return self._enc[AUTOPILOT_COMPID].sys_status_encode(
            present, enabled, health, 100, 16000, 500, 90, 0, 0, 0, 0, 0, 0
        )

    def _msg_ekf_status(self) -> Any:
        # ArduPilot's flags: 0xa7 (attitude, velocities, vertical position, constant
        # position mode) until the EKF uses GPS, then 0x33f (absolute position), as the
        # firmware reports them.
        flags = 0x33F if self._position_valid else 0xA7
        return self._enc[AUTOPILOT_COMPID].ekf_status_report_encode(
            flags, 0.01, 0.01, 0.01, 0.0, 0.0, 0.0
        )

    def _msg_attitude(self) -> Any:
        c = self._copter
        roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
        return self._enc[AUTOPILOT_COMPID].attitude_encode(
            self._time_boot_ms(), roll, pitch, c.yaw_rad, 0.0, 0.0, c.yaw_rate_rad_s
        )

    def _msg_attitude_q(self) -> Any:
        c = self._copter
        roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
        q = physics.quaternion_from_euler(roll, pitch, c.yaw_rad)
        return self._enc[AUTOPILOT_COMPID].attitude_quaternion_encode(
            self._time_boot_ms(), q[0], q[1], q[2], q[3], 0.0, 0.0, c.yaw_rate_rad_s, [0.0] * 4
        )

    def _msg_local_position(self) -> Any:
        (x, y, z), (vx, vy, vz) = self._copter.position_ned_m, self._copter.velocity_ned_m_s
        return self._enc[AUTOPILOT_COMPID].local_position_ned_encode(
            self._time_boot_ms(), x, y, z, vx, vy, vz
        )

    def _msg_global_position(self) -> Any:
        lat, lon, alt = self._global()
        vn, ve, vd = self._copter.velocity_ned_m_s
        hdg = round(math.degrees(self._copter.yaw_rad) % 360.0 * 100) % 36000
        return self._enc[AUTOPILOT_COMPID].global_position_int_encode(
            self._time_boot_ms(),
            lat,
            lon,
            round(alt * 1000),
            round(-self._copter.position_ned_m[2] * 1000),
            round(vn * 100),
            round(ve * 100),
            round(vd * 100),
            hdg,
        )

    def _msg_home(self) -> Any:
        return self._enc[AUTOPILOT_COMPID].home_position_encode(
            round(ORIGIN_LAT_DEG * 1e7),
            round(ORIGIN_LON_DEG * 1e7),
            round(ORIGIN_ALT_M * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int((self._sim_s - self._boot_s) * 1e6),
        )

    def _msg_origin(self) -> Any:
        return self._enc[AUTOPILOT_COMPID].gps_global_origin_encode(
            round(ORIGIN_LAT_DEG * 1e7),
            round(ORIGIN_LON_DEG * 1e7),
            round(ORIGIN_ALT_M * 1000),
            int((self._sim_s - self._boot_s) * 1e6),
        )

    def _landed_state(self) -> int:
        if self._landed:
            return int(mav.MAV_LANDED_STATE_ON_GROUND)
        if self._takeoff_down_m is not None:
            return int(mav.MAV_LANDED_STATE_TAKEOFF)
        if _MODE_KINDS.get(self._mode) is ModeKind.LAND:
            return int(mav.MAV_LANDED_STATE_LANDING)
        return int(mav.MAV_LANDED_STATE_IN_AIR)

    def _msg_ext_state(self) -> Any:
        return self._enc[AUTOPILOT_COMPID].extended_sys_state_encode(
            mav.MAV_VTOL_STATE_UNDEFINED, self._landed_state()
        )

    def _msg_gimbal_manager_info(self) -> Any:
        g = self.config.gimbal
        caps = (
            mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS
            | mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
            | mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
            | mav.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK
        )
        # ArduPilot's mount is device 1 of the autopilot; PX4 names the gimbal component.
        device = 1 if self.config.flavour is Flavour.ARDUPILOT else GIMBAL_COMPID
        return self._enc[AUTOPILOT_COMPID].gimbal_manager_information_encode(
            self._time_boot_ms(),
            caps,
            device,
            0.0,
            0.0,
            g.pitch_min_rad,
            g.pitch_max_rad,
            g.yaw_min_rad,
            g.yaw_max_rad,
        )

    def _msg_gimbal_manager_status(self) -> Any:
        return self._enc[AUTOPILOT_COMPID].gimbal_manager_status_encode(
            self._time_boot_ms(),
            0,
            GIMBAL_COMPID,
            self._gimbal_primary[0],
            self._gimbal_primary[1],
            self._gimbal_secondary[0],
            self._gimbal_secondary[1],
        )

    def _servo_demand(self) -> tuple[float, float]:
        """ArduPilot's servo mount: the (earth-frame tilt, body-frame pan) it demands. An
        angle target is demanded at once (AP_Mount_Servo writes it to the servos on every
        update, no slew), clamped to the mount's range; a rate target is integrated, which
        the gimbal state here does."""
        return physics.servo_demand(
            self._gimbal, self._gimbal_pitch, self._gimbal_body_yaw(), self.config.gimbal
        )

    def _gimbal_body_yaw(self) -> AxisTarget:
        """The yaw target in the body frame (an earth-frame angle turned by the heading)."""
        yaw = self._gimbal_yaw
        if self._gimbal_yaw_earth and yaw.angle_rad is not None:
            body = physics.wrap_pi(yaw.angle_rad - self._copter.yaw_rad)
            return AxisTarget(angle_rad=body, rate_rad_s=yaw.rate_rad_s)
        return yaw

    def _msg_gimbal_device_status(self) -> Any:
        g = self._gimbal
        c = self._copter
        if self.config.flavour is Flavour.ARDUPILOT:
            # ArduPilot's servo mount (MNT1_TYPE 1): from the autopilot, device id 1, flags
            # ROLL_LOCK | PITCH_LOCK | YAW_IN_VEHICLE_FRAME (44), and a quaternion of the
            # servo angles it demands in the body frame: the earth-frame target (roll as
            # sent, pitch as the mount has slewed to) minus the vehicle's lean, rotated
            # into the mount's yaw (AP_Mount_Servo::update_angle_outputs).
            roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
            tilt, pan = self._servo_demand()
            q = physics.quaternion_from_euler(
                *servo_mount_output(
                    (self._gimbal_roll_target, tilt, pan + c.yaw_rad), (roll, pitch, c.yaw_rad)
                )
            )
            flags = (
                mav.GIMBAL_DEVICE_FLAGS_ROLL_LOCK
                | mav.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                | mav.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
            )
            return self._enc[AUTOPILOT_COMPID].gimbal_device_attitude_status_encode(
                0, 0, self._time_boot_ms(), flags, q, math.nan, math.nan, math.nan, 0,
                math.nan, math.nan, 1,
            )  # fmt: skip
        earth_yaw = physics.wrap_pi(c.yaw_rad + g.yaw_rad)
        q = physics.quaternion_from_euler(0.0, g.pitch_rad, earth_yaw)
        return self._enc[GIMBAL_COMPID].gimbal_device_attitude_status_encode(
            0,
            0,
            self._time_boot_ms(),
            mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME,
            q,
            0.0,
            g.pitch_rate_rad_s,
            g.yaw_rate_rad_s,
            0,
            g.yaw_rad,
            math.nan,
            0,
        )

    def _msg_version(self) -> Any:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_COMPONENT_IMPLEMENTS_GIMBAL_MANAGER
        )
        return self._enc[AUTOPILOT_COMPID].autopilot_version_encode(
            caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18
        )

    def _msg_camera_info(self) -> Any:
        caps = mav.CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM | mav.CAMERA_CAP_FLAGS_HAS_BASIC_FOCUS
        focal = physics.focal_mm_from_pos(self._lens.zoom_pos, self.config.lens)
        return self._enc[CAMERA_COMPID].camera_information_encode(
            self._time_boot_ms(),
            b"cinepilot".ljust(32, b"\0"),
            b"sitl-lens".ljust(32, b"\0"),
            0,
            focal,
            23.5,
            15.6,
            6000,
            4000,
            0,
            caps,
            0,
            b"",
            GIMBAL_COMPID,
            0,
        )

    def _msg_camera_settings(self) -> Any:
        return self._enc[CAMERA_COMPID].camera_settings_encode(
            self._time_boot_ms(),
            mav.CAMERA_MODE_VIDEO,
            self._lens.zoom_pos * 100.0,
            self._lens.focus_pos * 100.0,
            0,
        )
