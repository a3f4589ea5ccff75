"""The CineMPC cost terms (paper eqs. 9, 12 and 13), one definition for numbers and symbols.

Each function returns a scalar cost for one step. Units: pixels, metres, f-numbers as in
:mod:`cinepilot.core.optics` and :mod:`cinepilot.core.camera`.
"""

from __future__ import annotations

from typing import Any

from cinepilot.core import backend as B
from cinepilot.core.camera import CameraModel, project_optical
from cinepilot.core.geometry import world_to_camera
from cinepilot.core.optics import inverse_far_limit_per_m, near_limit_m


def dof_cost(
    focal_length_mm: Any,
    f_number: Any,
    focus_distance_m: Any,
    coc_mm: float,
    desired_near_m: Any,
    desired_inverse_far_per_m: Any,
    far_scale_m2: Any,
    near_weight: Any,
    far_weight: Any,
) -> Any:
    """J_DoF = w_n (Dn - Dn*)^2 + w_f (s (1/Df - 1/Df*))^2.

    The far term is penalised in inverse distance (see :mod:`cinepilot.core.optics`),
    scaled by ``s = Df*^2`` so that near the optimum it equals the paper's
    ``w_f (Df - Df*)^2`` (d(1/D) = -dD / D^2). A desired far limit at infinity is
    ``1/Df* = 0``; then the caller picks a finite scale (e.g. the hyperfocal distance
    squared) because ``Df*^2`` is infinite.
    """
    dn = near_limit_m(focal_length_mm, f_number, focus_distance_m, coc_mm)
    inv_df = inverse_far_limit_per_m(focal_length_mm, f_number, focus_distance_m, coc_mm)
    near_err = dn - desired_near_m
    far_err = far_scale_m2 * (inv_df - desired_inverse_far_per_m)
    return near_weight * near_err**2 + far_weight * far_err**2


def smooth_max(x: Any, floor: float, sharpness: float = 0.1) -> Any:
    """A smooth max(x, floor): within ``sharpness`` of the true max, differentiable."""
    d = x - floor
    return floor + 0.5 * (d + B.sqrt(d * d + sharpness * sharpness))


def image_point_error_px(
    camera: CameraModel,
    rotation: Any,
    camera_ned_m: Any,
    focal_length_mm: Any,
    point_ned_m: Any,
    desired_px: Any,
) -> Any:
    """Pixel-scaled bearing error of a world point against where it should appear.

    Choice made here: the controller does not penalise ``im - im*`` through the
    perspective division (which blows up, and changes sign, as a point crosses the image
    plane) but the difference of unit bearing vectors in the optical frame,
    ``beta f (q/|q| - r*/|r*|)`` with ``r* = K^-1 [u*, v*, 1]``, 3 components. It is zero
    exactly when the point projects onto ``im*`` in front of the camera, is bounded and
    smooth everywhere (a point behind the camera pulls the camera round instead of
    pushing it away), and equals the pixel error to first order near the image centre.
    Evaluation always uses the true projection (:func:`cinepilot.core.camera.project`).
    """
    fx = camera.pixels_per_mm * focal_length_mm
    cu, cv = camera.principal_point_px
    q = world_to_camera(rotation, camera_ned_m, point_ned_m)
    b = q / B.sqrt(B.sum_squares(q) + 1e-9)
    r = B.vector([(desired_px[0] - cu) / fx, (desired_px[1] - cv) / fx, 1.0])
    b_star = r / B.sqrt(B.sum_squares(r))
    return fx * (b - b_star)


def image_cost(
    camera: CameraModel,
    rotation: Any,
    camera_ned_m: Any,
    focal_length_mm: Any,
    point_ned_m: Any,
    desired_px: Any,
    weight: Any,
    huber_px: float | None = None,
) -> Any:
    """One point's share of J_im: ``w |e|^2`` in pixels squared (see the error above).

    With ``huber_px`` = delta, the pseudo-Huber ``w 2 delta (sqrt(|e|^2 + delta^2) - delta)``:
    the same as ``w |e|^2`` to second order, but growing only linearly beyond ``delta``,
    so that a point far from its place pulls the camera with a bounded force.
    """
    e = image_point_error_px(
        camera, rotation, camera_ned_m, focal_length_mm, point_ned_m, desired_px
    )
    return weight * pseudo_huber(B.sum_squares(e), huber_px)


def pseudo_huber(e2: Any, delta: float | None) -> Any:
    """``2 delta (sqrt(e2 + delta^2) - delta)``: ``e2`` near zero, ``2 delta |e|`` far off;
    ``e2`` itself when ``delta`` is None. Written as ``2 delta e2 / (sqrt(e2 + delta^2) +
    delta)`` (the same function): the difference of two near-equal roots lost digits for a
    small ``e2`` (3.5e-4 relative at e = 6e-5 px, delta = 98, found by the property test)."""
    if delta is None:
        return e2
    return 2.0 * delta * smooth_norm_minus_eps(e2, delta)


def smooth_norm_minus_eps(e2: Any, eps: float) -> Any:
    """``sqrt(e2 + eps^2) - eps`` without the cancellation: ``e2 / (sqrt(e2 + eps^2) + eps)``."""
    return e2 / (B.sqrt(e2 + eps * eps) + eps)


def projection_error_px(
    camera: CameraModel,
    rotation: Any,
    camera_ned_m: Any,
    focal_length_mm: Any,
    point_ned_m: Any,
    desired_px: Any,
) -> Any:
    """True pixel error ``im - im*`` (the paper's J_im residual), for evaluation."""
    q = world_to_camera(rotation, camera_ned_m, point_ned_m)
    uv = project_optical(camera, q, focal_length_mm)
    return B.vector([uv[0] - desired_px[0], uv[1] - desired_px[1]])


def rotation_error_sq(rotation: Any, desired_rotation: Any) -> Any:
    """``||R_dt^T - R*_dt||_F^2`` written as ``||R - R_t R*_dt^T||_F^2`` (orthogonal invariance)."""
    return B.sum_squares(rotation - desired_rotation)


def rotation_cost(rotation: Any, desired_rotation: Any, weight: Any, smoothing: float) -> Any:
    """w_R times the pseudo-Huber Frobenius error ``sqrt(e^2 + eps^2) - eps``.

    Behaves like the paper's plain norm away from zero and is smooth at zero.
    """
    e2 = rotation_error_sq(rotation, desired_rotation)
    return weight * smooth_norm_minus_eps(e2, smoothing)


def distance_m(camera_ned_m: Any, target_ned_m: Any) -> Any:
    """Camera-to-target distance, smoothed by 1 mm at zero (never reached: min distance)."""
    d = camera_ned_m - target_ned_m
    return B.sqrt(B.sum_squares(d) + 1e-6)


def distance_cost(camera_ned_m: Any, target_ned_m: Any, desired_m: Any, weight: Any) -> Any:
    """w_d (d - d*)^2 with the distance measured from the camera."""
    return weight * (distance_m(camera_ned_m, target_ned_m) - desired_m) ** 2
