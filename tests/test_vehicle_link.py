"""The pymavlink vehicle link against the mock vehicle over real loopback UDP."""

from __future__ import annotations

import asyncio
import math
import os
import socket
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.adapters.mavlink_link import MavlinkLink
from cinepilot.adapters.vehicle import (
    AutopilotFlavour,
    CommandTimeoutError,
    FlightCommandsNotAllowedError,
    FlightMode,
    LandedState,
    LinkSettings,
    LinkSettingsError,
    NonFiniteValueError,
    SigningKeyFormatError,
    SigningKeyPermissionError,
    UnknownBackendError,
    VehicleLink,
    VehicleTelemetry,
    decode_flight_mode,
    euler_from_quaternion,
    load_signing_key,
    open_vehicle_link,
)
from cinepilot.control.commands import GimbalCommand, VehicleSetpoint
from sitl import Flavour, MockVehicle, MonotonicClock, VehicleConfig, px4_custom_mode
from sitl.vehicle import INSTANT_READINESS as INSTANT

SPEED_UP = 4.0
OWN = (1, 191)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run(body: Callable[[], Awaitable[None]], timeout_s: float = 30.0) -> None:
    async def main() -> None:
        await asyncio.wait_for(body(), timeout_s)

    asyncio.run(main())


async def until(cond: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Wait for a condition on the mock (another thread): no event to wait on there."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout_s
    while not cond():
        if loop.time() > deadline:
            raise AssertionError(f"{what} not reached within {timeout_s} s")
        await asyncio.sleep(0.02)


def settings_for(port: int, flavour: Flavour, **overrides: Any) -> LinkSettings:
    values: dict[str, Any] = {
        "connection": f"udpin:127.0.0.1:{port}",
        "flavour": flavour.value,
        "allow_flight_commands": True,
    }
    values.update(overrides)
    return LinkSettings(**values)


@asynccontextmanager
async def connected(
    flavour: Flavour, speed_up: float = SPEED_UP, **overrides: Any
) -> AsyncIterator[tuple[MockVehicle, VehicleLink]]:
    port = free_port()
    vehicle = MockVehicle(
        VehicleConfig(flavour=flavour, gcs_port=port, **INSTANT), MonotonicClock(speed_up)
    )
    link = open_vehicle_link("pymavlink", settings_for(port, flavour, **overrides))
    await link.start()  # bound before the vehicle's first packet
    vehicle.start()
    try:
        await link.wait_for(lambda t: t.heartbeat_s is not None, 5.0)
        yield vehicle, link
    finally:
        await link.close()
        await asyncio.to_thread(vehicle.stop)


@asynccontextmanager
async def repeating(send: Callable[[], Awaitable[object]], period_s: float) -> AsyncIterator[None]:
    """``send()`` every ``period_s`` (wall time) while the block runs."""

    async def loop() -> None:
        while True:
            await send()
            await asyncio.sleep(period_s)

    task = asyncio.create_task(loop())
    try:
        yield
    finally:
        task.cancel()
        with suppress(asyncio.CancelledError):
            await task


def streaming(
    link: VehicleLink, goal: Callable[[], VehicleSetpoint], period_s: float = 0.05
) -> AbstractAsyncContextManager[None]:
    """A companion computer's setpoint stream at ~20 Hz wall time."""
    return repeating(lambda: link.send_setpoint(goal()), period_s)


def steering(
    link: VehicleLink, command: GimbalCommand, period_s: float = 0.05
) -> AbstractAsyncContextManager[None]:
    """A companion computer's gimbal commands at ~20 Hz wall time."""
    return repeating(lambda: link.set_gimbal(command), period_s)


def setpoint(pos: tuple[float, float, float], yaw_rad: float = 0.0) -> VehicleSetpoint:
    return VehicleSetpoint(
        stamp_s=0.0,
        position_ned_m=np.array(pos),
        velocity_ned_m_s=np.zeros(3),
        acceleration_ned_m_s2=np.zeros(3),
        yaw_rad=yaw_rad,
    )


def near(vehicle: MockVehicle, pos: tuple[float, float, float], tol_m: float = 0.3) -> bool:
    return math.dist(vehicle.state.position_ned_m, pos) < tol_m


async def settled(link: VehicleLink) -> None:
    """Full telemetry, and every stream request of the link answered (or given up)."""
    await link.wait_for(full_telemetry, 10.0)
    assert isinstance(link, MavlinkLink)
    await until(lambda: len(link.stream_results) == 14, 10.0, "stream requests")


async def barrier(link: VehicleLink) -> None:
    """A command round trip: the mock has handled everything sent before it."""
    result = await link.command(mav.MAV_CMD_REQUEST_MESSAGE, (mav.MAVLINK_MSG_ID_HOME_POSITION,))
    assert result.accepted


def full_telemetry(t: VehicleTelemetry) -> bool:
    return (
        t.local_position is not None
        and t.attitude is not None
        and t.global_position is not None
        and t.home is not None
        and t.origin is not None
        and t.gimbal is not None
        and t.gimbal_manager is not None
        and t.gimbal_status is not None
        and t.camera is not None
        and t.camera_settings is not None
        and t.landed_state is not LandedState.UNDEFINED
    )


# ----------------------------------------------------------------------- pure parts
def test_flight_mode_decoding() -> None:
    ap, px4 = AutopilotFlavour.ARDUPILOT, AutopilotFlavour.PX4
    assert decode_flight_mode(ap, 4) is FlightMode.GUIDED
    assert decode_flight_mode(ap, 5) is FlightMode.HOLD
    assert decode_flight_mode(ap, 9) is FlightMode.LAND
    assert decode_flight_mode(ap, 0) is FlightMode.MANUAL
    assert decode_flight_mode(ap, 99) is FlightMode.OTHER
    assert decode_flight_mode(px4, px4_custom_mode(6)) is FlightMode.GUIDED
    assert px4_custom_mode(6) == 393216
    assert decode_flight_mode(px4, 50593792) is FlightMode.HOLD  # AUTO.LOITER
    assert decode_flight_mode(px4, px4_custom_mode(4, 2)) is FlightMode.TAKEOFF
    assert decode_flight_mode(px4, px4_custom_mode(4, 6)) is FlightMode.LAND
    assert decode_flight_mode(px4, px4_custom_mode(3)) is FlightMode.MANUAL


def test_settings_validation_and_backend_names() -> None:
    with pytest.raises(LinkSettingsError, match="flavour"):
        LinkSettings(connection="udpin:127.0.0.1:1", flavour="betaflight")
    with pytest.raises(LinkSettingsError, match="heartbeat_timeout_s"):
        LinkSettings(connection="udpin:127.0.0.1:1", heartbeat_timeout_s=math.nan)
    with pytest.raises(LinkSettingsError, match="target_system"):
        LinkSettings(connection="udpin:127.0.0.1:1", target_system=0)
    s = LinkSettings(connection="udpin:127.0.0.1:1", target_system=3)
    assert (s.own_system, s.source_component, s.heartbeat_timeout_s) == (3, 191, 1.5)
    with pytest.raises(UnknownBackendError, match="pymavlink, mavsdk"):
        open_vehicle_link("dronekit", s)
    assert isinstance(open_vehicle_link("pymavlink", s), MavlinkLink)


def test_signing_key_file_checks(tmp_path: Path) -> None:
    key = bytes(range(32))
    raw = tmp_path / "raw.key"
    raw.write_bytes(key)
    raw.chmod(0o644)
    with pytest.raises(SigningKeyPermissionError, match="chmod 600"):
        load_signing_key(raw)
    with pytest.raises(SigningKeyPermissionError):  # refused when the link is built
        open_vehicle_link(
            "pymavlink", LinkSettings(connection="udpin:127.0.0.1:1", signing_key_file=raw)
        )
    raw.chmod(0o600)
    assert load_signing_key(raw) == key
    hexed = tmp_path / "hex.key"
    hexed.write_text(key.hex() + "\n")
    hexed.chmod(0o400)
    assert load_signing_key(hexed) == key
    short = tmp_path / "short.key"
    short.write_bytes(b"0123456789")
    short.chmod(0o600)
    with pytest.raises(SigningKeyFormatError, match="32 raw bytes or 64 hex"):
        load_signing_key(short)


# ------------------------------------------------------------------------ telemetry
@pytest.mark.parametrize("flavour", [Flavour.ARDUPILOT, Flavour.PX4])
def test_telemetry_arrives_after_stream_requests(flavour: Flavour) -> None:
    async def body() -> None:
        async with connected(flavour) as (vehicle, link):
            await settled(link)
            t = link.telemetry
            assert link.link_alive
            assert t.autopilot is AutopilotFlavour(flavour.value)
            assert t.flight_mode is FlightMode.MANUAL  # STABILIZE / POSCTL at boot
            assert not t.armed and t.landed_state is LandedState.ON_GROUND
            assert t.local_position is not None and abs(t.local_position.position_ned_m[2]) < 0.1
            assert t.home is not None and t.home.latitude_deg == pytest.approx(47.397742)
            ap = flavour is Flavour.ARDUPILOT
            # ArduPilot's servo mount: device 1 of the autopilot, body-frame servo angles.
            device = 1 if ap else 154
            assert t.gimbal_manager is not None and t.gimbal_manager.gimbal_device_id == device
            assert t.gimbal is not None and t.gimbal.yaw_in_earth_frame is not ap
            assert t.gimbal.pitch_rad == pytest.approx(0.0, abs=1e-3)
            assert t.camera is not None and t.camera.component_id == 100
            assert t.camera.vendor_name == "cinepilot"
            assert {1, 100, 154} <= t.components
            # The streams were asked for by the link, from its own ids.
            requests = [
                c
                for c in vehicle.state.commands
                if c.name == f"COMMAND_LONG:{mav.MAV_CMD_SET_MESSAGE_INTERVAL}"
            ]
            assert requests and all((c.source_system, c.source_component) == OWN for c in requests)
            asked = {dict(c.values)["param1"] for c in requests}
            assert mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED in asked
            assert isinstance(link, MavlinkLink)
            # PX4 streams by default, so telemetry may beat the last request's ack.
            await until(lambda: len(link.stream_results) == 14, 5.0, "stream requests")
            results = link.stream_results
            gimbal_key = (
                mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
            )
            gimbal_result = results[gimbal_key]
            # ArduPilot's mount streams from the autopilot; PX4's gimbal from its component,
            # after the autopilot refused.
            assert gimbal_result is not None and gimbal_result.target_component == device
            # PX4 has no EKF_STATUS_REPORT (ArduPilot's): refused, as by the firmware.
            ekf_key = (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT)
            ekf = results.pop(ekf_key)
            assert ekf is not None and ekf.accepted is ap
            assert all(r is not None and r.accepted for r in results.values()), results
            assert vehicle.state.counters.heartbeats_sent > 0
            # Our own heartbeat reaches the vehicle's side as an onboard controller.
            assert link.counters.heartbeats_sent >= 1

    run(body)


def test_ardupilot_streams_nothing_before_the_link_asks() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (_vehicle, link):
            # The first heartbeat arrived; position only once the streams were requested.
            t = await link.wait_for(lambda t: t.local_position is not None, 5.0)
            assert isinstance(link, MavlinkLink)
            assert link.counters.stream_requests > 0
            assert t.heartbeat_s is not None

    run(body)


def test_heartbeat_loss_detected_then_link_recovers_and_rerequests() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (vehicle, link):
            await settled(link)
            requests_before = link.counters.stream_requests
            vehicle.drop_heartbeats(True)
            # Wait on the event asserted: the link's own loss timer firing (it notifies).
            lost = await link.wait_for(lambda _t: link.counters.link_losses == 1, 5.0)
            assert lost.heartbeat_age_s >= link.settings.heartbeat_timeout_s - 1e-3
            assert not link.link_alive
            # Detected by the link's own timer at the timeout, not long after it.
            assert lost.heartbeat_age_s < link.settings.heartbeat_timeout_s + 0.5
            assert link.counters.link_losses == 1
            # Other telemetry still flows: only the heartbeat decides liveness.
            assert lost.local_position is not None
            vehicle.drop_heartbeats(False)
            await link.wait_for(lambda t: t.heartbeat_age_s < 0.5, 5.0)
            assert link.link_alive
            await until(lambda: link.counters.stream_requests > requests_before, 5.0, "re-request")

    run(body)


# ----------------------------------------------------------------------- flying
def test_ardupilot_arm_guided_takeoff_and_setpoints_move_the_vehicle() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (vehicle, link):
            await settled(link)
            assert (await link.arm()).accepted
            await link.wait_for(lambda t: t.armed, 5.0)
            guided = await link.set_guided_mode()
            assert guided.accepted, guided.describe()
            await link.wait_for(lambda t: t.flight_mode is FlightMode.GUIDED, 5.0)
            assert (await link.takeoff(3.0)).accepted
            await link.wait_for(
                lambda t: (
                    t.local_position is not None and t.local_position.position_ned_m[2] < -2.8
                ),
                15.0,
            )
            goal = (2.0, 1.0, -4.0)
            async with streaming(link, lambda: setpoint(goal)):
                await until(lambda: near(vehicle, goal), 20.0, "setpoint position")
            last = vehicle.state.last_setpoint
            assert last is not None and last.position_ned_m == goal
            assert last.yaw_rate_rad_s is None and last.yaw_rad == 0.0  # yaw rate ignored
            assert last.accel_ned_m_s2 == (0.0, 0.0, 0.0)
            # Every setpoint sent arrives (the last may still be on its way: wait for it).
            await until(
                lambda: link.counters.setpoints_sent == vehicle.state.counters.setpoints,
                2.0,
                "every setpoint received",
            )
            t = link.telemetry
            assert t.local_position is not None
            assert math.dist(t.local_position.position_ned_m, goal) < 0.5
            assert t.landed_state is LandedState.IN_AIR
            assert (await link.land()).accepted
            await link.wait_for(lambda t: t.flight_mode is FlightMode.LAND, 5.0)

    run(body, 40.0)


def test_px4_offboard_accepted_only_after_streaming_setpoints() -> None:
    async def body() -> None:
        async with connected(Flavour.PX4) as (vehicle, link):
            await settled(link)
            assert (await link.arm()).accepted
            takeoff = await link.takeoff(3.0)
            assert takeoff.accepted, takeoff.describe()
            await link.wait_for(lambda t: t.flight_mode is FlightMode.HOLD and t.airborne, 20.0)
            refused = await link.set_guided_mode()
            assert not refused.accepted
            assert refused.result_name == "TEMPORARILY_REJECTED"
            goal = (1.0, -1.0, -3.5)
            async with streaming(link, lambda: setpoint(goal, yaw_rad=0.5)):
                await until(lambda: vehicle.state.counters.setpoints >= 10, 5.0, "stream")
                await asyncio.sleep(0.4)  # PX4 wants > 1 s (vehicle time) of stream
                accepted = await link.set_guided_mode()
                assert accepted.accepted, accepted.describe()
                await link.wait_for(lambda t: t.flight_mode is FlightMode.GUIDED, 5.0)
                await until(lambda: near(vehicle, goal), 20.0, "offboard position")
            assert vehicle.state.mode == "OFFBOARD"

    run(body, 40.0)


def test_flight_commands_refused_unless_allowed() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT, allow_flight_commands=False) as (vehicle, link):
            sent = link.counters.commands_sent
            for verb in (link.arm, link.disarm, link.set_guided_mode, link.land):
                with pytest.raises(FlightCommandsNotAllowedError):
                    await verb()
            with pytest.raises(FlightCommandsNotAllowedError):
                await link.takeoff(3.0)
            assert link.counters.commands_sent == sent
            assert not vehicle.state.armed

    run(body)


