"""The mock vehicle over real loopback UDP, with pymavlink on the ground side."""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

os.environ["MAVLINK20"] = "1"  # before mavutil: v1 framing cannot carry gimbal/camera ids

import itertools

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

import sitl.vehicle as vehicle_module
from sitl import (
    ARDUPILOT_MODES,
    PX4_MODES,
    Flavour,
    MockVehicle,
    MonotonicClock,
    UnknownModeError,
    VehicleConfig,
    physics,
    px4_custom_mode,
)
from sitl.vehicle import INSTANT_READINESS as INSTANT

GCS_SYS = 255
GCS_COMP = mav.MAV_COMP_ID_MISSIONPLANNER
# Vehicle time runs this much faster than wall time in the flight tests.
SPEED_UP = 4.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Ground:
    """The ground side: a pymavlink udpin connection plus waiting helpers."""

    def __init__(self, vehicle: MockVehicle, conn: Any) -> None:
        self.vehicle = vehicle
        self.conn = conn

    def recv(self, timeout_s: float = 0.05) -> Any:
        return self.conn.recv_match(blocking=True, timeout=timeout_s)

    def wait(
        self,
        msg_type: str,
        cond: Callable[[Any], bool] = lambda m: True,
        timeout_s: float = 5.0,
        each: Callable[[], None] | None = None,
    ) -> Any:
        """Wait for a message (of any component) matching cond; each() runs between reads."""
        deadline = _wall() + timeout_s
        next_each = 0.0
        while _wall() < deadline:
            if each is not None and _wall() >= next_each:
                each()  # a setpoint stream at ~20 Hz wall time, like a companion computer
                next_each = _wall() + 0.05
            msg = self.recv()
            if msg is not None and msg.get_type() == msg_type and cond(msg):
                return msg
        raise AssertionError(f"no {msg_type} matching the condition within {timeout_s} s")

    def command(
        self, command: int, *params: float, component: int = 1, timeout_s: float = 3.0
    ) -> int:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.conn.mav.command_long_send(1, component, command, 0, *p)
        ack = self.wait(
            "COMMAND_ACK",
            lambda m: m.command == command and m.get_srcComponent() == component,
            timeout_s,
        )
        return int(ack.result)

    def set_mode(self, mode: str) -> int:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.vehicle.config.flavour is Flavour.ARDUPILOT:
            return self.command(mav.MAV_CMD_DO_SET_MODE, base, ARDUPILOT_MODES[mode])
        main, sub = PX4_MODES[mode]
        return self.command(mav.MAV_CMD_DO_SET_MODE, base, main, sub)

    def heartbeat(self, cond: Callable[[Any], bool], timeout_s: float = 5.0) -> Any:
        return self.wait(
            "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and cond(m), timeout_s=timeout_s
        )

    def interval(self, msgid: int, hz: float) -> None:
        assert self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz) == 0

    def setpoint(
        self, pos: tuple[float, float, float], vel: tuple[float, float, float] = (0, 0, 0)
    ) -> None:
        mask = (
            mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        self.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, *pos, *vel, 0, 0, 0, 0.0, 0.0
        )


def _wall() -> float:
    return time.monotonic()


@contextmanager
def link(flavour: Flavour, speed_up: float = SPEED_UP) -> Iterator[Ground]:
    port = free_port()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=GCS_SYS, source_component=GCS_COMP
    )
    vehicle = MockVehicle(
        VehicleConfig(flavour=flavour, gcs_port=port, **INSTANT), MonotonicClock(speed_up)
    )
    try:
        with vehicle:
            ground = Ground(vehicle, conn)
            # udpin cannot send before it has heard the vehicle.
            ground.heartbeat(lambda m: True)
            yield ground
    finally:
        conn.close()


