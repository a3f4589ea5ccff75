"""The simulated scene: scripted paths, noisy tracks, faults and scenery."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cinepilot.core.geometry import wrap_angle
from cinepilot.messages.targets import encode_track, parse_track
from sitl.scene import (
    SCENARIOS,
    Leg,
    ObservationNoise,
    PersonScript,
    Scene,
    SceneError,
)
from sitl.scene.paths import PersonPath

PARK = Scene("park", seed=0)
DT_S = 0.05
TIMES = np.arange(0.0, PARK.duration_s + 3.0, DT_S)


def positions(scene: Scene, target_id: str, times: np.ndarray) -> np.ndarray:
    return np.array([scene.truth(float(t))[target_id].position_ned_m for t in times])


# -------------------------------------------------------------------------------- truth


def test_park_is_the_paper_scene() -> None:
    assert PARK.target_ids == ("man", "woman")
    assert 105.0 <= PARK.duration_s <= 115.0
    for t in TIMES:
        for person in PARK.truth(float(t)).values():
            assert person.position_ned_m[2] == 0.0  # flat ground
            assert np.linalg.norm(person.position_ned_m) < 40.0
    speeds = [
        np.linalg.norm(PARK.truth(float(t))["man"].velocity_ned_m_s)
        for t in np.arange(0.0, 30.0, 0.5)
    ]
    assert 1.0 <= np.median(speeds) <= 1.4


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_truth_is_continuous(scenario: str) -> None:
    scene = Scene(scenario)
    truths = [scene.truth(float(t)) for t in TIMES]
    for target_id in scene.target_ids:
        p = np.array([truth[target_id].position_ned_m for truth in truths])
        v = np.array([truth[target_id].velocity_ned_m_s for truth in truths])
        max_speed = float(np.max(np.linalg.norm(v, axis=1)))
        steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
        assert np.all(steps <= max_speed * DT_S + 1e-6)
        # C1: the velocity is continuous (accelerations of a walker, < 2 m/s^2) and is the
        # derivative of the position.
        assert np.all(np.linalg.norm(np.diff(v, axis=0), axis=1) <= 2.0 * DT_S)
        finite_difference = np.diff(p, axis=0) / DT_S
        midpoint_v = 0.5 * (v[1:] + v[:-1])
        assert np.max(np.abs(finite_difference - midpoint_v)) < 0.02
        headings = np.array([truth[target_id].heading_rad for truth in truths])
        assert np.all(headings >= -math.pi) and np.all(headings < math.pi)
        assert np.max(np.abs(wrap_angle(np.diff(headings)))) < 1.0 * DT_S  # < 1 rad/s


def test_park_timeline() -> None:
    def sep(t: float) -> float:
        truth = PARK.truth(t)
        return float(np.linalg.norm(truth["man"].position_ned_m - truth["woman"].position_ned_m))

    # Side by side, 1.5-2 m apart, whenever they walk together, turns included.
    for block in ((0.0, 30.0), (60.0, 110.0)):
        for t in np.arange(*block, 0.25):
            assert 1.5 <= sep(float(t)) <= 2.0
    # Apart in the third and fourth sequences: the man's loop.
    assert max(sep(float(t)) for t in np.arange(33.0, 58.0, 0.25)) > 6.0
    # Changes of heading: east after seq. 2, then north, west, south.
    for t, heading in ((30.0, math.pi / 2), (75.0, 0.0), (90.0, -math.pi / 2), (105.0, math.pi)):
        assert abs(wrap_angle(PARK.truth(t)["man"].heading_rad - heading)) < 0.05
    # The stops: both at 31.5-33, the woman through the fourth sequence, both at the end.
    for t, who in ((33.0, "man"), (33.0, "woman"), (45.0, "woman"), (59.0, "man"), (112.0, "man")):
        assert np.linalg.norm(PARK.truth(t)[who].velocity_ned_m_s) < 1e-6
    # The man's loop closes: he stops where he set off, at her side.
    assert PARK.truth(58.0)["man"].position_ned_m == pytest.approx(
        PARK.truth(33.0)["man"].position_ned_m, abs=1e-6
    )


def test_body_points_follow_heading_and_config_offsets() -> None:
    truth = PARK.truth(30.0)["man"]  # heading east
    assert truth.heading_rad == pytest.approx(math.pi / 2, abs=1e-6)
    nose = truth.body_points_ned_m["nose"] - truth.position_ned_m
    assert nose == pytest.approx([0.0, 0.10, -1.65], abs=2e-3)
    assert truth.body_points_ned_m["head_top"][2] == pytest.approx(-1.80)
    scene = Scene("park", body_points_frd_m={"woman": {"nose": (0.1, 0.0, -1.52)}})
    woman = scene.truth(0.0)["woman"]
    assert set(woman.body_points_ned_m) == {"nose"}
    assert woman.body_points_ned_m["nose"] - woman.position_ned_m == pytest.approx(
        [0.1, 0.0, -1.52]
    )
    with pytest.raises(SceneError):
        Scene("park", body_points_frd_m={"dog": {"nose": (0.0, 0.0, 0.0)}})
    with pytest.raises(SceneError):
        Scene("park", body_points_frd_m={"man": {"nose": (0.0, 0.0)}})
    with pytest.raises(ValueError, match="read-only"):
        truth.position_ned_m[0] = 1.0


def test_other_scenarios() -> None:
    walk = Scene("walk")
    assert walk.target_ids == ("man",)
    a, b = walk.truth(0.0)["man"], walk.truth(10.0)["man"]
    assert b.position_ned_m - a.position_ned_m == pytest.approx([12.0, 0.0, 0.0], abs=1e-6)
    circle = Scene("circle")
    radii = [np.linalg.norm(circle.truth(float(t))["man"].position_ned_m) for t in range(0, 200, 7)]
    assert radii == pytest.approx([8.0] * len(radii), abs=1e-3)
    standing = Scene("standing")
    assert np.linalg.norm(standing.truth(50.0)["woman"].velocity_ned_m_s) == 0.0
    with pytest.raises(SceneError, match="unknown scenario"):
        Scene("moon")


def test_too_tight_a_formation_turn_is_refused() -> None:
    legs = (Leg(1.0, 0.2, math.pi, lateral_m=2.0),)
    with pytest.raises(SceneError, match="too tight"):
        PersonPath(PersonScript("x", 1.7, (0.0, 0.0), 0.0, 0.2, legs))
    with pytest.raises(SceneError):
        Leg(0.0, 1.0)
    with pytest.raises(SceneError):
        Leg(1.0, -1.0)


# --------------------------------------------------------------------------- perception


def test_observations_are_deterministic_per_seed() -> None:
    times = [0.0, 0.1, 12.3, 57.0]
    a = [encode_track(t) for s in times for t in Scene("park", seed=7).observe(s)]
    other = Scene("park", seed=7)
    other.observe(99.0)  # observing something else in between changes nothing
    b = [encode_track(t) for s in times for t in other.observe(s)]
    c = [encode_track(t) for s in times for t in Scene("park", seed=8).observe(s)]
    assert a == b
    assert a != c


def test_noise_statistics_match_the_paper() -> None:
    scene = Scene("park", seed=1)
    times = np.arange(0.0, 100.0, 0.05)
    errors, heading_errors = [], []
    for t in times:
        truth = scene.truth(float(t))
        for track in scene.observe(float(t)):
            true = truth[track.target_id]
            errors.append(track.position.as_array() - true.position_ned_m)  # type: ignore[union-attr]
            assert track.heading_rad is not None
            heading_errors.append(wrap_angle(track.heading_rad - true.heading_rad))
    e = np.array(errors)
    assert len(e) == 2 * len(times)
    assert np.std(e, axis=0) == pytest.approx([0.04, 0.04, 0.04], rel=0.06)
    assert np.abs(np.mean(e, axis=0)).max() < 0.004
    assert np.std(heading_errors) == pytest.approx(0.01, rel=0.06)


def test_tracks_survive_the_wire() -> None:
    for track in PARK.observe(40.0):
        assert parse_track(encode_track(track), expected_id=track.target_id) == track
        assert track.position_covariance_m2 is not None
        assert track.position_covariance_m2[0][0] == pytest.approx(0.04**2)


def test_dropouts_and_outliers_as_configured() -> None:
    noise = ObservationNoise(dropout_probability=0.3, outlier_probability=0.1)
    scene = Scene("park", seed=2, noise=noise)
    times = np.arange(0.0, 100.0, 0.1)
    received = outliers = 0
    for t in times:
        truth = scene.truth(float(t))
        for track in scene.observe(float(t)):
            received += 1
            jump = track.position.as_array() - truth[track.target_id].position_ned_m  # type: ignore[union-attr]
            if np.linalg.norm(jump) > 1.0:
                outliers += 1
                assert np.linalg.norm(jump[:2]) == pytest.approx(3.0, abs=0.3)
    expected = 2 * len(times)
    assert received / expected == pytest.approx(0.7, abs=0.04)
    assert outliers / received == pytest.approx(0.1, abs=0.03)


def test_stale_window_suppresses_one_target() -> None:
    scene = Scene("park", seed=0)
    scene.stale("woman", 10.0, 12.0)
    assert {t.target_id for t in scene.observe(9.99)} == {"man", "woman"}
    assert {t.target_id for t in scene.observe(10.0)} == {"man"}
    assert {t.target_id for t in scene.observe(11.9)} == {"man"}
    assert {t.target_id for t in scene.observe(12.0)} == {"man", "woman"}
    with pytest.raises(SceneError):
        scene.stale("dog", 0.0, 1.0)
    with pytest.raises(SceneError):
        scene.stale("man", 2.0, 1.0)
    with pytest.raises(SceneError):
        scene.observe(-1.0)


# ------------------------------------------------------------------------------ scenery


def test_static_objects_are_deterministic_varied_and_clear_of_paths() -> None:
    objects = PARK.static_objects()
    assert objects == Scene("park", seed=99).static_objects()
    assert {o.kind for o in objects} == {"tree", "box", "pole", "wall"}
    depths = [math.hypot(*o.position_ned_m[:2]) for o in objects]
    assert min(depths) < 10.0 and max(depths) > 40.0  # near, middle and far objects
    path = np.vstack(
        [positions(PARK, i, np.arange(0.0, PARK.duration_s, 0.25))[:, :2] for i in PARK.target_ids]
    )
    for obj in objects:
        assert obj.position_ned_m[2] == 0.0
        assert all(s > 0.0 for s in obj.size_m)
        assert all(0 <= c <= 255 for c in obj.color_rgb)
        half = np.array(obj.size_m[:2]) / 2.0
        outside = np.maximum(np.abs(path - np.array(obj.position_ned_m[:2])) - half, 0.0)
        assert np.min(np.linalg.norm(outside, axis=1)) > 1.5


def test_people_wait_on_their_marks_until_action() -> None:
    scene = Scene("park")
    start = scene.truth(0.0)
    scene.set_action(math.inf)  # cinepilot sim: until the daemon's script starts
    for t in (0.0, 30.0, 300.0):
        for target_id, truth in scene.truth(t).items():
            assert np.allclose(truth.position_ned_m, start[target_id].position_ned_m)
            assert np.allclose(truth.velocity_ned_m_s, 0.0)
    scene.set_action(50.0)  # action: the scene runs from there, on the same clock
    later = scene.truth(57.5)
    assert all(
        np.allclose(later[i].position_ned_m, PARK.truth(7.5)[i].position_ned_m)
        for i in scene.target_ids
    )
    tracks = scene.observe(57.5)
    assert tracks and all(t.stamp_s == 57.5 for t in tracks)
    with pytest.raises(SceneError):
        scene.set_action(math.nan)
