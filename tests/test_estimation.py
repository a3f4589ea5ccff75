"""Target tracking: filtering accuracy, prediction, gating, re-acquisition, ordering, time.

Scenarios are seeded; detections arrive at 10 Hz with the paper's noise (sigma 0.04 m on
position, 0.01 rad on heading) unless a test says otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cinepilot.core.geodesy import GeodeticPosition, LocalTangentPlane
from cinepilot.core.geometry import rotation_to_quaternion, rpy_to_rotation, wrap_angle
from cinepilot.estimation.chi2 import chi2_cdf, chi2_quantile
from cinepilot.estimation.filter import TargetFilter
from cinepilot.estimation.localise import localise_track
from cinepilot.estimation.settings import TrackerSettings, TrackerSettingsError
from cinepilot.estimation.tracker import Outcome, TargetTracker, UnknownTargetError
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.targets import PositionNed, TargetTrack, encode_track
from tests.track_messages import track_object

SIGMA_M = 0.04
SIGMA_RAD = 0.01
RATE_HZ = 10.0
SPEED_M_S = 1.4
HORIZON_S = 1.5  # N = 5 steps of 0.3 s


# ------------------------------------------------------------------------- scenarios


@dataclass(frozen=True)
class Truth:
    position_ned_m: np.ndarray
    heading_rad: float


def straight_walk(t: float) -> Truth:
    """North-east at 1.4 m/s, facing where it walks."""
    heading = math.radians(30.0)
    d = SPEED_M_S * t
    return Truth(np.array([d * math.cos(heading), d * math.sin(heading), 0.0]), heading)


def turning_walk(turn_start_s: float, turn_duration_s: float) -> Callable[[float], Truth]:
    """North at 1.4 m/s, a 90 deg left-to-right turn on a circular arc, then east."""
    omega = (math.pi / 2.0) / turn_duration_s
    radius = SPEED_M_S / omega
    t1 = turn_start_s + turn_duration_s

    def truth(t: float) -> Truth:
        if t < turn_start_s:
            return Truth(np.array([SPEED_M_S * t, 0.0, 0.0]), 0.0)
        n0 = SPEED_M_S * turn_start_s
        if t < t1:
            a = omega * (t - turn_start_s)
            return Truth(np.array([n0 + radius * math.sin(a), radius * (1 - math.cos(a)), 0.0]), a)
        return Truth(np.array([n0 + radius, radius + SPEED_M_S * (t - t1), 0.0]), math.pi / 2)

    return truth


def detections(
    truth: Callable[[float], Truth],
    duration_s: float,
    seed: int,
    *,
    start_s: float = 0.0,
    heading: bool = True,
) -> Iterator[tuple[float, Truth, TargetTrack]]:
    rng = np.random.default_rng(seed)
    for k in range(round(duration_s * RATE_HZ)):
        t = start_s + k / RATE_HZ
        x = truth(t)
        z = x.position_ned_m + rng.normal(0.0, SIGMA_M, 3)
        h = float(wrap_angle(x.heading_rad + rng.normal(0.0, SIGMA_RAD))) if heading else None
        yield t, x, TargetTrack("man", t, PositionNed(*z), heading_rad=h)


def rms(values: Any) -> float:
    return float(np.sqrt(np.mean(np.square(values))))


# -------------------------------------------------------------------------- accuracy


def test_filtered_position_halves_the_measurement_error() -> None:
    tracker = TargetTracker()
    raw, filtered, predicted, heading = [], [], [], []
    for t, x, track in detections(straight_walk, 30.0, seed=1):
        assert tracker.update(track, now_s=t).accepted
        p = tracker.predict("man", [t, t + HORIZON_S], now_s=t)
        if t < 2.0:  # let the filter converge from an unknown velocity
            continue
        raw.append(np.linalg.norm(track.position.as_array() - x.position_ned_m))  # type: ignore[union-attr]
        filtered.append(np.linalg.norm(p.positions_ned_m[0] - x.position_ned_m))
        predicted.append(
            np.linalg.norm(p.positions_ned_m[1] - straight_walk(t + HORIZON_S).position_ned_m)
        )
        heading.append(wrap_angle(p.heading_rad[0] - x.heading_rad))
    # Measured (seed 1): raw 0.069 m, filtered ~0.031 m, 1.5 s prediction ~0.10 m RMS.
    assert rms(filtered) <= 0.5 * rms(raw)
    assert rms(predicted) < 0.15
    assert rms(heading) < SIGMA_RAD
    assert tracker.rejects == {}


def test_ninety_degree_turn_is_followed_and_recovered_within_two_seconds() -> None:
    """Recovery: the 1.5 s prediction error, RMS over 8 seeded runs, is below 0.3 m (twice
    the straight-walk bound) from at most 2 s after the turn ends and stays there; the
    filtered position never lags the turn by more than 0.15 m; no detection is gated out."""
    turn_start, turn_duration = 5.0, 1.0
    truth = turning_walk(turn_start, turn_duration)
    turn_end = turn_start + turn_duration
    runs_pred: list[list[float]] = []
    runs_pos: list[list[float]] = []
    times: list[float] = []
    for seed in range(8):
        tracker = TargetTracker()
        pred_err: list[float] = []
        pos_err: list[float] = []
        times = []
        for t, x, track in detections(truth, 10.0, seed=100 + seed):
            assert tracker.update(track, now_s=t).outcome in (Outcome.INITIALISED, Outcome.FUSED)
            p = tracker.predict("man", [t, t + HORIZON_S], now_s=t)
            times.append(t)
            pos_err.append(float(np.linalg.norm(p.positions_ned_m[0] - x.position_ned_m)))
            future = truth(t + HORIZON_S).position_ned_m
            pred_err.append(float(np.linalg.norm(p.positions_ned_m[1] - future)))
        assert tracker.outcomes.get("outlier.heading", 0) == 0
        runs_pred.append(pred_err)
        runs_pos.append(pos_err)
    ts = np.array(times)
    pred_rms = np.sqrt(np.mean(np.square(runs_pred), axis=0))
    pos_rms = np.sqrt(np.mean(np.square(runs_pos), axis=0))
    late = ts >= turn_end
    bad = ts[late & (pred_rms > 0.3)]
    recovery_s = (bad.max() + 1.0 / RATE_HZ - turn_end) if bad.size else 0.0
    # Measured: recovered ~0.5 s after the turn; worst filtered lag ~0.08 m.
    assert recovery_s <= 2.0
    assert float(np.max(np.square(runs_pos) ** 0.5)) < 0.15
    # During the turn the straight-line prediction is expected to be wrong: the test is
    # meaningful only if it was.
    assert pred_rms[(ts > turn_start - HORIZON_S) & (ts < turn_end)].max() > 0.3
    assert pos_rms[ts > 2.0].max() < 0.1


def test_heading_follows_the_turn() -> None:
    truth = turning_walk(3.0, 1.0)
    tracker = TargetTracker()
    errors = []
    for t, x, track in detections(truth, 6.0, seed=7):
        tracker.update(track, now_s=t)
        errors.append(
            wrap_angle(tracker.predict("man", [t], now_s=t).heading_rad[0] - x.heading_rad)
        )
    assert max(abs(e) for e in errors[10:]) < 0.05


def test_heading_wraps_across_pi() -> None:
    # Standing still, turning left at 0.5 rad/s from 3.0 rad through +-pi to -3.0 rad.
    rng = np.random.default_rng(3)
    tracker = TargetTracker()
    for k in range(40):
        t = k / RATE_HZ
        yaw = float(wrap_angle(3.0 + 0.5 * t))
        track = TargetTrack(
            "man",
            t,
            PositionNed(*rng.normal(0.0, SIGMA_M, 3)),
            heading_rad=float(wrap_angle(yaw + rng.normal(0.0, SIGMA_RAD))),
        )
        assert tracker.update(track, now_s=t).outcome in (Outcome.INITIALISED, Outcome.FUSED)
        p = tracker.predict("man", [t, t + 1.0], now_s=t)
        assert abs(wrap_angle(p.heading_rad[0] - yaw)) < 0.05
        assert np.all(p.heading_rad >= -math.pi) and np.all(p.heading_rad < math.pi)
        if k > 20:  # the yaw rate has been learnt: the prediction continues the turn
            assert abs(wrap_angle(p.heading_rad[1] - (yaw + 0.5))) < 0.1
    assert tracker.outcomes.get("outlier.heading", 0) == 0


def test_heading_from_velocity_when_the_track_has_none() -> None:
    tracker = TargetTracker()
    for t, _, track in detections(straight_walk, 4.0, seed=5, heading=False):
        tracker.update(track, now_s=t)
    p = tracker.predict("man", [4.0, 5.0], now_s=4.0)
    np.testing.assert_allclose(p.heading_rad, math.radians(30.0), atol=0.05)


# ------------------------------------------------------------------- gating, re-acquire


def walk_then(seed: int = 11, duration_s: float = 3.0) -> tuple[TargetTracker, float]:
    tracker = TargetTracker()
    t = 0.0
    for t, _, track in detections(straight_walk, duration_s, seed=seed):
        tracker.update(track, now_s=t)
    return tracker, t


def at(t: float, offset: Any = (0.0, 0.0, 0.0), **kw: Any) -> TargetTrack:
    p = straight_walk(t).position_ned_m + np.asarray(offset, dtype=float)
    return TargetTrack("man", t, PositionNed(*p), **kw)


def test_a_single_jump_is_not_believed() -> None:
    tracker, t = walk_then()
    result = tracker.update(at(t + 0.1, (5.0, 0.0, 0.0)), now_s=t + 0.1)
    assert result.outcome is Outcome.OUTLIER and not result.accepted
    p = tracker.predict("man", [t + 0.1], now_s=t + 0.1)
    assert np.linalg.norm(p.positions_ned_m[0] - straight_walk(t + 0.1).position_ned_m) < 0.1
    # The next honest detection is fused as usual; the jump never moved the estimate.
    assert tracker.update(at(t + 0.2), now_s=t + 0.2).outcome is Outcome.FUSED
    assert tracker.outcomes["outlier"] == 1


def test_flickering_outliers_never_take_over() -> None:
    # An id swap flickering every other frame: the candidates never become consecutive.
    tracker, t = walk_then()
    for k in range(1, 21):
        tk = t + k / RATE_HZ
        offset = (5.0, 0.0, 0.0) if k % 2 else (0.0, 0.0, 0.0)
        tracker.update(at(tk, offset), now_s=tk)
    assert tracker.outcomes["outlier"] == 10
    assert tracker.outcomes.get("reacquired", 0) == 0
    p = tracker.predict("man", [t + 2.0], now_s=t + 2.0)
    assert np.linalg.norm(p.positions_ned_m[0] - straight_walk(t + 2.0).position_ned_m) < 0.1


def test_a_target_that_really_moved_is_reacquired() -> None:
    tracker, t = walk_then()
    n = tracker.settings.reacquire_detections
    shift = np.array([5.0, 0.0, 0.0])
    outcomes = []
    for k in range(1, n + 3):
        tk = t + k / RATE_HZ
        outcomes.append(tracker.update(at(tk, shift), now_s=tk).outcome)
    assert outcomes[: n - 1] == [Outcome.OUTLIER] * (n - 1)
    assert outcomes[n - 1] is Outcome.REACQUIRED
    assert outcomes[n:] == [Outcome.FUSED, Outcome.FUSED]
    tk = t + (n + 2) / RATE_HZ
    p = tracker.predict("man", [tk, tk + 1.0], now_s=tk)
    np.testing.assert_allclose(
        p.positions_ned_m[0], straight_walk(tk).position_ned_m + shift, atol=0.02
    )
    # The fit through the candidates recovered the walking velocity too.
    np.testing.assert_allclose(
        p.velocities_ned_m_s[0], straight_walk(1.0).position_ned_m, atol=0.05
    )


def test_inconsistent_candidates_do_not_reacquire() -> None:
    tracker, t = walk_then()
    rng = np.random.default_rng(0)
    for k in range(1, 9):
        tk = t + k / RATE_HZ
        scatter = np.array([5.0, 0.0, 0.0]) + rng.uniform(-2.0, 2.0, 3)
        assert tracker.update(at(tk, scatter), now_s=tk).outcome is Outcome.OUTLIER


def test_gate_widens_while_coasting() -> None:
    # After 1.5 s without detections a target 0.8 m off its coasted track is re-captured
    # at once; right after a detection, the same offset is an outlier.
    tracker, t = walk_then()
    assert tracker.update(at(t + 0.1, (0.8, 0, 0)), now_s=t + 0.1).outcome is Outcome.OUTLIER
    tracker, t = walk_then()
    assert tracker.update(at(t + 1.6, (0.8, 0, 0)), now_s=t + 1.6).outcome is Outcome.FUSED


def test_heading_flip_is_gated_on_its_own() -> None:
    tracker, t = walk_then()
    heading = math.radians(30.0)
    result = tracker.update(
        at(t + 0.1, heading_rad=float(wrap_angle(heading + math.pi))), now_s=t + 0.1
    )
    assert result.outcome is Outcome.FUSED
    assert result.outlier_parts == ("heading",)
    p = tracker.predict("man", [t + 0.1], now_s=t + 0.1)
    assert abs(wrap_angle(p.heading_rad[0] - heading)) < 0.05


def test_a_lasting_heading_flip_across_pi_is_reacquired() -> None:
    # The detector now reports the back of the target, pi away, the noise straddling +-pi:
    # the candidates must be unwrapped to be seen as consistent.
    tracker = TargetTracker()
    for k in range(20):
        t = k / RATE_HZ
        tracker.update(TargetTrack("man", t, PositionNed(0, 0, 0), heading_rad=0.0), now_s=t)
    n = tracker.settings.reacquire_detections
    parts = []
    for k in range(20, 20 + n):
        t = k / RATE_HZ
        flipped = math.pi - 0.005 if k % 2 else -math.pi + 0.005
        result = tracker.update(TargetTrack("man", t, PositionNed(0, 0, 0), heading_rad=flipped), t)
        parts.append(result.outlier_parts)
    assert parts[: n - 1] == [("heading",)] * (n - 1) and parts[-1] == ()
    p = tracker.predict("man", [t], now_s=t)
    assert abs(wrap_angle(p.heading_rad[0] - math.pi)) < 0.01


# ------------------------------------------------------------------ validation in loop


def message(t: float, **overrides: Any) -> dict[str, Any]:
    msg = track_object("man", t, "ned", [float(v) for v in straight_walk(t).position_ned_m])
    msg.update(overrides)
    return msg


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        ({"position": [math.nan, 0.0, 0.0]}, Reason.NON_FINITE),
        ({"position": [math.inf, 0.0, 0.0]}, Reason.NON_FINITE),
        ({"velocity_ned_m_s": [0.0, -math.inf, 0.0]}, Reason.NON_FINITE),
        ({"heading_rad": math.nan}, Reason.NON_FINITE),
        ({"stamp_s": 100.0}, Reason.FUTURE),
        ({"stamp_s": 0.5}, Reason.TOO_OLD),
        (
            {"frame": "wgs84", "position": {"lat_deg": 1, "lon_deg": 2, "alt_m": 3}},
            Reason.NO_ORIGIN,
        ),
        ({"position": [20_000.0, 0.0, 0.0]}, Reason.OUT_OF_RANGE),
    ],
)
def test_bad_tracks_never_reach_the_filter(overrides: dict[str, Any], reason: Reason) -> None:
    tracker, t = walk_then()
    before = tracker.predict("man", [t + 0.5], now_s=t + 0.1)
    result = tracker.update_payload(message(t + 0.1, **overrides), now_s=t + 0.1)
    assert result.outcome is Outcome.REJECTED and result.reason is reason
    assert tracker.rejects == {reason.value: 1}
    after = tracker.predict("man", [t + 0.5], now_s=t + 0.1)
    np.testing.assert_array_equal(before.positions_ned_m, after.positions_ned_m)


def test_raw_payloads_with_nan_literals_are_counted() -> None:
    tracker = TargetTracker()
    raw = encode_track(at(1.0)).replace(b'"stamp_s":1.0', b'"stamp_s":NaN')
    result = tracker.update_payload(raw, now_s=1.0, expected_id="man")
    assert result.reason is Reason.NON_FINITE
    result = tracker.update_payload(encode_track(at(1.0)), now_s=1.0, expected_id="woman")
    assert result.reason is Reason.ID
    assert tracker.update_payload(b"\x00garbage", now_s=1.0).reason is Reason.MALFORMED
    assert tracker.rejects == {"non_finite": 1, "id": 1, "malformed": 1}
    assert tracker.target_ids == ()


def test_small_clock_offsets_are_tolerated() -> None:
    tracker = TargetTracker()
    # Stamped 0.15 s ahead of the daemon's clock (within the 0.2 s tolerance).
    assert tracker.update(at(1.15), now_s=1.0).accepted
    p = tracker.predict("man", [1.0, 1.3], now_s=1.0)
    assert not p.stale and p.age_s == pytest.approx(-0.15)
    assert np.all(np.isfinite(p.positions_ned_m))


# -------------------------------------------------------------------- order and time


def feed(
    tracker: TargetTracker, tracks: list[TargetTrack], now_of: Callable[[TargetTrack], float]
) -> list[Any]:
    return [tracker.update(tr, now_s=now_of(tr)) for tr in tracks]


def test_late_tracks_are_refiltered_to_the_in_order_result() -> None:
    tracks = [track for _, _, track in detections(straight_walk, 4.0, seed=21)]
    in_order = TargetTracker()
    feed(in_order, tracks, lambda tr: tr.stamp_s + 0.3)
    # Swap neighbours and delay some by 0.3 s (3 frames): all within the 0.5 s window.
    shuffled = list(tracks)
    for i in range(5, len(shuffled) - 3, 7):
        shuffled[i], shuffled[i + 3] = shuffled[i + 3], shuffled[i]
    late = TargetTracker()
    results = feed(
        late, shuffled, lambda tr: tracks[-1].stamp_s if tr is tracks[-1] else tr.stamp_s + 0.3
    )
    assert sum(r.replayed for r in results) > 0
    assert late.outcomes["replayed"] == sum(r.replayed for r in results)
    assert late.rejects == {}
    now = tracks[-1].stamp_s
    a = in_order.predict("man", [now, now + 1.5], now_s=now)
    b = late.predict("man", [now, now + 1.5], now_s=now)
    np.testing.assert_allclose(b.positions_ned_m, a.positions_ned_m, atol=1e-12)
    np.testing.assert_allclose(b.velocities_ned_m_s, a.velocities_ned_m_s, atol=1e-12)
    np.testing.assert_allclose(b.heading_rad, a.heading_rad, atol=1e-12)


def test_too_late_and_duplicate_tracks_are_dropped() -> None:
    tracker, t = walk_then()
    # Still within max_track_age_s of now, but behind the 0.5 s re-filtering window.
    result = tracker.update(at(t - 0.8), now_s=t)
    assert result.reason is Reason.OUT_OF_ORDER
    assert tracker.update(at(t), now_s=t).reason is Reason.DUPLICATE
    # Inside the window, a stamp already fused (27 / 10 Hz exactly, as first sent).
    assert tracker.update(at(27 / RATE_HZ), now_s=t).reason is Reason.DUPLICATE
    assert tracker.rejects == {"out_of_order": 1, "duplicate": 2}


def test_a_one_second_gap_is_coasted() -> None:
    tracker, t = walk_then(duration_s=6.0)
    before = tracker.predict("man", [t], now_s=t)
    gap_end = t + 1.0
    p = tracker.predict("man", [gap_end, gap_end + HORIZON_S], now_s=gap_end)
    assert not p.stale
    assert p.age_s == pytest.approx(1.0)
    # The coasted prediction is still on the walk, and knows it is less certain.
    error = p.positions_ned_m[0] - straight_walk(gap_end).position_ned_m
    assert np.linalg.norm(error) < 0.15
    assert np.all(np.abs(error) < 3.0 * p.position_std_m[0])
    assert np.all(p.position_std_m[0] > before.position_std_m[0])
    assert np.all(p.position_std_m[1] > p.position_std_m[0])
    assert tracker.update(at(gap_end + 0.05), now_s=gap_end + 0.05).outcome is Outcome.FUSED


def test_a_long_gap_marks_the_track_stale_and_restarts_it() -> None:
    tracker, t = walk_then()
    stale_after = tracker.settings.stale_after_s
    assert not tracker.is_stale("man", t + stale_after - 0.05)
    assert tracker.is_stale("man", t + stale_after + 0.05)
    p = tracker.predict("man", [t + 3.0], now_s=t + 3.0)
    assert p.stale and p.age_s == pytest.approx(3.0)
    assert np.all(np.isfinite(p.positions_ned_m))
    health = tracker.health(t + 3.0)
    assert len(health) == 1 and health[0].stale
    # The next detection is not gated against a stale prediction: it starts afresh.
    assert (
        tracker.update(at(t + 3.0, (2.0, -1.0, 0.0)), now_s=t + 3.0).outcome is Outcome.INITIALISED
    )
    assert not tracker.is_stale("man", t + 3.0)


def test_prune_and_forget() -> None:
    tracker, t = walk_then()
    s = tracker.settings
    assert tracker.prune(t + s.forget_after_s - 1.0) == ()
    assert tracker.prune(t + s.forget_after_s + 1.0) == ("man",)
    with pytest.raises(UnknownTargetError):
        tracker.predict("man", [t], now_s=t)


def test_target_count_is_bounded() -> None:
    tracker = TargetTracker(TrackerSettings(max_targets=2))
    for name in ("a", "b", "c"):
        tracker.update(TargetTrack(name, 1.0, PositionNed(0, 0, 0)), now_s=1.0)
    assert tracker.target_ids == ("a", "b")
    assert tracker.rejects == {"too_many_targets": 1}


# ------------------------------------------------------------------------ body points


def test_configured_body_points_follow_the_predicted_pose() -> None:
    tracker = TargetTracker()
    tracker.update(
        TargetTrack("man", 0.0, PositionNed(1.0, 2.0, 0.0), heading_rad=math.pi / 2), 0.0
    )
    p = tracker.predict("man", [0.0, 0.3], now_s=0.0)
    # Facing east, the nose is 0.1 m east of the reference point and 1.65 m up.
    np.testing.assert_allclose(p.body_points_ned_m["nose"][0], [1.0, 2.1, -1.65], atol=1e-9)
    np.testing.assert_allclose(p.body_points_ned_m["knees"], [[1.0, 2.0, -0.5]] * 2, atol=1e-9)
    assert p.body_points_ned_m["nose"].shape == (2, 3)


def test_per_target_body_points_and_full_orientation() -> None:
    settings_ = TrackerSettings(target_body_points_frd_m={"kid": {"nose": (0.0, 0.0, -1.0)}})
    tracker = TargetTracker(settings_)
    rotation = rpy_to_rotation(0.0, 0.3, 0.0)  # leaning back by 0.3 rad
    q = [float(v) for v in rotation_to_quaternion(rotation)]
    tracker.update(TargetTrack("kid", 0.0, PositionNed(0, 0, 0), orientation_wxyz=q), now_s=0.0)  # type: ignore[arg-type]
    p = tracker.predict("kid", [0.0], now_s=0.0)
    assert set(p.body_points_ned_m) == {"nose"}
    np.testing.assert_allclose(
        p.body_points_ned_m["nose"][0], rotation @ [0.0, 0.0, -1.0], atol=1e-9
    )


def test_track_body_points_are_filtered_as_offsets() -> None:
    # The detector reports a nose 1.7 m up and 0.15 m ahead; the filter learns that offset
    # in the target frame and predicts it with the target's motion.
    rng = np.random.default_rng(9)
    tracker = TargetTracker()
    heading = math.radians(30.0)
    forward = np.array([math.cos(heading), math.sin(heading), 0.0])
    nose_offset = 0.15 * forward + np.array([0.0, 0.0, -1.7])
    t = 0.0
    for k in range(40):
        t = k / RATE_HZ
        ref = straight_walk(t).position_ned_m
        nose = ref + nose_offset + rng.normal(0.0, SIGMA_M, 3)
        track = TargetTrack(
            "man",
            t,
            PositionNed(*(ref + rng.normal(0.0, SIGMA_M, 3))),
            heading_rad=heading,
            body_points={
                "nose": PositionNed(*nose),
                "hand": PositionNed(*(ref + np.array([0.0, 0.0, -1.0]))),
            },
        )
        tracker.update(track, now_s=t)
    p = tracker.predict("man", [t + 1.0], now_s=t)
    expected = straight_walk(t + 1.0).position_ned_m + nose_offset
    np.testing.assert_allclose(p.body_points_ned_m["nose"][0], expected, atol=0.15)
    assert set(p.body_points_ned_m) == {"nose", "knees", "hand"}
    assert tracker.outcomes.get("outlier.body_point", 0) == 0


# ------------------------------------------------------------------ frames and inputs


def test_wgs84_tracks_with_the_autopilot_origin() -> None:
    origin = GeodeticPosition(47.3977, 8.5456, 488.0)
    plane = LocalTangentPlane(origin)
    tracker = TargetTracker(origin=origin)
    point = plane.to_geodetic([12.0, -7.0, 1.0])
    assert tracker.update(TargetTrack("man", 1.0, point), now_s=1.0).accepted
    p = tracker.predict("man", [1.0], now_s=1.0)
    np.testing.assert_allclose(p.positions_ned_m[0], [12.0, -7.0, 1.0], atol=1e-6)
    # The same origin again changes nothing; a new one drops the old frame's targets.
    assert tracker.set_origin(origin) is False
    assert tracker.set_origin(GeodeticPosition(47.3, 8.5, 400.0)) is True
    assert tracker.target_ids == ()


def test_track_covariance_is_used() -> None:
    # The same step seen by a confident and by an uncertain detector.
    def run(covariance: Any) -> float:
        tracker = TargetTracker()
        for k in range(20):
            tracker.update(TargetTrack("man", k / 10, PositionNed(0, 0, 0)), now_s=k / 10)
        tracker.update(
            TargetTrack("man", 2.0, PositionNed(0.2, 0, 0), position_covariance_m2=covariance), 2.0
        )
        return float(tracker.predict("man", [2.0], now_s=2.0).positions_ned_m[0, 0])

    confident = run(((1e-4, 0, 0), (0, 1e-4, 0), (0, 0, 1e-4)))
    uncertain = run(((0.09, 0, 0), (0, 0.09, 0), (0, 0, 0.09)))
    default = run(None)
    assert 0.0 < uncertain < default < confident <= 0.2


def test_velocity_in_the_track_is_fused() -> None:
    tracker = TargetTracker()
    tracker.update(
        TargetTrack("man", 0.0, PositionNed(0, 0, 0), velocity_ned_m_s=(1.0, 0.5, 0.0)), 0.0
    )
    p = tracker.predict("man", [0.0, 1.0], now_s=0.0)
    np.testing.assert_allclose(p.velocities_ned_m_s[0], [1.0, 0.5, 0.0], atol=1e-9)
    np.testing.assert_allclose(p.positions_ned_m[1], [1.0, 0.5, 0.0], atol=1e-9)


def test_prediction_at_arbitrary_times() -> None:
    tracker = TargetTracker()
    for t, _, track in detections(straight_walk, 3.0, seed=2):
        tracker.update(track, now_s=t)
    times = [2.9 + 0.3 * k for k in range(1, 6)]
    p = tracker.predict("man", times, now_s=2.9)
    assert p.positions_ned_m.shape == (5, 3) and p.position_std_m.shape == (5, 3)
    np.testing.assert_array_equal(p.times_s, times)
    assert np.all(np.diff(p.position_std_m[:, 0]) > 0.0)
    with pytest.raises(ValueError):
        tracker.predict("man", [math.nan], now_s=2.9)
    with pytest.raises(UnknownTargetError):
        tracker.predict("woman", times, now_s=2.9)


def test_the_filter_alone_refuses_disorder() -> None:
    s = TrackerSettings()
    f = TargetFilter("man", s)
    lt = localise_track(at(1.0), now_s=1.0, settings=s, plane=None)
    f.update(lt)
    with pytest.raises(MessageError) as info:
        f.update(replace(lt, stamp_s=0.9))
    assert info.value.reason is Reason.OUT_OF_ORDER


# ------------------------------------------------------------------------ math, config


def test_chi2_against_closed_forms_and_tables() -> None:
    for p in (0.9, 0.99, 0.999):
        assert chi2_quantile(p, 2) == pytest.approx(-2.0 * math.log(1.0 - p), rel=1e-9)
    assert chi2_quantile(0.95, 1) == pytest.approx(3.841459, abs=1e-5)
    assert chi2_quantile(0.999, 1) == pytest.approx(10.827566, abs=1e-5)
    assert chi2_quantile(0.999, 3) == pytest.approx(16.266236, abs=1e-5)
    assert chi2_quantile(0.999, 6) == pytest.approx(22.457744, abs=1e-5)
    for dof in range(1, 7):
        assert chi2_cdf(chi2_quantile(0.99, dof), dof) == pytest.approx(0.99, abs=1e-9)


def test_settings_are_validated_with_the_field_name() -> None:
    with pytest.raises(TrackerSettingsError, match="position_std_m"):
        TrackerSettings(position_std_m=-0.04)
    with pytest.raises(TrackerSettingsError, match="gate_probability"):
        TrackerSettings(gate_probability=1.0)
    with pytest.raises(TrackerSettingsError, match="reacquire_detections"):
        TrackerSettings(reacquire_detections=2)
    with pytest.raises(TrackerSettingsError, match="stale_after_s"):
        TrackerSettings(stale_after_s=math.nan)
    with pytest.raises(TrackerSettingsError, match=r"body_points_frd_m\.nose"):
        TrackerSettings(body_points_frd_m={"nose": (0.1, 0.0)})  # type: ignore[dict-item]
    with pytest.raises(TrackerSettingsError, match="stale_aftr_s"):
        TrackerSettings.from_mapping({"stale_aftr_s": 2.0})
    s = TrackerSettings.from_mapping(
        {"stale_after_s": 3, "body_points_frd_m": {"nose": [0, 0, -1.7]}}
    )
    assert s.stale_after_s == 3.0 and s.body_points_frd_m["nose"] == (0.0, 0.0, -1.7)


def test_paper_defaults() -> None:
    s = TrackerSettings()
    assert s.position_std_m == 0.04 and s.heading_std_rad == 0.01 and s.tilt_std_rad == 0.01
    assert s.body_points_frd_m["nose"] == (0.1, 0.0, -1.65)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(
        st.fixed_dictionaries(
            {
                "dt": st.floats(-0.6, 0.5),
                "jump": st.floats(-50.0, 50.0),
                "heading": st.none() | st.floats(-6.28, 6.28),
            }
        ),
        min_size=1,
        max_size=25,
    )
)
def test_any_sequence_keeps_the_tracker_finite(steps: list[dict[str, Any]]) -> None:
    tracker = TargetTracker()
    now = 10.0
    for step in steps:
        now += max(step["dt"], 0.0)
        stamp = max(now + step["dt"] * 0.3, 0.0)
        result = tracker.update(
            TargetTrack(
                "x", stamp, PositionNed(step["jump"], 0.0, 0.0), heading_rad=step["heading"]
            ),
            now_s=now,
        )
        assert result.outcome is not Outcome.REJECTED or result.reason is not None
    if tracker.has_target("x"):
        p = tracker.predict("x", [now, now + 1.5], now_s=now)
        for array in (p.positions_ned_m, p.velocities_ned_m_s, p.heading_rad, p.position_std_m):
            assert np.all(np.isfinite(array))
