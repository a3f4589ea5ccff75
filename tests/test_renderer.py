"""Tests of the SITL camera renderer: geometry lands where the projection says, and the
thin-lens blur shows up where the optics say it should."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cinepilot.core.camera import CameraModel, project
from cinepilot.core.geometry import camera_rotation, look_at
from cinepilot.core.optics import blur_diameter_px
from sitl.renderer import (
    HEAD_CENTRE_FRACTION,
    TORSO_BOTTOM_FRACTION,
    TORSO_TOP_FRACTION,
    Figure,
    Overlay,
    Prop,
    RenderError,
    contact_sheet,
    render_frame,
    save_png,
    side_by_side,
)

CAMERA = CameraModel()
LEVEL_NORTH = np.asarray(camera_rotation(0.0, 0.0, 0.0), dtype=float)
RED = (230, 20, 20)


def _pixels(image: Image.Image) -> np.ndarray:
    return np.asarray(image, dtype=float)


def _max_gradient(image: Image.Image, box: tuple[int, int, int, int]) -> float:
    """Largest neighbour-to-neighbour luminance step inside ``box`` (x0, y0, x1, y1)."""
    grey = _pixels(image.convert("L"))
    x0, y0, x1, y1 = box
    window = grey[max(0, y0) : y1, max(0, x0) : x1]
    return float(max(np.abs(np.diff(window, axis=0)).max(), np.abs(np.diff(window, axis=1)).max()))


def _reddish(image: Image.Image) -> np.ndarray:
    rgb = _pixels(image)
    return (
        (rgb[..., 0] > 60) & (rgb[..., 0] > 2.5 * rgb[..., 1]) & (rgb[..., 0] > 2.5 * rgb[..., 2])
    )


def _red_box(north_m: float) -> Prop:
    # A 0.3 m box hanging at camera height (centre 2.5 m up): its edges against the sky.
    return Prop("box", (north_m, 0.0, -2.35), (0.3, 0.3, 0.3), RED)


def test_output_size_is_resolution_times_scale() -> None:
    c = np.array([0.0, 0.0, -1.5])
    for scale, size in ((1.0, (960, 540)), (0.5, (480, 270)), (0.25, (240, 135))):
        image = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 5.0, 4.0, [], [], scale=scale)
        assert image.size == size
        assert image.mode == "RGB"


def test_object_at_focus_is_sharp_and_out_of_focus_is_blurred() -> None:
    c = np.array([0.0, 0.0, -2.5])
    prop = _red_box(5.0)
    sharp = render_frame(CAMERA, LEVEL_NORTH, c, 85.0, 5.0, 1.4, [], [prop], scale=0.5)
    blurred = render_frame(CAMERA, LEVEL_NORTH, c, 85.0, 1.5, 1.4, [], [prop], scale=0.5)
    # The box is on the optical axis: its image is centred on the principal point.
    box = (240 - 120, 135 - 100, 240 + 120, 135 + 100)
    g_sharp, g_blurred = _max_gradient(sharp, box), _max_gradient(blurred, box)
    expected_px = blur_diameter_px(85.0, 1.4, 1.5, 5.0, CAMERA.pixels_per_mm) * 0.5
    assert expected_px > 20.0  # the optics say "very blurred"
    assert g_sharp > 40.0
    assert g_blurred < 0.3 * g_sharp


def test_figure_appears_where_it_projects() -> None:
    c = np.array([0.0, 0.0, -1.2])
    height_m = 1.8
    feet = np.array([8.0, 1.0, 0.0])
    figure = Figure("man", (8.0, 1.0, 0.0), math.pi, height_m, RED)  # facing the camera
    image = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 8.0, 8.0, [figure], [])
    vs, us = np.nonzero(_reddish(image))
    assert len(us) > 500
    # The shirt (torso and arms) is the only red; its centroid is the torso's centre.
    torso_mid = 0.5 * (TORSO_BOTTOM_FRACTION + TORSO_TOP_FRACTION) * height_m
    expected = project(CAMERA, LEVEL_NORTH, c, feet + np.array([0.0, 0.0, -torso_mid]), 35.0)
    assert abs(us.mean() - expected[0]) < 3.0
    assert abs(vs.mean() - expected[1]) < 3.0
    # And the head sits where the head projects: skin-coloured pixels around it.
    head = project(
        CAMERA, LEVEL_NORTH, c, feet + np.array([0.0, 0.0, -HEAD_CENTRE_FRACTION * height_m]), 35.0
    )
    r, g, b = _pixels(image)[round(head[1]), round(head[0])]
    assert r > g > b and r > 150


def test_scaled_render_puts_figure_at_scaled_pixel() -> None:
    c = np.array([0.0, 0.0, -1.2])
    figure = Figure("man", (8.0, -1.0, 0.0), math.pi, 1.8, RED)
    full = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 8.0, 8.0, [figure], [])
    half = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 8.0, 8.0, [figure], [], scale=0.5)
    vf, uf = np.nonzero(_reddish(full))
    vh, uh = np.nonzero(_reddish(half))
    assert abs(0.5 * uf.mean() - uh.mean()) < 1.5
    assert abs(0.5 * vf.mean() - vh.mean()) < 1.5


def test_objects_behind_the_camera_do_not_appear_or_crash() -> None:
    c = np.array([0.0, 0.0, -1.5])
    empty = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 5.0, 4.0, [], [], scale=0.5)
    behind = [
        Figure("ghost", (-3.0, 0.0, 0.0), 0.0, 1.8, RED),
        Figure("at_lens", (0.0, 0.0, 0.0), 0.0, 1.8, RED),  # straddles the camera
    ]
    props = [Prop("tree", (-10.0, 0.0, 0.0), (3.0, 3.0, 6.0), RED)]
    image = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 5.0, 4.0, behind[:1], props, scale=0.5)
    assert np.array_equal(_pixels(image), _pixels(empty))
    # A wall through the camera's position: clipped at the near plane, not projected.
    wall = Prop("wall", (0.0, 0.0, 0.0), (4.0, 6.0, 3.0), RED)
    image = render_frame(CAMERA, LEVEL_NORTH, c, 35.0, 5.0, 4.0, behind, [wall], scale=0.5)
    assert np.all(np.isfinite(_pixels(image)))


def test_narrow_depth_of_field_blurs_the_background_more() -> None:
    c = np.array([0.0, 0.0, -1.5])
    tree_ned = np.array([30.0, 0.0, 0.0])
    tree = Prop("tree", tuple(tree_ned), (4.0, 4.0, 6.0), (40, 140, 40))
    canopy_centre = tree_ned + np.array([0.0, 0.0, -4.0])
    rotation = look_at(c, canopy_centre)
    gradients = {}
    for focal_mm, f_number in ((85.0, 1.4), (20.0, 16.0)):
        image = render_frame(CAMERA, rotation, c, focal_mm, 5.0, f_number, [], [tree], scale=0.5)
        radius_px = 0.5 * CAMERA.pixels_per_mm * focal_mm * 2.0 / 30.0
        box = (
            int(240 - 1.3 * radius_px),
            int(135 - 1.3 * radius_px),
            int(240 + 1.3 * radius_px),
            int(135 + 1.3 * radius_px),
        )
        gradients[focal_mm] = _max_gradient(image, box)
    assert gradients[85.0] < 0.3 * gradients[20.0]


def test_thirds_lines_at_thirds() -> None:
    c = np.array([0.0, 0.0, -1.5])
    up = np.asarray(camera_rotation(0.0, 0.6, 0.0), dtype=float)  # sky: a smooth background
    plain = render_frame(CAMERA, up, c, 35.0, 5.0, 4.0, [], [], scale=0.5)
    lined = render_frame(
        CAMERA, up, c, 35.0, 5.0, 4.0, [], [], overlay=Overlay(thirds=True), scale=0.5
    )
    diff = np.abs(_pixels(lined) - _pixels(plain)).sum(axis=2) > 30
    columns = set(np.flatnonzero(diff.mean(axis=0) > 0.9).tolist())
    rows = set(np.flatnonzero(diff.mean(axis=1) > 0.9).tolist())
    assert columns == {160, 320}  # W/3 and 2W/3 of 480
    assert rows == {90, 180}  # H/3 and 2H/3 of 270


def test_points_and_legend_overlay_draw_without_changing_size() -> None:
    c = np.array([0.0, 0.0, -1.5])
    figure = Figure("man", (6.0, 0.0, 0.0), math.pi, 1.8, RED)
    overlay = Overlay(
        desired_px=[(640.0, 180.0)], actual_px=[(480.0, 200.0)], thirds=True, legend=True
    )
    plain = render_frame(CAMERA, LEVEL_NORTH, c, 50.0, 6.0, 1.8, [figure], [], scale=0.5)
    image = render_frame(CAMERA, LEVEL_NORTH, c, 50.0, 6.0, 1.8, [figure], [], overlay, 0.5)
    assert image.size == plain.size
    diff = np.abs(_pixels(image) - _pixels(plain)).sum(axis=2)
    assert diff[90, 320] > 100  # centre of the desired cross, at (640, 180) * 0.5
    assert diff[-5:, :].mean() > 5  # the legend bar darkens the bottom rows
    # Hyperfocal focus (far limit infinite) must also be drawable.
    render_frame(CAMERA, LEVEL_NORTH, c, 20.0, 50.0, 16.0, [figure], [], overlay, 0.5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"rotation": np.full((3, 3), np.nan)},
        {"camera_ned_m": np.array([0.0, math.inf, -1.0])},
        {"focal_length_mm": math.nan},
        {"focus_distance_m": math.inf},
        {"f_number": -2.0},
        {"scale": 0.0},
        {"focus_distance_m": 0.01},  # closer than the focal length
    ],
)
def test_invalid_inputs_raise_render_error(kwargs: dict[str, object]) -> None:
    args: dict[str, object] = {
        "camera": CAMERA,
        "rotation": LEVEL_NORTH,
        "camera_ned_m": np.array([0.0, 0.0, -1.5]),
        "focal_length_mm": 35.0,
        "focus_distance_m": 5.0,
        "f_number": 4.0,
        "figures": [],
        "props": [],
    }
    args.update(kwargs)
    with pytest.raises(RenderError):
        render_frame(**args)  # type: ignore[arg-type]


def test_non_finite_scene_objects_raise_render_error() -> None:
    with pytest.raises(RenderError):
        Figure("man", (math.nan, 0.0, 0.0), 0.0, 1.8, RED)
    with pytest.raises(RenderError):
        Prop("tree", (1.0, 0.0, 0.0), (1.0, math.inf, 2.0), RED)
    with pytest.raises(RenderError):
        Prop("castle", (1.0, 0.0, 0.0), (1.0, 1.0, 2.0), RED)

    class ForeignProp:  # another module's object, validated at render time
        kind = "pole"
        position_ned_m = (5.0, 0.0, math.nan)
        size_m = (0.1, 0.1, 3.0)
        color_rgb = (10, 10, 10)

    with pytest.raises(RenderError):
        render_frame(
            CAMERA, LEVEL_NORTH, np.array([0.0, 0.0, -1.5]), 35.0, 5.0, 4.0, [], [ForeignProp()]
        )


def test_side_by_side_and_contact_sheet(tmp_path: Path) -> None:
    a = Image.new("RGB", (40, 20), (255, 0, 0))
    b = Image.new("RGB", (30, 20), (0, 0, 255))
    pair = side_by_side(a, b, ("left", "right"))
    assert pair.size == (80, 20)
    sheet = contact_sheet([a, b, a], columns=2, labels=["1", "2", "3"])
    assert sheet.size == (80, 40)
    with pytest.raises(RenderError):
        contact_sheet([a], columns=1, labels=["1", "2"])
    path = save_png(sheet, tmp_path / "sheet.png")
    assert Image.open(path).size == (80, 40)


def test_prop_size_is_north_east_height() -> None:
    # (north extent, east extent, height), as sitl.scene.SceneObject: a 0.3 x 10 m wall
    # runs east-west, so a camera looking north sees it far wider than tall.
    c = np.array([0.0, 0.0, -1.5])
    wall = Prop("wall", (20.0, 0.0, 0.0), (0.3, 10.0, 2.5), RED)
    image = render_frame(CAMERA, LEVEL_NORTH, c, 20.0, 20.0, 8.0, [], [wall], scale=0.5)
    vs, us = np.nonzero(_reddish(image))
    expected_width_px = 0.5 * CAMERA.pixels_per_mm * 20.0 * 10.0 / 20.0
    assert abs((us.max() - us.min()) - expected_width_px) < 0.05 * expected_width_px
    assert us.max() - us.min() > 3 * (vs.max() - vs.min())