def dist(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    return math.dist(a, b)


# ----------------------------------------------------------------- pure physics
def test_copter_step_response_lags_and_respects_limits() -> None:
    limits = physics.CopterLimits()
    state = physics.CopterState(position_ned_m=(0.0, 0.0, -10.0))
    target = physics.hold_target((20.0, 0.0, -10.0))
    dt = 0.01
    max_speed = max_acc = max_jerk = 0.0
    prev_acc = 0.0
    at_1s = None
    for k in range(3000):
        state = physics.step_copter(state, target, limits, dt, motors_on=True)
        max_speed = max(max_speed, math.hypot(*state.velocity_ned_m_s[:2]))
        acc = state.accel_ned_m_s2[0]
        max_acc = max(max_acc, abs(acc))
        max_jerk = max(max_jerk, abs(acc - prev_acc) / dt)
        prev_acc = acc
        if k == 99:
            at_1s = state.position_ned_m[0]
    assert at_1s is not None and at_1s < 2.0  # lag: far from the target after 1 s
    assert max_speed <= limits.max_speed_xy_m_s + 1e-9
    assert max_acc <= limits.max_accel_xy_m_s2 + 1e-9
    assert max_jerk <= limits.max_jerk_m_s3 + 1e-6
    assert dist(state.position_ned_m, (20.0, 0.0, -10.0)) < 0.05


def _ramp_lag_m(limits: physics.CopterLimits, drag_feed_forward_1_s: float) -> tuple[float, float]:
    """Lag behind a 1.3 m/s ramp (1 m/s^2 up to speed, 5 s cruise), with position,
    velocity and acceleration set: (mean over the cruise's last 3 s, overshoot after the
    stop), m, the firmware experiment of PX4_SIH_COPTER's comment."""
    state = physics.CopterState(position_ned_m=(0.0, 0.0, -5.0))
    dt, lags, after = 0.01, [], []
    for k in range(1400):
        t = k * dt
        if t < 1.3:
            s, v, a = 0.5 * t * t, t, 1.0
        elif t < 6.3:
            s, v, a = 0.845 + 1.3 * (t - 1.3), 1.3, 0.0
        elif t < 7.6:
            u = t - 6.3
            s, v, a = 7.345 + 1.3 * u - 0.5 * u * u, 1.3 - u, -1.0
        else:
            s, v, a = 8.19, 0.0, 0.0
        target = physics.CopterTarget(
            position_ned_m=(s, 0.0, -5.0), velocity_ned_m_s=(v, 0.0, 0.0),
            accel_ned_m_s2=(a + drag_feed_forward_1_s * v, 0.0, 0.0),
        )  # fmt: skip
        state = physics.step_copter(state, target, limits, dt, motors_on=True)
        if 3.3 <= t < 6.3:
            lags.append(s - state.position_ned_m[0])
        if t >= 7.6:
            after.append(state.position_ned_m[0] - s)
    return sum(lags) / len(lags), max(after)


def test_px4_copter_lags_as_the_firmware_and_the_drag_feed_forward_closes_it() -> None:
    # PX4 v1.16.2 SITL: 0.6 m behind the cruise, 0.5 m past the stop; the drag-free mock
    # (ArduPilot's, and ArduPilot SITL) within 0.1 m.
    lag, overshoot = _ramp_lag_m(physics.PX4_SIH_COPTER, 0.0)
    assert 0.35 < lag < 0.8 and 0.2 < overshoot < 0.8, (lag, overshoot)
    lag0, overshoot0 = _ramp_lag_m(physics.CopterLimits(), 0.0)
    assert abs(lag0) < 0.1 and overshoot0 < 0.1, (lag0, overshoot0)
    # With drag x velocity in the feed-forward (vehicle.drag_1_s) it flies the ramp (the
    # 0.13 m past the stop here: the thrust's own lag behind a feed-forward that steps).
    fed, fed_overshoot = _ramp_lag_m(physics.PX4_SIH_COPTER, physics.PX4_SIH_COPTER.drag_1_s)
    assert abs(fed) < 0.1 and fed_overshoot < 0.5 * overshoot, (fed, fed_overshoot, overshoot)


def test_copter_falls_without_motors_and_rests_on_ground() -> None:
    state = physics.CopterState(position_ned_m=(0.0, 0.0, -2.0))
    for _ in range(200):
        state = physics.step_copter(
            state, physics.CopterTarget(), physics.CopterLimits(), 0.01, False
        )
    assert state.position_ned_m[2] == 0.0 and state.on_ground


def test_gimbal_rate_limited_and_clamped() -> None:
    limits = physics.GimbalLimits()
    state = physics.GimbalState()
    dt = 0.01
    for _ in range(300):
        state = physics.step_gimbal(
            state,
            physics.AxisTarget(rate_rad_s=-5.0),
            physics.AxisTarget(angle_rad=0.5),
            limits,
            dt,
        )
        assert abs(state.pitch_rate_rad_s) <= limits.max_rate_rad_s + 1e-9
    assert state.pitch_rad == pytest.approx(limits.pitch_min_rad)
    assert state.yaw_rad == pytest.approx(0.5, abs=1e-3)


def test_lens_mapping_round_trips_and_focus_is_dioptre_linear() -> None:
    lens = physics.LensLimits()
    assert physics.focal_mm_from_pos(physics.pos_from_focal_mm(85.0, lens), lens) == pytest.approx(
        85.0
    )
    assert physics.focus_m_from_pos(physics.pos_from_focus_m(7.0, lens), lens) == pytest.approx(7.0)
    # Halfway in dioptres between 0.5 m (2 D) and 200 m (0.005 D) is ~1 m, not ~100 m.
    assert physics.focus_m_from_pos(0.5, lens) == pytest.approx(1.0 / 1.0025)


# --------------------------------------------------------------- over the wire
@pytest.mark.parametrize("flavour", [Flavour.ARDUPILOT, Flavour.PX4])
def test_heartbeats_from_three_components(flavour: Flavour) -> None:
    with link(flavour) as g:
        seen: dict[int, Any] = {}
        g.wait(
            "HEARTBEAT",
            lambda m: bool(seen.setdefault(m.get_srcComponent(), m)) and len(seen) == 3,
        )
        assert set(seen) == {1, 154, 100}
        ap = seen[1]
        expected = (
            mav.MAV_AUTOPILOT_ARDUPILOTMEGA
            if flavour is Flavour.ARDUPILOT
            else mav.MAV_AUTOPILOT_PX4
        )
        assert ap.autopilot == expected
        assert ap.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not ap.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED
        assert ap.custom_mode == (0 if flavour is Flavour.ARDUPILOT else px4_custom_mode(3))
        assert seen[154].type == mav.MAV_TYPE_GIMBAL
        assert seen[100].type == mav.MAV_TYPE_CAMERA


def test_ardupilot_streams_nothing_until_asked_px4_streams_by_default() -> None:
    with link(Flavour.ARDUPILOT) as g:
        # Two autopilot heartbeats (2 vehicle seconds) and no position in between.
        count = 0
        for _ in range(2):
            g.heartbeat(lambda m: True)
        while (msg := g.recv(0.01)) is not None:
            count += msg.get_type() == "LOCAL_POSITION_NED"
        assert count == 0
        g.interval(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10)
        g.wait("LOCAL_POSITION_NED")
    with link(Flavour.PX4) as g:
        g.wait("LOCAL_POSITION_NED")
        g.wait("ATTITUDE_QUATERNION")
        g.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)
        origin = g.wait("GPS_GLOBAL_ORIGIN")
        assert origin.latitude == 473977420 and origin.longitude == 85455940


