"""``cinepilot sim``: the whole system on this machine, over real loopback sockets.

Three processes besides this one: the vehicle, the world (the scene's noisy tracks and
the simulated lens on Zenoh) and the daemon itself, ``cinepilot run``, unchanged, with the
simulator's config (which allows it to arm, take off and switch to the guided mode). It
flies the shot script, lands, and writes the flight log, the plots, rendered frames and
``summary.json`` into the folder it names.

The vehicle is the mock (``--autopilot ardupilot|px4``: MAVLink over UDP on 127.0.0.1) or
the real firmware (``--autopilot ardupilot-sitl|px4-sitl``: ArduCopter SITL on TCP, PX4
SITL with SIH on UDP, both on loopback), started from ``--firmware DIR`` or
``$CINEPILOT_ARDUPILOT_SITL`` / ``$CINEPILOT_PX4_SITL`` (a folder with the firmware's
``start.sh``). The people wait on their marks until the daemon's shot script starts
("action"), so the shot is the same however long the firmware takes to get ready.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

FAULTS = ("heartbeat_loss", "pilot_takeover", "disarm", "packet_loss", "target_stale",
          "bad_payloads", "lens_silence", "flood")  # fmt: skip
_VEHICLE_FAULTS = {"heartbeat_loss", "pilot_takeover", "disarm", "packet_loss"}
AUTOPILOTS = ("ardupilot", "px4", "ardupilot-sitl", "px4-sitl")
FIRMWARE_ENV = {"ardupilot-sitl": "CINEPILOT_ARDUPILOT_SITL", "px4-sitl": "CINEPILOT_PX4_SITL"}
_SCRIPT_STARTS = re.compile(r"^\[cinepilot\s+([-\d.]+)\] shot: script .* starts$")


class SimError(RuntimeError):
    """The simulated system could not be set up (firmware missing, no free instance)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=45.0, help="seconds of shot script")
    parser.add_argument("--out", type=Path, default=None, help="output folder")
    parser.add_argument("--backend", choices=("pymavlink", "mavsdk"), default=None)
    parser.add_argument("--autopilot", choices=AUTOPILOTS, default=None,
                        help="the mock's flavour, or the real firmware (*-sitl)")  # fmt: skip
    parser.add_argument("--firmware", type=Path, default=None,
                        help="folder of the firmware's start.sh (with --autopilot *-sitl); "
                        f"default ${FIRMWARE_ENV['ardupilot-sitl']} / "
                        f"${FIRMWARE_ENV['px4-sitl']}")  # fmt: skip
    parser.add_argument("--baseline", action="store_true", help="fly the paper's baseline")
    parser.add_argument("--inject", action="append", default=[], metavar="FAULT@T",
                        help="inject a fault T s into the shot: " + ", ".join(FAULTS))  # fmt: skip
    parser.add_argument("-c", "--config", default="sim", help="config file or shipped name")
    parser.add_argument("--seed", type=int, default=0, help="seed of the scene's noise")
    parser.add_argument("--no-frames", action="store_true", help="skip the rendered frames")
    parser.add_argument("--console", metavar="HOST:PORT", default=None,
                        help="also serve cinepilot console there, e.g. 127.0.0.1:8765")  # fmt: skip


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _sim_config_text(text: str, connection: str, zenoh_port: int, backend: str | None,
                     autopilot: str | None, system_id: int | None = None,
                     drag_1_s: float | None = None) -> str:  # fmt: skip
    """The sim config with this run's loopback links (and backend, autopilot and the
    airframe's drag if given)."""
    text = re.sub(r'(?m)^connection\s*=\s*"[^"]*"', f'connection = "{connection}"', text,
                  count=1)  # fmt: skip
    if system_id is not None:
        for key in ("target_system_id", "system_id"):
            text = re.sub(rf"(?m)^{key}\s*=\s*\d+", f"{key} = {system_id}", text, count=1)
    text = re.sub(r"(?m)^listen\s*=\s*\[[^\]]*\]", f'listen = ["tcp/127.0.0.1:{zenoh_port}"]',
                  text, count=1)  # fmt: skip
    if backend:
        text = re.sub(r'(?m)^backend\s*=\s*"(pymavlink|mavsdk)"', f'backend = "{backend}"', text,
                      count=1)  # fmt: skip
    if autopilot:
        text = re.sub(r'(?m)^autopilot\s*=\s*"[^"]*"', f'autopilot = "{autopilot}"', text, count=1)
    if drag_1_s is not None:
        line = f"drag_1_s = {drag_1_s!r}  # the SITL airframe's (cinepilot sim)"
        if re.search(r"(?m)^drag_1_s\s*=", text):
            text = re.sub(r"(?m)^drag_1_s\s*=.*$", line, text, count=1)
        else:  # beside the autopilot, in [vehicle]
            text = re.sub(r'(?m)^(autopilot\s*=\s*"[^"]*".*)$', rf"\1\n{line}", text, count=1)
    return text


