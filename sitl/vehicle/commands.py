"""The command protocol: COMMAND_LONG / COMMAND_INT routed to a component, then acked.

A command to component 0 goes to the component that owns it (the camera's, or the
owner of the message a stream command names). Each is acked from the component it
went to; an accepted request is answered with its message after the ack.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.vehicle.camera import REQUEST_COMMANDS, CameraService
from sitl.vehicle.config import AUTOPILOT_COMPID, CAMERA_COMPID, COMPONENTS, GIMBAL_COMPID
from sitl.vehicle.context import VehicleContext
from sitl.vehicle.gimbal import GimbalService
from sitl.vehicle.heartbeat import HeartbeatService
from sitl.vehicle.position import PositionControl
from sitl.vehicle.telemetry import STREAM_COMMANDS, MessageStreams

_CAMERA_COMMANDS = (mav.MAV_CMD_SET_CAMERA_ZOOM, mav.MAV_CMD_SET_CAMERA_FOCUS)


class CommandService:
    def __init__(
        self,
        ctx: VehicleContext,
        flight: PositionControl,
        heartbeat: HeartbeatService,
        gimbal: GimbalService,
        camera: CameraService,
        streams: MessageStreams,
    ) -> None:
        self.ctx = ctx
        self.flight = flight
        self.heartbeat = heartbeat
        self.gimbal = gimbal
        self.camera = camera
        self.streams = streams

    def on_command(self, msg: Any, is_int: bool) -> None:
        self.ctx.bump(commands=1)
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            p += [float(msg.x), float(msg.y), float(msg.z)]
        else:
            p += [msg.param5, msg.param6, msg.param7]
        component = int(msg.target_component)
        cmd = int(msg.command)
        if component == 0:
            component = self._owner_of_command(cmd, p)
        if component not in COMPONENTS:
            return
        if component == CAMERA_COMPID:
            result = self.camera.command(cmd, p)
            if result is None:
                result = self.streams.command(cmd, p, CAMERA_COMPID)
        elif component == GIMBAL_COMPID:
            result = self.streams.command(cmd, p, GIMBAL_COMPID)
        else:
            result = self._autopilot_command(cmd, p)
        self.ctx.enc[component].command_ack_send(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )
        if result == mav.MAV_RESULT_ACCEPTED and (
            cmd == mav.MAV_CMD_REQUEST_MESSAGE or cmd in REQUEST_COMMANDS
        ):
            self.streams.send(REQUEST_COMMANDS.get(cmd, int(p[0])))

    def _owner_of_command(self, cmd: int, p: list[float]) -> int:
        if cmd in _CAMERA_COMMANDS:
            return CAMERA_COMPID
        if cmd in STREAM_COMMANDS:
            owner = self.streams.owner(int(p[0]))
            return owner if owner is not None else AUTOPILOT_COMPID
        return AUTOPILOT_COMPID

    def _autopilot_command(self, cmd: int, p: list[float]) -> int:
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.flight.arm_command(p)
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            return self.flight.takeoff_command(p[6])
        if cmd == mav.MAV_CMD_NAV_LAND:
            return self.flight.land_command()
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            return self.heartbeat.do_set_mode_command(p)
        if cmd == mav.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE:
            return self.gimbal.configure_command(p)
        if cmd == mav.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            return self.gimbal.pitchyaw_command(p)
        return self.streams.command(cmd, p, AUTOPILOT_COMPID)
