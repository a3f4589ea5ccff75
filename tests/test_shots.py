"""The shot script's timeline, its blends, and the reference function for the MPC."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cinepilot.config import load_config
from cinepilot.control.references import HorizonReference
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import (
    camera_roll_sine,
    camera_rotation,
    camera_rpy,
    desired_camera_rotation,
    heading_rotation,
)
from cinepilot.estimation.types import TargetPrediction
from cinepilot.shots.errors import ShotReferenceError, ShotScriptError
from cinepilot.shots.references import (
    MIN_NEAR_M,
    FocusValues,
    TargetAtStep,
    TargetValues,
    horizon_reference,
    shot_values_at,
)
from cinepilot.shots.script import (
    DeepFocus,
    DistanceSweep,
    ExplicitFocus,
    FocusShot,
    ImagePoint,
    RackFocus,
    RelativeFocus,
    ShotScript,
    ShotSequence,
    TargetShot,
    smoothstep,
)
from cinepilot.shots.targets import BodyPoint, TargetGeometry

REPO = Path(__file__).resolve().parents[1]
CAMERA = CameraModel()
DT = 0.3
N = 5


def _reference(
    script: ShotScript,
    times: Any,
    predictions: list[TargetPrediction],
    camera_at: Any = (0.0, 0.0, -2.0),
    cameras: np.ndarray | None = None,
) -> HorizonReference:
    """The script's reference from time 0, the camera at ``camera_at`` (NED m) now."""
    return horizon_reference(
        script,
        script_start_s=0.0,
        step_times_s=times,
        predictions=predictions,
        camera_position_ned_m=camera_at,
        camera=CAMERA,
        predicted_camera_positions_ned_m=cameras,
    )


@pytest.fixture(scope="module")
def paper() -> ShotScript:
    return load_config(REPO / "configs" / "paper.toml").shot_script()


def prediction(
    target_id: str,
    times: np.ndarray,
    positions: np.ndarray,
    heading_rad: float = 0.0,
    body_points: dict[str, np.ndarray] | None = None,
) -> TargetPrediction:
    n = len(times)
    pos = np.broadcast_to(np.asarray(positions, dtype=float), (n, 3)).copy()
    return TargetPrediction(
        target_id=target_id,
        times_s=np.asarray(times, dtype=float),
        positions_ned_m=pos,
        velocities_ned_m_s=np.zeros((n, 3)),
        heading_rad=np.full(n, heading_rad),
        body_points_ned_m=body_points or {},
    )


def steps_at(t0: float) -> np.ndarray:
    return t0 + DT * np.arange(1, N + 1)


# --- paper sequences through the reference function -----------------------------------


def test_seq3_depth_of_field_reference(paper: ShotScript) -> None:
    # Well inside seq. 3 (30 s .. 45 s, blended in over 2 s); the man walks north.
    times = steps_at(38.0)
    man_path = np.array([[12.0 + 0.4 * k, 3.0, 0.0] for k in range(N)])
    cameras = np.array([[0.5 * k, -1.0, -4.0] for k in range(N)])
    preds = [
        prediction("man", times, man_path, heading_rad=0.3),
        prediction("woman", times, np.array([15.0, 6.0, 0.0])),
    ]
    ref = _reference(paper, times, preds, camera_at=cameras[0], cameras=cameras)
    assert ref.shot_name == "seq3_depth_of_field"
    assert len(ref.steps) == N
    for k, step in enumerate(ref.steps):
        d = float(np.linalg.norm(man_path[k] - cameras[k]))
        assert step.focus.near_m == pytest.approx(d - 2.5)
        assert step.focus.far_m == pytest.approx(d + 1.0)
        assert (step.focus.near_weight, step.focus.far_weight) == (50.0, 50.0)
        man = next(t for t in step.targets if t.target_id == "man")
        assert man.rotation_weight == 5000.0
        assert [p.target_id for p in step.points] == ["man"]
    # Without predicted camera positions every step measures from the current one.
    still = _reference(paper, times, preds, camera_at=cameras[0])
    for k, step in enumerate(still.steps):
        d = float(np.linalg.norm(man_path[k] - cameras[0]))
        assert step.focus.near_m == pytest.approx(d - 2.5)
        assert step.focus.far_m == pytest.approx(d + 1.0)


