"""Telemetry: the autopilot's state messages, and the streams that send every message.

:class:`MessageStreams` holds the registry msgid -> (owning component, encoder) that
each service contributes to, the stream schedule (the profile's defaults, then
REQUEST_MESSAGE / SET_MESSAGE_INTERVAL), and sends what is due.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import physics
from sitl.vehicle.config import (
    AUTOPILOT_COMPID,
    EARTH_RADIUS_M,
    ORIGIN_ALT_M,
    ORIGIN_LAT_DEG,
    ORIGIN_LON_DEG,
)
from sitl.vehicle.context import VehicleContext
from sitl.vehicle.position import PositionControl

Builders = dict[int, tuple[int, Callable[[], Any]]]
STREAM_COMMANDS = (mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_SET_MESSAGE_INTERVAL)


class AutopilotTelemetry:
    """The autopilot component's state messages, read from the flight state."""

    def __init__(self, ctx: VehicleContext, flight: PositionControl) -> None:
        self.ctx = ctx
        self.flight = flight

    def builders(self) -> Builders:
        out: Builders = {
            mav.MAVLINK_MSG_ID_SYS_STATUS: (AUTOPILOT_COMPID, self._sys_status),
            mav.MAVLINK_MSG_ID_ATTITUDE: (AUTOPILOT_COMPID, self._attitude),
            mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: (AUTOPILOT_COMPID, self._attitude_q),
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (AUTOPILOT_COMPID, self._local_position),
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (AUTOPILOT_COMPID, self._global_position),
            mav.MAVLINK_MSG_ID_HOME_POSITION: (AUTOPILOT_COMPID, self._home),
            mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: (AUTOPILOT_COMPID, self._origin),
            mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (AUTOPILOT_COMPID, self._ext_state),
            mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION: (AUTOPILOT_COMPID, self._version),
        }
        if self.ctx.profile.reports_ekf:
            out[mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT] = (AUTOPILOT_COMPID, self._ekf_status)
        return out

    def withheld(self, msgid: int) -> bool:
        """A message the autopilot does not send now (no local position without an EKF)."""
        return (
            msgid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED
            and self.ctx.profile.local_position_needs_estimate
            and not self.ctx.position_valid
        )

    def _global(self) -> tuple[int, int, float]:
        n, e, d = self.flight.copter.position_ned_m
        lat = ORIGIN_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
        lon = ORIGIN_LON_DEG + math.degrees(
            e / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG)))
        )
        return round(lat * 1e7), round(lon * 1e7), ORIGIN_ALT_M - d

    def _sys_status(self) -> Any:
        sensors = (
            mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mav.MAV_SYS_STATUS_SENSOR_GPS
        )
        valid = self.ctx.position_valid
        health = sensors if valid else sensors & ~mav.MAV_SYS_STATUS_SENSOR_GPS
        present_prearm, health_prearm = self.ctx.profile.prearm_bits(self.ctx.prearm_ok)
        return self.ctx.autopilot.sys_status_encode(
            sensors | present_prearm, sensors, health | health_prearm, 100, 16000, 500, 90,
            0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def _ekf_status(self) -> Any:
        # ArduPilot's flags: 0xa7 (attitude, velocities, vertical position, constant
        # position mode) until the EKF uses GPS, then 0x33f (absolute position), as the
        # firmware reports them.
        flags = 0x33F if self.ctx.position_valid else 0xA7
        return self.ctx.autopilot.ekf_status_report_encode(flags, 0.01, 0.01, 0.01, 0.0, 0.0, 0.0)

    def _attitude(self) -> Any:
        c = self.flight.copter
        roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
        return self.ctx.autopilot.attitude_encode(
            self.ctx.time_boot_ms(), roll, pitch, c.yaw_rad, 0.0, 0.0, c.yaw_rate_rad_s
        )

    def _attitude_q(self) -> Any:
        c = self.flight.copter
        roll, pitch = physics.attitude_from_accel(c.accel_ned_m_s2, c.yaw_rad)
        q = physics.quaternion_from_euler(roll, pitch, c.yaw_rad)
        return self.ctx.autopilot.attitude_quaternion_encode(
            self.ctx.time_boot_ms(), q[0], q[1], q[2], q[3], 0.0, 0.0, c.yaw_rate_rad_s, [0.0] * 4
        )

    def _local_position(self) -> Any:
        c = self.flight.copter
        (x, y, z), (vx, vy, vz) = c.position_ned_m, c.velocity_ned_m_s
        return self.ctx.autopilot.local_position_ned_encode(
            self.ctx.time_boot_ms(), x, y, z, vx, vy, vz
        )

    def _global_position(self) -> Any:
        c = self.flight.copter
        lat, lon, alt = self._global()
        vn, ve, vd = c.velocity_ned_m_s
        hdg = round(math.degrees(c.yaw_rad) % 360.0 * 100) % 36000
        return self.ctx.autopilot.global_position_int_encode(
            self.ctx.time_boot_ms(),
            lat,
            lon,
            round(alt * 1000),
            round(-c.position_ned_m[2] * 1000),
            round(vn * 100),
            round(ve * 100),
            round(vd * 100),
            hdg,
        )

    def _origin_fields(self) -> tuple[int, int, int]:
        return round(ORIGIN_LAT_DEG * 1e7), round(ORIGIN_LON_DEG * 1e7), round(ORIGIN_ALT_M * 1000)

    def _home(self) -> Any:
        return self.ctx.autopilot.home_position_encode(
            *self._origin_fields(), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int(self.ctx.since_boot_s() * 1e6),
        )  # fmt: skip

    def _origin(self) -> Any:
        return self.ctx.autopilot.gps_global_origin_encode(
            *self._origin_fields(), int(self.ctx.since_boot_s() * 1e6)
        )

    def _ext_state(self) -> Any:
        return self.ctx.autopilot.extended_sys_state_encode(
            mav.MAV_VTOL_STATE_UNDEFINED, self.flight.landed_state()
        )

    def _version(self) -> Any:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_COMPONENT_IMPLEMENTS_GIMBAL_MANAGER
        )
        return self.ctx.autopilot.autopilot_version_encode(
            caps, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 1, [0] * 18
        )