def _parse_faults(specs: list[str]) -> list[tuple[str, float]]:
    out = []
    for spec in specs:
        kind, _, at = spec.partition("@")
        if kind not in FAULTS or not at:
            raise SystemExit(f"cinepilot sim: --inject {spec!r}: use FAULT@SECONDS, FAULT in "
                             f"{', '.join(FAULTS)}")  # fmt: skip
        out.append((kind, float(at)))
    return out


def run(args: argparse.Namespace) -> int:
    from cinepilot.adapters.zenoh_session import free_tcp_port
    from cinepilot.config.loader import load_config, tomllib
    from cinepilot.config.shipped import shipped_config_path
    from sitl import firmware as fw
    from sitl import physics

    faults = _parse_faults(args.inject)
    real = args.autopilot in ("ardupilot-sitl", "px4-sitl")
    flavour = args.autopilot.removesuffix("-sitl") if args.autopilot else None
    if real and any(kind in _VEHICLE_FAULTS for kind, _ in faults):
        raise SystemExit(f"cinepilot sim: --inject {', '.join(sorted(_VEHICLE_FAULTS))} are "
                         "faults of the mock vehicle; the real firmware has none")  # fmt: skip
    folder = None
    if real:
        try:
            folder = fw.find_firmware(str(flavour), args.firmware)
        except fw.FirmwareError as exc:
            print(f"cinepilot sim: {exc}", file=sys.stderr)
            return 2
    out = args.out or Path("cinepilot-runs") / f"sim-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    print(f"cinepilot sim: writing into {out}", flush=True)
    src = Path(args.config) if Path(args.config).exists() else shipped_config_path(args.config)
    firmware: fw.FirmwareProcess | None = None
    procs: list[subprocess.Popen[bytes]] = []
    logs = []
    try:
        if folder is not None:
            print(f"cinepilot sim: starting the {flavour} firmware from {folder}", flush=True)
            firmware = fw.start_firmware(str(flavour), folder, out / "firmware")
            connection, system_id = firmware.connection, firmware.system_id
            print(f"cinepilot sim: firmware pid {firmware.pid}, instance {firmware.instance}, "
                  f"{connection}, log {firmware.log_path}", flush=True)  # fmt: skip
        else:
            udp_port = _free_udp_port()
            connection, system_id = f"udpin:127.0.0.1:{udp_port}", None
        # Picked after the firmware's start (seconds): the shorter the time between the
        # pick and the daemon's listening, the less another process can take the port.
        zenoh_port = free_tcp_port()
        cfg_path = out / "sim-config.toml"
        # PX4 SITL's airframe drags (SIH), and so does the mock's PX4 copter, its model;
        # ArduPilot SITL's and the mock's ArduPilot copter track their setpoints within
        # 0.05 m without help.
        text = src.read_text()
        flown = flavour or str(tomllib.loads(text).get("vehicle", {}).get("autopilot", ""))
        drag = None
        if flown == "px4":
            drag = fw.PX4_SIH_DRAG_1_S if real else physics.PX4_SIH_COPTER.drag_1_s
        cfg_path.write_text(_sim_config_text(text, connection, zenoh_port, args.backend,
                                             flavour, system_id, drag))  # fmt: skip
        config = load_config(cfg_path)
        epoch = time.time()
        py = sys.executable
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        world_cmd = [py, "-m", "sitl.run", "world", "--zenoh-port", str(zenoh_port),
                     "--epoch-s", repr(epoch), "--prefix", config.key_prefix(),
                     "--seed", str(args.seed), "--wait-for-action"]  # fmt: skip
        vehicle_cmd = None
        if firmware is None:
            vehicle_cmd = [py, "-m", "sitl.run", "vehicle", "--flavour", config.vehicle.autopilot,
                           "--gcs-port", str(udp_port), "--epoch-s", repr(epoch),
                           "--wait-for-action"]  # fmt: skip
        for kind, at in faults:
            target = vehicle_cmd if kind in _VEHICLE_FAULTS else world_cmd
            assert target is not None
            target += ["--inject", f"{kind}@{at}"]
        daemon_cmd = [py, "-m", "cinepilot", "run", "-c", str(cfg_path), "--epoch-s",
                      repr(epoch), "--duration-s", str(args.duration), "--autostart",
                      "--land-at-end", "--log-dir", str(out)]  # fmt: skip
        if args.baseline:
            daemon_cmd.append("--baseline")
        named = [("daemon", daemon_cmd), ("world", world_cmd)]
        if vehicle_cmd is not None:
            named.insert(0, ("vehicle", vehicle_cmd))
        actors: list[subprocess.Popen[bytes]] = []
        daemon: subprocess.Popen[bytes] | None = None
        for name, cmd in named:
            log = open(out / f"{name}.log", "wb")  # noqa: SIM115 - closed in finally
            logs.append(log)
            stdin = subprocess.PIPE if name != "daemon" else subprocess.DEVNULL
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                    stdin=stdin)  # fmt: skip
            procs.append(proc)
            if name == "daemon":
                daemon = proc
            else:
                actors.append(proc)
        assert daemon is not None
        if args.console:
            from cinepilot.tools.console import start_beside_sim

            procs.append(start_beside_sim(args.console, cfg_path, out, env, logs))
        # Setup (readiness, arming, takeoff) takes as long as the vehicle needs: bounded by
        # the config's arming wait, then the script and the landing.
        limit_s = config.vehicle.arming_wait_s + args.duration + 240.0
        _follow(out / "daemon.log", daemon, limit_s, actors)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        for log in logs:
            log.close()
        if firmware is not None:
            firmware.stop()
    action = _action_time(out / "world.log")
    summary = summarise(out, config, args.seed, faults, not args.no_frames, args.baseline, action)
    summary["autopilot"] = args.autopilot or config.vehicle.autopilot
    if firmware is not None:
        summary["firmware"] = str(firmware.folder)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps({k: v for k, v in summary.items() if k != "sequences"}, indent=2))
    from cinepilot.tools.terminal import sequence_table

    print(sequence_table(summary.get("sequences", {})))
    print(f"cinepilot sim: done; flight log, plots, frames and summary.json in {out}")
    return 0 if daemon.returncode == 0 else 1


