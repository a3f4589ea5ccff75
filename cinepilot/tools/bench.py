"""``cinepilot bench``: solve-time distribution of the MPC, default solver against Ipopt.

A seeded closed loop shaped like the paper's sequences 3 and 5 (two people walking and
turning; depth-of-field, composition and relative-pose terms active) is flown once per
horizon with the default solver to record the problems (state snapshot + references).
Every solver then solves exactly those problems in order, warm-started from its own
previous solution, as it would in flight. Reported per run: p50/p99/max solve time
(ms), mean iterations, success rate; and the Ipopt / default ratio of the median.
Timings are wall-clock on a shared machine: read them as a distribution and a ratio
measured in the same run, never as an absolute guarantee.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cinepilot.control.plan import Plan
    from cinepilot.control.references import HorizonReference
    from cinepilot.control.settings import LensLimits, MpcSettings, SafetyLimits

HORIZONS = (5, 20)
#: (solver, variant) of every run, side by side on the same problems. "interpreted":
#: CasADi's virtual machine; "compiled": the cached C library (the daemon's default);
#: "rti": compiled, real-time iteration. Ipopt runs interpreted, as the paper's authors ran it.
VARIANTS: tuple[tuple[str, str], ...] = (
    ("fatrop", "interpreted"),
    ("fatrop", "compiled"),
    ("fatrop", "rti"),
    ("ipopt", "interpreted"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--quick", action="store_true", help="60 solves per run instead of 300 (smoke test)"
    )
    parser.add_argument("--seed", type=int, default=7, help="seed of the closed loop")
    parser.add_argument(
        "--horizons", default=",".join(map(str, HORIZONS)), help="comma-separated horizons"
    )
    parser.add_argument(
        "--daemon",
        action="store_true",
        help="instead: the daemon in cinepilot sim (setpoint jitter, latency, CPU, RSS, its "
        "solve times against this bench's default entry run just before and after)",
    )
    parser.add_argument(
        "--autopilot",
        choices=("ardupilot", "px4", "ardupilot-sitl", "px4-sitl"),
        default=None,
        help="with --daemon: the vehicle cinepilot sim flies (default: the mock ArduPilot; "
        "*-sitl: the firmware, see cinepilot sim --help)",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=30.0,
        help="with --daemon: seconds of shot script to fly (default 30)",
    )


@dataclass(frozen=True)
class Problem:
    now_s: float
    state: np.ndarray
    reference: HorizonReference
    #: A recorded problem (control/data/hard_problems.json) is solved on its own, from
    #: the previous plan the daemon had (None: an engagement); a seeded one continues
    #: the closed loop from the solver's own previous solution.
    recorded: bool = False
    warm_start: Plan | None = None
    label: str = ""
    #: The limits the daemon solved a recorded problem under (None: the bench's).
    safety: SafetyLimits | None = None
    lens: LensLimits | None = None


def hard_problems(horizon: int) -> list[Problem]:
    """The shipped problems recorded in `cinepilot sim` where solves were slow or
    failed (engagement, sequence transitions, targets turning), at this horizon."""
    from cinepilot.control.problems import shipped_hard_problems

    return [
        Problem(p.now_s, p.state, p.reference, True, p.warm_start, p.label, p.safety, p.lens)
        for p in shipped_hard_problems(horizon)
    ]


def _walker(
    t_s: float,
    start: np.ndarray,
    speed_m_s: float,
    heading0: float,
    turn_at_s: float,
    turn_rad: float,
    turn_rate_rad_s: float = 0.6,
) -> tuple[np.ndarray, float]:
    """Position (NED, m) and heading of a person walking straight, then turning smoothly."""
    if t_s <= turn_at_s:
        h = heading0
        p = start + speed_m_s * t_s * np.array([math.cos(h), math.sin(h), 0.0])
        return p, h
    p_turn = start + speed_m_s * turn_at_s * np.array([math.cos(heading0), math.sin(heading0), 0.0])
    dt_turn = abs(turn_rad) / turn_rate_rad_s
    tau = t_s - turn_at_s
    sign = math.copysign(1.0, turn_rad)
    # Arc of radius v/omega, then straight on along the new heading.
    r = speed_m_s / turn_rate_rad_s
    arc = min(tau, dt_turn)
    h = heading0 + sign * turn_rate_rad_s * arc
    left = heading0 + sign * math.pi / 2
    centre = p_turn + r * np.array([math.cos(left), math.sin(left), 0.0])
    p = centre + r * np.array(
        [math.cos(h - sign * math.pi / 2), math.sin(h - sign * math.pi / 2), 0.0]
    )
    p = p + speed_m_s * max(tau - dt_turn, 0.0) * np.array([math.cos(h), math.sin(h), 0.0])
    return p, h


def scene_at(t_s: float) -> dict[str, tuple[np.ndarray, float]]:
    """The bench's two people: a man and a woman walking side by side, then turning."""
    return {
        "man": _walker(t_s, np.array([8.0, 0.0, 0.0]), 1.0, 0.0, 12.0, math.pi / 2),
        "woman": _walker(t_s, np.array([9.0, 1.5, 0.0]), 1.0, 0.0, 14.0, math.pi / 2),
    }


