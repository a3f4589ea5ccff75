"""What the mock shows a test: the commands it received, its counters and a snapshot."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sitl import physics
from sitl.physics import CopterTarget
from sitl.vehicle.config import Flavour


@dataclass(frozen=True)
class ReceivedCommand:
    """One received command or setpoint message, with every numeric field."""

    time_s: float
    source_system: int
    source_component: int
    target_component: int
    name: str  # message type, or "COMMAND_LONG:<id>" / "COMMAND_INT:<id>"
    values: tuple[tuple[str, float], ...]

    @property
    def all_finite(self) -> bool:
        return all(math.isfinite(v) for _, v in self.values)


@dataclass(frozen=True)
class Counters:
    """What the mock received and sent since it started; each count only grows."""

    setpoints: int = 0
    """SET_POSITION_TARGET_LOCAL_NED to the autopilot, in the local NED frame, all finite."""
    setpoints_rejected: int = 0
    """Setpoints dropped: another coordinate frame or a non-finite field."""
    gimbal_commands: int = 0
    """Gimbal manager commands and messages applied (configure, pitch/yaw, attitude)."""
    gimbal_commands_ignored: int = 0
    """Gimbal requests dropped: sender not in control, or the profile refuses the request."""
    camera_commands: int = 0
    """MAV_CMD_SET_CAMERA_ZOOM / _FOCUS received, counted before their values are checked."""
    commands: int = 0
    """Every COMMAND_LONG and COMMAND_INT received, whatever its id and result."""
    malformed: int = 0
    """Messages whose fields no handler could take (NaN where an id belongs): dropped."""
    heartbeats_sent: int = 0
    """HEARTBEATs sent: three each beat (autopilot, gimbal, camera); none while dropped."""


@dataclass(frozen=True)
class VehicleState:
    """A consistent snapshot of the mock for test assertions."""

    time_s: float
    flavour: Flavour
    mode: str
    armed: bool
    landed: bool
    position_ned_m: physics.Vec3
    velocity_ned_m_s: physics.Vec3
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    gimbal_pitch_rad: float
    gimbal_yaw_rad: float  # relative to the vehicle body
    gimbal_primary_control: tuple[int, int]
    focal_length_mm: float
    focus_distance_m: float
    last_setpoint: CopterTarget | None
    counters: Counters
    commands: tuple[ReceivedCommand, ...]
    position_estimate_valid: bool


def numeric_fields(msg: Any) -> tuple[tuple[str, float], ...]:
    """Every numeric field of a pymavlink message, arrays flattened as ``name[i]``."""
    out: list[tuple[str, float]] = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        if isinstance(value, (int, float)):
            out.append((name, float(value)))
        elif isinstance(value, (list, tuple)):
            out.extend((f"{name}[{i}]", float(v)) for i, v in enumerate(value))
    return tuple(out)
