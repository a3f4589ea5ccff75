"""The MAVSDK vehicle link against the mock vehicle (PX4 flavour) over loopback UDP."""

from __future__ import annotations

import asyncio
import math
import socket
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path

import numpy as np
import pytest

from cinepilot.adapters.vehicle import (
    BackendUnavailableError,
    FlightMode,
    LinkSettings,
    NonFiniteValueError,
    SigningNotSupportedError,
    VehicleLink,
    open_vehicle_link,
)
from cinepilot.control.commands import GimbalCommand, VehicleSetpoint
from sitl import Flavour, MockVehicle, MonotonicClock, VehicleConfig
from sitl.vehicle import INSTANT_READINESS as INSTANT
from tests.test_vehicle_link import run as run_within
from tests.test_vehicle_link import steering, until

OWN = (1, 191)


def run(body: Callable[[], Awaitable[None]], timeout_s: float = 35.0) -> None:
    """The pymavlink tests' runner, with the time mavsdk_server takes to start."""
    run_within(body, timeout_s)


@asynccontextmanager
async def connected() -> AsyncIterator[tuple[MockVehicle, VehicleLink]]:
    # A free port is free only until someone binds it: the mock's own socket (bound while
    # the probe still holds the port, so never that one) or any other process's. When
    # mavsdk_server cannot bind it (seen once in CI: BIND_ERROR), another port is taken.
    for attempt in range(3):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = int(probe.getsockname()[1])
            vehicle = MockVehicle(
                VehicleConfig(flavour=Flavour.PX4, gcs_port=port, **INSTANT), MonotonicClock(2.0)
            )
        link = open_vehicle_link(
            "mavsdk",
            LinkSettings(
                connection=f"udpin://127.0.0.1:{port}", flavour="px4", allow_flight_commands=True
            ),
        )
        vehicle.start()
        try:
            await link.start()
        except BackendUnavailableError as exc:
            await link.close()
            await asyncio.to_thread(vehicle.stop)
            if "BIND_ERROR" in str(exc) and attempt < 2:
                continue
            raise
        break
    try:
        yield vehicle, link
    finally:
        await link.close()
        await asyncio.to_thread(vehicle.stop)


def setpoint(pos: tuple[float, float, float]) -> VehicleSetpoint:
    return VehicleSetpoint(0.0, np.array(pos), np.zeros(3), np.zeros(3), 0.0)


def test_signing_refused_by_the_mavsdk_backend(tmp_path: Path) -> None:
    key = tmp_path / "k"
    key.write_bytes(bytes(32))
    key.chmod(0o600)
    with pytest.raises(SigningNotSupportedError):
        open_vehicle_link(
            "mavsdk", LinkSettings(connection="udpin://127.0.0.1:1", signing_key_file=key)
        )


@pytest.mark.timeout(60)
def test_mavsdk_link_telemetry_offboard_gimbal_camera_and_heartbeat_loss() -> None:
    async def body() -> None:
        async with connected() as (vehicle, link):
            t = await link.wait_for(
                lambda t: (
                    t.heartbeat_s is not None
                    and t.local_position is not None
                    and t.attitude is not None
                    and t.home is not None
                    and t.global_position is not None
                ),
                10.0,
            )
            assert link.link_alive and t.flight_mode is FlightMode.MANUAL

            # Non-finite values never reach MAVSDK.
            with pytest.raises(NonFiniteValueError):
                await link.send_setpoint(setpoint((math.nan, 0.0, -2.0)))
            with pytest.raises(NonFiniteValueError):
                await link.set_gimbal(GimbalCommand(0.0, 0.0, math.inf, 0.0, 0.0))
            assert vehicle.state.counters.setpoints == 0

            # Camera: focal length and metres as raw commands, acks surfaced.
            camera = await link.set_camera_zoom_focus(60.0, 6.0)
            assert camera.accepted, (camera.zoom.describe(), camera.focus.describe())

            # Arm, stream setpoints (MAVSDK repeats them), then OFFBOARD, then fly.
            assert (await link.arm()).accepted
            await link.wait_for(lambda t: t.armed, 5.0)
            goal = (1.0, 2.0, -3.0)
            await link.send_setpoint(setpoint(goal))
            await until(lambda: vehicle.state.counters.setpoints >= 30, 10.0, "stream")
            started = await link.set_guided_mode()
            assert started.accepted, started.describe()
            await link.wait_for(lambda t: t.flight_mode is FlightMode.GUIDED, 5.0)
            await until(
                lambda: math.dist(vehicle.state.position_ned_m, goal) < 0.3, 20.0, "position"
            )

            # Gimbal: primary control, then angles (PX4 flavour).
            taken = await link.take_gimbal_control()
            assert taken.accepted, taken.describe()
            assert vehicle.state.gimbal_primary_control == OWN

            async with steering(link, GimbalCommand(0.0, -0.4, 0.3, 0.0, 0.0)):
                await until(
                    lambda: abs(vehicle.state.gimbal_pitch_rad + 0.4) < 0.03, 10.0, "gimbal"
                )
                await link.wait_for(
                    lambda t: t.gimbal is not None and abs(t.gimbal.pitch_rad + 0.4) < 0.05, 5.0
                )

            # Heartbeat loss is seen by the link's own timer, and recovery after.
            vehicle.drop_heartbeats(True)
            # Wait on the event asserted: the link's own loss timer (it notifies waiters);
            # an age past 1.5 s alone could be seen before that timer has fired.
            lost = await link.wait_for(lambda _t: link.counters.link_losses == 1, 5.0)
            assert lost.heartbeat_age_s >= 1.5 - 1e-3
            assert not link.link_alive and link.counters.link_losses == 1
            vehicle.drop_heartbeats(False)
            await link.wait_for(lambda t: t.heartbeat_age_s < 1.0, 5.0)
            assert link.link_alive

    run(body)