NOSE = np.array([0.1, 0.0, -1.65])
KNEES = np.array([0.05, 0.0, -0.5])


def reference_for(
    sequence: int,
    x: np.ndarray,
    now_s: float,
    horizon: int,
    dt_s: float,
    rng: np.random.Generator,
    noise_m: float = 0.04,
) -> HorizonReference:
    """Horizon references of a seq.3-like (focus on the man) or seq.5-like (cowboy) shot,
    built from noisy target observations at ``now_s`` extrapolated at constant velocity."""
    from cinepilot.control.references import (
        FocusReference,
        HorizonReference,
        PointReference,
        StepReference,
        TargetReference,
    )
    from cinepilot.core.geometry import desired_camera_rotation, heading_rotation

    now = scene_at(now_s)
    before = scene_at(now_s - 0.3)
    observed = {}
    for name, (p, h) in now.items():
        p_meas = p + rng.normal(0.0, noise_m, 3)
        v_est = (p - before[name][0]) / 0.3
        observed[name] = (p_meas, v_est, h + rng.normal(0.0, 0.01))
    steps = []
    for k in range(1, horizon + 1):
        tau = k * dt_s
        pos = {n: o[0] + o[1] * tau for n, o in observed.items()}
        head = {n: o[2] for n, o in observed.items()}
        d_man = float(np.linalg.norm(pos["man"] - x[0:3]))
        targets = []
        points = []
        for n in ("man", "woman"):
            r_t = heading_rotation(head[n])
            w_rot = (5000.0 if n == "man" else 0.0) if sequence == 3 else 2500.0
            targets.append(
                TargetReference(
                    n,
                    pos[n],
                    5.0,
                    1.0 if n == "man" else 0.0,
                    desired_camera_rotation(head[n], math.pi, -0.15),
                    w_rot,
                )
            )
            nose = pos[n] + r_t @ NOSE
            knees = pos[n] + r_t @ KNEES
            if sequence == 3 and n == "man":
                points.append(PointReference(n, "nose", nose, (480.0, 200.0), 1.0))
            if sequence == 5 and n == "woman":
                points.append(PointReference(n, "nose", nose, (640.0, 180.0), 2.0))
                points.append(PointReference(n, "knees", knees, (640.0, 360.0), 2.0))
            if sequence == 5 and n == "man":
                points.append(PointReference(n, "nose", nose, (320.0, 180.0), 2.0))
        if sequence == 3:
            focus = FocusReference(d_man - 2.5, d_man + 1.0, 50.0, 50.0)
        else:
            d_w = float(np.linalg.norm(pos["woman"] - x[0:3]))
            focus = FocusReference(min(d_man, d_w) - 1.0, max(d_man, d_w) + 1.0, 10.0, 10.0)
        steps.append(StepReference(tuple(targets), tuple(points), focus))
    return HorizonReference(tuple(steps), shot_name=f"seq{sequence}")


def initial_state() -> np.ndarray:
    from cinepilot.core import model
    from cinepilot.core.geometry import look_at

    cam = np.array([2.0, -2.0, -3.0])
    rot = look_at(cam, np.array([8.0, 0.5, -1.2]))
    return model.DroneState(cam, np.zeros(3), rot, 35.0, 6.0, 4.0).to_vector()


