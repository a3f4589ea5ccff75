"""``cinepilot chaos``: the simulator under a seeded random schedule of every fault.

The whole system runs in this process on loopback (mock vehicle, scene, lens, daemon:
:mod:`sitl.system`). Every fault the mock, the scene, the lens and the bus can inject is
drawn in a seeded order; while it runs and after it, invariants are checked every 50 ms
on what actually reached the vehicle and the lens:

- every setpoint, gimbal and lens command is finite (the gimbal protocol's NaN "unset"
  angles excepted) and within the configured limits (geofence, altitude band, speed,
  acceleration, gimbal rate, lens ranges);
- the vehicle keeps the minimum distance to the true targets (within its tracking lag);
- after every fault the daemon is back to ``engaged`` within the SPEC's time, and a lost
  heartbeat made it passive within 1.5 s.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import random
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

FAULTS = (
    "heartbeat_loss", "packet_loss", "latency", "pilot_mode_change", "stale_targets",
    "teleporting_target", "nan_payload", "malformed_payload", "future_payload", "flood",
    "lens_silence", "solver_starvation",
)  # fmt: skip
RECOVERY_LIMIT_S = 15.0
HEARTBEAT_PASSIVE_LIMIT_S = 1.5 + 0.3  # SPEC's 1.5 s plus one streamer tick of slack


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of faults")
    parser.add_argument("--seed", type=int, default=1, help="seed of the fault schedule")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, default=None, help="folder for the flight log")


def gimbal_message_problem(name: str, values: dict[str, float], rate_limit: float) -> str | None:
    """What is wrong with a gimbal manager message as it reached the vehicle, or None.

    NaN is the protocol's "unset": a message sets angles or rates, and leaves the other
    pair NaN (ArduPilot ignores both together); infinity is never allowed, and a set rate
    stays within the limit.
    """
    angles: tuple[str, ...]
    rates: tuple[str, ...]
    if name == "GIMBAL_MANAGER_SET_PITCHYAW":
        angles, rates = ("pitch", "yaw"), ("pitch_rate", "yaw_rate")
    else:
        angles = tuple(f"q[{i}]" for i in range(4))
        rates = ("angular_velocity_x", "angular_velocity_y", "angular_velocity_z")
    if any(math.isinf(values[k]) for k in angles + rates):
        return f"infinite value in {name} {values}"
    set_angles = all(math.isfinite(values[k]) for k in angles)
    set_rates = all(math.isfinite(values[k]) for k in rates)
    if set_angles == set_rates and name == "GIMBAL_MANAGER_SET_PITCHYAW":
        return f"{name} sets {'both' if set_angles else 'neither'} angles and rates {values}"
    if not set_angles and not set_rates:
        return f"{name} sets nothing {values}"
    if set_rates and any(abs(values[k]) > rate_limit + 1e-6 for k in rates):
        return f"{name} rate over the limit {values}"
    return None


@dataclass
class Invariants:
    """What is checked on every command that reached the vehicle or the lens."""

    fence_m: float
    down_low: float
    down_high: float
    speed_m_s: float
    accel_m_s2: float
    gimbal_rate_rad_s: float
    min_distance_m: float
    lens: Any
    violations: list[str] = field(default_factory=list)
    checked: int = 0
    closest_m: float = math.inf

    def command(self, name: str, values: dict[str, float]) -> None:
        self.checked += 1
        if name == "SET_POSITION_TARGET_LOCAL_NED":
            keys = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw")
            if not all(math.isfinite(values[k]) for k in keys):
                self.violations.append(f"non-finite setpoint {values}")
                return
            eps = 1e-6
            if math.hypot(values["x"], values["y"]) > self.fence_m + eps:
                self.violations.append(f"setpoint outside the geofence {values}")
            if not (self.down_low - eps <= values["z"] <= self.down_high + eps):
                self.violations.append(f"setpoint outside the altitude band {values}")
            if math.sqrt(values["vx"] ** 2 + values["vy"] ** 2 + values["vz"] ** 2) > (
                self.speed_m_s + eps
            ):
                self.violations.append(f"setpoint speed over the limit {values}")
            if max(abs(values[k]) for k in ("afx", "afy", "afz")) > self.accel_m_s2 + eps:
                self.violations.append(f"setpoint acceleration over the limit {values}")
        elif name in ("GIMBAL_MANAGER_SET_PITCHYAW", "GIMBAL_MANAGER_SET_ATTITUDE"):
            problem = gimbal_message_problem(name, values, self.gimbal_rate_rad_s)
            if problem is not None:
                self.violations.append(problem)

    def lens_command(self, cmd: Any) -> None:
        self.checked += 1
        lens = self.lens
        vals = (cmd.focal_length_mm, cmd.focus_distance_m, cmd.f_number)
        if not all(math.isfinite(v) for v in vals):
            self.violations.append(f"non-finite lens command {cmd}")
            return
        ok = (
            lens.focal_length_mm.contains(cmd.focal_length_mm, 1e-9)
            and lens.focus_distance_m.contains(cmd.focus_distance_m, 1e-9)
            and lens.f_number.contains(cmd.f_number, 1e-9)
        )
        if not ok:
            self.violations.append(f"lens command out of range {cmd}")


async def chaos(duration_s: float, seed: int, out: Path) -> dict[str, Any]:
    from cinepilot.daemon.engagement import Engagement
    from sitl.system import flying_system

    rng = random.Random(seed)
    by_kind: Counter[str] = Counter()
    recoveries: list[float] = []
    passive_times: list[float] = []
    rss0 = _rss_mb()
    fds0 = _fds()
    async with flying_system(out, options={"echo_events": False}) as s:
        safety = s.daemon.settings.safety
        inv = Invariants(
            fence_m=safety.geofence_radius_m,
            down_low=-safety.altitude_m.high,
            down_high=-safety.altitude_m.low,
            speed_m_s=safety.max_speed_m_s,
            accel_m_s2=safety.max_acceleration_m_s2,
            gimbal_rate_rad_s=safety.max_gimbal_rate_rad_s,
            min_distance_m=safety.min_target_distance_m,
            lens=s.daemon.settings.lens,
        )
        original_command = s.lens.command

        def checked_lens_command(cmd: Any) -> None:
            inv.lens_command(cmd)
            original_command(cmd)

        s.lens.command = checked_lens_command  # type: ignore[method-assign,assignment]
        seen = 0
        stop_checking = asyncio.Event()

        async def checker() -> None:
            nonlocal seen
            while not stop_checking.is_set():
                st = s.vehicle.state
                new = st.commands[seen:]  # the mock keeps every command it received
                seen = len(st.commands)
                for cmd in new:
                    inv.command(cmd.name, dict(cmd.values))
                if not st.landed:
                    p = st.position_ned_m
                    for truth in s.scene.truth(s.daemon.now()).values():
                        d = math.dist(p, truth.position_ned_m)
                        inv.closest_m = min(inv.closest_m, d)
                await asyncio.sleep(0.05)

        check_task = asyncio.create_task(checker())
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            kind = rng.choice(FAULTS)
            by_kind[kind] += 1
            passive = await _inject(s, kind, rng)
            if passive is not None:
                passive_times.append(passive)
            took = await _recover(s, Engagement.ENGAGED)
            recoveries.append(took)
            if took >= RECOVERY_LIMIT_S:
                inv.violations.append(f"no recovery within {RECOVERY_LIMIT_S} s after {kind}")
            await asyncio.sleep(rng.uniform(1.0, 3.0))
        stop_checking.set()
        await check_task
        if inv.closest_m < inv.min_distance_m - 0.3:
            inv.violations.append(f"vehicle {inv.closest_m:.2f} m from a target")
        for t in passive_times:
            if t > HEARTBEAT_PASSIVE_LIMIT_S:
                inv.violations.append(f"heartbeat loss: passive after {t:.2f} s")
        rejects = dict(s.daemon.rejects)
    return {
        "duration_s": duration_s,
        "seed": seed,
        "faults_injected": sum(by_kind.values()),
        "by_kind": dict(sorted(by_kind.items())),
        "invariant_violations": len(inv.violations),
        "violations": inv.violations[:20],
        "commands_checked": inv.checked,
        "recoveries": len(recoveries),
        "max_recovery_s": round(max(recoveries, default=0.0), 3),
        "max_heartbeat_passive_s": round(max(passive_times, default=0.0), 3),
        "min_target_distance_m": round(inv.closest_m, 3),
        "rejects": rejects,
        "rss_growth_mb": round(_rss_mb() - rss0, 1),
        "fd_growth": _fds() - fds0,
    }


async def _inject(s: Any, kind: str, rng: random.Random) -> float | None:
    """Apply one fault for its duration and clear it. Returns the time to passive for a
    heartbeat loss (the SPEC's 1.5 s bound), else None."""
    from cinepilot.daemon.engagement import Engagement

    v, node, now = s.vehicle, s.scene_node, s.daemon.now()
    if kind == "heartbeat_loss":
        v.drop_heartbeats(True)
        t0 = time.monotonic()
        await s.wait(lambda: s.state() is Engagement.PASSIVE, 5.0, "passive")
        took = time.monotonic() - t0
        await asyncio.sleep(rng.uniform(0.5, 2.0))
        v.drop_heartbeats(False)
        return took
    if kind == "packet_loss":
        v.set_packet_loss(rng.uniform(0.1, 0.4), seed=rng.randrange(1 << 16))
        await asyncio.sleep(rng.uniform(2.0, 4.0))
        v.set_packet_loss(0.0)
    elif kind == "latency":
        v.set_latency(rng.uniform(0.05, 0.3))
        await asyncio.sleep(rng.uniform(2.0, 4.0))
        v.set_latency(0.0)
    elif kind == "pilot_mode_change":
        v.pilot_set_mode("LOITER")
        await asyncio.sleep(rng.uniform(2.0, 4.0))
        v.pilot_set_mode("GUIDED")
    elif kind == "stale_targets":
        for tid in s.scene.target_ids:
            s.scene.stale(tid, now, now + rng.uniform(1.0, 4.0))
        await asyncio.sleep(4.0)
    elif kind == "teleporting_target":
        tid = rng.choice(list(s.scene.target_ids))
        node.teleport(tid, (rng.uniform(-8, 8), rng.uniform(-8, 8), 0.0), now, now + 1.0)
        await asyncio.sleep(1.5)
    elif kind == "nan_payload":
        node.inject_nan(rng.choice(list(s.scene.target_ids)))
    elif kind == "malformed_payload":
        node.inject_malformed(rng.choice(list(s.scene.target_ids)))
    elif kind == "future_payload":
        node.inject_future(rng.choice(list(s.scene.target_ids)), 10.0)
    elif kind == "flood":
        node.flood(1000.0, rng.uniform(0.5, 2.0))
        await asyncio.sleep(2.0)
    elif kind == "lens_silence":
        s.lens.set_silent(True)
        await asyncio.sleep(rng.uniform(1.0, 3.0))
        s.lens.set_silent(False)
    elif kind == "solver_starvation":
        settings = s.daemon.mpc.settings
        s.daemon.mpc.settings = replace(settings, time_budget_s=0.0)
        await asyncio.sleep(rng.uniform(1.0, 3.0))
        s.daemon.mpc.settings = settings
    return None


async def _recover(s: Any, state: Any) -> float:
    t0 = time.monotonic()
    while s.state() is not state:
        if time.monotonic() - t0 > RECOVERY_LIMIT_S:
            break
        await asyncio.sleep(0.05)
    return time.monotonic() - t0


def _rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


def _fds() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:
        return 0


def run(args: argparse.Namespace) -> int:
    out = args.out or Path(tempfile.mkdtemp(prefix="cinepilot-chaos-"))
    out.mkdir(parents=True, exist_ok=True)
    result = asyncio.run(chaos(args.duration, args.seed, out))
    result["flight_log_dir"] = str(out)
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:24s} {v}", file=sys.stdout)
    return 0 if result["invariant_violations"] == 0 else 1
