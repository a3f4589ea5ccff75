"""Fuzzing of every Zenoh input (issue 7 item 2): SPEC section 3 says a malformed,
non-finite, out-of-range, stale or future-stamped message is dropped, counted, and never
reaches the controller.

Three schemas (``cinepilot/target/1``, ``cinepilot/lens_state/1``, ``cinepilot/shot/1``)
get arbitrary bytes, arbitrary JSON values and structure-aware mutations of valid
messages. A parser either returns a typed object whose every number is finite and in
range, or raises its own named exception. The tracker is driven by a state machine; the
daemon's input loop is driven end to end through a fake bus, without network.

Everything is derandomized: the same examples run every time.
"""

from __future__ import annotations

import asyncio
import contextlib
import copy
import json
import math
import re
import sys
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, rule

from cinepilot.adapters.zenoh_bus import ZenohBus
from cinepilot.adapters.zenoh_session import ReceivedSample
from cinepilot.config.errors import ConfigError
from cinepilot.config.loader import load_config
from cinepilot.config.model import CinepilotConfig
from cinepilot.config.shipped import shipped_config_path
from cinepilot.core.geodesy import GeodeticPosition
from cinepilot.daemon.service import Daemon, DaemonOptions
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.estimation.tracker import Outcome, TargetTracker
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.lens import (
    LENS_COMMAND_SCHEMA,
    LENS_STATE_SCHEMA,
    LensCommand,
    LensState,
    parse_lens_command,
    parse_lens_state,
)
from cinepilot.messages.shots import SHOT_SCHEMA, parse_shot_message
from cinepilot.messages.targets import (
    MAX_TRACK_BODY_POINTS,
    MIN_QUATERNION_NORM,
    PositionNed,
    TargetTrack,
    parse_track,
)
from cinepilot.shots.script import MAX_WEIGHT
from tests.json_tree import get_at, json_paths
from tests.track_messages import track_object

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

_Parsed = TypeVar("_Parsed")

#: The daemon's (and tracker's) present in these tests, seconds.
NOW_S = 1000.0
SIM_PATH = shipped_config_path("sim")
SIM_CONFIG = load_config(SIM_PATH)
PREFIX = SIM_CONFIG.key_prefix()
SIM_SHOTS: dict[str, Any] = tomllib.loads(SIM_PATH.read_text(encoding="utf-8"))["shots"]

FUZZ = settings(derandomize=True, deadline=None, max_examples=150)
FUZZ_FEW = settings(
    derandomize=True,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# ----------------------------------------------------------------------- valid messages


def track_message(
    stamp_s: float = NOW_S, target_id: str = "man", north_m: float = 10.0
) -> dict[str, Any]:
    """A full, valid ``cinepilot/target/1`` message in the ned frame."""
    return track_object(
        target_id,
        stamp_s,
        "ned",
        [north_m, 5.0, 0.0],
        velocity_ned_m_s=[0.5, 0.0, 0.0],
        orientation_wxyz=[1.0, 0.0, 0.0, 0.0],
        position_covariance_m2=[[0.0016, 0.0, 0.0], [0.0, 0.0016, 0.0], [0.0, 0.0, 0.0025]],
        body_points={"nose": [north_m + 0.1, 5.0, -1.65], "knees": [north_m, 5.0, -0.5]},
    )


def wgs84_track_message(stamp_s: float = NOW_S) -> dict[str, Any]:
    return track_object(
        "woman",
        stamp_s,
        "wgs84",
        {"lat_deg": 47.3978, "lon_deg": 8.5457, "alt_m": 488.0},
        heading_rad=0.5,
        body_points={"nose": {"lat_deg": 47.3978, "lon_deg": 8.5457, "alt_m": 489.6}},
    )


def minimal_track_message(stamp_s: float = NOW_S) -> dict[str, Any]:
    return track_object("man", stamp_s, "ned", [1, 2, 0])


def lens_state_message(stamp_s: float = NOW_S) -> dict[str, Any]:
    return {
        "schema": LENS_STATE_SCHEMA,
        "stamp_s": stamp_s,
        "focal_length_mm": 35.0,
        "focus_distance_m": 5.0,
        "f_number": 4.0,
    }


def lens_command_message(stamp_s: float = NOW_S) -> dict[str, Any]:
    """The state's values as the targets (in the same key order), plus feed-forward rates."""
    return {
        **lens_state_message(stamp_s),
        "schema": LENS_COMMAND_SCHEMA,
        "focal_rate_mm_s": 2.0,
        "focus_rate_m_s": -0.5,
        "f_number_rate_1_s": 0.0,
    }


def shot_message() -> dict[str, Any]:
    """The sim config's own ``[shots]`` table as a ``cinepilot/shot/1`` message."""
    return {"schema": SHOT_SCHEMA, "shots": copy.deepcopy(SIM_SHOTS)}


TRACK_BASES = (track_message(), wgs84_track_message(), minimal_track_message())


# -------------------------------------------------------------------------- encoding
# json.dumps cannot write every hostile literal, so mutations put markers in strings and
# ``encode`` splices the literal text in.

_MARKER = re.compile(r'"@@(NAN|INF|NINF|HUGE|NHUGE|DEEP(\d+))@@"')
_LITERALS = {"NAN": "NaN", "INF": "Infinity", "NINF": "-Infinity", "HUGE": "1e999"}
_LITERALS["NHUGE"] = "-1e999"


def _splice(match: re.Match[str]) -> str:
    if match.group(2) is not None:
        depth = int(match.group(2))
        return "[" * depth + "]" * depth
    return _LITERALS[match.group(1)]


def encode(obj: Any) -> bytes:
    text = json.dumps(obj, allow_nan=True, ensure_ascii=False)
    return _MARKER.sub(_splice, text).encode("utf-8", errors="surrogatepass")


# ------------------------------------------------------------------------ strategies

json_scalars = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(min_value=-(10**400), max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
)
json_values = st.recursive(
    json_scalars,
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5)
    ),
    max_leaves=20,
)
odd_keys = st.text(min_size=0, max_size=12) | st.sampled_from(
    ["", " ", "schema ", "Schema", "stamp_s\u0000", "\u00e9t\u00e9", "\U0001f3a5", "__proto__"]
)


