"""`cinepilot sim` end to end: separate processes over real loopback sockets, each backend
and each autopilot flavour; the outcome read from summary.json and the flight log.

The flights are flown by the session's ``sim_flights`` fixture (tests/conftest.py), two at
a time; each test here checks one of them."""

from __future__ import annotations

import json

import pytest

from cinepilot.recorder.reader import read_flight
from tests.conftest import SIM_FLIGHTS

pytestmark = pytest.mark.timeout(600)


@pytest.mark.parametrize(("backend", "autopilot"), SIM_FLIGHTS)
def test_sim_flies_the_shot(sim_flights, backend, autopilot):
    flight = sim_flights[(backend, autopilot)]
    out = flight.out
    assert flight.returncode == 0, flight.stdout[-3000:] + flight.stderr[-3000:]
    assert str(out) in flight.stdout  # the folder is named on screen
    summary = json.loads((out / "summary.json").read_text())
    assert summary["engaged_fraction"] > 0.9
    assert summary["setpoints_sent"] > 200  # 20 Hz over the shot
    assert summary["gimbal_commands_sent"] > 100
    assert summary["lens_commands_sent"] > 100
    assert summary["min_target_distance_m"] >= 2.0 - 0.2
    # The solver's CPU time is logged beside its wall time (one thread: never more).
    assert 0.0 < summary["solve_cpu_p99_ms"] <= summary["solve_p99_ms"] + 1.0
    seq2 = summary["sequences"]["seq2_high_angle"]
    assert seq2["focus_near_rmse_m"] < 1.0
    messages = list(read_flight(summary["flight_log"]))
    channels = {c for c, _, _ in messages}
    # What each tick waited for holds its solve (the solver process's own interval).
    timed = [
        p for c, _, p in messages
        if c == "/plan" and p.get("solve_time_s") is not None and "solve_wait_s" in p
    ]  # fmt: skip
    assert timed and all(p["solve_wait_s"] >= p["solve_time_s"] for p in timed)
    assert summary["solve_wait_p99_ms"] > 0.0
    assert {"/vehicle/state", "/plan", "/commands/setpoint", "/commands/gimbal",
            "/commands/lens", "/inputs/lens", "/status", "/events"} <= channels  # fmt: skip