def test_mode_changes_ardupilot_command_and_legacy_set_mode() -> None:
    with link(Flavour.ARDUPILOT) as g:
        assert g.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        hb = g.heartbeat(lambda m: m.custom_mode == 4)
        assert hb.base_mode & mav.MAV_MODE_FLAG_GUIDED_ENABLED
        g.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)
        ack = g.wait("COMMAND_ACK", lambda m: m.command == mav.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        g.heartbeat(lambda m: m.custom_mode == 5)
        assert g.vehicle.state.mode == "LOITER"
        assert g.command(mav.MAV_CMD_DO_SET_MODE, 1, 99) == mav.MAV_RESULT_DENIED


def test_mode_changes_px4() -> None:
    with link(Flavour.PX4) as g:
        assert g.set_mode("AUTO.LOITER") == mav.MAV_RESULT_ACCEPTED
        g.heartbeat(lambda m: m.custom_mode == 50593792)
        g.conn.mav.set_mode_send(1, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_custom_mode(3))
        g.heartbeat(lambda m: m.custom_mode == 196608)


@pytest.mark.parametrize(
    ("flavour", "refusal"),
    [
        (Flavour.ARDUPILOT, mav.MAV_RESULT_FAILED),
        (Flavour.PX4, mav.MAV_RESULT_TEMPORARILY_REJECTED),
    ],
)
def test_arming_refused_without_position_estimate(flavour: Flavour, refusal: int) -> None:
    with link(flavour) as g:
        g.vehicle.set_position_estimate_valid(False)
        if flavour is Flavour.ARDUPILOT:
            # ArduCopter takes any mode while disarmed (the firmware accepts GUIDED at
            # once), arms in STABILIZE without a position (arming checks off), but not in
            # a mode that needs one.
            assert g.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == refusal
        assert not g.vehicle.state.armed
        g.vehicle.set_position_estimate_valid(True)
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        g.heartbeat(lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
        g.heartbeat(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def ardupilot_airborne(g: Ground, altitude_m: float) -> None:
    g.interval(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20)
    g.interval(mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5)
    assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
    # Takeoff is refused outside GUIDED.
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[0] * 6, altitude_m) == mav.MAV_RESULT_FAILED
    assert g.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
    assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[0] * 6, altitude_m) == mav.MAV_RESULT_ACCEPTED
    g.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + altitude_m) < 0.25, timeout_s=10)
    g.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_IN_AIR)


