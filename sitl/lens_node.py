"""The simulated lens on Zenoh: takes ``<prefix>/lens/command``, publishes ``<prefix>/lens/state``.

It stands in for the lens controller of SPEC section 1 (follow-focus/zoom/iris motors). One
asyncio task paces the telemetry; commands arrive on a Zenoh thread and are handed to the
loop by :class:`cinepilot.adapters.zenoh_session.SampleBridge`, so the simulator is only ever
touched from the loop's thread. Bad commands are dropped and counted by reason, never
raised: a lens controller must not stop over one bad message.
"""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import Callable

import zenoh

from cinepilot.adapters.zenoh_session import (
    SampleBridge,
    declare_bridged_subscriber,
)
from cinepilot.messages.lens import MessageError, encode, parse_lens_command
from sitl.lens import LensSim
from sitl.pacing import check_node_settings, run_paced
from sitl.vehicle import MonotonicClock

DEFAULT_PREFIX = "cinepilot/sim"


class LensNodeError(ValueError):
    """A lens node was configured with impossible settings."""


class LensNode:
    """Runs a :class:`LensSim` on a Zenoh session until told to stop.

    ``clock`` returns the shared simulation time [s] (default: seconds since this node was
    built); it stamps the telemetry and advances the simulator. ``rate_hz`` is the
    telemetry rate in wall-clock time.
    """

    def __init__(
        self,
        session: zenoh.Session,
        sim: LensSim,
        *,
        prefix: str = DEFAULT_PREFIX,
        rate_hz: float = 20.0,
        clock: Callable[[], float] | None = None,
        queue_size: int = 64,
    ) -> None:
        check_node_settings(rate_hz, prefix, LensNodeError)
        self.session = session
        self.sim = sim
        self.command_key = f"{prefix}/lens/command"
        self.state_key = f"{prefix}/lens/state"
        self.rate_hz = rate_hz
        self.clock = clock if clock is not None else MonotonicClock().now_s
        self.queue_size = queue_size
        #: Set once the subscriber and the publisher are declared.
        self.ready = asyncio.Event()
        self.rejects: Counter[str] = Counter()
        self.commands_accepted = 0
        self.states_published = 0
        self.commands_dropped = 0  # queue overflow: the loop fell behind the commands
        self._last_s: float | None = None

    async def run(self, stop: asyncio.Event) -> None:
        """Serve until ``stop`` is set; undeclares everything on the way out."""
        loop = asyncio.get_running_loop()
        bridge = SampleBridge(loop, self.queue_size)
        publisher = self.session.declare_publisher(self.state_key)
        subscriber = declare_bridged_subscriber(self.session, self.command_key, bridge)
        consumer = asyncio.create_task(self._consume(bridge), name="lens-commands")

        def publish() -> None:
            now_s = self._advance()
            if not self.sim.silent:
                publisher.put(encode(self.sim.state(stamp_s=now_s)))
                self.states_published += 1

        try:
            self._last_s = self.clock()
            self.ready.set()
            await run_paced(stop, self.rate_hz, publish)
        finally:
            consumer.cancel()
            await asyncio.gather(consumer, return_exceptions=True)
            subscriber.undeclare()
            publisher.undeclare()
            self.commands_dropped = bridge.dropped
            self.ready.clear()

    def _advance(self) -> float:
        """Step the simulator up to the clock's now; returns now [s]."""
        now_s = self.clock()
        last_s = now_s if self._last_s is None else self._last_s
        # A clock that steps back (never, for a monotonic one) must not run time backwards.
        self.sim.step(max(0.0, now_s - last_s))
        self._last_s = max(now_s, last_s)
        return now_s

    async def _consume(self, bridge: SampleBridge) -> None:
        while True:
            sample = await bridge.get()
            try:
                command = parse_lens_command(sample.payload)
            except MessageError as exc:
                self.rejects[exc.reason.value] += 1
                continue
            # Bring the lens to the present first, so the command starts from now.
            self._advance()
            self.sim.command(command)
            self.commands_accepted += 1
