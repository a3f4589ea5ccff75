"""``cinepilot report LOG.mcap``: a flight log turned into metrics, plots and log-level facts.

The same per-sequence metrics and paper plots as ``evaluate`` (the ground truth of the
targets comes from the simulator's scene, which is deterministic for a seed), plus what
only a log can tell: its channels and message counts, how long it runs, the engagement
timeline from ``/status`` and ``/events``, how many commands went out and the solve-time
distribution of the logged plans. A log cut short by a crash is read up to its last
intact record (:func:`cinepilot.recorder.reader.read_flight`), so it reports too.

Times are on the daemon's clock (seconds since its epoch: the MCAP log time), except
sequence windows and plot axes, which are script time like ``evaluate``'s.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cinepilot.config.model import CinepilotConfig
    from cinepilot.evaluation.from_log import LogContents
    from cinepilot.evaluation.offline import FlightLog

Records = list[tuple[float, dict[str, Any]]]

#: Sequences without an end (the last one of a script) are scored over this long [s], as
#: ``cinepilot sim`` does.
OPEN_SEQUENCE_S = 15.0
#: How many frames the contact sheet shows.
FRAME_COUNT = 8
# "passive -> holding: targets stale: holding": the daemon's engagement event text.
_TRANSITION = re.compile(r"^\s*(\w+)\s*->\s*(\w+)\s*:?\s*(.*)$")


class ReportError(RuntimeError):
    """The log or the config could not be turned into a report."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="flight log (flight-*.mcap), closed or not")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for plots, frames and report.json "
                             "(default: <log stem>-report beside the log)")  # fmt: skip
    parser.add_argument("-c", "--config", default=None,
                        help="config file or shipped name (default: the sim-config.toml "
                             "beside the log if present, else shipped 'sim')")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene the sim flew")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--no-frames", action="store_true", help="skip the rendered frames")


# ------------------------------------------------------------------------ log-level facts
@dataclass(frozen=True)
class Transition:
    """One engagement change, daemon clock [s]."""

    t_s: float
    before: str
    after: str
    reason: str


def engagement_transitions(events: Records, status: Records) -> list[Transition]:
    """The engagement changes, from the ``/events`` lines; from ``/status`` if there are none.

    The events are exact (logged at the decision); the status is a 2 Hz sample, the only
    record left if the events were lost (a log truncated before the first one).
    """
    out = []
    for t, e in events:
        if e.get("kind") != "engagement":
            continue
        m = _TRANSITION.match(str(e.get("text", "")))
        if m:
            out.append(Transition(float(e.get("stamp_s", t)), m[1], m[2], m[3]))
    if out:
        return out
    previous: str | None = None
    for t, s in status:
        state = str(s.get("state", "engaged" if s.get("engaged") else "passive"))
        if previous is not None and state != previous:
            out.append(Transition(float(s.get("stamp_s", t)), previous, state,
                                  str(s.get("reason", ""))))  # fmt: skip
        previous = state
    return out


def engaged_intervals(
    transitions: list[Transition], end_s: float, engaged: str = "engaged"
) -> list[tuple[float, float]]:
    """[start, end) intervals in the ``engaged`` state; one still open closes at ``end_s``."""
    out = []
    since: float | None = None
    for tr in transitions:
        if tr.after == engaged and since is None:
            since = tr.t_s
        elif tr.before == engaged and tr.after != engaged and since is not None:
            out.append((since, tr.t_s))
            since = None
    if since is not None and end_s > since:
        out.append((since, end_s))
    return out


def _percentile(values: list[float], q: float) -> float | None:
    import numpy as np

    return round(float(np.percentile(values, q)), 3) if values else None