def record_problems(horizon: int, n_solves: int, seed: int) -> list[Problem]:
    """Fly the closed loop with the default solver and keep every problem it solved."""
    from cinepilot.control.mpc import CineMpc
    from cinepilot.control.plan import SolveFailure
    from cinepilot.control.settings import MpcSettings
    from cinepilot.core import model
    from cinepilot.core.camera import CameraModel

    settings = MpcSettings(horizon=horizon, time_budget_s=5.0, rescue_solver=None)
    mpc = CineMpc(settings, CameraModel())
    rng = np.random.default_rng(seed)
    x = initial_state()
    plan = None
    problems: list[Problem] = []
    half = n_solves // 2
    for i in range(n_solves):
        # Two shots, each flown from the same start as its own closed loop: the shot
        # script blends between sequences, so an abrupt switch is not a bench problem.
        if i == half:
            x = initial_state()
            plan = None
            mpc = CineMpc(settings, CameraModel())
        seq = 3 if i < half else 5
        now = (i if i < half else i - half) * settings.dt_s
        ref = reference_for(seq, x, now, horizon, settings.dt_s, rng)
        problems.append(Problem(now, x.copy(), ref))
        result = mpc.solve(x, ref, now, plan)
        plan = result.fallback if isinstance(result, SolveFailure) else result
        # The plant: the model plus disturbances (wind, imperfect tracking).
        x = plan.states[1].copy()
        x[model.P] += rng.normal(0.0, 0.02, 3)
        x[model.V] += rng.normal(0.0, 0.05, 3)
        x = model.renormalise(x)
    return problems


def variant_settings(solver: str, variant: str, horizon: int) -> MpcSettings:
    """The settings of one bench run: the daemon's defaults (its rescue solver included)
    but for what the run varies, with a long budget (the bench measures the time a solve
    takes, not whether it fits). Ipopt runs alone, as the paper's authors ran it."""
    from cinepilot.control.settings import MpcSettings

    d = MpcSettings()
    return replace(
        d,
        horizon=horizon,
        time_budget_s=5.0,
        solver=solver,  # type: ignore[arg-type]
        rescue_solver=d.rescue_solver if solver != d.rescue_solver else None,
        # fatrop's limit is where it hands over to the rescue; Ipopt alone gets the
        # iterations it needs (150, the limit both had before the rescue existed).
        max_iterations=d.max_iterations if solver == d.solver else max(d.max_iterations, 150),
        compiled=variant != "interpreted",
        mode="rti" if variant == "rti" else "full",
    )


def is_default(solver: str, variant: str) -> bool:
    """Whether (solver, variant) is what the daemon runs with the default settings."""
    from cinepilot.control.settings import MpcSettings

    d = MpcSettings()
    if solver != d.solver:
        return False
    if d.mode == "rti":
        return variant == "rti"
    return variant == ("compiled" if d.compiled else "interpreted")


def run_solver(
    solver: str, horizon: int, problems: list[Problem], variant: str = "compiled"
) -> dict[str, object]:
    from cinepilot.control.mpc import CineMpc
    from cinepilot.control.plan import SolveFailure
    from cinepilot.core.camera import CameraModel

    settings = variant_settings(solver, variant, horizon)
    # As in the daemon: compiled variants compile the rescue too.
    compiled = variant != "interpreted"
    mpc = CineMpc(settings, CameraModel(), compile_rescue=compiled)
    # Recorded problems are solved under the daemon's limits (bounds only: same code).
    under: dict[tuple[object, object], CineMpc] = {}

    def solver_for(pr: Problem) -> CineMpc:
        key = (pr.safety, pr.lens)
        if key == (None, None):
            return mpc
        if key not in under:
            limits = replace(
                settings, safety=pr.safety or settings.safety, lens=pr.lens or settings.lens
            )
            under[key] = CineMpc(limits, CameraModel(), compile_rescue=compiled)
        return under[key]

    times, iters, hard_times = [], [], []
    ok = rescued = 0
    seeded = [pr for pr in problems if not pr.recorded]
    plan = None
    for i, pr in enumerate(problems):
        if pr.recorded:
            solver_mpc = solver_for(pr)
            solver_mpc.forget()
            result = solver_mpc.solve(pr.state, pr.reference, pr.now_s, pr.warm_start)
        else:
            if i == len(seeded) // 2:
                mpc.forget()
                plan = None
            result = mpc.solve(pr.state, pr.reference, pr.now_s, plan)
        stats = result.stats
        if stats is not None:
            times.append(stats.solve_time_s * 1e3)
            iters.append(stats.iterations)
            rescued += solver != "ipopt" and "ipopt" in stats.solver
            if pr.recorded:
                hard_times.append(stats.solve_time_s * 1e3)
        if isinstance(result, SolveFailure):
            if not pr.recorded:
                plan = result.fallback
        else:
            ok += 1
            if not pr.recorded:
                plan = result
    t = np.array(times) if times else np.array([math.nan])
    row: dict[str, object] = {
        "solver": solver,
        "variant": variant,
        "horizon": horizon,
        "solves": len(problems),
        "p50_ms": round(float(np.percentile(t, 50)), 3),
        "p99_ms": round(float(np.percentile(t, 99)), 3),
        "max_ms": round(float(np.max(t)), 3),
        "success_rate": round(ok / max(len(problems), 1), 4),
        "mean_iterations": round(float(np.mean(iters)) if iters else math.nan, 2),
        "hard_problems": len(hard_times),
        "hard_p99_ms": round(float(np.percentile(hard_times, 99)), 3) if hard_times else None,
        "rescue_rate": round(rescued / max(len(problems), 1), 4),
    }
    if is_default(solver, variant):
        row["default"] = True
    return row


