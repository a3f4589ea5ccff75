"""``cinepilot console [-c CONFIG] [--listen HOST:PORT]``: the director's web page.

Joins the drone's Zenoh network as a client (see :mod:`cinepilot.console.link`) and
serves the page and its API (see :mod:`cinepilot.console.server`) on ``--listen``, by
default ``[console] listen`` (127.0.0.1:8765). It only ever publishes shot scripts.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cinepilot.config.model import CinepilotConfig


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-c",
        "--config",
        default="sim",
        metavar="CONFIG",
        help="the drone's config file (TOML) or a shipped name (default: sim)",
    )


def load(arg: str, prog: str) -> CinepilotConfig | None:
    """The config named by ``-c``, or None after printing its issues on stderr."""
    from cinepilot.config.check import _resolve
    from cinepilot.config.errors import ConfigError
    from cinepilot.config.loader import load_config

    path = _resolve(str(arg))
    try:
        return load_config(path)
    except ConfigError as exc:
        print(f"{prog}: {path}: invalid config\n{exc}", file=sys.stderr)
        return None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_argument(parser)
    parser.add_argument(
        "--listen",
        default=None,
        metavar="HOST:PORT",
        help="address to serve the page on (default: [console] listen, 127.0.0.1:8765); "
        "a non-loopback address needs [console] TLS and credentials",
    )


def run(args: argparse.Namespace) -> int:
    from cinepilot.config.ground import ListenAddressError, parse_listen
    from cinepilot.console.link import GroundLinkError
    from cinepilot.console.server import ConsoleError

    config = load(args.config, "cinepilot console")
    if config is None:
        return 2
    try:
        host, port = parse_listen(args.listen or config.console.listen)
        return asyncio.run(serve(config, host, port))
    except (ListenAddressError, ConsoleError) as exc:
        print(f"cinepilot console: {exc}", file=sys.stderr)
        return 2
    except GroundLinkError as exc:
        print(f"cinepilot console: {exc}", file=sys.stderr)
        return 1


async def serve(config: CinepilotConfig, host: str, port: int) -> int:
    """Serve until SIGTERM/SIGINT; returns 0."""
    from cinepilot.console.link import GroundLink
    from cinepilot.console.server import ConsoleServer

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    link = GroundLink(config)
    # Built before the link opens: an address that may not be served is refused first.
    server = ConsoleServer(config, link, host, port)
    await link.start()
    try:
        await server.start()
        print(f"cinepilot console: serving {server.url} for {config.key_prefix()}", flush=True)
        await stop.wait()
    finally:
        await server.close()
        await link.close()
    return 0


def start_beside_sim(
    listen: str, config_path: Path, out: Path, env: dict[str, str], logs: list[Any]
) -> subprocess.Popen[bytes]:
    """``cinepilot console`` as a child of ``cinepilot sim`` (its log ``out/console.log``,
    appended to ``logs`` for the caller to close); prints the page's URL."""
    from cinepilot.config.ground import parse_listen

    host, port = parse_listen(listen)
    log = open(out / "console.log", "wb")  # noqa: SIM115 - the caller closes it
    logs.append(log)
    cmd = [sys.executable, "-m", "cinepilot", "console", "-c", str(config_path),
           "--listen", listen]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                            stdin=subprocess.DEVNULL)  # fmt: skip
    shown = f"[{host}]" if ":" in host else host
    print(f"cinepilot sim: console at http://{shown}:{port}/ (log {out / 'console.log'})",
          flush=True)  # fmt: skip
    return proc