def replacements(max_depth: int) -> st.SearchStrategy[Any]:
    """Values that replace one node of a valid message: each a way messages go wrong."""
    return st.one_of(
        st.sampled_from([None, "", "1.0", "NaN", [], {}, [1, 2, 3], {"a": 1}, [[0.0] * 3] * 3]),
        st.sampled_from(["@@NAN@@", "@@INF@@", "@@NINF@@", "@@HUGE@@", "@@NHUGE@@"]),
        st.sampled_from([1e300, -1e300, 1.7e308, 10**400, -(10**30), 2**64, 5e-324]),
        st.sampled_from([-1, -1.0, 0, 0.0, -0.0, -1e-9, 1e-12]),
        st.booleans(),
        st.integers(min_value=2, max_value=max_depth).map(lambda n: f"@@DEEP{n}@@"),
        st.integers(min_value=1000, max_value=70_000).map(lambda n: "\u00e9" * n),
        st.text(max_size=20),
        json_values,
    )


#: Stamps relative to the present: fresh, a little/very future, a little/very stale, absurd.
stamp_offsets_s = st.sampled_from(
    [0.0, -0.05, 0.1, 0.19, 0.21, 0.5, 3600.0, 1e12, -0.9, -1.1, -5.0, -1e6, -NOW_S, -2 * NOW_S]
)


#: Numbers a correct sender could send, or nearly: moderate, small, negative, integer.
plausible_numbers = st.one_of(
    st.floats(min_value=-100.0, max_value=100.0),
    st.floats(min_value=-2.0, max_value=2.0),
    st.integers(min_value=-50, max_value=50),
    st.sampled_from([0.0, 1.0, -1.0, 1e-3, 50.0, 1e4, 2e4]),
)


#: What a broken sender puts where a number belongs: non-finite (as literals and as the
#: floats a decoded mapping may hold), huge, negative or zero, a boolean, a numeric string.
hostile_numbers = st.sampled_from(
    [
        *("@@NAN@@", "@@INF@@", "@@NINF@@", "@@HUGE@@", "@@NHUGE@@", math.nan, math.inf, -math.inf),
        *(1e300, -1e300, 1.7e308, 10**400, -(10**400), 2**64, 5e-324, -5e-324),
        *(-1, -1.0, 0, 0.0, -0.0, -1e-9, True, False, "1.0", None),
        *(True, False, None, math.nan, math.inf, "@@NAN@@", "@@HUGE@@"),  # the usual ones
    ]
)