def benchmark(
    horizons: tuple[int, ...], n_solves: int, seed: int, progress: bool = False
) -> dict[str, object]:
    runs: list[dict[str, object]] = []
    speedup: dict[str, float] = {}
    speedup_p99: dict[str, float] = {}
    for n in horizons:
        t0 = time.perf_counter()
        problems = record_problems(n, n_solves, seed)
        hard = hard_problems(n)
        problems += hard
        if progress:
            print(
                f"{len(problems) - len(hard)} seeded problems at N={n} in "
                f"{time.perf_counter() - t0:.1f} s, {len(hard)} recorded hard ones",
                file=sys.stderr,
            )
        by_variant = {}
        for solver, variant in VARIANTS:
            r = run_solver(solver, n, problems, variant)
            by_variant[(solver, variant)] = r
            runs.append(r)
            if progress:
                print(
                    f"  {solver:7s} {variant:11s} N={n:<3d} p50 {r['p50_ms']} ms  "
                    f"p99 {r['p99_ms']} ms  success {r['success_rate']}",
                    file=sys.stderr,
                )
        base = next(r for r in by_variant.values() if r.get("default"))
        ipopt = by_variant[("ipopt", "interpreted")]
        speedup[str(n)] = round(float(ipopt["p50_ms"]) / float(base["p50_ms"]), 2)  # type: ignore[arg-type]
        speedup_p99[str(n)] = round(float(ipopt["p99_ms"]) / float(base["p99_ms"]), 2)  # type: ignore[arg-type]
    return {
        "runs": runs,
        "speedup_vs_ipopt": speedup,
        "speedup_vs_ipopt_p99": speedup_p99,
        "seed": seed,
    }


def run(args: argparse.Namespace) -> int:
    if args.daemon:
        from cinepilot.tools.bench_daemon import run_daemon_bench

        return run_daemon_bench(args)
    horizons = tuple(int(h) for h in str(args.horizons).split(",") if h.strip())
    n_solves = 60 if args.quick else 300
    t0 = time.perf_counter()
    result = benchmark(horizons, n_solves, args.seed, progress=not args.json)
    result["wall_time_s"] = round(time.perf_counter() - t0, 1)
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"{'solver':8s} {'variant':12s} {'N':>3s} {'solves':>6s} {'p50 ms':>8s} {'p99 ms':>8s} "
        f"{'max ms':>8s} {'success':>8s} {'iters':>6s}"
    )
    for r in result["runs"]:  # type: ignore[attr-defined]
        mark = " (default)" if r.get("default") else ""
        print(
            f"{r['solver']:8s} {r['variant']:12s} {r['horizon']:>3d} {r['solves']:>6d} "
            f"{r['p50_ms']:>8.2f} {r['p99_ms']:>8.2f} {r['max_ms']:>8.2f} "
            f"{r['success_rate']:>8.3f} {r['mean_iterations']:>6.1f}{mark}"
        )
    for n, ratio in result["speedup_vs_ipopt"].items():  # type: ignore[attr-defined]
        print(f"interpreted Ipopt / default median solve time at N={n}: {ratio}x")
    print(f"wall time {result['wall_time_s']} s")
    return 0
