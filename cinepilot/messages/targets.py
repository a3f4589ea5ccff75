"""Target tracks on the wire: the ``targets/<id>`` schema, its strict parser and encoder.

Schema ``cinepilot/target/1``
=============================

Key ``<prefix>/targets/<id>``, published by perception; payload a UTF-8 JSON object of at
most 64 KiB. A worked example: the actor ``man`` 12 m north and 3 m east of the autopilot's
origin, on the ground (down 0 m), walking north at 1.5 m/s and facing east (yaw +90 deg, so
the quaternion is (cos 45 deg, 0, 0, sin 45 deg)), his position known to 0.2 m (0.04 m^2)
and his nose 1.7 m above his feet::

    {
      "schema": "cinepilot/target/1",
      "id": "man",
      "stamp_s": 12.3,
      "frame": "ned",
      "position": [12.0, 3.0, 0.0],
      "velocity_ned_m_s": [1.5, 0.0, 0.0],
      "orientation_wxyz": [0.7071, 0.0, 0.0, 0.7071],
      "position_covariance_m2": [[0.04, 0.0, 0.0], [0.0, 0.04, 0.0], [0.0, 0.0, 0.04]],
      "body_points": {"nose": [12.0, 3.0, -1.7]}
    }

Required fields:

- ``schema``: exactly ``"cinepilot/target/1"``. A new incompatible layout gets a new number.
- ``id``: 1-64 characters from ``[A-Za-z0-9_.-]``; equal to the ``<id>`` of the key.
- ``stamp_s``: when the observation was made [s], on the clock shared with the daemon
  (the perception node and the daemon must be time-synchronised, e.g. by chrony/PTP).
- ``frame``: ``"ned"`` (the autopilot's local NED frame, metres) or ``"wgs84"``.
- ``position``: the target's *reference point*, its ground point between the feet (body
  point offsets are relative to it). ``ned``: ``[north_m, east_m, down_m]``; ``wgs84``:
  ``{"lat_deg": .., "lon_deg": .., "alt_m": ..}`` with the altitude AMSL, the datum of
  GPS_GLOBAL_ORIGIN.

Optional fields (omit them when unknown; ``null`` is rejected):

- ``velocity_ned_m_s``: ``[vn, ve, vd]`` [m/s], in NED axes (at the target, for wgs84).
- ``orientation_wxyz``: unit quaternion (w, x, y, z), Hamilton, rotating the target's FRD
  body frame into NED (at the target, for wgs84), as in :mod:`cinepilot.core.geometry`.
- ``heading_rad``: yaw [rad] from north towards east, in [-2 pi, 2 pi]. At most one of
  ``heading_rad`` and ``orientation_wxyz``.
- ``position_covariance_m2``: 3x3 symmetric positive semi-definite covariance of
  ``position`` in NED axes [m^2]. When absent the tracker's configured sigma is used.
- ``body_points``: up to 32 named world positions (names like ``id``), each in the same
  form as ``position``, e.g. the nose and knees of a 3D pose estimator.

Anything else is rejected: unknown fields, wrong types, booleans where numbers are due,
non-finite numbers (including the ``NaN``/``Infinity`` literals some encoders emit),
duplicate keys. Every rejection raises :class:`~cinepilot.messages.errors.MessageError`,
whose ``reason`` is what rejection counters are keyed by.

:func:`parse_track` checks the message itself and builds a :class:`TargetTrack`, whose
constructor enforces the same invariants, so a simulator building tracks directly gets the
same checks. What depends on the receiver (timestamps against its clock, configured bounds,
the conversion to local NED) is the estimator's: :mod:`cinepilot.estimation.localise`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from cinepilot.core.geodesy import GeodesyError, GeodeticPosition
from cinepilot.core.geometry import (
    FloatArray,
)
from cinepilot.messages import strict_json
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.strict_json import Payload

SCHEMA_ID = "cinepilot/target/1"
MAX_PAYLOAD_BYTES = 64 * 1024
MAX_TRACK_BODY_POINTS = 32
#: Quaternions shorter than this have no direction at all (whatever the tolerance).
MIN_QUATERNION_NORM = 1e-6

_NAME_RE = re.compile(r"[A-Za-z0-9_.\-]{1,64}")
_REQUIRED = ("schema", "id", "stamp_s", "frame", "position")
_OPTIONAL = (
    "velocity_ned_m_s",
    "orientation_wxyz",
    "heading_rad",
    "position_covariance_m2",
    "body_points",
)
_WGS84_KEYS = ("lat_deg", "lon_deg", "alt_m")


@dataclass(frozen=True)
class PositionNed:
    """A position in the autopilot's local NED frame [m]."""

    north_m: float
    east_m: float
    down_m: float

    def __post_init__(self) -> None:
        strict_json.coerce_numbers(self, ("north_m", "east_m", "down_m"))

    def as_array(self) -> FloatArray:
        return np.array([self.north_m, self.east_m, self.down_m])