def log_facts(contents: LogContents) -> dict[str, Any]:
    """Channels, duration, engagement, command counts and solve times of a log."""
    from cinepilot.recorder import channels as ch

    by_channel = contents.by_channel
    times = [t for records in by_channel.values() for t, _ in records]
    start = min(times) if times else None
    end = max(times) if times else None
    events = contents.channel(ch.EVENTS)
    status = contents.channel(ch.STATUS)
    transitions = engagement_transitions(events, status)
    intervals = engaged_intervals(transitions, end if end is not None else 0.0)
    script_start = contents.script_start_s()
    stops = [float(e.get("stamp_s", t)) for t, e in events if e.get("kind") == "stop"]
    stop = stops[0] if stops else None
    # Engaged fraction of the flown script, as ``cinepilot sim`` counts it: status samples.
    window_end = stop if stop is not None else (end if end is not None else 0.0)
    window = [s for t, s in status if script_start is not None and script_start <= t <= window_end]
    plans = [p for _, p in contents.channel(ch.PLAN)]
    solve_ms = [float(p["solve_time_s"]) * 1e3 for p in plans if p.get("solve_time_s") is not None]
    return {
        "channels": {name: len(records) for name, records in sorted(by_channel.items())},
        "messages": len(times),
        "start_s": None if start is None else round(start, 3),
        "end_s": None if end is None else round(end, 3),
        "duration_s": 0.0 if start is None or end is None else round(end - start, 3),
        "script_start_s": None if script_start is None else round(script_start, 3),
        "stop_s": None if stop is None else round(stop, 3),
        "clean_exit": any(e.get("kind") == "exit" for _, e in events),
        "engagement": {
            "transitions": [{**asdict(tr), "t_s": round(tr.t_s, 3)} for tr in transitions],
            "engaged_intervals_s": [[round(a, 3), round(b, 3)] for a, b in intervals],
            "engaged_s": round(sum(b - a for a, b in intervals), 3),
            "engaged_fraction": (
                round(sum(1 for s in window if s.get("engaged")) / len(window), 4)
                if window
                else 0.0
            ),
            "final_state": transitions[-1].after
            if transitions
            else (str(status[-1][1].get("state")) if status else None),
        },
        "events": [
            {
                "t_s": round(float(e.get("stamp_s", t)), 3),
                "kind": e.get("kind"),
                "text": e.get("text"),
            }
            for t, e in events
        ],
        "commands": {
            "setpoints": len(contents.channel(ch.COMMANDS_SETPOINT)),
            "gimbal": len(contents.channel(ch.COMMANDS_GIMBAL)),
            "lens": len(contents.channel(ch.COMMANDS_LENS)),
        },
        "plans": {
            "count": len(plans),
            "kinds": dict(Counter(str(p.get("kind")) for p in plans)),
            "failures": sum(1 for p in plans if not p.get("success", True)),
            "solve_p50_ms": _percentile(solve_ms, 50),
            "solve_p99_ms": _percentile(solve_ms, 99),
            "solve_max_ms": round(max(solve_ms), 3) if solve_ms else None,
        },
    }


def min_target_distance_m(contents: LogContents, scene: Any) -> float | None:
    """Closest the vehicle came to any target's true position while cinepilot flew it
    (airborne in the guided mode; the autopilot's own landing afterwards is not ours) [m]."""
    import numpy as np

    from cinepilot.recorder import channels as ch

    dmin = math.inf
    for _t, vs in contents.channel(ch.VEHICLE_STATE):
        if not vs.get("airborne") or vs.get("mode") != "guided" or vs.get("stamp_s") is None:
            continue
        pos = np.array(vs["position_ned_m"], dtype=float)
        for truth in scene.truth(float(vs["stamp_s"])).values():
            dmin = min(dmin, float(np.linalg.norm(pos - truth.position_ned_m)))
    return round(dmin, 3) if math.isfinite(dmin) else None


# ----------------------------------------------------------------- metrics, plots, frames
def resolve_config_path(log: Path, config_arg: str | None) -> Path:
    """The config the log was flown with: ``-c``, else the sim's copy beside it, else 'sim'."""
    from cinepilot.config.shipped import shipped_config_path

    if config_arg is None:
        beside = log.parent / "sim-config.toml"
        return beside if beside.exists() else shipped_config_path("sim")
    path = Path(config_arg)
    return path if path.exists() else shipped_config_path(config_arg)


def sequence_results(
    flight: FlightLog, config: CinepilotConfig, flown_s: float
) -> dict[str, dict[str, Any]]:
    """Metrics of every sequence the flight reached, script time.

    A sequence flown to its end is scored as ``evaluate`` scores it; one the flight stopped
    in (the duration ran out, or the log ends in a crash) is scored over what was flown and
    marked ``complete: false``: its numbers are not comparable with a whole sequence's.
    """
    from cinepilot.evaluation.metrics import sequence_metrics

    camera = config.camera_model()
    out: dict[str, dict[str, Any]] = {}
    for seq in config.shot_script().sequences:
        end = seq.end_s if math.isfinite(seq.end_s) else seq.start_s + OPEN_SEQUENCE_S
        complete = end <= flown_s + 1e-6
        stop = end if complete else min(end, flown_s)
        if not any(seq.start_s <= t.t_s < stop for t in flight.ticks):
            continue
        metrics = sequence_metrics(flight, camera, seq.start_s, stop).as_dict()
        out[seq.name] = {**metrics, "complete": complete,
                         "window_s": [round(seq.start_s, 3), round(stop, 3)]}  # fmt: skip
    return out


