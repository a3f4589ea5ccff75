"""Fuzzing of the config loader and ``cinepilot check`` (issue 7 item 2).

TOML-ish text and structure-aware mutations of the shipped configs go through
:func:`parse_config`, which must return a usable config or raise :class:`ConfigError`
whose every issue names a key path and says what is wrong; ``cinepilot check`` must exit
0 or 2, never with a traceback. Everything is derandomized.
"""

from __future__ import annotations

import copy
import datetime as dt
import itertools
import json
import math
import sys
from typing import Any

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from cinepilot.cli import main
from cinepilot.config.errors import ConfigError
from cinepilot.config.loader import load_config, parse_config
from cinepilot.config.model import CinepilotConfig
from cinepilot.config.shipped import SHIPPED_CONFIG_NAMES, shipped_config_path
from cinepilot.shots.script import MAX_WEIGHT
from tests.json_tree import get_at, json_paths

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

TEXTS = {
    name: shipped_config_path(name).read_text(encoding="utf-8") for name in SHIPPED_CONFIG_NAMES
}
BASES = {name: tomllib.loads(text) for name, text in TEXTS.items()}
TOP_LEVEL_KEYS = tuple(CinepilotConfig.model_fields)

FUZZ = settings(
    derandomize=True,
    deadline=None,
    max_examples=200,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# ------------------------------------------------------------------------ TOML writer


def _toml_string(text: str) -> str:
    out = json.dumps(text, ensure_ascii=False)
    # JSON leaves DEL and the C1 controls raw; TOML basic strings do not allow DEL.
    return out.replace("\x7f", "\\u007F")


def _toml_key(key: str) -> str:
    return (
        key
        if key and all(c.isascii() and (c.isalnum() or c in "_-") for c in key)
        else (_toml_string(key))
    )


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, dt.datetime | dt.date | dt.time):
        return value.isoformat()
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML for {value!r}")


def to_toml(data: dict[str, Any]) -> str:
    """TOML text of a TOML document: every top-level key as one (inline) value."""
    return "\n".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in data.items()) + "\n"


def test_writer_round_trips_every_shipped_config() -> None:
    # The mutations below are only as good as this writer.
    for name, data in BASES.items():
        text = to_toml(data)
        assert tomllib.loads(text) == data, name
        assert parse_config(text) == parse_config(TEXTS[name])


# ------------------------------------------------------------------------- mutations


toml_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from([dt.datetime(1979, 5, 27, 7, 32), dt.date(2024, 1, 1), dt.time(7, 32)]),
)
toml_values = st.recursive(
    toml_scalars,
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=10,
)
#: Out-of-range and non-finite numbers, and booleans or strings where numbers belong.
hostile_numbers = st.sampled_from(
    [
        math.nan,
        math.inf,
        -math.inf,
        -1.0,
        -1,
        0,
        0.0,
        -0.0,
        1e-300,
        1e300,
        1.7e308,
        -1e300,
        2**63 - 1,
        -(2**63),
        True,
        "5.0",
        [5.0],
    ]
)
unknown_ids = st.sampled_from(["nobody", "Man", "man ", "", "m\u00e4n", "x" * 65, "a/b"])


