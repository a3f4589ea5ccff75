"""The lens messages (strict parsing) and the lens simulator (ranges, rates, lag)."""

from __future__ import annotations

import contextlib
import itertools
import json
import math
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cinepilot.control.settings import Bounds, LensLimits
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.lens import (
    LENS_COMMAND_SCHEMA,
    LENS_STATE_SCHEMA,
    LensCommand,
    LensState,
    encode,
    parse_lens_command,
    parse_lens_state,
    to_dict,
)
from sitl.lens import LensSim, LensSimError

# ------------------------------------------------------------------------------ messages

positive = st.floats(min_value=1e-3, max_value=1e6, allow_nan=False, allow_infinity=False)
signed = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
stamp = st.floats(min_value=0.0, max_value=1e9, allow_nan=False, allow_infinity=False)


@given(stamp, positive, positive, positive)
def test_state_round_trip(t: float, f: float, focus: float, a: float) -> None:
    state = LensState(t, f, focus, a)
    assert parse_lens_state(encode(state)) == state
    assert parse_lens_state(encode(state).decode()) == state
    assert parse_lens_state(to_dict(state)) == state


@given(stamp, positive, positive, positive, signed, signed, signed)
def test_command_round_trip(
    t: float, f: float, focus: float, a: float, vf: float, vF: float, vA: float
) -> None:
    command = LensCommand(t, f, focus, a, vf, vF, vA)
    assert parse_lens_command(encode(command)) == command


def state_message(**overrides: Any) -> dict[str, Any]:
    msg: dict[str, Any] = {
        "schema": LENS_STATE_SCHEMA,
        "stamp_s": 1.5,
        "focal_length_mm": 35.0,
        "focus_distance_m": 5,
        "f_number": 4.0,
    }
    msg.update(overrides)
    return msg


def command_message(**overrides: Any) -> dict[str, Any]:
    msg = state_message(schema=LENS_COMMAND_SCHEMA)
    msg.update({"focal_rate_mm_s": 1.0, "focus_rate_m_s": -0.5, "f_number_rate_1_s": 0.0})
    msg.update(overrides)
    return msg


def test_integers_are_numbers() -> None:
    assert parse_lens_state(state_message()).focus_distance_m == 5.0


STATE_FIELDS = ("stamp_s", "focal_length_mm", "focus_distance_m", "f_number")
COMMAND_FIELDS = (*STATE_FIELDS, "focal_rate_mm_s", "focus_rate_m_s", "f_number_rate_1_s")
bad_numbers = st.one_of(
    st.booleans().map(lambda b: (b, Reason.TYPE)),
    st.text(max_size=5).map(lambda s: (s, Reason.TYPE)),
    st.none().map(lambda n: (n, Reason.TYPE)),
    st.lists(st.floats(allow_nan=False), max_size=3).map(lambda v: (v, Reason.TYPE)),
    st.sampled_from([math.nan, math.inf, -math.inf]).map(lambda v: (v, Reason.NON_FINITE)),
    st.just((10**400, Reason.NON_FINITE)),
)


@pytest.mark.parametrize("kind", ["state", "command"])
@given(data=st.data(), bad=bad_numbers)
def test_rejects_bad_numbers(kind: str, data: st.DataObject, bad: tuple[Any, Reason]) -> None:
    names, message, parse = {
        "state": (STATE_FIELDS, state_message, parse_lens_state),
        "command": (COMMAND_FIELDS, command_message, parse_lens_command),
    }[kind]
    name = data.draw(st.sampled_from(names))
    value, reason = bad
    with pytest.raises(MessageError) as info:
        parse(message(**{name: value}))
    assert info.value.reason is reason


@given(
    st.sampled_from(STATE_FIELDS[1:]),
    st.floats(max_value=0.0, allow_nan=False, allow_infinity=False),
)
def test_non_positive_lens_values_rejected(name: str, value: float) -> None:
    for parse, msg in ((parse_lens_state, state_message), (parse_lens_command, command_message)):
        with pytest.raises(MessageError) as info:
            parse(msg(**{name: value}))
        assert info.value.reason is Reason.OUT_OF_RANGE


