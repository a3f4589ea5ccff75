"""The target track schema: strict parsing, context validation, conversion to local NED."""

from __future__ import annotations

import contextlib
import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cinepilot.core.geodesy import GeodeticPosition, LocalTangentPlane
from cinepilot.core.geometry import rotation_to_quaternion, rpy_to_rotation
from cinepilot.estimation.localise import localise_track
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.targets import (
    PositionNed,
    TargetTrack,
    encode_track,
    parse_track,
    track_to_dict,
)
from tests.track_messages import track_object

SETTINGS = TrackerSettings()
ORIGIN = GeodeticPosition(47.3977, 8.5456, 488.0)


def ned_message(**overrides: Any) -> dict[str, Any]:
    msg = track_object(
        "man",
        12.5,
        "ned",
        [3.0, -4.0, 0.5],
        velocity_ned_m_s=[1.4, 0.0, 0.0],
        orientation_wxyz=[1.0, 0.0, 0.0, 0.0],
        position_covariance_m2=[[0.0016, 0, 0], [0, 0.0016, 0], [0, 0, 0.0025]],
        body_points={"nose": [3.1, -4.0, -1.15]},
    )
    msg.update(overrides)
    return msg


def wgs84_message(**overrides: Any) -> dict[str, Any]:
    msg = track_object(
        "woman",
        3,
        "wgs84",
        {"lat_deg": 47.3978, "lon_deg": 8.5457, "alt_m": 488.0},
        heading_rad=0.5,
    )
    msg.update(overrides)
    return msg


def reason_of(payload: Any, **kwargs: Any) -> Reason:
    with pytest.raises(MessageError) as info:
        parse_track(payload, **kwargs)
    return info.value.reason


# ------------------------------------------------------------------------------ parsing


def test_parse_full_ned_message() -> None:
    track = parse_track(ned_message(), expected_id="man")
    assert track.target_id == "man"
    assert track.stamp_s == 12.5
    assert track.frame == "ned"
    assert track.position == PositionNed(3.0, -4.0, 0.5)
    assert track.velocity_ned_m_s == (1.4, 0.0, 0.0)
    assert track.orientation_wxyz == (1.0, 0.0, 0.0, 0.0)
    assert track.position_covariance_m2 is not None
    assert track.position_covariance_m2[2][2] == 0.0025
    assert track.body_points["nose"] == PositionNed(3.1, -4.0, -1.15)


def test_parse_wgs84_message_from_bytes() -> None:
    track = parse_track(json.dumps(wgs84_message()).encode())
    assert track.frame == "wgs84"
    assert track.position == GeodeticPosition(47.3978, 8.5457, 488.0)
    assert track.stamp_s == 3.0 and isinstance(track.stamp_s, float)
    assert track.heading_rad == 0.5


def test_minimal_message() -> None:
    msg = {k: ned_message()[k] for k in ("schema", "id", "stamp_s", "frame", "position")}
    track = parse_track(msg)
    assert track.velocity_ned_m_s is None
    assert track.orientation_wxyz is None
    assert track.heading_rad is None
    assert track.position_covariance_m2 is None
    assert dict(track.body_points) == {}


def test_encode_parse_round_trip() -> None:
    for msg in (ned_message(), wgs84_message()):
        track = parse_track(msg)
        assert parse_track(encode_track(track)) == track
        assert parse_track(track_to_dict(track)) == track
        assert json.loads(encode_track(track)) == {
            **msg,
            "stamp_s": float(msg["stamp_s"]),
        }


