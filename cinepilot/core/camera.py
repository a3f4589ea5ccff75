"""Pinhole projection with a zoom lens (paper section IV-B).

K = [[beta f, s, c_u], [0, beta f, c_v], [0, 0, 1]] with beta = W_px / W_mm pixels per
millimetre of sensor. The paper's Table II swaps the sensor sides and lists the aspect
ratio under beta; SPEC section 2 fixes it: 23.76 mm x 13.365 mm, 960 x 540 px, so
beta = 40.40 px/mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cinepilot.core import backend as B
from cinepilot.core.geometry import FloatArray, world_to_camera
from cinepilot.core.optics import DEFAULT_COC_MM


class CameraModelError(ValueError):
    """Sensor and image sizes that do not describe a square-pixel camera."""


@dataclass(frozen=True)
class CameraModel:
    """Sensor and image geometry; the lens state (focal length) is passed per call."""

    width_px: int = 960
    height_px: int = 540
    sensor_width_mm: float = 23.76
    sensor_height_mm: float = 13.365
    coc_mm: float = DEFAULT_COC_MM
    skew: float = 0.0

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px", "sensor_width_mm", "sensor_height_mm", "coc_mm"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise CameraModelError(f"{name} must be > 0, got {value!r}")
        beta_w = self.width_px / self.sensor_width_mm
        beta_h = self.height_px / self.sensor_height_mm
        if abs(beta_w - beta_h) > 0.01 * beta_w:
            raise CameraModelError(
                f"pixels are not square: {beta_w:.3f} px/mm across, {beta_h:.3f} px/mm down; "
                "check that sensor width and height are not swapped"
            )

    @property
    def pixels_per_mm(self) -> float:
        """beta = W_px / W_mm."""
        return self.width_px / self.sensor_width_mm

    @property
    def principal_point_px(self) -> tuple[float, float]:
        return self.width_px / 2.0, self.height_px / 2.0

    def intrinsics(self, focal_length_mm: float) -> FloatArray:
        """The calibration matrix K for a focal length."""
        fx = self.pixels_per_mm * focal_length_mm
        cu, cv = self.principal_point_px
        return np.array([[fx, self.skew, cu], [0.0, fx, cv], [0.0, 0.0, 1.0]])

    def normalised_to_pixels(self, x: float, y: float) -> tuple[float, float]:
        """Image position in [0, 1] x [0, 1] (left-top origin) to pixels."""
        return x * self.width_px, y * self.height_px

    def pixels_to_normalised(self, u: float, v: float) -> tuple[float, float]:
        return u / self.width_px, v / self.height_px


def project_optical(camera: CameraModel, point_optical_m: Any, focal_length_mm: Any) -> Any:
    """Pixel (u, v) of a point in the optical frame; the depth must be > 0."""
    fx = camera.pixels_per_mm * focal_length_mm
    cu, cv = camera.principal_point_px
    x, y, z = point_optical_m[0], point_optical_m[1], point_optical_m[2]
    u = fx * x / z + camera.skew * y / z + cu
    v = fx * y / z + cv
    return B.vector([u, v])


def project(
    camera: CameraModel,
    rotation: Any,
    camera_ned_m: Any,
    point_ned_m: Any,
    focal_length_mm: Any,
) -> Any:
    """Pixel (u, v) of a world point seen by a camera at ``camera_ned_m`` with ``rotation``.

    ``rotation`` maps optical-frame vectors to NED (see :mod:`cinepilot.core.geometry`).
    """
    return project_optical(
        camera, world_to_camera(rotation, camera_ned_m, point_ned_m), focal_length_mm
    )


def depth_m(rotation: Any, camera_ned_m: Any, point_ned_m: Any) -> Any:
    """Depth of a world point along the optical axis, metres (negative: behind)."""
    return world_to_camera(rotation, camera_ned_m, point_ned_m)[2]


def in_frame(camera: CameraModel, uv_px: Any, margin_px: float = 0.0) -> bool:
    u, v = float(uv_px[0]), float(uv_px[1])
    return (
        -margin_px <= u <= camera.width_px + margin_px
        and -margin_px <= v <= camera.height_px + margin_px
    )
