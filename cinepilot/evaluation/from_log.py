"""A flight log (MCAP) turned into the same ticks, metrics and plots as ``evaluate``.

The log holds what the daemon saw: the vehicle and gimbal telemetry, the lens state, the
plans and their solve times. The ground truth of the targets comes from the scene, which
is deterministic in the simulator (a real flight has no truth: only the estimates).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cinepilot.config.model import CinepilotConfig
from cinepilot.core.geometry import camera_rotation
from cinepilot.evaluation.offline import FlightLog, TickRecord, _truth_predictions
from cinepilot.recorder import channels as ch
from cinepilot.recorder.reader import read_flight
from cinepilot.shots.references import horizon_reference
from sitl.scene import Scene


@dataclass
class LogContents:
    by_channel: dict[str, list[tuple[float, dict[str, Any]]]]

    def channel(self, name: str) -> list[tuple[float, dict[str, Any]]]:
        return self.by_channel.get(name, [])

    def script_start_s(self) -> float | None:
        for _, e in self.channel(ch.EVENTS):
            if e.get("kind") == "shot" and str(e.get("text", "")).endswith("starts"):
                return float(e["stamp_s"])
        return None


def read_contents(path: Path) -> LogContents:
    out: dict[str, list[tuple[float, dict[str, Any]]]] = {}
    for channel, stamp_s, payload in read_flight(path):
        out.setdefault(channel, []).append((stamp_s, payload))
    for records in out.values():
        records.sort(key=lambda r: r[0])
    return LogContents(out)


def _nearest(records: list[tuple[float, dict[str, Any]]], t: float) -> dict[str, Any] | None:
    if not records:
        return None
    stamps = [r[0] for r in records]
    i = bisect.bisect_left(stamps, t)
    best = min((j for j in (i - 1, i) if 0 <= j < len(records)), key=lambda j: abs(stamps[j] - t))
    return records[best][1]


def flight_from_log(
    contents: LogContents, config: CinepilotConfig, scene: Scene, controller: str = "cinempc"
) -> FlightLog:
    """Ticks at every logged plan: the vehicle and lens then, the truth, the true references."""
    camera = config.camera_model()
    script = config.shot_script()
    start = contents.script_start_s()
    plans = contents.channel(ch.PLAN)
    states = contents.channel(ch.VEHICLE_STATE)
    lenses = contents.channel(ch.INPUTS_LENS)
    # Ticks are in script time (seconds since the script started), as evaluate's are.
    first = float(plans[0][1]["stamp_s"]) if plans else 0.0
    last = float(plans[-1][1]["stamp_s"]) if plans else 0.0
    origin = start if start is not None else first
    log = FlightLog(controller=controller, t_start_s=max(first - origin, 0.0),  # type: ignore[arg-type]
                    t_end_s=max(last - origin, 0.0))  # fmt: skip
    if start is None:
        return log
    for _, plan in plans:
        t = float(plan["stamp_s"])
        vs = _nearest(states, t)
        lens = _nearest(lenses, t)
        if vs is None or lens is None or vs.get("camera_rpy_rad") is None or t < start:
            continue
        _roll, pitch, yaw = vs["camera_rpy_rad"]
        rot = camera_rotation(0.0, float(pitch), float(yaw))
        pos = np.array(vs["position_ned_m"], dtype=float)
        truth = scene.truth(t)
        true_ref = horizon_reference(
            script, script_start_s=start, step_times_s=[t],
            predictions=_truth_predictions(truth, t), camera_position_ned_m=pos, camera=camera,
            focal_length_mm=float(lens["focal_length_mm"]),
        ).steps[0]  # fmt: skip
        solve = plan.get("solve_time_s")
        log.ticks.append(
            TickRecord(
                t_s=t - start,  # script time, as evaluate's ticks
                camera_ned_m=pos,
                camera_rotation=rot,
                focal_length_mm=float(lens["focal_length_mm"]),
                focus_distance_m=float(lens["focus_distance_m"]),
                f_number=float(lens["f_number"]),
                truth=truth,
                estimates_ned_m={},
                raw_ned_m={},
                true_reference=true_ref,
                solve_ms=None if solve is None else float(solve) * 1e3,
                failed=not bool(plan.get("success", True)),
                inputs=np.zeros(9),
            )
        )
        if not plan.get("success", True):
            log.solve_failures += 1
    return log
