"""Every fault of SPEC section 4, injected into the running system, asserted from outside.

Each test flies the real daemon against the mock vehicle and the simulated world over
loopback, injects one fault through a hook, and checks what reaches the mock (setpoint
counters, its command log) and the daemon's engagement state. Bounds are the SPEC's
(1.5 s for a lost heartbeat, one cycle after the mode change is reported), with the
heartbeat period of the autopilot added where the daemon can only learn from it.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import replace

import numpy as np
import pytest

from cinepilot.daemon.engagement import Engagement
from cinepilot.recorder.reader import read_flight
from cinepilot.tools.chaos import gimbal_message_problem
from sitl.system import flying_system

pytestmark = pytest.mark.timeout(180)


def run(coro):  # type: ignore[no-untyped-def]
    return asyncio.run(coro)


def finite_commands(vehicle) -> bool:  # type: ignore[no-untyped-def]
    for cmd in vehicle.state.commands:
        if cmd.all_finite:
            continue
        # The gimbal protocol's "unset" is NaN: angles are sent, the rates left unset.
        name = cmd.name
        if name.startswith("GIMBAL_MANAGER_SET_") and (
            gimbal_message_problem(name, dict(cmd.values), math.inf) is None
        ):
            continue
        return False
    return True


def test_engaged_system_streams_every_command(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            n = await s.setpoints_over(2.0)
            assert n >= 30  # 20 Hz streaming
            g0 = s.vehicle.state.counters.gimbal_commands
            await asyncio.sleep(1.0)
            assert s.vehicle.state.counters.gimbal_commands - g0 >= 10
            assert s.lens_node.commands_accepted > 10
            assert finite_commands(s.vehicle)
            assert s.vehicle.state.gimbal_primary_control[1] == 191

    run(body())


def test_heartbeat_loss_goes_passive_within_1_5_s_and_resumes(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            s.vehicle.drop_heartbeats(True)
            took = await s.wait(lambda: s.state() is Engagement.PASSIVE, 5.0, "passive")
            assert took <= 1.5 + 0.3
            await asyncio.sleep(0.3)
            assert await s.setpoints_over(1.0) == 0
            s.vehicle.drop_heartbeats(False)
            await s.wait(lambda: s.state() is Engagement.ENGAGED, 10.0, "re-engaged")
            assert await s.setpoints_over(1.0) > 10

    run(body())


def test_pilot_takeover_stops_setpoints(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            s.vehicle.pilot_set_mode("LOITER")
            # The mode is learnt from the next HEARTBEAT (1 Hz), then one streamer cycle.
            took = await s.wait(lambda: s.state() is not Engagement.ENGAGED, 3.0, "disengage")
            assert took <= 1.0 + 0.1
            assert s.state() is Engagement.READY
            await asyncio.sleep(0.1)
            assert await s.setpoints_over(1.5) == 0
            assert s.vehicle.state.gimbal_primary_control[1] != 191  # gimbal released

    run(body())


def test_px4_enters_offboard_on_its_stream_and_stops_within_the_lockout(tmp_path):
    # The autopilot profile's rules: PX4 arms and takes off, then streams the hold setpoint
    # (READY) so that OFFBOARD is accepted; once the pilot leaves OFFBOARD, nothing streams
    # for the takeover lockout, so the stream cannot pull the vehicle back.
    async def body() -> None:
        async with flying_system(tmp_path, autopilot="px4") as s:
            assert await s.setpoints_over(1.0) > 10
            s.vehicle.pilot_set_mode("POSCTL")
            await s.wait(lambda: s.state() is Engagement.READY, 3.0, "ready after takeover")
            await asyncio.sleep(0.1)
            assert await s.setpoints_over(1.5) == 0

    run(body())


def test_disarm_stops_setpoints(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            s.vehicle.pilot_disarm()
            await s.wait(lambda: s.state() is Engagement.PASSIVE, 3.0, "passive")
            await asyncio.sleep(0.1)
            assert await s.setpoints_over(1.0) == 0

    run(body())


def test_stale_targets_coast_then_hold_then_resume(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            now = s.daemon.now()
            for tid in s.scene.target_ids:
                s.scene.stale(tid, now, now + 6.0)
            stale_after = s.daemon.config.to_tracker_settings().stale_after_s
            took = await s.wait(lambda: s.state() is Engagement.HOLDING, 10.0, "holding")
            assert took >= stale_after - 0.5  # coasted on the prediction first
            # Holding: setpoints keep coming, all at one position with zero velocity.
            await asyncio.sleep(0.5)
            held = s.vehicle.state.last_setpoint
            await asyncio.sleep(1.0)
            again = s.vehicle.state.last_setpoint
            assert held is not None and again is not None
            assert np.allclose(held.position_ned_m, again.position_ned_m)
            assert np.allclose(again.velocity_ned_m_s, 0.0)
            await s.wait(lambda: s.state() is Engagement.ENGAGED, 15.0, "re-engaged")

    run(body())


def test_bad_payloads_are_dropped_and_counted(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            s.scene_node.inject_malformed("man")
            s.scene_node.inject_nan("man")
            s.scene_node.inject_future("man", 5.0)
            s.scene_node.flood(1000.0, 1.0)
            await asyncio.sleep(2.0)
            rejects = s.daemon.rejects
            assert sum(rejects.values()) >= 3
            assert s.state() is Engagement.ENGAGED  # the loop never stopped
            assert await s.setpoints_over(1.0) > 10
            assert finite_commands(s.vehicle)

    run(body())


def test_lens_telemetry_lost_keeps_commanding_and_flags_it(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            s.lens.set_silent(True)
            await s.wait(lambda: s.daemon.state.lens_lost, 5.0, "lens flagged lost")
            before = s.lens_node.commands_accepted
            await asyncio.sleep(1.0)
            assert s.lens_node.commands_accepted - before > 10
            assert s.daemon.status().inputs.lens_lost is True
            s.lens.set_silent(False)
            await s.wait(lambda: not s.daemon.state.lens_lost, 5.0, "lens back")

    run(body())


def test_solver_out_of_time_flies_fallbacks_then_holds(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            # Starve the solver: every solve now has no time left.
            s.daemon.mpc.settings = replace(s.daemon.mpc.settings, time_budget_s=0.0)
            await s.wait(lambda: s.state() is Engagement.HOLDING, 5.0, "holding on fallbacks")
            assert s.daemon.planner.solve_failures > 0
            assert await s.setpoints_over(1.0) > 10
            assert finite_commands(s.vehicle)

    run(body())


def test_geofence_and_minimum_distance_hold_in_flight(tmp_path):
    def small_fence(text: str) -> str:
        return text.replace("geofence_radius_m = 60.0", "geofence_radius_m = 12.0")

    async def body() -> None:
        async with flying_system(tmp_path, extra=small_fence) as s:
            worst = 0.0
            closest = math.inf
            for _ in range(60):
                st = s.vehicle.state
                p = np.array(st.position_ned_m)
                worst = max(worst, float(np.hypot(p[0], p[1])))
                for truth in s.scene.truth(s.daemon.now()).values():
                    closest = min(closest, float(np.linalg.norm(p - truth.position_ned_m)))
                await asyncio.sleep(0.1)
            # Every setpoint that reached the vehicle is inside the fence (the clamp) ...
            sent = [dict(c.values) for c in s.vehicle.state.commands
                    if c.name == "SET_POSITION_TARGET_LOCAL_NED"]  # fmt: skip
            assert len(sent) > 50
            assert max(math.hypot(c["x"], c["y"]) for c in sent) <= 12.0 + 1e-6
            # ... and the vehicle itself stays within its tracking lag of it.
            assert worst <= 12.0 + 1.5
            assert closest >= 2.0 - 0.3

    run(body())


def test_sigterm_path_releases_the_gimbal_and_flushes_the_log(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            await asyncio.sleep(1.0)
            s.daemon.stop_event.set()  # what the SIGTERM handler does
            await s.wait(lambda: s.tasks[0].done(), 15.0, "daemon exit")
            assert s.tasks[0].result() == 0
            await asyncio.sleep(0.2)
            assert await s.setpoints_over(1.0) == 0
            assert s.vehicle.state.gimbal_primary_control[1] != 191
        logs = sorted(tmp_path.glob("flight-*.mcap"))
        channels = {c for c, _, _ in read_flight(logs[0])}
        assert {"/commands/setpoint", "/vehicle/state", "/plan", "/status", "/events"} <= channels

    run(body())
