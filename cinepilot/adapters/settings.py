"""How to reach the autopilot: the link's settings, validated once, and the signing key.

A companion computer is part of the vehicle's MAVLink system with its own component id
(191, onboard computer); the gimbal and camera components default to MAVLink's ids.
"""

from __future__ import annotations

import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path

from cinepilot.adapters.autopilot import PROFILES, AutopilotProfile, autopilot_profile
from cinepilot.adapters.errors import (
    LinkSettingsError,
    SigningKeyError,
    SigningKeyFormatError,
    SigningKeyPermissionError,
)
from cinepilot.adapters.telemetry import AutopilotFlavour

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_CAMERA = 100
MAV_COMP_ID_GIMBAL = 154
MAV_COMP_ID_ONBOARD_COMPUTER = 191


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
        if self.flavour not in {f.value for f in PROFILES}:
            known = ", ".join(repr(f.value) for f in PROFILES)
            raise LinkSettingsError(f"flavour: {self.flavour!r} is not one of {known}")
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
    def profile(self) -> AutopilotProfile:
        """The configured autopilot's profile (a link's ``profile`` follows the heard one)."""
        return autopilot_profile(self.flavour)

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
