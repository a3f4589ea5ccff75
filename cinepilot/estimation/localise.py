"""A parsed track checked against the receiver's present and brought into local NED.

:func:`localise_track` is the estimator's side of the ``cinepilot/target/1`` schema
(:mod:`cinepilot.messages.targets`): the message is valid on its own, and here it is
judged against what only the receiver knows: its clock (``future``, ``too_old``), the
configured bounds (distance, speed, covariance, body-point spread: ``out_of_range``,
``covariance``, ``quaternion``) and the autopilot's origin (``no_origin``). A wgs84 track's
vectors are re-expressed in the origin's NED axes, so the filter sees one frame only.
Rejections raise :class:`~cinepilot.messages.errors.MessageError`, like the parser's.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np

from cinepilot.core.geodesy import GeodeticPosition, LocalTangentPlane
from cinepilot.core.geometry import (
    FloatArray,
    quaternion_to_rotation,
    rotation_to_rpy,
    wrap_angle,
)
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.targets import Position, PositionNed, TargetTrack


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


def localise_track(
    track: TargetTrack,
    *,
    now_s: float,
    settings: TrackerSettings,
    plane: LocalTangentPlane | None,
) -> LocalTrack:
    """Check a track against the present and the configured bounds; convert it to NED.

    ``now_s`` is the caller's clock (the same time base as ``stamp_s``). ``plane`` is the
    autopilot's local frame, needed for wgs84 tracks. Raises :class:`MessageError`.
    """
    if track.stamp_s > now_s + settings.future_tolerance_s:
        raise MessageError(
            Reason.FUTURE,
            f"stamp {track.stamp_s:.3f} s is {track.stamp_s - now_s:.3f} s ahead",
        )
    if track.stamp_s < now_s - settings.max_track_age_s:
        raise MessageError(
            Reason.TOO_OLD,
            f"stamp {track.stamp_s:.3f} s is {now_s - track.stamp_s:.3f} s old",
        )

    if isinstance(track.position, GeodeticPosition):
        if plane is None:
            raise MessageError(Reason.NO_ORIGIN, "wgs84 track before the origin is known")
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
        raise MessageError(
            Reason.OUT_OF_RANGE,
            f"position is {distance:.0f} m from the origin (max {settings.max_distance_m:.0f} m)",
        )

    velocity = None
    if track.velocity_ned_m_s is not None:
        velocity = to_origin @ np.asarray(track.velocity_ned_m_s)
        speed = float(np.linalg.norm(velocity))
        if speed > settings.max_speed_m_s:
            raise MessageError(
                Reason.OUT_OF_RANGE,
                f"speed {speed:.1f} m/s exceeds {settings.max_speed_m_s:.1f} m/s",
            )

    rotation = None
    heading = track.heading_rad
    if track.orientation_wxyz is not None:
        norm = float(np.linalg.norm(track.orientation_wxyz))
        if abs(norm - 1.0) > settings.quaternion_norm_tolerance:
            raise MessageError(
                Reason.QUATERNION,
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
            raise MessageError(
                Reason.COVARIANCE,
                f"position std {math.sqrt(largest):.2f} m exceeds {settings.max_position_std_m} m",
            )

    for name, point in body.items():
        offset = float(np.linalg.norm(point - position))
        if offset > settings.max_body_point_distance_m:
            raise MessageError(
                Reason.OUT_OF_RANGE,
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


def _as_geodetic(position: Position) -> GeodeticPosition:
    if not isinstance(position, GeodeticPosition):  # excluded by TargetTrack's invariants
        raise MessageError(Reason.TYPE, "body point is not a wgs84 position")
    return position


def _as_ned(position: Position) -> PositionNed:
    if not isinstance(position, PositionNed):  # excluded by TargetTrack's invariants
        raise MessageError(Reason.TYPE, "body point is not an ned position")
    return position


def _frozen(a: FloatArray) -> FloatArray:
    out = np.array(a, dtype=float)
    out.flags.writeable = False
    return out
