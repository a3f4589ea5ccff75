"""Checks on every outgoing value: nothing non-finite ever reaches the wire.

Each check raises :class:`NonFiniteValueError` naming what was refused and which field,
before anything is sent, so a NaN from the planner is a refused command, never a flyaway.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from cinepilot.adapters.errors import NonFiniteValueError
from cinepilot.adapters.telemetry import Vec3
from cinepilot.control.commands import GimbalCommand, VehicleSetpoint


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
