"""``cinepilot dof``: hyperfocal distance and near/far limits of a thin lens."""

from __future__ import annotations

import argparse
import json
import math

from cinepilot.core.optics import DEFAULT_COC_MM, OpticsError, depth_of_field


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--focal-length-mm", type=float, required=True, metavar="F")
    parser.add_argument("--f-number", type=float, required=True, metavar="A")
    parser.add_argument("--focus-distance-m", type=float, required=True, metavar="D")
    parser.add_argument(
        "--coc-mm",
        type=float,
        default=DEFAULT_COC_MM,
        metavar="C",
        help=f"circle of confusion, mm (default {DEFAULT_COC_MM})",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _fmt(value: float) -> str:
    return "inf" if math.isinf(value) else f"{value:.3f}"


def run(args: argparse.Namespace) -> int:
    try:
        dof = depth_of_field(
            args.focal_length_mm, args.f_number, args.focus_distance_m, args.coc_mm
        )
    except OpticsError as exc:
        print(f"cinepilot dof: {exc}")
        return 2
    if args.json:
        far: float | str = "inf" if dof.far_is_infinite else round(dof.far_m, 6)
        print(
            json.dumps(
                {
                    "hyperfocal_m": round(dof.hyperfocal_m, 6),
                    "near_m": round(dof.near_m, 6),
                    "far_m": far,
                }
            )
        )
    else:
        print(f"hyperfocal  {_fmt(dof.hyperfocal_m)} m")
        print(f"near        {_fmt(dof.near_m)} m")
        print(f"far         {_fmt(dof.far_m)} m")
    return 0
