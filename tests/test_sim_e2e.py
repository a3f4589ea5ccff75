"""`cinepilot sim` end to end: separate processes over real loopback sockets, each backend
and each autopilot flavour; the outcome read from summary.json and the flight log."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cinepilot.recorder.mcap_log import read_flight

pytestmark = pytest.mark.timeout(300)


@pytest.mark.parametrize(
    ("backend", "autopilot"),
    [("pymavlink", "ardupilot"), ("pymavlink", "px4"), ("mavsdk", "px4"), ("mavsdk", "ardupilot")],
)
def test_sim_flies_the_shot(tmp_path, backend, autopilot):
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "cinepilot", "sim", "--duration", "16", "--no-frames",
         "--backend", backend, "--autopilot", autopilot, "--out", str(out)],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert str(out) in proc.stdout  # the folder is named on screen
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engaged_fraction"] > 0.9
    assert summary["setpoints_sent"] > 200  # 20 Hz over the shot
    assert summary["gimbal_commands_sent"] > 100
    assert summary["lens_commands_sent"] > 100
    assert summary["min_target_distance_m"] >= 2.0 - 0.2
    seq2 = summary["sequences"]["seq2_high_angle"]
    assert seq2["focus_near_rmse_m"] < 1.0
    channels = {c for c, _, _ in read_flight(summary["flight_log"])}
    assert {"/vehicle/state", "/plan", "/commands/setpoint", "/commands/gimbal",
            "/commands/lens", "/inputs/lens", "/status", "/events"} <= channels  # fmt: skip
