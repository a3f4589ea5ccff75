"""What every service of the mock shares: settings, profile, vehicle time, encoders, log.

One instance per vehicle, used by its worker thread only (the pymavlink encoders'
sequence counters are not locked); the vehicle's public methods reach it under the
vehicle's lock.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.physics import CopterLimits
from sitl.vehicle.config import AUTOPILOT_COMPID, COMPONENTS, SYSTEM_ID, VehicleConfig
from sitl.vehicle.link import Link
from sitl.vehicle.records import Counters, ReceivedCommand, numeric_fields

if TYPE_CHECKING:
    from sitl.vehicle.profiles.base import FirmwareProfile


class VehicleContext:
    """The shared state of one mock vehicle's services."""

    def __init__(
        self, config: VehicleConfig, profile: FirmwareProfile, link: Link, boot_s: float
    ) -> None:
        self.config = config
        self.profile = profile
        self.copter_limits: CopterLimits = (
            config.copter if config.copter is not None else profile.copter_limits
        )
        self.enc = {c: mav.MAVLink(link, srcSystem=SYSTEM_ID, srcComponent=c) for c in COMPONENTS}
        self.boot_s = boot_s
        self.sim_s = boot_s
        self.counters = Counters()
        self.log: list[ReceivedCommand] = []
        #: The EKF's own verdict on its position (a fault hook can clear it).
        self.position_flag = True

    @property
    def autopilot(self) -> mav.MAVLink:
        """The encoder of the autopilot component."""
        return self.enc[AUTOPILOT_COMPID]

    def since_boot_s(self) -> float:
        return self.sim_s - self.boot_s

    def time_boot_ms(self) -> int:
        return int(self.since_boot_s() * 1000.0) & 0xFFFFFFFF

    @property
    def position_valid(self) -> bool:
        """The EKF has an absolute position (when, after boot, is the profile's)."""
        return self.profile.position_valid(self.position_flag, self.since_boot_s(), self.config)

    @property
    def prearm_ok(self) -> bool:
        """The health checks pass (and there is a position): arming is allowed."""
        return self.position_valid and self.since_boot_s() >= self.config.prearm_after_s

    def bump(self, **deltas: int) -> None:
        current = self.counters
        values = {k: getattr(current, k) + v for k, v in deltas.items()}
        self.counters = Counters(**{**current.__dict__, **values})

    def record(self, msg: Any, name: str | None = None) -> None:
        self.log.append(
            ReceivedCommand(
                time_s=self.since_boot_s(),
                source_system=msg.get_srcSystem(),
                source_component=msg.get_srcComponent(),
                target_component=int(getattr(msg, "target_component", 0)),
                name=name or msg.get_type(),
                values=numeric_fields(msg),
            )
        )

    @property
    def current_sender(self) -> tuple[int, int]:
        """The (system, component) of the message being handled (the last recorded)."""
        last = self.log[-1]
        return (last.source_system, last.source_component)

    def status_text(self, severity: int, text: str) -> None:
        self.autopilot.statustext_send(severity, text.encode()[:50])
