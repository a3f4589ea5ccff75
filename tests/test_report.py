"""`cinepilot report`: a simulated flight's log turned into facts, metrics and plots.

One short `cinepilot sim` (real processes over loopback: the session's first mock flight,
tests/conftest.py) feeds every test; a copy of its log cut at 60 % of its bytes stands
for a log left by a crash.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import pytest

from cinepilot.cli import main
from tests.conftest import SIM_FLIGHT_SCRIPT_S, SIM_FLIGHTS


@pytest.fixture(scope="module")
def flight(sim_flights) -> Path:
    run = sim_flights[SIM_FLIGHTS[0]]
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    pattern = re.compile(r"flight-[\d-]+\.mcap")
    logs = [p for p in run.out.glob("flight-*.mcap") if pattern.fullmatch(p.name)]
    assert len(logs) == 1
    return logs[0]


def report_json(capsys, *argv: str) -> dict:
    assert main(["report", *argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def full(flight, tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("report")
    # capsys is function-scoped: capture this module-wide run by hand.
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["report", str(flight), "--out", str(out), "--json"]) == 0
    return json.loads(buf.getvalue())


def test_log_facts(full, flight):
    assert full["closed"] is True and full["clean_exit"] is True
    # The sim's own config copy beside the log is the default.
    assert full["config"] == str(flight.parent / "sim-config.toml")
    channels = full["channels"]
    for name in ("/status", "/events", "/plan", "/commands/setpoint", "/vehicle/state"):
        assert channels[name] > 0
    assert full["messages"] == sum(channels.values())
    assert full["duration_s"] > SIM_FLIGHT_SCRIPT_S
    assert full["script_start_s"] is not None and full["stop_s"] > full["script_start_s"]


def test_engagement_and_commands(full):
    eng = full["engagement"]
    assert any(t["after"] == "engaged" for t in eng["transitions"])
    assert eng["engaged_s"] > 5.0
    assert 0.5 < eng["engaged_fraction"] <= 1.0
    # It lands at the end: the flight leaves the engaged state before the log closes.
    assert eng["final_state"] != "engaged"
    assert all(b > a for a, b in eng["engaged_intervals_s"])
    c = full["commands"]
    assert c["setpoints"] > 0 and c["gimbal"] > 0 and c["lens"] > 0
    p = full["plans"]
    assert p["count"] > 0
    assert 0.0 < p["solve_p50_ms"] <= p["solve_p99_ms"] <= p["solve_max_ms"]
    kinds = {e["kind"] for e in full["events"]}
    assert {"start", "engagement", "stop", "exit"} <= kinds


def test_metrics_and_plots(full):
    # 16 s of script after the sim's setup: sequence 2 (0-15 s script time) is flown
    # whole, the next one in part.
    seqs = full["sequences"]
    assert seqs, "no sequence scored"
    first = next(iter(seqs.values()))
    assert first["min_target_distance_m"] > 1.0
    assert first["solve_p99_ms"] is not None
    assert full["min_target_distance_m"] > 1.0
    assert full["ticks"] > 10
    files = [Path(f) for f in full["files"]]
    assert all(f.is_file() and f.stat().st_size > 1000 for f in files)
    names = {f.name for f in files}
    assert "timeline.png" in names
    assert any(n.startswith("seq") for n in names)
    assert "frames.png" in names
    assert (Path(full["out"]) / "report.json").is_file()


def test_a_truncated_log_still_reports(full, flight, tmp_path, capsys):
    data = flight.read_bytes()
    cut = tmp_path / "flight-crashed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "report"
    got = report_json(capsys, str(cut), "-c", str(flight.parent / "sim-config.toml"),
                      "--out", str(out), "--no-frames")  # fmt: skip
    assert got["closed"] is False and got["clean_exit"] is False
    assert 0 < got["messages"] < full["messages"]
    for name, n in got["channels"].items():
        assert n <= full["channels"][name]
    assert got["commands"]["setpoints"] > 0
    assert got["engagement"]["engaged_s"] > 0.0
    assert (out / "timeline.png").is_file()
    assert "frames.png" not in {Path(f).name for f in got["files"]}


def test_table_output(flight, tmp_path, capsys):
    assert main(["report", str(flight), "--out", str(tmp_path), "--no-frames"]) == 0
    text = capsys.readouterr().out
    assert "engaged" in text and "setpoints" in text and "solve p50" in text


def test_errors_are_reported_not_raised(tmp_path, capsys):
    assert main(["report", str(tmp_path / "missing.mcap"), "--out", str(tmp_path)]) == 2
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    assert main(["report", str(junk), "--out", str(tmp_path)]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