def _action_time(world_log: Path) -> float:
    """When the world started the scene (the daemon's script start), from its log."""
    if world_log.exists():
        for line in world_log.read_text(errors="replace").splitlines():
            m = re.match(r"^sitl world: action at ([-\d.]+) s$", line)
            if m:
                return float(m.group(1))
    return math.inf


_TAIL_LINES = 30


def _follow(path: Path, proc: subprocess.Popen[bytes], timeout_s: float,
            actors: list[subprocess.Popen[bytes]]) -> None:  # fmt: skip
    """Echo the daemon's progress lines until it exits; tell the actors "action".

    When the daemon's shot script starts, ``action T`` (the daemon's clock) goes to the
    world and the mock vehicle: the people start walking and faults are timed from T.
    """
    from cinepilot.tools.terminal import ProgressEcho

    echo = ProgressEcho()
    # The daemon's last lines that are not events (a traceback).
    other: collections.deque[str] = collections.deque(maxlen=_TAIL_LINES)
    deadline = time.monotonic() + timeout_s
    pos = 0
    while True:
        done = proc.poll() is not None
        if path.exists():
            with open(path, "rb") as f:
                f.seek(pos)
                chunk = f.read()
                pos += len(chunk)
            for line in chunk.decode(errors="replace").splitlines():
                # Its events, and what `cinepilot run` says when it cannot start or stop
                # cleanly (a link or Zenoh that would not open): never a silent exit.
                if line.startswith(("[cinepilot", "cinepilot run:")):
                    echo.line(line)
                elif line.strip():
                    other.append(line)
                m = _SCRIPT_STARTS.match(line)
                if m:
                    for actor in actors:
                        if actor.stdin is not None and actor.poll() is None:
                            with contextlib.suppress(BrokenPipeError, OSError):
                                actor.stdin.write(f"action {m.group(1)}\n".encode())
                                actor.stdin.flush()
        if done:
            if proc.returncode != 0 and other:
                echo.line(f"daemon exited with code {proc.returncode}; the end of its log:")
                for line in other:
                    echo.line("  " + line)
            echo.close()
            return
        if time.monotonic() > deadline:
            echo.close()
            proc.send_signal(signal.SIGTERM)
            return
        # Wait on the daemon's exit, waking every half second to echo its progress.
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=0.5)


