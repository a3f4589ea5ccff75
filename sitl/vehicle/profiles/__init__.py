"""One profile per autopilot firmware: what the mock does differently on each."""

from __future__ import annotations

from sitl.physics import CopterLimits
from sitl.vehicle.config import Flavour
from sitl.vehicle.profiles.ardupilot import ARDUPILOT_MODES, ArduPilotProfile
from sitl.vehicle.profiles.base import FirmwareProfile, GimbalDemand, ModeKind
from sitl.vehicle.profiles.px4 import PX4_MODES, Px4Profile, px4_custom_mode

PROFILES: dict[Flavour, FirmwareProfile] = {
    Flavour.ARDUPILOT: ArduPilotProfile(),
    Flavour.PX4: Px4Profile(),
}


def profile_for(flavour: Flavour) -> FirmwareProfile:
    return PROFILES[flavour]


def copter_limits_for(flavour: Flavour) -> CopterLimits:
    """The mock copter's response for a flavour: as that autopilot's SITL vehicle flies."""
    return profile_for(flavour).copter_limits


__all__ = [
    "ARDUPILOT_MODES",
    "PROFILES",
    "PX4_MODES",
    "ArduPilotProfile",
    "FirmwareProfile",
    "GimbalDemand",
    "ModeKind",
    "Px4Profile",
    "copter_limits_for",
    "profile_for",
    "px4_custom_mode",
]
