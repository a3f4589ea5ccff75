"""The daemon's status (schema ``cinepilot/status/1``, out on ``<prefix>/status``).

The engagement state and why, then one section per part of the daemon, each composed by
that part from its own health: ``link`` (the vehicle link and its readiness), ``inputs``
(targets, lens, bus), ``solve`` and ``costs`` (the planner), ``rejects`` (the inputs'
counters by reason), ``clamps`` (the commander's) and ``counters``. The console and
``cinepilot status`` read these field names; a field added here is added at the end of its
section, and a renamed or removed one is a new schema version.

:meth:`Status.to_dict` is the JSON object (non-finite numbers are the bus's to null);
:func:`parse_status` reads one back and raises
:class:`~cinepilot.messages.errors.MessageError` for anything that is not this schema.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, cast

from cinepilot.messages.errors import MessageError, Reason

STATUS_SCHEMA = "cinepilot/status/1"


class SchemaMessage:
    """A message dataclass with a ``SCHEMA``: its JSON object names it first."""

    SCHEMA: ClassVar[str]

    def to_dict(self) -> dict[str, Any]:
        """The JSON object, ``schema`` first."""
        return {"schema": self.SCHEMA, **asdict(cast(Any, self))}

    def encode(self) -> bytes:
        return json.dumps(self.to_dict()).encode()


@dataclass(frozen=True)
class LinkHealth:
    """The vehicle link: heartbeat, mode, arming readiness and who was heard."""

    alive: bool
    heartbeat_age_s: float | None
    mode: str | None
    armed: bool
    airborne: bool
    #: Why the vehicle cannot be armed yet (EKF, pre-arm), as the autopilot says.
    ready_to_arm: bool
    waiting_for: str | None
    identity_problem: str | None
    gimbal_frame: str | None


@dataclass(frozen=True)
class TargetHealth:
    """One target's estimate: seconds since its last fused track, and whether stale."""

    age_s: float | None
    stale: bool


@dataclass(frozen=True)
class InputsHealth:
    targets: dict[str, TargetHealth]
    lens_lost: bool
    bus_dropped: int


@dataclass(frozen=True)
class SolveHealth:
    """The planner's solves: the last and the p99 solve time (ms), and the failures."""

    last_ms: float | None
    p99_ms: float | None
    failures: int


@dataclass(frozen=True)
class CostTerms:
    """The last plan's cost, by term of the paper's objective."""

    dof: float
    image: float
    pose: float
    total: float


@dataclass(frozen=True)
class Status(SchemaMessage):
    """The whole status; ``stamp_s`` on the daemon's clock, s."""

    SCHEMA: ClassVar[str] = STATUS_SCHEMA

    stamp_s: float
    engaged: bool
    state: str
    reason: str
    shot: str
    #: Seconds into the shot script (None before it starts): the ground tools' timeline.
    script_time_s: float | None
    position_ned_m: list[float] | None
    link: LinkHealth
    inputs: InputsHealth
    #: Dropped inputs by reason (plain dicts: :func:`dataclasses.asdict` copies them).
    rejects: dict[str, int]
    clamps: dict[str, int]
    solve: SolveHealth
    costs: CostTerms | None
    counters: dict[str, int]


def parse_status(payload: bytes | str | Mapping[str, Any]) -> Status:
    """A ``cinepilot/status/1`` object (JSON or already decoded) as a :class:`Status`."""
    obj = schema_object(payload, STATUS_SCHEMA)
    try:
        link, inputs, solve, costs = obj["link"], obj["inputs"], obj["solve"], obj["costs"]
        position = obj["position_ned_m"]
        targets = {
            str(k): TargetHealth(optional_float(v["age_s"]), bool(v["stale"]))
            for k, v in inputs["targets"].items()
        }
        return Status(
            stamp_s=float(obj["stamp_s"]),
            engaged=bool(obj["engaged"]),
            state=str(obj["state"]),
            reason=str(obj["reason"]),
            shot=str(obj["shot"]),
            script_time_s=optional_float(obj["script_time_s"]),
            position_ned_m=None if position is None else [float(v) for v in position],
            link=LinkHealth(**{k: link[k] for k in _names(LinkHealth)}),
            inputs=InputsHealth(targets, bool(inputs["lens_lost"]), int(inputs["bus_dropped"])),
            rejects=_counts(obj["rejects"]),
            clamps=_counts(obj["clamps"]),
            solve=SolveHealth(**{k: solve[k] for k in _names(SolveHealth)}),
            costs=None if costs is None else CostTerms(**{k: float(costs[k])
                                                          for k in _names(CostTerms)}),
            counters=_counts(obj["counters"]),
        )  # fmt: skip
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise MessageError(Reason.TYPE, f"status: {exc!r}") from None


def schema_object(payload: bytes | str | Mapping[str, Any], schema: str) -> Mapping[str, Any]:
    """The decoded object of ``payload`` if it names ``schema``."""
    if isinstance(payload, Mapping):
        obj: Any = payload
    else:
        try:
            obj = json.loads(payload)
        except ValueError as exc:
            raise MessageError(Reason.MALFORMED, str(exc)) from None
    if not isinstance(obj, Mapping):
        raise MessageError(Reason.NOT_OBJECT, f"payload is a {type(obj).__name__}")
    if obj.get("schema") != schema:
        raise MessageError(Reason.SCHEMA, f"schema {obj.get('schema')!r}, want {schema!r}")
    return obj


def _names(message_type: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(message_type))


def optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _counts(value: Any) -> dict[str, int]:
    return {str(k): int(v) for k, v in value.items()}