BAD_MESSAGES: list[tuple[str, Any, Reason]] = [
    ("unknown field", ned_message(colour="red"), Reason.UNKNOWN_FIELD),
    ("no schema", {k: v for k, v in ned_message().items() if k != "schema"}, Reason.SCHEMA),
    ("other schema", ned_message(schema="cinepilot/target/2"), Reason.SCHEMA),
    ("schema not a string", ned_message(schema=1), Reason.SCHEMA),
    (
        "no stamp",
        {k: v for k, v in ned_message().items() if k != "stamp_s"},
        Reason.MISSING_FIELD,
    ),
    (
        "no position",
        {k: v for k, v in ned_message().items() if k != "position"},
        Reason.MISSING_FIELD,
    ),
    ("bool stamp", ned_message(stamp_s=True), Reason.TYPE),
    ("string stamp", ned_message(stamp_s="12.5"), Reason.TYPE),
    ("bool in position", ned_message(position=[1.0, False, 0.0]), Reason.TYPE),
    ("short position", ned_message(position=[1.0, 2.0]), Reason.TYPE),
    ("nan position", ned_message(position=[math.nan, 0.0, 0.0]), Reason.NON_FINITE),
    ("inf velocity", ned_message(velocity_ned_m_s=[math.inf, 0, 0]), Reason.NON_FINITE),
    ("huge integer", ned_message(stamp_s=10**400), Reason.NON_FINITE),
    ("negative stamp", ned_message(stamp_s=-1.0), Reason.OUT_OF_RANGE),
    ("null optional", ned_message(velocity_ned_m_s=None), Reason.TYPE),
    ("frame", ned_message(frame="enu"), Reason.TYPE),
    ("ned position as object", ned_message(position={"n": 1}), Reason.TYPE),
    ("id type", ned_message(id=7), Reason.TYPE),
    ("id chars", ned_message(id="a/b"), Reason.ID),
    ("empty id", ned_message(id=""), Reason.ID),
    ("zero quaternion", ned_message(orientation_wxyz=[0, 0, 0, 0]), Reason.QUATERNION),
    ("both headings", ned_message(heading_rad=0.1), Reason.CONFLICT),
    ("heading range", wgs84_message(heading_rad=7.0), Reason.OUT_OF_RANGE),
    (
        "asymmetric covariance",
        ned_message(position_covariance_m2=[[1, 0.5, 0], [0, 1, 0], [0, 0, 1]]),
        Reason.COVARIANCE,
    ),
    (
        "indefinite covariance",
        ned_message(position_covariance_m2=[[1, 2, 0], [2, 1, 0], [0, 0, 1]]),
        Reason.COVARIANCE,
    ),
    ("covariance shape", ned_message(position_covariance_m2=[[1, 0, 0]]), Reason.TYPE),
    (
        "latitude",
        wgs84_message(position={"lat_deg": 91, "lon_deg": 0, "alt_m": 0}),
        Reason.OUT_OF_RANGE,
    ),
    (
        "wgs84 extra key",
        wgs84_message(position={"lat_deg": 1, "lon_deg": 0, "alt_m": 0, "x": 1}),
        Reason.UNKNOWN_FIELD,
    ),
    (
        "wgs84 missing key",
        wgs84_message(position={"lat_deg": 1, "lon_deg": 0}),
        Reason.MISSING_FIELD,
    ),
    ("body point frame", wgs84_message(body_points={"nose": [1, 2, 3]}), Reason.TYPE),
    ("body point name", ned_message(body_points={"no se": [1, 2, 3]}), Reason.TYPE),
    ("body points type", ned_message(body_points=[[1, 2, 3]]), Reason.TYPE),
    (
        "too many body points",
        ned_message(body_points={f"p{i}": [0, 0, 0] for i in range(33)}),
        Reason.OUT_OF_RANGE,
    ),
    ("not an object", [ned_message()], Reason.NOT_OBJECT),
]


@pytest.mark.parametrize(
    ("payload", "reason"), [(p, r) for _, p, r in BAD_MESSAGES], ids=[n for n, _, _ in BAD_MESSAGES]
)
def test_bad_messages_are_rejected_with_their_reason(payload: Any, reason: Reason) -> None:
    assert reason_of(payload) is reason


def test_id_must_match_the_key() -> None:
    assert reason_of(ned_message(), expected_id="woman") is Reason.ID


def test_deep_nesting_within_the_size_limit() -> None:
    raw = b'{"schema": "cinepilot/target/1", "position": ' + b"[" * 30_000 + b"]" * 30_000 + b"}"
    assert len(raw) < 64 * 1024
    assert reason_of(raw) in (Reason.MALFORMED, Reason.MISSING_FIELD)


def test_constructor_enforces_the_same_invariants() -> None:
    with pytest.raises(MessageError) as info:
        TargetTrack("man", 1.0, PositionNed(0, 0, 0), heading_rad=math.nan)
    assert info.value.reason is Reason.NON_FINITE
    with pytest.raises(MessageError):
        PositionNed(0.0, math.inf, 0.0)
    with pytest.raises(MessageError) as info:
        TargetTrack(
            "man", 1.0, PositionNed(0, 0, 0), body_points={"nose": GeodeticPosition(0, 0, 0)}
        )
    assert info.value.reason is Reason.TYPE


