"""WGS84 geodetic <-> ECEF <-> local NED conversions. Pure: numbers in, numbers out.

The world frame of cinepilot is the autopilot's local NED frame, a local tangent plane
anchored at the autopilot's origin (GPS_GLOBAL_ORIGIN). A WGS84 position is converted
exactly, not with a flat-earth approximation: geodetic -> ECEF on the WGS84 ellipsoid ->
rotation into the NED axes of the origin. The inverse goes back through ECEF.

Altitudes: the ellipsoid conversion wants height above the ellipsoid, MAVLink and most
perception nodes give metres AMSL. Both the origin and the tracks are in AMSL here, and the
geoid undulation (up to +-100 m) is treated as the same constant at the origin and at the
target. Over the few hundred metres a shot spans this costs well under a centimetre: the
geoid's slope is below 1e-4 and the scale error from the offset radius is ~ N / R ~ 1.5e-5.
Do not mix AMSL and ellipsoidal heights between the origin and the tracks.

Frames: ECEF x towards (lat 0, lon 0), z towards the north pole, metres. NED at a point:
x north, y east, z down along the ellipsoid normal (geodetic, not geocentric, vertical).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cinepilot.core.geometry import FloatArray

#: WGS84 semi-major axis [m].
WGS84_A_M = 6378137.0
#: WGS84 flattening.
WGS84_F = 1.0 / 298.257223563
#: WGS84 semi-minor axis [m].
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
#: WGS84 first eccentricity squared.
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

#: Altitudes outside this range are not a place a drone or a person can be; they are
#: rejected so that a corrupt value cannot produce an absurd ECEF point.
MIN_ALTITUDE_M = -12_000.0
MAX_ALTITUDE_M = 100_000.0


class GeodesyError(ValueError):
    """A geodetic position or conversion input is invalid (non-finite or out of range)."""


@dataclass(frozen=True)
class GeodeticPosition:
    """A WGS84 position: latitude and longitude [deg], altitude [m AMSL, see module doc].

    Validated on construction: finite, |lat| <= 90, |lon| <= 180, altitude within
    [MIN_ALTITUDE_M, MAX_ALTITUDE_M].
    """

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        for name in ("lat_deg", "lon_deg", "alt_m"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise GeodesyError(f"{name} must be a number, got {type(value).__name__}")
            if not math.isfinite(value):
                raise GeodesyError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if abs(self.lat_deg) > 90.0:
            raise GeodesyError(f"lat_deg {self.lat_deg} is outside [-90, 90]")
        if abs(self.lon_deg) > 180.0:
            raise GeodesyError(f"lon_deg {self.lon_deg} is outside [-180, 180]")
        if not MIN_ALTITUDE_M <= self.alt_m <= MAX_ALTITUDE_M:
            raise GeodesyError(
                f"alt_m {self.alt_m} is outside [{MIN_ALTITUDE_M}, {MAX_ALTITUDE_M}]"
            )


def prime_vertical_radius_m(lat_deg: float) -> float:
    """Prime-vertical radius of curvature N(lat) of the WGS84 ellipsoid [m]."""
    s = math.sin(math.radians(lat_deg))
    return WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)


def geodetic_to_ecef(position: GeodeticPosition) -> FloatArray:
    """ECEF coordinates [m] of a WGS84 position."""
    lat = math.radians(position.lat_deg)
    lon = math.radians(position.lon_deg)
    n = prime_vertical_radius_m(position.lat_deg)
    h = position.alt_m
    cos_lat = math.cos(lat)
    return np.array(
        [
            (n + h) * cos_lat * math.cos(lon),
            (n + h) * cos_lat * math.sin(lon),
            (n * (1.0 - WGS84_E2) + h) * math.sin(lat),
        ]
    )


def ecef_to_geodetic(ecef_m: ArrayLike) -> GeodeticPosition:
    """WGS84 position of an ECEF point [m].

    Fixed-point iteration on latitude with the height written as
    ``p cos(lat) + z sin(lat) - a sqrt(1 - e2 sin^2 lat)``, which stays well conditioned at
    the poles (no division by cos(lat)). The contraction factor is ~e2, so a handful of
    iterations reach double precision for any terrestrial height.
    """
    e = np.asarray(ecef_m, dtype=float).reshape(3)
    if not np.all(np.isfinite(e)):
        raise GeodesyError(f"ECEF point {e.tolist()} is not finite")
    x, y, z = (float(v) for v in e)
    p = math.hypot(x, y)
    lon = math.atan2(y, x)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    for _ in range(20):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
        new_lat = math.atan2(z + WGS84_E2 * n * s, p)
        converged = abs(new_lat - lat) < 1e-15
        lat = new_lat
        if converged:
            break
    s, c = math.sin(lat), math.cos(lat)
    h = p * c + z * s - WGS84_A_M * math.sqrt(1.0 - WGS84_E2 * s * s)
    return GeodeticPosition(math.degrees(lat), math.degrees(lon), h)


def ecef_to_ned_rotation(lat_deg: float, lon_deg: float) -> FloatArray:
    """Rotation taking ECEF vectors into the NED axes at (lat, lon): ``v_ned = R @ v_ecef``.

    Rows are the north, east and down unit vectors expressed in ECEF.
    """
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array(
        [
            [-sl * co, -sl * so, cl],
            [-so, co, 0.0],
            [-cl * co, -cl * so, -sl],
        ]
    )


class LocalTangentPlane:
    """The NED frame anchored at a WGS84 origin (the autopilot's local frame).

    Built once per origin; conversions are then a subtraction and a 3x3 product.
    """

    def __init__(self, origin: GeodeticPosition) -> None:
        self.origin = origin
        self._origin_ecef_m = geodetic_to_ecef(origin)
        self._ned_from_ecef = ecef_to_ned_rotation(origin.lat_deg, origin.lon_deg)

    def to_ned(self, position: GeodeticPosition) -> FloatArray:
        """NED coordinates [m] of a WGS84 position, relative to the origin."""
        return self._ned_from_ecef @ (geodetic_to_ecef(position) - self._origin_ecef_m)

    def to_geodetic(self, ned_m: ArrayLike) -> GeodeticPosition:
        """WGS84 position of a point given in this NED frame [m]."""
        ned = np.asarray(ned_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(ned)):
            raise GeodesyError(f"NED point {ned.tolist()} is not finite")
        return ecef_to_geodetic(self._origin_ecef_m + self._ned_from_ecef.T @ ned)

    def rotation_from_local_ned(self, position: GeodeticPosition) -> FloatArray:
        """Rotation taking vectors in the NED axes *at ``position``* into this frame's axes.

        Velocities, orientations and covariances reported in the target's own local NED
        differ from the origin's NED by the angle between the two verticals (~1.6e-4 rad per
        kilometre); this rotation removes that difference.
        """
        local_from_ecef = ecef_to_ned_rotation(position.lat_deg, position.lon_deg)
        return self._ned_from_ecef @ local_from_ecef.T


def geodetic_to_ned(position: GeodeticPosition, origin: GeodeticPosition) -> FloatArray:
    """NED coordinates [m] of ``position`` in the tangent plane at ``origin``."""
    return LocalTangentPlane(origin).to_ned(position)


def ned_to_geodetic(ned_m: ArrayLike, origin: GeodeticPosition) -> GeodeticPosition:
    """WGS84 position of a point given in NED [m] relative to ``origin``."""
    return LocalTangentPlane(origin).to_geodetic(ned_m)