@st.composite
def mutated(
    draw: st.DrawFn, bases: Sequence[dict[str, Any]], max_depth: int = 20_000
) -> dict[str, Any] | Any:
    """A valid message with 1-4 structure-aware mutations applied.

    About half of the operations keep the message well-formed (other in-range numbers,
    other stamps), so that the checks behind the decoder are reached too."""
    obj: Any = copy.deepcopy(draw(st.sampled_from(list(bases))))
    ops = ["number", "number", "number", "hostile", "hostile", "stamp", "stamp"]
    ops += ["drop", "add", "replace", "wrap"]
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 3, 4]))):
        op = draw(st.sampled_from(ops))
        if op == "stamp" and isinstance(obj, dict):
            obj["stamp_s"] = NOW_S + draw(stamp_offsets_s)
            continue
        # The root is one node among many here; "root" replaces it on purpose, rarely.
        paths = list(json_paths(obj)) or [()]
        path = draw(st.sampled_from(paths))
        if op in ("number", "hostile"):
            numeric = [p for p in paths if type(get_at(obj, p)) in (int, float)]
            values = plausible_numbers if op == "number" else hostile_numbers
            if numeric:
                obj = _set(obj, draw(st.sampled_from(numeric)), draw(values))
            continue
        node = get_at(obj, path)
        if op == "drop" and path:
            parent = get_at(obj, path[:-1])
            del parent[path[-1]]
        elif op == "add" and isinstance(node, dict):
            node[draw(odd_keys)] = draw(replacements(max_depth))
        elif op == "add" and isinstance(node, list):
            node.append(draw(replacements(max_depth)))
        elif op == "wrap":
            wrapped = draw(st.sampled_from(["list", "dict", "string"]))
            new: Any = [node] if wrapped == "list" else {"value": node}
            new = json.dumps(node) if wrapped == "string" else new
            obj = _set(obj, path, new)
        else:
            obj = _set(obj, path, draw(replacements(max_depth)))
    if draw(st.integers(min_value=0, max_value=19)) == 0:
        obj = draw(replacements(max_depth))  # the whole message replaced
    return obj


def _set(obj: Any, path: Sequence[Any], value: Any) -> Any:
    if not path:
        return value
    get_at(obj, path[:-1])[path[-1]] = value
    return obj


@st.composite
def raw_mutated(draw: st.DrawFn, messages: st.SearchStrategy[Any]) -> bytes:
    """Encoded messages, sometimes damaged as text: truncated, duplicate keys, junk bytes."""
    raw = encode(draw(messages))
    damage = draw(st.sampled_from(["none"] * 5 + ["truncate", "duplicate", "junk", "bom"]))
    if damage == "truncate" and raw:
        raw = raw[: draw(st.integers(min_value=0, max_value=len(raw) - 1))]
    elif damage == "duplicate" and raw.startswith(b"{"):
        raw = b'{"schema": "x", ' + raw[1:]
    elif damage == "junk":
        at = draw(st.integers(min_value=0, max_value=len(raw)))
        raw = raw[:at] + draw(st.binary(min_size=1, max_size=4)) + raw[at:]
    elif damage == "bom":
        raw = b"\xef\xbb\xbf" + raw
    return raw


def payloads(bases: Sequence[dict[str, Any]], max_depth: int = 20_000) -> st.SearchStrategy[Any]:
    """Every kind of hostile payload for one schema."""
    return st.one_of(
        st.binary(max_size=256),
        json_values.map(encode),
        raw_mutated(mutated(bases, max_depth)),
    )


# ----------------------------------------------------------------- result invariants


def _finite(value: Any) -> None:
    assert type(value) is float, f"{value!r} is not a float"
    assert math.isfinite(value), value


def check_lens(message: LensState | LensCommand) -> None:
    for name in ("stamp_s", "focal_length_mm", "focus_distance_m", "f_number"):
        _finite(getattr(message, name))
    assert message.stamp_s >= 0.0
    assert message.focal_length_mm > 0.0
    assert message.focus_distance_m > 0.0
    assert message.f_number > 0.0
    if isinstance(message, LensCommand):
        for name in ("focal_rate_mm_s", "focus_rate_m_s", "f_number_rate_1_s"):
            _finite(getattr(message, name))


def _check_position(position: Any) -> None:
    if isinstance(position, PositionNed):
        for v in (position.north_m, position.east_m, position.down_m):
            _finite(v)
    else:
        assert isinstance(position, GeodeticPosition)
        assert -90.0 <= position.lat_deg <= 90.0
        assert -180.0 <= position.lon_deg <= 180.0
        for v in (position.lat_deg, position.lon_deg, position.alt_m):
            assert math.isfinite(v)


def check_track(track: TargetTrack) -> None:
    assert re.fullmatch(r"[A-Za-z0-9_.\-]{1,64}", track.target_id)
    _finite(track.stamp_s)
    assert track.stamp_s >= 0.0
    _check_position(track.position)
    if track.velocity_ned_m_s is not None:
        assert len(track.velocity_ned_m_s) == 3
        for v in track.velocity_ned_m_s:
            _finite(v)
    if track.orientation_wxyz is not None:
        assert len(track.orientation_wxyz) == 4
        for v in track.orientation_wxyz:
            _finite(v)
        assert math.hypot(*track.orientation_wxyz) >= MIN_QUATERNION_NORM
    if track.heading_rad is not None:
        _finite(track.heading_rad)
        assert abs(track.heading_rad) <= 2 * math.pi
        assert track.orientation_wxyz is None
    if track.position_covariance_m2 is not None:
        c = np.array(track.position_covariance_m2, dtype=float)
        assert c.shape == (3, 3)
        assert np.all(np.isfinite(c))
        scale = max(1.0, float(np.max(np.abs(c))))
        assert float(np.linalg.eigvalsh(0.5 * (c + c.T))[0]) >= -1e-6 * scale
    assert len(track.body_points) <= MAX_TRACK_BODY_POINTS
    for name, point in track.body_points.items():
        assert re.fullmatch(r"[A-Za-z0-9_.\-]{1,64}", name)
        assert type(point) is type(track.position)
        _check_position(point)


