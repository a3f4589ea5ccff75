"""The cinepilot config file (TOML), as validated, immutable pydantic models.

One file describes one vehicle: the MAVLink link, Zenoh, the camera and lens, the MPC,
the safety limits, the targets, the tracker and the shot script. Every key carries its
unit in its name or in its doc comment; unknown keys are errors. Load files with
:func:`cinepilot.config.loader.load_config`; the models' methods build the program's own
frozen dataclasses (:class:`~cinepilot.control.settings.MpcSettings`,
:class:`~cinepilot.core.camera.CameraModel`, :class:`~cinepilot.shots.script.ShotScript`),
so no raw dict travels past the loader.

Checks that involve one table live on its model; checks across tables (shots against
targets, the timeline, MPC slots against the script) in :mod:`cinepilot.config.semantic`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    Field,
    StrictBool,
    StrictInt,
    StrictStr,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from cinepilot.config.errors import SEMANTIC_ERROR_TYPE, ConfigError, ConfigIssue
from cinepilot.config.ground import ConsoleConfig, FoxgloveConfig
from cinepilot.config.shots_model import ShotsConfig
from cinepilot.config.types import (
    Identifier,
    NonNegativeReal,
    PositiveReal,
    Real,
    Section,
    Weight,
)
from cinepilot.control.settings import (
    Bounds,
    LensLimits,
    MpcSettings,
    RegularisationWeights,
    SafetyLimits,
)
from cinepilot.core.camera import CameraModel, CameraModelError
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.shots.script import ShotScript, tracked_point_names
from cinepilot.shots.targets import BodyPoint, TargetGeometry

#: pymavlink-style network endpoints: ``udpin:127.0.0.1:14550``, ``tcp:10.0.0.2:5760``.
_NETWORK_CONNECTION = re.compile(r"^(udpin|udpout|udp|udpbcast|tcp|tcpin):([^:\s]+):(\d{1,5})$")
#: Serial devices: ``/dev/ttyAMA0``, ``/dev/serial/by-id/...``, ``COM3``.
_SERIAL_CONNECTION = re.compile(r"^(/dev/\S+|COM\d+)$")
#: pymavlink connection kind -> MAVSDK URL scheme (pymavlink ``udp`` and ``tcp`` listen and
#: dial respectively, which are MAVSDK's ``udpin`` and ``tcpout``).
_MAVSDK_SCHEME = {
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcp": "tcpout",
    "tcpin": "tcpin",
}
#: Zenoh locators: ``tcp/127.0.0.1:7447``, ``udp/[::1]:7447``, ``unixsock-stream/path``.
_ZENOH_ENDPOINT = re.compile(
    r"^(tcp|udp|tls|quic|ws)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})(#.*)?$"
)
_ZENOH_UNIX = re.compile(r"^unixsock-stream/\S+$")
_KEY_PREFIX = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")

# Defaults come from the controller's and camera's own dataclasses: one source of truth.
_MPC = MpcSettings()
_REG = RegularisationWeights()
_LENS = LensLimits()
_SAFETY = SafetyLimits()
_CAMERA = CameraModel()
_TRACKER = TrackerSettings()


def _resolve_file(value: Path | None, info: ValidationInfo, what: str) -> Path | None:
    """Resolve a path against the config file's folder and, when asked, require it exists."""
    if value is None:
        return None
    context = info.context or {}
    base = context.get("base_dir")
    path = value.expanduser()
    if not path.is_absolute() and base is not None:
        path = Path(base) / path
    if context.get("check_files", False) and not path.is_file():
        raise ValueError(f"{what} {str(path)!r} does not exist or is not a file")
    return path