def test_ardupilot_takeoff_then_guided_setpoints_converge_and_land() -> None:
    with link(Flavour.ARDUPILOT) as g:
        ardupilot_airborne(g, 5.0)
        goal = (8.0, -4.0, -6.0)

        def stream() -> None:
            g.setpoint(goal)

        first = g.wait("LOCAL_POSITION_NED", each=stream)
        g.wait(
            "LOCAL_POSITION_NED",
            lambda m: dist((m.x, m.y, m.z), goal) < 0.3,
            timeout_s=15,
            each=stream,
        )
        # Imperfect tracking: the copter did not jump to the setpoint.
        assert dist((first.x, first.y, first.z), goal) > 3.0
        state = g.vehicle.state
        assert state.counters.setpoints > 10
        assert state.last_setpoint is not None
        assert state.last_setpoint.position_ned_m == goal
        assert all(c.all_finite for c in state.commands)
        assert g.command(mav.MAV_CMD_NAV_LAND) == mav.MAV_RESULT_ACCEPTED
        g.heartbeat(lambda m: m.custom_mode == 9)
        g.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND, 15)
        g.heartbeat(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def test_ardupilot_guid_timeout_drops_velocity_target() -> None:
    with link(Flavour.ARDUPILOT) as g:
        ardupilot_airborne(g, 3.0)
        vel_only = (
            mav.POSITION_TARGET_TYPEMASK_X_IGNORE
            | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | mav.POSITION_TARGET_TYPEMASK_Z_IGNORE
            | 0b111 << 6
            | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        g.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mav.MAV_FRAME_LOCAL_NED, vel_only, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0
        )
        moving = g.wait("LOCAL_POSITION_NED", lambda m: m.vx > 1.5, timeout_s=5)
        # No more setpoints: GUID_TIMEOUT (3 s) later it brakes, then holds (settled 3 s on).
        stopped = g.wait(
            "LOCAL_POSITION_NED",
            lambda m: m.time_boot_ms > moving.time_boot_ms + 6000,
            timeout_s=10,
        )
        # It flew on for the timeout (~2 m/s for ~3 s), then held.
        assert stopped.x - moving.x > 4.0
        assert g.vehicle.state.mode == "GUIDED"
        later = g.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms > stopped.time_boot_ms + 1000)
        assert abs(later.x - stopped.x) < 0.3
        assert abs(later.vx) < 0.1


def test_px4_offboard_needs_stream_then_fails_safe_after_gap() -> None:
    with link(Flavour.PX4) as g:
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert g.set_mode("OFFBOARD") == mav.MAV_RESULT_TEMPORARILY_REJECTED
        goal = (2.0, 1.0, -4.0)
        # Stream for more than a (vehicle) second, then switch.
        start = g.wait("LOCAL_POSITION_NED", each=lambda: g.setpoint(goal))
        g.wait(
            "LOCAL_POSITION_NED",
            lambda m: m.time_boot_ms > start.time_boot_ms + 1300,
            each=lambda: g.setpoint(goal),
        )
        g.setpoint(goal)
        assert g.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
        g.wait(
            "LOCAL_POSITION_NED",
            lambda m: dist((m.x, m.y, m.z), goal) < 0.3,
            timeout_s=15,
            each=lambda: g.setpoint(goal),
        )
        assert g.vehicle.state.mode == "OFFBOARD"
        # The stream stops: COM_OF_LOSS_T later PX4 holds in AUTO.LOITER.
        g.heartbeat(lambda m: m.custom_mode == 50593792)
        held = g.wait("LOCAL_POSITION_NED")
        assert dist((held.x, held.y, held.z), goal) < 0.5


def test_px4_takeoff_switches_to_auto_takeoff_then_loiter() -> None:
    with link(Flavour.PX4) as g:
        assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[0] * 6, math.nan) == (
            mav.MAV_RESULT_TEMPORARILY_REJECTED
        )
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        # PX4's takeoff altitude is AMSL: a relative 5 m would be underground.
        assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[0] * 6, 5.0) == mav.MAV_RESULT_DENIED
        assert g.command(mav.MAV_CMD_NAV_TAKEOFF, *[0] * 6, math.nan) == mav.MAV_RESULT_ACCEPTED
        g.heartbeat(lambda m: m.custom_mode == px4_custom_mode(4, 2))
        g.heartbeat(lambda m: m.custom_mode == px4_custom_mode(4, 3), timeout_s=10)
        assert g.vehicle.state.position_ned_m[2] == pytest.approx(-2.5, abs=0.3)