def test_seq5_cowboy_pixel_targets(paper: ShotScript) -> None:
    times = steps_at(66.0)
    preds = [
        prediction("man", times, np.array([10.0, -2.0, 0.0]), heading_rad=math.pi),
        prediction("woman", times, np.array([10.0, 2.0, 0.0]), heading_rad=math.pi),
    ]
    ref = _reference(paper, times, preds)
    assert ref.shot_name == "seq5_cowboy"
    for step in ref.steps:
        got = {(p.target_id, p.point_name): p.desired_px for p in step.points}
        assert got[("woman", "nose")] == pytest.approx((640.0, 180.0))
        assert got[("woman", "knees")] == pytest.approx((640.0, 360.0))
        assert got[("man", "nose")] == pytest.approx((320.0, 180.0))
        assert len(got) == 3
        assert all(p.weight == 2.0 for p in step.points)
        assert {t.target_id: t.rotation_weight for t in step.targets} == {
            "man": 2500.0,
            "woman": 2500.0,
        }
        assert math.isinf(step.focus.far_m)


def test_seq2_high_angle_rotation_and_zero_weights(paper: ShotScript) -> None:
    times = steps_at(22.0)
    heading = 0.7
    preds = [
        prediction("man", times, np.array([8.0, 1.0, 0.0]), heading_rad=heading),
        prediction("woman", times, np.array([9.0, 4.0, 0.0])),
    ]
    ref = _reference(paper, times, preds, camera_at=[0.0, 0.0, -3.0])
    for step in ref.steps:
        man, woman = step.targets
        assert man.target_id == "man" and woman.target_id == "woman"
        expected = desired_camera_rotation(heading, -math.pi / 2, -0.3)
        np.testing.assert_allclose(man.desired_camera_rotation, expected, atol=1e-12)
        assert (man.rotation_weight, man.desired_distance_m, man.distance_weight) == (
            10000.0,
            5.0,
            1.0,
        )
        # The woman is still a target (the MPC keeps its distance) but nothing is asked.
        assert (woman.rotation_weight, woman.distance_weight) == (0.0, 0.0)
        assert [p.point_name for p in step.points] == ["nose"]
        assert step.points[0].desired_px == (480.0, 270.0)
        assert (step.focus.near_weight, step.focus.far_weight) == (10.0, 0.0)


def test_body_points_from_prediction_or_from_offsets(paper: ShotScript) -> None:
    times = steps_at(66.0)
    predicted_nose = np.tile([1.0, 2.0, -1.5], (N, 1))
    preds = [
        prediction("man", times, np.array([10.0, 0.0, 0.0]), body_points={"nose": predicted_nose}),
        # Facing east: the woman's nose (0.10 m forward, 1.52 m up) is east of her feet.
        prediction("woman", times, np.array([10.0, 3.0, 0.0]), heading_rad=math.pi / 2),
    ]
    ref = _reference(paper, times, preds)
    points = {(p.target_id, p.point_name): p.position_ned_m for p in ref.steps[0].points}
    np.testing.assert_allclose(points[("man", "nose")], [1.0, 2.0, -1.5])
    np.testing.assert_allclose(points[("woman", "nose")], [10.0, 3.1, -1.52], atol=1e-12)
    np.testing.assert_allclose(points[("woman", "knees")], [10.0, 3.05, -0.46], atol=1e-12)


