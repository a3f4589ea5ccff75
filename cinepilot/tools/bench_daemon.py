"""``cinepilot bench --daemon``: the running daemon measured from the outside and from its log.

``cinepilot sim --no-frames`` flies the shot script (mock vehicle, world and daemon as
processes over loopback); meanwhile the daemon process is sampled every 0.5 s from
``/proc/<pid>/stat`` (CPU time) and ``/proc/<pid>/status`` (VmRSS, VmHWM). Afterwards its
flight log gives, while engaged:

- the setpoint stream: inter-arrival times of ``/commands/setpoint`` records (MCAP log
  time, taken just after the send) against the 50 ms period, as rate and p50/p99 jitter
  ``|interval - period|``;
- latency: the daemon does not log incoming tracks (``/inputs/targets`` stays empty), so
  "track in -> first setpoint using it" cannot be read from the log. What is measured
  instead is *snapshot -> first setpoint of the new plan*: from a plan's ``stamp_s`` (the
  state snapshot the solve started from, which also fixes the track predictions it used)
  to the first setpoint logged after that ``/plan`` record. It is the solve, the hand-over
  to the loop and the wait for the next stream tick; the track's transport and its wait
  for the next MPC tick (up to one dt) come on top;
- CPU % of one core (mean, p95) over the sampling intervals that lie in the engaged
  window (building the NLP at start-up is not the steady state), and the peak RSS;
- the daemon's solve times (the solver child's wall and CPU time per plan) against the
  bench's default configuration on the bench's own problems, measured in this run just
  before and just after the flight (``reference_solves``): the ratio, not the absolute
  time, is the figure (this shared machine ran the same bench at 1.2 and 2.4 ms p50 twenty
  minutes apart, its CPU time as much as its wall time).

Wall-clock numbers on a shared machine: read them against their targets with a margin.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any

#: The daemon's stream period [s] (``DaemonOptions.setpoint_hz`` = 20 Hz).
SETPOINT_PERIOD_S = 0.05
SAMPLE_PERIOD_S = 0.5
#: Targets from the brief: jitter p99, CPU of one core at N = 5, peak RSS.
TARGET_JITTER_P99_MS = 10.0
TARGET_CPU_PERCENT = 25.0
TARGET_RSS_MB = 300.0
#: The daemon's solve p99 within this many times the bench's (issue 10).
TARGET_SOLVE_VS_BENCH = 2.0
# The sim's setup before the script (takeoff, engagement) and its landing and summary.
_SIM_OVERHEAD_S = 12.0 + 90.0
#: More for the firmware: its boot, EKF alignment and GPS fix come first.
_FIRMWARE_OVERHEAD_S = 180.0

Interval = tuple[float, float]


class DaemonBenchError(RuntimeError):
    """The simulated flight did not produce what the benchmark measures."""


# ------------------------------------------------------------------------------ /proc
@dataclass(frozen=True)
class ProcSample:
    """One look at a process: when (monotonic and daemon clock), CPU time and memory."""

    monotonic_s: float
    daemon_s: float
    cpu_ticks: int  # utime + stime, in clock ticks (os.sysconf("SC_CLK_TCK"))
    rss_kb: int | None
    hwm_kb: int | None


def parse_proc_stat(text: str) -> tuple[str, int]:
    """State letter and utime + stime [clock ticks] from a ``/proc/<pid>/stat`` line.

    The command name (field 2) is in parentheses and may itself hold spaces or ')', so
    the fields are counted from the last ')'.
    """
    rest = text[text.rindex(")") + 2 :].split()
    # rest[0] is field 3 (state); utime and stime are fields 14 and 15.
    return rest[0], int(rest[11]) + int(rest[12])


def parse_proc_status(text: str) -> tuple[int | None, int | None]:
    """VmRSS and VmHWM [kB] from ``/proc/<pid>/status`` (None when absent: a zombie)."""
    values: dict[str, int] = {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            values[key] = int(value.split()[0])
    return values.get("VmRSS"), values.get("VmHWM")


def cpu_percents(samples: Sequence[ProcSample], clk_tck: int) -> list[tuple[float, float]]:
    """(midpoint on the daemon clock [s], CPU % of one core) of each sampling interval."""
    out = []
    for a, b in pairwise(samples):
        dt = b.monotonic_s - a.monotonic_s
        if dt <= 0.0:
            continue
        out.append(
            (0.5 * (a.daemon_s + b.daemon_s), 100.0 * (b.cpu_ticks - a.cpu_ticks) / clk_tck / dt)
        )
    return out


def child_pids(ppid: int, proc: Path = Path("/proc")) -> list[int]:
    """The processes whose parent is ``ppid`` (read from every ``/proc/<pid>/stat``)."""
    out = []
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            text = (entry / "stat").read_text()
        except OSError:
            continue  # exited meanwhile
        fields = text[text.rindex(")") + 2 :].split()
        if int(fields[1]) == ppid:
            out.append(int(entry.name))
    return out


# ------------------------------------------------------------------------ log analysis
def _inside(t: float, intervals: Sequence[Interval]) -> bool:
    return any(a <= t <= b for a, b in intervals)


@dataclass(frozen=True)
class StreamStats:
    rate_hz: float | None
    jitter_p50_ms: float | None
    jitter_p99_ms: float | None
    intervals: int


def setpoint_stream(
    times_s: Sequence[float], intervals: Sequence[Interval], period_s: float = SETPOINT_PERIOD_S
) -> StreamStats:
    """Rate and jitter ``|dt - period|`` of the setpoints sent within ``intervals``.

    Only pairs of consecutive setpoints inside the same engaged interval count: the gap
    across a disengagement is not the stream's jitter.
    """
    import numpy as np

    gaps = []
    ts = sorted(times_s)
    for a, b in pairwise(ts):
        if any(lo <= a and b <= hi for lo, hi in intervals):
            gaps.append(b - a)
    if not gaps:
        return StreamStats(None, None, None, 0)
    jitter_ms = np.abs(np.array(gaps) - period_s) * 1e3
    return StreamStats(
        rate_hz=len(gaps) / float(np.sum(gaps)),
        jitter_p50_ms=float(np.percentile(jitter_ms, 50)),
        jitter_p99_ms=float(np.percentile(jitter_ms, 99)),
        intervals=len(gaps),
    )


def snapshot_to_setpoint_ms(
    plans: Sequence[tuple[float, float]],
    setpoint_times_s: Sequence[float],
    intervals: Sequence[Interval],
) -> list[float]:
    """For each plan (log time, snapshot stamp_s) logged within ``intervals``, the time
    from its snapshot to the first setpoint logged after it [ms]; daemon clock.

    A plan with no later setpoint in the same interval (the last one before a
    disengagement) has none and is left out.
    """
    import bisect

    ts = sorted(setpoint_times_s)
    out = []
    for logged_s, stamp_s in plans:
        window = next(((a, b) for a, b in intervals if a <= logged_s <= b), None)
        if window is None:
            continue
        i = bisect.bisect_right(ts, logged_s)
        if i < len(ts) and ts[i] <= window[1]:
            out.append((ts[i] - stamp_s) * 1e3)
    return out


def track_to_setpoint_ms(
    tracks_s: Sequence[float],
    plans: Sequence[tuple[float, float]],
    setpoint_times_s: Sequence[float],
    intervals: Sequence[Interval],
) -> tuple[list[float], list[float]]:
    """For each accepted track (arrival time) inside ``intervals``: the time to the first
    setpoint of the first plan whose snapshot includes it [ms], and the same without the
    wait for that plan's tick (snapshot -> setpoint). Daemon clock."""
    import bisect

    plan_by_stamp = sorted((stamp, logged) for logged, stamp in plans)
    stamps = [p[0] for p in plan_by_stamp]
    ts = sorted(setpoint_times_s)
    total, beyond_tick = [], []
    for arrived in tracks_s:
        window = next(((a, b) for a, b in intervals if a <= arrived <= b), None)
        if window is None:
            continue
        j = bisect.bisect_left(stamps, arrived)
        if j >= len(stamps):
            continue
        stamp, logged = plan_by_stamp[j]
        i = bisect.bisect_right(ts, logged)
        if i < len(ts) and ts[i] <= window[1]:
            total.append((ts[i] - arrived) * 1e3)
            beyond_tick.append((ts[i] - stamp) * 1e3)
    return total, beyond_tick


