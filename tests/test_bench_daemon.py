"""`cinepilot bench --daemon`: the measurements on synthetic data with hand-computed answers.

The full benchmark (a simulated flight) is not run here; these are its helpers.
"""

from __future__ import annotations

import argparse

import pytest

from cinepilot.tools.bench import add_arguments
from cinepilot.tools.bench_daemon import (
    ProcSample,
    child_pids,
    compare_solves,
    cpu_percents,
    parse_proc_stat,
    parse_proc_status,
    reference_solves,
    setpoint_stream,
    snapshot_to_setpoint_ms,
)
from cinepilot.tools.report import Transition, engaged_intervals, engagement_transitions


def test_a_perfect_stream_has_no_jitter():
    times = [10.0 + 0.05 * k for k in range(41)]
    s = setpoint_stream(times, [(10.0, 12.0)])
    assert s.intervals == 40
    assert s.rate_hz == pytest.approx(20.0)
    assert s.jitter_p50_ms == pytest.approx(0.0, abs=1e-9)
    assert s.jitter_p99_ms == pytest.approx(0.0, abs=1e-9)


def test_jitter_is_the_deviation_from_the_period():
    # Intervals 50, 52, 48, 60 ms -> jitter 0, 2, 2, 10 ms. p50 = 2; p99 by linear
    # interpolation over the sorted (0, 2, 2, 10): rank 0.99 * 3 = 2.97 -> 2 + 0.97 * 8.
    times = [0.0, 0.050, 0.102, 0.150, 0.210]
    s = setpoint_stream(times, [(0.0, 1.0)])
    assert s.intervals == 4
    assert s.rate_hz == pytest.approx(4 / 0.210)
    assert s.jitter_p50_ms == pytest.approx(2.0)
    assert s.jitter_p99_ms == pytest.approx(2.0 + 0.97 * 8.0)


def test_gaps_across_a_disengagement_do_not_count():
    # Engaged [0, 0.1] and [1.0, 1.1]: the 0.9 s gap between them is not stream jitter,
    # nor are setpoints sent outside (holding at 0.5 s).
    times = [0.0, 0.05, 0.10, 0.5, 1.0, 1.05, 1.10]
    s = setpoint_stream(times, [(0.0, 0.1), (1.0, 1.1)])
    assert s.intervals == 4
    assert s.jitter_p99_ms == pytest.approx(0.0, abs=1e-9)
    assert setpoint_stream(times, []).intervals == 0
    assert setpoint_stream(times, []).rate_hz is None


def test_snapshot_to_first_setpoint_after_the_plan_record():
    setpoints = [1.00, 1.05, 1.10, 1.15, 1.20, 1.25]
    # (plan logged at, snapshot stamp): first setpoint after 1.07 is 1.10 -> 1.10 - 1.02;
    # after 1.16 is 1.20 -> 1.20 - 1.10; a plan logged outside the engaged window and one
    # with no setpoint after it in the window are left out.
    plans = [(1.07, 1.02), (1.16, 1.10), (0.5, 0.4), (1.22, 1.20)]
    got = snapshot_to_setpoint_ms(plans, setpoints, [(1.0, 1.21)])
    assert got == pytest.approx([80.0, 100.0])


def test_cpu_percent_of_one_core():
    # 100 ticks per second: 25 ticks in 0.5 s is 50 % of a core, 0 ticks is idle.
    samples = [
        ProcSample(0.0, 10.0, 1000, 1000, 1000),
        ProcSample(0.5, 10.5, 1025, 1000, 1000),
        ProcSample(1.0, 11.0, 1025, 1000, 1000),
        ProcSample(2.0, 12.0, 1125, 1000, 1000),
    ]
    got = cpu_percents(samples, 100)
    assert [t for t, _ in got] == pytest.approx([10.25, 10.75, 11.5])
    assert [c for _, c in got] == pytest.approx([50.0, 0.0, 100.0])


def test_proc_stat_with_a_name_holding_spaces_and_parentheses():
    fields = ["S", "1", "2", "3", "0", "-1", "4194560", "100", "0", "0", "0", "1234", "567"]
    line = "4242 (py (x) y) " + " ".join(fields + ["0"] * 30)
    assert parse_proc_stat(line) == ("S", 1234 + 567)


def test_proc_status_memory():
    text = "Name:\tpython\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\nThreads:\t12\n"
    assert parse_proc_status(text) == (102400, 204800)
    assert parse_proc_status("Name:\tzombie\nState:\tZ (zombie)\n") == (None, None)


def test_proc_of_this_process_parses():
    import os
    from pathlib import Path

    state, ticks = parse_proc_stat(Path(f"/proc/{os.getpid()}/stat").read_text())
    rss, hwm = parse_proc_status(Path(f"/proc/{os.getpid()}/status").read_text())
    assert state in "RS" and ticks >= 0
    assert rss is not None and hwm is not None and hwm >= rss > 0
    assert os.getpid() in child_pids(os.getppid())