def test_set_message_interval_changes_the_rate() -> None:
    with link(Flavour.ARDUPILOT) as g:

        def median_period_ms(n: int) -> float:
            stamps = [g.wait("LOCAL_POSITION_NED").time_boot_ms for _ in range(n)]
            gaps = sorted(b - a for a, b in itertools.pairwise(stamps))
            return float(gaps[len(gaps) // 2])

        g.interval(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5)
        g.wait("LOCAL_POSITION_NED")
        assert median_period_ms(6) == pytest.approx(200, abs=20)
        g.interval(mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 25)
        g.wait("LOCAL_POSITION_NED")
        assert median_period_ms(12) == pytest.approx(40, abs=12)
        # A rejected interval for something this component does not send.
        assert (
            g.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, 1e5)
            == mav.MAV_RESULT_UNSUPPORTED
        )


def quat_pitch(q: list[float]) -> float:
    return physics.euler_from_quaternion(q)[1]


def test_gimbal_manager_control_rates_and_limits() -> None:
    with link(Flavour.ARDUPILOT) as g:
        assert (
            g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION)
            == 0
        )
        info = g.wait("GIMBAL_MANAGER_INFORMATION")
        # ArduPilot's servo mount is device 1 of the autopilot, which reports it itself.
        assert info.get_srcComponent() == 1 and info.gimbal_device_id == 1
        assert (
            g.command(
                mav.MAV_CMD_SET_MESSAGE_INTERVAL,
                mav.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
                20000,
                component=1,
            )
            == 0
        )
        # Take primary control.
        assert g.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1) == 0
        assert g.vehicle.state.gimbal_primary_control == (GCS_SYS, GCS_COMP)
        g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS)
        status = g.wait("GIMBAL_MANAGER_STATUS")
        assert (status.primary_control_sysid, status.primary_control_compid) == (GCS_SYS, GCS_COMP)
        # Another component on the same link is not in control: ignored.
        other = mav.MAVLink(g.conn, srcSystem=GCS_SYS, srcComponent=191)
        other.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, math.nan, math.nan, -1.0, 0.0)
        g.wait("HEARTBEAT")  # let it arrive
        assert g.vehicle.state.counters.gimbal_commands_ignored >= 1
        assert g.vehicle.state.gimbal_pitch_rad == 0.0

        # ArduPilot: angles and rates together -> the angles win.
        g.conn.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, math.radians(-30), 0.0, 5.0, 0.0)
        g.wait(
            "GIMBAL_DEVICE_ATTITUDE_STATUS",
            lambda m: abs(quat_pitch(m.q) - math.radians(-30)) < 0.01,
        )
        # Rates with NaN angles: pitch down at 2 rad/s (above the 90 deg/s limit) to the stop.
        g.conn.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, math.nan, math.nan, -2.0, 0.0)
        samples = []

        def collect(m: Any) -> bool:
            if m.get_srcComponent() == 1:
                samples.append((m.time_boot_ms, quat_pitch(m.q)))
            return abs(quat_pitch(m.q) - math.radians(-90)) < 1e-3

        g.wait("GIMBAL_DEVICE_ATTITUDE_STATUS", collect, timeout_s=5)
        rates = [
            (p1 - p0) / ((t1 - t0) / 1000.0)
            for (t0, p0), (t1, p1) in itertools.pairwise(samples)
            if t1 > t0
        ]
        assert rates and max(abs(r) for r in rates) <= math.radians(90) * 1.15
        later = g.wait("GIMBAL_DEVICE_ATTITUDE_STATUS")
        assert quat_pitch(later.q) >= math.radians(-90) - 1e-3  # clamped at the limit
        state = g.vehicle.state
        assert state.gimbal_pitch_rad == pytest.approx(math.radians(-90))