def _pct(values: Sequence[float], q: float) -> float | None:
    import numpy as np

    return round(float(np.percentile(values, q)), 3) if len(values) else None


def analyse(
    log: Path, samples: Sequence[ProcSample], clk_tck: int, wall_s: float
) -> dict[str, Any]:
    """The benchmark's numbers from a flight log and the process samples taken meanwhile."""
    from cinepilot.evaluation.from_log import read_contents
    from cinepilot.recorder import channels as ch
    from cinepilot.tools.report import engaged_intervals, engagement_transitions

    contents = read_contents(log)
    times = [t for records in contents.by_channel.values() for t, _ in records]
    end = max(times) if times else 0.0
    intervals = engaged_intervals(
        engagement_transitions(contents.channel(ch.EVENTS), contents.channel(ch.STATUS)), end
    )
    setpoints = [t for t, _ in contents.channel(ch.COMMANDS_SETPOINT)]
    stream = setpoint_stream(setpoints, intervals)
    plans = [(t, float(p["stamp_s"])) for t, p in contents.channel(ch.PLAN)]
    latency = snapshot_to_setpoint_ms(plans, setpoints, intervals)
    tracks = [t for t, r in contents.channel(ch.INPUTS_TARGETS) if r.get("accepted")]
    track_total, track_beyond = track_to_setpoint_ms(tracks, plans, setpoints, intervals)
    # The plans solved while engaged: the ones flown (the daemon also solves on the ground
    # and while the autopilot lands it, and nothing of those is sent).
    solves = [
        p for t, p in contents.channel(ch.PLAN)
        if p.get("solve_time_s") is not None and _inside(t, intervals)
    ]  # fmt: skip
    solve_ms = [float(p["solve_time_s"]) * 1e3 for p in solves]
    solve_cpu_ms = [
        float(p["solve_cpu_s"]) * 1e3 for p in solves if p.get("solve_cpu_s") is not None
    ]
    solve_wait_ms = [
        float(p["solve_wait_s"]) * 1e3 for p in solves if p.get("solve_wait_s") is not None
    ]
    cpu_all = cpu_percents(samples, clk_tck)
    cpu = [c for t, c in cpu_all if _inside(t, intervals)]
    rss = [kb for s in samples for kb in (s.rss_kb, s.hwm_kb) if kb is not None]
    rss_peak = max(rss) / 1024.0 if rss else None
    result: dict[str, Any] = {
        "setpoint_rate_hz": None if stream.rate_hz is None else round(stream.rate_hz, 3),
        "setpoint_jitter_p50_ms": _r(stream.jitter_p50_ms),
        "setpoint_jitter_p99_ms": _r(stream.jitter_p99_ms),
        "snapshot_to_setpoint_p50_ms": _pct(latency, 50),
        "snapshot_to_setpoint_p99_ms": _pct(latency, 99),
        "track_to_setpoint_p50_ms": _pct(track_total, 50),
        "track_to_setpoint_p99_ms": _pct(track_total, 99),
        "track_to_setpoint_beyond_tick_wait_p99_ms": _pct(track_beyond, 99),
        "solve_p50_ms": _pct(solve_ms, 50),
        "solve_p99_ms": _pct(solve_ms, 99),
        "solve_cpu_p99_ms": _pct(solve_cpu_ms, 99),
        "solve_wait_p99_ms": _pct(solve_wait_ms, 99),
        "cpu_percent_mean": round(sum(cpu) / len(cpu), 2) if cpu else None,
        "cpu_percent_p95": _pct(cpu, 95),
        "rss_peak_mb": None if rss_peak is None else round(rss_peak, 1),
        "duration_s": round(wall_s, 1),
        # Context for reading the numbers above.
        "engaged_s": round(sum(b - a for a, b in intervals), 2),
        "setpoint_intervals": stream.intervals,
        "plans_measured": len(latency),
        "cpu_samples_engaged": len(cpu),
        "cpu_percent_mean_whole_run": (
            round(sum(c for _, c in cpu_all) / len(cpu_all), 2) if cpu_all else None
        ),
        "latency_measured_as": "track: arrival (/inputs/targets) -> first /commands/setpoint of "
        "the first plan whose snapshot includes it; snapshot: plan stamp_s -> first setpoint",
        "flight_log": str(log),
    }
    result["targets_met"] = {
        "setpoint_jitter_p99_ms<10": _below(result["setpoint_jitter_p99_ms"], TARGET_JITTER_P99_MS),
        "cpu_percent_mean<25": _below(result["cpu_percent_mean"], TARGET_CPU_PERCENT),
        "rss_peak_mb<300": _below(result["rss_peak_mb"], TARGET_RSS_MB),
    }
    return result


