"""The daemon's status: composed from each part's own section, published and logged.

Each part reports its own health (the vehicle state its ``link`` section with the
autopilot part's readiness, the target input its ``targets``, the planner its ``solve``
and ``costs``, the inputs' registry its ``rejects``, the controller its ``clamps``), and
:meth:`StatusReporter.compose` only puts them together as a
:class:`~cinepilot.messages.status.Status`. The status loop sends it on ``status`` at
``status_hz``, logs it, says a progress line every :data:`PROGRESS_PERIOD_S`, tells
systemd, and feeds the watchdog from the control loop's health, not from a timer.
"""

from __future__ import annotations

import asyncio
import math

from cinepilot.daemon.autopilot import Autopilot
from cinepilot.daemon.commander import Commander
from cinepilot.daemon.engagement import Engagement
from cinepilot.daemon.inputs import InputRegistry, TargetInput
from cinepilot.daemon.planner import Planner
from cinepilot.daemon.sdnotify import SdNotifier
from cinepilot.daemon.shared import FlightPart, Shared
from cinepilot.messages.status import InputsHealth, Status
from cinepilot.recorder import channels as ch
from cinepilot.recorder.mcap_log import FlightRecorder

#: Seconds between two ``progress`` events (script time, sequence, state, last solve).
PROGRESS_PERIOD_S = 2.0


class StatusReporter(FlightPart):
    """Puts the parts' sections together; :meth:`run` is the status task."""

    def __init__(
        self,
        shared: Shared,
        *,
        autopilot: Autopilot,
        targets: TargetInput,
        inputs: InputRegistry,
        planner: Planner,
        commander: Commander,
        notifier: SdNotifier,
    ) -> None:
        super().__init__(shared)
        self.autopilot = autopilot
        self.targets = targets
        self.inputs = inputs
        self.planner = planner
        self.commander = commander
        self.notifier = notifier

    def compose(self) -> Status:
        now = self.host.now()
        tel = self.state.telemetry
        readiness = self.autopilot.readiness()
        decision = self.commander.decision
        bus = self.host.bus
        return Status(
            stamp_s=now,
            engaged=decision.state is Engagement.ENGAGED,
            state=decision.state.value,
            reason=decision.reason,
            shot=self.script.script.name,
            script_time_s=self.script.time_s(now),
            position_ned_m=(
                list(tel.local_position.position_ned_m) if tel and tel.local_position else None
            ),
            link=self.state.link_health(
                readiness.ready, readiness.waiting_for, self.autopilot.identity()
            ),
            inputs=InputsHealth(
                targets=self.targets.health(now),
                lens_lost=self.state.lens_lost,
                bus_dropped=bus.dropped if bus else 0,
            ),
            rejects=dict(self.inputs.rejects),
            clamps=dict(self.controller.clamps),
            solve=self.planner.health(),
            costs=self.planner.costs(),
            counters=dict(self.counters),
        )

    def progress_line(self, st: Status) -> str:
        """One compact line: script time, sequence, engagement state, last solve time."""
        t, seq = st.script_time_s, self.script.sequence_name(st.stamp_s)
        last = st.solve.last_ms
        return (f"t={'-' if t is None else f'{t:.1f}'} s seq={seq or '-'} "
                f"state={st.state} solve={'-' if last is None else f'{last:.0f}'} ms "
                f"failures={st.solve.failures}")  # fmt: skip

    async def run(self, status_hz: float, recorder: FlightRecorder | None) -> None:
        period = 1.0 / status_hz
        watchdog = self.notifier.watchdog_interval_s()
        progress_at = -math.inf
        while True:
            await asyncio.sleep(min(period, watchdog) if watchdog else period)
            # Forget long-unseen targets even while no track arrives.
            self.targets.maintain(self.host.now())
            st = self.compose()
            if st.stamp_s - progress_at >= PROGRESS_PERIOD_S:
                progress_at = st.stamp_s
                self.host.event("progress", self.progress_line(st))
            body = st.to_dict()
            del body["schema"]  # the bus adds it
            if self.host.bus is not None:
                self.host.bus.publish_status(body)
            self.host.log(ch.STATUS, {"stamp_s": st.stamp_s, "engaged": st.engaged,
                                      "reason": st.reason, "state": st.state})  # fmt: skip
            self.host.log(ch.HEALTH, {"stamp_s": st.stamp_s, "inputs": body["inputs"],
                                      "link": body["link"], "solve": body["solve"]})  # fmt: skip
            self.notifier.status(f"{st.state}: {st.reason}")
            if self.planner.alive(self.host.now()) or self.state.snapshot() is None:
                self.notifier.watchdog()
            if recorder is not None:
                recorder.flush_if_due()