def write_plots(
    flight: FlightLog, config: CinepilotConfig, sequences: dict[str, dict[str, Any]], out: Path
) -> list[Path]:
    """The paper's plot of each sequence reached (chosen by its name, as ``sim`` does)."""
    from cinepilot.evaluation import plots
    from cinepilot.tools.evaluate import LEAD_IN_S

    camera = config.camera_model()
    files: list[Path] = []
    if not flight.ticks:
        return files
    first = flight.ticks[0].t_s
    for seq in config.shot_script().sequences:
        result = sequences.get(seq.name)
        if result is None:
            continue
        start, end = result["window_s"]
        # from_log's t_start_s is the first plan's daemon-clock stamp, the ticks are script
        # time; the plots start their window at t_start_s, so give it the lead-in in script
        # time, as ``evaluate``'s flights have.
        log = replace(flight, t_start_s=max(first, start - LEAD_IN_S))
        path = out / f"{seq.name}.png"
        if seq.name.startswith("seq3"):
            files.append(plots.plot_depth_of_field(log, None, camera, start, end, path))
        elif seq.name.startswith("seq5"):
            files.append(plots.plot_composition(log, None, camera, start, end, path))
        elif seq.name.startswith("seq2"):
            files.append(plots.plot_relative_pose(log, None, start, end, path))
    return files