def test_engaged_intervals_from_the_daemons_events():
    events = [
        (5.3, {"stamp_s": 5.3, "kind": "engagement", "text": "passive -> holding: stale"}),
        (5.5, {"stamp_s": 5.5, "kind": "engagement", "text": "holding -> engaged: flying"}),
        (9.0, {"stamp_s": 9.0, "kind": "shot", "text": "new shot"}),
        (20.0, {"stamp_s": 20.0, "kind": "engagement", "text": "engaged -> holding: stale"}),
        (21.0, {"stamp_s": 21.0, "kind": "engagement", "text": "holding -> engaged: flying"}),
    ]
    transitions = engagement_transitions(events, [])
    assert transitions[0] == Transition(5.3, "passive", "holding", "stale")
    # The last interval is still open when the log ends (a crash): it closes at the end.
    assert engaged_intervals(transitions, 30.0) == [(5.5, 20.0), (21.0, 30.0)]


def test_engagement_from_status_when_the_events_are_gone():
    status = [
        (1.0, {"stamp_s": 1.0, "engaged": False, "state": "passive", "reason": "disarmed"}),
        (1.5, {"stamp_s": 1.5, "engaged": True, "state": "engaged", "reason": "flying"}),
        (2.0, {"stamp_s": 2.0, "engaged": True, "state": "engaged", "reason": "flying"}),
        (2.5, {"stamp_s": 2.5, "engaged": False, "state": "ready", "reason": "not guided"}),
    ]
    transitions = engagement_transitions([], status)
    assert [(t.t_s, t.before, t.after) for t in transitions] == [
        (1.5, "passive", "engaged"),
        (2.5, "engaged", "ready"),
    ]
    assert engaged_intervals(transitions, 3.0) == [(1.5, 2.5)]


def test_bench_has_the_daemon_flag():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["--daemon", "--json"]).daemon is True
    assert parser.parse_args([]).daemon is False


def test_track_to_setpoint_by_hand():
    from cinepilot.tools.bench_daemon import track_to_setpoint_ms

    # Plans: (logged at, snapshot stamp); setpoints every 50 ms; one engaged interval.
    plans = [(0.32, 0.30), (0.62, 0.60)]
    setpoints = [0.30, 0.35, 0.40, 0.45, 0.50, 0.55, 0.60, 0.65]
    total, beyond = track_to_setpoint_ms([0.25, 0.41], plans, setpoints, [(0.0, 1.0)])
    # 0.25 -> plan at 0.30 (logged 0.32) -> setpoint 0.35: 100 ms, 50 ms after the snapshot.
    # 0.41 -> plan at 0.60 (logged 0.62) -> setpoint 0.65: 240 ms, 50 ms after the snapshot.
    assert total == pytest.approx([100.0, 240.0])
    assert beyond == pytest.approx([50.0, 50.0])
    assert track_to_setpoint_ms([2.0], plans, setpoints, [(0.0, 1.0)]) == ([], [])


def test_daemon_solves_are_read_against_the_bench_of_the_same_run():
    before = {"solver": "fatrop", "variant": "rti", "horizon": 5, "p50_ms": 1.0, "p99_ms": 2.0}
    after = {**before, "p50_ms": 2.0, "p99_ms": 4.0}
    result = {"solve_p50_ms": 3.0, "solve_p99_ms": 4.5, "targets_met": {}}
    compare_solves(result, before, after)
    assert result["solve_p50_vs_bench"] == 2.0  # 3 / mean(1, 2)
    assert result["solve_p99_vs_bench"] == 1.5  # 4.5 / mean(2, 4)
    assert result["targets_met"]["solve_p99_vs_bench<=2"] is True
    assert result["bench_solve_ms"]["after"] == {"p50": 2.0, "p99": 4.0}
    slow = {"solve_p50_ms": 9.0, "solve_p99_ms": 9.0, "targets_met": {}}
    compare_solves(slow, before, after)
    assert slow["targets_met"]["solve_p99_vs_bench<=2"] is False
    none = {"solve_p50_ms": None, "solve_p99_ms": None, "targets_met": {}}
    compare_solves(none, before, after)
    assert (
        none["solve_p99_vs_bench"] is None and none["targets_met"]["solve_p99_vs_bench<=2"] is None
    )


def test_the_reference_is_the_bench_default_entry():
    ref = reference_solves(n_solves=6)
    assert ref.get("default") is True
    assert ref["hard_problems"] > 0 and ref["solves"] == 6 + ref["hard_problems"]
    assert 0.0 < ref["p50_ms"] <= ref["p99_ms"]
