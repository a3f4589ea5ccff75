"""What every part of the daemon is given: its options, and the host it runs in.

The parts (inputs, vehicle state, planner, commander, autopilot, status) never own the
clock, the flight log, the vehicle link or the bus: the :class:`Host` does (the
:class:`~cinepilot.daemon.service.Daemon`), so a test can run a part on a settable
clock with recorded events, and the link and the bus are opened and closed in one place.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from cinepilot.adapters.vehicle import VehicleLink
from cinepilot.adapters.zenoh_bus import ZenohBus
from cinepilot.daemon.controller import PlanMargins


@dataclass(frozen=True)
class DaemonOptions:
    """How this run of the service behaves beyond the config file."""

    log_dir: Path = Path("cinepilot-logs")
    #: The daemon's clock is ``time.time() - epoch_s``; track stamps must use the same.
    epoch_s: float = 0.0
    #: Stop after this long (the simulator); None: until SIGTERM.
    duration_s: float | None = None
    #: Arm, take off and switch to the guided mode (only where the config allows it).
    autostart: bool = False
    #: Land when the duration is over (only where the config allows it).
    land_at_end: bool = False
    baseline: bool = False
    setpoint_hz: float = 20.0
    status_hz: float = 2.0
    state_max_age_s: float = 0.5
    lens_max_age_s: float = 1.0
    px4_takeover_lockout_s: float = 5.0
    # The plan's margins inside the limits (cinepilot.daemon.controller.PlanMargins says
    # what each is for); the offline evaluation flies PlanMargins' defaults too.
    distance_margin_m: float = PlanMargins.distance_margin_m
    vehicle_lag_s: float = PlanMargins.vehicle_lag_s
    altitude_margin_m: float = PlanMargins.altitude_margin_m
    #: Print events on stdout (the service's journal); always in the flight log.
    echo_events: bool = True


class DaemonError(RuntimeError):
    """The service could not start (config, link or bus)."""


class Host(Protocol):
    """The daemon as its parts see it. ``link`` and ``bus`` are None until opened."""

    link: VehicleLink | None
    bus: ZenohBus | None

    def now(self) -> float:
        """The daemon's clock, s (track and lens stamps are on it)."""
        ...

    def event(self, kind: str, text: str) -> None:
        """A line in the flight log's events (and the journal)."""
        ...

    def log(self, channel: str, payload: dict[str, Any]) -> None:
        """A message on a flight-log channel, stamped now."""
        ...


async def wait_until(predicate: Callable[[], bool], timeout_s: float) -> bool:
    """Poll ``predicate`` at 20 Hz for up to ``timeout_s`` (monotonic); whether it held.

    For conditions of the vehicle that the link has no event for (an altitude reached).
    """
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        await asyncio.sleep(0.05)
    return True