def check_shots_config(config: CinepilotConfig) -> None:
    """What a shot replacement that was accepted must give the controller."""
    script = config.shot_script()
    assert script.sequences
    for seq in script.sequences:
        assert math.isfinite(seq.start_s)
        assert seq.end_s > seq.start_s
        assert math.isfinite(seq.blend_in_s) and seq.blend_in_s >= 0.0
        for target in seq.targets:
            for w in (target.image_weight, target.distance_weight, target.rotation_weight):
                assert math.isfinite(w) and 0.0 <= w <= MAX_WEIGHT
            for p in target.points:
                assert 0.0 <= p.x <= 1.0 and 0.0 <= p.y <= 1.0
            if target.distance_m is not None:
                assert math.isfinite(target.distance_m) and target.distance_m > 0.0
    config.mpc_settings()  # builds, with the running MPC's slots


def must_reject(obj: Any, null_ok: bool = False) -> bool:
    """Whether a message holds a value no field of these schemas accepts: a boolean (none
    has boolean fields), a non-finite number, a number beyond float range, or a null."""
    if isinstance(obj, bool) or (obj is None and not null_ok):
        return True
    if isinstance(obj, float):
        return not math.isfinite(obj)
    if isinstance(obj, int):
        return abs(obj) > 1.7976931348623157e308
    if isinstance(obj, str):
        return _MARKER.fullmatch(json.dumps(obj)) is not None and "DEEP" not in obj
    if isinstance(obj, dict):
        return any(must_reject(v, null_ok) for v in obj.values())
    if isinstance(obj, list):
        return any(must_reject(v, null_ok) for v in obj)
    return False


def parse_or_none(kind: str, parse: Callable[[], _Parsed]) -> _Parsed | None:
    """``parse()``'s message, or None where it refused with a :class:`MessageError` (which
    must carry a :class:`Reason`); the outcome goes to hypothesis' statistics by ``kind``."""
    try:
        message = parse()
    except MessageError as exc:
        assert isinstance(exc.reason, Reason)
        event(f"{kind} rejected: {exc.reason.value}")
        return None
    event(f"{kind} accepted")
    return message


def parse_track_checked(payload: Any, expected_id: str | None = None) -> bool:
    track = parse_or_none("track", lambda: parse_track(payload, expected_id=expected_id))
    if track is None:
        return False
    check_track(track)
    if expected_id is not None:
        assert track.target_id == expected_id
    return True


def parse_lens_checked(payload: Any, command: bool = False) -> bool:
    parse = parse_lens_command if command else parse_lens_state
    message = parse_or_none("lens", lambda: parse(payload))
    if message is None:
        return False
    check_lens(message)
    return True


def parse_shot_checked(payload: bytes) -> bool:
    try:
        shots = parse_shot_message(payload)
    except MessageError:
        event("shot rejected: bus")
        return False
    assert isinstance(shots, Mapping)
    try:
        config = SIM_CONFIG.replace_shots(dict(shots))
    except ConfigError as exc:
        assert exc.issues
        for issue in exc.issues:
            assert issue.path.startswith("shots") and issue.message
        event("shot rejected: config")
        return False
    event("shot accepted")
    check_shots_config(config)
    return True


# -------------------------------------------------------------- target track parser


@FUZZ
@given(st.binary(max_size=512))
def test_track_arbitrary_bytes(raw: bytes) -> None:
    parse_track_checked(raw)
    parse_track_checked(raw, expected_id="man")


@FUZZ
@given(json_values)
def test_track_arbitrary_json(value: Any) -> None:
    parse_track_checked(encode(value))
    if isinstance(value, dict):
        parse_track_checked(value)  # the already-decoded form


@FUZZ
@given(payloads(TRACK_BASES), st.sampled_from([None, "man", "woman", ""]))
def test_track_hostile_payloads(payload: bytes, expected_id: str | None) -> None:
    parse_track_checked(payload, expected_id)


@settings(FUZZ, max_examples=400)
@given(mutated(TRACK_BASES), st.sampled_from([None, "man"]))
def test_track_mutations(obj: Any, expected_id: str | None) -> None:
    accepted = parse_track_checked(encode(obj), expected_id)
    assert not (accepted and must_reject(obj)), obj