def test_missing_prediction_drops_that_target(paper: ShotScript) -> None:
    times = steps_at(66.0)
    ref = _reference(paper, times, [prediction("man", times, np.array([10.0, 0.0, 0.0]))])
    step = ref.steps[0]
    assert [t.target_id for t in step.targets] == ["man"]
    assert {p.target_id for p in step.points} == {"man"}
    # Deep focus over both keeps working on the one it sees.
    assert step.focus.near_weight == 10.0
    assert step.focus.near_m == pytest.approx(math.dist([10.0, 0.0, 0.0], [0.0, 0.0, -2.0]) - 1.0)


def test_focus_on_a_missing_target_is_switched_off(paper: ShotScript) -> None:
    times = steps_at(38.0)
    ref = _reference(paper, times, [prediction("woman", times, np.array([10.0, 0.0, 0.0]))])
    for step in ref.steps:
        assert (step.focus.near_weight, step.focus.far_weight) == (0.0, 0.0)
        assert step.points == ()


def test_prediction_checks(paper: ShotScript) -> None:
    times = steps_at(10.0)
    with pytest.raises(ShotReferenceError, match="step times"):
        _reference(paper, times, [prediction("man", times + 0.1, np.zeros(3))])
    bad = prediction("man", times, np.zeros(3))
    bad.positions_ned_m[2, 1] = math.nan
    with pytest.raises(ShotReferenceError, match="not finite"):
        _reference(paper, times, [bad])
    twice = [prediction("man", times, np.zeros(3)), prediction("man", times, np.zeros(3))]
    with pytest.raises(ShotReferenceError, match="two predictions"):
        _reference(paper, times, twice)
    with pytest.raises(ShotReferenceError, match="camera positions"):
        _reference(paper, times, [], cameras=np.zeros((N - 1, 3)))
    # A track the script does not film is ignored, not an error.
    ref = _reference(paper, times, [prediction("dog", times + 5.0, np.zeros(3))])
    assert all(step.targets == () for step in ref.steps)


# --- the timeline ------------------------------------------------------------------------


def _geometry() -> tuple[TargetGeometry, ...]:
    return (
        TargetGeometry("a", 1.8, body_points=(BodyPoint("nose", (0.1, 0.0, -1.65)),)),
        TargetGeometry("b", 1.6),
    )


def _seq(
    name: str,
    start: float,
    end: float,
    blend: float = 0.0,
    focus: FocusShot | None = None,
    targets: tuple[TargetShot, ...] = (),
) -> ShotSequence:
    return ShotSequence(name, start, end, blend, focus, targets)


def test_phase_at_walks_the_timeline() -> None:
    script = ShotScript(
        (_seq("one", 0, 10), _seq("two", 10, 20, 4.0), _seq("three", 20, math.inf)), _geometry()
    )
    assert script.phase_at(-1.0).current.name == "one"  # before the start: the first shot
    assert script.phase_at(5.0).previous is None
    phase = script.phase_at(11.0)
    assert (phase.current.name, phase.previous and phase.previous.name) == ("two", "one")
    assert phase.weight_alpha == pytest.approx(0.25)
    assert phase.value_alpha == pytest.approx(smoothstep(0.25))
    assert phase.previous_time_s == pytest.approx(11.0)
    assert phase.current_time_s == pytest.approx(1.0)
    assert script.phase_at(14.0).previous is None
    assert script.phase_at(1e6).current.name == "three"
    assert math.isinf(script.end_s) and not script.finished(1e6)
    held = ShotScript((_seq("one", 0, 10), _seq("two", 10, 20)), _geometry())
    assert held.finished(20.0) and held.phase_at(30.0).current.name == "two"


