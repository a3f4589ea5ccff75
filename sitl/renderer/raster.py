"""Rasterisation with depth of field: the defocused background, blurred layers."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFilter

from sitl.renderer.geometry import Disc, Element, Shape, View
from sitl.renderer.model import MIN_BLUR_RADIUS_PX, SKY_DEPTH_M

_SKY_HORIZON_RGB = np.array([206.0, 219.0, 232.0])
_SKY_ZENITH_RGB = np.array([92.0, 141.0, 214.0])
_GROUND_RGB = np.array([112.0, 124.0, 96.0])
_GRID_RGB = np.array([222.0, 226.0, 214.0])


def background(
    view: View, blur_radius_px: Callable[[NDArray[np.float32]], NDArray[np.float32]]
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


def _shape_bounds(shape: Shape) -> tuple[float, float, float, float]:
    if isinstance(shape, Disc):
        (u, v), r = shape.centre_px, shape.radius_px
        return u - r, v - r, u + r, v + r
    us = [p[0] for p in shape.points_px]
    vs = [p[1] for p in shape.points_px]
    return min(us), min(vs), max(us), max(vs)


def draw_layer(
    canvas: Image.Image, elements: Sequence[Element], radius_px: float, width: int, height: int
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
            if isinstance(shape, Disc):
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


def blur_key(radius_px: float) -> int:
    # Layers merge elements whose blur radii are within ~20 % of each other.
    return 0 if radius_px < MIN_BLUR_RADIUS_PX else 1 + round(4.0 * math.log2(1.0 + radius_px))


# --- overlays -------------------------------------------------------------------------
