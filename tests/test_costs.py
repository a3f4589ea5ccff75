"""The cost terms' shapes: the pseudo-Huber image error against the paper's quadratic."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from cinepilot.core import costs
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import desired_camera_rotation

CAMERA = CameraModel()


@given(st.floats(0.0, 1e4), st.floats(1.0, 100.0))
# Found by this test (CI): sqrt(e^2 + delta^2) - delta lost digits for a small e.
@example(6.103515625e-05, 98.0)
@example(0.00390625, 98.0)
def test_pseudo_huber_is_the_square_near_zero_and_linear_far_off(e, delta):
    value = float(costs.pseudo_huber(e * e, delta))
    assert 0.0 <= value <= e * e * (1.0 + 1e-9) + 1e-12
    assert value >= 2.0 * delta * e - 2.0 * delta * delta - 1e-6
    if e <= 0.01 * delta:
        assert value == pytest.approx(e * e, rel=1e-4, abs=1e-12)
    # Its slope never exceeds 2 delta: the pull of a point far off is bounded.
    x = ca.SX.sym("x")
    slope = ca.Function("d", [x], [ca.jacobian(costs.pseudo_huber(x * x, delta), x)])
    assert abs(float(slope(e))) <= 2.0 * delta * (1.0 + 1e-9)


def test_without_a_scale_the_image_cost_is_the_papers_square():
    rotation = desired_camera_rotation(0.0, 0.0, 0.0)
    camera = np.zeros(3)
    point = np.array([10.0, 1.0, -0.5])
    desired = CAMERA.normalised_to_pixels(0.5, 0.5)
    e = costs.image_point_error_px(CAMERA, rotation, camera, 35.0, point, desired)
    quadratic = costs.image_cost(CAMERA, rotation, camera, 35.0, point, desired, 2.0)
    assert float(quadratic) == pytest.approx(2.0 * float(np.sum(e**2)))
    huber = costs.image_cost(CAMERA, rotation, camera, 35.0, point, desired, 2.0, 15.0)
    err = float(np.linalg.norm(e))
    assert err > 100.0  # far off: the pseudo-Huber cost is linear there
    assert float(huber) == pytest.approx(2.0 * 2.0 * 15.0 * (np.hypot(err, 15.0) - 15.0))
    assert float(huber) < 0.3 * float(quadratic)