def test_script_rejects_bad_timelines() -> None:
    with pytest.raises(ShotScriptError, match="start at 0"):
        ShotScript((_seq("one", 1, 10),), _geometry())
    with pytest.raises(ShotScriptError, match="neither overlap nor leave gaps"):
        ShotScript((_seq("one", 0, 10), _seq("two", 11, 20)), _geometry())
    with pytest.raises(ShotScriptError, match="unknown targets"):
        ShotScript((_seq("one", 0, 10, targets=(TargetShot("zed"),)),), _geometry())
    with pytest.raises(ShotScriptError, match="no body point"):
        shot = TargetShot("b", points=(ImagePoint("elbow", 0.5, 0.5),), image_weight=1.0)
        ShotScript((_seq("one", 0, 10, targets=(shot,)),), _geometry())
    with pytest.raises(ShotScriptError, match="blend_in_s"):
        _seq("one", 0, 10, blend=11.0)


def test_smoothstep() -> None:
    assert (
        smoothstep(-1.0),
        smoothstep(0.0),
        smoothstep(0.5),
        smoothstep(1.0),
        smoothstep(2.0),
    ) == (
        0.0,
        0.0,
        0.5,
        1.0,
        1.0,
    )


# --- blending ----------------------------------------------------------------------------

SCENE_A = np.array([10.0, 0.0, 0.0])
SCENE_B = np.array([6.0, 5.0, 0.0])
CAMERA_AT = np.array([0.0, 0.0, -3.0])


def _scene(heading_a: float = 0.4) -> tuple[TargetAtStep, ...]:
    geometry = _geometry()
    return (
        TargetAtStep(geometry[0], SCENE_A, heading_a),
        TargetAtStep(geometry[1], SCENE_B, -1.0),
    )


weights = st.floats(0.0, 1000.0)
normalised = st.floats(0.0, 1.0)
angles = st.floats(-math.pi, math.pi)


@st.composite
def two_shots(draw: st.DrawFn) -> tuple[ShotScript, float, float]:
    """Two sequences with random objectives, and the blend time between them."""
    blend = draw(st.floats(0.3, 5.0))

    def target_shot(target_id: str) -> TargetShot:
        return TargetShot(
            target_id,
            points=(ImagePoint("nose", draw(normalised), draw(normalised)),)
            if target_id == "a"
            else (ImagePoint("eyes", draw(normalised), draw(normalised)),),
            image_weight=draw(weights),
            distance_m=draw(st.floats(2.0, 30.0)),
            distance_weight=draw(weights),
            relative_yaw_rad=draw(angles),
            relative_pitch_rad=draw(st.floats(-1.4, 0.4)),
            rotation_weight=draw(weights),
        )

    def focus() -> FocusShot:
        near = draw(st.floats(0.5, 20.0))
        far = draw(st.one_of(st.just(math.inf), st.floats(near + 0.2, 100.0)))
        return FocusShot(ExplicitFocus(near, far), draw(weights), draw(weights))

    first = _seq("first", 0.0, 10.0, focus=focus(), targets=(target_shot("a"), target_shot("b")))
    # The second frames only "a": "b"'s terms must ramp out, not vanish.
    second = _seq("second", 10.0, math.inf, blend, focus=focus(), targets=(target_shot("a"),))
    return ShotScript((first, second), _geometry()), blend, 10.0


def _flatten(script: ShotScript, t: float) -> dict[str, float]:
    values = shot_values_at(script, t, _scene(), CAMERA_AT)
    out: dict[str, float] = {}
    if values.focus is not None:
        out["near_m"] = values.focus.near_m
        out["inv_far"] = values.focus.inverse_far_per_m
        out["w_near"] = values.focus.near_weight
        out["w_far"] = values.focus.far_weight
    for tv in values.targets:
        out[f"{tv.target_id}.w_d"] = tv.distance_weight
        out[f"{tv.target_id}.w_R"] = tv.rotation_weight
        if tv.distance_m is not None:
            out[f"{tv.target_id}.d"] = tv.distance_m
        if tv.rotation_rad is not None:
            out[f"{tv.target_id}.yaw"] = tv.rotation_rad[0]
            out[f"{tv.target_id}.pitch"] = tv.rotation_rad[1]
        for p in tv.points:
            out[f"{tv.target_id}.{p.point_name}.x"] = p.x
            out[f"{tv.target_id}.{p.point_name}.y"] = p.y
            out[f"{tv.target_id}.{p.point_name}.w"] = p.weight
    return out


