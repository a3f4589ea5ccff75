"""The parameter protocol: PARAM_REQUEST_READ for the parameters cinepilot reads.

Which parameters exist, their values, types and encoding are the profile's (each
firmware's defaults); an unknown name gets no answer, as on both firmwares.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.vehicle.config import AUTOPILOT_COMPID
from sitl.vehicle.context import VehicleContext


class ParameterService:
    def __init__(self, ctx: VehicleContext) -> None:
        self.ctx = ctx
        self.profile = ctx.profile

    def on_request(self, msg: Any) -> None:
        if msg.target_component not in (0, AUTOPILOT_COMPID):
            return
        name = msg.param_id if isinstance(msg.param_id, str) else bytes(msg.param_id).decode()
        name = name.split("\0", 1)[0]
        ints, floats = self.profile.int_params, self.profile.float_params
        if name in floats:
            self.ctx.autopilot.param_value_send(
                name.encode(), floats[name], mav.MAV_PARAM_TYPE_REAL32, len(ints) + len(floats),
                len(ints) + list(floats).index(name),
            )  # fmt: skip
            return
        if name not in ints:
            return
        self.ctx.autopilot.param_value_send(
            name.encode(),
            self.profile.int_param_value(ints[name]),
            self.profile.int_param_type,
            len(ints),
            list(ints).index(name),
        )