@settings(FUZZ, max_examples=300)
@given(mutated(TRACK_BASES, max_depth=50))
def test_track_mutations_as_mapping(obj: Any) -> None:
    # The decoded-dict entry point skips the JSON decoder's own checks.
    if isinstance(obj, dict):
        accepted = parse_track_checked(obj)
        assert not (accepted and must_reject(obj)), obj


def test_track_deep_nesting_and_literals_are_track_errors() -> None:
    # The fuzzers above draw these; pinned here so a regression names itself.
    for raw, reason in (
        (b"[" * 30_000 + b"]" * 30_000, Reason.MALFORMED),
        (encode({**track_message(), "stamp_s": "@@NAN@@"}), Reason.NON_FINITE),
        (encode({**track_message(), "stamp_s": "@@HUGE@@"}), Reason.NON_FINITE),
        (encode({**track_message(), "stamp_s": 10**400}), Reason.NON_FINITE),
        (encode({**track_message(), "stamp_s": True}), Reason.TYPE),
    ):
        with pytest.raises(MessageError) as info:
            parse_track(raw)
        assert info.value.reason is reason, raw[:80]


# ---------------------------------------------------------------------- lens parsers


@FUZZ
@given(st.binary(max_size=512))
def test_lens_arbitrary_bytes(raw: bytes) -> None:
    parse_lens_checked(raw)
    parse_lens_checked(raw, command=True)


@FUZZ
@given(json_values)
def test_lens_arbitrary_json(value: Any) -> None:
    parse_lens_checked(encode(value))
    parse_lens_checked(encode(value), command=True)
    if isinstance(value, dict):
        parse_lens_checked(value)


@FUZZ
@given(payloads([lens_state_message(), lens_command_message()], max_depth=3000))
def test_lens_hostile_payloads(payload: bytes) -> None:
    parse_lens_checked(payload)
    parse_lens_checked(payload, command=True)


@settings(FUZZ, max_examples=600)
@given(mutated([lens_state_message()], max_depth=3000), st.booleans())
def test_lens_state_mutations(obj: Any, decoded: bool) -> None:
    accepted = parse_lens_checked(obj if decoded and isinstance(obj, dict) else encode(obj))
    assert not (accepted and must_reject(obj)), obj


@FUZZ
@given(mutated([lens_command_message()], max_depth=3000), st.booleans())
def test_lens_command_mutations(obj: Any, decoded: bool) -> None:
    payload = obj if decoded and isinstance(obj, dict) else encode(obj)
    accepted = parse_lens_checked(payload, command=True)
    assert not (accepted and must_reject(obj)), obj


# ------------------------------------------------------------------------ shot parser
# Nesting is kept moderate here to keep the fuzzer fast; deep nesting has its own test,
# test_shot_deep_nesting_is_a_bus_error.

SHOT_DEPTH = 300


@FUZZ
@given(st.binary(max_size=512))
def test_shot_arbitrary_bytes(raw: bytes) -> None:
    parse_shot_checked(raw)


@FUZZ
@given(json_values)
def test_shot_arbitrary_json(value: Any) -> None:
    parse_shot_checked(encode(value))
    parse_shot_checked(encode({"schema": SHOT_SCHEMA, "shots": value}))


@settings(FUZZ_FEW, max_examples=100)
@given(raw_mutated(mutated([shot_message()], max_depth=SHOT_DEPTH)))
def test_shot_hostile_payloads(payload: bytes) -> None:
    parse_shot_checked(payload)


@settings(FUZZ_FEW, max_examples=200)
@given(mutated([shot_message()], max_depth=SHOT_DEPTH))
def test_shot_mutations(obj: Any) -> None:
    accepted = parse_shot_checked(encode(obj))
    # Optional keys of the [shots] table may be null in JSON; nothing else may be.
    assert not (accepted and must_reject(obj, null_ok=True)), obj


def test_valid_shot_message_is_accepted() -> None:
    # The mutation fuzzer above must start from a message that passes.
    check_shots_config(SIM_CONFIG.replace_shots(dict(parse_shot_message(encode(shot_message())))))


def test_shot_deep_nesting_is_a_bus_error() -> None:
    with pytest.raises(MessageError):
        parse_shot_message(b"[" * 100_000 + b"]" * 100_000)


# --------------------------------------------------------------------------- classify