def _r(v: float | None) -> float | None:
    return None if v is None else round(v, 3)


def _below(v: float | None, limit: float) -> bool | None:
    return None if v is None else v < limit


# ------------------------------------------------------------------------------- run
def _epoch_of(pid: int) -> float | None:
    """The ``--epoch-s`` the daemon was started with: its clock is UNIX time minus it."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    for flag, value in pairwise(argv):
        if flag == b"--epoch-s":
            return float(value)
    return None


def _find_daemon(sim: subprocess.Popen[bytes], timeout_s: float) -> int:
    """The pid of the ``cinepilot run`` child of the sim process."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and sim.poll() is None:
        for pid in child_pids(sim.pid):
            try:
                argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"cinepilot" in argv and b"run" in argv:
                return pid
        # Another process's children: there is no event to wait on, only /proc to poll.
        time.sleep(0.05)
    raise DaemonBenchError("cinepilot sim did not start its daemon")


def _sample(pid: int, epoch_s: float) -> ProcSample | None:
    try:
        state, ticks = parse_proc_stat(Path(f"/proc/{pid}/stat").read_text())
        rss, hwm = parse_proc_status(Path(f"/proc/{pid}/status").read_text())
    except (OSError, ValueError, IndexError):
        return None  # gone
    if state in ("Z", "X"):
        return None  # exited, not yet reaped: its numbers are no longer the process's
    return ProcSample(time.monotonic(), time.time() - epoch_s, ticks, rss, hwm)


