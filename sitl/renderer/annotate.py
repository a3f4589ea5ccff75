"""What is drawn on a finished frame (overlays, legend, labels) and contact sheets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from PIL import Image, ImageDraw, ImageFont

from cinepilot.core.optics import depth_of_field
from sitl.renderer.model import RGB, Overlay, RenderError


def _font(size_px: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size_px)
    except (OSError, ImportError, TypeError):
        # Pillow built without FreeType: the fixed bitmap font still works.
        return ImageFont.load_default()


def draw_overlay(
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
