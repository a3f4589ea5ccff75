"""Strict JSON decoding shared by every input schema (tracks, lens, ...).

Stricter than ``json.loads``: bounded size, UTF-8 only, no NaN/Infinity literals, no
duplicate keys, bounded nesting, and numbers that are real finite numbers (a JSON ``true``
is not ``1.0``). Errors carry a ``kind`` that each schema maps onto its own reject reason.
"""

from __future__ import annotations

import json
import math
from typing import Any

MALFORMED = "malformed"
NOT_OBJECT = "not_object"
TYPE = "type"
NON_FINITE = "non_finite"


class StrictJsonError(ValueError):
    """``kind`` is one of ``malformed``, ``not_object``, ``type``, ``non_finite``."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(detail)
        self.kind = kind
        self.detail = detail


def decode(payload: Any, max_bytes: int) -> Any:
    """The JSON value of ``payload`` (bytes-like or str), or :class:`StrictJsonError`."""
    if isinstance(payload, bytes | bytearray | memoryview):
        raw = bytes(payload)
        if len(raw) > max_bytes:
            raise StrictJsonError(MALFORMED, f"payload of {len(raw)} bytes is too large")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise StrictJsonError(MALFORMED, f"payload is not UTF-8: {exc}") from None
    elif isinstance(payload, str):
        text = payload
        if len(text) > max_bytes:
            raise StrictJsonError(MALFORMED, f"payload of {len(text)} chars is too large")
    else:
        raise StrictJsonError(NOT_OBJECT, f"payload is a {type(payload).__name__}")
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except StrictJsonError:
        raise
    except RecursionError:
        raise StrictJsonError(MALFORMED, "payload is nested too deeply") from None
    except ValueError as exc:  # json.JSONDecodeError is a ValueError
        raise StrictJsonError(MALFORMED, f"payload is not JSON: {exc}") from None


def number(value: Any, name: str) -> float:
    """``value`` as a finite float; booleans (an int subclass) are refused."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise StrictJsonError(TYPE, f"{name} must be a number, got {type(value).__name__}")
    try:
        result = float(value)
    except OverflowError:
        raise StrictJsonError(NON_FINITE, f"{name} does not fit a float") from None
    if not math.isfinite(result):
        raise StrictJsonError(NON_FINITE, f"{name} is {result}")
    return result


def _reject_constant(name: str) -> Any:
    raise StrictJsonError(NON_FINITE, f"JSON literal {name} is not a finite number")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise StrictJsonError(MALFORMED, f"duplicate key {key!r}")
        out[key] = value
    return out
