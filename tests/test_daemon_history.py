"""The camera's history against hand-made histories: interpolation, SO(3), its bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cinepilot.core.geometry import rotation_to_rpy, rpy_to_rotation
from cinepilot.daemon.history import (
    CameraHistory,
    GimbalSample,
    LensSample,
    OutsideHistory,
    PoseSample,
    Series,
    interpolate_lens,
    slerp_rotation,
)


def pose(t: float, north_m: float, yaw_rad: float, vn: float = 0.0) -> PoseSample:
    return PoseSample(t, np.array([north_m, 0.0, -5.0]), np.array([vn, 0.0, 0.0]),
                      np.asarray(rpy_to_rotation(0.0, 0.0, yaw_rad), float))  # fmt: skip


def test_pose_between_two_samples_is_interpolated_linearly_and_on_the_geodesic() -> None:
    h = CameraHistory()
    h.poses.add(pose(10.0, 0.0, 0.0, vn=1.0))
    h.poses.add(pose(10.2, 2.0, 0.4, vn=3.0))
    p = h.poses.at(10.05)
    assert p.stamp_s == 10.05
    np.testing.assert_allclose(p.position_ned_m, [0.5, 0.0, -5.0], atol=1e-12)
    np.testing.assert_allclose(p.velocity_ned_m_s, [1.5, 0.0, 0.0], atol=1e-12)
    # A quarter of the way in yaw, and still a rotation.
    assert rotation_to_rpy(p.rotation_ned_frd)[2] == pytest.approx(0.1, abs=1e-12)
    r = p.rotation_ned_frd
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


def test_slerp_takes_the_short_way_across_north() -> None:
    # From yaw +170 deg to -170 deg is 20 deg through 180, not 340 deg through 0.
    a = np.asarray(rpy_to_rotation(0.0, 0.0, math.radians(170.0)), float)
    b = np.asarray(rpy_to_rotation(0.0, 0.0, math.radians(-170.0)), float)
    mid = slerp_rotation(a, b, 0.5)
    assert abs(abs(rotation_to_rpy(mid)[2]) - math.pi) < 1e-9
    # Rotations about two axes: the midpoint is equally far (in angle) from both ends.
    c = np.asarray(rpy_to_rotation(0.3, -0.6, 1.0), float)
    m = slerp_rotation(a, c, 0.5)

    def angle(x: np.ndarray, y: np.ndarray) -> float:
        return math.acos(max(-1.0, min(1.0, (np.trace(x.T @ y) - 1.0) / 2.0)))

    assert angle(a, m) == pytest.approx(angle(m, c), abs=1e-9)
    assert angle(a, m) + angle(m, c) == pytest.approx(angle(a, c), abs=1e-9)


def test_exact_stamps_give_the_samples() -> None:
    h = CameraHistory()
    for k in range(5):
        h.poses.add(pose(k * 0.1, float(k), 0.1 * k))
    for k in range(5):
        got = h.poses.at(k * 0.1)
        np.testing.assert_allclose(got.position_ned_m[0], float(k), atol=1e-12)


def test_outside_the_history_is_refused_with_its_span() -> None:
    s: Series[LensSample] = Series("lens state", interpolate_lens)
    with pytest.raises(OutsideHistory) as empty:
        s.at(1.0)
    assert math.isnan(empty.value.first_s)
    s.add(LensSample(1.0, 35.0, 5.0, 4.0))
    s.add(LensSample(2.0, 45.0, 7.0, 2.0))
    assert s.at(1.5) == LensSample(1.5, 40.0, 6.0, 3.0)
    for stamp in (0.99, 2.01):
        with pytest.raises(OutsideHistory) as outside:
            s.at(stamp)
        assert (outside.value.first_s, outside.value.last_s) == (1.0, 2.0)
        assert "lens state" in str(outside.value)


def test_history_is_bounded_in_span_and_count_and_ignores_repeats() -> None:
    s: Series[LensSample] = Series("lens state", interpolate_lens, span_s=1.0, max_samples=8)
    assert s.add(LensSample(0.0, 35.0, 5.0, 4.0))
    assert not s.add(LensSample(0.0, 36.0, 5.0, 4.0))  # the same stamp again
    assert not s.add(LensSample(-1.0, 36.0, 5.0, 4.0))  # older than the newest
    assert not s.add(LensSample(math.nan, 36.0, 5.0, 4.0))
    for k in range(1, 31):
        s.add(LensSample(0.1 * k, 35.0, 5.0, 4.0))
    assert len(s) == 8
    first, last = s.span
    assert last == pytest.approx(3.0) and last - first <= 1.0
    span = Series("lens state", interpolate_lens, span_s=1.0, max_samples=100)
    for k in range(31):
        span.add(LensSample(0.1 * k, 35.0, 5.0, 4.0))
    assert span.span[1] - span.span[0] <= 1.0 + 1e-9 and len(span) == 11


def test_camera_at_joins_the_streams_and_names_the_one_missing() -> None:
    h = CameraHistory()
    h.poses.add(pose(1.0, 0.0, 0.0))
    h.poses.add(pose(2.0, 1.0, 0.0))
    look = np.asarray(rpy_to_rotation(0.0, -0.5, 0.0), float)
    h.gimbal.add(GimbalSample(0.5, look))
    h.gimbal.add(GimbalSample(2.5, look))
    with pytest.raises(OutsideHistory, match="lens state"):
        h.camera_at(1.5)
    h.lens.add(LensSample(1.0, 35.0, 5.0, 4.0))
    h.lens.add(LensSample(3.0, 55.0, 5.0, 4.0))
    cam = h.camera_at(1.5)
    assert cam.stamp_s == 1.5 and cam.lens.focal_length_mm == pytest.approx(40.0)
    np.testing.assert_allclose(cam.gimbal.rotation_ned_optical, look, atol=1e-12)
    np.testing.assert_allclose(cam.pose.position_ned_m, [0.5, 0.0, -5.0], atol=1e-12)
    with pytest.raises(OutsideHistory, match="vehicle pose"):
        h.camera_at(2.2)