def reference_solves(n_solves: int = 300, seed: int = 7) -> dict[str, Any]:
    """``cinepilot bench``'s default entry (the daemon's solver configuration) at the
    daemon's horizon, on the bench's problems (its seeded closed loop and the recorded hard
    ones), solved here and now: the baseline the daemon's solve times are read against."""
    from cinepilot.control.settings import MpcSettings
    from cinepilot.tools import bench

    n = MpcSettings().horizon
    problems = bench.record_problems(n, n_solves, seed) + bench.hard_problems(n)
    solver, variant = next((s, v) for s, v in bench.VARIANTS if bench.is_default(s, v))
    return bench.run_solver(solver, n, problems, variant)


def compare_solves(result: dict[str, Any], before: dict[str, Any], after: dict[str, Any]) -> None:
    """Adds the bench's p50/p99 before and after the flight and the daemon's ratios to
    their mean to ``result`` (the daemon bench's dict)."""
    ref = {q: (float(before[f"{q}_ms"]) + float(after[f"{q}_ms"])) / 2.0 for q in ("p50", "p99")}
    result["bench_solve_ms"] = {
        "before": {"p50": before["p50_ms"], "p99": before["p99_ms"]},
        "after": {"p50": after["p50_ms"], "p99": after["p99_ms"]},
        "solver": f"{before['solver']} {before['variant']} N={before['horizon']}",
    }
    for q in ("p50", "p99"):
        daemon = result.get(f"solve_{q}_ms")
        result[f"solve_{q}_vs_bench"] = (
            None if daemon is None or ref[q] <= 0.0 else round(float(daemon) / ref[q], 2)
        )
    ratio = result["solve_p99_vs_bench"]
    result["targets_met"][f"solve_p99_vs_bench<={TARGET_SOLVE_VS_BENCH:g}"] = (
        None if ratio is None else ratio <= TARGET_SOLVE_VS_BENCH
    )


def daemon_benchmark(
    duration_s: float = 30.0,
    out: Path | None = None,
    autopilot: str | None = None,
    seed: int = 7,
) -> dict[str, Any]:
    """Fly ``duration_s`` of shot script in ``cinepilot sim`` and measure the daemon.

    Keys (see the module docstring for definitions): setpoint_rate_hz,
    setpoint_jitter_p50_ms, setpoint_jitter_p99_ms, snapshot_to_setpoint_p50_ms,
    snapshot_to_setpoint_p99_ms, cpu_percent_mean, cpu_percent_p95 (of one core),
    rss_peak_mb, duration_s (wall time of the sim), solve p50/p99 against the bench's
    (seeded with ``seed``), plus context. ``out`` keeps the sim's folder (flight log,
    plots); by default a temporary one is removed. ``autopilot``: ``cinepilot sim``'s
    (the mock by default; ``*-sitl`` the firmware).
    """
    before = reference_solves(seed=seed)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        result = _run_sim(duration_s, out, autopilot)
    else:
        with tempfile.TemporaryDirectory(prefix="cinepilot-bench-daemon-") as tmp:
            result = _run_sim(duration_s, Path(tmp), autopilot)
        result["flight_log"] = None  # removed with the temporary folder
    compare_solves(result, before, reference_solves(seed=seed))
    return result


