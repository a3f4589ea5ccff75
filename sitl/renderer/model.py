"""The renderer's inputs: figures, props and overlays, their limits and checks."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from cinepilot.core.geometry import FloatArray

#: Points closer than this along the optical axis are clipped, never projected.
NEAR_CLIP_M = 0.1
#: Largest blur radius, in full-resolution pixels; beyond it everything is "very blurred".
MAX_BLUR_RADIUS_PX = 25.0
#: Blur radii below this (output pixels) are invisible and not worth a filter pass.
MIN_BLUR_RADIUS_PX = 0.5
#: Depth at which the sky and the horizon are blurred: infinity for any real lens.
SKY_DEPTH_M = 1.0e5
PROP_KINDS = frozenset({"tree", "box", "pole", "wall"})
#: Distinguishable shirt colours for people, in order (colour-blind-friendly Okabe-Ito).
PERSON_PALETTE_RGB: tuple[tuple[int, int, int], ...] = (
    (213, 94, 0),
    (0, 114, 178),
    (204, 121, 167),
    (230, 159, 0),
    (0, 158, 115),
    (86, 180, 233),
)

# Body proportions as fractions of standing height, consistent with
# cinepilot.shots.targets.HUMAN_POINT_HEIGHT_FRACTIONS (hips 0.53, shoulders 0.818,
# nose 0.91, head top 1.0) so that projected body points land on the drawn body.
LEG_TOP_FRACTION = 0.50
TORSO_BOTTOM_FRACTION = 0.48
TORSO_TOP_FRACTION = 0.82
TORSO_WIDTH_FRACTION = 0.25
HEAD_CENTRE_FRACTION = 0.935
HEAD_RADIUS_FRACTION = 0.065
SKIN_RGB = (226, 184, 152)
TROUSERS_RGB = (52, 56, 74)
TRUNK_RGB = (101, 72, 46)


class RenderError(ValueError):
    """Inputs the renderer cannot draw: non-finite numbers, bad shapes or a bad lens state."""


RGB = tuple[int, int, int]


class FigureLike(Protocol):
    """Anything with a figure's fields (the perception or scene modules may have their own)."""

    @property
    def target_id(self) -> str: ...
    @property
    def position_ned_m(self) -> ArrayLike: ...
    @property
    def heading_rad(self) -> float: ...
    @property
    def height_m(self) -> float: ...
    @property
    def color_rgb(self) -> Sequence[int]: ...


class PropLike(Protocol):
    """Anything with a prop's fields (e.g. :class:`sitl.scene.SceneObject`): ``kind`` in
    :data:`PROP_KINDS`, ``size_m`` (north extent, east extent, height)."""

    @property
    def kind(self) -> str: ...
    @property
    def position_ned_m(self) -> ArrayLike: ...
    @property
    def size_m(self) -> Sequence[float]: ...
    @property
    def color_rgb(self) -> Sequence[int]: ...


@dataclass(frozen=True)
class Figure:
    """A person standing on their feet at ``position_ned_m`` (the origin of the target's
    frame in :mod:`cinepilot.shots.targets`), facing ``heading_rad`` (from north to east)."""

    target_id: str
    position_ned_m: tuple[float, float, float]
    heading_rad: float
    height_m: float
    color_rgb: RGB

    def __post_init__(self) -> None:
        check_figure(self)


@dataclass(frozen=True)
class Prop:
    """A static object standing at ``position_ned_m`` (centre of its base).

    ``size_m`` is (extent along north, extent along east, height), as in
    :class:`sitl.scene.SceneObject`, so a wall of size (0.3, 10, 2.5) runs east-west and
    faces a camera looking north. Trees use the larger horizontal extent as the canopy
    diameter, poles as the pole diameter.
    """

    kind: str
    position_ned_m: tuple[float, float, float]
    size_m: tuple[float, float, float]
    color_rgb: RGB

    def __post_init__(self) -> None:
        check_prop(self)


@dataclass(frozen=True)
class Overlay:
    """What to draw on top of the image; pixel positions are full-resolution (u, v)."""

    desired_px: tuple[tuple[float, float], ...] | list[tuple[float, float]] = ()
    actual_px: tuple[tuple[float, float], ...] | list[tuple[float, float]] = ()
    thirds: bool = False
    legend: bool = False


# --- validation -----------------------------------------------------------------------


def finite_vector(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RenderError(f"{name} must be numbers of shape {shape}, got {value!r}") from exc
    if array.shape != shape:
        raise RenderError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise RenderError(f"{name} must be finite, got {array.tolist()}")
    return array


def positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise RenderError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def colour(name: str, value: Sequence[int]) -> RGB:
    rgb = tuple(int(c) for c in value)
    if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
        raise RenderError(f"{name} must be three integers in 0..255, got {value!r}")
    return rgb[0], rgb[1], rgb[2]


def check_figure(figure: FigureLike) -> None:
    label = f"figure {figure.target_id!r}"
    finite_vector(f"{label} position_ned_m", figure.position_ned_m, (3,))
    if not math.isfinite(figure.heading_rad):
        raise RenderError(f"{label} heading_rad must be finite, got {figure.heading_rad!r}")
    positive(f"{label} height_m", figure.height_m)
    colour(f"{label} color_rgb", figure.color_rgb)


def check_prop(prop: PropLike) -> None:
    if prop.kind not in PROP_KINDS:
        raise RenderError(f"prop kind must be one of {sorted(PROP_KINDS)}, got {prop.kind!r}")
    finite_vector(f"{prop.kind} position_ned_m", prop.position_ned_m, (3,))
    size = finite_vector(f"{prop.kind} size_m", prop.size_m, (3,))
    if np.any(size <= 0.0):
        raise RenderError(f"{prop.kind} size_m must be > 0 in every axis, got {size.tolist()}")
    colour(f"{prop.kind} color_rgb", prop.color_rgb)
