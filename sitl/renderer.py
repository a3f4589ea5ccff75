"""Synthetic camera view for the SITL: what the drone's camera sees with its pose and lens.

Pure: ``render_frame`` takes the camera model, the camera pose (optical-to-NED rotation
and NED position, see :mod:`cinepilot.core.geometry`), the lens state and the scene, and
returns a :class:`PIL.Image.Image`. The only I/O is the explicit :func:`save_png`.

How depth of field is made visible: every element is blurred by its own thin-lens circle
of confusion (:func:`cinepilot.core.optics.blur_diameter_px`).

- The background (sky, and the ground plane ``down = 0`` with a 1 m grid) is shaded per
  pixel with numpy. Its depth varies per pixel, so it is blurred with a small pyramid of
  Gaussian blurs and each pixel blends the two levels around its own blur radius.
- Solid elements (parts of people and props) are depth-sorted, grouped into layers of
  similar blur, rasterised per layer with ``ImageDraw`` from projected, near-clipped
  geometry, blurred in premultiplied alpha (so edges fade instead of darkening) and
  composited back to front.

A disk of radius R and a Gaussian of sigma R/2 have the same second moment, so a blur
circle of diameter b is rendered as a Gaussian of sigma b/4 (radius capped at
:data:`MAX_BLUR_RADIUS_PX` full-resolution pixels, skipped below
:data:`MIN_BLUR_RADIUS_PX`). Limits, stated so nobody is surprised: one blur per element
part (a long wall is split in 2 m pieces for that reason), no occlusion of solids by the
ground, hard-edged polygons only for in-focus layers (those are supersampled 2x).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image, ImageDraw, ImageFilter, ImageFont

from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray
from cinepilot.core.optics import OpticsError, blur_diameter_px, depth_of_field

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

# Shading: a sun high in the south-west, so top faces are bright and walls facing a
# camera that looks north are mid-tone; the ambient floor keeps shadowed faces readable.
_SUN_DIRECTION_NED = np.array([-0.45, -0.35, -0.82]) / np.linalg.norm([-0.45, -0.35, -0.82])
_AMBIENT = 0.55
_DIFFUSE = 0.5
_SKY_HORIZON_RGB = np.array([206.0, 219.0, 232.0])
_SKY_ZENITH_RGB = np.array([92.0, 141.0, 214.0])
_GROUND_RGB = np.array([112.0, 124.0, 96.0])
_GRID_RGB = np.array([222.0, 226.0, 214.0])
_WALL_PIECE_M = 2.0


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
        _check_figure(self)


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
        _check_prop(self)


@dataclass(frozen=True)
class Overlay:
    """What to draw on top of the image; pixel positions are full-resolution (u, v)."""

    desired_px: tuple[tuple[float, float], ...] | list[tuple[float, float]] = ()
    actual_px: tuple[tuple[float, float], ...] | list[tuple[float, float]] = ()
    thirds: bool = False
    legend: bool = False


# --- validation -----------------------------------------------------------------------


def _finite_vector(name: str, value: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise RenderError(f"{name} must be numbers of shape {shape}, got {value!r}") from exc
    if array.shape != shape:
        raise RenderError(f"{name} must have shape {shape}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise RenderError(f"{name} must be finite, got {array.tolist()}")
    return array


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise RenderError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _colour(name: str, value: Sequence[int]) -> RGB:
    rgb = tuple(int(c) for c in value)
    if len(rgb) != 3 or not all(0 <= c <= 255 for c in rgb):
        raise RenderError(f"{name} must be three integers in 0..255, got {value!r}")
    return rgb[0], rgb[1], rgb[2]


def _check_figure(figure: FigureLike) -> None:
    label = f"figure {figure.target_id!r}"
    _finite_vector(f"{label} position_ned_m", figure.position_ned_m, (3,))
    if not math.isfinite(figure.heading_rad):
        raise RenderError(f"{label} heading_rad must be finite, got {figure.heading_rad!r}")
    _positive(f"{label} height_m", figure.height_m)
    _colour(f"{label} color_rgb", figure.color_rgb)


def _check_prop(prop: PropLike) -> None:
    if prop.kind not in PROP_KINDS:
        raise RenderError(f"prop kind must be one of {sorted(PROP_KINDS)}, got {prop.kind!r}")
    _finite_vector(f"{prop.kind} position_ned_m", prop.position_ned_m, (3,))
    size = _finite_vector(f"{prop.kind} size_m", prop.size_m, (3,))
    if np.any(size <= 0.0):
        raise RenderError(f"{prop.kind} size_m must be > 0 in every axis, got {size.tolist()}")
    _colour(f"{prop.kind} color_rgb", prop.color_rgb)


# --- projection -----------------------------------------------------------------------


@dataclass(frozen=True)
class _View:
    """The camera at output resolution: the full-resolution K scaled by ``scale``."""

    rotation: FloatArray
    camera_ned_m: FloatArray
    fx_px: float
    skew: float
    cu_px: float
    cv_px: float
    width_px: int
    height_px: int

    def optical(self, points_ned_m: FloatArray) -> FloatArray:
        """(N, 3) NED points to (N, 3) optical-frame points: R^T (p - c), row-wise."""
        result: FloatArray = (points_ned_m - self.camera_ned_m) @ self.rotation
        return result

    def pixels(self, points_optical_m: FloatArray) -> FloatArray:
        """(N, 2) pixels of optical points already clipped to z >= NEAR_CLIP_M."""
        z = points_optical_m[:, 2]
        u = (self.fx_px * points_optical_m[:, 0] + self.skew * points_optical_m[:, 1]) / z
        v = self.fx_px * points_optical_m[:, 1] / z
        return np.stack([u + self.cu_px, v + self.cv_px], axis=1)


def _clip_near(polygon_optical_m: FloatArray) -> FloatArray:
    """Sutherland-Hodgman against the plane z = NEAR_CLIP_M: keeps the part in front."""
    out: list[FloatArray] = []
    n = len(polygon_optical_m)
    for i in range(n):
        a = polygon_optical_m[i]
        b = polygon_optical_m[(i + 1) % n]
        a_in = a[2] >= NEAR_CLIP_M
        b_in = b[2] >= NEAR_CLIP_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (NEAR_CLIP_M - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


# --- scene geometry -------------------------------------------------------------------


@dataclass(frozen=True)
class _Polygon:
    points_px: tuple[tuple[float, float], ...]
    rgb: RGB


@dataclass(frozen=True)
class _Disc:
    centre_px: tuple[float, float]
    radius_px: float
    rgb: RGB


_Shape = _Polygon | _Disc


@dataclass(frozen=True)
class _Element:
    """One depth-sorted, uniformly blurred piece of the scene."""

    depth_m: float
    shapes: tuple[_Shape, ...]


def _shade(rgb: Sequence[int], factor: float) -> RGB:
    return (
        min(255, round(rgb[0] * factor)),
        min(255, round(rgb[1] * factor)),
        min(255, round(rgb[2] * factor)),
    )


def _prism_element(
    view: _View, base_ne_m: FloatArray, down_bottom_m: float, down_top_m: float, rgb: RGB
) -> _Element | None:
    """A vertical prism over a convex base polygon (k x 2 north/east), as visible faces.

    Only faces turned towards the camera are kept: for a convex solid they never overlap,
    so no sorting inside the element is needed.
    """
    k = len(base_ne_m)
    vertices = np.empty((2 * k, 3))
    vertices[:k, :2] = base_ne_m
    vertices[k:, :2] = base_ne_m
    vertices[:k, 2] = down_bottom_m
    vertices[k:, 2] = down_top_m
    centre = vertices.mean(axis=0)
    # Side normals are horizontal, perpendicular to each base edge, pointed away from the
    # axis; the caps point straight down (bottom) and up (top).
    following = np.concatenate([base_ne_m[1:], base_ne_m[:1]])
    edges = following - base_ne_m
    side_normals = np.column_stack([edges[:, 1], -edges[:, 0], np.zeros(k)])
    side_normals /= np.maximum(np.linalg.norm(side_normals, axis=1, keepdims=True), 1e-12)
    side_centres = np.column_stack([0.5 * (base_ne_m + following), np.full(k, centre[2])])
    side_normals *= np.where(np.sum(side_normals * (side_centres - centre), axis=1) < 0, -1, 1)[
        :, None
    ]
    cap_sign = 1.0 if down_bottom_m >= down_top_m else -1.0
    normals = np.vstack([side_normals, [[0.0, 0.0, cap_sign], [0.0, 0.0, -cap_sign]]])
    face_centres = np.vstack([side_centres, vertices[:k].mean(axis=0), vertices[k:].mean(axis=0)])
    facing = np.sum(normals * (face_centres - view.camera_ned_m), axis=1) < 0.0
    if not np.any(facing):
        return None
    faces: list[list[int]] = [[i, (i + 1) % k, k + (i + 1) % k, k + i] for i in range(k)]
    faces += [list(range(k)), list(range(k, 2 * k))]
    shades = _AMBIENT + _DIFFUSE * np.maximum(0.0, normals @ _SUN_DIRECTION_NED)
    optical = view.optical(vertices)
    in_front = bool(np.all(optical[:, 2] >= NEAR_CLIP_M))
    pixels = view.pixels(optical) if in_front else None
    shapes: list[_Shape] = []
    for index in np.flatnonzero(facing):
        face = faces[index]
        if pixels is not None:
            face_px = pixels[face]
        else:
            clipped = _clip_near(optical[face])
            if len(clipped) < 3:
                continue
            face_px = view.pixels(clipped)
        points = tuple((u, v) for u, v in face_px.tolist())
        shapes.append(_Polygon(points, _shade(rgb, float(shades[index]))))
    if not shapes:
        return None
    return _Element(float(optical[:, 2].mean()), tuple(shapes))


def _box_base(
    centre_ne_m: FloatArray, forward_ne: FloatArray, length_m: float, width_m: float
) -> FloatArray:
    """Corners (4 x 2) of a rectangle ``length`` along ``forward`` and ``width`` across."""
    right = np.array([-forward_ne[1], forward_ne[0]])
    hl, hw = 0.5 * length_m * forward_ne, 0.5 * width_m * right
    return np.array(
        [centre_ne_m + hl + hw, centre_ne_m + hl - hw, centre_ne_m - hl - hw, centre_ne_m - hl + hw]
    )


def _octagon_base(centre_ne_m: FloatArray, radius_m: float) -> FloatArray:
    angles = np.arange(8) * (math.pi / 4.0) + math.pi / 8.0
    return centre_ne_m + radius_m * np.column_stack([np.cos(angles), np.sin(angles)])


def _sphere_element(
    view: _View, centre_ned_m: FloatArray, radius_m: float, rgb: RGB, highlight: bool
) -> _Element | None:
    centre_opt = view.optical(centre_ned_m[None, :])
    depth = float(centre_opt[0, 2])
    if depth - radius_m < NEAR_CLIP_M:
        return None  # touches or crosses the near plane: a clipped sphere is not worth it
    u, v = view.pixels(centre_opt)[0]
    r_px = view.fx_px * radius_m / depth
    shapes: list[_Shape] = [_Disc((float(u), float(v)), r_px, _shade(rgb, 0.85))]
    if highlight:
        # A lit cap towards the sun makes a flat disc read as a round canopy.
        shapes.append(_Disc((u - 0.22 * r_px, v - 0.25 * r_px), 0.62 * r_px, _shade(rgb, 1.08)))
    return _Element(depth, tuple(shapes))


def _figure_elements(view: _View, figure: FigureLike) -> list[_Element]:
    p = np.asarray(figure.position_ned_m, dtype=float)
    h = float(figure.height_m)
    fwd = np.array([math.cos(figure.heading_rad), math.sin(figure.heading_rad)])
    right = np.array([-fwd[1], fwd[0]])
    feet_ne, feet_down = p[:2], float(p[2])
    shirt = _colour("color_rgb", figure.color_rgb)

    def up(fraction: float) -> float:
        return feet_down - fraction * h

    parts: list[_Element | None] = []
    for side in (-1.0, 1.0):
        leg = _box_base(feet_ne + side * 0.05 * h * right, fwd, 0.09 * h, 0.075 * h)
        parts.append(_prism_element(view, leg, feet_down, up(LEG_TOP_FRACTION), TROUSERS_RGB))
        arm_centre = feet_ne + side * (0.5 * TORSO_WIDTH_FRACTION + 0.032) * h * right
        arm = _box_base(arm_centre, fwd, 0.07 * h, 0.055 * h)
        parts.append(_prism_element(view, arm, up(0.47), up(0.81), shirt))
    torso = _box_base(feet_ne, fwd, 0.13 * h, TORSO_WIDTH_FRACTION * h)
    parts.append(
        _prism_element(view, torso, up(TORSO_BOTTOM_FRACTION), up(TORSO_TOP_FRACTION), shirt)
    )
    neck = _box_base(feet_ne, fwd, 0.05 * h, 0.05 * h)
    parts.append(_prism_element(view, neck, up(TORSO_TOP_FRACTION - 0.01), up(0.89), SKIN_RGB))
    head_centre = np.array([*feet_ne, up(HEAD_CENTRE_FRACTION)])
    head = _sphere_element(view, head_centre, HEAD_RADIUS_FRACTION * h, SKIN_RGB, False)
    if head is not None:
        nose_ned = np.array([*(feet_ne + 0.06 * h * fwd), up(0.91)])
        toward_camera = view.camera_ned_m[:2] - feet_ne
        # The nose shows the heading; it is only visible from in front of the face.
        if float(np.dot(fwd, toward_camera)) > 0.0:
            nose_opt = view.optical(nose_ned[None, :])
            if nose_opt[0, 2] > NEAR_CLIP_M:
                nu, nv = view.pixels(nose_opt)[0]
                r_px = view.fx_px * 0.014 * h / float(nose_opt[0, 2])
                nose = _Disc((float(nu), float(nv)), r_px, _shade(SKIN_RGB, 0.7))
                head = _Element(head.depth_m, (*head.shapes, nose))
        parts.append(head)
    return [e for e in parts if e is not None]


def _prop_elements(view: _View, prop: PropLike) -> list[_Element]:
    p = np.asarray(prop.position_ned_m, dtype=float)
    w, d, h = (float(s) for s in prop.size_m)
    rgb = _colour("color_rgb", prop.color_rgb)
    base_ne, base_down = p[:2], float(p[2])
    elements: list[_Element | None] = []
    if prop.kind == "tree":
        radius = 0.5 * min(max(w, d), h)
        canopy_centre_down = base_down - (h - radius)
        trunk_radius = max(0.05, 0.07 * max(w, d))
        trunk_top = canopy_centre_down + 0.3 * radius  # disappears into the canopy
        trunk = _octagon_base(base_ne, trunk_radius)
        elements.append(_prism_element(view, trunk, base_down, trunk_top, TRUNK_RGB))
        canopy = np.array([*base_ne, canopy_centre_down])
        elements.append(_sphere_element(view, canopy, radius, rgb, True))
    elif prop.kind == "pole":
        pole = _octagon_base(base_ne, 0.5 * max(w, d))
        elements.append(_prism_element(view, pole, base_down, base_down - h, rgb))
    else:
        # Boxes and walls: split long sides so that each piece gets the blur of its depth.
        north, east = np.array([1.0, 0.0]), np.array([0.0, 1.0])
        north_m, east_m = w, d
        n_n = max(1, math.ceil(north_m / _WALL_PIECE_M))
        n_e = max(1, math.ceil(east_m / _WALL_PIECE_M))
        for i in range(n_n):
            for j in range(n_e):
                offset = ((i + 0.5) / n_n - 0.5) * north_m * north
                offset = offset + ((j + 0.5) / n_e - 0.5) * east_m * east
                piece = _box_base(base_ne + offset, north, north_m / n_n, east_m / n_e)
                elements.append(_prism_element(view, piece, base_down, base_down - h, rgb))
    return [e for e in elements if e is not None]


# --- background -----------------------------------------------------------------------


def _background(
    view: _View, blur_radius_px: Callable[[NDArray[np.float32]], NDArray[np.float32]]
) -> Image.Image:
    """Sky and gridded ground, already defocused, as an RGB image.

    The sky and the hazy horizon are smooth, so blurring them changes nothing visible; the
    only detail is the grid, and a line blurred by a disk of radius R is, to the eye, a
    line 2R wider and dimmer by the same ratio (its ink is conserved). That analytic
    defocus uses each pixel's own depth and costs no image filter at all.
    Computed per colour plane: broadcasting over a trailing axis of 3 is an order of
    magnitude slower in numpy than the 2-D arithmetic.
    """
    f32 = np.float32
    v_idx = np.arange(view.height_px, dtype=f32)[:, None]
    u_idx = np.arange(view.width_px, dtype=f32)[None, :]
    y = (v_idx - f32(view.cv_px)) / f32(view.fx_px)
    x = (u_idx - f32(view.cu_px) - f32(view.skew) * y) / f32(view.fx_px)
    # Ray direction in NED for optical (x, y, 1): the ray parameter is then the depth.
    r = view.rotation.astype(f32)
    dd = r[2, 0] * x + r[2, 1] * y + r[2, 2]
    dn = r[0, 0] * x + r[0, 1] * y + r[0, 2]
    de = r[1, 0] * x + r[1, 1] * y + r[1, 2]
    cam_n, cam_e, cam_d = (float(c) for c in view.camera_ned_m)

    sky_mix = np.sqrt(np.clip(-dd / np.sqrt(dn * dn + de * de + dd * dd), 0.0, 1.0))
    planes = [
        f32(h) + sky_mix * f32(z - h)
        for h, z in zip(_SKY_HORIZON_RGB, _SKY_ZENITH_RGB, strict=True)
    ]

    hits = (dd > 1e-6) & (cam_d < 0.0)
    if np.any(hits):
        # Whole-frame arithmetic with a safe denominator, then one select: boolean
        # indexing is several times slower than the arithmetic it would save.
        ddh = np.where(hits, dd, f32(1.0))
        t = np.where(hits, np.minimum(f32(-cam_d) / ddh, f32(SKY_DEPTH_M)), f32(SKY_DEPTH_M))
        alpha = np.zeros_like(t)
        t_per_fx = t * f32(1.0 / view.fx_px)
        blur_px = blur_radius_px(t)
        for coord0, dcomp, row in ((cam_n, dn, 0), (cam_e, de, 1)):
            coord = coord0 + t * dcomp
            # Metres of ground per pixel, analytically (d/du and d/dv of c + t d with
            # t = -c_d / d_d), for lines that are anti-aliased and fade before they alias.
            ratio = dcomp / ddh
            du = np.abs(r[row, 0] - ratio * r[2, 0])
            dv = np.abs(r[row, 1] - ratio * r[2, 1])
            footprint_m = np.maximum(t_per_fx * (du + dv), f32(1e-6))
            dist_px = np.abs(coord - np.round(coord)) / footprint_m
            width_px = np.maximum(f32(1.0), f32(0.04) / footprint_m)
            blurred_width_px = width_px + f32(1.6) * blur_px
            coverage = np.clip(0.5 * blurred_width_px + 0.5 - dist_px, 0.0, 1.0)
            coverage *= width_px / blurred_width_px
            fade = np.clip(1.0 - footprint_m * f32(1.0 / 0.3), 0.0, 1.0)
            alpha = np.maximum(alpha, coverage * fade)
        alpha *= 0.65 * np.exp(-t * f32(1.0 / 90.0))
        haze = 1.0 - np.exp(-t * f32(1.0 / 400.0))
        for k in range(3):
            g = f32(_GROUND_RGB[k])
            ground = g + alpha * f32(_GRID_RGB[k] - g)
            ground += haze * (f32(_SKY_HORIZON_RGB[k]) - ground)
            planes[k] = np.where(hits, ground, planes[k])
    channels = [Image.fromarray(np.clip(p + 0.5, 0, 255).astype(np.uint8), "L") for p in planes]
    return Image.merge("RGB", channels)


def _blur_image(image: Image.Image, sigma_px: float) -> Image.Image:
    """Approximately Gaussian blur of standard deviation ``sigma_px`` (any mode).

    Two box passes (variance 2 r (r + 1) / 3) are three times cheaper than Pillow's
    Gaussian and look closer to a lens's disk. Wide blurs run on a reduced copy, where
    they cost a quarter or a sixteenth and lose nothing visible.
    """
    factor = 1 if sigma_px < 1.5 else 2 if sigma_px < 4.0 else 4
    small = image if factor == 1 else image.reduce(factor)
    s = sigma_px / factor
    box_radius = 0.5 * (math.sqrt(1.0 + 6.0 * s * s) - 1.0)
    blurred = small.filter(ImageFilter.BoxBlur(box_radius)).filter(ImageFilter.BoxBlur(box_radius))
    if factor == 1:
        return blurred
    return blurred.resize(image.size, Image.Resampling.BILINEAR)


# --- layers ---------------------------------------------------------------------------


def _shape_bounds(shape: _Shape) -> tuple[float, float, float, float]:
    if isinstance(shape, _Disc):
        (u, v), r = shape.centre_px, shape.radius_px
        return u - r, v - r, u + r, v + r
    us = [p[0] for p in shape.points_px]
    vs = [p[1] for p in shape.points_px]
    return min(us), min(vs), max(us), max(vs)


def _draw_layer(
    canvas: Image.Image, elements: Sequence[_Element], radius_px: float, width: int, height: int
) -> None:
    """Rasterise one layer into a crop around its shapes, blur it, composite it in place."""
    bounds = [_shape_bounds(s) for e in elements for s in e.shapes]
    sigma = radius_px / 2.0 if radius_px >= MIN_BLUR_RADIUS_PX else 0.0
    pad = math.ceil(3.0 * sigma) + 2
    x0 = max(0, math.floor(min(b[0] for b in bounds)) - pad)
    y0 = max(0, math.floor(min(b[1] for b in bounds)) - pad)
    x1 = min(width, math.ceil(max(b[2] for b in bounds)) + pad + 1)
    y1 = min(height, math.ceil(max(b[3] for b in bounds)) + pad + 1)
    if x1 <= x0 or y1 <= y0:
        return  # entirely outside the frame
    # Sharp layers are drawn at 2x and reduced, which anti-aliases their edges; blurred
    # layers do not need it.
    ss = 1 if sigma > 0.0 else 2
    layer = Image.new("RGBA", ((x1 - x0) * ss, (y1 - y0) * ss), (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    for element in elements:
        for shape in element.shapes:
            if isinstance(shape, _Disc):
                (u, v), r = shape.centre_px, shape.radius_px
                box = ((u - r - x0) * ss, (v - r - y0) * ss, (u + r - x0) * ss, (v + r - y0) * ss)
                draw.ellipse(box, fill=(*shape.rgb, 255))
            else:
                pts = [((u - x0) * ss, (v - y0) * ss) for u, v in shape.points_px]
                draw.polygon(pts, fill=(*shape.rgb, 255))
    if ss > 1:
        layer = layer.convert("RGBa").resize((x1 - x0, y1 - y0), Image.Resampling.BOX)
        layer = layer.convert("RGBA")
    if sigma > 0.0:
        # Premultiplied alpha: transparent pixels must not bleed black into the edges.
        layer = _blur_image(layer.convert("RGBa"), sigma).convert("RGBA")
    canvas.alpha_composite(layer, dest=(x0, y0))


def _blur_key(radius_px: float) -> int:
    # Layers merge elements whose blur radii are within ~20 % of each other.
    return 0 if radius_px < MIN_BLUR_RADIUS_PX else 1 + round(4.0 * math.log2(1.0 + radius_px))


# --- overlays -------------------------------------------------------------------------


def _font(size_px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size_px)
    except (OSError, ImportError, TypeError):
        # Pillow built without FreeType: the fixed bitmap font still works.
        return ImageFont.load_default()


def _draw_overlay(
    image: Image.Image,
    overlay: Overlay,
    scale: float,
    lens: tuple[float, float, float],
    figure_depths: Sequence[tuple[float, RGB]],
) -> None:
    width, height = image.size
    draw = ImageDraw.Draw(image, "RGBA")
    line_w = max(1, round(2 * scale))
    if overlay.thirds:
        for x in (round(width / 3.0), round(2.0 * width / 3.0)):
            draw.line([(x, 0), (x, height - 1)], fill=(255, 255, 255, 200), width=1)
        for y in (round(height / 3.0), round(2.0 * height / 3.0)):
            draw.line([(0, y), (width - 1, y)], fill=(255, 255, 255, 200), width=1)
    arm = max(4.0, 10.0 * scale)
    # Pairs only where both exist: a target may be desired but not (yet) detected.
    for desired, actual in zip(overlay.desired_px, overlay.actual_px, strict=False):
        draw.line(
            [(desired[0] * scale, desired[1] * scale), (actual[0] * scale, actual[1] * scale)],
            fill=(255, 255, 0, 160),
            width=1,
        )
    for u, v in overlay.desired_px:
        us, vs = u * scale, v * scale
        draw.line([(us - arm, vs), (us + arm, vs)], fill=(0, 255, 255, 255), width=line_w)
        draw.line([(us, vs - arm), (us, vs + arm)], fill=(0, 255, 255, 255), width=line_w)
    for u, v in overlay.actual_px:
        us, vs, r = u * scale, v * scale, 0.7 * arm
        draw.ellipse((us - r, vs - r, us + r, vs + r), outline=(255, 0, 255, 255), width=line_w)
    if overlay.legend:
        _draw_legend(draw, width, height, scale, lens, figure_depths)


def _draw_legend(
    draw: ImageDraw.ImageDraw,
    width: int,
    height: int,
    scale: float,
    lens: tuple[float, float, float],
    figure_depths: Sequence[tuple[float, RGB]],
) -> None:
    """Bottom bar: lens numbers and a log depth bar with the in-focus band highlighted."""
    focal_mm, focus_m, f_number = lens
    dof = depth_of_field(focal_mm, f_number, focus_m)
    bar_h = max(18, round(44 * scale))
    top = height - bar_h
    draw.rectangle((0, top, width, height), fill=(0, 0, 0, 150))
    far = "inf" if dof.far_is_infinite else f"{dof.far_m:.1f} m"
    text = (
        f"f {focal_mm:.0f} mm  F {focus_m:.2f} m  f/{f_number:.1f}  "
        f"near {dof.near_m:.1f} m  far {far}"
    )
    font = _font(max(9, round(bar_h * 0.36)))
    draw.text((4, top + 2), text, fill=(255, 255, 255, 255), font=font)
    # Depth bar, log scale from 0.5 m to 200 m: where the subject sits relative to the band.
    d_min, d_max = 0.5, 200.0
    x0, x1 = 4.0, width - 4.0
    y0, y1 = top + bar_h * 0.62, top + bar_h * 0.88

    def x_of(depth: float) -> float:
        d = min(max(depth, d_min), d_max)
        return x0 + (x1 - x0) * math.log(d / d_min) / math.log(d_max / d_min)

    draw.rectangle((x0, y0, x1, y1), fill=(70, 70, 70, 220))
    far_x = x1 if dof.far_is_infinite else x_of(dof.far_m)
    draw.rectangle((x_of(dof.near_m), y0, far_x, y1), fill=(60, 200, 90, 255))
    for depth, rgb in figure_depths:
        if depth > 0.0:
            x = x_of(depth)
            draw.rectangle((x - 1, y0 - 2, x + 1, y1 + 2), fill=(*rgb, 255))
    fx = x_of(focus_m)
    draw.line([(fx, y0 - 3), (fx, y1 + 3)], fill=(255, 255, 255, 255), width=1)
    for mark in (1.0, 10.0, 100.0):
        draw.line([(x_of(mark), y1), (x_of(mark), y1 + 2)], fill=(200, 200, 200, 255))


# --- public API -----------------------------------------------------------------------


def render_frame(
    camera: CameraModel,
    rotation: ArrayLike,
    camera_ned_m: ArrayLike,
    focal_length_mm: float,
    focus_distance_m: float,
    f_number: float,
    figures: Sequence[FigureLike],
    props: Sequence[PropLike],
    overlay: Overlay | None = None,
    scale: float = 1.0,
) -> Image.Image:
    """The RGB image the camera sees, ``round(W*scale) x round(H*scale)`` pixels.

    ``rotation`` maps optical-frame vectors (x right, y down, z forward) to NED;
    ``camera_ned_m`` is the optical centre in the NED world frame, metres. The lens state
    is the focal length [mm], the focus distance [m] and the f-number. Overlay positions
    are full-resolution pixels. Raises :class:`RenderError` on non-finite or invalid input.
    """
    r = _finite_vector("rotation", rotation, (3, 3))
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0.0:
        raise RenderError("rotation must be a proper rotation matrix (orthonormal, det +1)")
    c = _finite_vector("camera_ned_m", camera_ned_m, (3,))
    focal_mm = _positive("focal_length_mm", focal_length_mm)
    focus_m = _positive("focus_distance_m", focus_distance_m)
    f_num = _positive("f_number", f_number)
    scale = _positive("scale", scale)
    try:
        depth_of_field(focal_mm, f_num, focus_m, camera.coc_mm)
    except OpticsError as exc:
        raise RenderError(f"lens state cannot be rendered: {exc}") from exc
    for figure in figures:
        _check_figure(figure)
    for prop in props:
        _check_prop(prop)

    width = max(1, round(camera.width_px * scale))
    height = max(1, round(camera.height_px * scale))
    # Scaling the image scales K: pixel coordinates, focal length in pixels and blur alike.
    cu, cv = camera.principal_point_px
    view = _View(
        rotation=r,
        camera_ned_m=c,
        fx_px=camera.pixels_per_mm * focal_mm * scale,
        skew=camera.skew * scale,
        cu_px=cu * scale,
        cv_px=cv * scale,
        width_px=width,
        height_px=height,
    )
    max_radius = MAX_BLUR_RADIUS_PX * scale

    def blur_radius(depth: NDArray[np.float32]) -> NDArray[np.float32]:
        d = np.maximum(depth, np.float32(NEAR_CLIP_M))
        diameter = blur_diameter_px(focal_mm, f_num, focus_m, d, camera.pixels_per_mm)
        return np.minimum(0.5 * scale * diameter, max_radius).astype(np.float32)

    canvas = _background(view, blur_radius).convert("RGBA")

    elements: list[_Element] = []
    for figure in figures:
        elements.extend(_figure_elements(view, figure))
    for prop in props:
        elements.extend(_prop_elements(view, prop))
    elements.sort(key=lambda e: -e.depth_m)  # painter's order: far first

    layer: list[_Element] = []
    layer_key = -1
    layer_radii: list[float] = []
    for element in elements:
        radius = float(blur_radius(np.float32(element.depth_m)))
        key = _blur_key(radius)
        if layer and key != layer_key:
            _draw_layer(canvas, layer, float(np.mean(layer_radii)), width, height)
            layer, layer_radii = [], []
        layer.append(element)
        layer_radii.append(radius)
        layer_key = key
    if layer:
        _draw_layer(canvas, layer, float(np.mean(layer_radii)), width, height)

    image = canvas.convert("RGB")
    if overlay is not None:
        figure_depths = [
            (
                float(view.optical(np.asarray(f.position_ned_m, dtype=float)[None, :])[0, 2]),
                _colour("color_rgb", f.color_rgb),
            )
            for f in figures
        ]
        _draw_overlay(image, overlay, scale, (focal_mm, focus_m, f_num), figure_depths)
    return image


def _label(image: Image.Image, text: str, xy: tuple[int, int]) -> None:
    draw = ImageDraw.Draw(image, "RGBA")
    font = _font(max(10, image.height // 40))
    left, top, right, bottom = draw.textbbox((xy[0] + 4, xy[1] + 3), text, font=font)
    draw.rectangle((left - 3, top - 2, right + 3, bottom + 2), fill=(0, 0, 0, 170))
    draw.text((xy[0] + 4, xy[1] + 3), text, fill=(255, 255, 255, 255), font=font)


def side_by_side(
    left: Image.Image, right: Image.Image, labels: tuple[str, str] | None = None
) -> Image.Image:
    """Two images next to each other (e.g. CineMPC vs baseline), optionally labelled."""
    return contact_sheet([left, right], columns=2, labels=list(labels) if labels else None)


def contact_sheet(
    images: Sequence[Image.Image], columns: int, labels: Sequence[str] | None = None
) -> Image.Image:
    """A grid of images, row-major, each cell as large as the largest image."""
    if not images:
        raise RenderError("contact_sheet needs at least one image")
    if columns < 1:
        raise RenderError(f"columns must be >= 1, got {columns}")
    if labels is not None and len(labels) != len(images):
        raise RenderError(f"{len(labels)} labels for {len(images)} images")
    cell_w = max(im.width for im in images)
    cell_h = max(im.height for im in images)
    cols = min(columns, len(images))
    rows = math.ceil(len(images) / cols)
    sheet = Image.new("RGB", (cols * cell_w, rows * cell_h), (24, 24, 24))
    for i, im in enumerate(images):
        xy = ((i % cols) * cell_w, (i // cols) * cell_h)
        sheet.paste(im.convert("RGB"), xy)
        if labels is not None and labels[i]:
            _label(sheet, labels[i], xy)
    return sheet


def save_png(image: Image.Image, path: str | Path) -> Path:
    """Write ``image`` as PNG at ``path`` (the renderer's only I/O); returns the path."""
    target = Path(path)
    image.save(target, format="PNG")
    return target