def summarise(out: Path, config: Any, seed: int, faults: list[tuple[str, float]],
              frames: bool, baseline: bool, action_s: float = 0.0) -> dict[str, Any]:  # fmt: skip
    import numpy as np

    from cinepilot.evaluation.from_log import flight_from_log, read_contents
    from cinepilot.evaluation.metrics import sequence_metrics
    from cinepilot.evaluation.motion import motion_metrics
    from cinepilot.recorder import channels as ch
    from sitl.scene import Scene

    logs = sorted(
        p for p in out.glob("flight-*.mcap") if re.fullmatch(r"flight-[\d-]+\.mcap", p.name)
    )
    if not logs:
        return {"error": "no flight log written"}
    contents = read_contents(logs[-1])
    status = contents.channel(ch.STATUS)
    start = contents.script_start_s()
    stops = [t for t, e in contents.channel(ch.EVENTS) if e.get("kind") == "stop"]
    stop = stops[0] if stops else math.inf
    window = [s for t, s in status if start is not None and start <= t <= stop]
    engaged = sum(1 for s in window if s.get("engaged")) / len(window) if window else 0.0
    plans = [p for _, p in contents.channel(ch.PLAN)]
    # Solve times of the plans solved while the script ran (before and after it the daemon
    # solves too, from the ground or a landing, and none of those plans is flown); failures
    # below count every plan.
    flown = [p for t, p in contents.channel(ch.PLAN) if start is not None and start <= t <= stop]
    solve_ms = [p["solve_time_s"] * 1e3 for p in flown if p.get("solve_time_s") is not None]
    # The solver's own CPU time (SolveStats.cpu_time_s): wall above it is time the solver
    # process waited for a CPU while another process ran.
    cpu_ms = [p["solve_cpu_s"] * 1e3 for p in flown if p.get("solve_cpu_s") is not None]
    # What the tick waited for: the solve, the pipe, a warm-up the request came during.
    wait_ms = [p["solve_wait_s"] * 1e3 for p in flown if p.get("solve_wait_s") is not None]
    scene = Scene(scenario="park", seed=seed)
    scene.set_action(action_s)
    dmin = float("inf")
    for _t, vs in contents.channel(ch.VEHICLE_STATE):
        # What cinepilot flew: the guided mode (not the autopilot's own landing after it).
        if not vs.get("airborne") or vs.get("mode") != "guided":
            continue
        pos = np.array(vs["position_ned_m"])
        for truth in scene.truth(float(vs["stamp_s"])).values():
            dmin = min(dmin, float(np.linalg.norm(pos - truth.position_ned_m)))
    flight = flight_from_log(contents, config, scene, "baseline" if baseline else "cinempc")
    safety = config.mpc_settings().safety
    motion = motion_metrics(
        contents.channel(ch.VEHICLE_STATE), contents.channel(ch.COMMANDS_SETPOINT), start,
        stop, safety.acceleration_box_m_s2, (safety.altitude_m.low, safety.altitude_m.high),
        safety.geofence_radius_m, drag_1_s=config.vehicle.drag_1_s,
    )  # fmt: skip
    events = contents.channel(ch.EVENTS)
    engaged_at = [
        float(e["stamp_s"]) for _, e in events
        if e.get("kind") == "engagement" and "-> engaged" in str(e.get("text"))
    ]  # fmt: skip
    holds = sum(1 for _, e in events if "no fresh plan" in str(e.get("text", "")))
    camera = config.camera_model()
    sequences = {}
    flown_s = (stop - start) if start is not None else 0.0
    for seq in config.shot_script().sequences:
        end = seq.end_s if np.isfinite(seq.end_s) else seq.start_s + 15.0
        # Only sequences flown to their end are scored (their second half is the metric).
        if end <= flown_s + 1e-6:
            sequences[seq.name] = sequence_metrics(flight, camera, seq.start_s, end).as_dict()
    files = _plots_and_frames(out, config, flight, sequences, frames, seed)
    return {
        "engaged_fraction": round(engaged, 4),
        "setpoints_sent": len(contents.channel(ch.COMMANDS_SETPOINT)),
        "gimbal_commands_sent": len(contents.channel(ch.COMMANDS_GIMBAL)),
        "lens_commands_sent": len(contents.channel(ch.COMMANDS_LENS)),
        "solve_p99_ms": round(float(np.percentile(solve_ms, 99)), 2) if solve_ms else None,
        "solve_p50_ms": round(float(np.percentile(solve_ms, 50)), 2) if solve_ms else None,
        "solve_cpu_p99_ms": round(float(np.percentile(cpu_ms, 99)), 2) if cpu_ms else None,
        "solve_wait_p99_ms": round(float(np.percentile(wait_ms, 99)), 2) if wait_ms else None,
        "solve_failures": sum(1 for p in plans if not p.get("success", True)),
        "min_target_distance_m": round(dmin, 3) if np.isfinite(dmin) else None,
        # The daemon's clock: seconds from the run's start (the firmware's boot) to engaged.
        "first_engaged_s": round(engaged_at[0], 2) if engaged_at else None,
        "no_fresh_plan_holds": holds,
        "accel_at_limit_fraction": motion.get("accel_at_limit_fraction"),
        "accel_rms_m_s2": motion.get("accel_rms_m_s2"),
        "jerk_rms_m_s3": motion.get("jerk_rms_m_s3"),
        "vehicle": motion,
        "faults_injected": [f"{k}@{t}" for k, t in faults],
        "seed": seed,
        "flight_log": str(logs[-1]),
        "files": files,
        "sequences": sequences,
    }


