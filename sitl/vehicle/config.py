"""The mock vehicle's settings, identities and clock: what every part reads, none writes."""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.physics import CopterLimits, GimbalLimits, LensLimits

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
    #: The copter's response; None: the flavour's profile's (the firmware's SITL vehicle,
    #: see :func:`sitl.vehicle.copter_limits_for`).
    copter: CopterLimits | None = None
    gimbal: GimbalLimits = field(default_factory=GimbalLimits)
    lens: LensLimits = field(default_factory=LensLimits)
    #: MAVLink 2 signing: with a 32-byte key the mock signs what it sends and drops
    #: incoming messages that are not signed with it (unless unsigned ones are allowed).
    signing_key: bytes | None = None
    signing_allow_unsigned: bool = False


#: For unit tests of other behaviour: a mock that is ready to arm from its first moment.
INSTANT_READINESS: dict[str, float] = {"position_estimate_after_s": 0.0, "prearm_after_s": 0.0}