def test_negative_stamp_rejected_zero_allowed() -> None:
    assert parse_lens_state(state_message(stamp_s=0)).stamp_s == 0.0
    with pytest.raises(MessageError, match="negative"):
        parse_lens_state(state_message(stamp_s=-0.1))


@given(st.text(min_size=1, max_size=20).filter(lambda k: k not in (*COMMAND_FIELDS, "schema")))
def test_unknown_fields_rejected(key: str) -> None:
    with pytest.raises(MessageError) as info:
        parse_lens_command(command_message(**{key: 1.0}))
    assert info.value.reason is Reason.UNKNOWN_FIELD


def test_nan_literal_and_schema_mix_ups_rejected() -> None:
    text = json.dumps(state_message(f_number=math.nan))
    assert "NaN" in text
    with pytest.raises(MessageError) as info:
        parse_lens_state(text)
    assert info.value.reason is Reason.NON_FINITE
    with pytest.raises(MessageError) as info:
        parse_lens_state(command_message())  # a command is not a state
    assert info.value.reason in (Reason.UNKNOWN_FIELD, Reason.SCHEMA)
    with pytest.raises(MessageError) as info:
        parse_lens_command(state_message(schema=LENS_COMMAND_SCHEMA))
    assert info.value.reason is Reason.MISSING_FIELD
    with pytest.raises(MessageError) as info:
        parse_lens_state(state_message(schema="cinepilot/lens_state/2"))
    assert info.value.reason is Reason.SCHEMA


@settings(max_examples=200)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_raise_only_message_error(payload: bytes) -> None:
    with contextlib.suppress(MessageError):
        parse_lens_command(payload)


def test_message_constructors_check_too() -> None:
    with pytest.raises(MessageError):
        LensState(0.0, 35.0, 5.0, 0.0)
    with pytest.raises(MessageError):
        LensCommand(0.0, 35.0, 5.0, 4.0, focal_rate_mm_s=math.nan)
    with pytest.raises(MessageError):
        LensState(0.0, True, 5.0, 4.0)


# ---------------------------------------------------------------------------- simulator

LIMITS = LensLimits()


def run(sim: LensSim, seconds: float, dt_s: float = 0.01) -> list[LensState]:
    return [sim.step(dt_s) for _ in range(round(seconds / dt_s))]


def test_lag_converges_to_the_setpoint() -> None:
    sim = LensSim(time_constant_s=0.15)
    sim.command(LensCommand(0.0, 36.0, 5.2, 4.1))  # small steps: inside the rate limits
    states = run(sim, 1.5)
    final = states[-1]
    assert final.focal_length_mm == pytest.approx(36.0, abs=1e-3)
    assert final.focus_distance_m == pytest.approx(5.2, abs=1e-3)
    assert final.f_number == pytest.approx(4.1, abs=1e-3)
    # First order: after one time constant ~63 % of the step, monotonic, no overshoot.
    at_tau = states[14].focal_length_mm
    assert 35.0 + 0.55 < at_tau < 35.0 + 0.70
    focal = [s.focal_length_mm for s in states]
    assert all(b >= a for a, b in itertools.pairwise(focal))
    assert max(focal) <= 36.0 + 1e-12


def test_rate_limits_honoured() -> None:
    sim = LensSim()
    sim.command(LensCommand(0.0, 300.0, 100.0, 22.0))
    previous = sim.state()
    for state in run(sim, 3.0):
        dt = state.stamp_s - previous.stamp_s
        assert (
            abs(state.focal_length_mm - previous.focal_length_mm)
            <= LIMITS.focal_rate_mm_s * dt + 1e-9
        )
        assert (
            abs(state.focus_distance_m - previous.focus_distance_m)
            <= LIMITS.focus_rate_m_s * dt + 1e-9
        )
        assert abs(state.f_number - previous.f_number) <= LIMITS.f_number_rate_1_s * dt + 1e-9
        previous = state
    # Slewing at the limit most of the way: 3 s at 20 mm/s from 35 mm.
    assert previous.focal_length_mm == pytest.approx(35.0 + 3.0 * LIMITS.focal_rate_mm_s, abs=1.0)