@FUZZ
@given(st.text(max_size=40) | st.builds(lambda s: f"{PREFIX}/{s}", st.text(max_size=20)))
def test_classify_never_raises_and_is_exact(key: str) -> None:
    bus = ZenohBus(cast(Any, None), PREFIX)
    kind, ident = bus.classify(key)
    assert kind in ("targets", "lens_state", "shot", "unknown")
    if kind == "targets":
        assert ident is not None and key == f"{PREFIX}/targets/{ident}" and "/" not in ident
    else:
        assert ident is None
    if kind == "lens_state":
        assert key == f"{PREFIX}/lens/state"
    if kind == "shot":
        assert key == f"{PREFIX}/shot"


# --------------------------------------------------------------------- tracker machine


class TrackerMachine(RuleBasedStateMachine):
    """Good tracks of "man" interleaved with any number of hostile payloads."""

    def __init__(self) -> None:
        super().__init__()
        self.tracker = TargetTracker(TrackerSettings())
        self.now_s = NOW_S
        self.rejected = 0
        self.by_reason: Counter[str] = Counter()

    @initialize()
    def first_good_track(self) -> None:
        result = self.tracker.update_payload(encode(track_message(self.now_s)), self.now_s)
        assert result.outcome is Outcome.INITIALISED

    @rule(payload=payloads(TRACK_BASES, max_depth=5000), key_id=st.sampled_from(["man", None]))
    def hostile_payload(self, payload: bytes, key_id: str | None) -> None:
        if isinstance(payload, bytes):
            # Stamps relative to the machine's present, not to NOW_S.
            payload = payload.replace(b"1000.0", repr(self.now_s).encode())
        result = self.tracker.update_payload(payload, self.now_s, expected_id=key_id)
        try:
            parse_track(payload, expected_id=key_id)
        except MessageError as exc:
            # What the parser refuses, the tracker refuses for the same reason.
            assert result.outcome is Outcome.REJECTED
            assert result.reason is exc.reason
        if result.outcome is Outcome.REJECTED:
            assert result.reason is not None
            self.rejected += 1
            self.by_reason[result.reason.value] += 1

    @rule(steps=st.integers(min_value=1, max_value=3))
    def good_track(self, steps: int) -> None:
        # Steps of 0.5 s: later than anything a hostile message could have made the newest
        # (the future tolerance is 0.2 s), so a good track is never a duplicate.
        outcomes = []
        for _ in range(steps + self.tracker.settings.reacquire_detections):
            self.now_s += 0.5
            result = self.tracker.update_payload(
                encode(track_message(self.now_s)), self.now_s, expected_id="man"
            )
            assert result.outcome is not Outcome.REJECTED, result
            outcomes.append(result.outcome)
            if result.accepted and len(outcomes) >= steps:
                break
        # An accepted hostile track elsewhere can gate a few out; re-acquisition ends that.
        assert outcomes[-1] in (Outcome.FUSED, Outcome.REACQUIRED, Outcome.INITIALISED)

    @invariant()
    def rejects_are_counted(self) -> None:
        assert self.tracker.rejects == self.by_reason
        assert sum(self.tracker.rejects.values()) == self.rejected

    @invariant()
    def predictions_stay_finite(self) -> None:
        times = self.now_s + np.array([0.0, 0.3, 1.5])
        for prediction in self.tracker.predict_all(times, self.now_s).values():
            for array in (
                prediction.positions_ned_m,
                prediction.velocities_ned_m_s,
                prediction.heading_rad,
                prediction.position_std_m,
                *prediction.body_points_ned_m.values(),
            ):
                assert np.all(np.isfinite(array))


