"""The ``[camera]`` and ``[lens]`` tables: the image sensor and the lens's ranges.

Defaults are those of :class:`~cinepilot.core.camera.CameraModel` and
:class:`~cinepilot.control.settings.LensLimits`, so the file and the code have one source
of truth; a fixed lens is a range of one value.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, StrictInt, ValidationInfo, field_validator

from cinepilot.config.types import PositiveReal, Section, build
from cinepilot.control.settings import (
    Bounds,
    LensLimits,
)
from cinepilot.core.camera import CameraModel, CameraModelError

# Defaults come from the controller's and camera's own dataclasses: one source of truth.
_LENS = LensLimits()
_CAMERA = CameraModel()


class CameraConfig(Section):
    """The image sensor (paper Table II, as SPEC section 2 corrects it)."""

    width_px: StrictInt = Field(default=_CAMERA.width_px, ge=16, le=16384)
    """Image width, pixels."""
    height_px: StrictInt = Field(default=_CAMERA.height_px, ge=16, le=16384)
    """Image height, pixels."""
    sensor_width_mm: PositiveReal = Field(default=_CAMERA.sensor_width_mm, le=100.0)
    """Sensor width, millimetres."""
    sensor_height_mm: PositiveReal = Field(default=_CAMERA.sensor_height_mm, le=100.0)
    """Sensor height, millimetres."""
    coc_mm: PositiveReal = Field(default=_CAMERA.coc_mm, le=0.2)
    """Circle of confusion, millimetres."""

    @field_validator("sensor_height_mm")
    @classmethod
    def _square_pixels(cls, v: float, info: ValidationInfo) -> float:
        d = info.data
        if {"width_px", "height_px", "sensor_width_mm"} <= d.keys():
            try:
                CameraModel(d["width_px"], d["height_px"], d["sensor_width_mm"], v)
            except CameraModelError as exc:
                raise ValueError(str(exc)) from None
        return v

    def camera_model(self) -> CameraModel:
        return build(CameraModel, self)


def _check_range(v: tuple[float, float], unit: str) -> tuple[float, float]:
    low, high = v
    if low > high:
        raise ValueError(
            f"range inverted: write [minimum, maximum], i.e. [{high:g}, {low:g}] {unit}"
        )
    return v


class LensConfig(Section):
    """Lens ranges, rate limits, and who drives the lens."""

    focal_length_range_mm: tuple[PositiveReal, PositiveReal] = (
        _LENS.focal_length_mm.low,
        _LENS.focal_length_mm.high,
    )
    """[min, max] focal length, millimetres."""
    focus_distance_range_m: tuple[PositiveReal, PositiveReal] = (
        _LENS.focus_distance_m.low,
        _LENS.focus_distance_m.high,
    )
    """[min, max] focus distance, metres."""
    f_number_range: tuple[PositiveReal, PositiveReal] = (_LENS.f_number.low, _LENS.f_number.high)
    """[min, max] aperture, f-number (dimensionless)."""
    max_focal_rate_mm_s: PositiveReal = _LENS.focal_rate_mm_s
    """Fastest zoom, millimetres of focal length per second."""
    max_focus_rate_m_s: PositiveReal = _LENS.focus_rate_m_s
    """Fastest focus pull, metres of focus distance per second."""
    max_f_number_rate_1_s: PositiveReal = _LENS.f_number_rate_1_s
    """Fastest iris change, f-number units per second."""
    backend: Literal["zenoh", "mavlink_camera", "none"] = "zenoh"
    """Who drives the lens: 'zenoh' (lens controller), 'mavlink_camera' (zoom and focus by
    MAVLink camera protocol, iris over Zenoh) or 'none' (a fixed lens: pin every range)."""

    @field_validator("focal_length_range_mm", "f_number_range")
    @classmethod
    def _range(cls, v: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
        return _check_range(v, "mm" if info.field_name == "focal_length_range_mm" else "")

    @field_validator("focus_distance_range_m")
    @classmethod
    def _focus_range(cls, v: tuple[float, float], info: ValidationInfo) -> tuple[float, float]:
        _check_range(v, "m")
        focal = info.data.get("focal_length_range_mm")
        if focal is not None and v[0] * 1000.0 <= focal[1]:
            raise ValueError(
                f"the closest focus ({v[0]} m) must exceed the longest focal length "
                f"({focal[1]} mm): the thin-lens model cannot focus closer than f"
            )
        return v

    @field_validator("backend")
    @classmethod
    def _fixed_lens(cls, v: str, info: ValidationInfo) -> str:
        if v != "none":
            return v
        loose = [
            name
            for name in ("focal_length_range_mm", "focus_distance_range_m", "f_number_range")
            if name in info.data and info.data[name][0] != info.data[name][1]
        ]
        if loose:
            raise ValueError(
                "backend 'none' means nothing drives the lens, so it cannot change: pin "
                f"{', '.join(loose)} to [value, value] (e.g. focal_length_range_mm = [35, 35])"
            )
        return v

    def lens_limits(self) -> LensLimits:
        return LensLimits(
            focal_length_mm=Bounds(*self.focal_length_range_mm),
            focus_distance_m=Bounds(*self.focus_distance_range_m),
            f_number=Bounds(*self.f_number_range),
            focal_rate_mm_s=self.max_focal_rate_mm_s,
            focus_rate_m_s=self.max_focus_rate_m_s,
            f_number_rate_1_s=self.max_f_number_rate_1_s,
        )
