"""The ``[vehicle]`` and ``[zenoh]`` tables: the MAVLink link and the Zenoh session.

Endpoints are checked here by form (pymavlink's ``kind:host:port`` or a serial device;
Zenoh locators), and files are resolved against the config file's folder, so a config is
refused at load rather than when the daemon first tries to connect.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

from pydantic import Field, StrictBool, StrictInt, StrictStr, ValidationInfo, field_validator

from cinepilot.config.errors import ConfigError, ConfigIssue
from cinepilot.config.types import Identifier, NonNegativeReal, PositiveReal, Section, resolve_file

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
        return resolve_file(v, info, "signing key file")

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
        return resolve_file(v, info, "Zenoh config file")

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