class VehicleConfig(Section):
    """The vehicle and its MAVLink link."""

    name: Identifier
    """The vehicle's name: the default Zenoh key prefix is cinepilot/<name>."""
    backend: Literal["pymavlink", "mavsdk"] = "pymavlink"
    """MAVLink library: 'pymavlink' (default) or 'mavsdk'."""
    connection: StrictStr
    """Link, pymavlink syntax: 'udpin:127.0.0.1:14550', 'tcp:HOST:PORT' or '/dev/ttyAMA0'."""
    baud_rate: StrictInt = Field(default=921600, ge=1200, le=12_000_000)
    """Serial baud rate, bit/s (serial connections only)."""
    autopilot: Literal["ardupilot", "px4"]
    """Autopilot flavour: 'ardupilot' (guided mode GUIDED) or 'px4' (OFFBOARD)."""
    target_system_id: StrictInt = Field(default=1, ge=1, le=255)
    """MAVLink system id of the autopilot."""
    target_component_id: StrictInt = Field(default=1, ge=1, le=255)
    """MAVLink component id of the autopilot (1: MAV_COMP_ID_AUTOPILOT1)."""
    system_id: StrictInt = Field(default=1, ge=1, le=255)
    """cinepilot's own MAVLink system id (normally the vehicle's)."""
    component_id: StrictInt = Field(default=191, ge=1, le=255)
    """cinepilot's own component id (191: MAV_COMP_ID_ONBOARD_COMPUTER)."""
    signing_key_file: Path | None = None
    """MAVLink 2 signing key (32 bytes), relative to this file; omitted: no signing."""
    allow_arming: StrictBool = False
    """May cinepilot arm the vehicle? Only the simulator should."""
    allow_takeoff: StrictBool = False
    """May cinepilot take off? Only the simulator should."""
    allow_mode_change: StrictBool = False
    """May cinepilot switch into the guided mode? Normally the pilot does."""
    takeoff_altitude_m: PositiveReal = Field(default=5.0, le=120.0)
    """Takeoff altitude above home, metres (used only when allow_takeoff)."""
    arming_wait_s: PositiveReal = Field(default=180.0, le=3600.0)
    """How long autostart waits, seconds, for the vehicle to be ready to arm (EKF position,
    pre-arm checks) before it gives up and says what was missing (used only when
    allow_arming)."""
    drag_1_s: NonNegativeReal = Field(default=0.0, le=5.0)
    """The airframe's linear horizontal drag per unit mass, 1/s (drag force over mass and
    airspeed). The acceleration feed-forward of every setpoint adds drag x the planned
    horizontal velocity, so the vehicle flies the planned velocity instead of lagging it
    until the autopilot's velocity integrator has taken the drag up. 0 (default): none;
    PX4 SITL's SIH airframe: 1 (SIH_KDV / SIH_MASS, what `cinepilot sim --autopilot
    px4-sitl` sets)."""
    gimbal_report_frame: Literal["auto", "protocol", "body"] = "auto"
    """How GIMBAL_DEVICE_ATTITUDE_STATUS is read: 'auto' (from the mount's parameters where
    the autopilot drives the mount itself: ArduPilot's servo mount reports body-frame servo
    angles), 'protocol' (gimbal protocol v2 frames) or 'body'."""

    @field_validator("connection")
    @classmethod
    def _connection(cls, v: str, info: ValidationInfo) -> str:
        network = _NETWORK_CONNECTION.match(v)
        if network is None and _SERIAL_CONNECTION.match(v) is None:
            raise ValueError(
                "not a MAVLink connection; write 'udpin:127.0.0.1:14550', "
                "'udpout:HOST:PORT', 'tcp:HOST:PORT' or a serial device like '/dev/ttyAMA0'"
            )
        if network is not None:
            if not 1 <= int(network.group(3)) <= 65535:
                raise ValueError("port must be in 1..65535")
            if info.data.get("backend") == "mavsdk" and network.group(1) not in _MAVSDK_SCHEME:
                raise ValueError(f"MAVSDK has no {network.group(1)!r} connections; use udpin")
        return v

    @field_validator("signing_key_file")
    @classmethod
    def _signing_key(cls, v: Path | None, info: ValidationInfo) -> Path | None:
        return _resolve_file(v, info, "signing key file")

    @property
    def is_serial(self) -> bool:
        return _SERIAL_CONNECTION.match(self.connection) is not None

    def mavsdk_address(self) -> str:
        """The connection as a MAVSDK URL (``udpin://127.0.0.1:14550``, ``serial://...``)."""
        if self.is_serial:
            return f"serial://{self.connection}:{self.baud_rate}"
        match = _NETWORK_CONNECTION.match(self.connection)
        if match is None:  # excluded by validation; keeps the types honest
            issue = ConfigIssue("vehicle.connection", repr(self.connection), "not a network link")
            raise ConfigError([issue])
        kind, host, port = match.groups()
        return f"{_MAVSDK_SCHEME[kind]}://{host}:{port}"


