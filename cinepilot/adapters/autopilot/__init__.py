"""One autopilot profile per firmware, chosen by name (see :mod:`.profile` for the interface).

``autopilot_profile("px4")`` or ``autopilot_profile(AutopilotFlavour.PX4)`` gives the
profile; ``profile_for_heartbeat(12)`` the one a HEARTBEAT's MAV_AUTOPILOT names. A link
exposes the profile of the autopilot it hears (or, before, of the configured one) as
``link.profile``; ``LinkSettings.profile`` is the configured one.
"""

from __future__ import annotations

from cinepilot.adapters.autopilot.ardupilot import ARDUPILOT, ArduPilotProfile
from cinepilot.adapters.autopilot.profile import (
    ArmingReadiness,
    AutopilotProfile,
    AutostartStep,
    GuidedLimit,
    ReportFrame,
    TakeoffCommand,
)
from cinepilot.adapters.autopilot.px4 import PX4, Px4Profile
from cinepilot.adapters.telemetry import AutopilotFlavour, FlightMode

#: Every known profile by its firmware.
PROFILES: dict[AutopilotFlavour, AutopilotProfile] = {p.flavour: p for p in (ARDUPILOT, PX4)}


class UnknownAutopilotError(ValueError):
    """No profile has this name."""


def autopilot_profile(name: AutopilotFlavour | str) -> AutopilotProfile:
    """The profile of the firmware ``name`` ("ardupilot", "px4", or the flavour itself)."""
    for flavour, profile in PROFILES.items():
        if name is flavour or name == flavour.value:
            return profile
    known = ", ".join(repr(f.value) for f in PROFILES)
    raise UnknownAutopilotError(f"autopilot {name!r}: no profile; choose one of {known}")


def profile_for_heartbeat(mav_autopilot: int) -> AutopilotProfile | None:
    """The profile of a HEARTBEAT's ``autopilot`` (MAV_AUTOPILOT), or None if unknown."""
    for profile in PROFILES.values():
        if profile.mav_autopilot == mav_autopilot:
            return profile
    return None


def decode_flight_mode(flavour: AutopilotFlavour, custom_mode: int) -> FlightMode:
    """Map a HEARTBEAT custom_mode of a copter to a :class:`FlightMode` (the profile's
    :meth:`~AutopilotProfile.decode_mode`)."""
    return autopilot_profile(flavour).decode_mode(custom_mode)


__all__ = [
    "ARDUPILOT",
    "PROFILES",
    "PX4",
    "ArduPilotProfile",
    "ArmingReadiness",
    "AutopilotProfile",
    "AutostartStep",
    "GuidedLimit",
    "Px4Profile",
    "ReportFrame",
    "TakeoffCommand",
    "UnknownAutopilotError",
    "autopilot_profile",
    "decode_flight_mode",
    "profile_for_heartbeat",
]
