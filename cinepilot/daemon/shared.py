"""What the flight parts (planner, commander, autopilot, status) share, built once.

The host (clock, log, link, bus), the :class:`TickController` (tracker, script, plan
follower, clamp), the vehicle's state, the shot script's run and the one set of counters
the status reports. A part holds the bundle, not copies of its members, so every part
sees the same link once it is opened and the same script once a shot replaces it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from cinepilot.daemon.controller import TickController
from cinepilot.daemon.host import Host
from cinepilot.daemon.script_run import ScriptRun
from cinepilot.daemon.vehicle_state import VehicleState


@dataclass(frozen=True, eq=False)
class Shared:
    host: Host
    controller: TickController
    state: VehicleState
    script: ScriptRun
    counters: Counter[str]


class FlightPart:
    """A part of the daemon that flies: the shared bundle's members by name."""

    def __init__(self, shared: Shared) -> None:
        self.shared = shared
        self.host: Host = shared.host
        self.controller: TickController = shared.controller
        self.state: VehicleState = shared.state
        self.script: ScriptRun = shared.script
        self.counters: Counter[str] = shared.counters
