"""Canonical shot presets: each expands to what its module's table documents.

The table in ``cinepilot.shots.presets``' docstring is parsed here and compared with the
code, so the documentation cannot drift from the expansions.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from cinepilot.config import parse_config
from cinepilot.config.errors import ConfigError
from cinepilot.control.settings import LensLimits
from cinepilot.core.camera import CameraModel, project
from cinepilot.core.geometry import FloatArray, desired_camera_rotation, heading_rotation
from cinepilot.estimation.types import TargetPrediction
from cinepilot.shots import presets as presets_module
from cinepilot.shots.errors import PresetError
from cinepilot.shots.presets import PRESETS, PresetExpansion, expand_presets, preset
from cinepilot.shots.references import horizon_reference
from cinepilot.shots.script import ImagePoint, ShotScript, ShotSequence, TargetShot
from cinepilot.shots.targets import HUMAN_POINT_HEIGHT_FRACTIONS, TargetGeometry

REPO = Path(__file__).resolve().parents[1]
CAMERA = CameraModel()


def _number(text: str) -> float:
    """'0.4', '1/3', 'π', '-π/2', '3π/4' -> float."""
    text = text.strip()
    m = re.fullmatch(r"(-?)(\d*)π(?:/(\d+))?", text)
    if m:
        sign = -1.0 if m.group(1) else 1.0
        return sign * (int(m.group(2) or 1)) * math.pi / int(m.group(3) or 1)
    return float(Fraction(text))


def _cell(text: str) -> str | None:
    return None if text.strip() == "–" else text.strip()


@dataclass(frozen=True)
class DocRow:
    """One row of the docstring's table, parsed."""

    points: tuple[tuple[str, float], ...]
    x: float | None
    distance: float | None
    sweep: tuple[float, float] | None
    yaw: float | None
    pitch: float | None


def _maybe(text: str) -> float | None:
    cell = _cell(text)
    return None if cell is None else _number(cell)


def documented() -> dict[str, DocRow]:
    """Rows of the docstring's preset table."""
    doc = presets_module.__doc__ or ""
    rows: dict[str, DocRow] = {}
    for line in doc.splitlines():
        if not line.startswith("| ") or line.startswith(("| preset", "| ---")):
            continue
        name, points, x, distance, yaw, pitch = (c.strip() for c in line.strip("|").split("|"))
        pairs = [p.strip().split(" ") for p in points.split(",")] if _cell(points) else []
        sweep = None
        d = _maybe(distance) if "→" not in distance else None
        m = re.fullmatch(r"(\S+) → (\S+) in (\S+) s", distance)
        if m:
            d = _number(m.group(1))
            sweep = (_number(m.group(2)), _number(m.group(3)))
        rows[name] = DocRow(
            points=tuple((n, _number(y)) for n, y in pairs),
            x=_maybe(x),
            distance=d,
            sweep=sweep,
            yaw=_maybe(yaw),
            pitch=_maybe(pitch),
        )
    return rows


DOCUMENTED = documented()

REQUIRED = {
    "extreme_close_up",
    "close_up",
    "medium",
    "cowboy",
    "full",
    "long",
    "extreme_long",
    "high_angle",
    "low_angle",
    "eye_level",
    "birds_eye",
    "front",
    "profile_left",
    "profile_right",
    "three_quarter_left",
    "three_quarter_right",
    "over_the_shoulder_left",
    "over_the_shoulder_right",
    "rule_of_thirds_left",
    "rule_of_thirds_right",
    "dolly_zoom_out",
    "dolly_zoom_in",
}


def test_table_documents_every_preset_and_nothing_else() -> None:
    assert len(DOCUMENTED) == len(PRESETS) >= 22
    assert set(DOCUMENTED) == set(PRESETS)
    assert set(PRESETS) >= REQUIRED


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_expands_as_documented(name: str) -> None:
    row = DOCUMENTED[name]
    e = preset(name).expansion
    assert [n for n, _ in e.point_rows] == [n for n, _ in row.points]
    assert [y for _, y in e.point_rows] == pytest.approx([y for _, y in row.points])
    assert e.image_x == (None if row.x is None else pytest.approx(row.x))
    assert e.distance_m == (None if row.distance is None else pytest.approx(row.distance))
    if row.sweep is None:
        assert e.distance_sweep is None
    else:
        assert e.distance_sweep is not None
        assert (e.distance_sweep.to_m, e.distance_sweep.duration_s) == pytest.approx(row.sweep)
    assert e.relative_yaw_rad == (None if row.yaw is None else pytest.approx(row.yaw))
    assert e.relative_pitch_rad == (None if row.pitch is None else pytest.approx(row.pitch))
    # Every body point a preset frames is one a person has.
    assert all(n in HUMAN_POINT_HEIGHT_FRACTIONS for n, _ in e.point_rows)