# ----------------------------------------------------------------------- gimbal
def _gimbal_log(vehicle: MockVehicle) -> list[dict[str, float]]:
    """The gimbal steering messages cinepilot sent (any kind: the test checks which)."""
    kinds = ("GIMBAL_MANAGER_SET_PITCHYAW", "GIMBAL_MANAGER_SET_ATTITUDE")
    return [
        dict(c.values)
        for c in vehicle.state.commands
        if c.name in kinds and (c.source_system, c.source_component) == OWN
    ]


@pytest.mark.parametrize("flavour", [Flavour.ARDUPILOT, Flavour.PX4])
def test_gimbal_control_and_pointing(flavour: Flavour) -> None:
    async def body() -> None:
        async with connected(flavour) as (vehicle, link):
            await settled(link)
            taken = await link.take_gimbal_control()
            assert taken.accepted, taken.describe()
            assert vehicle.state.gimbal_primary_control == OWN
            await link.wait_for(
                lambda t: t.gimbal_status is not None and t.gimbal_status.primary_control == OWN,
                5.0,
            )
            goal_pitch, goal_yaw = -0.5, 0.4  # earth frame; the vehicle faces north

            def on_goal(t: VehicleTelemetry) -> bool:
                g = t.gimbal
                return (
                    g is not None
                    and g.yaw_earth_rad is not None
                    and abs(g.pitch_rad - goal_pitch) < 0.03
                    and abs(g.yaw_earth_rad - goal_yaw) < 0.03
                )

            async def steer() -> None:
                while True:
                    await link.set_gimbal(GimbalCommand(0.0, goal_pitch, goal_yaw, 0.0, 0.0))
                    await asyncio.sleep(0.05)

            task = asyncio.create_task(steer())
            try:
                await link.wait_for(on_goal, 15.0)
                # ArduPilot's servo mount reports the angles it demands at once; the mock's
                # gimbal then slews there.
                await until(
                    lambda: abs(vehicle.state.gimbal_pitch_rad - goal_pitch) < 0.05,
                    5.0,
                    "the mock's gimbal at the goal",
                )
            finally:
                task.cancel()
                with suppress(asyncio.CancelledError):
                    await task
            state = vehicle.state
            assert state.gimbal_pitch_rad == pytest.approx(goal_pitch, abs=0.05)
            assert state.counters.gimbal_commands_ignored == 0
            # The last datagram may still be on its way to the mock's thread: wait for it.
            sent = link.counters.gimbal_commands_sent - 1  # minus the configure command
            for _ in range(40):
                if len(_gimbal_log(vehicle)) >= sent:
                    break
                await asyncio.sleep(0.05)
            log = _gimbal_log(vehicle)
            assert log and len(log) == sent
            for values in log:
                # Angle targets, rates unset (ArduPilot ignores angles sent with rates), in
                # the one message both autopilots apply.
                ap = flavour is Flavour.ARDUPILOT
                assert values["gimbal_device_id"] == (1 if ap else 154)  # AP: servo mount 1
                q = [values[f"q[{i}]"] for i in range(4)]
                _, pitch, yaw = euler_from_quaternion(q)
                assert pitch == pytest.approx(goal_pitch) and yaw == pytest.approx(goal_yaw)
                assert math.isnan(values["angular_velocity_y"])
                assert math.isnan(values["angular_velocity_z"])
            released = await link.release_gimbal_control()
            assert released.accepted
            assert vehicle.state.gimbal_primary_control == (0, 0)

    run(body)


