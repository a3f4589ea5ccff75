"""A log message's payload and stamp as they go into the file: compact JSON, finite or null.

JSON has no NaN: a non-finite float (a target not yet seen, a failed solve's cost) is
logged as ``null`` rather than refused, because the log must never stop the control loop;
anything JSON cannot carry at all is a programming error and raises :class:`PayloadError`.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, is_dataclass
from typing import Any

from cinepilot.recorder.errors import PayloadError


def _default(value: Any) -> Any:
    # numpy arrays and scalars (duck-typed so numpy stays optional), mappings, dataclasses.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Mapping):
        return dict(value)
    if is_dataclass(value) and not isinstance(value, type):
        return asdict(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), default=_default)


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _finite(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(item) for item in value]
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    return _finite(_default(value))


def encode_payload(payload: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON of ``payload``; NaN and ±inf become ``null``.

    Raises :class:`PayloadError` if it is not a mapping or holds something JSON cannot carry.
    """
    if not isinstance(payload, Mapping):
        raise PayloadError(f"payload must be a mapping, got {type(payload).__name__}")
    try:
        return _ENCODER.encode(payload).encode()
    except ValueError:
        pass  # a non-finite float (or a cycle): the slow path below tells them apart
    except TypeError as exc:
        raise PayloadError(f"payload is not JSON serialisable: {exc}") from None
    try:
        return _ENCODER.encode(_finite(payload)).encode()
    except (ValueError, TypeError, RecursionError) as exc:
        raise PayloadError(f"payload is not JSON serialisable: {exc}") from None


def stamp_to_ns(stamp_s: float) -> int:
    if not isinstance(stamp_s, (int, float)) or not math.isfinite(stamp_s) or stamp_s < 0.0:
        raise PayloadError(f"stamp_s must be a finite number >= 0, got {stamp_s!r}")
    return round(stamp_s * 1e9)
