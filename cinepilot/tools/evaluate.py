"""``cinepilot evaluate``: the paper's sequences, CineMPC against the baseline, offline.

The whole shot script is flown in one flight, as ``cinepilot sim`` flies it (from a hover
over home at the take-off altitude), by the daemon's own tick and command path in
simulated time (:mod:`cinepilot.evaluation.offline`), once with CineMPC and once with the
baseline (lens pinned at 35 mm, 5 m, f/4), seeded; ``--sequences`` are the ones reported.
``--each-alone`` flies each sequence on its own instead, from a few seconds into the one
before it. A plan takes effect when its solve finished (its measured time, so the flight
moves with the machine's speed: `-c paper` seq. 5 gave 27 and 57 px on the same code);
``--latency-ms`` fixes that delay instead, and the flight repeats. Prints a table, or one
JSON object with ``--json``, and writes the paper's plots and rendered frames into
``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

LEAD_IN_S = 6.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, default=None, help="folder for plots and frames")
    parser.add_argument("--sequences", default="2,3,5", help="paper sequence numbers, e.g. 2,3,5")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene's noise")
    parser.add_argument("-c", "--config", default="paper", help="config file or shipped name")
    parser.add_argument("--no-frames", action="store_true", help="skip the rendered frames")
    parser.add_argument("--each-alone", action="store_true",
                        help="fly each sequence on its own (from a hover in front of the "
                        "target) instead of the whole script in one flight")  # fmt: skip
    parser.add_argument("--latency-ms", type=_latency_ms, default=None, metavar="MS",
                        help="every plan takes effect MS after its snapshot instead of after "
                        "its measured solve time: the same flight on any machine, whatever "
                        "its speed (solves over the budget still fail)")  # fmt: skip


def _latency_ms(text: str) -> float:
    value = float(text)
    if not (math.isfinite(value) and 0.0 <= value <= 1000.0):
        raise argparse.ArgumentTypeError(f"latency must be 0-1000 ms, got {text}")
    return value


def default_out_dir(kind: str) -> Path:
    return Path("cinepilot-runs") / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def load(config_arg: str):  # type: ignore[no-untyped-def]
    from cinepilot.config.loader import load_config
    from cinepilot.config.shipped import shipped_config_path

    path = Path(config_arg)
    if not path.exists():
        path = shipped_config_path(config_arg)
    return load_config(path)


def evaluate(config: Any, numbers: list[int], seed: int, out: Path | None,
             frames: bool, progress: bool, each_alone: bool = False,
             latency_ms: float | None = None) -> dict[str, Any]:  # fmt: skip
    from cinepilot.evaluation import plots
    from cinepilot.evaluation.metrics import sequence_metrics
    from cinepilot.evaluation.offline import find_sequence, fly, script_window, sequence_window

    camera = config.camera_model()
    result: dict[str, Any] = {"sequences": {}, "files": []}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)

    def flown(t0: float, end: float, what: str) -> dict[str, Any]:
        logs = {}
        for controller in ("cinempc", "baseline"):
            tic = time.perf_counter()
            logs[controller] = fly(config, controller, t0, end, seed=seed,
                                   start="in_front" if each_alone else "takeoff",
                                   latency_s=latency)  # fmt: skip
            if progress:
                print(f"{what} {controller:8s} flown {t0:.0f}-{end:.0f} s in "
                      f"{time.perf_counter() - tic:.1f} s", file=sys.stderr)  # fmt: skip
        return logs

    latency = None if latency_ms is None else latency_ms / 1000.0
    whole = None if each_alone else flown(*script_window(config), "script")
    result["flown"] = (
        {"each_alone": True} if whole is None
        else {"each_alone": False, "t_start_s": whole["cinempc"].t_start_s,
              "t_end_s": whole["cinempc"].t_end_s}
    )  # fmt: skip
    result["flown"]["latency"] = "measured" if latency_ms is None else f"{latency_ms:g} ms"
    for number in numbers:
        start, end = sequence_window(config, find_sequence(config, number))
        logs = whole if whole is not None else flown(max(0.0, start - LEAD_IN_S), end,
                                                     f"seq{number}")  # fmt: skip
        result["sequences"][f"seq{number}"] = {
            c: sequence_metrics(log, camera, start, end).as_dict() for c, log in logs.items()
        }
        if out is None:
            continue
        cine, base = logs["cinempc"], logs["baseline"]
        if number == 3:
            result["files"].append(str(plots.plot_depth_of_field(
                cine, base, camera, start, end, out / "seq3_depth_of_field.png")))  # fmt: skip
        elif number == 5:
            result["files"].append(str(plots.plot_composition(
                cine, base, camera, start, end, out / "seq5_composition.png")))  # fmt: skip
        elif number == 2:
            result["files"].append(str(plots.plot_relative_pose(
                cine, base, start, end, out / "seq2_relative_pose.png")))  # fmt: skip
        if frames:
            from cinepilot.evaluation.frames import write_frames

            result["files"] += [str(p) for p in write_frames(config, cine, base, start, end, out,
                                                             f"seq{number}")]  # fmt: skip
    return result


COLUMNS = (
    ("focus_near_rmse_m", "near m"),
    ("focus_far_rmse_m", "far m"),
    ("image_rmse_px", "img px"),
    ("rotation_error_final", "rot fin"),
    ("distance_rmse_m", "dist m"),
    ("min_target_distance_m", "min d m"),
    ("track_rmse_m", "trk m"),
    ("raw_track_rmse_m", "raw m"),
    ("solve_p99_ms", "p99 ms"),
    ("solve_failures", "fails"),
)


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def run(args: argparse.Namespace) -> int:
    numbers = [int(s) for s in str(args.sequences).split(",") if s.strip()]
    config = load(args.config)
    out = args.out if args.out is not None else default_out_dir("evaluate")
    tic = time.perf_counter()
    result = evaluate(config, numbers, args.seed, out, not args.no_frames, not args.json,
                      args.each_alone, args.latency_ms)  # fmt: skip
    result["out"] = str(out)
    result["wall_time_s"] = round(time.perf_counter() - tic, 1)
    if args.json:
        print(json.dumps(result))
        return 0
    print("seq   controller " + " ".join(f"{h:>8s}" for _, h in COLUMNS))
    for seq, by in result["sequences"].items():
        for controller, m in by.items():
            print(
                f"{seq:5s} {controller:10s} " + " ".join(f"{_cell(m[k]):>8s}" for k, _ in COLUMNS)
            )
    print(f"plots and frames in {out}  ({result['wall_time_s']} s)")
    return 0
