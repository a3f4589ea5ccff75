"""The plan the daemon follows (schema ``cinepilot/plan/1``, out on ``<prefix>/plan``).

The predicted horizon, one row per step from the plan's stamp at ``dt_s``: the drone's
position and velocity (NED), the camera's orientation (roll, pitch, yaw of the optical
frame, :func:`cinepilot.core.geometry.camera_rpy`), the lens; and what the solve that made
it took. ``kind`` is ``mpc`` for a solved plan, ``previous`` or ``hold`` for a fallback. The
console draws the predicted frame from it and the flight log keeps every one.

:func:`parse_plan` reads one back and raises
:class:`~cinepilot.messages.errors.MessageError` for anything that is not this schema or
whose rows disagree in number.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.status import SchemaMessage, optional_float, schema_object

PLAN_SCHEMA = "cinepilot/plan/1"

_ROWS = ("position_ned_m", "velocity_ned_m_s", "camera_rpy_rad")
_SCALARS = ("focal_length_mm", "focus_distance_m", "f_number")


@dataclass(frozen=True)
class PlanMessage(SchemaMessage):
    """The horizon from ``stamp_s`` (the snapshot's time, daemon clock) every ``dt_s``;
    one row per node, N + 1 of them."""

    SCHEMA: ClassVar[str] = PLAN_SCHEMA

    stamp_s: float
    dt_s: float
    #: ``mpc`` (solved), ``previous`` (the rest of an earlier plan) or ``hold``.
    kind: str
    position_ned_m: list[list[float]]
    velocity_ned_m_s: list[list[float]]
    camera_rpy_rad: list[list[float]]
    focal_length_mm: list[float]
    focus_distance_m: list[float]
    f_number: list[float]
    #: The solve's wall and CPU time, s (None for a plan no solve made).
    solve_time_s: float | None
    solve_cpu_s: float | None
    #: What the tick waited for: the solve, the pipe and any warm-up it came during, s.
    solve_wait_s: float
    success: bool

    def __post_init__(self) -> None:
        n = len(self.position_ned_m)
        for name in (*_ROWS, *_SCALARS):
            rows = getattr(self, name)
            if len(rows) != n:
                raise MessageError(Reason.OUT_OF_RANGE,
                                   f"plan: {name} has {len(rows)} rows, want {n}")  # fmt: skip
        for name in _ROWS:
            if any(len(row) != 3 for row in getattr(self, name)):
                raise MessageError(Reason.TYPE, f"plan: {name} rows must be 3 numbers")

    @property
    def steps(self) -> int:
        return len(self.position_ned_m)


def parse_plan(payload: bytes | str | Mapping[str, Any]) -> PlanMessage:
    """A ``cinepilot/plan/1`` object (JSON or already decoded) as a :class:`PlanMessage`."""
    obj = schema_object(payload, PLAN_SCHEMA)
    try:
        values: dict[str, Any] = {f.name: obj[f.name] for f in fields(PlanMessage)}
        for name in _ROWS:
            values[name] = [[float(v) for v in row] for row in values[name]]
        for name in _SCALARS:
            values[name] = [float(v) for v in values[name]]
        for name in ("stamp_s", "dt_s", "solve_wait_s"):
            values[name] = float(values[name])
        for name in ("solve_time_s", "solve_cpu_s"):
            values[name] = optional_float(values[name])
        values["kind"], values["success"] = str(values["kind"]), bool(values["success"])
    except (KeyError, TypeError, ValueError) as exc:
        raise MessageError(Reason.TYPE, f"plan: {exc!r}") from None
    return PlanMessage(**values)