def test_camera_information_zoom_and_focus_are_rate_limited() -> None:
    with link(Flavour.PX4) as g:
        assert (
            g.command(
                mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_INFORMATION, component=100
            )
            == 0
        )
        info = g.wait("CAMERA_INFORMATION")
        assert info.get_srcComponent() == 100
        assert info.cam_definition_uri == ""
        assert info.focal_length == pytest.approx(24.0)
        zoom = g.command(
            mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_FOCAL_LENGTH, 120.0, component=100
        )
        assert zoom == mav.MAV_RESULT_ACCEPTED
        focus = g.command(mav.MAV_CMD_SET_CAMERA_FOCUS, mav.FOCUS_TYPE_METERS, 10.0, component=100)
        assert focus == mav.MAV_RESULT_ACCEPTED
        lens = physics.LensLimits()
        max_rate_mm_s = lens.zoom_motor_speed_1_s * (lens.focal_max_mm - lens.focal_min_mm)
        prev = g.vehicle.state
        assert prev.focal_length_mm < 120.0 - 1.0  # still travelling just after the ack
        while True:
            g.recv(0.02)
            s = g.vehicle.state
            if s.time_s > prev.time_s:
                rate = (s.focal_length_mm - prev.focal_length_mm) / (s.time_s - prev.time_s)
                assert rate <= max_rate_mm_s * 1.01
            prev = s
            if abs(s.focal_length_mm - 120.0) < 1e-6:
                break
            assert s.time_s < 10.0
        assert s.focus_distance_m == pytest.approx(10.0)
        assert g.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_RANGE, 50.0, component=100) == 0
        assert (
            g.command(mav.MAV_CMD_SET_CAMERA_FOCUS, mav.FOCUS_TYPE_RANGE, 100.0, component=100) == 0
        )
        g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_CAMERA_SETTINGS, component=100)
        g.wait("CAMERA_SETTINGS", lambda m: m.get_srcComponent() == 100)
        assert (
            g.command(mav.MAV_CMD_SET_CAMERA_ZOOM, mav.ZOOM_TYPE_STEP, 1.0, component=100)
            == mav.MAV_RESULT_UNSUPPORTED
        )
        assert g.vehicle.state.counters.camera_commands == 5


def test_unknown_command_is_unsupported_from_the_addressed_component() -> None:
    with link(Flavour.ARDUPILOT) as g:
        assert g.command(31337) == mav.MAV_RESULT_UNSUPPORTED
        # MAVSDK-style probes for messages the autopilot does not have.
        assert (
            g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_VIDEO_STREAM_INFORMATION)
            == mav.MAV_RESULT_UNSUPPORTED
        )
        assert g.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        version = g.wait("AUTOPILOT_VERSION")
        assert version.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert g.command(31337, component=100) == mav.MAV_RESULT_UNSUPPORTED
        assert g.command(31337, component=154) == mav.MAV_RESULT_UNSUPPORTED
        log = [c.name for c in g.vehicle.state.commands]
        assert log.count("COMMAND_LONG:31337") == 3


def test_heartbeat_drop_hook_and_pilot_faults() -> None:
    with link(Flavour.PX4) as g:
        g.vehicle.drop_heartbeats()
        drop_ms = g.vehicle.state.time_s * 1000.0
        # Count from the first position sent after the drop (one socket keeps the order).
        start = g.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms > drop_ms + 100)
        heartbeats = 0
        while True:
            msg = g.recv(1.0)
            assert msg is not None, "telemetry must go on while heartbeats are dropped"
            heartbeats += msg.get_type() == "HEARTBEAT"
            if (
                msg.get_type() == "LOCAL_POSITION_NED"
                and msg.time_boot_ms > start.time_boot_ms + 3000
            ):
                break
        assert heartbeats == 0
        g.vehicle.drop_heartbeats(False)
        g.heartbeat(lambda m: True)

        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        g.vehicle.pilot_set_mode("AUTO.LOITER")
        g.heartbeat(lambda m: m.custom_mode == 50593792)
        g.vehicle.pilot_disarm()
        g.heartbeat(lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        with pytest.raises(UnknownModeError):
            g.vehicle.pilot_set_mode("GUIDED")  # an ArduPilot name on PX4


def test_packet_loss_is_seeded_and_partial() -> None:
    with link(Flavour.PX4) as g:
        g.vehicle.set_packet_loss(0.5, seed=3)
        first = g.wait("LOCAL_POSITION_NED")
        received = 0
        last = first
        while last.time_boot_ms < first.time_boot_ms + 3000:
            last = g.wait("LOCAL_POSITION_NED")
            received += 1
        expected = (last.time_boot_ms - first.time_boot_ms) / 1000.0 * 30.0
        assert 0.3 * expected < received < 0.7 * expected
        with pytest.raises(ValueError):
            g.vehicle.set_packet_loss(1.5)


def test_command_int_and_non_finite_setpoints_are_logged_and_rejected() -> None:
    with link(Flavour.PX4) as g:
        g.conn.mav.command_int_send(
            1, 1, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0
        )
        ack = g.wait("COMMAND_ACK", lambda m: m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == mav.MAV_RESULT_ACCEPTED and g.vehicle.state.armed
        g.setpoint((math.nan, 0.0, -2.0))
        g.setpoint((1.0, 0.0, -2.0))
        g.wait("HEARTBEAT")
        state = g.vehicle.state
        assert state.counters.setpoints_rejected == 1 and state.counters.setpoints == 1
        assert state.last_setpoint is not None
        assert state.last_setpoint.position_ned_m == (1.0, 0.0, -2.0)
        bad = [c for c in state.commands if not c.all_finite]
        assert [c.name for c in bad] == ["SET_POSITION_TARGET_LOCAL_NED"]
        assert "COMMAND_INT:400" in [c.name for c in state.commands]


def test_px4_gimbal_attitude_quaternion_and_per_axis_rates() -> None:
    with link(Flavour.PX4) as g:
        assert g.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -2, -2, -1, -1) == 0
        q = physics.quaternion_from_euler(0.0, math.radians(-45), math.radians(20))
        g.conn.mav.gimbal_manager_set_attitude_send(1, 1, 0, 154, q, math.nan, math.nan, math.nan)
        g.wait(
            "GIMBAL_DEVICE_ATTITUDE_STATUS",
            lambda m: all(
                abs(a - b) < 1e-3
                for a, b in zip(
                    physics.euler_from_quaternion(m.q)[1:], (-0.785398, 0.349066), strict=True
                )
            ),
        )
        # PX4 ignores the GIMBAL_MANAGER_SET_PITCHYAW message (1.16)...
        ignored = g.vehicle.state.counters.gimbal_commands_ignored
        g.conn.mav.gimbal_manager_set_pitchyaw_send(1, 1, 0, 0, 0.0, math.nan, math.nan, 0.5)
        g.wait("HEARTBEAT")  # let it arrive
        assert g.vehicle.state.counters.gimbal_commands_ignored == ignored + 1
        # ...and takes a pitch angle and a yaw rate in the command (degrees).
        yaw_rate_deg_s = math.degrees(0.5)
        assert g.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0.0, math.nan, math.nan,
                         yaw_rate_deg_s, 0) == 0  # fmt: skip
        g.wait(
            "GIMBAL_DEVICE_ATTITUDE_STATUS",
            lambda m: (
                physics.euler_from_quaternion(m.q)[2] > math.radians(60)
                and abs(physics.euler_from_quaternion(m.q)[1]) < 1e-3
            ),
        )
        # Release: the manager reports nobody in control again.
        assert g.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, -3, -3, -1, -1) == 0
        assert g.vehicle.state.gimbal_primary_control == (0, 0)