@st.composite
def mutated_config(draw: st.DrawFn) -> tuple[dict[str, Any], str]:
    """A shipped config with 1-4 mutations, and the names of the mutations."""
    name = draw(st.sampled_from(sorted(BASES)))
    data: Any = copy.deepcopy(BASES[name])
    done = []
    ops = [
        "delete", "retype", "number", "number", "unknown_key", "invert",
        "overlap", "target_id", "extra_sequence", "extra_target",
    ]  # fmt: skip
    for _ in range(draw(st.integers(min_value=1, max_value=4))):
        op = draw(st.sampled_from(ops))
        paths = list(json_paths(data))
        done.append(op)
        if not paths:
            break
        if op == "delete":
            path = draw(st.sampled_from(paths))
            del get_at(data, path[:-1])[path[-1]]
        elif op == "retype":
            path = draw(st.sampled_from(paths))
            get_at(data, path[:-1])[path[-1]] = draw(toml_values)
        elif op == "number":
            numeric = [p for p in paths if type(get_at(data, p)) in (int, float)]
            if numeric:
                path = draw(st.sampled_from(numeric))
                get_at(data, path[:-1])[path[-1]] = draw(hostile_numbers | st.floats(-1e3, 1e3))
        elif op == "unknown_key":
            tables = [()] + [p for p in paths if isinstance(get_at(data, p), dict)]
            table = get_at(data, draw(st.sampled_from(tables)))
            key = draw(st.text(min_size=1, max_size=10) | st.sampled_from(["Mode", "dt", "\u00e9"]))
            table[key] = draw(toml_values)
        elif op == "invert":
            pairs = [p for p in paths if _is_pair(get_at(data, p))]
            if pairs:
                path = draw(st.sampled_from(pairs))
                low, high = get_at(data, path)
                get_at(data, path[:-1])[path[-1]] = [high, low]
        elif op in ("overlap", "extra_sequence"):
            sequences = data.get("shots", {}).get("sequences")
            if isinstance(sequences, list) and sequences:
                i = draw(st.integers(min_value=0, max_value=len(sequences) - 1))
                if op == "extra_sequence":
                    sequences.insert(i, copy.deepcopy(sequences[i]))
                elif isinstance(sequences[i], dict):
                    sequences[i]["start_s"] = draw(
                        st.sampled_from([0.0, 1.0, 14.9, 15.0, 29.0, 30.0, 100.0, -1.0])
                    )
                    if draw(st.booleans()):
                        sequences[i].pop("duration_s", None)
        elif op == "target_id":
            refs = [p for p in paths if p and p[-1] in ("target", "id", "from_target", "to_target")]
            refs += [p for p in paths if len(p) >= 2 and p[-2] == "targets" and p[0] == "shots"]
            if refs:
                path = draw(st.sampled_from(refs))
                parent = get_at(data, path[:-1])
                new_id = draw(unknown_ids)
                if isinstance(parent, dict) and len(path) >= 2 and path[-2] == "targets":
                    parent[new_id] = parent.pop(path[-1])  # rename a shot's target key
                else:
                    parent[path[-1]] = new_id
        elif op == "extra_target":
            targets = data.get("targets")
            if isinstance(targets, list) and targets:
                targets.append(copy.deepcopy(targets[0]))  # a duplicate id
    return data, "+".join(done)


def _is_pair(value: Any) -> bool:
    return (
        isinstance(value, list)
        and len(value) == 2
        and all(type(v) in (int, float) for v in value)
        and value[0] != value[1]
    )


#: TOML-ish text: lines of the shipped configs shuffled, cut and mixed with junk.
_LINES = sorted({line for text in TEXTS.values() for line in text.splitlines() if line.strip()})
tomlish_text = st.one_of(
    st.text(max_size=200),
    st.lists(
        st.sampled_from(_LINES)
        | st.text(max_size=30)
        | st.sampled_from(
            ["[", "[[targets]]", "[shots", "x = nan", "x = inf", "= 1", 'a = "\\u0000"', "\x00"]
        ),
        max_size=40,
    ).map("\n".join),
    st.builds(
        lambda text, cut, junk: text[:cut] + junk + text[cut:],
        st.sampled_from(list(TEXTS.values())),
        st.integers(min_value=0, max_value=6000),
        st.text(max_size=8),
    ),
)


# ------------------------------------------------------------------------- invariants


def check_config_usable(config: CinepilotConfig) -> None:
    """What every accepted config must give the program: finite, ordered, buildable."""
    script = config.shot_script()
    settings_ = config.mpc_settings()
    config.camera_model()
    config.to_tracker_settings()
    assert script.sequences
    for seq in script.sequences:
        assert math.isfinite(seq.start_s) and seq.end_s > seq.start_s
        for target in seq.targets:
            for w in (target.image_weight, target.distance_weight, target.rotation_weight):
                assert math.isfinite(w) and 0.0 <= w <= MAX_WEIGHT
    for low, high in (
        config.lens.focal_length_range_mm,
        config.lens.focus_distance_range_m,
        config.lens.f_number_range,
    ):
        assert math.isfinite(low) and math.isfinite(high) and 0.0 < low <= high
    s = config.safety
    assert s.altitude_floor_m < s.altitude_ceiling_m
    assert s.gimbal_pitch_min_rad < s.gimbal_pitch_max_rad
    assert s.min_target_distance_m < s.geofence_radius_m
    for value in s.model_dump().values():
        # Optional limits (the vertical ones) default to the horizontal ones: None.
        assert value is None or math.isfinite(value)
    assert settings_.dt_s > 0.0 and settings_.horizon >= 1
    ids = [t.id for t in config.targets]
    assert len(ids) == len(set(ids))


