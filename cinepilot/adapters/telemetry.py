"""What the link knows about the vehicle: frozen telemetry records and one snapshot.

Frames and units are in the names: positions and velocities in the autopilot's local NED
frame, angles in radians, yaw clockwise from north, ``*_s`` stamps on the link's monotonic
clock. Nothing here talks to a wire; the backends fill these records in.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

Vec3 = tuple[float, float, float]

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


class AutopilotFlavour(enum.Enum):
    """The firmware family; :mod:`cinepilot.adapters.autopilot` holds each one's rules."""

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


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
    """Two per zoom + focus request: one command each."""
    commands_sent: int = 0
    """COMMAND_LONG transmissions, retries included."""
    command_timeouts: int = 0
    """Commands given up after every retry went without a COMMAND_ACK."""
    refused_non_finite: int = 0
    """Outgoing requests refused before sending: a NaN or infinite value in them."""
    messages_received: int = 0
    acks_received: int = 0
    """COMMAND_ACKs addressed to this client (others on a shared link are not counted)."""
    link_losses: int = 0
    """Times the heartbeat timeout turned a live link into a lost one."""
    stream_requests: int = 0
    """Message-rate requests sent, one per component asked."""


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