def test_latency_hook_delays_replies() -> None:
    with link(Flavour.ARDUPILOT) as g:
        g.vehicle.set_latency(0.5)
        sent_at_s = g.vehicle.state.time_s
        g.conn.mav.command_long_send(1, 1, 31337, 0, 0, 0, 0, 0, 0, 0, 0)
        g.wait("COMMAND_ACK", lambda m: m.command == 31337)
        # Vehicle time, not wall time: the ack left no earlier than 0.5 s after the request.
        assert g.vehicle.state.time_s - sent_at_s >= 0.5
        with pytest.raises(ValueError):
            g.vehicle.set_latency(-1.0)


def test_vehicle_binds_loopback_and_stops_cleanly() -> None:
    vehicle = MockVehicle(VehicleConfig(gcs_port=free_port(), **INSTANT))
    assert vehicle._sock.getsockname()[0] == "127.0.0.1"
    vehicle.start()
    thread = vehicle._thread
    assert thread is not None and thread.is_alive()
    vehicle.stop()
    assert not thread.is_alive()
    assert vehicle._sock.fileno() == -1


def test_type_mask_decoding() -> None:
    enc = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    accel_only = (
        0b111  # ignore position
        | 0b111 << 3  # ignore velocity
        | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    )
    msg = enc.set_position_target_local_ned_encode(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, accel_only, 1, 2, 3, 4, 5, 6, 0.5, -0.5, 0.25, 1.0, 0.3
    )
    target = vehicle_module.target_from_setpoint(msg)
    assert target.position_ned_m == (None, None, None)
    assert target.velocity_ned_m_s == (None, None, None)
    assert target.accel_ned_m_s2 == (0.5, -0.5, 0.25)
    assert target.yaw_rad is None and target.yaw_rate_rad_s == pytest.approx(0.3)
    # The force bit turns the acceleration fields into forces, which the mock ignores.
    forced = enc.set_position_target_local_ned_encode(
        0, 1, 1, mav.MAV_FRAME_LOCAL_NED, 0b1010_0011_1111, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0
    )
    assert vehicle_module.target_from_setpoint(forced).accel_ned_m_s2 == (None, None, None)


