"""The vehicle interface: one abstract link to an autopilot, implementations chosen by name.

Everything above this module speaks in domain verbs (``send_setpoint``, ``set_gimbal``,
``take_gimbal_control``) and reads a frozen :class:`VehicleTelemetry` snapshot; the wire
(pymavlink or MAVSDK) stays inside the implementations. Frames: positions and velocities
in the autopilot's local NED frame, angles in radians, yaw clockwise from north.

Two invariants hold for every backend: nothing non-finite ever leaves the process (every
outgoing value is checked and refused with :class:`NonFiniteValueError` before it reaches
the transport), and the asyncio event loop never blocks.
"""

from __future__ import annotations

import abc
import asyncio
import dataclasses
import enum
import math
import os
import stat
import time
from collections.abc import AsyncGenerator, Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TypeVar

from cinepilot.control.commands import GimbalCommand, VehicleSetpoint
from cinepilot.core import geometry

Clock = Callable[[], float]
_T = TypeVar("_T")
Vec3 = tuple[float, float, float]

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_CAMERA = 100
MAV_COMP_ID_GIMBAL = 154
MAV_COMP_ID_ONBOARD_COMPUTER = 191

# MAV_RESULT values the interface names (common.xml), so callers need no dialect import.
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
_MAV_RESULT_NAMES = {
    0: "ACCEPTED",
    1: "TEMPORARILY_REJECTED",
    2: "DENIED",
    3: "UNSUPPORTED",
    4: "FAILED",
    5: "IN_PROGRESS",
    6: "CANCELLED",
    7: "COMMAND_LONG_ONLY",
    8: "COMMAND_INT_ONLY",
    9: "UNSUPPORTED_MAV_FRAME",
}


_MAV_AUTOPILOT_NAMES = {
    0: "generic autopilot",
    3: "ArduPilot",
    8: "no autopilot (MAV_AUTOPILOT_INVALID)",
    12: "PX4",
}

# MAV_TYPE of components that are not vehicles: GCS, onboard controller, gimbal, camera.
_NOT_VEHICLES = frozenset({6, 18, 26, 30})
# SYS_STATUS sensor bit that reports the autopilot's pre-arm checks (MAV_SYS_STATUS_SENSOR).
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
# EKF_STATUS_REPORT flags (ArduPilot, EKF_STATUS_FLAGS).
EKF_POS_HORIZ_ABS = 16
EKF_CONST_POS_MODE = 128
EKF_PRED_POS_HORIZ_ABS = 512
EKF_GPS_GLITCHING = 32768
EKF_UNINITIALIZED = 1024


# --------------------------------------------------------------------------- errors
class VehicleLinkError(RuntimeError):
    """Base of the vehicle link's errors."""


class UnknownBackendError(VehicleLinkError, ValueError):
    """``open_vehicle_link`` was asked for a backend that does not exist."""


class LinkSettingsError(VehicleLinkError, ValueError):
    """A :class:`LinkSettings` field is out of range; the message names the field."""


class NonFiniteValueError(VehicleLinkError, ValueError):
    """An outgoing value is NaN or infinite; it was refused before reaching the wire."""


class SigningKeyError(VehicleLinkError, ValueError):
    """The MAVLink 2 signing key file cannot be used."""


class SigningKeyPermissionError(SigningKeyError):
    """The signing key file is readable or writable by group or others."""


class SigningKeyFormatError(SigningKeyError):
    """The signing key file holds neither 32 raw bytes nor 64 hexadecimal characters."""


class SigningNotSupportedError(VehicleLinkError):
    """The selected backend cannot sign MAVLink 2 traffic."""


class CommandParamsError(VehicleLinkError, ValueError):
    """A command was given more than the 7 parameters COMMAND_LONG carries."""


class CommandTimeoutError(VehicleLinkError):
    """No COMMAND_ACK arrived for a command after every retry."""


class LinkClosedError(VehicleLinkError):
    """The link was closed (or never started) while an operation needed it."""


class FlightCommandsNotAllowedError(VehicleLinkError):
    """Arming, mode changes, takeoff and landing are disabled by the settings."""


class MissingTelemetryError(VehicleLinkError):
    """An operation needs telemetry that has not arrived yet (home position, ...)."""


class BackendUnavailableError(VehicleLinkError):
    """The backend could not connect to the vehicle or lacks a capability."""


# ------------------------------------------------------------------------ settings
class AutopilotFlavour(enum.Enum):
    ARDUPILOT = "ardupilot"
    PX4 = "px4"