@settings(max_examples=150, deadline=None)
@given(case=two_shots(), u=st.floats(-0.5, 1.5), tick_s=st.floats(0.001, 0.3))
def test_blending_never_jumps_more_than_the_blend_allows(
    case: tuple[ShotScript, float, float], u: float, tick_s: float
) -> None:
    script, blend, start = case
    t = start + u * blend
    before, after = _flatten(script, t), _flatten(script, t + tick_s)
    ends = _flatten(script, start - 1e-9), _flatten(script, start + blend + 1.0)
    # A term dropped when its weight reaches 0 counts as weight 0 (so it must have ramped
    # out); its desired value then has no weight behind it and is not compared.
    for key in before.keys() | after.keys():
        is_weight = key.endswith(".w") or key.startswith("w_") or ".w_" in key
        if not is_weight and (key not in before or key not in after):
            continue
        value = before.get(key, 0.0)
        a, b = ends[0].get(key, 0.0), ends[1].get(key, 0.0)
        if is_weight:
            span = abs(b - a)  # weights move linearly: at most |dw| * tick / blend
            allowed = span * tick_s / blend
        else:
            # Values follow a smoothstep (slope <= 1.5); a value one side lacks stays put.
            if key.endswith(".yaw"):
                span = abs(math.remainder(b - a, 2 * math.pi)) if key in ends[1] else 0.0
            else:
                span = abs(b - a) if key in ends[0] and key in ends[1] else 0.0
            allowed = 1.5 * span * tick_s / blend
        later = after.get(key, 0.0)
        change = later - value
        if key.endswith(".yaw"):
            change = math.remainder(change, 2 * math.pi)
        assert abs(change) <= allowed + 1e-9, (key, value, later, allowed)
        assert math.isfinite(later)


@settings(max_examples=60, deadline=None)
@given(case=two_shots())
def test_blend_starts_at_the_previous_shot_and_ends_at_the_next(
    case: tuple[ShotScript, float, float],
) -> None:
    script, blend, start = case
    just_before = shot_values_at(script, start - 1e-9, _scene(), CAMERA_AT)
    at_start = shot_values_at(script, start, _scene(), CAMERA_AT)
    almost_done = shot_values_at(script, start + blend * (1 - 1e-7), _scene(), CAMERA_AT)
    done = shot_values_at(script, start + blend + 0.01, _scene(), CAMERA_AT)
    second = script.sequences[1]
    alone = ShotSequence("alone", 0.0, math.inf, 0.0, second.focus, second.targets)
    only_second = shot_values_at(
        ShotScript((alone,), _geometry()), blend + 0.01, _scene(), CAMERA_AT
    )
    assert at_start.focus is not None and just_before.focus is not None
    assert at_start.focus.near_m == pytest.approx(just_before.focus.near_m)
    assert at_start.focus.near_weight == pytest.approx(just_before.focus.near_weight)
    a0, a1 = just_before.target("a"), at_start.target("a")
    assert a0 is not None and a1 is not None
    assert a1.distance_m == pytest.approx(a0.distance_m)
    assert a1.distance_weight == pytest.approx(a0.distance_weight)
    assert a1.points[0].x == pytest.approx(a0.points[0].x)
    # "b" is still there at the start of the blend with its full weight ...
    b0, b1 = just_before.target("b"), at_start.target("b")
    assert b0 is not None and b1 is not None
    assert b1.distance_weight == pytest.approx(b0.distance_weight)
    # ... almost weightless at its end, and gone after it.
    b_end = almost_done.target("b")
    assert b_end is not None
    assert b_end.distance_weight <= b0.distance_weight * 1e-6 + 1e-12
    assert done.target("b") is None
    assert done == only_second


