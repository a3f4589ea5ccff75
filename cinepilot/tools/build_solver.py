"""``cinepilot build-solver``: compile the MPC's solver code into the cache, ahead of flight.

The daemon compiles on its first start if the cache has no library for its problem (and
says so); this command does it where a user expects to wait: after an install or a config
change, with the time it took. It builds the problem of the config (default: the
simulator's); the baseline (pinned lens) shares that code, only its bounds differ.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-c", "--config", type=Path, default=None, help="config file (default: shipped sim)"
    )
    parser.add_argument(
        "--horizons",
        default=None,
        help="comma-separated horizons to build instead of the config's (e.g. 5,20 for bench)",
    )
    parser.add_argument(
        "--cache-dir",
        type=Path,
        default=None,
        help="solver cache (default $CINEPILOT_SOLVER_CACHE, $CACHE_DIRECTORY, "
        "else $XDG_CACHE_HOME/cinepilot)",
    )


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from cinepilot.config.errors import ConfigError
    from cinepilot.config.loader import load_config
    from cinepilot.config.shipped import shipped_config_path
    from cinepilot.control import codegen
    from cinepilot.control.mpc import CineMpc

    path = args.config or shipped_config_path("sim")
    try:
        config = load_config(path)
        settings = config.mpc_settings()
    except ConfigError as exc:
        print(f"cinepilot build-solver: {path}: invalid config\n{exc}")
        return 2
    if codegen.find_compiler() is None:
        print("cinepilot build-solver: no C compiler (set CC or install gcc): nothing to build;")
        print("the MPC will run on the interpreted functions")
        return 1
    horizons = (
        [int(h) for h in str(args.horizons).split(",") if h.strip()]
        if args.horizons
        else [settings.horizon]
    )
    directory = args.cache_dir or codegen.cache_dir()
    for n in horizons:
        s = replace(settings, horizon=n, compiled=True)
        t0 = time.perf_counter()
        try:
            mpc = CineMpc(
                s, config.camera_model(), cache_dir=directory, progress=print, compile_rescue=True
            )
        except codegen.CodegenError as exc:
            print(f"cinepilot build-solver: N={n}: {exc}")
            return 1
        print(f"N={n}: {mpc.code_status} ({time.perf_counter() - t0:.1f} s in all)")
        if mpc.rescue_library is not None:
            print(f"N={n}: rescue solver compiled: {mpc.rescue_library.path}")
    return 0