def _check_endpoint(v: str) -> str:
    m = _ZENOH_ENDPOINT.match(v)
    if m is None and _ZENOH_UNIX.match(v) is None:
        raise ValueError(f"{v!r} is not a Zenoh endpoint; write e.g. 'tcp/127.0.0.1:7447'")
    if m is not None and not 1 <= int(m.group(3)) <= 65535:
        raise ValueError(f"port of {v!r} must be in 1..65535")
    return v


class ZenohConfig(Section):
    """The Zenoh session: either a Zenoh config file or explicit endpoints."""

    mode: Literal["peer", "client"] = "peer"
    """Zenoh session mode; 'client' needs a router in connect."""
    config_file: Path | None = None
    """A Zenoh JSON5 config file, relative to this file; excludes listen and connect."""
    listen: tuple[StrictStr, ...] = ()
    """Endpoints to listen on, e.g. ['tcp/127.0.0.1:7447']."""
    connect: tuple[StrictStr, ...] = ()
    """Endpoints to connect to, e.g. ['tcp/192.168.1.10:7447']."""
    key_prefix: StrictStr | None = None
    """Prefix of every key, e.g. 'cinepilot/drone1'; default: cinepilot/<vehicle.name>."""
    multicast_scouting: StrictBool = False
    """Discover peers by UDP multicast; off by default (explicit endpoints only)."""

    @field_validator("config_file")
    @classmethod
    def _config_file(cls, v: Path | None, info: ValidationInfo) -> Path | None:
        return _resolve_file(v, info, "Zenoh config file")

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: tuple[str, ...], info: ValidationInfo) -> tuple[str, ...]:
        for endpoint in v:
            _check_endpoint(endpoint)
        if v and info.data.get("config_file") is not None:
            raise ValueError(
                "give either config_file or listen/connect endpoints, not both: "
                "the Zenoh config file already says where to listen and connect"
            )
        if info.field_name == "connect" and not v and info.data.get("mode") == "client":
            raise ValueError("a Zenoh client must connect to a router: list it here")
        return v

    @field_validator("key_prefix")
    @classmethod
    def _key_prefix(cls, v: str | None) -> str | None:
        if v is not None and _KEY_PREFIX.match(v) is None:
            raise ValueError(
                "a key prefix is '/'-separated words of letters, digits, '_' or '-', "
                "without wildcards or leading/trailing '/', e.g. 'cinepilot/drone1'"
            )
        return v


class CameraConfig(Section):
    """The image sensor (paper Table II, as SPEC section 2 corrects it)."""

    width_px: StrictInt = Field(default=_CAMERA.width_px, ge=16, le=16384)
    """Image width, pixels."""
    height_px: StrictInt = Field(default=_CAMERA.height_px, ge=16, le=16384)
    """Image height, pixels."""
    sensor_width_mm: PositiveReal = Field(default=_CAMERA.sensor_width_mm, le=100.0)
    """Sensor width, millimetres."""
    sensor_height_mm: PositiveReal = Field(default=_CAMERA.sensor_height_mm, le=100.0)
    """Sensor height, millimetres."""
    coc_mm: PositiveReal = Field(default=_CAMERA.coc_mm, le=0.2)
    """Circle of confusion, millimetres."""

    @field_validator("sensor_height_mm")
    @classmethod
    def _square_pixels(cls, v: float, info: ValidationInfo) -> float:
        d = info.data
        if {"width_px", "height_px", "sensor_width_mm"} <= d.keys():
            try:
                CameraModel(d["width_px"], d["height_px"], d["sensor_width_mm"], v)
            except CameraModelError as exc:
                raise ValueError(str(exc)) from None
        return v

    def camera_model(self) -> CameraModel:
        return CameraModel(
            width_px=self.width_px,
            height_px=self.height_px,
            sensor_width_mm=self.sensor_width_mm,
            sensor_height_mm=self.sensor_height_mm,
            coc_mm=self.coc_mm,
        )