def check_parse(text: str, data: dict[str, Any] | None = None) -> CinepilotConfig | None:
    """Parse; a ConfigError must name a key path and a message for every issue."""
    if data is None:
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError:
            data = {}
    try:
        config = parse_config(text)
    except ConfigError as exc:
        assert exc.issues
        for issue in exc.issues:
            assert isinstance(issue.path, str) and issue.path, issue
            assert isinstance(issue.message, str) and issue.message.strip(), issue
            assert isinstance(issue.value, str), issue
            # "targets[0].x" names the table "targets"; a key that itself holds "[" (the
            # fuzzer writes such keys, quoted) is named as it is.
            first = issue.path.split(".")[0]
            known = {*TOP_LEVEL_KEYS, "(syntax)"} | set(data)
            assert first in known or first.split("[")[0] in known, issue
            assert str(issue) in str(exc)
        event(f"rejected ({'syntax' if exc.issues[0].path == '(syntax)' else 'schema'})")
        return None
    event("accepted")
    check_config_usable(config)
    return config


# ---------------------------------------------------------------------- parse_config


@FUZZ
@given(tomlish_text)
def test_tomlish_text_parses_or_raises_config_error(text: str) -> None:
    check_parse(text)


@settings(FUZZ, max_examples=400)
@given(mutated_config())
def test_mutated_shipped_configs(mutation: tuple[dict[str, Any], str]) -> None:
    data, ops = mutation
    event(ops.split("+")[0])
    check_parse(to_toml(data), data)


@FUZZ
@given(st.dictionaries(st.sampled_from([*TOP_LEVEL_KEYS, "x"]), toml_values, max_size=6))
def test_arbitrary_top_level_tables(data: dict[str, Any]) -> None:
    check_parse(to_toml(data), data)


@pytest.mark.parametrize(
    "old, new",
    [
        ("coc_mm = 0.03", "coc_mm = nan"),
        ("dt_s = 0.3", "dt_s = inf"),
        ("f_number_range = [1.4, 22.0]", "f_number_range = [22.0, 1.4]"),
        ("start_s = 15.0", "start_s = 10.0"),
        ('target = "man"', 'target = "nobody"'),
        ("height_m = 1.80", "height_m = -inf"),
        ("[tracker]", "[tracker]\nunknown_key = 1"),
    ],
)
def test_pinned_mutations_are_rejected_with_a_key_path(old: str, new: str) -> None:
    # The fuzzer draws these kinds of edit; pinned so that each one is surely exercised.
    text = TEXTS["sim"]
    assert old in text
    with pytest.raises(ConfigError) as info:
        parse_config(text.replace(old, new, 1))
    assert all(issue.path and issue.message for issue in info.value.issues)


# ------------------------------------------------------------------ cinepilot check

_counter = itertools.count()


@settings(FUZZ, max_examples=60, suppress_health_check=list(HealthCheck))
@given(mutated_config() | tomlish_text.map(lambda text: ({}, text)))
def test_cinepilot_check_exits_0_or_2_without_traceback(
    tmp_path_factory: pytest.TempPathFactory,
    capsys: pytest.CaptureFixture[str],
    mutation: tuple[dict[str, Any], str],
) -> None:
    data, text = mutation
    if data:
        text = to_toml(data)
    path = tmp_path_factory.getbasetemp() / f"fuzz-check-{next(_counter)}.toml"
    path.write_text(text, encoding="utf-8")
    capsys.readouterr()
    code = main(["check", "-c", str(path)])
    out, err = capsys.readouterr()
    assert code in (0, 2)
    assert "Traceback" not in out + err
    try:
        load_config(path)
    except ConfigError as exc:
        assert code == 2
        assert f"{len(exc.issues)} issue" in err
        for issue in exc.issues:
            assert f"  {issue}" in err
    else:
        assert code == 0 and "is valid" in out


# ---------------------------------------------------------------- found by fuzzing (fixed)


@pytest.mark.parametrize(
    "first_duration, second_duration",
    [(1e308, 1e308), (1e300, 15.0)],
    ids=["overflow-to-inf", "duration-absorbed"],
)
def test_no_sequence_is_silently_dropped(first_duration: float, second_duration: float) -> None:
    data = copy.deepcopy(BASES["sim"])
    sequences = data["shots"]["sequences"]
    sequences[0]["duration_s"] = first_duration
    sequences[1].pop("start_s")
    sequences[1]["duration_s"] = second_duration
    if second_duration < 1e308:
        del sequences[2]  # the absorbed one is then the last
    else:
        sequences[2].pop("start_s")
    try:
        config = parse_config(to_toml(data))
    except ConfigError:
        return  # rejecting such a timeline is a fix too
    assert len(config.shot_script().sequences) == len(config.shots.sequences)