class MessageStreams:
    """Every message the mock can send, who sends it, and which are streamed how often."""

    def __init__(
        self, ctx: VehicleContext, builders: Builders, withheld: Callable[[int], bool]
    ) -> None:
        self.ctx = ctx
        self.builders = builders
        self._withheld = withheld
        #: msgid -> (interval_s, next_s)
        self.streams: dict[int, tuple[float, float]] = {
            msgid: (1.0 / hz, ctx.sim_s) for msgid, hz in ctx.profile.default_streams_hz.items()
        }

    def owner(self, msgid: int) -> int | None:
        entry = self.builders.get(msgid)
        return entry[0] if entry else None

    def send(self, msgid: int) -> None:
        entry = self.builders.get(msgid)
        if entry is None or self._withheld(msgid):
            return
        component, build = entry
        self.ctx.enc[component].send(build())

    def send_due(self) -> None:
        now = self.ctx.sim_s
        for msgid, (interval_s, next_s) in list(self.streams.items()):
            if now >= next_s:
                # Keep the phase, but never try to catch up a backlog of sends.
                self.streams[msgid] = (interval_s, max(next_s + interval_s, now))
                self.send(msgid)

    def command(self, cmd: int, p: list[float], component: int) -> int:
        """REQUEST_MESSAGE and SET_MESSAGE_INTERVAL for the messages this component owns."""
        if cmd not in STREAM_COMMANDS:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if not math.isfinite(p[0]):
            return int(mav.MAV_RESULT_DENIED)
        msgid = int(p[0])
        if self.owner(msgid) != component:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            interval_us = p[1]
            if not math.isfinite(interval_us):
                return int(mav.MAV_RESULT_DENIED)
            if interval_us < 0:
                self.streams.pop(msgid, None)
            elif interval_us == 0:
                self.streams[msgid] = (1.0, self.ctx.sim_s)  # "default rate": 1 Hz
            else:
                self.streams[msgid] = (interval_us * 1e-6, self.ctx.sim_s)
        return int(mav.MAV_RESULT_ACCEPTED)