# ----------------------------------------------------------------------- camera
def test_camera_zoom_and_focus_acks_and_lens_moves() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (vehicle, link):
            await settled(link)
            result = await link.set_camera_zoom_focus(50.0, 8.0)
            assert result.accepted
            assert result.zoom.target_component == 100
            assert result.zoom.command_name == "MAV_CMD_SET_CAMERA_ZOOM"
            assert result.focus.params[:2] == (mav.FOCUS_TYPE_METERS, 8.0)
            await until(
                lambda: (
                    abs(vehicle.state.focal_length_mm - 50.0) < 0.5
                    and abs(vehicle.state.focus_distance_m - 8.0) < 0.1
                ),
                15.0,
                "lens",
            )
            assert vehicle.state.counters.camera_commands == 2
            assert link.counters.camera_commands_sent == 2

    run(body)


# ------------------------------------------------------------------- refusals
def test_non_finite_values_are_refused_before_the_wire() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (vehicle, link):
            await settled(link)
            await barrier(link)
            before = vehicle.state.counters
            bad = [
                setpoint((math.nan, 0.0, -3.0)),
                setpoint((0.0, 0.0, -3.0), yaw_rad=math.inf),
                VehicleSetpoint(
                    0.0, np.zeros(3), np.array([0.0, -math.inf, 0.0]), np.zeros(3), 0.0
                ),
            ]
            for sp in bad:
                with pytest.raises(NonFiniteValueError, match="not finite"):
                    await link.send_setpoint(sp)
            with pytest.raises(NonFiniteValueError, match="pitch_rad"):
                await link.set_gimbal(GimbalCommand(0.0, math.nan, 0.0, 0.0, 0.0))
            with pytest.raises(NonFiniteValueError, match="focal_length_mm"):
                await link.set_camera_zoom_focus(math.inf, 5.0)
            with pytest.raises(NonFiniteValueError):
                await link.command(mav.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, 0, 0, 5))
            with pytest.raises(NonFiniteValueError):
                await link.takeoff(math.nan)
            await barrier(link)
            after = vehicle.state.counters
            assert after.setpoints == before.setpoints
            assert after.setpoints_rejected == before.setpoints_rejected == 0
            assert after.gimbal_commands + after.gimbal_commands_ignored == 0
            assert after.camera_commands == 0
            assert after.commands == before.commands + 1  # the barrier only
            assert link.counters.refused_non_finite == 6
            assert link.counters.setpoints_sent == 0
            assert all(c.all_finite for c in vehicle.state.commands if c.name != "HEARTBEAT")

    run(body)


