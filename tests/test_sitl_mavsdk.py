"""MAVSDK against the mock: it must look enough like PX4 for a real client library."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.logging import log_subscribe

from sitl import Flavour, MockVehicle, MonotonicClock, VehicleConfig
from sitl.vehicle import INSTANT_READINESS as INSTANT


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def wait_until(cond: Callable[[], bool], timeout_s: float) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not reached in time")
        await asyncio.sleep(0.02)


async def fly(vehicle: MockVehicle, port: int) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=10)
        assert system is not None
        telemetry = TelemetryAsync(system)
        action = ActionAsync(system)
        offboard = OffboardAsync(system)

        async for pv in telemetry.subscribe_position_velocity_ned():
            assert abs(pv.position.down_m) < 0.1  # on the ground at home
            break
        await action.arm()
        await wait_until(lambda: vehicle.state.armed, 5.0)
        goal = PositionNedYaw(1.0, 2.0, -3.0, 0.0)
        await offboard.set_position_ned(goal)
        # PX4 only accepts OFFBOARD after the stream has lasted a second.
        await wait_until(lambda: vehicle.state.counters.setpoints >= 30, 10.0)
        await offboard.start()
        async for pv in telemetry.subscribe_position_velocity_ned():
            p = pv.position
            if abs(p.north_m - 1.0) + abs(p.east_m - 2.0) + abs(p.down_m + 3.0) < 0.3:
                break
        assert vehicle.state.mode == "OFFBOARD"
        await offboard.stop()


@pytest.mark.timeout(60)
def test_mavsdk_connects_arms_and_flies_offboard() -> None:
    log_subscribe(lambda *args: True)  # keep MAVSDK's coloured logs out of the test output
    port = free_port()
    vehicle = MockVehicle(
        VehicleConfig(flavour=Flavour.PX4, gcs_port=port, **INSTANT), MonotonicClock(scale=2.0)
    )
    with vehicle:
        asyncio.run(asyncio.wait_for(fly(vehicle, port), timeout=45))
