"""The camera component: its zoom and focus motors, their commands and its messages."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl import physics
from sitl.physics import LensState
from sitl.vehicle.config import CAMERA_COMPID, GIMBAL_COMPID
from sitl.vehicle.context import VehicleContext

#: The camera's own request commands: accepted, the message is sent after the ack.
REQUEST_COMMANDS: dict[int, int] = {
    mav.MAV_CMD_REQUEST_CAMERA_INFORMATION: mav.MAVLINK_MSG_ID_CAMERA_INFORMATION,
    mav.MAV_CMD_REQUEST_CAMERA_SETTINGS: mav.MAVLINK_MSG_ID_CAMERA_SETTINGS,
}


def _motor_goal(
    kind: float,
    value: float,
    current: float,
    kinds: tuple[int, int, int],
    exact: Callable[[float], float],
) -> float | None:
    """A motor goal (0..1) from a value of one of ``kinds`` (in its unit, a percentage,
    a direction), or None for a kind the camera does not have."""
    exact_kind, range_kind, step_kind = kinds
    if kind == exact_kind:
        return exact(value)
    if kind == range_kind:
        return min(max(value / 100.0, 0.0), 1.0)
    if kind == step_kind:
        return current if value == 0 else float(value > 0)
    return None


_ZOOM_KINDS = (mav.ZOOM_TYPE_FOCAL_LENGTH, mav.ZOOM_TYPE_RANGE, mav.ZOOM_TYPE_CONTINUOUS)
_FOCUS_KINDS = (mav.FOCUS_TYPE_METERS, mav.FOCUS_TYPE_RANGE, mav.FOCUS_TYPE_CONTINUOUS)


class CameraService:
    """Lens state and goals; MAV_CMD_SET_CAMERA_ZOOM / _FOCUS; camera information."""

    def __init__(self, ctx: VehicleContext) -> None:
        self.ctx = ctx
        self.lens = LensState()
        self.zoom_goal = self.lens.zoom_pos
        self.focus_goal = self.lens.focus_pos

    def builders(self) -> dict[int, tuple[int, Callable[[], Any]]]:
        """The messages this service sends: msgid -> (component, encoder)."""
        return {
            mav.MAVLINK_MSG_ID_CAMERA_INFORMATION: (CAMERA_COMPID, self._msg_info),
            mav.MAVLINK_MSG_ID_CAMERA_SETTINGS: (CAMERA_COMPID, self._msg_settings),
        }

    @property
    def focal_length_mm(self) -> float:
        return physics.focal_mm_from_pos(self.lens.zoom_pos, self.ctx.config.lens)

    @property
    def focus_distance_m(self) -> float:
        return physics.focus_m_from_pos(self.lens.focus_pos, self.ctx.config.lens)

    def step(self, dt_s: float) -> None:
        self.lens = physics.step_lens(
            self.lens, self.zoom_goal, self.focus_goal, self.ctx.config.lens, dt_s
        )

    def command(self, cmd: int, p: list[float]) -> int | None:
        """A camera command's MAV_RESULT, or None if it is not one of the camera's own."""
        if cmd in REQUEST_COMMANDS:
            return int(mav.MAV_RESULT_ACCEPTED)
        if cmd not in (mav.MAV_CMD_SET_CAMERA_ZOOM, mav.MAV_CMD_SET_CAMERA_FOCUS):
            return None
        self.ctx.bump(camera_commands=1)
        lens = self.ctx.config.lens
        kind, value = p[0], p[1]
        if not math.isfinite(value):
            return int(mav.MAV_RESULT_DENIED)
        if cmd == mav.MAV_CMD_SET_CAMERA_ZOOM:
            goal = _motor_goal(kind, value, self.lens.zoom_pos, _ZOOM_KINDS,
                               lambda mm: physics.pos_from_focal_mm(mm, lens))  # fmt: skip
            if goal is not None:
                self.zoom_goal = goal
        else:
            if kind == mav.FOCUS_TYPE_METERS and value <= 0:
                return int(mav.MAV_RESULT_DENIED)
            goal = _motor_goal(kind, value, self.lens.focus_pos, _FOCUS_KINDS,
                               lambda m: physics.pos_from_focus_m(m, lens))  # fmt: skip
            if goal is not None:
                self.focus_goal = goal
        return int(mav.MAV_RESULT_ACCEPTED if goal is not None else mav.MAV_RESULT_UNSUPPORTED)

    def _msg_info(self) -> Any:
        caps = mav.CAMERA_CAP_FLAGS_HAS_BASIC_ZOOM | mav.CAMERA_CAP_FLAGS_HAS_BASIC_FOCUS
        return self.ctx.enc[CAMERA_COMPID].camera_information_encode(
            self.ctx.time_boot_ms(),
            b"cinepilot".ljust(32, b"\0"),
            b"sitl-lens".ljust(32, b"\0"),
            0,
            self.focal_length_mm,
            23.5,
            15.6,
            6000,
            4000,
            0,
            caps,
            0,
            b"",
            GIMBAL_COMPID,
            0,
        )

    def _msg_settings(self) -> Any:
        return self.ctx.enc[CAMERA_COMPID].camera_settings_encode(
            self.ctx.time_boot_ms(),
            mav.CAMERA_MODE_VIDEO,
            self.lens.zoom_pos * 100.0,
            self.lens.focus_pos * 100.0,
            0,
        )