def test_ardupilot_refusals_and_forced_disarm_in_air() -> None:
    with link(Flavour.ARDUPILOT) as g:
        g.vehicle.set_position_estimate_valid(False)
        # Disarmed, any mode is taken (the firmware: GUIDED at once); armed without a
        # position, a mode that needs one is refused.
        assert g.set_mode("GUIDED") == mav.MAV_RESULT_ACCEPTED
        assert g.set_mode("STABILIZE") == mav.MAV_RESULT_ACCEPTED  # needs no position
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert g.set_mode("GUIDED") == mav.MAV_RESULT_FAILED
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_ACCEPTED
        g.vehicle.set_position_estimate_valid(True)
        ardupilot_airborne(g, 4.0)
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mav.MAV_RESULT_DENIED
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == mav.MAV_RESULT_ACCEPTED
        # Motors off in the air: it falls and ends up on the ground.
        g.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)
        assert g.vehicle.state.position_ned_m[2] == 0.0


def test_px4_moving_setpoint_with_velocity_feed_forward_and_yaw() -> None:
    with link(Flavour.PX4) as g:
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        speed = 1.5
        yaw_goal = math.radians(90)

        def send_at(t_s: float, v_m_s: float = speed) -> None:
            mask = (
                0b111 << 6  # no acceleration
                | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
            )
            g.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask,
                v_m_s * t_s, 0, -3, v_m_s, 0, 0, 0, 0, 0, yaw_goal, 0,
            )  # fmt: skip

        # Hover at the start of the line first (stream long enough for OFFBOARD).
        g.wait(
            "LOCAL_POSITION_NED", lambda m: m.time_boot_ms > 1500, each=lambda: send_at(0.0, 0.0)
        )
        assert g.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
        g.wait(
            "LOCAL_POSITION_NED",
            lambda m: abs(m.z + 3) < 0.1 and abs(m.x) < 0.1,
            timeout_s=15,
            each=lambda: send_at(0.0, 0.0),
        )
        t0_ms = g.vehicle.state.time_s * 1000.0
        errors: list[float] = []

        def along() -> None:
            send_at(g.vehicle.state.time_s - t0_ms / 1000.0)

        def track(m: Any) -> bool:
            t = (m.time_boot_ms - t0_ms) / 1000.0
            if t > 0:
                errors.append(speed * t - m.x)
            return t > 6.0

        g.wait("LOCAL_POSITION_NED", track, timeout_s=15, each=along)
        late = errors[len(errors) // 2 :]
        # PX4's airframe drags (SIH) and its position control takes the drag up with the
        # velocity integrator only: PX4 v1.16.2 SITL flew 0.6 m behind a 1.3 m/s ramp with
        # position, velocity and acceleration set (sitl.physics.PX4_SIH_COPTER); the mock
        # lags this 1.5 m/s line as steadily, by about as much.
        assert max(errors) > 0.05
        assert min(late) > 0.3 and max(late) < 1.0, (min(late), max(late))
        att = g.wait("ATTITUDE")
        assert att.yaw == pytest.approx(yaw_goal, abs=0.05)


def test_garbage_parameters_do_not_kill_the_vehicle() -> None:
    with link(Flavour.ARDUPILOT) as g:
        # NaN message id, broadcast component: the mock has to look the owner up.
        g.conn.mav.command_long_send(1, 0, mav.MAV_CMD_REQUEST_MESSAGE, 0, *[math.nan] * 7)
        g.conn.mav.command_long_send(1, 0, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1e30, *[0] * 6)
        assert g.command(31337) == mav.MAV_RESULT_UNSUPPORTED  # still answering
        state = g.vehicle.state
        assert state.counters.commands == 3
        assert state.counters.malformed == 1  # the NaN id: dropped, nothing acked
        assert not all(c.all_finite for c in state.commands)


def test_gimbal_yaw_lock_holds_earth_heading_while_the_vehicle_turns() -> None:
    with link(Flavour.PX4) as g:
        assert g.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        lock = mav.GIMBAL_MANAGER_FLAGS_YAW_LOCK
        assert g.command(mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, 0.0, 0.0, math.nan, math.nan,
                         lock) == 0  # fmt: skip
        mask = 0b111 << 6 | mav.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE

        def turn() -> None:  # stay on the ground, face east
            g.conn.mav.set_position_target_local_ned_send(
                0, 1, 1, mav.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, 0, 0, 0, 0, 0, 0, math.pi / 2, 0
            )

        g.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms > 1500, each=turn)
        assert g.set_mode("OFFBOARD") == mav.MAV_RESULT_ACCEPTED
        g.wait("ATTITUDE", lambda m: abs(m.yaw - math.pi / 2) < 0.01, timeout_s=10, each=turn)
        status = g.wait(
            "GIMBAL_DEVICE_ATTITUDE_STATUS",
            lambda m: abs(physics.euler_from_quaternion(m.q)[2]) < 0.02,
            each=turn,
        )
        assert status.flags & mav.GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
        assert g.vehicle.state.gimbal_yaw_rad == pytest.approx(-math.pi / 2, abs=0.02)
