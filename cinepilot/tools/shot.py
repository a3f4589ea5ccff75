"""``cinepilot shot push FILE``: validate a shot script, send it, wait for the verdict.

FILE is TOML (a config file, or a file with a ``[shots]`` table) or JSON (the table, or a
``cinepilot/shot/1`` message). The table is checked with the same code as ``cinepilot
check`` and the daemon; an invalid one is not sent. Exit status: 0 accepted by the
daemon, 2 refused (by the validator or the daemon; every issue on stderr), 1 no verdict
(no daemon, or no answer in time).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path
from typing import Any

from cinepilot.tools.console import add_config_argument, load


class ShotFileError(ValueError):
    """FILE holds no [shots] table."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="shot_command", metavar="ACTION", required=True)
    push = sub.add_parser("push", help="validate, send and wait for the daemon's verdict")
    push.add_argument("file", type=Path, metavar="FILE", help="TOML or JSON [shots] table")
    add_config_argument(push)
    push.add_argument("--timeout", type=float, default=5.0, help="seconds to wait (default 5)")
    push.add_argument("--json", action="store_true", help="print the verdict as JSON")


def read_shots(path: Path) -> dict[str, Any]:
    """The ``[shots]`` table in a TOML or JSON file."""
    text = path.read_text(encoding="utf-8")
    data: Any
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ShotFileError(f"{path}: not JSON: {exc}") from None
        if isinstance(data, dict) and data.get("schema") == "cinepilot/shot/1":
            data = data.get("shots")
    else:
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover - Python 3.10
            import tomli as tomllib
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ShotFileError(f"{path}: not valid TOML: {exc}") from None
    if isinstance(data, dict) and "shots" in data and "sequences" not in data:
        data = data["shots"]
    if not isinstance(data, dict):
        raise ShotFileError(f"{path}: no [shots] table (a table with 'sequences')")
    return data


def run(args: argparse.Namespace) -> int:
    from cinepilot.console.link import GroundLinkError

    config = load(args.config, "cinepilot shot")
    if config is None:
        return 2
    try:
        shots = read_shots(args.file)
    except (OSError, ShotFileError) as exc:
        print(f"cinepilot shot push: {exc}", file=sys.stderr)
        return 2
    try:
        verdict = asyncio.run(_push(config, shots, args.timeout))
    except GroundLinkError as exc:
        print(f"cinepilot shot push: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(verdict.as_dict(), indent=2))
    if verdict.accepted:
        if not args.json:
            print(f"cinepilot shot push: accepted by the daemon: {verdict.shot!r}")
        return 0
    who = {"validator": "invalid, not sent", "daemon": "refused by the daemon"}
    what = who.get(verdict.source, "no verdict")
    count = len(verdict.issues)
    print(f"cinepilot shot push: {args.file}: {what}: {count} issue{'s' if count != 1 else ''}",
          file=sys.stderr)  # fmt: skip
    for issue in verdict.issues:
        print(f"  {issue.as_dict()['text']}", file=sys.stderr)
    return 1 if verdict.source == "timeout" else 2


async def _push(config: Any, shots: dict[str, Any], timeout_s: float) -> Any:
    from cinepilot.console.link import GroundLink

    async with GroundLink(config) as link:
        issues = await link.validate(shots)
        if issues:  # refused without waiting for the network
            from cinepilot.console.link import Verdict

            return Verdict(False, "validator", issues)
        return await link.push_shot(shots, timeout_s)
