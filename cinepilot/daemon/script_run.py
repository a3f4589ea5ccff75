"""The shot script flown and when it started, shared by the planner, commander and status.

The script's clock starts when cinepilot first flies the vehicle (not at launch: a
vehicle that takes a minute to become ready must not eat the script's time), and again
when a shot message replaces the script.
"""

from __future__ import annotations

from cinepilot.daemon.controller import TickController
from cinepilot.shots.script import ShotScript


class ScriptRun:
    """The :class:`TickController`'s script and its start on the daemon's clock."""

    def __init__(self, controller: TickController) -> None:
        self._controller = controller
        #: When the script started (daemon clock, s); None before cinepilot first flies.
        self.start_s: float | None = None

    @property
    def script(self) -> ShotScript:
        return self._controller.script

    def replace(self, script: ShotScript, now_s: float) -> None:
        """Fly ``script`` from its beginning, from ``now_s`` on."""
        self._controller.script = script
        self.start_s = now_s

    def start(self, now_s: float) -> bool:
        """Start the script at ``now_s`` unless it has started; whether it did now."""
        if self.start_s is not None:
            return False
        self.start_s = now_s
        return True

    def time_s(self, now_s: float) -> float | None:
        """Seconds into the script at ``now_s`` (None before it starts)."""
        return None if self.start_s is None else now_s - self.start_s

    def sequence_name(self, now_s: float) -> str | None:
        t = self.time_s(now_s)
        return None if t is None else self.script.sequences[self.script.index_at(t)].name