def test_weight_from_zero_ramps_in() -> None:
    shot = TargetShot("a", points=(ImagePoint("nose", 0.3, 0.3),), image_weight=8.0)
    script = ShotScript(
        (_seq("empty", 0, 10), _seq("framed", 10, 20, 2.0, targets=(shot,))), _geometry()
    )
    for t, w in [(9.0, None), (10.0, 0.0), (10.5, 2.0), (11.0, 4.0), (12.0, 8.0)]:
        tv = shot_values_at(script, t, _scene(), CAMERA_AT).target("a")
        if w is None:
            assert tv is None
        else:
            assert tv is not None and tv.points[0].weight == pytest.approx(w)
            assert (tv.points[0].x, tv.points[0].y) == (0.3, 0.3)  # no jump in the value


def test_yaw_blends_the_short_way_and_keeps_the_horizon_level() -> None:
    a = TargetShot("a", relative_yaw_rad=3.0, relative_pitch_rad=-0.5, rotation_weight=1.0)
    b = TargetShot("a", relative_yaw_rad=-3.0, relative_pitch_rad=0.2, rotation_weight=1.0)
    script = ShotScript(
        (_seq("one", 0, 10, targets=(a,)), _seq("two", 10, 20, 4.0, targets=(b,))), _geometry()
    )
    times = np.linspace(9.0, 15.0, 25)
    yaws = []
    for t in times:
        tv = shot_values_at(script, float(t), _scene(), CAMERA_AT).target("a")
        assert tv is not None and tv.rotation_rad is not None
        yaws.append(tv.rotation_rad[0])
    # Through pi, never through 0.
    assert min(abs(y) for y in yaws) > 3.0 - 1e-9
    preds = [prediction("a", np.array([11.0, 12.0]), SCENE_A, heading_rad=0.4)]
    ref = _reference(script, [11.0, 12.0], preds, camera_at=CAMERA_AT)
    for step in ref.steps:
        assert abs(float(camera_roll_sine(step.targets[0].desired_camera_rotation))) < 1e-12


def test_far_limit_at_infinity_blends_through_inverse_distance() -> None:
    deep = FocusShot(DeepFocus(("a",), 1.0), 10.0, 10.0)
    shallow = FocusShot(RelativeFocus("a", -0.5, 1.0), 10.0, 10.0)
    script = ShotScript(
        (_seq("deep", 0, 10, focus=deep), _seq("shallow", 10, 20, 2.0, focus=shallow)), _geometry()
    )
    d = float(np.linalg.norm(SCENE_A - CAMERA_AT))
    fars = []
    for t in np.linspace(9.0, 13.0, 41):
        focus = shot_values_at(script, float(t), _scene(), CAMERA_AT).focus
        assert focus is not None
        fars.append(focus.far_m)
        expected_inv = smoothstep((t - 10.0) / 2.0) / (d + 1.0)
        assert focus.inverse_far_per_m == pytest.approx(expected_inv)
        assert not math.isnan(focus.far_m)
    assert math.isinf(fars[0]) and fars[-1] == pytest.approx(d + 1.0)
    assert all(b <= a for a, b in itertools.pairwise(fars))


def _focus(script: ShotScript, t: float) -> FocusValues:
    focus = shot_values_at(script, t, _scene(), CAMERA_AT).focus
    assert focus is not None
    return focus


def _target_a(script: ShotScript, t: float) -> TargetValues:
    values = shot_values_at(script, t, _scene(), CAMERA_AT).target("a")
    assert values is not None
    return values


def test_rack_focus_travels_between_targets() -> None:
    rack = FocusShot(RackFocus("a", "b", start_after_s=2.0, duration_s=4.0), 10.0, 10.0)
    script = ShotScript((_seq("rack", 0, 20, focus=rack),), _geometry())
    da = float(np.linalg.norm(SCENE_A - CAMERA_AT))
    db = float(np.linalg.norm(SCENE_B - CAMERA_AT))
    near = [_focus(script, t).near_m for t in (0.0, 2.0, 4.0, 6.0, 9.0)]
    assert near[0] == pytest.approx(da - 0.5) and near[1] == pytest.approx(da - 0.5)
    assert near[2] == pytest.approx((da + db) / 2 - 0.5)
    assert near[3] == pytest.approx(db - 0.5) and near[4] == pytest.approx(db - 0.5)


