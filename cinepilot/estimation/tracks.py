"""Target tracks: the Zenoh schema, strict parsing, validation and conversion to local NED.

Schema ``cinepilot/target/1``
=============================

Key ``<prefix>/targets/<id>``; payload a UTF-8 JSON object of at most 64 KiB::

    {
      "schema": "cinepilot/target/1",
      "id": "man",
      "stamp_s": 12.3,
      "frame": "ned",
      "position": [n, e, d],
      "velocity_ned_m_s": [vn, ve, vd],
      "orientation_wxyz": [w, x, y, z],
      "position_covariance_m2": [[..., ..., ...], [...], [...]],
      "body_points": {"nose": [n, e, d], "knees": [n, e, d]}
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
duplicate keys. Every rejection raises :class:`TrackError`, whose ``reason`` (a
:class:`RejectReason`) is what rejection counters are keyed by.

Two stages: :func:`parse_track` checks the message itself and builds a :class:`TargetTrack`
(whose constructor enforces the same invariants, so a simulator building tracks directly
gets the same checks); :func:`localise_track` checks it against the present (timestamps,
configured bounds) and converts it into a :class:`LocalTrack` in local NED.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Any

import numpy as np

from cinepilot.core.geodesy import GeodesyError, GeodeticPosition, LocalTangentPlane
from cinepilot.core.geometry import (
    FloatArray,
    quaternion_to_rotation,
    rotation_to_rpy,
    wrap_angle,
)
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.messages import strict_json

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


class RejectReason(str, Enum):
    """Why a track was dropped; the ``value`` is the counter key."""

    MALFORMED = "malformed"  # not UTF-8, not JSON, too large or too deeply nested
    NOT_OBJECT = "not_object"
    SCHEMA = "schema"  # missing or unsupported schema id
    UNKNOWN_FIELD = "unknown_field"
    MISSING_FIELD = "missing_field"
    TYPE = "type"
    NON_FINITE = "non_finite"
    OUT_OF_RANGE = "out_of_range"
    COVARIANCE = "covariance"
    QUATERNION = "quaternion"
    ID = "id"  # malformed id or id differing from the key
    CONFLICT = "conflict"  # heading_rad and orientation_wxyz together
    FUTURE = "future"
    TOO_OLD = "too_old"
    NO_ORIGIN = "no_origin"  # a wgs84 track before the autopilot's origin is known
    OUT_OF_ORDER = "out_of_order"  # older than the re-filtering window allows
    DUPLICATE = "duplicate"  # same timestamp as a track already processed
    TOO_MANY_TARGETS = "too_many_targets"


class TrackError(ValueError):
    """A track was rejected. ``reason`` says why (for counters), the message says where."""

    def __init__(self, reason: RejectReason, detail: str) -> None:
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True)
class PositionNed:
    """A position in the autopilot's local NED frame [m]."""

    north_m: float
    east_m: float
    down_m: float

    def __post_init__(self) -> None:
        for name in ("north_m", "east_m", "down_m"):
            object.__setattr__(self, name, _finite(getattr(self, name), name))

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
    checked on construction and raise :class:`TrackError`.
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
            raise TrackError(
                RejectReason.ID, f"id {self.target_id!r} must match [A-Za-z0-9_.-]{{1,64}}"
            )
        stamp = _finite(self.stamp_s, "stamp_s")
        if stamp < 0.0:
            raise TrackError(RejectReason.OUT_OF_RANGE, f"stamp_s {stamp} is negative")
        object.__setattr__(self, "stamp_s", stamp)
        if not isinstance(self.position, (PositionNed, GeodeticPosition)):
            raise TrackError(
                RejectReason.TYPE, "position must be a PositionNed or GeodeticPosition"
            )
        if self.velocity_ned_m_s is not None:
            object.__setattr__(
                self, "velocity_ned_m_s", _vector(self.velocity_ned_m_s, 3, "velocity_ned_m_s")
            )
        if self.orientation_wxyz is not None:
            q = _vector(self.orientation_wxyz, 4, "orientation_wxyz")
            if math.sqrt(sum(v * v for v in q)) < MIN_QUATERNION_NORM:
                raise TrackError(RejectReason.QUATERNION, f"orientation_wxyz {q} has no direction")
            object.__setattr__(self, "orientation_wxyz", q)
        if self.heading_rad is not None:
            heading = _finite(self.heading_rad, "heading_rad")
            if abs(heading) > 2.0 * math.pi:
                raise TrackError(
                    RejectReason.OUT_OF_RANGE, f"heading_rad {heading} is outside [-2 pi, 2 pi]"
                )
            object.__setattr__(self, "heading_rad", heading)
        if self.heading_rad is not None and self.orientation_wxyz is not None:
            raise TrackError(
                RejectReason.CONFLICT, "give heading_rad or orientation_wxyz, not both"
            )
        if self.position_covariance_m2 is not None:
            object.__setattr__(
                self, "position_covariance_m2", _covariance(self.position_covariance_m2)
            )
        if not isinstance(self.body_points, Mapping):
            raise TrackError(RejectReason.TYPE, "body_points must map names to positions")
        if len(self.body_points) > MAX_TRACK_BODY_POINTS:
            raise TrackError(
                RejectReason.OUT_OF_RANGE, f"more than {MAX_TRACK_BODY_POINTS} body points"
            )
        for name, point in self.body_points.items():
            if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
                raise TrackError(RejectReason.TYPE, f"body point name {name!r} is not valid")
            if type(point) is not type(self.position):
                raise TrackError(
                    RejectReason.TYPE, f"body point {name!r} is not in the frame of position"
                )
        object.__setattr__(self, "body_points", MappingProxyType(dict(self.body_points)))

    @property
    def frame(self) -> str:
        """``"ned"`` or ``"wgs84"``, the frame of every position in the track."""
        return "ned" if isinstance(self.position, PositionNed) else "wgs84"