def test_presets_compose() -> None:
    e = expand_presets(["cowboy", "rule_of_thirds_right", "high_angle"])
    assert e == PresetExpansion(
        point_rows=(("nose", 1 / 3), ("knees", 2 / 3)),
        image_x=2 / 3,
        distance_m=6.0,
        relative_pitch_rad=-0.3,
    )
    assert expand_presets([]) == PresetExpansion()
    # Order does not matter when the presets set different quantities.
    assert expand_presets(["high_angle", "rule_of_thirds_right", "cowboy"]) == e


@pytest.mark.parametrize(
    ("names", "message"),
    [
        (["close_up", "cowboy"], "'close_up' and 'cowboy' both set the shot size"),
        (["front", "profile_left"], "both set the side the camera films from"),
        (["high_angle", "birds_eye"], "both set the vertical angle"),
        (
            ["over_the_shoulder_right", "rule_of_thirds_left"],
            "both set the horizontal image position",
        ),
        (["dolly_zoom_out", "full"], "both set the shot size"),
    ],
)
def test_clashing_presets_are_refused(names: list[str], message: str) -> None:
    with pytest.raises(PresetError, match=re.escape(message)):
        expand_presets(names)


def test_unknown_preset_suggests_a_name() -> None:
    with pytest.raises(PresetError, match="did you mean 'cowboy'"):
        preset("cowbay")


def _needed_focal_mm(
    rows: tuple[tuple[str, float], ...], height_m: float, distance_m: float
) -> float:
    """Focal length that gives two points of a standing person their image rows.

    The camera is level at the points' mid height, ``distance_m`` in front, so both points
    are at that depth: pixel spacing = beta f (h1 - h2) / d.
    """
    (n1, y1), (n2, y2) = rows
    spacing_px = abs(y2 - y1) * CAMERA.height_px
    span_m = abs(HUMAN_POINT_HEIGHT_FRACTIONS[n1] - HUMAN_POINT_HEIGHT_FRACTIONS[n2]) * height_m
    return spacing_px * distance_m / (CAMERA.pixels_per_mm * span_m)


@pytest.mark.parametrize("height_m", [1.5, 1.8, 2.0])
@pytest.mark.parametrize("name", sorted(n for n, p in PRESETS.items() if p.expansion.point_rows))
def test_size_presets_fit_the_default_lens(name: str, height_m: float) -> None:
    e = preset(name).expansion
    assert e.distance_m is not None
    distances = [e.distance_m] + ([e.distance_sweep.to_m] if e.distance_sweep else [])
    lens = LensLimits().focal_length_mm
    for d in distances:
        f = _needed_focal_mm(e.point_rows, height_m, d)
        assert lens.low <= f <= lens.high, f"{name} at {d} m needs {f:.1f} mm"


