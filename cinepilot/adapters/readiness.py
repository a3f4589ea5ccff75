"""Whether the vehicle is the one configured and ready for a guided flight, and its limits.

Pure functions of a :class:`VehicleTelemetry` snapshot and the settings; what differs per
firmware is asked of its :class:`~cinepilot.adapters.autopilot.AutopilotProfile`.
"""

from __future__ import annotations

from cinepilot.adapters.autopilot import (
    PROFILES,
    ArmingReadiness,
    autopilot_profile,
    profile_for_heartbeat,
)
from cinepilot.adapters.settings import LinkSettings
from cinepilot.adapters.telemetry import AutopilotFlavour, VehicleTelemetry

# HEARTBEAT.autopilot of a component that is no autopilot (MAV_AUTOPILOT_INVALID).
MAV_AUTOPILOT_INVALID = 8
# MAV_TYPE of components that are not vehicles: GCS, onboard controller, gimbal, camera.
NOT_VEHICLES = frozenset({6, 18, 26, 30})

_PREARM_PREFIXES = ("prearm:", "arm:", "preflight fail", "arming denied", "failsafe")


def is_prearm_text(text: str) -> bool:
    """A STATUSTEXT that says why the autopilot will not arm (ArduPilot or PX4 wording)."""
    low = text.strip().lower()
    return low.startswith(_PREARM_PREFIXES) or "not ready" in low or "need position" in low


def arming_readiness(
    t: VehicleTelemetry, flavour: AutopilotFlavour, max_age_s: float = 3.0
) -> ArmingReadiness:
    """What the vehicle still needs before it accepts an arm in its guided mode
    (:meth:`AutopilotProfile.arming_readiness` of ``flavour``'s profile)."""
    return autopilot_profile(flavour).arming_readiness(t, max_age_s)


#: The guided/offboard controller's own limits, per autopilot: (parameter, scale to SI,
#: what it limits); each profile's ``guided_limits``.
GUIDED_LIMIT_PARAMETERS: dict[AutopilotFlavour, tuple[tuple[str, float, str], ...]] = {
    flavour: profile.guided_limits for flavour, profile in PROFILES.items()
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
        heard = profile_for_heartbeat(hb.autopilot)
        flavour = None if heard is None else heard.flavour
        if flavour is not None and flavour is not settings.autopilot:
            return (
                f"the config names a {settings.autopilot.value!r} autopilot but "
                f"{hb.describe()} is {flavour.value}: set vehicle.autopilot = "
                f"{flavour.value!r}"
            )
        return None
    # Only vehicles count: GCSs, companions, gimbals and cameras share links all the time.
    autopilots = [
        h for h in recent if h.autopilot != MAV_AUTOPILOT_INVALID and h.mav_type not in NOT_VEHICLES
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