@dataclass(frozen=True)
class LocalTrack:
    """A validated track in the autopilot's local NED frame, ready for the filter.

    ``rotation_frd_to_ned`` is present when the track carried an orientation; ``heading_rad``
    when it carried either an orientation or a heading. The covariance is in NED axes [m^2].
    """

    target_id: str
    stamp_s: float
    position_ned_m: FloatArray
    position_covariance_ned_m2: FloatArray | None = None
    velocity_ned_m_s: FloatArray | None = None
    rotation_frd_to_ned: FloatArray | None = None
    heading_rad: float | None = None
    body_points_ned_m: Mapping[str, FloatArray] = field(
        default_factory=lambda: MappingProxyType({})
    )

    @property
    def tilt_rad(self) -> tuple[float, float] | None:
        """(roll, pitch) [rad] of the carried orientation, if any."""
        if self.rotation_frd_to_ned is None:
            return None
        roll, pitch, _ = rotation_to_rpy(self.rotation_frd_to_ned)
        return roll, pitch


# ----------------------------------------------------------------------------- parsing


def parse_track(
    payload: bytes | bytearray | memoryview | str | Mapping[str, Any],
    *,
    expected_id: str | None = None,
) -> TargetTrack:
    """Parse a ``cinepilot/target/1`` payload (raw bytes/str or a JSON-decoded dict).

    ``expected_id`` is the ``<id>`` of the Zenoh key the payload arrived on; a payload
    claiming another id is rejected. Raises :class:`TrackError` and nothing else.
    """
    obj = _decode(payload) if not isinstance(payload, Mapping) else payload
    if not isinstance(obj, Mapping):
        raise TrackError(
            RejectReason.NOT_OBJECT, f"payload is a {type(obj).__name__}, not an object"
        )
    for key in obj:
        if not isinstance(key, str) or key not in _REQUIRED + _OPTIONAL:
            raise TrackError(RejectReason.UNKNOWN_FIELD, f"unknown field {key!r}")
    if "schema" not in obj:
        raise TrackError(RejectReason.SCHEMA, "missing 'schema'")
    if not isinstance(obj["schema"], str) or obj["schema"] != SCHEMA_ID:
        raise TrackError(
            RejectReason.SCHEMA, f"schema {obj['schema']!r} is not supported (want {SCHEMA_ID!r})"
        )
    for key in _REQUIRED:
        if key not in obj:
            raise TrackError(RejectReason.MISSING_FIELD, f"missing {key!r}")
    target_id = obj["id"]
    if not isinstance(target_id, str):
        raise TrackError(RejectReason.TYPE, "'id' must be a string")
    if expected_id is not None and target_id != expected_id:
        raise TrackError(RejectReason.ID, f"id {target_id!r} arrived on key of {expected_id!r}")
    frame = obj["frame"]
    if not isinstance(frame, str) or frame not in ("ned", "wgs84"):
        raise TrackError(RejectReason.TYPE, f"frame {frame!r} must be 'ned' or 'wgs84'")
    position = _parse_position(obj["position"], frame, "position")
    body_raw = obj.get("body_points", {})
    if not isinstance(body_raw, Mapping):
        raise TrackError(RejectReason.TYPE, "'body_points' must be an object")
    if len(body_raw) > MAX_TRACK_BODY_POINTS:
        raise TrackError(
            RejectReason.OUT_OF_RANGE, f"more than {MAX_TRACK_BODY_POINTS} body points"
        )
    body_points: dict[str, Position] = {}
    for name, raw in body_raw.items():
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise TrackError(RejectReason.TYPE, f"body point name {name!r} is not valid")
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
    return json.dumps(track_to_dict(track), allow_nan=False, separators=(",", ":")).encode()


