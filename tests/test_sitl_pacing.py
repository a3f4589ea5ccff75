"""The simulated nodes' paced loop and settings checks."""

from __future__ import annotations

import asyncio

import pytest

from sitl.pacing import check_node_settings, run_paced


class _Bad(ValueError):
    pass


def test_settings_are_checked_with_the_nodes_error() -> None:
    check_node_settings(10.0, "cinepilot/sim", _Bad)
    with pytest.raises(_Bad, match="rate_hz"):
        check_node_settings(0.0, "cinepilot/sim", _Bad)
    for prefix in ("", "/cinepilot", "cinepilot/"):
        with pytest.raises(_Bad, match="prefix"):
            check_node_settings(10.0, prefix, _Bad)


def test_ticks_until_stopped_and_never_bursts_after_a_stall() -> None:
    async def main() -> tuple[int, list[float]]:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()
        times: list[float] = []

        def tick() -> None:
            times.append(loop.time())
            if len(times) == 1:
                # A stall of ten periods: the next tick comes at once, the one after a
                # period later, not ten back to back.
                end = loop.time() + 0.2
                while loop.time() < end:
                    pass
            if len(times) == 3:
                stop.set()

        await run_paced(stop, 50.0, tick)
        return len(times), times

    count, times = asyncio.run(main())
    assert count == 3
    assert times[2] - times[1] >= 0.015  # one period (20 ms) apart, less scheduling slack