def _check_range(v: tuple[float, float], unit: str) -> tuple[float, float]:
    low, high = v
    if low > high:
        raise ValueError(
            f"range inverted: write [minimum, maximum], i.e. [{high:g}, {low:g}] {unit}"
        )
    return v


class LensConfig(Section):
    """Lens ranges, rate limits, and who drives the lens."""

    focal_length_range_mm: tuple[PositiveReal, PositiveReal] = (
        _LENS.focal_length_mm.low,
        _LENS.focal_length_mm.high,
    )
    """[min, max] focal length, millimetres."""
    focus_distance_range_m: tuple[PositiveReal, PositiveReal] = (
        _LENS.focus_distance_m.low,
        _LENS.focus_distance_m.high,
    )
    """[min, max] focus distance, metres."""
    f_number_range: tuple[PositiveReal, PositiveReal] = (_LENS.f_number.low, _LENS.f_number.high)
    """[min, max] aperture, f-number (dimensionless)."""
    max_focal_rate_mm_s: PositiveReal = _LENS.focal_rate_mm_s
    """Fastest zoom, millimetres of focal length per second."""
    max_focus_rate_m_s: PositiveReal = _LENS.focus_rate_m_s
    """Fastest focus pull, metres of focus distance per second."""
    max_f_number_rate_1_s: PositiveReal = _LENS.f_number_rate_1_s
    """Fastest iris change, f-number units per second."""
    backend: Literal["zenoh", "mavlink_camera", "none"] = "zenoh"
    """Who drives the lens: 'zenoh' (lens controller), 'mavlink_camera' (zoom and focus by
    MAVLink camera protocol, iris over Zenoh) or 'none' (a fixed lens: pin every range)."""

    @field_validator("focal_length_range_mm")
    @classmethod
    def _focal_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        return _check_range(v, "mm")

    @field_validator("focus_distance_range_m")
    @classmethod
    def _focus_range(cls, v: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
        _check_range(v, "m")
        focal = info.data.get("focal_length_range_mm")
        if focal is not None and v[0] * 1000.0 <= focal[1]:
            raise ValueError(
                f"the closest focus ({v[0]} m) must exceed the longest focal length "
                f"({focal[1]} mm): the thin-lens model cannot focus closer than f"
            )
        return v

    @field_validator("f_number_range")
    @classmethod
    def _aperture_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        return _check_range(v, "")

    @field_validator("backend")
    @classmethod
    def _fixed_lens(cls, v: str, info: ValidationInfo) -> str:
        if v != "none":
            return v
        loose = [
            name
            for name in ("focal_length_range_mm", "focus_distance_range_m", "f_number_range")
            if name in info.data and info.data[name][0] != info.data[name][1]
        ]
        if loose:
            raise ValueError(
                "backend 'none' means nothing drives the lens, so it cannot change: pin "
                f"{', '.join(loose)} to [value, value] (e.g. focal_length_range_mm = [35, 35])"
            )
        return v

    def lens_limits(self) -> LensLimits:
        return LensLimits(
            focal_length_mm=Bounds(*self.focal_length_range_mm),
            focus_distance_m=Bounds(*self.focus_distance_range_m),
            f_number=Bounds(*self.f_number_range),
            focal_rate_mm_s=self.max_focal_rate_mm_s,
            focus_rate_m_s=self.max_focus_rate_m_s,
            f_number_rate_1_s=self.max_f_number_rate_1_s,
        )


class RegularisationConfig(Section):
    """Small quadratic penalties on the inputs (dimensionless weights) and the camera roll."""

    acceleration: Weight = _REG.acceleration
    """Weight on the drone acceleration, per (m/s^2)^2."""
    gimbal_rate: Weight = _REG.gimbal_rate
    """Weight on the gimbal angular rate, per (rad/s)^2."""
    focal_rate: Weight = _REG.focal_rate
    """Weight on the zoom rate, per (mm/s)^2."""
    focus_rate: Weight = _REG.focus_rate
    """Weight on the focus rate, per (m/s)^2."""
    f_number_rate: Weight = _REG.f_number_rate
    """Weight on the iris rate, per (1/s)^2."""
    camera_roll: Weight = _REG.camera_roll
    """Weight on the camera roll (keeps the horizon level), per sin(roll)^2."""
    velocity_match: Weight = _REG.velocity_match
    """Weight on the camera's velocity relative to the framed targets' mean velocity, per
    (m/s)^2 at every step of the horizon: damps the overshoot of a short horizon (plans
    at the acceleration limit). 0: the paper's cost."""


class MpcConfig(Section):
    """How the MPC problem is transcribed and solved (defaults: the controller's own)."""

    dt_s: PositiveReal = Field(default=_MPC.dt_s, ge=0.01, le=2.0)
    """Step length of the horizon and period of the control loop, seconds (paper: 0.3)."""
    horizon_steps: StrictInt = Field(default=_MPC.horizon, ge=1, le=100)
    """Number of steps N of the horizon (paper: 5)."""
    solver: Literal["fatrop", "ipopt"] = _MPC.solver
    """NLP solver: 'fatrop' (fast, structure-exploiting) or 'ipopt' (the paper's)."""
    time_budget_s: PositiveReal = _MPC.time_budget_s
    """Wall time a solve may take, seconds; at most dt_s."""
    max_iterations: StrictInt = Field(default=_MPC.max_iterations, ge=1, le=10_000)
    """Solver iteration limit of a warm-started solve."""
    max_iterations_cold: StrictInt = Field(default=_MPC.max_iterations_cold, ge=1, le=100_000)
    """Iteration limit of the first solve, which has no previous solution to start from."""
    tolerance: PositiveReal = Field(default=_MPC.tolerance, le=0.1)
    """Solver convergence tolerance (dimensionless)."""
    barrier_init: PositiveReal = Field(default=_MPC.barrier_init, le=1000.0)
    """Initial barrier parameter of the interior-point solvers (dimensionless)."""
    compiled: StrictBool = _MPC.compiled
    """Generate the problem's functions as C, compile them once with the system compiler
    and cache the library ($XDG_CACHE_HOME/cinepilot, the unit's CacheDirectory=); without
    a compiler the interpreted functions are used (said once at start)."""
    mode: Literal["full", "rti"] = _MPC.mode
    """'rti' (default): real-time iteration, rti_iterations Gauss-Newton steps per tick
    from the shifted previous plan (a cold start: from a hover), on to the first feasible
    iterate (at most three times as many, then once more from braking), the full solve
    where none is feasible. 'full': solve to convergence every tick."""
    rti_iterations: StrictInt = Field(default=_MPC.rti_iterations, ge=1, le=50)
    """Solver iterations per tick in the 'rti' mode (2: as good on the shot as 3 and
    more, measured on the whole script; 1 is not)."""
    rotation_norm_smoothing: PositiveReal = Field(default=_MPC.rotation_norm_smoothing, le=1.0)
    """Pseudo-Huber smoothing of the rotation error norm (dimensionless)."""
    image_huber_px: NonNegativeReal = Field(default=_MPC.image_huber_px or 0.0, le=10_000.0)
    """Pseudo-Huber scale of the image error, pixels: quadratic (as the paper) within it,
    linear beyond, so a point far from its place pulls with a bounded force; 0: the
    paper's quadratic everywhere."""
    max_points_per_target: StrictInt | None = Field(default=None, ge=1, le=16)
    """Image-point slots per target; default: the most the shot script uses. Raise it to
    accept run-time scripts that frame more points."""
    regularisation: RegularisationConfig = Field(default_factory=RegularisationConfig)
    """Input and roll penalties."""
    solver_nice: StrictInt = Field(default=-5, ge=-20, le=19)
    """Scheduling priority (nice value) of the solver process: -5 (default) runs a solve
    ahead of the rest of the companion computer (perception, a simulated autopilot) when
    both want the CPU; 0: as everything else. A value below the inherited one needs
    CAP_SYS_NICE or RLIMIT_NICE (the systemd unit starts the service at Nice=-5); where
    it is not permitted the solver keeps its inherited priority and says so once."""

    @field_validator("time_budget_s")
    @classmethod
    def _budget(cls, v: float, info: ValidationInfo) -> float:
        dt = info.data.get("dt_s")
        if dt is not None and v > dt:
            raise ValueError(f"must not exceed dt_s ({dt} s): a solve must end within its cycle")
        return v


class SafetyConfig(Section):
    """Limits every plan and every setpoint respects."""

    max_speed_m_s: PositiveReal = Field(default=_SAFETY.max_speed_m_s, le=30.0)
    """Fastest drone speed, m/s."""
    max_acceleration_m_s2: PositiveReal = Field(default=_SAFETY.max_acceleration_m_s2, le=20.0)
    """Largest horizontal drone acceleration (its norm, which sets the tilt), m/s^2."""
    max_gimbal_rate_rad_s: PositiveReal = Field(default=_SAFETY.max_gimbal_rate_rad_s, le=10.0)
    """Fastest gimbal rotation, rad/s."""
    gimbal_pitch_min_rad: Real = Field(
        default=_SAFETY.gimbal_pitch_rad.low, ge=-math.pi / 2, le=math.pi / 2
    )
    """Lowest camera pitch, rad (negative: looking down)."""
    gimbal_pitch_max_rad: Real = Field(
        default=_SAFETY.gimbal_pitch_rad.high, ge=-math.pi / 2, le=math.pi / 2
    )
    """Highest camera pitch, rad."""
    max_camera_roll_rad: NonNegativeReal = Field(
        default=_SAFETY.max_camera_roll_rad, le=math.pi / 4
    )
    """Largest camera roll, rad."""
    min_target_distance_m: PositiveReal = Field(
        default=_SAFETY.min_target_distance_m, ge=0.5, le=100.0
    )
    """Closest the camera may come to any target, metres."""
    altitude_floor_m: NonNegativeReal = Field(default=_SAFETY.altitude_m.low, le=120.0)
    """Lowest altitude above home, metres."""
    altitude_ceiling_m: PositiveReal = Field(default=_SAFETY.altitude_m.high, le=120.0)
    """Highest altitude above home, metres (120 m is the usual legal limit)."""
    geofence_radius_m: PositiveReal = Field(default=_SAFETY.geofence_radius_m, le=5000.0)
    """Farthest horizontal distance from home, metres."""
    max_vertical_acceleration_m_s2: PositiveReal | None = Field(default=None, le=20.0)
    """Largest vertical acceleration, m/s^2 (default: max_acceleration_m_s2). Keep it within
    the autopilot's own guided limit (ArduPilot WPNAV_ACCEL_Z, PX4 MPC_ACC_UP_MAX): the
    daemon says at start when the config asks for more than the vehicle will do."""
    max_climb_rate_m_s: PositiveReal | None = Field(default=None, le=30.0)
    """Fastest climb, m/s (default: max_speed_m_s; ArduPilot WPNAV_SPEED_UP, PX4
    MPC_Z_VEL_MAX_UP)."""
    max_descent_rate_m_s: PositiveReal | None = Field(default=None, le=30.0)
    """Fastest descent, m/s (default: max_speed_m_s; ArduPilot WPNAV_SPEED_DN, PX4
    MPC_Z_VEL_MAX_DN)."""

    @field_validator("gimbal_pitch_max_rad")
    @classmethod
    def _pitch(cls, v: float, info: ValidationInfo) -> float:
        low = info.data.get("gimbal_pitch_min_rad")
        if low is not None and v <= low:
            raise ValueError(f"must exceed gimbal_pitch_min_rad ({low})")
        return v

    @field_validator("altitude_ceiling_m")
    @classmethod
    def _ceiling(cls, v: float, info: ValidationInfo) -> float:
        floor = info.data.get("altitude_floor_m")
        if floor is not None and v <= floor:
            raise ValueError(f"must exceed altitude_floor_m ({floor} m)")
        return v

    @field_validator("geofence_radius_m")
    @classmethod
    def _fence(cls, v: float, info: ValidationInfo) -> float:
        near = info.data.get("min_target_distance_m")
        if near is not None and v <= near:
            raise ValueError(f"must exceed min_target_distance_m ({near} m)")
        return v

    def safety_limits(self) -> SafetyLimits:
        return SafetyLimits(
            max_speed_m_s=self.max_speed_m_s,
            max_acceleration_m_s2=self.max_acceleration_m_s2,
            max_gimbal_rate_rad_s=self.max_gimbal_rate_rad_s,
            gimbal_pitch_rad=Bounds(self.gimbal_pitch_min_rad, self.gimbal_pitch_max_rad),
            max_camera_roll_rad=self.max_camera_roll_rad,
            min_target_distance_m=self.min_target_distance_m,
            altitude_m=Bounds(self.altitude_floor_m, self.altitude_ceiling_m),
            geofence_radius_m=self.geofence_radius_m,
            max_vertical_acceleration_m_s2=self.max_vertical_acceleration_m_s2,
            max_climb_rate_m_s=self.max_climb_rate_m_s,
            max_descent_rate_m_s=self.max_descent_rate_m_s,
        )


class TargetConfig(Section):
    """A target the camera films (a person or an object)."""

    id: Identifier
    """The target's id, as perception publishes it on targets/<id>."""
    kind: Literal["person", "object"] = "person"
    """'person' also gets the standard body points (eyes, chin, shoulders, ...)."""
    height_m: PositiveReal = Field(default=1.75, le=50.0)
    """Standing height, metres (places the standard body points of a person)."""
    body_points_frd_m: dict[Identifier, tuple[Real, Real, Real]] = Field(default_factory=dict)
    """Point name -> [forward, right, down] offset from the tracked position, metres, in the
    target's frame (e.g. nose = [0.1, 0.0, -1.65] with the origin at the feet)."""

    @field_validator("body_points_frd_m")
    @classmethod
    def _near_body(
        cls, v: dict[str, tuple[float, float, float]]
    ) -> dict[str, tuple[float, float, float]]:
        # The tracker rejects body points farther than this, so the config must too.
        limit = _TRACKER.max_body_point_distance_m
        for name, offset in v.items():
            if math.dist(offset, (0.0, 0.0, 0.0)) > limit:
                raise ValueError(
                    f"point {name!r} is more than {limit:g} m from the target's origin"
                )
        return v

    def geometry(self) -> TargetGeometry:
        return TargetGeometry(
            target_id=self.id,
            height_m=self.height_m,
            kind=self.kind,
            body_points=tuple(BodyPoint(n, o) for n, o in self.body_points_frd_m.items()),
        )


class TrackerConfig(Section):
    """Target tracking: measurement noise and staleness (defaults: the tracker's own)."""

    position_std_m: PositiveReal = Field(default=_TRACKER.position_std_m, le=5.0)
    """Standard deviation of measured target positions, per axis, metres (paper: 0.04)."""
    heading_std_rad: PositiveReal = Field(default=_TRACKER.heading_std_rad, le=1.0)
    """Standard deviation of measured target headings, rad (paper: 0.01)."""
    tilt_std_rad: PositiveReal = Field(default=_TRACKER.tilt_std_rad, le=1.0)
    """Standard deviation of measured target roll and pitch, rad (paper: 0.01)."""
    stale_after_s: PositiveReal = Field(default=_TRACKER.stale_after_s, le=60.0)
    """A target without a fused detection for this long is stale, seconds: until then the
    controller coasts on the prediction, then it holds."""


class CinepilotConfig(Section):
    """A whole cinepilot config file."""

    schema_version: Literal[1] = 1
    """Version of this file format."""
    vehicle: VehicleConfig
    """The vehicle and its MAVLink link."""
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    """The Zenoh session."""
    camera: CameraConfig = Field(default_factory=CameraConfig)
    """The image sensor."""
    lens: LensConfig = Field(default_factory=LensConfig)
    """The lens."""
    mpc: MpcConfig = Field(default_factory=MpcConfig)
    """The MPC."""
    safety: SafetyConfig = Field(default_factory=SafetyConfig)
    """Safety limits."""
    targets: tuple[TargetConfig, ...] = Field(min_length=1)
    """The targets, as [[targets]] tables."""
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)
    """Target tracking."""
    shots: ShotsConfig
    """The shot script."""
    console: ConsoleConfig = Field(default_factory=ConsoleConfig)
    """The ground console (``cinepilot console``): where it serves, TLS and credentials."""
    foxglove: FoxgloveConfig = Field(default_factory=FoxgloveConfig)
    """The daemon's live Foxglove WebSocket server and Foxglove channels in the log."""

    @model_validator(mode="after")
    def _across_sections(self) -> CinepilotConfig:
        from cinepilot.config.semantic import check_config

        issues = check_config(self).issues
        if issues:
            raise PydanticCustomError(
                SEMANTIC_ERROR_TYPE,
                "{count} cross-section issue(s)",
                {"count": len(issues), "issues": issues},
            )
        return self

    def key_prefix(self) -> str:
        """Prefix of every Zenoh key: the configured one or ``cinepilot/<vehicle name>``."""
        return self.zenoh.key_prefix or f"cinepilot/{self.vehicle.name}"

    def camera_model(self) -> CameraModel:
        return self.camera.camera_model()

    def lens_limits(self) -> LensLimits:
        return self.lens.lens_limits()

    def safety_limits(self) -> SafetyLimits:
        return self.safety.safety_limits()

    def regularisation_weights(self) -> RegularisationWeights:
        r = self.mpc.regularisation
        return RegularisationWeights(
            acceleration=r.acceleration,
            gimbal_rate=r.gimbal_rate,
            focal_rate=r.focal_rate,
            focus_rate=r.focus_rate,
            f_number_rate=r.f_number_rate,
            camera_roll=r.camera_roll,
            velocity_match=r.velocity_match,
        )

    def to_tracker_settings(self) -> TrackerSettings:
        """The tracker's settings: this file's noise and timing, and per target the body
        points the tracker predicts (those configured and those the script frames, at the
        same offsets the shot references use)."""
        script = self.shot_script()
        per_target: dict[str, dict[str, tuple[float, float, float]]] = {}
        for geometry in script.targets:
            points: dict[str, tuple[float, float, float]] = {}
            for name in tracked_point_names(script, geometry.target_id):
                x, y, z = (float(c) for c in geometry.offset_frd_m(name))
                points[name] = (x, y, z)
            per_target[geometry.target_id] = points
        t = self.tracker
        return TrackerSettings(
            position_std_m=t.position_std_m,
            heading_std_rad=t.heading_std_rad,
            tilt_std_rad=t.tilt_std_rad,
            stale_after_s=t.stale_after_s,
            # Targets this file does not know get no body points.
            body_points_frd_m={},
            target_body_points_frd_m=per_target,
        )

    def target_geometries(self) -> tuple[TargetGeometry, ...]:
        return tuple(t.geometry() for t in self.targets)

    def shot_script(self) -> ShotScript:
        """The shot script with presets expanded, as the reference function takes it."""
        from cinepilot.config.semantic import check_config

        checked = check_config(self)
        if checked.script is None:
            raise ConfigError(checked.issues)
        return checked.script

    def mpc_settings(self) -> MpcSettings:
        """The controller's settings; the MPC's slots fit the targets and the shot script."""
        from cinepilot.config.semantic import check_config

        checked = check_config(self)
        if checked.mpc_settings is None:
            raise ConfigError(checked.issues)
        return checked.mpc_settings

    def replace_shots(self, shots: Mapping[str, Any]) -> CinepilotConfig:
        """This config with another shot script (a run-time ``shot`` message's body).

        Raises :class:`ConfigError` with paths under ``shots``; the MPC slots stay those
        of this config, so the new script must fit ``mpc_settings()``.
        """
        from cinepilot.config.loader import config_from_mapping

        data = self.model_dump()
        data["shots"] = dict(shots)
        # The running MPC was built with these slots; the new script must fit them.
        data["mpc"]["max_points_per_target"] = self.mpc_settings().max_points_per_target
        return config_from_mapping(data, source="shots replacement")
