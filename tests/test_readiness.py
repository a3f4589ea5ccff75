"""Start-up on real firmware's terms: arming readiness, who is heard, the gimbal's frame.

The pure parts are checked against hand-made telemetry; the rest over loopback against
the mock, which behaves the way the firmware was seen to (``../shared/sitl/*/SOURCE.md``):
ArduPilot refuses a GUIDED arm until its EKF uses GPS and reports its servo mount in body
angles, PX4 ignores GIMBAL_MANAGER_SET_PITCHYAW, both disarm a vehicle that does not take
off after arming.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections.abc import AsyncIterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.adapters.vehicle import (
    AutopilotFlavour,
    EkfStatus,
    GimbalReportFrame,
    HeardComponent,
    LinkSettings,
    LocalPositionNed,
    SysStatus,
    VehicleLink,
    VehicleTelemetry,
    arming_readiness,
    compose_body_mount,
    euler_from_quaternion,
    gimbal_attitude_from_status,
    identity_problem,
    quaternion_from_euler,
)
from cinepilot.control.commands import GimbalCommand
from sitl import Flavour, MockVehicle, MonotonicClock, VehicleConfig
from tests.test_vehicle_link import free_port, run, settings_for, steering, until

AP, PX4 = AutopilotFlavour.ARDUPILOT, AutopilotFlavour.PX4
PREARM = 0x10000000


def telemetry(**changes: object) -> VehicleTelemetry:
    base = VehicleTelemetry(
        now_s=100.0,
        heartbeat_s=99.5,
        local_position=LocalPositionNed(99.9, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
        sys_status=SysStatus(99.5, PREARM, 0, 0),
        ekf=EkfStatus(99.5, 0x33F),
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


# ------------------------------------------------------------------------- readiness
def test_ardupilot_waits_for_the_ekf_to_use_gps() -> None:
    r = arming_readiness(telemetry(ekf=EkfStatus(99.5, 0xA7)), AP)  # as the firmware boots
    assert not r.ready and "EKF" in r.waiting_for and "0xa7" in r.waiting_for
    assert not arming_readiness(telemetry(ekf=None), AP).ready
    assert not arming_readiness(telemetry(local_position=None), AP).ready
    assert arming_readiness(telemetry(), AP).ready  # 0x33f: absolute position


def test_ardupilot_prearm_bit_counts_only_when_checks_are_enabled() -> None:
    # ARMING_CHECK 0: present, not enabled (the SITL's companion.parm) -> not a reason.
    assert arming_readiness(telemetry(sys_status=SysStatus(99.5, PREARM, 0, 0)), AP).ready
    failing = telemetry(sys_status=SysStatus(99.5, PREARM, PREARM, 0),
                        prearm_text="PreArm: Compass not calibrated")  # fmt: skip
    r = arming_readiness(failing, AP)
    assert not r.ready and "pre-arm" in r.waiting_for and "Compass" in r.waiting_for
    passing = telemetry(sys_status=SysStatus(99.5, PREARM, PREARM, PREARM))
    assert arming_readiness(passing, AP).ready


def test_px4_waits_for_its_health_bit_and_home() -> None:
    from cinepilot.adapters.vehicle import GeoPoint, GlobalPosition

    home = GeoPoint(99.0, 47.0, 8.0, 500.0)
    glob = GlobalPosition(99.9, 47.0, 8.0, 500.0, 0.0, None)
    unhealthy = telemetry(sys_status=SysStatus(99.5, 0, 0, 0), home=home, global_position=glob)
    assert not arming_readiness(unhealthy, PX4).ready
    healthy = telemetry(sys_status=SysStatus(99.5, 0, 0, PREARM), home=home,
                        global_position=glob, ekf=None)  # fmt: skip
    assert arming_readiness(healthy, PX4).ready
    assert "home" in arming_readiness(dataclasses.replace(healthy, home=None), PX4).waiting_for


def test_stale_or_missing_heartbeat_is_the_first_reason() -> None:
    r = arming_readiness(telemetry(heartbeat_s=None), AP)
    assert not r.ready and "HEARTBEAT" in r.waiting_for
    assert not arming_readiness(telemetry(heartbeat_s=90.0), AP).ready


# -------------------------------------------------------------------------- identity
def heard(sys_id: int, comp: int, autopilot: int = 12, mav_type: int = 2) -> HeardComponent:
    return HeardComponent(sys_id, comp, mav_type, autopilot, 99.8)


def test_identity_names_the_system_heard_instead() -> None:
    settings = LinkSettings(connection="udpin:127.0.0.1:14540", flavour="px4")
    t = telemetry(heard=(heard(4, 1),))
    problem = identity_problem(t, settings)
    assert problem is not None
    assert "system 4 component 1 (PX4" in problem and "target_system_id = 4" in problem
    # A ground station or the companion itself on the link is not a vehicle.
    assert identity_problem(telemetry(heard=(heard(1, 1),)), settings) is None
    gcs_only = telemetry(heard=(heard(255, 190, autopilot=8, mav_type=6),))
    problem = identity_problem(gcs_only, settings)
    assert problem is not None and "no autopilot heard" in problem


def test_identity_names_component_and_autopilot_type() -> None:
    settings = LinkSettings(connection="udpin:127.0.0.1:14540", flavour="ardupilot")
    other_comp = identity_problem(telemetry(heard=(heard(1, 2, autopilot=3),)), settings)
    assert other_comp is not None and "target_component_id = 2" in other_comp
    wrong_type = identity_problem(telemetry(heard=(heard(1, 1, autopilot=12),)), settings)
    assert wrong_type is not None and "vehicle.autopilot = 'px4'" in wrong_type


# ---------------------------------------------------------------------- gimbal frame
def test_body_frame_mount_composes_with_the_vehicle_attitude() -> None:
    # A servo mount levels the camera: servo roll and pitch are minus the vehicle's lean.
    roll_e, pitch_e, yaw_e = compose_body_mount((0.3, 0.0, 1.0), (-0.3, 0.0, 0.0))
    assert (roll_e, pitch_e, yaw_e) == pytest.approx((0.0, 0.0, 1.0), abs=1e-9)
    roll_e, pitch_e, yaw_e = compose_body_mount((0.0, 0.2, 1.0), (0.0, -0.6, 0.0))
    assert (roll_e, pitch_e, yaw_e) == pytest.approx((0.0, -0.4, 1.0), abs=1e-9)
    # Lean in both axes with the mount panned: AP_Mount_Servo's Euler subtraction levels
    # the camera to first order; the composition shows what the camera really does.
    roll_e, pitch_e, yaw_e = compose_body_mount((0.1, 0.05, 1.0), (-0.1, -0.45, 0.2))
    assert abs(roll_e) < 0.05 and pitch_e == pytest.approx(-0.4, abs=0.05)
    q = quaternion_from_euler(-0.2, -0.5, 0.3)
    assert euler_from_quaternion(q) == pytest.approx((-0.2, -0.5, 0.3))
    # Read as protocol frames the same report would tilt the horizon by the lean.
    report = quaternion_from_euler(-0.3, 0.0, 0.2)
    g = gimbal_attitude_from_status(0.0, 1, report, 44, 1.0)
    assert g is not None and g.roll_rad == pytest.approx(-0.3)
    g = gimbal_attitude_from_status(0.0, 1, report, 44, 1.0, GimbalReportFrame.BODY,
                                    (0.3, 0.0, 1.0))  # fmt: skip
    assert g is not None and abs(g.roll_rad) < 0.05 and abs(g.yaw_earth_rad - 1.2) < 0.05
    body = gimbal_attitude_from_status(0.0, 1, q, 44, None, GimbalReportFrame.BODY, None)
    assert body is None  # no attitude yet: no camera attitude rather than a wrong one


# ------------------------------------------------------------------ over the mock
def test_mock_ardupilot_refuses_guided_arm_until_the_ekf_uses_gps() -> None:
    async def body() -> None:
        port = free_port()
        config = VehicleConfig(flavour=Flavour.ARDUPILOT, gcs_port=port,
                               position_estimate_after_s=6.0)  # fmt: skip
        vehicle = MockVehicle(config, MonotonicClock(2.0))
        from cinepilot.adapters.vehicle import open_vehicle_link

        link = open_vehicle_link("pymavlink", settings_for(port, Flavour.ARDUPILOT))
        await link.start()
        vehicle.start()
        try:
            t = await link.wait_for(lambda t: t.ekf is not None, 10.0)
            r = arming_readiness(t, AP)
            assert not r.ready and "EKF" in r.waiting_for
            assert t.local_position is None  # ArduPilot sends none before the EKF has GPS
            # Disarmed, GUIDED is taken at once (as on the firmware), but not the arm in it.
            assert (await link.set_guided_mode()).accepted
            refused = await link.arm()
            assert not refused.accepted
            await link.wait_for(lambda t: t.prearm_text == "Arm: Need Position Estimate", 5.0)
            assert "Need Position" in arming_readiness(link.telemetry, AP).waiting_for
            # STABILIZE arms without a position (arming checks off), then disarms by itself.
            conn = link._conn  # type: ignore[attr-defined]
            conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 0, 0, 0, 0, 0, 0)
            await link.wait_for(lambda t: t.custom_mode == 0, 5.0)
            armed = await link.arm()
            assert armed.accepted
            await link.wait_for(lambda t: t.armed, 5.0)
            await link.wait_for(
                lambda t: not t.armed and t.last_status_text == "Disarming motors", 10.0
            )
            await link.wait_for(lambda t: arming_readiness(t, AP).ready, 10.0)
            assert (await link.set_guided_mode()).accepted
            assert (await link.arm()).accepted
        finally:
            await link.close()
            await asyncio.to_thread(vehicle.stop)

    run(body, 40.0)


@contextlib.asynccontextmanager
async def airborne_camera_north_down(link: VehicleLink) -> AsyncIterator[None]:
    """Take off in GUIDED and keep the camera commanded north, 0.3 rad down, at 20 Hz
    (until it reports there before yielding, and while the body runs)."""
    assert (await link.set_guided_mode()).accepted
    assert (await link.arm()).accepted
    assert (await link.takeoff(5.0)).accepted
    await link.wait_for(lambda t: t.airborne, 20.0)
    await link.take_gimbal_control()
    async with steering(link, GimbalCommand(0.0, -0.3, 0.0, 0.0, 0.0)):
        await link.wait_for(
            lambda t: t.gimbal is not None and abs(t.gimbal.pitch_rad + 0.3) < 0.02, 10.0
        )
        yield


def test_mock_ardupilot_servo_mount_reads_level_while_the_vehicle_leans() -> None:
    from tests.test_vehicle_link import connected, setpoint, settled, streaming

    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (vehicle, link):
            await settled(link)
            t = await link.wait_for(lambda t: t.gimbal_frame_note is not None, 5.0)
            assert t.gimbal_frame_note is not None and "MNT1_TYPE 1" in t.gimbal_frame_note
            goal = (30.0, 0.0, -5.0)
            leaning: list[tuple[float, float, float]] = []
            async with airborne_camera_north_down(link), streaming(link, lambda: setpoint(goal)):

                def tilted() -> bool:
                    s = vehicle.state
                    g = link.telemetry.gimbal
                    if abs(s.pitch_rad) > 0.15 and g is not None:
                        leaning.append((s.pitch_rad, g.pitch_rad, g.roll_rad))
                    return len(leaning) >= 5

                await until(tilted, 20.0, "the vehicle leaning into its acceleration")
            for vehicle_pitch, camera_pitch, camera_roll in leaning:
                # The raw report holds the servo angle (-0.3 minus the lean); read right, the
                # camera is where it was pointed, not tilted with the airframe.
                assert camera_pitch == pytest.approx(-0.3, abs=0.05), vehicle_pitch
                assert abs(camera_roll) < 0.05

    run(body, 60.0)


def test_ardupilot_servo_mount_points_where_commanded_while_the_vehicle_rolls() -> None:
    """Flying east with the camera looking north and down: the airframe rolls, and the
    servo mount's first-order lean subtraction would turn that roll into a yaw error of
    about roll x sin(0.3); the link's pre-compensated target cancels it."""
    from tests.test_vehicle_link import connected, setpoint, settled, streaming

    async def body() -> None:
        async with connected(Flavour.ARDUPILOT) as (vehicle, link):
            await settled(link)
            await link.wait_for(lambda t: t.gimbal_frame_note is not None, 5.0)
            rolled: list[tuple[float, float, float, float]] = []
            async with (
                airborne_camera_north_down(link),
                streaming(link, lambda: setpoint((0.0, 30.0, -5.0))),
            ):
                last = [0.0]

                def rolling() -> bool:
                    # Held roll (changed < 0.005 rad since the last 20 ms poll): while it
                    # swings, the mock's pan slews after its moving target for a moment.
                    s = vehicle.state
                    g = link.telemetry.gimbal
                    steady = abs(s.roll_rad - last[0]) < 0.005
                    last[0] = s.roll_rad
                    if abs(s.roll_rad) > 0.2 and steady and g is not None:
                        yaw = g.yaw_earth_rad or 0.0
                        rolled.append((s.roll_rad, g.roll_rad, g.pitch_rad, yaw))
                    return len(rolled) >= 5

                await until(rolling, 20.0, "the vehicle rolling into its acceleration")
            for vehicle_roll, roll, pitch, yaw in rolled:
                # Uncompensated: |yaw| = 0.2..0.3 x sin(0.3) = 0.06..0.09. (While the roll
                # swings, the mock's pan slews after its target for a moment.)
                assert abs(yaw) < 0.02, (vehicle_roll, yaw)
                assert pitch == pytest.approx(-0.3, abs=0.02), vehicle_roll
                assert abs(roll) < 0.03, vehicle_roll

    run(body, 60.0)