@dataclass(frozen=True)
class LinkSettings:
    """How to reach the autopilot and what to ask of it.

    ``connection``: a pymavlink connection string (``udpin:127.0.0.1:14550``,
    ``/dev/ttyAMA0,921600``) or a MAVSDK one (``udpin://127.0.0.1:14550``).
    ``source_system`` defaults to the target system: a companion computer is part of
    the vehicle's system, with its own component id (191, onboard computer).
    ``signing_key_file``: 32 raw bytes or 64 hex characters, mode 0600 or stricter.
    ``signing_allow_unsigned``: accept unsigned incoming messages (for an autopilot that
    does not sign); otherwise only unsigned RADIO_STATUS is accepted, as radios cannot sign.
    ``gimbal_max_rate_rad_s``: the camera's rate limit (the clamp's), for backends that
    steer the gimbal by rates.
    ``allow_flight_commands``: arming, disarming, mode changes, takeoff and landing are
    refused unless this is true (SPEC: only when the config allows it, e.g. simulator).
    """

    connection: str
    flavour: str = "ardupilot"
    target_system: int = 1
    target_component: int = MAV_COMP_ID_AUTOPILOT1
    source_system: int | None = None
    source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER
    camera_component: int = MAV_COMP_ID_CAMERA
    gimbal_component: int = MAV_COMP_ID_GIMBAL
    heartbeat_timeout_s: float = 1.5
    heartbeat_period_s: float = 1.0
    signing_key_file: Path | None = None
    signing_allow_unsigned: bool = False
    fast_stream_rate_hz: float = 30.0
    slow_stream_rate_hz: float = 2.0
    command_timeout_s: float = 1.0
    command_retries: int = 3
    gimbal_max_rate_rad_s: float = 1.5
    allow_flight_commands: bool = False
    #: How GIMBAL_DEVICE_ATTITUDE_STATUS is read: "auto" (from the mount's parameters
    #: where the autopilot drives the mount itself), "protocol" or "body".
    gimbal_report_frame: str = "auto"

    def __post_init__(self) -> None:
        if not self.connection:
            raise LinkSettingsError("connection: empty; give e.g. 'udpin:127.0.0.1:14550'")
        if self.flavour not in {f.value for f in AutopilotFlavour}:
            raise LinkSettingsError(f"flavour: {self.flavour!r} is not one of 'ardupilot', 'px4'")
        for name in ("target_system", "target_component", "source_component"):
            _check_id(name, getattr(self, name))
        _check_id("camera_component", self.camera_component)
        _check_id("gimbal_component", self.gimbal_component)
        if self.source_system is not None:
            _check_id("source_system", self.source_system)
        for name in (
            "heartbeat_timeout_s",
            "heartbeat_period_s",
            "fast_stream_rate_hz",
            "slow_stream_rate_hz",
            "command_timeout_s",
            "gimbal_max_rate_rad_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise LinkSettingsError(f"{name}: must be a finite number > 0, got {value}")
        if self.gimbal_report_frame not in ("auto", "protocol", "body"):
            raise LinkSettingsError(
                f"gimbal_report_frame: {self.gimbal_report_frame!r} is not one of "
                "'auto', 'protocol', 'body'"
            )
        if self.command_retries < 0:
            raise LinkSettingsError(f"command_retries: must be >= 0, got {self.command_retries}")

    @property
    def autopilot(self) -> AutopilotFlavour:
        return AutopilotFlavour(self.flavour)

    @property
    def own_system(self) -> int:
        return self.target_system if self.source_system is None else self.source_system


def _check_id(name: str, value: int) -> None:
    if not 1 <= value <= 255:
        raise LinkSettingsError(f"{name}: MAVLink ids are 1..255, got {value}")


def load_signing_key(path: Path) -> bytes:
    """Read a 32-byte MAVLink 2 signing key: 32 raw bytes or 64 hex characters.

    Refuses a file that group or others may read or write: the key authorises flying
    the vehicle.
    """
    try:
        mode = os.stat(path).st_mode
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {path}: cannot read: {exc}") from exc
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningKeyPermissionError(
            f"signing key file {path}: mode {stat.filemode(mode)} lets group/others access "
            f"it; run 'chmod 600 {path}'"
        )
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyFormatError(
        f"signing key file {path}: expected 32 raw bytes or 64 hex characters, "
        f"got {len(data)} bytes"
    )


# ----------------------------------------------------------------------- telemetry
class FlightMode(enum.Enum):
    """What the autopilot's mode means to cinepilot (copter modes)."""

    GUIDED = "guided"  # ArduPilot GUIDED, PX4 OFFBOARD: external setpoints are flown
    HOLD = "hold"  # LOITER / BRAKE / POSHOLD / AUTO.LOITER
    TAKEOFF = "takeoff"
    LAND = "land"
    RETURN = "return"
    MISSION = "mission"
    MANUAL = "manual"  # a pilot-flown mode
    OTHER = "other"
    UNKNOWN = "unknown"  # no heartbeat yet


_ARDUCOPTER_MODES: dict[int, FlightMode] = {
    0: FlightMode.MANUAL,  # STABILIZE
    1: FlightMode.MANUAL,  # ACRO
    2: FlightMode.MANUAL,  # ALT_HOLD
    3: FlightMode.MISSION,  # AUTO
    4: FlightMode.GUIDED,
    5: FlightMode.HOLD,  # LOITER
    6: FlightMode.RETURN,  # RTL
    9: FlightMode.LAND,
    16: FlightMode.HOLD,  # POSHOLD
    17: FlightMode.HOLD,  # BRAKE
    21: FlightMode.RETURN,  # SMART_RTL
    27: FlightMode.RETURN,  # AUTO_RTL
}
ARDUPILOT_GUIDED_MODE = 4
ARDUPILOT_LAND_MODE = 9

PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LAND = 6
_PX4_AUTO_SUB: dict[int, FlightMode] = {
    2: FlightMode.TAKEOFF,
    3: FlightMode.HOLD,  # LOITER
    4: FlightMode.MISSION,
    5: FlightMode.RETURN,
    6: FlightMode.LAND,
    9: FlightMode.LAND,  # PRECLAND
    10: FlightMode.TAKEOFF,  # VTOL takeoff
}
_PX4_MANUAL_MAIN = {1, 2, 3, 5, 7, 8}  # MANUAL ALTCTL POSCTL ACRO STABILIZED RATTITUDE


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 HEARTBEAT custom_mode: main mode in byte 2, sub mode in byte 3."""
    return (main << 16) | (sub << 24)


def decode_flight_mode(flavour: AutopilotFlavour, custom_mode: int) -> FlightMode:
    """Map a HEARTBEAT custom_mode of a copter to a :class:`FlightMode`."""
    if flavour is AutopilotFlavour.ARDUPILOT:
        return _ARDUCOPTER_MODES.get(custom_mode, FlightMode.OTHER)
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if main == PX4_MAIN_OFFBOARD:
        return FlightMode.GUIDED
    if main == PX4_MAIN_AUTO:
        return _PX4_AUTO_SUB.get(sub, FlightMode.OTHER)
    if main in _PX4_MANUAL_MAIN:
        return FlightMode.MANUAL
    return FlightMode.OTHER


class LandedState(enum.Enum):
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


@dataclass(frozen=True)
class LocalPositionNed:
    """LOCAL_POSITION_NED: position and velocity in the autopilot's local NED frame."""

    received_s: float
    position_ned_m: Vec3
    velocity_ned_m_s: Vec3


@dataclass(frozen=True)
class AttitudeEuler:
    """Vehicle attitude (ZYX Euler: roll, pitch, yaw from north) and yaw rate."""

    received_s: float
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT: WGS84 position, altitude AMSL and above home."""

    received_s: float
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    relative_altitude_m: float
    heading_rad: float | None


@dataclass(frozen=True)
class GeoPoint:
    """A WGS84 point (HOME_POSITION, GPS_GLOBAL_ORIGIN), altitude AMSL."""

    received_s: float
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float


@dataclass(frozen=True)
class GimbalAttitude:
    """GIMBAL_DEVICE_ATTITUDE_STATUS turned into earth-frame camera angles.

    Pitch is always relative to the horizon. ``yaw_in_earth_frame`` says how the device
    reported yaw (flags YAW_IN_EARTH_FRAME / YAW_IN_VEHICLE_FRAME, or YAW_LOCK for old
    devices); a vehicle-frame yaw is turned into ``yaw_earth_rad`` with the vehicle's yaw
    (None until an attitude has arrived). ``yaw_body_rad`` is the yaw relative to the
    vehicle when known.
    """

    received_s: float
    gimbal_device_id: int
    roll_rad: float
    pitch_rad: float
    yaw_earth_rad: float | None
    yaw_body_rad: float | None
    yaw_in_earth_frame: bool
    flags: int


@dataclass(frozen=True)
class GimbalManagerInformation:
    received_s: float
    gimbal_device_id: int
    cap_flags: int
    pitch_min_rad: float
    pitch_max_rad: float
    yaw_min_rad: float
    yaw_max_rad: float


@dataclass(frozen=True)
class GimbalManagerStatus:
    """Who controls the gimbal (sysid, compid); (0, 0) is nobody."""

    received_s: float
    gimbal_device_id: int
    primary_control: tuple[int, int]
    secondary_control: tuple[int, int]
    flags: int


@dataclass(frozen=True)
class CameraInformation:
    received_s: float
    component_id: int
    vendor_name: str
    model_name: str
    focal_length_mm: float
    sensor_width_mm: float
    sensor_height_mm: float
    resolution_px: tuple[int, int]
    flags: int


@dataclass(frozen=True)
class SysStatus:
    """SYS_STATUS sensor bitmasks (MAV_SYS_STATUS_SENSOR): present, enabled, healthy."""

    received_s: float
    present: int
    enabled: int
    health: int


@dataclass(frozen=True)
class EkfStatus:
    """EKF_STATUS_REPORT.flags (ArduPilot's estimator solution, EKF_STATUS_FLAGS)."""

    received_s: float
    flags: int


@dataclass(frozen=True)
class HeardComponent:
    """A HEARTBEAT heard on the link, from any system (also ones not configured)."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    last_s: float

    def describe(self) -> str:
        kind = _MAV_AUTOPILOT_NAMES.get(self.autopilot, f"autopilot type {self.autopilot}")
        return (
            f"system {self.system_id} component {self.component_id} "
            f"({kind}, MAV_TYPE {self.mav_type})"
        )


@dataclass(frozen=True)
class CameraSettings:
    received_s: float
    component_id: int
    zoom_level_percent: float
    focus_level_percent: float


@dataclass(frozen=True)
class CommandResult:
    """The outcome of one command: the final COMMAND_ACK for it."""

    command: int
    command_name: str
    result_code: int
    accepted: bool
    target_component: int
    params: tuple[float, ...] = ()
    progress: int = 0
    detail: str = ""  # the backend's own words where it has no MAV_RESULT (MAVSDK)

    @property
    def result_name(self) -> str:
        return _MAV_RESULT_NAMES.get(self.result_code, str(self.result_code))

    def describe(self) -> str:
        return (
            f"{self.command_name}{self.params} to component {self.target_component}: "
            f"{self.result_name}{' (' + self.detail + ')' if self.detail else ''}"
        )


@dataclass(frozen=True)
class CameraResult:
    """Acks of a zoom + focus request; ``accepted`` only when both were accepted."""

    zoom: CommandResult
    focus: CommandResult

    @property
    def accepted(self) -> bool:
        return self.zoom.accepted and self.focus.accepted


@dataclass(frozen=True)
class LinkCounters:
    """What the link sent and received, for status and tests."""

    heartbeats_sent: int = 0
    setpoints_sent: int = 0
    gimbal_commands_sent: int = 0
    camera_commands_sent: int = 0
    commands_sent: int = 0  # COMMAND_LONG transmissions, retries included
    command_timeouts: int = 0
    refused_non_finite: int = 0
    messages_received: int = 0
    acks_received: int = 0
    link_losses: int = 0
    stream_requests: int = 0


@dataclass(frozen=True)
class VehicleTelemetry:
    """A consistent snapshot of everything known about the vehicle.

    ``*_s`` times are on the link's monotonic clock; ``now_s`` is when the snapshot was
    taken, so ages are ``now_s - received_s``.
    """

    now_s: float
    heartbeat_s: float | None = None
    autopilot: AutopilotFlavour | None = None
    custom_mode: int | None = None
    flight_mode: FlightMode = FlightMode.UNKNOWN
    armed: bool = False
    landed_state: LandedState = LandedState.UNDEFINED
    local_position: LocalPositionNed | None = None
    attitude: AttitudeEuler | None = None
    global_position: GlobalPosition | None = None
    home: GeoPoint | None = None
    origin: GeoPoint | None = None
    gimbal: GimbalAttitude | None = None
    gimbal_manager: GimbalManagerInformation | None = None
    gimbal_status: GimbalManagerStatus | None = None
    camera: CameraInformation | None = None
    camera_settings: CameraSettings | None = None
    last_ack: CommandResult | None = None
    last_status_text: str | None = None
    components: frozenset[int] = field(default_factory=frozenset)
    sys_status: SysStatus | None = None
    ekf: EkfStatus | None = None
    #: The autopilot's last word on why it cannot arm ("PreArm: ...", "Arm: ...").
    prearm_text: str | None = None
    #: Every (system, component) that sent a HEARTBEAT, the configured one included.
    heard: tuple[HeardComponent, ...] = ()
    #: How the gimbal's reports are read, and why (set once resolved).
    gimbal_frame_note: str | None = None

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds since the autopilot's last HEARTBEAT; infinite before the first."""
        if self.heartbeat_s is None:
            return math.inf
        return self.now_s - self.heartbeat_s

    @property
    def airborne(self) -> bool:
        return self.landed_state in (LandedState.IN_AIR, LandedState.LANDING)


@dataclass(frozen=True)
class ArmingReadiness:
    """Whether the autopilot can be armed for a guided flight, and if not what is missing."""

    ready: bool
    waiting_for: str  # empty when ready

    def describe(self) -> str:
        return "ready to arm" if self.ready else f"waiting for {self.waiting_for}"


def arming_readiness(
    t: VehicleTelemetry, flavour: AutopilotFlavour, max_age_s: float = 3.0
) -> ArmingReadiness:
    """What the vehicle still needs before it accepts an arm in its guided mode.

    Read the way each autopilot reports it: a live HEARTBEAT, a position estimate
    (LOCAL_POSITION_NED; ArduPilot sends it only once its EKF has an absolute position),
    ArduPilot's EKF_STATUS_REPORT (absolute horizontal position, not in constant-position
    mode, no GPS glitch: without these GUIDED arming fails with "Need Position Estimate"),
    and the pre-arm bit of SYS_STATUS where the autopilot checks it (PX4 sets its health
    bit once its health checks pass; ArduPilot enables it when ARMING_CHECK is on).
    The autopilot's own last "PreArm:" text is quoted when it explains the wait.
    """

    def fresh(received_s: float) -> bool:
        return t.now_s - received_s <= max_age_s

    def waiting(what: str) -> ArmingReadiness:
        why = f" (autopilot: {t.prearm_text!r})" if t.prearm_text else ""
        return ArmingReadiness(False, what + why)

    if t.heartbeat_s is None or t.heartbeat_age_s > max_age_s:
        return ArmingReadiness(False, "the autopilot's HEARTBEAT")
    if flavour is AutopilotFlavour.ARDUPILOT:
        if t.ekf is None or not fresh(t.ekf.received_s):
            return waiting("the EKF status (EKF_STATUS_REPORT)")
        flags = t.ekf.flags
        if flags & EKF_UNINITIALIZED or not flags & EKF_POS_HORIZ_ABS:
            return waiting(f"the EKF to use GPS (no absolute position yet, flags {flags:#x})")
        if flags & EKF_CONST_POS_MODE or not flags & EKF_PRED_POS_HORIZ_ABS:
            return waiting(f"the EKF to leave constant-position mode (flags {flags:#x})")
        if flags & EKF_GPS_GLITCHING:
            return waiting(f"the GPS glitch to clear (EKF flags {flags:#x})")
    if t.local_position is None or not fresh(t.local_position.received_s):
        return waiting("a position estimate (LOCAL_POSITION_NED)")
    st = t.sys_status
    if st is None or not fresh(st.received_s):
        return waiting("the system status (SYS_STATUS)")
    # ArduPilot marks the bit present always and enabled only with ARMING_CHECK on; PX4
    # sets only the health bit, once its checks pass.
    checked = flavour is AutopilotFlavour.PX4 or st.enabled & MAV_SYS_STATUS_PREARM_CHECK
    if checked and not st.health & MAV_SYS_STATUS_PREARM_CHECK:
        return waiting("the pre-arm checks to pass")
    if flavour is AutopilotFlavour.PX4 and (t.home is None or t.global_position is None):
        return waiting("a home position and a global position (needed for the takeoff)")
    return ArmingReadiness(True, "")


#: The guided/offboard controller's own limits, per autopilot: (parameter, scale to SI,
#: what it limits). ArduPilot shapes GUIDED position targets with these (kinematic
#: shaping: a faster plan is followed late); PX4 limits its offboard position control.
GUIDED_LIMIT_PARAMETERS: dict[AutopilotFlavour, tuple[tuple[str, float, str], ...]] = {
    AutopilotFlavour.ARDUPILOT: (
        ("WPNAV_ACCEL", 0.01, "horizontal_acceleration"),
        ("WPNAV_ACCEL_Z", 0.01, "vertical_acceleration"),
        ("WPNAV_SPEED", 0.01, "horizontal_speed"),
        ("WPNAV_SPEED_UP", 0.01, "climb_rate"),
        ("WPNAV_SPEED_DN", 0.01, "descent_rate"),
    ),
    AutopilotFlavour.PX4: (
        ("MPC_ACC_HOR", 1.0, "horizontal_acceleration"),
        ("MPC_ACC_UP_MAX", 1.0, "vertical_acceleration"),
        ("MPC_XY_VEL_MAX", 1.0, "horizontal_speed"),
        ("MPC_Z_VEL_MAX_UP", 1.0, "climb_rate"),
        ("MPC_Z_VEL_MAX_DN", 1.0, "descent_rate"),
    ),
}


def limits_beyond_vehicle(
    planned: dict[str, float], vehicle: dict[str, float], names: dict[str, str]
) -> list[str]:
    """What the plan may ask for beyond what the vehicle's controller will do.

    ``planned`` and ``vehicle`` map a limit (``horizontal_acceleration``, ...) to SI
    values; ``names`` maps a limit to the autopilot parameter it was read from. One line
    per excess, naming the config key to lower and the parameter to raise.
    """
    keys = {
        "horizontal_acceleration": "safety.max_acceleration_m_s2",
        "vertical_acceleration": "safety.max_vertical_acceleration_m_s2",
        "horizontal_speed": "safety.max_speed_m_s",
        "climb_rate": "safety.max_climb_rate_m_s",
        "descent_rate": "safety.max_descent_rate_m_s",
    }
    out = []
    for limit, value in planned.items():
        have = vehicle.get(limit)
        if have is not None and value > have * 1.001:
            out.append(
                f"{keys[limit]} = {value:g} but the autopilot's {names[limit]} allows "
                f"{have:g}: the vehicle will follow late; lower it or raise {names[limit]}"
            )
    return out


def identity_problem(
    t: VehicleTelemetry, settings: LinkSettings, linger_s: float = 5.0
) -> str | None:
    """Why the configured autopilot is not the one heard, or None when it is.

    Names what was heard instead: another system id, the autopilot on another component,
    or another autopilot type than the configured flavour, each with the config key to fix.
    """
    want_sys, want_comp = settings.target_system, settings.target_component
    recent = [h for h in t.heard if t.now_s - h.last_s <= linger_s]
    mine = [h for h in recent if h.system_id == want_sys and h.component_id == want_comp]
    if mine:
        hb = mine[0]
        flavour = {3: AutopilotFlavour.ARDUPILOT, 12: AutopilotFlavour.PX4}.get(hb.autopilot)
        if flavour is not None and flavour is not settings.autopilot:
            return (
                f"the config names a {settings.autopilot.value!r} autopilot but "
                f"{hb.describe()} is {flavour.value}: set vehicle.autopilot = "
                f"{flavour.value!r}"
            )
        return None
    # Only vehicles count: GCSs, companions, gimbals and cameras share links all the time.
    autopilots = [
        h for h in recent if h.autopilot not in (8,) and h.mav_type not in (6, 18, 26, 30)
    ]
    if not autopilots:
        if recent:
            return "no autopilot heard on the link, only " + "; ".join(h.describe() for h in recent)
        return None
    same_system = [h for h in autopilots if h.system_id == want_sys]
    if same_system:
        h = same_system[0]
        return (
            f"no HEARTBEAT from system {want_sys} component {want_comp}, but {h.describe()} "
            f"was heard: set vehicle.target_component_id = {h.component_id}"
        )
    h = autopilots[0]
    return (
        f"no HEARTBEAT from system {want_sys} component {want_comp}; heard {h.describe()} "
        f"instead: set vehicle.target_system_id = {h.system_id} (and system_id = "
        f"{h.system_id}, cinepilot's own)"
    )


# ------------------------------------------------------------------ value checking
def require_finite(what: str, **values: float | Sequence[float]) -> None:
    """Raise :class:`NonFiniteValueError` naming ``what`` and the offending field."""
    for name, value in values.items():
        items = [value] if isinstance(value, (int, float)) else list(value)
        for item in items:
            if not math.isfinite(float(item)):
                raise NonFiniteValueError(f"{what}: {name}={value!r} is not finite; not sent")


def vec3(what: str, name: str, value: Iterable[float]) -> Vec3:
    """Three finite floats from an array-like, or :class:`NonFiniteValueError`."""
    items = [float(v) for v in value]
    if len(items) != 3:
        raise NonFiniteValueError(f"{what}: {name} must have 3 components, got {len(items)}")
    require_finite(what, **{name: items})
    return (items[0], items[1], items[2])


def wrap_pi(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[float]:
    """w-x-y-z quaternion of ZYX Euler angles (the inverse of ``euler_from_quaternion``)."""
    return [float(v) for v in geometry.rpy_to_quaternion(roll_rad, pitch_rad, yaw_rad)]


_PREARM_PREFIXES = ("prearm:", "arm:", "preflight fail", "arming denied", "failsafe")


def is_prearm_text(text: str) -> bool:
    """A STATUSTEXT that says why the autopilot will not arm (ArduPilot or PX4 wording)."""
    low = text.strip().lower()
    return low.startswith(_PREARM_PREFIXES) or "not ready" in low or "need position" in low


def euler_from_quaternion(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, ZYX convention, from a w-x-y-z quaternion."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


GIMBAL_DEVICE_FLAGS_YAW_LOCK = 16
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME = 64


def compose_body_mount(
    vehicle_rpy_rad: tuple[float, float, float], mount_rpy_rad: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Earth-frame camera (roll, pitch, yaw) of a mount at body-frame servo angles.

    A servo gimbal holds the camera at ``mount_rpy_rad`` relative to the airframe, so the
    camera's attitude in NED is the vehicle's rotation followed by the mount's.
    """
    rotation = geometry.rpy_to_rotation(*vehicle_rpy_rad) @ geometry.rpy_to_rotation(*mount_rpy_rad)
    return geometry.rotation_to_rpy(rotation)


#: The newest vehicle attitude the servo-mount pre-compensation uses (s): older, the
#: vehicle has moved on and the plain target is sent.
SERVO_MOUNT_ATTITUDE_MAX_AGE_S = 0.5


def gimbal_angle_target(
    command: GimbalCommand,
    servo_mount: bool,
    attitude: AttitudeEuler | None,
    now_s: float,
) -> tuple[float, float, float]:
    """(roll, pitch, earth-frame yaw) [rad] of the GIMBAL_MANAGER_SET_ATTITUDE angle target
    for ``command``.

    A gimbal that stabilises itself takes the command's pitch and yaw as they are. ArduPilot's
    servo mount (``servo_mount``) subtracts the vehicle's lean from the target to first
    order only, which turns the airframe's roll into a camera yaw error of about
    roll x sin(tilt) (0.04 rad, ~50 px at 50 mm, while following at 0.13 rad of roll): for
    it the target is the one whose subtraction holds the camera exactly at the command
    (:func:`geometry.servo_mount_target`), from the newest vehicle attitude."""
    plain = (0.0, command.pitch_rad, command.yaw_rad)
    if (
        not servo_mount
        or attitude is None
        or not (0.0 <= now_s - attitude.received_s <= SERVO_MOUNT_ATTITUDE_MAX_AGE_S)
    ):
        return plain
    vehicle = (attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad)
    if not all(math.isfinite(v) for v in vehicle):
        return plain
    target = geometry.servo_mount_target(command.pitch_rad, command.yaw_rad, vehicle)
    return target if all(math.isfinite(v) for v in target) else plain


class GimbalReportFrame(enum.Enum):
    """How a GIMBAL_DEVICE_ATTITUDE_STATUS quaternion is to be read.

    ``PROTOCOL``: as gimbal protocol v2 says (roll and pitch relative to the horizon, yaw
    in the earth or vehicle frame by the flags): brushless gimbals, PX4's gimbal manager
    without stabilisation. ``BODY``: body-frame mount angles whatever the flags say:
    ArduPilot's servo mount (MNTx_TYPE 1) fills the quaternion with the servo angles it
    demands (earth-frame target minus the vehicle's lean) yet sends flags ROLL_LOCK |
    PITCH_LOCK | YAW_IN_VEHICLE_FRAME; PX4's AUX output with MNT_DO_STAB does the same.
    """

    PROTOCOL = "protocol"
    BODY = "body"


def gimbal_attitude_from_status(
    received_s: float,
    device_id: int,
    q_wxyz: Sequence[float],
    flags: int,
    vehicle_yaw_rad: float | None,
    frame: GimbalReportFrame = GimbalReportFrame.PROTOCOL,
    vehicle_rpy_rad: tuple[float, float, float] | None = None,
) -> GimbalAttitude | None:
    """GIMBAL_DEVICE_ATTITUDE_STATUS (quaternion + flags) as earth-frame camera angles.

    With ``frame`` BODY the quaternion is composed with the vehicle's attitude
    (``vehicle_rpy_rad``; None until an attitude arrived, and then no attitude is
    returned rather than a wrong one).
    """
    q = list(q_wxyz)
    if len(q) != 4 or not all(math.isfinite(v) for v in q):
        return None
    roll, pitch, yaw = euler_from_quaternion(q)
    if frame is GimbalReportFrame.BODY:
        if vehicle_rpy_rad is None:
            return None
        roll_e, pitch_e, yaw_e = compose_body_mount(vehicle_rpy_rad, (roll, pitch, yaw))
        return GimbalAttitude(
            received_s=received_s,
            gimbal_device_id=device_id,
            roll_rad=roll_e,
            pitch_rad=pitch_e,
            yaw_earth_rad=wrap_pi(yaw_e),
            yaw_body_rad=wrap_pi(yaw_e - vehicle_rpy_rad[2]),
            yaw_in_earth_frame=False,
            flags=flags,
        )
    if flags & GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
        earth = True
    elif flags & GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
        earth = False
    else:
        # Devices older than the frame flags: yaw lock means an earth-frame yaw.
        earth = bool(flags & GIMBAL_DEVICE_FLAGS_YAW_LOCK)
    if earth:
        yaw_earth: float | None = yaw
        yaw_body = None if vehicle_yaw_rad is None else wrap_pi(yaw - vehicle_yaw_rad)
    else:
        yaw_body = yaw
        yaw_earth = None if vehicle_yaw_rad is None else wrap_pi(yaw + vehicle_yaw_rad)
    return GimbalAttitude(
        received_s=received_s,
        gimbal_device_id=device_id,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_earth_rad=yaw_earth,
        yaw_body_rad=yaw_body,
        yaw_in_earth_frame=earth,
        flags=flags,
    )


def check_setpoint(setpoint: VehicleSetpoint) -> tuple[Vec3, Vec3, Vec3, float]:
    """Validated (position, velocity, acceleration, yaw) of a setpoint."""
    what = "vehicle setpoint"
    pos = vec3(what, "position_ned_m", setpoint.position_ned_m)
    vel = vec3(what, "velocity_ned_m_s", setpoint.velocity_ned_m_s)
    acc = vec3(what, "acceleration_ned_m_s2", setpoint.acceleration_ned_m_s2)
    require_finite(what, yaw_rad=setpoint.yaw_rad)
    return pos, vel, acc, float(setpoint.yaw_rad)


def check_gimbal_command(command: GimbalCommand) -> None:
    require_finite(
        "gimbal command",
        pitch_rad=command.pitch_rad,
        yaw_rad=command.yaw_rad,
        pitch_rate_rad_s=command.pitch_rate_rad_s,
        yaw_rate_rad_s=command.yaw_rate_rad_s,
    )


def check_lens(focal_length_mm: float, focus_distance_m: float) -> None:
    require_finite(
        "camera zoom/focus", focal_length_mm=focal_length_mm, focus_distance_m=focus_distance_m
    )
    if focal_length_mm <= 0.0 or focus_distance_m <= 0.0:
        raise NonFiniteValueError(
            f"camera zoom/focus: focal_length_mm={focal_length_mm} and "
            f"focus_distance_m={focus_distance_m} must be > 0; not sent"
        )


# ----------------------------------------------------------------------- interface
class VehicleLink(abc.ABC):
    """One connection to one autopilot (and its gimbal and camera components).

    Lifecycle: ``await link.start()`` (or ``async with``), then ``await link.close()``,
    which cancels every task the link owns. All methods must be called from the event
    loop that started the link.
    """

    def __init__(self, settings: LinkSettings, clock: Clock = time.monotonic) -> None:
        self.settings = settings
        self._clock = clock
        self._subscribers: set[asyncio.Event] = set()
        # The state both backends keep: the telemetry snapshot and the counters.
        self._t = VehicleTelemetry(now_s=clock())
        self._counts: dict[str, int] = {f.name: 0 for f in dataclasses.fields(LinkCounters)}

    # lifecycle ---------------------------------------------------------------
    @abc.abstractmethod
    async def start(self) -> None:
        """Open the transport and start the link's own tasks; does not wait for the vehicle."""

    @abc.abstractmethod
    async def close(self) -> None:
        """Cancel every owned task and close the transport; idempotent."""

    async def __aenter__(self) -> VehicleLink:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.close()

    # telemetry ---------------------------------------------------------------
    @property
    def telemetry(self) -> VehicleTelemetry:
        """The latest snapshot, stamped with the clock's now."""
        return dataclasses.replace(self._t, now_s=self._clock())

    @property
    def counters(self) -> LinkCounters:
        return LinkCounters(**self._counts)

    @property
    def _flavour(self) -> AutopilotFlavour:
        return self._t.autopilot or self.settings.autopilot

    def _set(self, **changes: object) -> None:
        self._t = dataclasses.replace(self._t, **changes)  # type: ignore[arg-type]

    @property
    def link_alive(self) -> bool:
        """True while the autopilot's HEARTBEAT is younger than ``heartbeat_timeout_s``."""
        return self.telemetry.heartbeat_age_s <= self.settings.heartbeat_timeout_s

    def _notify(self) -> None:
        """Wake every ``telemetry_updates`` iterator (called by implementations)."""
        for event in self._subscribers:
            event.set()

    async def telemetry_updates(self) -> AsyncGenerator[VehicleTelemetry, None]:
        """Yield a snapshot after every change (link loss included); skips to the latest."""
        event = asyncio.Event()
        self._subscribers.add(event)
        try:
            while True:
                await event.wait()
                event.clear()
                yield self.telemetry
        finally:
            self._subscribers.discard(event)

    async def wait_for(
        self, predicate: Callable[[VehicleTelemetry], bool], timeout_s: float
    ) -> VehicleTelemetry:
        """Wait until ``predicate(telemetry)`` holds; ``TimeoutError`` after ``timeout_s``."""
        snapshot = self.telemetry
        if predicate(snapshot):
            return snapshot

        async def watch() -> VehicleTelemetry:
            updates = self.telemetry_updates()
            try:
                async for t in updates:
                    if predicate(t):
                        return t
            finally:
                await updates.aclose()
            raise LinkClosedError("telemetry stream ended")

        return await asyncio.wait_for(watch(), timeout_s)

    # domain verbs ------------------------------------------------------------
    @abc.abstractmethod
    async def send_heartbeat(self) -> None:
        """One onboard-controller HEARTBEAT (the link also sends them at 1 Hz itself)."""

    @abc.abstractmethod
    async def send_setpoint(self, setpoint: VehicleSetpoint, include_yaw: bool = True) -> None:
        """Position + velocity + acceleration (+ yaw) target in local NED; yaw rate ignored.

        Raises :class:`NonFiniteValueError` before sending if any value is not finite.
        """

    @abc.abstractmethod
    async def take_gimbal_control(self) -> CommandResult:
        """Become the gimbal manager's primary controller."""

    @abc.abstractmethod
    async def release_gimbal_control(self) -> CommandResult:
        """Give up primary control of the gimbal (if held)."""

    @abc.abstractmethod
    async def set_gimbal(self, command: GimbalCommand) -> None:
        """Steer the camera to an earth-frame pitch/yaw with feed-forward rates."""

    @abc.abstractmethod
    async def set_camera_zoom_focus(
        self, focal_length_mm: float, focus_distance_m: float
    ) -> CameraResult:
        """Zoom to a focal length and focus at a distance on the MAVLink camera."""

    @abc.abstractmethod
    async def command(
        self,
        command_id: int,
        params: Sequence[float] = (),
        target_component: int | None = None,
    ) -> CommandResult:
        """COMMAND_LONG with retries; the final COMMAND_ACK as a result.

        Raises :class:`CommandTimeoutError` when no ack arrives after every retry.
        """

    @abc.abstractmethod
    async def arm(self) -> CommandResult: ...

    @abc.abstractmethod
    async def disarm(self) -> CommandResult: ...

    @abc.abstractmethod
    async def set_guided_mode(self) -> CommandResult:
        """ArduPilot GUIDED or PX4 OFFBOARD.

        PX4 accepts OFFBOARD only while setpoints already stream (for about a second):
        the caller must stream ``send_setpoint`` first and keep streaming.
        """

    @abc.abstractmethod
    async def takeoff(self, altitude_m: float) -> CommandResult:
        """Take off to ``altitude_m`` above home (ArduPilot: in GUIDED, armed)."""

    @abc.abstractmethod
    async def land(self) -> CommandResult:
        """Switch to the autopilot's land mode (lands where it is)."""

    async def read_parameter(self, name: str, timeout_s: float | None = None) -> float:
        """One autopilot parameter's value; backends that cannot read them raise
        :class:`BackendUnavailableError`."""
        raise BackendUnavailableError(f"parameter {name}: this backend cannot read parameters")

    def _bump(self, name: str, by: int = 1) -> None:
        """Add ``by`` to the counter ``name`` (see :class:`LinkCounters`)."""
        self._counts[name] += by

    def _checked(self, check: Callable[[], _T]) -> _T:
        """Run an outgoing-value check; a refusal is counted before it propagates."""
        try:
            return check()
        except NonFiniteValueError:
            self._bump("refused_non_finite")
            raise

    def _require_flight_commands(self, verb: str) -> None:
        if not self.settings.allow_flight_commands:
            raise FlightCommandsNotAllowedError(
                f"{verb}: refused, settings.allow_flight_commands is false"
            )


BACKENDS: tuple[str, ...] = ("pymavlink", "mavsdk")


def open_vehicle_link(
    backend: str, settings: LinkSettings, clock: Clock = time.monotonic
) -> VehicleLink:
    """Build (not start) the link implementation named ``backend``.

    Imports the backend lazily so that a missing optional dependency only matters to the
    backend that needs it.
    """
    if backend == "pymavlink":
        from cinepilot.adapters.mavlink_link import MavlinkLink

        return MavlinkLink(settings, clock)
    if backend == "mavsdk":
        from cinepilot.adapters.mavsdk_link import MavsdkLink

        return MavsdkLink(settings, clock)
    raise UnknownBackendError(f"vehicle backend {backend!r}: choose one of {', '.join(BACKENDS)}")


__all__ = [
    "BACKENDS",
    "GUIDED_LIMIT_PARAMETERS",
    "ArmingReadiness",
    "AttitudeEuler",
    "AutopilotFlavour",
    "BackendUnavailableError",
    "CameraInformation",
    "CameraResult",
    "CameraSettings",
    "CommandParamsError",
    "CommandResult",
    "CommandTimeoutError",
    "EkfStatus",
    "FlightCommandsNotAllowedError",
    "FlightMode",
    "GeoPoint",
    "GimbalAttitude",
    "GimbalManagerInformation",
    "GimbalManagerStatus",
    "GimbalReportFrame",
    "GlobalPosition",
    "HeardComponent",
    "LandedState",
    "LinkClosedError",
    "LinkCounters",
    "LinkSettings",
    "LinkSettingsError",
    "LocalPositionNed",
    "MissingTelemetryError",
    "NonFiniteValueError",
    "SigningKeyError",
    "SigningKeyFormatError",
    "SigningKeyPermissionError",
    "SigningNotSupportedError",
    "SysStatus",
    "UnknownBackendError",
    "VehicleLink",
    "VehicleLinkError",
    "VehicleTelemetry",
    "arming_readiness",
    "compose_body_mount",
    "decode_flight_mode",
    "identity_problem",
    "limits_beyond_vehicle",
    "load_signing_key",
    "open_vehicle_link",
]