def test_dolly_zoom_forces_focal_length_to_grow_with_distance() -> None:
    man = TargetGeometry("man", 1.8)
    e = expand_presets(["dolly_zoom_out", "front"])
    assert e.distance_sweep is not None and e.distance_m is not None
    shot = TargetShot(
        "man",
        points=tuple(ImagePoint(n, 0.5, y) for n, y in e.point_rows),
        image_weight=1.0,
        distance_m=e.distance_m,
        distance_sweep=e.distance_sweep,
        distance_weight=e.distance_weight or 0.0,
        relative_yaw_rad=e.relative_yaw_rad,
        rotation_weight=1.0,
    )
    script = ShotScript((ShotSequence("dolly", 0.0, 20.0, targets=(shot,)),), (man,))
    heading = 0.6
    rows = dict(e.point_rows)
    mid_height_m = (
        1.8 * (HUMAN_POINT_HEIGHT_FRACTIONS["nose"] + HUMAN_POINT_HEIGHT_FRACTIONS["knees"]) / 2
    )
    ratios, pixels = [], []
    for t in np.linspace(0.0, 12.0, 13):
        ref = horizon_reference(
            script,
            script_start_s=0.0,
            step_times_s=[t],
            predictions=[
                TargetPrediction(
                    "man", np.array([t]), np.zeros((1, 3)), np.zeros((1, 3)), np.array([heading])
                )
            ],
            camera_position_ned_m=[0.0, 0.0, -mid_height_m],
            camera=CAMERA,
        )
        target = ref.steps[0].targets[0]
        d_star = target.desired_distance_m
        # The desired image rows never move while d* sweeps.
        pixels.append(tuple(p.desired_px for p in ref.steps[0].points))
        # Place a level camera in front of the man at d*, at the points' mid height.
        depth = math.sqrt(d_star**2 - mid_height_m**2)
        forward = heading_rotation(heading)[:, 0]
        camera_at = depth * forward + np.array([0.0, 0.0, -mid_height_m])
        rotation = desired_camera_rotation(heading, math.pi, 0.0)
        np.testing.assert_allclose(rotation, target.desired_camera_rotation, atol=1e-12)
        f = _needed_focal_mm(e.point_rows, 1.8, depth)
        # With that focal length both points land exactly on their desired pixels.
        for point in ref.steps[0].points:
            uv = project(CAMERA, rotation, camera_at, point.position_ned_m, f)
            np.testing.assert_allclose(uv, point.desired_px, atol=1e-6)
            assert point.desired_px[1] == pytest.approx(rows[point.point_name] * CAMERA.height_px)
        ratios.append(f / depth)
        assert LensLimits().focal_length_mm.contains(f)
    assert all(p == pixels[0] for p in pixels)
    # f grows in proportion to the distance: a constant ratio over a 6 m -> 15 m sweep.
    assert np.ptp(ratios) < 1e-9 * max(ratios)
    assert pixels and ratios[0] == pytest.approx(ratios[-1])


@pytest.mark.parametrize(
    ("name", "axis"),
    [
        ("front", lambda h: -heading_rotation(h)[:, 0]),  # looks back at the face
        ("profile_right", lambda h: -heading_rotation(h)[:, 1]),  # from its right, looking left
        ("profile_left", lambda h: heading_rotation(h)[:, 1]),
    ],
)
def test_side_presets_point_the_camera_as_documented(
    name: str, axis: Callable[[float], FloatArray]
) -> None:
    heading = 0.8
    yaw = preset(name).expansion.relative_yaw_rad
    assert yaw is not None
    r = desired_camera_rotation(heading, yaw, 0.0)
    np.testing.assert_allclose(r[:, 2], axis(heading), atol=1e-12)


def test_vertical_angles_look_down_or_up() -> None:
    for name, down in [("high_angle", True), ("birds_eye", True), ("low_angle", False)]:
        pitch = preset(name).expansion.relative_pitch_rad
        assert pitch is not None
        optical_axis = desired_camera_rotation(0.0, math.pi, pitch)[:, 2]
        assert (optical_axis[2] > 0) == down  # NED: positive down
    birds_eye = preset("birds_eye").expansion.relative_pitch_rad
    assert birds_eye is not None and birds_eye > -math.pi / 2 + 0.05


PAPER = (REPO / "configs" / "paper.toml").read_text()


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_works_in_a_config(name: str) -> None:
    old = 'presets = ["long", "front"]\ndistance_m = 20.0'
    assert old in PAPER
    config = parse_config(PAPER.replace(old, f'presets = ["{name}"]'))
    shot = config.shot_script().sequences[3].target("man")
    assert shot is not None and shot.presets == (name,)
    e = preset(name).expansion
    assert [p.point_name for p in shot.points] == [n for n, _ in e.point_rows]
    assert shot.rotation_active == (
        e.relative_yaw_rad is not None or e.relative_pitch_rad is not None
    )
    if e.point_rows:
        assert all(p.x == (e.image_x if e.image_x is not None else 0.5) for p in shot.points)
        assert shot.image_weight == 1.0  # the default weight
    if e.distance_weight is not None:
        assert shot.distance_weight == e.distance_weight


def test_presets_need_the_body_points_they_frame() -> None:
    text = PAPER.replace('kind = "person"\nheight_m = 1.80', 'kind = "object"\nheight_m = 1.80')
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    issue = next(i for i in info.value.issues if i.path == "shots.sequences[0].targets.man.presets")
    assert "the presets frame body point 'head_top'" in issue.message