def test_mock_px4_ignores_the_pitchyaw_message_and_follows_set_attitude() -> None:
    from tests.test_vehicle_link import connected, settled

    async def body() -> None:
        async with connected(Flavour.PX4) as (vehicle, link):
            await settled(link)
            await link.take_gimbal_control()
            conn = link._conn  # type: ignore[attr-defined]
            before = vehicle.state.counters.gimbal_commands_ignored
            conn.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 154, -0.5, 0.0, math.nan,
                                                      math.nan)  # fmt: skip
            await until(lambda: vehicle.state.counters.gimbal_commands_ignored > before, 5.0,
                        "the message ignored")  # fmt: skip

            async with steering(link, GimbalCommand(0.0, -0.5, 0.0, 0.0, 0.0)):
                await link.wait_for(
                    lambda t: t.gimbal is not None and abs(t.gimbal.pitch_rad + 0.5) < 0.03, 10.0
                )
            assert any(c.name == "GIMBAL_MANAGER_SET_ATTITUDE" for c in vehicle.state.commands)

    run(body, 40.0)


def test_link_names_the_vehicle_heard_when_it_is_not_the_configured_one() -> None:
    async def body() -> None:
        port = free_port()
        vehicle = MockVehicle(VehicleConfig(flavour=Flavour.PX4, gcs_port=port))
        from cinepilot.adapters.vehicle import open_vehicle_link

        # The mock is system 1; the config names system 4.
        link = open_vehicle_link("pymavlink", settings_for(port, Flavour.PX4, target_system=4))
        await link.start()
        vehicle.start()
        try:
            t = await link.wait_for(lambda t: identity_problem(t, link.settings) is not None,
                                    10.0)  # fmt: skip
            problem = identity_problem(t, link.settings)
            assert problem is not None and "system 1 component 1 (PX4" in problem
            assert "target_system_id = 1" in problem
            assert not link.link_alive
            assert mav.MAV_AUTOPILOT_PX4 == 12
        finally:
            await link.close()
            await asyncio.to_thread(vehicle.stop)

    run(body, 30.0)