def test_track_error_is_a_value_error() -> None:
    assert issubclass(MessageError, ValueError)


# --------------------------------------------------------------------- context checks


def local(track: TargetTrack, now_s: float, **kwargs: Any) -> Any:
    return localise_track(
        track,
        now_s=now_s,
        settings=kwargs.pop("settings", SETTINGS),
        plane=kwargs.pop("plane", None),
    )


def test_timestamps_against_now() -> None:
    track = parse_track(ned_message(stamp_s=10.0))
    assert local(track, now_s=9.9).stamp_s == 10.0  # within the 0.2 s future tolerance
    with pytest.raises(MessageError) as info:
        local(track, now_s=9.7)
    assert info.value.reason is Reason.FUTURE
    assert local(track, now_s=10.9).stamp_s == 10.0
    with pytest.raises(MessageError) as info:
        local(track, now_s=11.2)
    assert info.value.reason is Reason.TOO_OLD


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        ({"position": [9_000.0, 6_000.0, 0.0]}, Reason.OUT_OF_RANGE),
        ({"velocity_ned_m_s": [40.0, 40.0, 0.0]}, Reason.OUT_OF_RANGE),
        ({"orientation_wxyz": [0.5, 0.0, 0.0, 0.0]}, Reason.QUATERNION),
        ({"position_covariance_m2": [[200, 0, 0], [0, 1, 0], [0, 0, 1]]}, Reason.COVARIANCE),
        ({"body_points": {"nose": [3.0, -4.0, -9.0]}}, Reason.OUT_OF_RANGE),
    ],
)
def test_configured_bounds(overrides: dict[str, Any], reason: Reason) -> None:
    track = parse_track(ned_message(**overrides))
    with pytest.raises(MessageError) as info:
        local(track, now_s=12.5)
    assert info.value.reason is reason


def test_bounds_are_configurable() -> None:
    track = parse_track(ned_message(velocity_ned_m_s=[40.0, 40.0, 0.0]))
    loose = TrackerSettings(max_speed_m_s=100.0)
    assert local(track, now_s=12.5, settings=loose).velocity_ned_m_s is not None


def test_ned_track_is_used_as_is() -> None:
    lt = local(parse_track(ned_message()), now_s=12.5)
    np.testing.assert_array_equal(lt.position_ned_m, [3.0, -4.0, 0.5])
    np.testing.assert_array_equal(lt.velocity_ned_m_s, [1.4, 0.0, 0.0])
    np.testing.assert_allclose(lt.rotation_frd_to_ned, np.eye(3))
    assert lt.heading_rad == 0.0
    np.testing.assert_array_equal(lt.body_points_ned_m["nose"], [3.1, -4.0, -1.15])
    assert not lt.position_ned_m.flags.writeable


def test_heading_and_tilt_from_the_quaternion() -> None:
    q = rotation_to_quaternion(rpy_to_rotation(0.02, -0.05, 2.5))
    lt = local(parse_track(ned_message(orientation_wxyz=[float(v) for v in q])), now_s=12.5)
    assert lt.heading_rad == pytest.approx(2.5)
    assert lt.tilt_rad == pytest.approx((0.02, -0.05))


def test_wgs84_needs_an_origin() -> None:
    with pytest.raises(MessageError) as info:
        local(parse_track(wgs84_message()), now_s=3.0)
    assert info.value.reason is Reason.NO_ORIGIN