Position = PositionNed | GeodeticPosition
Vec3 = tuple[float, float, float]
Matrix3 = tuple[Vec3, Vec3, Vec3]


@dataclass(frozen=True)
class TargetTrack:
    """One observation of a target, as published (schema ``cinepilot/target/1``).

    Positions are either all :class:`PositionNed` (frame "ned") or all
    :class:`~cinepilot.core.geodesy.GeodeticPosition` (frame "wgs84"). Invariants are
    checked on construction and raise :class:`MessageError`.
    """

    target_id: str
    stamp_s: float
    position: Position
    velocity_ned_m_s: Vec3 | None = None
    orientation_wxyz: tuple[float, float, float, float] | None = None
    heading_rad: float | None = None
    position_covariance_m2: Matrix3 | None = None
    body_points: Mapping[str, Position] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        if not isinstance(self.target_id, str) or not _NAME_RE.fullmatch(self.target_id):
            raise MessageError(
                Reason.ID, f"id {self.target_id!r} must match [A-Za-z0-9_.-]{{1,64}}"
            )
        stamp = _number(self.stamp_s, "stamp_s")
        if stamp < 0.0:
            raise MessageError(Reason.OUT_OF_RANGE, f"stamp_s {stamp} is negative")
        object.__setattr__(self, "stamp_s", stamp)
        if not isinstance(self.position, (PositionNed, GeodeticPosition)):
            raise MessageError(Reason.TYPE, "position must be a PositionNed or GeodeticPosition")
        if self.velocity_ned_m_s is not None:
            object.__setattr__(
                self, "velocity_ned_m_s", _vector(self.velocity_ned_m_s, 3, "velocity_ned_m_s")
            )
        if self.orientation_wxyz is not None:
            q = _vector(self.orientation_wxyz, 4, "orientation_wxyz")
            if math.sqrt(sum(v * v for v in q)) < MIN_QUATERNION_NORM:
                raise MessageError(Reason.QUATERNION, f"orientation_wxyz {q} has no direction")
            object.__setattr__(self, "orientation_wxyz", q)
        if self.heading_rad is not None:
            heading = _number(self.heading_rad, "heading_rad")
            if abs(heading) > 2.0 * math.pi:
                raise MessageError(
                    Reason.OUT_OF_RANGE, f"heading_rad {heading} is outside [-2 pi, 2 pi]"
                )
            object.__setattr__(self, "heading_rad", heading)
        if self.heading_rad is not None and self.orientation_wxyz is not None:
            raise MessageError(Reason.CONFLICT, "give heading_rad or orientation_wxyz, not both")
        if self.position_covariance_m2 is not None:
            object.__setattr__(
                self, "position_covariance_m2", _covariance(self.position_covariance_m2)
            )
        if not isinstance(self.body_points, Mapping):
            raise MessageError(Reason.TYPE, "body_points must map names to positions")
        if len(self.body_points) > MAX_TRACK_BODY_POINTS:
            raise MessageError(
                Reason.OUT_OF_RANGE, f"more than {MAX_TRACK_BODY_POINTS} body points"
            )
        for name, point in self.body_points.items():
            if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
                raise MessageError(Reason.TYPE, f"body point name {name!r} is not valid")
            if type(point) is not type(self.position):
                raise MessageError(
                    Reason.TYPE, f"body point {name!r} is not in the frame of position"
                )
        object.__setattr__(self, "body_points", MappingProxyType(dict(self.body_points)))

    @property
    def frame(self) -> str:
        """``"ned"`` or ``"wgs84"``, the frame of every position in the track."""
        return "ned" if isinstance(self.position, PositionNed) else "wgs84"


# ----------------------------------------------------------------------------- parsing


def parse_track(
    payload: Payload,
    *,
    expected_id: str | None = None,
) -> TargetTrack:
    """Parse a ``cinepilot/target/1`` payload (raw bytes/str or a JSON-decoded dict).

    ``expected_id`` is the ``<id>`` of the Zenoh key the payload arrived on; a payload
    claiming another id is rejected. Raises :class:`MessageError` and nothing else.
    """
    obj = strict_json.envelope(
        payload, SCHEMA_ID, _REQUIRED, _OPTIONAL, max_bytes=MAX_PAYLOAD_BYTES
    )
    target_id = obj["id"]
    if not isinstance(target_id, str):
        raise MessageError(Reason.TYPE, "'id' must be a string")
    if expected_id is not None and target_id != expected_id:
        raise MessageError(Reason.ID, f"id {target_id!r} arrived on key of {expected_id!r}")
    frame = obj["frame"]
    if not isinstance(frame, str) or frame not in ("ned", "wgs84"):
        raise MessageError(Reason.TYPE, f"frame {frame!r} must be 'ned' or 'wgs84'")
    position = _parse_position(obj["position"], frame, "position")
    body_raw = obj.get("body_points", {})
    if not isinstance(body_raw, Mapping):
        raise MessageError(Reason.TYPE, "'body_points' must be an object")
    if len(body_raw) > MAX_TRACK_BODY_POINTS:
        raise MessageError(Reason.OUT_OF_RANGE, f"more than {MAX_TRACK_BODY_POINTS} body points")
    body_points: dict[str, Position] = {}
    for name, raw in body_raw.items():
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise MessageError(Reason.TYPE, f"body point name {name!r} is not valid")
        body_points[name] = _parse_position(raw, frame, f"body_points.{name}")
    return TargetTrack(
        target_id=target_id,
        stamp_s=_number(obj["stamp_s"], "stamp_s"),
        position=position,
        velocity_ned_m_s=_optional_vector(obj, "velocity_ned_m_s", 3),
        orientation_wxyz=_optional_vector(obj, "orientation_wxyz", 4),
        heading_rad=_number(obj["heading_rad"], "heading_rad") if "heading_rad" in obj else None,
        position_covariance_m2=(
            _parse_matrix3(obj["position_covariance_m2"])
            if "position_covariance_m2" in obj
            else None
        ),
        body_points=body_points,
    )