def _run_sim(duration_s: float, folder: Path, autopilot: str | None = None) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "cinepilot", "sim", "--duration", str(duration_s),
           "--no-frames", "--out", str(folder / "sim")]  # fmt: skip
    if autopilot is not None:
        cmd += ["--autopilot", autopilot]
    clk_tck = os.sysconf("SC_CLK_TCK")
    samples: list[ProcSample] = []
    tic = time.monotonic()
    with open(folder / "sim.log", "wb") as log:
        sim = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
        try:
            extra = _FIRMWARE_OVERHEAD_S if autopilot and autopilot.endswith("-sitl") else 0.0
            try:
                pid = _find_daemon(sim, 60.0 + extra)
            except DaemonBenchError as exc:
                log.flush()
                tail = (folder / "sim.log").read_text(errors="replace").strip().splitlines()[-3:]
                raise DaemonBenchError(f"{exc}: {' / '.join(tail)}") from None
            epoch = _epoch_of(pid)
            if epoch is None:
                raise DaemonBenchError(f"daemon {pid} has no --epoch-s: cannot align samples")
            deadline = time.monotonic() + duration_s + _SIM_OVERHEAD_S + extra
            next_t = time.monotonic()
            while time.monotonic() < deadline:
                sample = _sample(pid, epoch)
                if sample is None:
                    break
                samples.append(sample)
                # A fixed schedule, so the intervals stay 0.5 s whatever a read costs.
                next_t += SAMPLE_PERIOD_S
                time.sleep(max(0.0, next_t - time.monotonic()))
            sim.wait(timeout=max(1.0, deadline - time.monotonic()))
        finally:
            if sim.poll() is None:
                sim.terminate()  # the sim's own finally stops its three children
                sim.wait(timeout=30)
    wall = time.monotonic() - tic
    logs = sorted(p for p in (folder / "sim").glob("flight-*.mcap")
                  if re.fullmatch(r"flight-[\d-]+\.mcap", p.name))  # fmt: skip
    if not logs:
        raise DaemonBenchError(f"no flight log in {folder / 'sim'} (see {folder / 'sim.log'})")
    result = analyse(logs[-1], samples, clk_tck, wall)
    result["sim_exit_code"] = sim.returncode
    result["script_s"] = duration_s
    return result


def run_daemon_bench(args: argparse.Namespace) -> int:
    """``cinepilot bench --daemon [--json]``."""
    if not args.json:
        vehicle = args.autopilot or "the mock"
        print(f"cinepilot bench --daemon: flying {args.duration:g} s of shot script in "
              f"cinepilot sim ({vehicle}) ...", file=sys.stderr, flush=True)  # fmt: skip
    try:
        result = daemon_benchmark(args.duration, autopilot=args.autopilot, seed=args.seed)
    except (DaemonBenchError, subprocess.SubprocessError, OSError) as exc:
        print(f"cinepilot bench --daemon: {exc}", file=sys.stderr)
        return 1
    ok = 0 if result["sim_exit_code"] == 0 else 1
    if args.json:
        print(json.dumps(result))
        return ok
    rows = (
        ("setpoint rate", "setpoint_rate_hz", "Hz", "20 Hz"),
        ("setpoint jitter p50", "setpoint_jitter_p50_ms", "ms", ""),
        ("setpoint jitter p99", "setpoint_jitter_p99_ms", "ms", f"< {TARGET_JITTER_P99_MS:g} ms"),
        ("snapshot -> setpoint p50", "snapshot_to_setpoint_p50_ms", "ms", ""),
        ("snapshot -> setpoint p99", "snapshot_to_setpoint_p99_ms", "ms", ""),
        ("daemon solve p50", "solve_p50_ms", "ms", ""),
        ("daemon solve p99", "solve_p99_ms", "ms", ""),
        ("  its CPU time p99", "solve_cpu_p99_ms", "ms", ""),
        ("  the tick's wait p99", "solve_wait_p99_ms", "ms", ""),
        ("  / the bench's p99", "solve_p99_vs_bench", "x", f"<= {TARGET_SOLVE_VS_BENCH:g}"),
        ("daemon CPU mean (engaged)", "cpu_percent_mean", "% core", f"< {TARGET_CPU_PERCENT:g} %"),
        ("daemon CPU p95 (engaged)", "cpu_percent_p95", "% core", ""),
        ("daemon peak RSS", "rss_peak_mb", "MB", f"< {TARGET_RSS_MB:g} MB"),
    )
    for label, key, unit, target in rows:
        v = result[key]
        cell = "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"
        print(f"{label:27s} {cell:>9s} {unit:7s} {target}")
    print(f"engaged {result['engaged_s']} s; wall time {result['duration_s']} s; "
          f"latency is {result['latency_measured_as']}")  # fmt: skip
    return ok
