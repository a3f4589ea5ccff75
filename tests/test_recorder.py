"""Flight recorder: Foxglove-compatible MCAP, crash safety, NaN handling, rotation, errors."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader

from cinepilot.recorder import (
    DEFAULT_CHANNELS,
    FlightRecorder,
    FsyncMode,
    LogExistsError,
    LogFormatError,
    PayloadError,
    RecorderClosedError,
    RecorderConfigError,
    UnknownChannelError,
    mcap_log,
    read_flight,
    read_log,
    segment_paths,
)

V3 = [1.0, -2.0, -10.0]

SAMPLES: dict[str, dict[str, Any]] = {
    "/inputs/targets": {
        "stamp_s": 10.0,
        "target_id": "man",
        "position_ned_m": V3,
        "velocity_ned_m_s": None,
        "accepted": True,
        "reject_reason": None,
    },
    "/inputs/lens": {
        "stamp_s": 10.0,
        "focal_length_mm": 35.0,
        "focus_distance_m": 5.0,
        "f_number": 4.0,
    },
    "/vehicle/state": {
        "stamp_s": 10.0,
        "armed": True,
        "mode": "GUIDED",
        "airborne": True,
        "position_ned_m": V3,
        "velocity_ned_m_s": [0.0, 0.0, 0.0],
    },
    "/plan": {
        "stamp_s": 10.0,
        "dt_s": 0.3,
        "kind": "mpc",
        "position_ned_m": [V3, V3],
        "focal_length_mm": [35.0, 36.0],
        "success": True,
    },
    "/commands/setpoint": {
        "stamp_s": 10.0,
        "position_ned_m": V3,
        "velocity_ned_m_s": V3,
        "acceleration_ned_m_s2": V3,
        "yaw_rad": 0.1,
    },
    "/commands/gimbal": {
        "stamp_s": 10.0,
        "pitch_rad": -0.3,
        "yaw_rad": 1.0,
        "pitch_rate_rad_s": 0.0,
        "yaw_rate_rad_s": 0.1,
    },
    "/commands/lens": {
        "stamp_s": 10.0,
        "focal_length_mm": 35.0,
        "focus_distance_m": 5.0,
        "f_number": 4.0,
        "focal_rate_mm_s": 1.0,
    },
    "/status": {"stamp_s": 10.0, "engaged": False, "reason": "not in GUIDED", "shot": None},
    "/costs": {"stamp_s": 10.0, "dof": 1.0, "image": 2.0, "pose": 3.0, "total": 6.0},
    "/health": {"stamp_s": 10.0, "inputs": {"mavlink": {"ok": True, "age_s": 0.1, "dropped": 0}}},
    "/events": {"stamp_s": 10.0, "kind": "info", "text": "take-off, shot 2 armed"},
}


class FakeClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _write_all(path: Path, **kwargs: Any) -> list[tuple[str, float, dict[str, Any]]]:
    written = []
    with FlightRecorder(path, DEFAULT_CHANNELS, **kwargs) as rec:
        for i in range(3):
            for channel, payload in SAMPLES.items():
                stamp = 1000.0 + i + 0.01 * len(written)
                rec.write(channel, stamp, payload)
                written.append((channel, stamp, payload))
    return written


def test_samples_cover_every_default_channel() -> None:
    assert set(SAMPLES) == set(DEFAULT_CHANNELS)
    assert set(DEFAULT_CHANNELS) == {
        "/inputs/targets", "/inputs/lens", "/vehicle/state", "/plan", "/commands/setpoint",
        "/commands/gimbal", "/commands/lens", "/status", "/costs", "/health", "/events",
    }  # fmt: skip


_JSON_TYPES: dict[str, tuple[type, ...]] = {
    "number": (int, float),
    "integer": (int,),
    "string": (str,),
    "boolean": (bool,),
    "array": (list,),
    "object": (dict,),
    "null": (type(None),),
}


def _conforms(value: Any, schema: dict[str, Any]) -> bool:
    """The subset of JSON Schema the channels use: type, items, properties, required."""
    kinds = schema.get("type")
    if kinds is not None:
        allowed = [kinds] if isinstance(kinds, str) else kinds
        if isinstance(value, bool) and "boolean" not in allowed:
            return False  # JSON has no bool-as-number
        if not any(isinstance(value, _JSON_TYPES[k]) for k in allowed):
            return False
    if isinstance(value, list) and "items" in schema:
        return all(_conforms(item, schema["items"]) for item in value)
    if isinstance(value, dict):
        if not set(schema.get("required", [])) <= set(value):
            return False
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties")
        for key, item in value.items():
            sub = props.get(key, extra if isinstance(extra, dict) else {})
            if not _conforms(item, sub):
                return False
    return True


def test_samples_conform_to_their_schemas() -> None:
    for channel, payload in SAMPLES.items():
        assert _conforms(payload, DEFAULT_CHANNELS[channel]), channel
    assert not _conforms({"stamp_s": "soon", "kind": "x", "text": "y"}, DEFAULT_CHANNELS["/events"])


@pytest.mark.parametrize("fsync", list(FsyncMode))
def test_closed_file_round_trips_through_make_reader(tmp_path: Path, fsync: FsyncMode) -> None:
    path = tmp_path / "flight.mcap"
    written = _write_all(path, fsync=fsync)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(DEFAULT_CHANNELS)
        for topic, channel in topics.items():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data) == DEFAULT_CHANNELS[topic]
            assert schema.name == DEFAULT_CHANNELS[topic]["title"]
        assert len({c.schema_id for c in topics.values()}) == len(topics)  # one schema each
        got = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            payload = json.loads(message.data)
            assert schema is not None
            assert set(json.loads(schema.data)["required"]) <= set(payload)
            assert _conforms(payload, json.loads(schema.data))
            got.append((channel.topic, message.log_time / 1e9, payload))
    assert [(c, p) for c, _, p in got] == [(c, p) for c, _, p in written]
    assert [s for _, s, _ in got] == pytest.approx([s for _, s, _ in written], abs=1e-6)
    assert [tuple(m) for m in read_log(path)] == got


def test_non_finite_floats_are_logged_as_null(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    payload = {
        "stamp_s": math.nan,
        "position_ned_m": np.array([1.0, np.nan, np.inf]),
        "velocity_ned_m_s": (0.0, -math.inf, np.float32(2.5)),
        "armed": True,
        "mode": "GUIDED",
        "nested": {"deep": [{"x": float("nan")}]},
    }
    with FlightRecorder(path, DEFAULT_CHANNELS) as rec:
        rec.write("/vehicle/state", 1.0, payload)
    raw = path.read_bytes()
    assert b"NaN" not in raw and b"Infinity" not in raw
    [(_, _, got)] = list(read_log(path))
    assert got["stamp_s"] is None
    assert got["position_ned_m"] == [1.0, None, None]
    assert got["velocity_ned_m_s"] == [0.0, None, 2.5]
    assert got["nested"] == {"deep": [{"x": None}]}


def test_errors_are_named(tmp_path: Path) -> None:
    path = tmp_path / "err.mcap"
    rec = FlightRecorder(path, DEFAULT_CHANNELS)
    with pytest.raises(UnknownChannelError, match="/nope") as info:
        rec.write("/nope", 1.0, {})
    assert info.value.channel == "/nope"
    with pytest.raises(PayloadError, match="required"):
        rec.write("/events", 1.0, {"stamp_s": 1.0, "kind": "info"})
    with pytest.raises(PayloadError, match="serialisable"):
        rec.write("/events", 1.0, {"stamp_s": 1.0, "kind": "info", "text": object()})
    with pytest.raises(PayloadError, match="mapping"):
        rec.write("/events", 1.0, [1, 2])  # type: ignore[arg-type]
    for stamp in (-1.0, math.nan, math.inf):
        with pytest.raises(PayloadError, match="stamp_s"):
            rec.write("/events", stamp, SAMPLES["/events"])
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecorderClosedError):
        rec.write("/events", 1.0, SAMPLES["/events"])
    with pytest.raises(LogExistsError):
        FlightRecorder(path, DEFAULT_CHANNELS)
    with pytest.raises(RecorderConfigError):
        FlightRecorder(tmp_path / "x.mcap", {}, flush_interval_s=0.5)
    with pytest.raises(RecorderConfigError):
        FlightRecorder(tmp_path / "y.mcap", DEFAULT_CHANNELS, flush_interval_s=0.0)
    not_mcap = tmp_path / "junk.mcap"
    not_mcap.write_bytes(b"hello world, not mcap")
    with pytest.raises(LogFormatError):
        list(read_log(not_mcap))


def test_flush_is_driven_by_the_clock(tmp_path: Path) -> None:
    path = tmp_path / "clock.mcap"
    clock = FakeClock()
    rec = FlightRecorder(path, DEFAULT_CHANNELS, flush_interval_s=0.25, clock=clock,
                         fsync=FsyncMode.INLINE)  # fmt: skip
    rec.write("/events", 1.0, SAMPLES["/events"])
    clock.t += 0.2
    rec.write("/events", 1.2, SAMPLES["/events"])
    assert list(read_log(path)) == []  # still in the open chunk: within the allowed loss
    clock.t += 0.05
    assert rec.flush_if_due()  # a timer flushes even when no write comes
    assert [m.stamp_s for m in read_log(path)] == [1.0, 1.2]
    assert not rec.flush_if_due()
    clock.t += 0.3
    rec.write("/events", 1.5, SAMPLES["/events"])  # a write past the interval flushes too
    assert [m.stamp_s for m in read_log(path)] == [1.0, 1.2, 1.5]
    assert rec.stats.fsyncs >= 2 and rec.stats.flushes == 2
    rec.close()


def test_truncated_and_zero_filled_files_read_as_a_prefix(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    clock = FakeClock()
    with FlightRecorder(path, DEFAULT_CHANNELS, flush_interval_s=0.25, clock=clock) as rec:
        for i in range(60):
            rec.write("/events", float(i), {**SAMPLES["/events"], "text": f"event {i}"})
            clock.t += 0.05  # a chunk every 5 messages
    full = [tuple(m) for m in read_log(path)]
    assert len(full) == 60
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    lengths = set()
    for end in [*range(0, 64), *range(64, len(data), max(1, len(data) // 150))]:
        for tail in (b"", b"\0" * 4096):  # a power cut can leave zeroed blocks past the end
            cut.write_bytes(data[:end] + tail)
            got = [tuple(m) for m in read_log(cut)]
            assert got == full[: len(got)]
            lengths.add(len(got))
    assert min(lengths) == 0 and len(lengths) > 5  # cuts land in many different chunks


def test_rotation_caps_every_segment(tmp_path: Path) -> None:
    path = tmp_path / "long.mcap"
    clock = FakeClock()
    max_bytes = 64 * 1024
    rng = np.random.default_rng(1)
    with FlightRecorder(path, DEFAULT_CHANNELS, clock=clock, max_bytes=max_bytes) as rec:
        for i in range(3000):
            # Random text does not compress: the cap must hold for the worst case.
            text = rng.bytes(90).hex()
            rec.write("/events", float(i), {"stamp_s": float(i), "kind": "info", "text": text})
            clock.t += 0.01
        live = rec.paths
    segments = segment_paths(path)
    assert segments == live and len(segments) >= 4
    assert segments[1].name == "long.001.mcap"
    for segment in segments:
        size = segment.stat().st_size
        assert size <= max_bytes
        with open(segment, "rb") as f:
            assert make_reader(f).get_summary() is not None  # each one closed with a footer
    stamps = [m.stamp_s for m in read_flight(path)]
    assert stamps == [float(i) for i in range(3000)]


def test_max_segments_keeps_the_most_recent(tmp_path: Path) -> None:
    path = tmp_path / "ring.mcap"
    clock = FakeClock()
    with FlightRecorder(
        path, DEFAULT_CHANNELS, clock=clock, max_bytes=64 * 1024, max_segments=2
    ) as rec:
        for i in range(3000):
            rec.write(
                "/events", float(i), {"stamp_s": 0.0, "kind": "x", "text": os.urandom(90).hex()}
            )
            clock.t += 0.01
        assert rec.stats.segments_deleted >= 2
    segments = segment_paths(path)
    assert len(segments) == 2 and not path.exists()
    stamps = [m.stamp_s for m in read_flight(path)]
    assert stamps[-1] == 2999.0 and stamps == sorted(stamps)
    assert stamps == [float(i) for i in range(int(stamps[0]), 3000)]


def test_io_errors_are_counted_and_recovered(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "enospc.mcap"
    clock = FakeClock()
    real_open = mcap_log.open_exclusive
    rec = FlightRecorder(path, DEFAULT_CHANNELS, clock=clock, max_bytes=64 * 1024)
    # The next segment lands on a full disk: /dev/full fails every write with ENOSPC.
    full_disk = open("/dev/full", "wb")  # noqa: SIM115 - the recorder closes it
    monkeypatch.setattr(mcap_log, "open_exclusive", lambda p: full_disk)
    i = 0
    while rec.stats.io_errors == 0:
        rec.write("/events", float(i), {"stamp_s": 0.0, "kind": "x", "text": os.urandom(90).hex()})
        clock.t += 0.01
        i += 1
    for _ in range(10):  # while failing, writes are dropped and counted, never raised
        rec.write("/events", float(i), SAMPLES["/events"])
        i += 1
    assert rec.stats.dropped >= 10 and "No space" in (rec.stats.last_error or "")
    monkeypatch.setattr(mcap_log, "open_exclusive", real_open)
    clock.t += mcap_log.IO_RETRY_S
    rec.write("/events", 9999.0, SAMPLES["/events"])
    rec.close()
    stamps = [m.stamp_s for m in read_flight(path)]
    assert stamps[-1] == 9999.0 and stamps[0] == 0.0


def test_write_cost(tmp_path: Path) -> None:
    """Mean cost of a write, chunk flushes and compression included (see the report)."""
    with FlightRecorder(tmp_path / "bench.mcap", DEFAULT_CHANNELS, flush_interval_s=0.25) as rec:
        payload = SAMPLES["/vehicle/state"]
        n = 5000
        worst = 0.0
        start = time.perf_counter()
        for i in range(n):
            t0 = time.perf_counter()
            rec.write("/vehicle/state", 1.0 + i * 0.01, payload)
            worst = max(worst, time.perf_counter() - t0)
        mean_us = (time.perf_counter() - start) / n * 1e6
    print(f"\nrecorder: {mean_us:.1f} us/write mean, {worst * 1e6:.0f} us worst")
    assert mean_us < 500.0  # 100 msg/s must stay far below 5 % of a core, even on a Pi


CHILD = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from cinepilot.recorder import DEFAULT_CHANNELS, FlightRecorder

    rec = FlightRecorder(Path(sys.argv[1]), DEFAULT_CHANNELS, flush_interval_s=0.25)
    start = time.monotonic()
    i = 0
    reported = False
    while True:
        now = time.monotonic()
        rec.write("/events", now, {"stamp_s": now, "kind": "tick", "text": str(i)})
        i += 1
        if not reported and now - start > 1.5:
            print("written", flush=True)
            reported = True
        time.sleep(0.005)  # ~200 msg/s
    """
)


@pytest.mark.parametrize("extra_s", [0.0, 0.13])  # kill at different phases of the flush
def test_sigkill_loses_at_most_one_second(tmp_path: Path, extra_s: float) -> None:
    path = tmp_path / "crash.mcap"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])},
    )
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "written"
        time.sleep(extra_s)
        # CLOCK_MONOTONIC is system-wide on Linux: the child's stamps and this are comparable.
        kill_s = time.monotonic()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    messages = list(read_log(path))
    assert len(messages) >= 200  # 1.5 s at ~200 msg/s, minus the unflushed tail
    assert [m.payload["text"] for m in messages] == [str(i) for i in range(len(messages))]
    last_s = messages[-1].stamp_s
    assert last_s <= kill_s
    print(f"\nSIGKILL lost the last {kill_s - last_s:.3f} s ({len(messages)} messages kept)")
    assert kill_s - last_s <= 1.0, f"lost {kill_s - last_s:.3f} s of log"
