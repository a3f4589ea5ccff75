"""The wire package's shared parts: one error, one list of reasons, the envelope, shots."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import pytest

from cinepilot.config.loader import parse_config
from cinepilot.estimation.localise import localise_track
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.messages import lens, strict_json, targets
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.shots import (
    MAX_SHOT_BYTES,
    SHOT_SCHEMA,
    SHOT_VERDICT_SCHEMA,
    encode_shot_message,
    parse_shot_message,
    shot_verdict_body,
)
from sitl.system import sim_config_text

# The counter keys logs, status and tests read: values may be added, never renamed.
COUNTER_KEYS = {
    "malformed", "not_object", "schema", "unknown_field", "missing_field", "type",
    "non_finite", "out_of_range", "covariance", "quaternion", "id", "conflict", "future",
    "too_old", "stale", "no_origin", "out_of_order", "duplicate", "too_many_targets",
}  # fmt: skip


def test_reason_values_are_the_counter_keys() -> None:
    assert {r.value for r in Reason} == COUNTER_KEYS


PARSERS: dict[str, tuple[Callable[[bytes], object], int]] = {
    "target": (targets.parse_track, targets.MAX_PAYLOAD_BYTES),
    "lens_state": (lens.parse_lens_state, lens.MAX_PAYLOAD_BYTES),
    "lens_command": (lens.parse_lens_command, lens.MAX_PAYLOAD_BYTES),
    "shot": (parse_shot_message, MAX_SHOT_BYTES),
}
#: Payloads every schema rejects for the same reason (the strict decoder's and the
#: envelope's), with the schema's size limit standing for ``LIMIT``.
_BAD: dict[Reason, list[bytes | str]] = {
    Reason.MALFORMED: [
        b"\xff\xfe", b"\xff\xfe{}", b"{", b"{not json", b"", b'{"schema": "a", "schema": "x"}',
        b"[" * 1500 + b"]" * 1500, b"[" * 100_000, "LIMIT",
    ],
    Reason.NON_FINITE: [b'{"schema": "x", "stamp_s": NaN}', b'{"stamp_s": Infinity}'],
    Reason.NOT_OBJECT: [b"[1, 2]", b"42", b'"text"'],
    Reason.SCHEMA: [b'{"stamp_s": 1}'],
}  # fmt: skip
BAD_PAYLOADS = [(payload, reason) for reason, payloads in _BAD.items() for payload in payloads]


@pytest.mark.parametrize("schema", sorted(PARSERS))
@pytest.mark.parametrize(("payload", "reason"), BAD_PAYLOADS)
def test_every_parser_rejects_bad_bytes_with_the_one_error(
    schema: str, payload: bytes | str, reason: Reason
) -> None:
    parse, limit = PARSERS[schema]
    raw = b" " * (limit + 1) if payload == "LIMIT" else payload
    assert isinstance(raw, bytes)
    with pytest.raises(MessageError) as info:
        parse(raw)
    assert info.value.reason is reason
    assert str(info.value) == f"{reason.value}: {info.value.detail}"


@pytest.mark.parametrize(
    ("body", "reason"),
    [
        ([1], Reason.NOT_OBJECT),
        ({"schema": "s", "x": 1}, Reason.UNKNOWN_FIELD),  # unknown before the schema
        ({"a": 1}, Reason.SCHEMA),
        ({"schema": "other", "a": 1}, Reason.SCHEMA),
        ({"schema": "s"}, Reason.MISSING_FIELD),
    ],
)
def test_envelope_checks_in_order(body: object, reason: Reason) -> None:
    with pytest.raises(MessageError) as info:
        strict_json.envelope(json.dumps(body), "s", ("schema", "a"), ("b",), max_bytes=100)
    assert info.value.reason is reason


def test_envelope_accepts_optional_fields_and_a_decoded_object() -> None:
    obj = {"schema": "s", "a": 1, "b": 2}
    assert strict_json.envelope(obj, "s", ("schema", "a"), ("b",), max_bytes=1) == obj


def test_encode_refuses_non_finite() -> None:
    with pytest.raises(ValueError):
        strict_json.encode({"x": float("nan")})
    assert strict_json.encode({"x": 1.5}) == b'{"x":1.5}'


def test_coerce_numbers_makes_floats_in_place_and_refuses_what_number_refuses() -> None:
    @dataclass(frozen=True)
    class Pair:
        a: Any
        b: Any

    pair = Pair(1, 2.5)
    strict_json.coerce_numbers(pair, ("a",))
    assert type(pair.a) is float and pair.a == 1.0 and pair.b == 2.5
    for bad, reason in ((True, Reason.TYPE), (float("nan"), Reason.NON_FINITE)):
        with pytest.raises(MessageError) as info:
            strict_json.coerce_numbers(Pair(0.0, bad), ("a", "b"))
        assert info.value.reason is reason and "b" in str(info.value)


def test_finite_or_null_nulls_every_non_finite_float_and_keys_become_strings() -> None:
    tree = {"a": float("nan"), 2: [1.5, float("inf"), (float("-inf"), "s")], "n": None, "b": True}
    clean = strict_json.finite_or_null(tree)
    assert clean == {"a": None, "2": [1.5, None, [None, "s"]], "n": None, "b": True}
    # What it returns is what a strict decoder takes back unchanged.
    assert strict_json.decode(json.dumps(clean, allow_nan=False), 1000) == clean


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"[1]", Reason.NOT_OBJECT),
        (b'{"schema": "cinepilot/shot/2", "shots": {}}', Reason.SCHEMA),
        (b'{"schema": "cinepilot/shot/1", "shots": {}, "x": 1}', Reason.UNKNOWN_FIELD),
        (b'{"schema": "cinepilot/shot/1"}', Reason.MISSING_FIELD),
        (b'{"schema": "cinepilot/shot/1", "shots": []}', Reason.TYPE),
    ],
)
def test_shot_envelope_rejects(payload: bytes, reason: Reason) -> None:
    with pytest.raises(MessageError) as info:
        parse_shot_message(payload)
    assert info.value.reason is reason
    assert info.value.detail.startswith("shot message")


def test_shot_round_trip_and_the_worked_example_is_a_valid_shot() -> None:
    shots = {
        "name": "walk",
        "sequences": [
            {
                "name": "follow",
                "duration_s": 20.0,
                "targets": {"man": {"presets": ["cowboy"], "distance_m": 6.0}},
            }
        ],
    }
    payload = encode_shot_message(shots)
    assert json.loads(payload)["schema"] == SHOT_SCHEMA
    assert parse_shot_message(payload) == shots
    config = parse_config(sim_config_text(14550, 17447)).replace_shots(shots)
    assert config.shot_script().name == "walk"


def test_shot_verdict_names_the_payload_and_its_issues() -> None:
    payload = b'{"schema": "cinepilot/shot/1", "shots": {}}'
    accepted = shot_verdict_body(payload, 3.0, "walk")
    assert accepted == {
        "schema": SHOT_VERDICT_SCHEMA,
        "stamp_s": 3.0,
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "accepted": True,
        "shot": "walk",
        "issues": [],
    }
    refused = shot_verdict_body(payload, 3.0, "walk", [("shots.sequences", "()", "too short")])
    assert refused["accepted"] is False and refused["shot"] is None
    assert refused["issues"] == [{"path": "shots.sequences", "value": "()", "message": "too short"}]


def test_the_target_worked_example_parses_and_localises() -> None:
    # The example as the module documents it, so the documentation cannot drift.
    doc = targets.__doc__ or ""
    example = json.loads(doc[doc.index("::") + 2 : doc.index("Required fields:")])
    track = targets.parse_track(json.dumps(example).encode(), expected_id="man")
    assert targets.track_to_dict(track) == example
    local = localise_track(track, now_s=12.3, settings=TrackerSettings(), plane=None)
    assert local.heading_rad == pytest.approx(1.5708, abs=1e-3)  # facing east