TrackerMachine.TestCase.settings = settings(
    derandomize=True,
    deadline=None,
    max_examples=40,
    stateful_step_count=15,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
test_tracker_state_machine = TrackerMachine.TestCase


# ------------------------------------------------------------------ the daemon's loop


class ClockedDaemon(Daemon):
    """The daemon with a settable clock and its events recorded instead of printed."""

    clock_s = NOW_S

    def __init__(self, config: CinepilotConfig, options: DaemonOptions) -> None:
        super().__init__(config, options)
        self.events: list[tuple[str, str]] = []

    def now(self) -> float:
        return self.clock_s

    def event(self, kind: str, text: str) -> None:
        self.events.append((kind, text))


class FakeBus:
    """Yields the given samples to ``Daemon._input_loop``, then blocks until cancelled.

    ``classify`` is the real :class:`ZenohBus` one (it needs no session)."""

    def __init__(self, samples: Sequence[ReceivedSample]) -> None:
        self._real = ZenohBus(cast(Any, None), PREFIX)
        self._samples = deque(samples)
        self.drained = asyncio.Event()
        self.dropped = 0
        self.verdicts: list[Mapping[str, Any]] = []

    def classify(self, key: str) -> tuple[str, str | None]:
        return self._real.classify(key)

    def publish_shot_verdict(self, verdict: Mapping[str, Any]) -> None:
        self.verdicts.append(verdict)

    async def next_sample(self) -> ReceivedSample:
        if not self._samples:
            self.drained.set()
            await asyncio.Event().wait()
        return self._samples.popleft()


async def _feed(daemon: Daemon, samples: Sequence[ReceivedSample]) -> None:
    bus = FakeBus(samples)
    daemon.bus = cast(Any, bus)
    loop_task = asyncio.create_task(daemon._input_loop())
    drained = asyncio.create_task(bus.drained.wait())
    try:
        await asyncio.wait({loop_task, drained}, return_when=asyncio.FIRST_COMPLETED)
        if loop_task.done():
            loop_task.result()  # re-raises what ended the loop
            pytest.fail("the input loop returned")
    finally:
        for task in (loop_task, drained):
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task


def feed(daemon: Daemon, samples: Sequence[ReceivedSample]) -> None:
    """Run the daemon's own input loop over ``samples`` and stop it."""
    asyncio.run(_feed(daemon, samples))


def make_daemon(log_dir: Path) -> ClockedDaemon:
    return ClockedDaemon(SIM_CONFIG, DaemonOptions(log_dir=log_dir))


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz-daemon")


odd_target_ids = st.sampled_from(["man", "woman", "", "man/x", "m*n", "..", "\u00e9", "a" * 65])
unknown_keys = st.sampled_from(
    [
        "",
        PREFIX,
        f"{PREFIX}/",
        f"{PREFIX}/lens/command",
        f"{PREFIX}/status",
        f"{PREFIX}/plan",
        f"{PREFIX}/targets",
        f"{PREFIX}/targets/man/extra",
        f"{PREFIX}//shot",
        f"{PREFIX}/shot/",
        f"{PREFIX}/lens/state/",
        f"{PREFIX}/Shot",
        "cinepilot/other/targets/man",
        "cinepilot/sim2/shot",
        "/cinepilot/sim/shot",
        "\u00fc/\u00df/**",
    ]
) | st.text(max_size=30).filter(lambda k: not k.startswith(PREFIX + "/"))


def _hostile(kind_payloads: st.SearchStrategy[bytes]) -> st.SearchStrategy[bytes]:
    return st.one_of(st.binary(max_size=128), json_values.map(encode), kind_payloads)


samples = st.one_of(
    st.builds(
        ReceivedSample,
        odd_target_ids.map(lambda i: f"{PREFIX}/targets/{i}"),
        _hostile(raw_mutated(mutated(TRACK_BASES, max_depth=5000)))
        | st.just(encode(track_message())),
    ),
    st.builds(
        ReceivedSample,
        st.just(f"{PREFIX}/lens/state"),
        _hostile(raw_mutated(mutated([lens_state_message()], max_depth=3000))),
    ),
    st.builds(
        ReceivedSample,
        st.just(f"{PREFIX}/shot"),
        _hostile(raw_mutated(mutated([shot_message()], max_depth=SHOT_DEPTH)))
        | st.just(encode(shot_message())),
    ),
    st.builds(ReceivedSample, unknown_keys, _hostile(st.just(encode(lens_state_message())))),
)


def _check_daemon_state(daemon: ClockedDaemon) -> None:
    now = daemon.now()
    lens = daemon.state.lens_state
    if lens is not None:
        check_lens(lens)
        assert lens.stamp_s <= now + 0.2
    for prediction in daemon.tracker.predict_all([now, now + 1.5], now).values():
        assert np.all(np.isfinite(prediction.positions_ned_m))
        assert np.all(np.isfinite(prediction.velocities_ned_m_s))
        for points in prediction.body_points_ned_m.values():
            assert np.all(np.isfinite(points))
    check_shots_config(daemon.config)


@FUZZ_FEW
@given(st.lists(samples, min_size=1, max_size=12))
def test_daemon_input_loop_survives_and_counts(log_dir: Path, batch: list[ReceivedSample]) -> None:
    daemon = make_daemon(log_dir)
    try:
        feed(daemon, batch)
        classify = ZenohBus(cast(Any, None), PREFIX).classify
        kinds = Counter(classify(s.key)[0] for s in batch)
        c, r = daemon.counters, daemon.rejects
        shots_accepted = sum(1 for k, t in daemon.events if k == "shot" and "new" in t)

        def rejected(prefix: str) -> int:
            return sum(n for reason, n in r.items() if reason.startswith(prefix))

        # Every sample is either used or dropped and counted, under its own kind.
        assert c["tracks_accepted"] + c["tracks_rejected"] == kinds["targets"]
        assert rejected("target:") == c["tracks_rejected"]
        assert sum(daemon.tracker.rejects.values()) == c["tracks_rejected"]
        assert c["lens_states"] + rejected("lens:") == kinds["lens_state"]
        assert shots_accepted + r["shot:invalid"] == kinds["shot"]
        assert r["unknown_key"] == kinds["unknown"]
        assert sum(r.values()) == len(batch) - (
            c["tracks_accepted"] + c["lens_states"] + shots_accepted
        )
        _check_daemon_state(daemon)

        # Whatever came before, good inputs still get through.
        daemon.clock_s += 0.5
        good_lens = lens_state_message(daemon.clock_s)
        accepted_before = c["tracks_accepted"]
        feed(
            daemon,
            [
                ReceivedSample(f"{PREFIX}/targets/man", encode(track_message(daemon.clock_s))),
                ReceivedSample(f"{PREFIX}/lens/state", encode(good_lens)),
                ReceivedSample(f"{PREFIX}/shot", encode(shot_message())),
            ],
        )
        assert daemon.counters["tracks_accepted"] == accepted_before + 1
        assert daemon.state.lens_state == parse_lens_state(encode(good_lens))
        assert daemon.events[-1][0] == "shot" and "new" in daemon.events[-1][1]
        _check_daemon_state(daemon)
    finally:
        daemon._executor.shutdown(wait=False)


def test_daemon_input_loop_counts_each_kind(tmp_path: Path) -> None:
    """A hand-made batch: the counters above are not vacuously equal."""
    daemon = make_daemon(tmp_path)
    try:
        feed(
            daemon,
            [
                ReceivedSample(f"{PREFIX}/targets/man", encode(track_message())),
                ReceivedSample(f"{PREFIX}/targets/man", b"{"),
                ReceivedSample(f"{PREFIX}/targets/woman", encode(track_message())),  # id
                ReceivedSample(f"{PREFIX}/lens/state", encode(lens_state_message())),
                ReceivedSample(f"{PREFIX}/lens/state", encode(lens_state_message(NOW_S + 5))),
                ReceivedSample(f"{PREFIX}/lens/state", b'{"schema": NaN}'),
                ReceivedSample(f"{PREFIX}/shot", encode({"schema": SHOT_SCHEMA, "shots": {}})),
                ReceivedSample(f"{PREFIX}/shot", encode(shot_message())),
                ReceivedSample(f"{PREFIX}/targets/man/x", b"{}"),
                ReceivedSample("elsewhere", b"\xff"),
            ],
        )
        assert daemon.counters["tracks_accepted"] == 1
        assert daemon.counters["tracks_rejected"] == 2
        assert daemon.rejects["target:malformed"] == 1
        assert daemon.rejects["target:id"] == 1
        assert daemon.counters["lens_states"] == 1
        assert daemon.rejects["lens:future"] == 1
        assert daemon.rejects["lens:non_finite"] == 1
        assert daemon.rejects["shot:invalid"] == 1
        assert daemon.rejects["unknown_key"] == 2
        assert daemon.state.lens_state == parse_lens_state(encode(lens_state_message()))
        assert "man" in daemon.tracker.target_ids
    finally:
        daemon._executor.shutdown(wait=False)


# ---------------------------------------------------------------- found by fuzzing (fixed)


def test_daemon_survives_a_deeply_nested_shot(tmp_path: Path) -> None:
    daemon = make_daemon(tmp_path)
    try:
        feed(daemon, [ReceivedSample(f"{PREFIX}/shot", b"[" * 100_000 + b"]" * 100_000)])
        assert daemon.rejects["shot:invalid"] == 1
    finally:
        daemon._executor.shutdown(wait=False)


def test_daemon_drops_stale_lens_state(tmp_path: Path) -> None:
    daemon = make_daemon(tmp_path)
    try:
        fresh = lens_state_message(NOW_S)
        stale = {**lens_state_message(NOW_S - 100.0), "focal_length_mm": 50.0}
        feed(
            daemon,
            [
                ReceivedSample(f"{PREFIX}/lens/state", encode(fresh)),
                ReceivedSample(f"{PREFIX}/lens/state", encode(stale)),
            ],
        )
        assert daemon.state.lens_state == parse_lens_state(encode(fresh))
        assert sum(daemon.rejects.values()) == 1
    finally:
        daemon._executor.shutdown(wait=False)


@pytest.mark.parametrize(
    "field, v",
    [("focal_length_mm", 1e6), ("focus_distance_m", 1e9), ("f_number", 1e-6)],
)
def test_daemon_drops_out_of_range_lens_state(tmp_path: Path, field: str, v: float) -> None:
    daemon = make_daemon(tmp_path)
    try:
        feed(
            daemon,
            [ReceivedSample(f"{PREFIX}/lens/state", encode({**lens_state_message(), field: v}))],
        )
        assert daemon.state.lens_state is None
        assert sum(daemon.rejects.values()) == 1
    finally:
        daemon._executor.shutdown(wait=False)