def write_timeline(facts: dict[str, Any], contents: LogContents, out: Path) -> Path:
    """Engagement state and solve time over the flight, daemon clock."""
    import matplotlib

    matplotlib.use("Agg")  # files only: never a display, even where one exists
    import matplotlib.pyplot as plt

    from cinepilot.recorder import channels as ch

    states = ["passive", "ready", "holding", "engaged"]
    fig, axes = plt.subplots(2, 1, figsize=(11, 4.8), sharex=True)
    ax = axes[0]
    status = contents.channel(ch.STATUS)
    levels = []
    for _t, s in status:
        state = str(s.get("state", "engaged" if s.get("engaged") else "passive"))
        if state not in states:
            states.append(state)
        levels.append(states.index(state))
    ax.step([t for t, _ in status], levels, where="post", label="status (2 Hz)")
    for tr in facts["engagement"]["transitions"]:
        ax.axvline(tr["t_s"], color="0.6", linestyle=":", linewidth=0.8)
    ax.set_yticks(range(len(states)), states)
    ax.set_title("Engagement (dotted: transitions from /events)")
    ax = axes[1]
    plans = [(t, p) for t, p in contents.channel(ch.PLAN) if p.get("solve_time_s") is not None]
    ax.plot([float(p["stamp_s"]) for _, p in plans],
            [float(p["solve_time_s"]) * 1e3 for _, p in plans], ".", markersize=3,
            label="solve time")  # fmt: skip
    p99 = facts["plans"]["solve_p99_ms"]
    if p99 is not None:
        ax.axhline(p99, color="tab:red", linestyle="--", linewidth=0.8, label=f"p99 {p99:.1f} ms")
    ax.set_xlabel("daemon time [s]")
    ax.set_ylabel("ms")
    ax.legend(fontsize=7)
    ax.set_title("MPC solve time per plan")
    fig.tight_layout()
    path = out / "timeline.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_frames(flight: FlightLog, config: CinepilotConfig, seed: int, out: Path) -> Path | None:
    """A contact sheet of what the true camera saw at a few ticks over the flight."""
    from cinepilot.evaluation.frames import render_tick
    from cinepilot.evaluation.offline import park_scene
    from sitl.renderer import contact_sheet, save_png

    if not flight.ticks:
        return None
    props = park_scene(config, seed).static_objects()
    picks = flight.ticks[:: max(1, len(flight.ticks) // FRAME_COUNT)][:FRAME_COUNT]
    images = [render_tick(config, tick, props) for tick in picks]
    path = out / "frames.png"
    save_png(contact_sheet(images, 2, [f"t = {t.t_s:.1f} s" for t in picks]), path)
    return path


def report(log: Path, config_path: Path, seed: int, out: Path, frames: bool) -> dict[str, Any]:
    """Everything ``cinepilot report`` prints, and the files it writes into ``out``."""
    from cinepilot.config.errors import ConfigError
    from cinepilot.config.loader import load_config
    from cinepilot.evaluation.from_log import flight_from_log, read_contents
    from cinepilot.recorder.reader import MCAP_MAGIC, LogFormatError
    from sitl.scene import Scene

    if not log.is_file():
        raise ReportError(f"{log}: no such flight log")
    try:
        config = load_config(config_path)
    except ConfigError as exc:
        raise ReportError(f"{config_path}: invalid config\n{exc}") from exc
    try:
        contents = read_contents(log)
    except LogFormatError as exc:
        raise ReportError(str(exc)) from exc
    with open(log, "rb") as f:
        # The recorder writes the footer and closing magic only at close: a crash leaves none.
        f.seek(max(0, log.stat().st_size - len(MCAP_MAGIC)))
        closed = f.read() == MCAP_MAGIC
    facts = log_facts(contents)
    scene = Scene("park", seed=seed)
    flight = flight_from_log(contents, config, scene)
    start = facts["script_start_s"]
    ends = [x for x in (facts["stop_s"], facts["end_s"]) if x is not None]
    flown_s = min(ends) - start if start is not None and ends else 0.0
    sequences = sequence_results(flight, config, flown_s)
    out.mkdir(parents=True, exist_ok=True)
    files = write_plots(flight, config, sequences, out)
    files.append(write_timeline(facts, contents, out))
    if frames:
        sheet = write_frames(flight, config, seed, out)
        if sheet is not None:
            files.append(sheet)
    result: dict[str, Any] = {
        "log": str(log),
        "closed": closed,
        "config": str(config_path),
        "seed": seed,
        "horizon": config.mpc_settings().horizon,
        **facts,
        "min_target_distance_m": min_target_distance_m(contents, scene),
        "ticks": len(flight.ticks),
        "flown_script_s": round(flown_s, 3),
        "sequences": sequences,
        "out": str(out),
        "files": [str(p) for p in files],
    }
    (out / "report.json").write_text(json.dumps(result, indent=2))
    return result


# ----------------------------------------------------------------------------- output
def _cell(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def print_table(result: dict[str, Any]) -> None:
    from cinepilot.tools.evaluate import COLUMNS

    print(f"log        {result['log']}  ({'closed' if result['closed'] else 'NOT closed: crash?'}"
          f", {result['messages']} messages, {result['duration_s']} s)")  # fmt: skip
    print(f"config     {result['config']}  (seed {result['seed']}, N = {result['horizon']})")
    print("channels   " + ", ".join(f"{k} {v}" for k, v in result["channels"].items()))
    eng = result["engagement"]
    print(f"engaged    {eng['engaged_s']} s, {eng['engaged_fraction']:.1%} of the flown script; "
          f"final state {eng['final_state']}")  # fmt: skip
    for tr in eng["transitions"]:
        print(f"  {tr['t_s']:8.2f} s  {tr['before']} -> {tr['after']}: {tr['reason']}")
    c, p = result["commands"], result["plans"]
    print(f"commands   setpoints {c['setpoints']}, gimbal {c['gimbal']}, lens {c['lens']}")
    print(f"plans      {p['count']} {p['kinds']}, failures {p['failures']}, solve p50 "
          f"{_cell(p['solve_p50_ms'])} ms, p99 {_cell(p['solve_p99_ms'])} ms, max "
          f"{_cell(p['solve_max_ms'])} ms")  # fmt: skip
    print(f"min target distance {_cell(result['min_target_distance_m'])} m; "
          f"script flown {result['flown_script_s']} s")  # fmt: skip
    if result["sequences"]:
        print("sequence             " + " ".join(f"{h:>8s}" for _, h in COLUMNS))
        for name, m in result["sequences"].items():
            label = name if m["complete"] else f"{name}*"
            print(f"{label[:20]:20s} " + " ".join(f"{_cell(m[k]):>8s}" for k, _ in COLUMNS))
        if not all(m["complete"] for m in result["sequences"].values()):
            print("* not flown to its end: scored over the part flown")
    print(f"plots and frames in {result['out']}")


def run(args: argparse.Namespace) -> int:
    log: Path = args.log
    out = args.out if args.out is not None else log.parent / f"{log.stem}-report"
    try:
        config_path = resolve_config_path(log, args.config)
        result = report(log, config_path, args.seed, out, not args.no_frames)
    except (ReportError, FileNotFoundError) as exc:
        print(f"cinepilot report: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        print_table(result)
    return 0
