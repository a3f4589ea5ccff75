"""Heartbeat and modes: each component's HEARTBEAT, and mode changes asked over MAVLink.

The autopilot's HEARTBEAT carries the mode (its number is the profile's) and the
armed and guided flags; the gimbal and the camera announce themselves beside it.
"""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.vehicle.config import CAMERA_COMPID, GIMBAL_COMPID
from sitl.vehicle.context import VehicleContext
from sitl.vehicle.position import PositionControl
from sitl.vehicle.profiles.base import ModeKind


class HeartbeatService:
    def __init__(self, ctx: VehicleContext, flight: PositionControl) -> None:
        self.ctx = ctx
        self.flight = flight
        self.next_s = ctx.sim_s
        self.dropped = False  # a fault hook: no HEARTBEAT from any component

    def send_due(self) -> None:
        now = self.ctx.sim_s
        if now >= self.next_s:
            self.next_s = now + 1.0 / self.ctx.config.heartbeat_rate_hz
            if not self.dropped:
                self._send()

    def _send(self) -> None:
        flight, profile = self.flight, self.ctx.profile
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if flight.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if flight.kind is ModeKind.GUIDED:
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        status = mav.MAV_STATE_ACTIVE if flight.armed else mav.MAV_STATE_STANDBY
        self.ctx.autopilot.heartbeat_send(
            mav.MAV_TYPE_QUADROTOR,
            profile.mav_autopilot,
            base,
            profile.custom_mode(flight.mode),
            status,
        )
        self.ctx.enc[GIMBAL_COMPID].heartbeat_send(
            mav.MAV_TYPE_GIMBAL, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )
        self.ctx.enc[CAMERA_COMPID].heartbeat_send(
            mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
        )
        self.ctx.bump(heartbeats_sent=3)

    # ----------------------------------------------------------------- modes
    def on_set_mode(self, msg: Any) -> None:
        """The legacy SET_MODE message (custom_mode as HEARTBEAT carries it)."""
        custom = int(msg.custom_mode)
        mode = self.ctx.profile.mode_from_numbers(
            custom, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
        )
        result = self.flight.request_mode(mode)
        if self.ctx.profile.acks_set_mode:
            # Acked with the message id as the command.
            self.ctx.autopilot.command_ack_send(
                mav.MAVLINK_MSG_ID_SET_MODE,
                result,
                0,
                0,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
            )

    def do_set_mode_command(self, p: list[float]) -> int:
        """MAV_CMD_DO_SET_MODE: base mode, custom mode (or PX4 main mode), sub mode."""
        if not all(math.isfinite(v) for v in p[:3]):
            return int(mav.MAV_RESULT_DENIED)
        if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return int(mav.MAV_RESULT_UNSUPPORTED)
        mode = self.ctx.profile.mode_from_numbers(int(p[1]), int(p[1]), int(p[2]))
        return self.flight.request_mode(mode)