def test_distance_sweep_ramps_the_desired_distance() -> None:
    shot = TargetShot(
        "a", distance_m=6.0, distance_sweep=DistanceSweep(15.0, 10.0, 1.0), distance_weight=5.0
    )
    script = ShotScript((_seq("dolly", 0, 20, targets=(shot,)),), _geometry())
    d = [_target_a(script, t).distance_m for t in (0.0, 1.0, 6.0, 11.0, 15.0)]
    assert d == pytest.approx([6.0, 6.0, 10.5, 15.0, 15.0])


def test_unset_yaw_keeps_the_camera_side() -> None:
    shot = TargetShot("a", relative_pitch_rad=-0.3, rotation_weight=1.0)
    script = ShotScript((_seq("high", 0, 20, targets=(shot,)),), _geometry())
    heading = 0.4
    tv = shot_values_at(script, 1.0, _scene(heading), CAMERA_AT).target("a")
    assert tv is not None and tv.rotation_rad is not None
    bearing = math.atan2(SCENE_A[1] - CAMERA_AT[1], SCENE_A[0] - CAMERA_AT[0])
    assert tv.rotation_rad == pytest.approx(
        (math.remainder(bearing - heading, 2 * math.pi), -0.3, 0.0)
    )
    # Straight overhead there is no side to keep: the front.
    overhead = shot_values_at(
        script, 1.0, _scene(heading), SCENE_A + np.array([0.0, 0.0, -8.0])
    ).target("a")
    assert overhead is not None and overhead.rotation_rad is not None
    assert overhead.rotation_rad[0] == pytest.approx(math.pi)


def test_dutch_angle_rotates_about_the_optical_axis() -> None:
    shot = TargetShot(
        "a",
        relative_yaw_rad=math.pi,
        relative_pitch_rad=0.1,
        relative_roll_rad=0.2,
        rotation_weight=1.0,
    )
    script = ShotScript((_seq("dutch", 0, 20, targets=(shot,)),), _geometry())
    ref = _reference(
        script,
        [1.0],
        [prediction("a", np.array([1.0]), SCENE_A, heading_rad=0.4)],
        camera_at=CAMERA_AT,
    )
    r = ref.steps[0].targets[0].desired_camera_rotation
    np.testing.assert_allclose(r, camera_rotation(0.2, 0.1, 0.4 + math.pi), atol=1e-12)
    # Same optical axis as the level version: only the horizon turns.
    level = desired_camera_rotation(0.4, math.pi, 0.1)
    np.testing.assert_allclose(r[:, 2], level[:, 2], atol=1e-12)


def test_near_limit_is_floored_when_the_camera_is_close() -> None:
    focus = FocusShot(RelativeFocus("a", -2.5, 1.0), 1.0, 1.0)
    script = ShotScript((_seq("close", 0, 20, focus=focus),), _geometry())
    values = shot_values_at(script, 1.0, _scene(), SCENE_A + np.array([-2.0, 0.0, 0.0]))
    assert values.focus is not None
    assert values.focus.near_m == MIN_NEAR_M
    assert values.focus.far_m == pytest.approx(3.0)


def test_front_shot_looks_at_the_face() -> None:
    # Relative yaw pi: the optical axis points against the target's heading.
    heading = 1.1
    r = desired_camera_rotation(heading, math.pi, 0.0)
    np.testing.assert_allclose(r[:, 2], -heading_rotation(heading)[:, 0], atol=1e-12)
    roll, pitch, yaw = camera_rpy(r)
    assert (roll, pitch) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert math.remainder(yaw - heading - math.pi, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
