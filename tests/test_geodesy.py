"""WGS84 <-> ECEF <-> NED against hand-derived values and round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cinepilot.core.geodesy import (
    WGS84_A_M,
    WGS84_B_M,
    GeodesyError,
    GeodeticPosition,
    LocalTangentPlane,
    ecef_to_geodetic,
    ecef_to_ned_rotation,
    geodetic_to_ecef,
    geodetic_to_ned,
    ned_to_geodetic,
)

# Independent constants for hand computations (not the module's).
A = 6378137.0
INV_F = 298.257223563
B = A * (1.0 - 1.0 / INV_F)
E2_HAND = 1.0 - (B / A) ** 2


def meridian_radius(lat_deg: float) -> float:
    """M = a (1 - e^2) / (1 - e^2 sin^2 lat)^(3/2)."""
    s = math.sin(math.radians(lat_deg))
    return A * (1.0 - E2_HAND) / (1.0 - E2_HAND * s * s) ** 1.5


def normal_radius(lat_deg: float) -> float:
    """N = a^2 / sqrt(a^2 cos^2 lat + b^2 sin^2 lat) (the a^2/b^2 form, not the e^2 one)."""
    lat = math.radians(lat_deg)
    return A * A / math.sqrt((A * math.cos(lat)) ** 2 + (B * math.sin(lat)) ** 2)


def test_constants() -> None:
    assert WGS84_A_M == 6378137.0
    assert abs(WGS84_B_M - 6356752.314245) < 1e-6


def test_ecef_of_cardinal_points() -> None:
    np.testing.assert_allclose(geodetic_to_ecef(GeodeticPosition(0, 0, 0)), [A, 0, 0], atol=1e-6)
    np.testing.assert_allclose(
        geodetic_to_ecef(GeodeticPosition(0, 90, 100)), [0, A + 100, 0], atol=1e-6
    )
    np.testing.assert_allclose(
        geodetic_to_ecef(GeodeticPosition(90, 0, 0)), [0, 0, 6356752.314245], atol=1e-5
    )
    np.testing.assert_allclose(
        geodetic_to_ecef(GeodeticPosition(-90, 30, 50)), [0, 0, -(B + 50)], atol=1e-5
    )


def test_ecef_against_b_over_a_form() -> None:
    # z = (b^2/a^2 N + h) sin(lat): an algebraically different form of the same surface.
    lat, lon, h = 47.3977, 8.5456, 488.0
    n = normal_radius(lat)
    expected = [
        (n + h) * math.cos(math.radians(lat)) * math.cos(math.radians(lon)),
        (n + h) * math.cos(math.radians(lat)) * math.sin(math.radians(lon)),
        ((B / A) ** 2 * n + h) * math.sin(math.radians(lat)),
    ]
    np.testing.assert_allclose(
        geodetic_to_ecef(GeodeticPosition(lat, lon, h)), expected, rtol=0, atol=1e-6
    )


@pytest.mark.parametrize("lat_deg", [0.0, 45.0, -33.9, 60.0])
def test_small_offsets_match_radii_of_curvature(lat_deg: float) -> None:
    origin = GeodeticPosition(lat_deg, 7.0, 0.0)
    d = 1e-5
    north = geodetic_to_ned(GeodeticPosition(lat_deg + d, 7.0, 0.0), origin)
    east = geodetic_to_ned(GeodeticPosition(lat_deg, 7.0 + d, 0.0), origin)
    # Arc length = radius x angle; the chord differs by ~1e-7 m at this size.
    assert north[0] == pytest.approx(meridian_radius(lat_deg) * math.radians(d), abs=2e-6)
    assert abs(north[1]) < 1e-6
    assert east[1] == pytest.approx(
        normal_radius(lat_deg) * math.cos(math.radians(lat_deg)) * math.radians(d), abs=2e-6
    )
    assert abs(east[0]) < 1e-6


def test_the_classic_numbers() -> None:
    # 1e-5 deg of latitude is 1.1057 m at the equator and 1.1113 m at 45 deg.
    at_equator = geodetic_to_ned(GeodeticPosition(1e-5, 0, 0), GeodeticPosition(0, 0, 0))
    at_45 = geodetic_to_ned(GeodeticPosition(45.00001, 0, 0), GeodeticPosition(45, 0, 0))
    assert at_equator[0] == pytest.approx(1.10574, abs=1e-5)
    assert at_45[0] == pytest.approx(1.11132, abs=1e-5)


def test_altitude_scales_the_radius_and_maps_to_minus_down() -> None:
    origin = GeodeticPosition(45.0, 7.0, 300.0)
    north = geodetic_to_ned(GeodeticPosition(45.00001, 7.0, 300.0), origin)
    assert north[0] == pytest.approx((meridian_radius(45) + 300.0) * math.radians(1e-5), abs=2e-6)
    up = geodetic_to_ned(GeodeticPosition(45.0, 7.0, 312.5), origin)
    np.testing.assert_allclose(up, [0, 0, -12.5], atol=1e-8)


def test_earth_curvature_drops_distant_points() -> None:
    # 1 km north at the same altitude is below the tangent plane by ~d^2 / (2 M).
    origin = GeodeticPosition(45.0, 7.0, 0.0)
    angle = 1000.0 / meridian_radius(45.0)
    far = geodetic_to_ned(GeodeticPosition(45.0 + math.degrees(angle), 7.0, 0.0), origin)
    assert far[0] == pytest.approx(1000.0, abs=1e-3)
    assert far[2] == pytest.approx(1000.0**2 / (2.0 * meridian_radius(45.0)), abs=1e-3)


def test_ned_axes_at_the_equator_and_meridian() -> None:
    r = ecef_to_ned_rotation(0.0, 0.0)
    np.testing.assert_allclose(r, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)
    r = ecef_to_ned_rotation(37.0, -122.0)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_rotation_between_tangent_planes() -> None:
    origin = GeodeticPosition(0.0, 0.0, 0.0)
    plane = LocalTangentPlane(origin)
    np.testing.assert_allclose(plane.rotation_from_local_ned(origin), np.eye(3), atol=1e-15)
    # 1 km east at the equator the vertical tilts by 1000 / a about the north axis.
    east = GeodeticPosition(0.0, math.degrees(1000.0 / A), 0.0)
    r = plane.rotation_from_local_ned(east)
    angle = math.acos((np.trace(r) - 1.0) / 2.0)
    assert angle == pytest.approx(1000.0 / A, rel=1e-6)
    # Down at the far point leans east (towards the origin's +y) seen from the origin.
    assert r[1, 2] < 0.0


@pytest.mark.parametrize(
    "args",
    [(math.nan, 0, 0), (0, math.inf, 0), (91, 0, 0), (0, 181, 0), (0, 0, 1e6), (True, 0, 0)],
)
def test_invalid_positions_are_refused(args: tuple[float, float, float]) -> None:
    with pytest.raises(GeodesyError):
        GeodeticPosition(*args)


def test_non_finite_inputs_are_refused() -> None:
    with pytest.raises(GeodesyError):
        ecef_to_geodetic([math.nan, 0, 0])
    with pytest.raises(GeodesyError):
        ned_to_geodetic([0, math.inf, 0], GeodeticPosition(0, 0, 0))


lat = st.floats(-90, 90, allow_nan=False)
lon = st.floats(-180, 180, allow_nan=False)
alt = st.floats(-500, 20_000, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(lat, lon, alt)
def test_geodetic_ecef_round_trip(lat_deg: float, lon_deg: float, alt_m: float) -> None:
    p = GeodeticPosition(lat_deg, lon_deg, alt_m)
    back = ecef_to_geodetic(geodetic_to_ecef(p))
    assert back.lat_deg == pytest.approx(lat_deg, abs=1e-9)
    if abs(lat_deg) < 89.9999:  # longitude is meaningless at the poles
        dlon = (back.lon_deg - lon_deg + 180.0) % 360.0 - 180.0
        assert abs(dlon) < 1e-9
    assert back.alt_m == pytest.approx(alt_m, abs=1e-6)


@settings(max_examples=100, deadline=None)
@given(
    st.floats(-89, 89),
    lon,
    alt,
    st.lists(st.floats(-20_000, 20_000), min_size=3, max_size=3),
)
def test_ned_round_trip(lat_deg: float, lon_deg: float, alt_m: float, ned: list[float]) -> None:
    ned[2] = max(min(ned[2], 5_000.0), -5_000.0)
    plane = LocalTangentPlane(GeodeticPosition(lat_deg, lon_deg, alt_m))
    point = plane.to_geodetic(ned)
    np.testing.assert_allclose(plane.to_ned(point), ned, atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.floats(-80, 80), lon, st.floats(-1000, 1000), st.floats(-1000, 1000))
def test_distances_are_preserved_locally(
    lat_deg: float, lon_deg: float, north_m: float, east_m: float
) -> None:
    # The tangent plane is a rigid frame: ECEF distances equal NED distances.
    origin = GeodeticPosition(lat_deg, lon_deg, 100.0)
    plane = LocalTangentPlane(origin)
    point = plane.to_geodetic([north_m, east_m, 0.0])
    d_ecef = np.linalg.norm(geodetic_to_ecef(point) - geodetic_to_ecef(origin))
    assert d_ecef == pytest.approx(math.hypot(north_m, east_m), abs=1e-6)