def test_command_without_ack_times_out_with_what_failed() -> None:
    async def body() -> None:
        async with connected(Flavour.ARDUPILOT, command_timeout_s=0.1, command_retries=2) as (
            vehicle,
            link,
        ):
            with pytest.raises(CommandTimeoutError, match=r"MAV_CMD_DO_SET_SERVO\(5\.0, 1500\.0"):
                await link.command(mav.MAV_CMD_DO_SET_SERVO, (5, 1500), target_component=77)
            await barrier(link)
            tries = [c for c in vehicle.state.commands if c.target_component == 77]
            # Sent once and retried twice, with the confirmation field counting up.
            assert [dict(c.values)["confirmation"] for c in tries] == [0.0, 1.0, 2.0]
            assert link.counters.command_timeouts >= 1

    run(body)


# ------------------------------------------------------------------------ signing
def test_signed_traffic_with_the_mock(tmp_path: Path) -> None:
    key_file = tmp_path / "link.key"
    key_file.write_bytes(os.urandom(32))
    key_file.chmod(0o600)

    async def body() -> None:
        # The mock does not sign, so unsigned replies must be allowed; it parses signed
        # packets (no key of its own), so commands still work end to end.
        async with connected(
            Flavour.ARDUPILOT, signing_key_file=key_file, signing_allow_unsigned=True
        ) as (vehicle, link):
            await settled(link)
            assert (await link.arm()).accepted
            assert vehicle.state.armed

    run(body)


