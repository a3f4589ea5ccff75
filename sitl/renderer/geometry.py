"""Projection and scene geometry: figures and props as depth-sorted, shaded shapes.

Pure geometry in the camera's view at output resolution; nothing is drawn here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cinepilot.core.geometry import FloatArray
from sitl.renderer.model import (
    HEAD_CENTRE_FRACTION,
    HEAD_RADIUS_FRACTION,
    LEG_TOP_FRACTION,
    NEAR_CLIP_M,
    RGB,
    SKIN_RGB,
    TORSO_BOTTOM_FRACTION,
    TORSO_TOP_FRACTION,
    TORSO_WIDTH_FRACTION,
    TROUSERS_RGB,
    TRUNK_RGB,
    FigureLike,
    PropLike,
    colour,
)

# Shading: a sun high in the south-west, so top faces are bright and walls facing a
# camera that looks north are mid-tone; the ambient floor keeps shadowed faces readable.
_SUN_DIRECTION_NED = np.array([-0.45, -0.35, -0.82]) / np.linalg.norm([-0.45, -0.35, -0.82])
_AMBIENT = 0.55
_DIFFUSE = 0.5
_WALL_PIECE_M = 2.0


# --- projection -----------------------------------------------------------------------


@dataclass(frozen=True)
class View:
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


def clip_near(polygon_optical_m: FloatArray) -> FloatArray:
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
class Polygon:
    points_px: tuple[tuple[float, float], ...]
    rgb: RGB


@dataclass(frozen=True)
class Disc:
    centre_px: tuple[float, float]
    radius_px: float
    rgb: RGB


Shape = Polygon | Disc


@dataclass(frozen=True)
class Element:
    """One depth-sorted, uniformly blurred piece of the scene."""

    depth_m: float
    shapes: tuple[Shape, ...]


def _shade(rgb: Sequence[int], factor: float) -> RGB:
    return (
        min(255, round(rgb[0] * factor)),
        min(255, round(rgb[1] * factor)),
        min(255, round(rgb[2] * factor)),
    )


def _prism_element(
    view: View, base_ne_m: FloatArray, down_bottom_m: float, down_top_m: float, rgb: RGB
) -> Element | None:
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
    shapes: list[Shape] = []
    for index in np.flatnonzero(facing):
        face = faces[index]
        if pixels is not None:
            face_px = pixels[face]
        else:
            clipped = clip_near(optical[face])
            if len(clipped) < 3:
                continue
            face_px = view.pixels(clipped)
        points = tuple((u, v) for u, v in face_px.tolist())
        shapes.append(Polygon(points, _shade(rgb, float(shades[index]))))
    if not shapes:
        return None
    return Element(float(optical[:, 2].mean()), tuple(shapes))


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
    view: View, centre_ned_m: FloatArray, radius_m: float, rgb: RGB, highlight: bool
) -> Element | None:
    centre_opt = view.optical(centre_ned_m[None, :])
    depth = float(centre_opt[0, 2])
    if depth - radius_m < NEAR_CLIP_M:
        return None  # touches or crosses the near plane: a clipped sphere is not worth it
    u, v = view.pixels(centre_opt)[0]
    r_px = view.fx_px * radius_m / depth
    shapes: list[Shape] = [Disc((float(u), float(v)), r_px, _shade(rgb, 0.85))]
    if highlight:
        # A lit cap towards the sun makes a flat disc read as a round canopy.
        shapes.append(Disc((u - 0.22 * r_px, v - 0.25 * r_px), 0.62 * r_px, _shade(rgb, 1.08)))
    return Element(depth, tuple(shapes))


def figure_elements(view: View, figure: FigureLike) -> list[Element]:
    p = np.asarray(figure.position_ned_m, dtype=float)
    h = float(figure.height_m)
    fwd = np.array([math.cos(figure.heading_rad), math.sin(figure.heading_rad)])
    right = np.array([-fwd[1], fwd[0]])
    feet_ne, feet_down = p[:2], float(p[2])
    shirt = colour("color_rgb", figure.color_rgb)

    def up(fraction: float) -> float:
        return feet_down - fraction * h

    parts: list[Element | None] = []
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
                nose = Disc((float(nu), float(nv)), r_px, _shade(SKIN_RGB, 0.7))
                head = Element(head.depth_m, (*head.shapes, nose))
        parts.append(head)
    return [e for e in parts if e is not None]


def prop_elements(view: View, prop: PropLike) -> list[Element]:
    p = np.asarray(prop.position_ned_m, dtype=float)
    w, d, h = (float(s) for s in prop.size_m)
    rgb = colour("color_rgb", prop.color_rgb)
    base_ne, base_down = p[:2], float(p[2])
    elements: list[Element | None] = []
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
