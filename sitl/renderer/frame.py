"""The public entry point: one frame of what the camera sees."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from PIL import Image

from cinepilot.core.camera import CameraModel
from cinepilot.core.optics import OpticsError, blur_diameter_px, depth_of_field
from sitl.renderer.annotate import draw_overlay
from sitl.renderer.geometry import Element, View, figure_elements, prop_elements
from sitl.renderer.model import (
    MAX_BLUR_RADIUS_PX,
    NEAR_CLIP_M,
    FigureLike,
    Overlay,
    PropLike,
    RenderError,
    check_figure,
    check_prop,
    colour,
    finite_vector,
    positive,
)
from sitl.renderer.raster import background, blur_key, draw_layer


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
    r = finite_vector("rotation", rotation, (3, 3))
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0.0:
        raise RenderError("rotation must be a proper rotation matrix (orthonormal, det +1)")
    c = finite_vector("camera_ned_m", camera_ned_m, (3,))
    focal_mm = positive("focal_length_mm", focal_length_mm)
    focus_m = positive("focus_distance_m", focus_distance_m)
    f_num = positive("f_number", f_number)
    scale = positive("scale", scale)
    try:
        depth_of_field(focal_mm, f_num, focus_m, camera.coc_mm)
    except OpticsError as exc:
        raise RenderError(f"lens state cannot be rendered: {exc}") from exc
    for figure in figures:
        check_figure(figure)
    for prop in props:
        check_prop(prop)

    width = max(1, round(camera.width_px * scale))
    height = max(1, round(camera.height_px * scale))
    # Scaling the image scales K: pixel coordinates, focal length in pixels and blur alike.
    cu, cv = camera.principal_point_px
    view = View(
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

    canvas = background(view, blur_radius).convert("RGBA")

    elements: list[Element] = []
    for figure in figures:
        elements.extend(figure_elements(view, figure))
    for prop in props:
        elements.extend(prop_elements(view, prop))
    elements.sort(key=lambda e: -e.depth_m)  # painter's order: far first

    layer: list[Element] = []
    layer_key = -1
    layer_radii: list[float] = []
    for element in elements:
        radius = float(blur_radius(np.float32(element.depth_m)))
        key = blur_key(radius)
        if layer and key != layer_key:
            draw_layer(canvas, layer, float(np.mean(layer_radii)), width, height)
            layer, layer_radii = [], []
        layer.append(element)
        layer_radii.append(radius)
        layer_key = key
    if layer:
        draw_layer(canvas, layer, float(np.mean(layer_radii)), width, height)

    image = canvas.convert("RGB")
    if overlay is not None:
        figure_depths = [
            (
                float(view.optical(np.asarray(f.position_ned_m, dtype=float)[None, :])[0, 2]),
                colour("color_rgb", f.color_rgb),
            )
            for f in figures
        ]
        draw_overlay(image, overlay, scale, (focal_mm, focus_m, f_num), figure_depths)
    return image