def test_outgoing_packets_are_signed_and_unsigned_input_refused(tmp_path: Path) -> None:
    key = os.urandom(32)
    key_file = tmp_path / "link.key"
    key_file.write_bytes(key)
    key_file.chmod(0o600)

    async def body() -> None:
        port = free_port()
        link = open_vehicle_link(
            "pymavlink", settings_for(port, Flavour.PX4, signing_key_file=key_file)
        )
        fake = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        fake.bind(("127.0.0.1", 0))
        fake.setblocking(False)

        class Out:
            def __init__(self) -> None:
                self.buf = b""

            def write(self, data: bytes) -> None:
                fake.sendto(bytes(data), ("127.0.0.1", port))

        unsigned = mav.MAVLink(Out(), srcSystem=1, srcComponent=1)
        signed = mav.MAVLink(Out(), srcSystem=1, srcComponent=1)
        signed.signing.secret_key = key
        signed.signing.sign_outgoing = True
        signed.signing.link_id = 1
        signed.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        loop = asyncio.get_running_loop()
        await link.start()
        try:
            hb = (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, px4_custom_mode(3), 3)
            unsigned.heartbeat_send(*hb)
            # The link learnt our address from the datagram but refused its content.
            await link.send_heartbeat()
            data = await asyncio.wait_for(loop.sock_recv(fake, 2048), 2.0)
            assert link.telemetry.heartbeat_s is None
            reader = mav.MAVLink(None)
            reader.signing.secret_key = key
            msgs = reader.parse_buffer(data)
            assert msgs and msgs[0].get_type() == "HEARTBEAT"
            assert msgs[0]._signed
            assert msgs[0].get_srcComponent() == 191
            assert msgs[0].type == mav.MAV_TYPE_ONBOARD_CONTROLLER
            wrong = mav.MAVLink(None)
            wrong.signing.secret_key = bytes(32)
            with pytest.raises(mav.MAVError, match="signature"):
                wrong.parse_buffer(data)
            signed.heartbeat_send(*hb)
            t = await link.wait_for(lambda t: t.heartbeat_s is not None, 2.0)
            assert t.autopilot is AutopilotFlavour.PX4
        finally:
            await link.close()
            fake.close()

    run(body)


def test_close_cancels_tasks_and_is_idempotent() -> None:
    async def body() -> None:
        async with connected(Flavour.PX4) as (_vehicle, link):
            await settled(link)
            assert isinstance(link, MavlinkLink)
        await link.close()
        assert [t for t in asyncio.all_tasks() if t.get_name().startswith("mavlink-link")] == []

    run(body)