# ------------------------------------------------------------------ context validation


def localise_track(
    track: TargetTrack,
    *,
    now_s: float,
    settings: TrackerSettings,
    plane: LocalTangentPlane | None,
) -> LocalTrack:
    """Check a track against the present and the configured bounds; convert it to NED.

    ``now_s`` is the caller's clock (the same time base as ``stamp_s``). ``plane`` is the
    autopilot's local frame, needed for wgs84 tracks. Raises :class:`TrackError`.
    """
    if track.stamp_s > now_s + settings.future_tolerance_s:
        raise TrackError(
            RejectReason.FUTURE,
            f"stamp {track.stamp_s:.3f} s is {track.stamp_s - now_s:.3f} s ahead",
        )
    if track.stamp_s < now_s - settings.max_track_age_s:
        raise TrackError(
            RejectReason.TOO_OLD,
            f"stamp {track.stamp_s:.3f} s is {now_s - track.stamp_s:.3f} s old",
        )

    if isinstance(track.position, GeodeticPosition):
        if plane is None:
            raise TrackError(RejectReason.NO_ORIGIN, "wgs84 track before the origin is known")
        position = plane.to_ned(track.position)
        # Vectors given in the target's own NED axes, re-expressed in the origin's.
        to_origin = plane.rotation_from_local_ned(track.position)
        body = {n: plane.to_ned(_as_geodetic(p)) for n, p in track.body_points.items()}
    else:
        position = track.position.as_array()
        to_origin = np.eye(3)
        body = {n: _as_ned(p).as_array() for n, p in track.body_points.items()}

    distance = float(np.linalg.norm(position))
    if distance > settings.max_distance_m:
        raise TrackError(
            RejectReason.OUT_OF_RANGE,
            f"position is {distance:.0f} m from the origin (max {settings.max_distance_m:.0f} m)",
        )

    velocity = None
    if track.velocity_ned_m_s is not None:
        velocity = to_origin @ np.asarray(track.velocity_ned_m_s)
        speed = float(np.linalg.norm(velocity))
        if speed > settings.max_speed_m_s:
            raise TrackError(
                RejectReason.OUT_OF_RANGE,
                f"speed {speed:.1f} m/s exceeds {settings.max_speed_m_s:.1f} m/s",
            )

    rotation = None
    heading = track.heading_rad
    if track.orientation_wxyz is not None:
        norm = float(np.linalg.norm(track.orientation_wxyz))
        if abs(norm - 1.0) > settings.quaternion_norm_tolerance:
            raise TrackError(
                RejectReason.QUATERNION,
                f"orientation_wxyz norm {norm:.4f} is not within "
                f"{settings.quaternion_norm_tolerance} of 1",
            )
        rotation = to_origin @ quaternion_to_rotation(track.orientation_wxyz)
        heading = rotation_to_rpy(rotation)[2]
    elif heading is not None:
        # The target's north, seen from the origin, is turned by the meridian convergence.
        heading = float(wrap_angle(heading + math.atan2(to_origin[1, 0], to_origin[0, 0])))

    covariance = None
    if track.position_covariance_m2 is not None:
        covariance = to_origin @ np.asarray(track.position_covariance_m2) @ to_origin.T
        largest = float(np.linalg.eigvalsh(covariance)[-1])
        if largest > settings.max_position_std_m**2:
            raise TrackError(
                RejectReason.COVARIANCE,
                f"position std {math.sqrt(largest):.2f} m exceeds {settings.max_position_std_m} m",
            )

    for name, point in body.items():
        offset = float(np.linalg.norm(point - position))
        if offset > settings.max_body_point_distance_m:
            raise TrackError(
                RejectReason.OUT_OF_RANGE,
                f"body point {name!r} is {offset:.1f} m from the target "
                f"(max {settings.max_body_point_distance_m} m)",
            )

    return LocalTrack(
        target_id=track.target_id,
        stamp_s=track.stamp_s,
        position_ned_m=_frozen(position),
        position_covariance_ned_m2=None if covariance is None else _frozen(covariance),
        velocity_ned_m_s=None if velocity is None else _frozen(velocity),
        rotation_frd_to_ned=None if rotation is None else _frozen(rotation),
        heading_rad=heading,
        body_points_ned_m=MappingProxyType({n: _frozen(p) for n, p in body.items()}),
    )