def test_wgs84_track_is_converted_with_the_origin() -> None:
    plane = LocalTangentPlane(ORIGIN)
    target = GeodeticPosition(47.3978, 8.5457, 486.5)
    nose = GeodeticPosition(47.3978, 8.5457, 488.15)
    msg = wgs84_message(
        position={"lat_deg": 47.3978, "lon_deg": 8.5457, "alt_m": 486.5},
        velocity_ned_m_s=[1.0, 0.0, 0.0],
        position_covariance_m2=[[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.04]],
        body_points={"nose": {"lat_deg": 47.3978, "lon_deg": 8.5457, "alt_m": 488.15}},
    )
    lt = local(parse_track(msg), now_s=3.0, plane=plane)
    expected = plane.to_ned(target)
    np.testing.assert_allclose(lt.position_ned_m, expected, atol=1e-9)
    # By hand: 1e-4 deg of latitude and longitude through the radii of curvature at the
    # mid latitude, 1.5 m below; good to a millimetre over ~13 m.
    e2 = 6.69437999014e-3
    s2 = math.sin(math.radians(47.39775)) ** 2
    m = 6378137.0 * (1 - e2) / (1 - e2 * s2) ** 1.5 + 488.0
    n = 6378137.0 / math.sqrt(1 - e2 * s2) + 488.0
    d = math.radians(1e-4)
    assert lt.position_ned_m[0] == pytest.approx(m * d, abs=1e-3)
    assert lt.position_ned_m[1] == pytest.approx(n * math.cos(math.radians(47.3978)) * d, abs=1e-3)
    assert lt.position_ned_m[2] == pytest.approx(1.5, abs=1e-3)
    np.testing.assert_allclose(lt.body_points_ned_m["nose"], plane.to_ned(nose), atol=1e-9)
    # Vectors rotate by the (tiny) angle between the two verticals: nearly unchanged.
    np.testing.assert_allclose(lt.velocity_ned_m_s, [1.0, 0.0, 0.0], atol=1e-5)
    assert lt.heading_rad == pytest.approx(0.5, abs=1e-5)
    assert lt.position_covariance_ned_m2 is not None
    np.testing.assert_allclose(np.trace(lt.position_covariance_ned_m2), 0.06, rtol=1e-12)


# ------------------------------------------------------------------------- properties

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
names = st.from_regex(r"[A-Za-z0-9_.\-]{1,12}", fullmatch=True)


@st.composite
def tracks(draw: st.DrawFn) -> TargetTrack:
    wgs = draw(st.booleans())

    def position() -> Any:
        if wgs:
            return GeodeticPosition(
                draw(st.floats(-90, 90)), draw(st.floats(-180, 180)), draw(finite)
            )
        return PositionNed(draw(finite), draw(finite), draw(finite))

    orientation = draw(
        st.none()
        | st.tuples(finite, finite, finite, finite).filter(
            lambda q: math.sqrt(sum(v * v for v in q)) > 1e-3
        )
    )
    heading = None if orientation is not None else draw(st.none() | st.floats(-6.28, 6.28))
    a = draw(st.tuples(finite, finite, finite))
    covariance = draw(
        st.none() | st.just(tuple(tuple(float(a[i] * a[j]) for j in range(3)) for i in range(3)))
    )
    return TargetTrack(
        target_id=draw(names),
        stamp_s=draw(st.floats(0, 1e9)),
        position=position(),
        velocity_ned_m_s=draw(st.none() | st.tuples(finite, finite, finite)),
        orientation_wxyz=orientation,
        heading_rad=heading,
        position_covariance_m2=covariance,  # type: ignore[arg-type]
        body_points={n: position() for n in draw(st.lists(names, max_size=3, unique=True))},
    )


@settings(max_examples=60, deadline=None)
@given(tracks())
def test_round_trip_property(track: TargetTrack) -> None:
    assert parse_track(encode_track(track)) == track
    assert parse_track(track_to_dict(track)) == track


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)
fields_ = st.sampled_from([*ned_message(), "heading_rad", "lat_deg", "colour"])


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(st.one_of(fields_, st.text(max_size=6)), json_values, max_size=8))
def test_arbitrary_dicts_raise_only_track_error(obj: dict[str, Any]) -> None:
    with contextlib.suppress(MessageError):
        parse_track(obj)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from([ned_message(), wgs84_message()]), fields_, json_values)
def test_mutated_messages_raise_only_track_error(
    base: dict[str, Any], key: str, value: Any
) -> None:
    msg = dict(base)
    msg[key] = value
    try:
        track = parse_track(msg)
    except MessageError:
        return
    # Whatever parsed must survive the round trip and the context check's own errors.
    assert parse_track(encode_track(track)) == track
    plane = LocalTangentPlane(ORIGIN)
    with contextlib.suppress(MessageError):
        localise_track(track, now_s=track.stamp_s, settings=SETTINGS, plane=plane)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=64))
def test_arbitrary_bytes_raise_only_track_error(raw: bytes) -> None:
    with contextlib.suppress(MessageError):
        parse_track(raw)
