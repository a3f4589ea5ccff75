"""Crash safety: SIGKILL the daemon mid-flight; the log is readable up to the kill, and a
restarted daemon comes up passive and re-engages only on fresh state in the guided mode."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import time

import pytest

from cinepilot.adapters.zenoh_session import free_tcp_port
from cinepilot.recorder.reader import read_flight
from sitl.system import free_udp_port, sim_config_text
from sitl.vehicle import Flavour, MockVehicle, VehicleConfig

pytestmark = pytest.mark.timeout(240)


def _start(cfg, log_dir, epoch, autostart):  # type: ignore[no-untyped-def]
    cmd = [sys.executable, "-m", "cinepilot", "run", "-c", str(cfg), "--log-dir", str(log_dir),
           "--epoch-s", repr(epoch)] + (["--autostart"] if autostart else [])  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _wait_line(proc, needle: str, timeout_s: float) -> list[str]:  # type: ignore[no-untyped-def]
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if needle in line:
            return lines
    raise AssertionError(f"{needle!r} not seen; output:\n{''.join(lines)[-3000:]}")


def test_sigkill_mid_flight_then_restart(tmp_path):
    udp, zport = free_udp_port(), free_tcp_port()
    cfg = tmp_path / "sim.toml"
    cfg.write_text(sim_config_text(udp, zport))
    epoch = time.time()
    world = subprocess.Popen(
        [sys.executable, "-m", "sitl.run", "world", "--zenoh-port", str(zport), "--epoch-s",
         repr(epoch)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    vehicle = MockVehicle(VehicleConfig(flavour=Flavour.ARDUPILOT, gcs_port=udp))
    vehicle.start()
    first_dir, second_dir = tmp_path / "first", tmp_path / "second"
    try:
        daemon = _start(cfg, first_dir, epoch, autostart=True)
        _wait_line(daemon, "-> engaged", 60.0)
        time.sleep(3.0)
        killed_at = time.time() - epoch
        os.kill(daemon.pid, signal.SIGKILL)
        daemon.wait(10)
        # The log of the killed run is readable up to at most 1 s before the kill.
        logs = sorted(first_dir.glob("flight-*.mcap"))
        stamps = [t for _, t, _ in read_flight(logs[0])]
        assert stamps and killed_at - max(stamps) <= 1.0
        # The vehicle holds in GUIDED on its own (setpoint timeout); a new daemon without
        # autostart comes up passive, then engages on fresh state in the guided mode.
        before = vehicle.state.counters.setpoints
        second = _start(cfg, second_dir, epoch, autostart=False)
        lines = _wait_line(second, "-> engaged", 60.0)
        assert "start: engagement passive" in "".join(lines)
        assert vehicle.state.mode == "GUIDED" and vehicle.state.armed
        asyncio.run(asyncio.sleep(1.0))
        assert vehicle.state.counters.setpoints > before
        second.send_signal(signal.SIGTERM)
        assert second.wait(20) == 0
    finally:
        for p in (world,):
            p.send_signal(signal.SIGTERM)
            p.wait(10)
        vehicle.stop()
