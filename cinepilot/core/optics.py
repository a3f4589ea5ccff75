"""Thin-lens optics (paper section III-C and IV-A), in consistent units.

Lens quantities keep their trade units at the interface: focal length and circle of
confusion in millimetres, f-number dimensionless, distances in metres. Inside, all
lengths are converted to metres before they are combined (the paper mixes mm and m).

The far limit of sharpness ``Df = F (H - f) / (H - F)`` is infinite for ``F >= H``.
Choice made here (SPEC section 2): the controller never uses ``Df`` itself but its
inverse ``1/Df = (H - F) / (F (H - f))``, which is smooth everywhere on the lens range,
is zero at ``F = H`` and negative beyond (read: "the far limit is at infinity"). The
numeric helpers return ``math.inf`` explicitly for an infinite far limit; nothing here
divides by zero or produces NaN for inputs inside the valid domain, and inputs outside
it raise :class:`OpticsError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from cinepilot.core import backend as B

MM_PER_M = 1000.0
#: The paper's circle of confusion (Table II), millimetres.
DEFAULT_COC_MM = 0.03


class OpticsError(ValueError):
    """A lens quantity outside the domain where the thin-lens model is defined."""


def _check_positive(**values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
            raise OpticsError(f"{name} must be a finite number > 0, got {value!r}")


def _check_lens(focal_length_mm: float, f_number: float, focus_distance_m: float, coc_mm: float
                ) -> None:  # fmt: skip
    """Every lens quantity a finite number > 0 (OpticsError naming the first that is not)."""
    _check_positive(focal_length_mm=focal_length_mm, f_number=f_number,
                    focus_distance_m=focus_distance_m, coc_mm=coc_mm)  # fmt: skip


def hyperfocal_m(focal_length_mm: Any, f_number: Any, coc_mm: Any = DEFAULT_COC_MM) -> Any:
    """Hyperfocal distance H = f^2 / (A c) + f, metres."""
    return (focal_length_mm**2 / (f_number * coc_mm) + focal_length_mm) / MM_PER_M


def near_limit_m(
    focal_length_mm: Any, f_number: Any, focus_distance_m: Any, coc_mm: Any = DEFAULT_COC_MM
) -> Any:
    """Near limit of acceptable sharpness Dn = F (H - f) / (H + F - 2 f), metres."""
    h = hyperfocal_m(focal_length_mm, f_number, coc_mm)
    f = focal_length_mm / MM_PER_M
    return focus_distance_m * (h - f) / (h + focus_distance_m - 2.0 * f)


def inverse_far_limit_per_m(
    focal_length_mm: Any, f_number: Any, focus_distance_m: Any, coc_mm: Any = DEFAULT_COC_MM
) -> Any:
    """1 / Df = (H - F) / (F (H - f)), 1/m. Zero or negative means the far limit is infinite.

    Smooth in all three lens variables: this is the form the MPC penalises.
    """
    h = hyperfocal_m(focal_length_mm, f_number, coc_mm)
    f = focal_length_mm / MM_PER_M
    return (h - focus_distance_m) / (focus_distance_m * (h - f))


def far_limit_m(
    focal_length_mm: float, f_number: float, focus_distance_m: float, coc_mm: float = DEFAULT_COC_MM
) -> float:
    """Far limit Df, metres; ``math.inf`` when focused at or beyond the hyperfocal distance."""
    _check_lens(focal_length_mm, f_number, focus_distance_m, coc_mm)
    inv = float(inverse_far_limit_per_m(focal_length_mm, f_number, focus_distance_m, coc_mm))
    # 1e-12 1/m is a far limit a billion kilometres away: infinity for any camera.
    return math.inf if inv <= 1e-12 else 1.0 / inv


@dataclass(frozen=True)
class DepthOfField:
    """Depth of field of a focused thin lens, metres from the camera."""

    hyperfocal_m: float
    near_m: float
    far_m: float  # math.inf when focused at or beyond the hyperfocal distance

    @property
    def far_is_infinite(self) -> bool:
        return math.isinf(self.far_m)


def depth_of_field(
    focal_length_mm: float, f_number: float, focus_distance_m: float, coc_mm: float = DEFAULT_COC_MM
) -> DepthOfField:
    """Hyperfocal distance and near/far limits for a lens focused at ``focus_distance_m``."""
    _check_lens(focal_length_mm, f_number, focus_distance_m, coc_mm)
    if focus_distance_m * MM_PER_M <= focal_length_mm:
        raise OpticsError(
            f"focus distance {focus_distance_m} m must exceed the focal length "
            f"{focal_length_mm} mm (nothing closer can be focused)"
        )
    return DepthOfField(
        hyperfocal_m=float(hyperfocal_m(focal_length_mm, f_number, coc_mm)),
        near_m=float(near_limit_m(focal_length_mm, f_number, focus_distance_m, coc_mm)),
        far_m=far_limit_m(focal_length_mm, f_number, focus_distance_m, coc_mm),
    )


def blur_diameter_mm(
    focal_length_mm: Any, f_number: Any, focus_distance_m: Any, depth_m: Any
) -> Any:
    """Diameter on the sensor [mm] of the blur circle of a point at ``depth_m``.

    b = f^2 |d - F| / (A d (F - f)); zero at the focus distance, equal to the circle of
    confusion at the near and far limits. ``depth_m`` must be > 0 (in front of the lens).
    """
    f_m = focal_length_mm / MM_PER_M
    num = f_m * f_m * B.fabs(depth_m - focus_distance_m)
    den = f_number * depth_m * (focus_distance_m - f_m)
    return num / den * MM_PER_M


def blur_diameter_px(
    focal_length_mm: Any, f_number: Any, focus_distance_m: Any, depth_m: Any, pixels_per_mm: Any
) -> Any:
    """Blur circle diameter in pixels (what the renderer blurs each element by)."""
    return blur_diameter_mm(focal_length_mm, f_number, focus_distance_m, depth_m) * pixels_per_mm


def field_of_view_rad(focal_length_mm: Any, sensor_extent_mm: Any) -> Any:
    """Angle of view across a sensor extent (width, height or diagonal), radians."""
    return 2.0 * B.atan(sensor_extent_mm / (2.0 * focal_length_mm))
