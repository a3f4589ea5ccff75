"""``cinepilot status [--follow] [--json]``: the daemon's status, once or as it changes.

One line per status (engagement and why, the shot and its time left, inputs, solver), or
the ``cinepilot/status/1`` object as JSON (one object per line with ``--follow``). Exit
status 1 when no status arrives within ``--timeout``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
from typing import Any

from cinepilot.tools.console import add_config_argument, load


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument("--follow", "-f", action="store_true", help="print every status")
    parser.add_argument("--json", action="store_true", help="the status objects as JSON")
    parser.add_argument("--timeout", type=float, default=5.0,
                        help="seconds to wait for a status (default 5)")  # fmt: skip


def status_line(status: dict[str, Any], script: Any) -> str:
    """One human line of a ``cinepilot/status/1`` object."""
    from cinepilot.console.view import timeline_view

    def n(v: Any, fmt: str = "{:.1f}") -> str:
        return "-" if not isinstance(v, int | float) else fmt.format(v)

    link = status.get("link") or {}
    inputs = status.get("inputs") or {}
    targets = inputs.get("targets") or {}
    tl = timeline_view(script, status.get("script_time_s"))
    t_script = status.get("script_time_s")
    if status.get("shot") != script.name:
        # A script sent from elsewhere: its sequences are not known here.
        shot = f"{status.get('shot')!r} t = {n(t_script)} s"
    elif tl["current"] is None:
        shot = f"{status.get('shot') or 'script'}: not started"
    else:
        seq = tl["sequences"][tl["current"]]["name"]
        left = "until replaced" if tl["time_left_s"] is None else f"{tl['time_left_s']:.1f} s left"
        shot = f"{seq} {'finished' if tl['finished'] else left}"
    tracks = ", ".join(f"{k} {'stale' if v.get('stale') else 'ok'}" for k, v in targets.items())
    solve = status.get("solve") or {}
    return (
        f"{status.get('state', '?'):8} {shot} | link "
        f"{'alive ' + str(link.get('mode')) if link.get('alive') else 'LOST'}"
        f"{' armed' if link.get('armed') else ''}{' airborne' if link.get('airborne') else ''} | "
        f"targets {tracks or 'none'} | lens {'LOST' if inputs.get('lens_lost') else 'ok'} | "
        f"solve {n(solve.get('last_ms'))} ms (p99 {n(solve.get('p99_ms'))}) | "
        f"{status.get('reason', '')}"
    )


def run(args: argparse.Namespace) -> int:
    from cinepilot.console.link import GroundLinkError

    config = load(args.config, "cinepilot status")
    if config is None:
        return 2
    try:
        return asyncio.run(_status(config, args))
    except GroundLinkError as exc:
        print(f"cinepilot status: {exc}", file=sys.stderr)
        return 1


async def _status(config: Any, args: argparse.Namespace) -> int:
    from cinepilot.console.link import GroundLink

    def show(status: dict[str, Any], script: Any) -> None:
        print(json.dumps(status) if args.json else status_line(status, script), flush=True)

    async with GroundLink(config) as link:
        stream = link.status_stream()
        first = await link.wait_status(args.timeout)
        show(first, link.script)
        if not args.follow:
            return 0
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        stopper = asyncio.create_task(stop.wait())
        try:
            while not stop.is_set():
                getter = asyncio.create_task(stream.get())
                done, _ = await asyncio.wait({getter, stopper}, timeout=args.timeout,
                                             return_when=asyncio.FIRST_COMPLETED)  # fmt: skip
                if getter not in done:
                    getter.cancel()
                    with contextlib.suppress(asyncio.CancelledError):
                        await getter
                    if not stop.is_set():
                        print(f"cinepilot status: no status for {args.timeout:g} s",
                              file=sys.stderr, flush=True)  # fmt: skip
                    continue
                status = getter.result()
                if status is not first:
                    show(status, link.script)
        finally:
            stopper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await stopper
            link.unsubscribe(stream)
    return 0
