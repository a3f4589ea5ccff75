"""The ``cinepilot`` console script: a thin dispatcher; each command lives in its module.

Nothing heavy is imported at import time: a command's module is imported when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# name -> (module, help). Each module exposes ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("cinepilot.tools.run", "the service: fly the shot script on a vehicle"),
    "sim": ("cinepilot.tools.sim", "the whole system on this machine: mock vehicle, scene, lens"),
    "chaos": ("cinepilot.tools.chaos", "the simulator under a seeded schedule of every fault"),
    "dof": ("cinepilot.tools.dof", "depth-of-field calculator (thin lens)"),
    "bench": ("cinepilot.tools.bench", "solve-time benchmark of the MPC, fatrop vs Ipopt"),
    "build-solver": (
        "cinepilot.tools.build_solver",
        "compile the MPC's solver code into the cache (once per problem shape)",
    ),
    "check": ("cinepilot.config.check", "validate a config and print the resolved timeline"),
    "evaluate": ("cinepilot.tools.evaluate", "the paper's sequences, CineMPC vs baseline, offline"),
    "report": ("cinepilot.tools.report", "metrics and plots of a flight log"),
    "console": ("cinepilot.tools.console", "the director's web page: live view, map, shot editor"),
    "shot": ("cinepilot.tools.shot", "shot scripts from the ground: push FILE"),
    "status": ("cinepilot.tools.status", "the daemon's status from the ground, once or --follow"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cinepilot",
        description="Flight companion that films like a cinematographer (CineMPC).",
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module_name)
        module = importlib.import_module(module_name)
        module.add_arguments(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.version:
        from cinepilot import __version__

        print(__version__)
        return 0
    if not args.command:
        parser.print_help()
        return 2
    module = importlib.import_module(args._module)
    return int(module.run(args))


if __name__ == "__main__":
    sys.exit(main())