def _plots_and_frames(out: Path, config: Any, flight: Any, sequences: dict[str, Any],
                      frames: bool, seed: int) -> list[str]:  # fmt: skip
    """The paper's plots for the sequences flown, and a contact sheet of what the camera saw."""
    from cinepilot.evaluation import plots
    from cinepilot.evaluation.frames import render_tick
    from cinepilot.evaluation.offline import park_scene
    from sitl.renderer import contact_sheet, save_png

    files: list[str] = []
    if not flight.ticks:
        return files
    camera = config.camera_model()
    for seq in config.shot_script().sequences:
        if seq.name not in sequences:
            continue
        if seq.name.startswith("seq3"):
            path = plots.plot_depth_of_field(flight, None, camera, seq.start_s, seq.end_s,
                                             out / f"{seq.name}.png")  # fmt: skip
            files.append(str(path))
        elif seq.name.startswith("seq5"):
            files.append(str(plots.plot_composition(flight, None, camera, seq.start_s, seq.end_s,
                                                    out / f"{seq.name}.png")))  # fmt: skip
        elif seq.name.startswith("seq2"):
            files.append(str(plots.plot_relative_pose(flight, None, seq.start_s, seq.end_s,
                                                      out / f"{seq.name}.png")))  # fmt: skip
    if frames:
        props = park_scene(config, seed).static_objects()
        picks = flight.ticks[:: max(1, len(flight.ticks) // 8)][:8]
        images = [render_tick(config, tick, props) for tick in picks]
        sheet = out / "frames.png"
        save_png(contact_sheet(images, 2, [f"t = {t.t_s:.1f} s" for t in picks]), sheet)
        files.append(str(sheet))
    return files
