"""``cinepilot run -c FILE``: the service."""

from __future__ import annotations

import argparse
import asyncio
from pathlib import Path

#: The flags of ``cinepilot run`` passed to the service as they are.
RUN_OPTIONS = ("epoch_s", "duration_s", "autostart", "land_at_end", "baseline")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-c", "--config", type=Path, required=True, help="config file (TOML)")
    parser.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        help="flight logs (default $LOGS_DIRECTORY, else ./cinepilot-logs)",
    )
    parser.add_argument("--epoch-s", type=float, default=0.0,
                        help="clock offset: the daemon's time is UNIX time minus this")  # fmt: skip
    parser.add_argument("--duration-s", type=float, default=None, help="stop after this long")
    parser.add_argument("--autostart", action="store_true",
                        help="arm, take off, guided (only where the config allows it)")  # fmt: skip
    parser.add_argument("--land-at-end", action="store_true", help="land when the duration ends")
    parser.add_argument("--baseline", action="store_true",
                        help="the paper's baseline: lens pinned at 35 mm, 5 m, f/4")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import os

    from cinepilot.config.errors import ConfigError
    from cinepilot.config.loader import load_config
    from cinepilot.daemon.service import Daemon, DaemonError, DaemonOptions

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"cinepilot run: {args.config}: invalid config\n{exc}")
        return 2
    log_dir = args.log_dir or Path(os.environ.get("LOGS_DIRECTORY", "cinepilot-logs"))
    # The command line's options are DaemonOptions' fields of the same names.
    given = {name: getattr(args, name) for name in RUN_OPTIONS}
    options = DaemonOptions(log_dir=log_dir, **given)
    try:
        return asyncio.run(Daemon(config, options).run())
    except DaemonError as exc:
        print(f"cinepilot run: {exc}")
        return 1