def track_to_dict(track: TargetTrack) -> dict[str, Any]:
    """The JSON object of a track (schema ``cinepilot/target/1``); inverse of parsing."""
    out: dict[str, Any] = {
        "schema": SCHEMA_ID,
        "id": track.target_id,
        "stamp_s": track.stamp_s,
        "frame": track.frame,
        "position": _position_to_json(track.position),
    }
    if track.velocity_ned_m_s is not None:
        out["velocity_ned_m_s"] = list(track.velocity_ned_m_s)
    if track.orientation_wxyz is not None:
        out["orientation_wxyz"] = list(track.orientation_wxyz)
    if track.heading_rad is not None:
        out["heading_rad"] = track.heading_rad
    if track.position_covariance_m2 is not None:
        out["position_covariance_m2"] = [list(row) for row in track.position_covariance_m2]
    if track.body_points:
        out["body_points"] = {k: _position_to_json(v) for k, v in track.body_points.items()}
    return out


def encode_track(track: TargetTrack) -> bytes:
    """UTF-8 JSON payload of a track, as published on ``targets/<id>``."""
    return strict_json.encode(track_to_dict(track))


# ---------------------------------------------------------------------------- helpers


_number = strict_json.number


def _vector(value: Any, size: int, name: str) -> Any:
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise MessageError(Reason.TYPE, f"{name} must be a list of {size} numbers")
    return tuple(_number(v, f"{name}[{i}]") for i, v in enumerate(value))


def _optional_vector(obj: Mapping[str, Any], name: str, size: int) -> Any:
    return _vector(obj[name], size, name) if name in obj else None


def _parse_matrix3(value: Any) -> Matrix3:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise MessageError(Reason.TYPE, "position_covariance_m2 must be a 3x3 list")
    rows = [_vector(row, 3, f"position_covariance_m2[{i}]") for i, row in enumerate(value)]
    return (rows[0], rows[1], rows[2])


def _covariance(value: Any) -> Matrix3:
    matrix = _parse_matrix3(value)
    c = np.array(matrix, dtype=float)
    scale = max(1.0, float(np.max(np.abs(c))))
    if float(np.max(np.abs(c - c.T))) > 1e-9 * scale:
        raise MessageError(Reason.COVARIANCE, "position_covariance_m2 is not symmetric")
    smallest = float(np.linalg.eigvalsh(0.5 * (c + c.T))[0])
    if smallest < -1e-9 * scale:
        raise MessageError(
            Reason.COVARIANCE,
            f"position_covariance_m2 is not positive semi-definite (eigenvalue {smallest:.3g})",
        )
    return matrix


def _parse_position(value: Any, frame: str, name: str) -> Position:
    if frame == "ned":
        v = _vector(value, 3, name)
        return PositionNed(v[0], v[1], v[2])
    if not isinstance(value, Mapping):
        raise MessageError(Reason.TYPE, f"{name} must be an object {{lat_deg, lon_deg, alt_m}}")
    for key in value:
        if key not in _WGS84_KEYS:
            raise MessageError(Reason.UNKNOWN_FIELD, f"unknown field {name}.{key!r}")
    for key in _WGS84_KEYS:
        if key not in value:
            raise MessageError(Reason.MISSING_FIELD, f"missing {name}.{key}")
    lat, lon, alt = (_number(value[k], f"{name}.{k}") for k in _WGS84_KEYS)
    try:
        return GeodeticPosition(lat, lon, alt)
    except GeodesyError as exc:
        raise MessageError(Reason.OUT_OF_RANGE, f"{name}: {exc}") from None


def _position_to_json(position: Position) -> Any:
    if isinstance(position, PositionNed):
        return [position.north_m, position.east_m, position.down_m]
    return {"lat_deg": position.lat_deg, "lon_deg": position.lon_deg, "alt_m": position.alt_m}
