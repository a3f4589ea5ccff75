"""Strict JSON decoding and the envelope check shared by every input schema, and the
encoders of what we publish.

Stricter than ``json.loads``: bounded size, UTF-8 only, no NaN/Infinity literals, no
duplicate keys, bounded nesting, and numbers that are real finite numbers (a JSON ``true``
is not ``1.0``). Every failure is a :class:`~cinepilot.messages.errors.MessageError`, so a
schema's parser needs no translation of its own.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from typing import Any

from cinepilot.messages.errors import MessageError, Reason

#: What a parser accepts: the raw payload, or an already decoded JSON object.
Payload = bytes | bytearray | memoryview | str | Mapping[str, Any]


def decode(payload: Any, max_bytes: int) -> Any:
    """The JSON value of ``payload`` (bytes-like or str), or :class:`MessageError`."""
    if isinstance(payload, bytes | bytearray | memoryview):
        raw = bytes(payload)
        if len(raw) > max_bytes:
            raise MessageError(Reason.MALFORMED, f"payload of {len(raw)} bytes is too large")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MessageError(Reason.MALFORMED, f"payload is not UTF-8: {exc}") from None
    elif isinstance(payload, str):
        text = payload
        if len(text) > max_bytes:
            raise MessageError(Reason.MALFORMED, f"payload of {len(text)} chars is too large")
    else:
        raise MessageError(Reason.NOT_OBJECT, f"payload is a {type(payload).__name__}")
    try:
        return json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except MessageError:
        raise
    except RecursionError:
        raise MessageError(Reason.MALFORMED, "payload is nested too deeply") from None
    except ValueError as exc:  # json.JSONDecodeError is a ValueError
        raise MessageError(Reason.MALFORMED, f"payload is not JSON: {exc}") from None


def envelope(
    payload: Payload,
    schema: str,
    required: tuple[str, ...],
    optional: tuple[str, ...] = (),
    *,
    max_bytes: int,
) -> Mapping[str, Any]:
    """The decoded object of a ``schema`` message whose fields are ``required`` (which
    includes ``"schema"``) plus any of ``optional``; checked in this order: an object,
    no unknown field, the schema id, every required field present."""
    obj = payload if isinstance(payload, Mapping) else decode(payload, max_bytes)
    if not isinstance(obj, Mapping):
        raise MessageError(Reason.NOT_OBJECT, f"payload is a {type(obj).__name__}, not an object")
    allowed = required + optional
    for key in obj:
        if not isinstance(key, str) or key not in allowed:
            raise MessageError(Reason.UNKNOWN_FIELD, f"unknown field {key!r}")
    if "schema" not in obj:
        raise MessageError(Reason.SCHEMA, "missing 'schema'")
    if not isinstance(obj["schema"], str) or obj["schema"] != schema:
        raise MessageError(
            Reason.SCHEMA, f"schema {obj['schema']!r} is not supported (want {schema!r})"
        )
    for key in required:
        if key not in obj:
            raise MessageError(Reason.MISSING_FIELD, f"missing {key!r}")
    return obj


def number(value: Any, name: str) -> float:
    """``value`` as a finite float; booleans (an int subclass) are refused."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MessageError(Reason.TYPE, f"{name} must be a number, got {type(value).__name__}")
    try:
        result = float(value)
    except OverflowError:
        raise MessageError(Reason.NON_FINITE, f"{name} does not fit a float") from None
    if not math.isfinite(result):
        raise MessageError(Reason.NON_FINITE, f"{name} is {result}")
    return result


def coerce_numbers(message: object, names: Iterable[str]) -> None:
    """Each named field of a frozen dataclass replaced, in place, by :func:`number` of it,
    so a message built in code holds the same finite floats as one that was parsed."""
    for name in names:
        object.__setattr__(message, name, number(getattr(message, name), name))


def encode(body: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON of a message's object; non-finite numbers are a bug, not data."""
    return json.dumps(body, allow_nan=False, separators=(",", ":")).encode()


def finite_or_null(value: Any) -> Any:
    """A JSON tree with every non-finite float replaced by None and every key a str.

    For what we publish ourselves (status, plan, verdicts, the console's view): a target
    not yet seen or a failed solve's cost is NaN there, which JSON cannot carry, and
    ``null`` is what a reader of a strict JSON decoder (a browser, :func:`decode`) takes.
    """
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): finite_or_null(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_null(v) for v in value]
    return value


def _reject_constant(name: str) -> Any:
    raise MessageError(Reason.NON_FINITE, f"JSON literal {name} is not a finite number")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise MessageError(Reason.MALFORMED, f"duplicate key {key!r}")
        out[key] = value
    return out