def test_setpoints_clamped_to_range() -> None:
    sim = LensSim()
    sim.command(LensCommand(0.0, 1e4, 1e4, 1e4))
    final = run(sim, 30.0, 0.05)[-1]
    assert final.focal_length_mm == pytest.approx(LIMITS.focal_length_mm.high)
    assert final.focus_distance_m == pytest.approx(LIMITS.focus_distance_m.high)
    assert final.f_number == pytest.approx(LIMITS.f_number.high)
    sim.command(LensCommand(0.0, 1e-3, 1e-3, 1e-3))
    final = run(sim, 30.0, 0.05)[-1]
    assert final.focal_length_mm == pytest.approx(LIMITS.focal_length_mm.low)
    assert final.focus_distance_m == pytest.approx(LIMITS.focus_distance_m.low)
    assert final.f_number == pytest.approx(LIMITS.f_number.low)


def test_feed_forward_rate_tracks_a_ramp_then_holds() -> None:
    sim = LensSim(time_constant_s=0.15, feedforward_horizon_s=0.5)
    sim.command(LensCommand(0.0, 35.0, 5.0, 4.0, focal_rate_mm_s=10.0))
    states = run(sim, 2.0)
    # The reference ramps 10 mm/s for 0.5 s (to 40 mm) and then holds.
    assert states[-1].focal_length_mm == pytest.approx(40.0, abs=1e-2)
    # While the ramp runs the motor moves at the planned rate, not behind a pure lag.
    assert (states[40].focal_length_mm - states[20].focal_length_mm) / 0.2 == pytest.approx(
        10.0, rel=0.05
    )
    # A planned rate beyond the limit is clamped to it.
    sim.command(LensCommand(sim.time_s, 40.0, 5.0, 4.0, focal_rate_mm_s=1e3))
    previous = sim.state()
    for state in run(sim, 0.5):
        assert (
            state.focal_length_mm - previous.focal_length_mm <= LIMITS.focal_rate_mm_s * 0.01 + 1e-9
        )
        previous = state


def test_large_steps_are_stable_and_custom_limits_used() -> None:
    limits = LensLimits(
        focal_length_mm=Bounds(24.0, 70.0),
        focus_distance_m=Bounds(0.5, 50.0),
        f_number=Bounds(2.0, 16.0),
        focal_rate_mm_s=5.0,
        focus_rate_m_s=2.0,
        f_number_rate_1_s=1.0,
    )
    sim = LensSim(limits, initial=LensState(10.0, 100.0, 100.0, 1.0))
    start = sim.state()
    assert (start.focal_length_mm, start.focus_distance_m, start.f_number) == (70.0, 50.0, 2.0)
    sim.command(LensCommand(0.0, 24.0, 0.5, 16.0))
    state = sim.step(100.0)  # one huge step: sub-stepped, no overshoot, at the goal
    assert (state.focal_length_mm, state.focus_distance_m, state.f_number) == pytest.approx(
        (24.0, 0.5, 16.0)
    )
    assert state.stamp_s == pytest.approx(110.0)


def test_silent_fault_and_bad_settings() -> None:
    sim = LensSim()
    assert not sim.silent
    sim.set_silent()
    assert sim.silent
    sim.step(0.1)  # still moves while silent
    sim.set_silent(False)
    assert not sim.silent
    with pytest.raises(LensSimError):
        LensSim(time_constant_s=0.0)
    with pytest.raises(LensSimError):
        sim.step(-1.0)
    with pytest.raises(LensSimError):
        sim.step(math.nan)
