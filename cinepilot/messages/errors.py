"""The one error every wire parser raises, and the one list of reasons it carries.

Every schema in :mod:`cinepilot.messages` (targets, lens state and command, shots) and the
checks that consumers run on a parsed message (a track against the present in
:mod:`cinepilot.estimation.localise`, the tracker's own bounds) reject with
:class:`MessageError`. Its ``reason`` is a :class:`Reason` whose ``value`` is the key that
reject counters, logs and tests use, so those strings are part of the interface: a new
reason may be added, an existing value never renamed.
"""

from __future__ import annotations

from enum import Enum


class Reason(str, Enum):
    """Why a message was dropped; the ``value`` is the counter key."""

    # The message itself (any schema).
    MALFORMED = "malformed"  # not UTF-8, not JSON, too large, too deeply nested, duplicate keys
    NOT_OBJECT = "not_object"
    SCHEMA = "schema"  # missing or unsupported schema id
    UNKNOWN_FIELD = "unknown_field"
    MISSING_FIELD = "missing_field"
    TYPE = "type"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    # Tracks: their content.
    COVARIANCE = "covariance"
    QUATERNION = "quaternion"
    ID = "id"  # malformed id or id differing from the key
    CONFLICT = "conflict"  # heading_rad and orientation_wxyz together
    # A valid message against the receiver's present.
    FUTURE = "future"
    TOO_OLD = "too_old"
    STALE = "stale"  # not newer than the state already held
    NO_ORIGIN = "no_origin"  # a wgs84 track before the autopilot's origin is known
    OUT_OF_ORDER = "out_of_order"  # older than the re-filtering window allows
    DUPLICATE = "duplicate"  # same timestamp as a track already processed
    TOO_MANY_TARGETS = "too_many_targets"


class MessageError(ValueError):
    """A message was rejected. ``reason`` says why (for counters), ``detail`` says where."""

    def __init__(self, reason: Reason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail
