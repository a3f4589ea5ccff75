"""Lens messages: the Zenoh schemas of ``lens/state`` and ``lens/command``, strictly parsed.

Schema ``cinepilot/lens_state/1``
=================================

Key ``<prefix>/lens/state``, published by the lens controller; a UTF-8 JSON object::

    {"schema": "cinepilot/lens_state/1", "stamp_s": 12.3,
     "focal_length_mm": 35.0, "focus_distance_m": 5.0, "f_number": 4.0}

- ``stamp_s``: when the lens was at this state [s], on the clock shared with the daemon; >= 0.
- ``focal_length_mm``: focal length [mm], > 0.
- ``focus_distance_m``: distance from the camera at which the lens is focused [m], > 0.
- ``f_number``: aperture as an f-number (focal length / pupil diameter) [1], > 0.

Schema ``cinepilot/lens_command/1``
===================================

Key ``<prefix>/lens/command``, published by cinepilot; the state fields (the setpoints)
plus the rates the MPC plans for them over the next step::

    {"schema": "cinepilot/lens_command/1", "stamp_s": 12.3,
     "focal_length_mm": 35.0, "focus_distance_m": 5.0, "f_number": 4.0,
     "focal_rate_mm_s": 2.0, "focus_rate_m_s": -0.5, "f_number_rate_1_s": 0.0}

- ``focal_rate_mm_s``, ``focus_rate_m_s``, ``f_number_rate_1_s``: planned rates of change
  [mm/s, m/s, 1/s], *signed* (they are the MPC's lens inputs), used as feed-forward by the
  lens controller; finite, any sign.

All fields are required. Anything else is rejected with
:class:`~cinepilot.messages.errors.MessageError` (its ``reason`` the counter key): unknown
fields, wrong types, booleans where numbers are due, non-finite numbers (including the
``NaN``/``Infinity`` literals some encoders emit), duplicate keys, a negative stamp and
non-positive lens values. A new incompatible layout gets a new schema number.
Range checks against a particular lens (its focal range, its rate limits) are the
receiver's business, not the schema's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from cinepilot.messages import strict_json
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.strict_json import Payload

LENS_STATE_SCHEMA = "cinepilot/lens_state/1"
LENS_COMMAND_SCHEMA = "cinepilot/lens_command/1"
MAX_PAYLOAD_BYTES = 4 * 1024

_VALUES = ("focal_length_mm", "focus_distance_m", "f_number")
_RATES = ("focal_rate_mm_s", "focus_rate_m_s", "f_number_rate_1_s")


@dataclass(frozen=True)
class LensState:
    """The lens as it is (schema ``cinepilot/lens_state/1``). Checked on construction."""

    stamp_s: float
    focal_length_mm: float
    focus_distance_m: float
    f_number: float

    def __post_init__(self) -> None:
        _check_stamp(self)
        _check_positive(self, _VALUES)


@dataclass(frozen=True)
class LensCommand:
    """Lens setpoints and their planned signed rates (schema ``cinepilot/lens_command/1``)."""

    stamp_s: float
    focal_length_mm: float
    focus_distance_m: float
    f_number: float
    focal_rate_mm_s: float = 0.0
    focus_rate_m_s: float = 0.0
    f_number_rate_1_s: float = 0.0

    def __post_init__(self) -> None:
        _check_stamp(self)
        _check_positive(self, _VALUES)
        strict_json.coerce_numbers(self, _RATES)


LensMessage = LensState | LensCommand


def parse_lens_state(payload: Payload) -> LensState:
    """Parse a ``cinepilot/lens_state/1`` payload. Raises :class:`MessageError` only."""
    names = ("stamp_s", *_VALUES)
    obj = _object(payload, LENS_STATE_SCHEMA, names)
    return LensState(**{name: strict_json.number(obj[name], name) for name in names})


def parse_lens_command(payload: Payload) -> LensCommand:
    """Parse a ``cinepilot/lens_command/1`` payload. Raises :class:`MessageError` only."""
    names = ("stamp_s", *_VALUES, *_RATES)
    obj = _object(payload, LENS_COMMAND_SCHEMA, names)
    return LensCommand(**{name: strict_json.number(obj[name], name) for name in names})


def to_dict(message: LensMessage) -> dict[str, Any]:
    """The JSON object of a lens message; inverse of parsing."""
    schema = LENS_STATE_SCHEMA if isinstance(message, LensState) else LENS_COMMAND_SCHEMA
    return {"schema": schema, **asdict(message)}


def encode(message: LensMessage) -> bytes:
    """UTF-8 JSON payload of a lens message, as published on ``lens/state``/``lens/command``."""
    if not isinstance(message, (LensState, LensCommand)):
        raise TypeError(f"not a lens message: {type(message).__name__}")
    return strict_json.encode(to_dict(message))


def field_names(message_type: type[LensState] | type[LensCommand]) -> tuple[str, ...]:
    """The JSON field names of a message type, ``schema`` first."""
    return ("schema", *(f.name for f in fields(message_type)))


def _check_stamp(message: LensMessage) -> None:
    stamp = strict_json.number(message.stamp_s, "stamp_s")
    if stamp < 0.0:
        raise MessageError(Reason.OUT_OF_RANGE, f"stamp_s {stamp} is negative")
    object.__setattr__(message, "stamp_s", stamp)


def _check_positive(message: LensMessage, names: tuple[str, ...]) -> None:
    for name in names:
        value = strict_json.number(getattr(message, name), name)
        if value <= 0.0:
            raise MessageError(Reason.OUT_OF_RANGE, f"{name} {value} must be > 0")
        object.__setattr__(message, name, value)


def _object(payload: Payload, schema: str, names: tuple[str, ...]) -> Any:
    return strict_json.envelope(payload, schema, ("schema", *names), max_bytes=MAX_PAYLOAD_BYTES)
