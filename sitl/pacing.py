"""What the simulated Zenoh nodes share: their settings' checks and their paced loop."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable


def check_node_settings(rate_hz: float, prefix: str, error: type[ValueError]) -> None:
    """A node's rate must be positive and its key prefix non-empty without an edge '/'."""
    if not rate_hz > 0.0:
        raise error(f"rate_hz must be > 0, got {rate_hz}")
    if not prefix or prefix.startswith("/") or prefix.endswith("/"):
        raise error(f"prefix {prefix!r} must be a non-empty key without edge '/'")


async def run_paced(stop: asyncio.Event, rate_hz: float, tick: Callable[[], None]) -> None:
    """Call ``tick`` at ``rate_hz`` (loop time) until ``stop`` is set, the first at once.

    A loop that falls behind (a slow machine) skips the missed ticks rather than bursting
    to catch up: what the nodes publish is a rate, not a count. ``stop`` wakes it at once.
    """
    loop = asyncio.get_running_loop()
    period_s = 1.0 / rate_hz
    next_tick = loop.time()
    while not stop.is_set():
        tick()
        next_tick += period_s
        delay = next_tick - loop.time()
        if delay < 0.0:
            next_tick, delay = loop.time(), 0.0
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(stop.wait(), delay)