# ---------------------------------------------------------------------------- helpers


def _decode(payload: bytes | bytearray | memoryview | str) -> Any:
    try:
        return strict_json.decode(payload, MAX_PAYLOAD_BYTES)
    except strict_json.StrictJsonError as exc:
        raise TrackError(RejectReason(exc.kind), exc.detail) from None


def _number(value: Any, name: str) -> float:
    try:
        return strict_json.number(value, name)
    except strict_json.StrictJsonError as exc:
        raise TrackError(RejectReason(exc.kind), exc.detail) from None


_finite = _number


def _vector(value: Any, size: int, name: str) -> Any:
    if not isinstance(value, (list, tuple)) or len(value) != size:
        raise TrackError(RejectReason.TYPE, f"{name} must be a list of {size} numbers")
    return tuple(_number(v, f"{name}[{i}]") for i, v in enumerate(value))


def _optional_vector(obj: Mapping[str, Any], name: str, size: int) -> Any:
    return _vector(obj[name], size, name) if name in obj else None


def _parse_matrix3(value: Any) -> Matrix3:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise TrackError(RejectReason.TYPE, "position_covariance_m2 must be a 3x3 list")
    rows = [_vector(row, 3, f"position_covariance_m2[{i}]") for i, row in enumerate(value)]
    return (rows[0], rows[1], rows[2])


def _covariance(value: Any) -> Matrix3:
    matrix = _parse_matrix3(value)
    c = np.array(matrix, dtype=float)
    scale = max(1.0, float(np.max(np.abs(c))))
    if float(np.max(np.abs(c - c.T))) > 1e-9 * scale:
        raise TrackError(RejectReason.COVARIANCE, "position_covariance_m2 is not symmetric")
    smallest = float(np.linalg.eigvalsh(0.5 * (c + c.T))[0])
    if smallest < -1e-9 * scale:
        raise TrackError(
            RejectReason.COVARIANCE,
            f"position_covariance_m2 is not positive semi-definite (eigenvalue {smallest:.3g})",
        )
    return matrix


def _parse_position(value: Any, frame: str, name: str) -> Position:
    if frame == "ned":
        v = _vector(value, 3, name)
        return PositionNed(v[0], v[1], v[2])
    if not isinstance(value, Mapping):
        raise TrackError(RejectReason.TYPE, f"{name} must be an object {{lat_deg, lon_deg, alt_m}}")
    for key in value:
        if key not in _WGS84_KEYS:
            raise TrackError(RejectReason.UNKNOWN_FIELD, f"unknown field {name}.{key!r}")
    for key in _WGS84_KEYS:
        if key not in value:
            raise TrackError(RejectReason.MISSING_FIELD, f"missing {name}.{key}")
    lat, lon, alt = (_number(value[k], f"{name}.{k}") for k in _WGS84_KEYS)
    try:
        return GeodeticPosition(lat, lon, alt)
    except GeodesyError as exc:
        raise TrackError(RejectReason.OUT_OF_RANGE, f"{name}: {exc}") from None


def _position_to_json(position: Position) -> Any:
    if isinstance(position, PositionNed):
        return [position.north_m, position.east_m, position.down_m]
    return {"lat_deg": position.lat_deg, "lon_deg": position.lon_deg, "alt_m": position.alt_m}


def _as_geodetic(position: Position) -> GeodeticPosition:
    if not isinstance(position, GeodeticPosition):  # excluded by TargetTrack's invariants
        raise TrackError(RejectReason.TYPE, "body point is not a wgs84 position")
    return position


def _as_ned(position: Position) -> PositionNed:
    if not isinstance(position, PositionNed):  # excluded by TargetTrack's invariants
        raise TrackError(RejectReason.TYPE, "body point is not an ned position")
    return position


def _frozen(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out
