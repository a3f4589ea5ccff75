"""``cinepilot check -c FILE``: validate a config and print the resolved timeline.

Exit status 0 for a valid file (the resolved settings and every sequence's active
terms, desired values and weights are printed), 2 for an invalid one (every issue is
printed on stderr with its key path, the value found and what is allowed).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

# The console script imports every command's module to build its parser, and the config
# machinery pulls in the numeric core (CasADi), so it is imported only when check runs.
if TYPE_CHECKING:
    from cinepilot.config.model import CinepilotConfig
    from cinepilot.core.camera import CameraModel
    from cinepilot.shots.script import FocusShot, ShotSequence, TargetShot


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-c",
        "--config",
        required=True,
        metavar="FILE",
        help="config file (TOML); a bare name such as 'paper' means a shipped config",
    )


def _num(value: float) -> str:
    return "inf" if math.isinf(value) else f"{value:g}"


def _offset(value: float) -> str:
    if math.isinf(value):
        return "inf"
    return f"d({{}}) {'+' if value >= 0 else '-'} {abs(value):g} m"


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def _describe_focus(focus: FocusShot | None) -> str:
    from cinepilot.shots.script import DeepFocus, ExplicitFocus, RackFocus, RelativeFocus

    if focus is None:
        return "not controlled"
    o = focus.objective
    weights = f"; weights near {_num(focus.near_weight)}, far {_num(focus.far_weight)}"
    if isinstance(o, RelativeFocus):
        near = _offset(o.near_offset_m).format(o.target_id)
        far = _offset(o.far_offset_m).format(o.target_id)
        return f"{o.style} on {o.target_id}: near = {near}, far = {far}{weights}"
    if isinstance(o, DeepFocus):
        who = ", ".join(o.target_ids)
        return f"deep on {who}: near = nearest - {o.near_margin_m:g} m, far = inf{weights}"
    if isinstance(o, RackFocus):
        return (
            f"rack {o.from_target_id} -> {o.to_target_id} from +{o.start_after_s:g} s over "
            f"{o.duration_s:g} s: near = d {o.near_offset_m:+g} m, far = d "
            f"{o.far_offset_m:+g} m{weights}"
        )
    if isinstance(o, ExplicitFocus):
        return f"explicit: near = {o.near_m:g} m, far = {_num(o.far_m)} m{weights}"
    return repr(o)  # pragma: no cover - FocusObjective has no other members


def _describe_target(shot: TargetShot, camera: CameraModel) -> list[str]:
    lines = [f"presets: {', '.join(shot.presets) or '-'}"]
    if shot.points:
        pts = []
        for p in shot.points:
            u, v = camera.normalised_to_pixels(p.x, p.y)
            pts.append(f"{p.point_name} ({p.x:.3f}, {p.y:.3f}) = ({u:.0f}, {v:.0f}) px")
        lines.append(f"image (w {_num(shot.image_weight)}): " + "; ".join(pts))
    else:
        lines.append("image: not controlled")
    if shot.distance_m is None:
        lines.append("distance: not controlled")
    else:
        sweep = shot.distance_sweep
        text = f"{shot.distance_m:g} m"
        if sweep is not None:
            text += (
                f" -> {sweep.to_m:g} m from +{sweep.start_after_s:g} s over {sweep.duration_s:g} s"
            )
        lines.append(f"distance {text} (w {_num(shot.distance_weight)})")
    if not shot.rotation_active:
        lines.append("rotation: not controlled")
    else:

        def angle(v: float | None, unset: str) -> str:
            return unset if v is None else f"{v:.3f} rad ({math.degrees(v):.1f} deg)"

        lines.append(
            f"rotation yaw {angle(shot.relative_yaw_rad, 'keeps its side')}, "
            f"pitch {angle(shot.relative_pitch_rad, 'level')}, "
            f"roll {angle(shot.relative_roll_rad, 'level')} (w {_num(shot.rotation_weight)})"
        )
    return lines


def _describe_sequence(i: int, seq: ShotSequence, config: CinepilotConfig) -> list[str]:
    end = "until replaced" if math.isinf(seq.end_s) else f"{seq.end_s:g} s"
    blend = f", blends in over {seq.blend_in_s:g} s" if i > 0 and seq.blend_in_s > 0 else ""
    lines = [f"[{i}] {seq.name}: {seq.start_s:g} s -> {end}{blend}"]
    lines.append(f"    focus   {_describe_focus(seq.focus)}")
    camera = config.camera_model()
    for target in config.targets:
        shot = seq.target(target.id)
        if shot is None:
            lines.append(f"    {target.id:<7} not framed")
            continue
        for j, line in enumerate(_describe_target(shot, camera)):
            lines.append(f"    {target.id if j == 0 else '':<7} {line}")
    return lines


def describe(config: CinepilotConfig) -> list[str]:
    """The resolved config and timeline, as lines of text."""
    v, z, c, ln, m, s = (
        config.vehicle,
        config.zenoh,
        config.camera,
        config.lens,
        config.mpc,
        config.safety,
    )
    settings = config.mpc_settings()
    script = config.shot_script()
    link = f"{v.connection} at {v.baud_rate} baud" if v.is_serial else v.connection
    lines = [
        f"vehicle   {v.name}: {v.backend} {link}, {v.autopilot} "
        f"(autopilot {v.target_system_id}/{v.target_component_id}, "
        f"cinepilot {v.system_id}/{v.component_id})",
        f"          may arm: {_yes(v.allow_arming)}, take off: {_yes(v.allow_takeoff)}, "
        f"change mode: {_yes(v.allow_mode_change)}; signing: "
        f"{v.signing_key_file if v.signing_key_file else 'off'}",
        f"zenoh     {z.mode}, key prefix {config.key_prefix()}, "
        + (
            f"config file {z.config_file}"
            if z.config_file
            else f"listen {', '.join(z.listen) or '-'}, connect {', '.join(z.connect) or '-'}"
        )
        + f", multicast scouting {'on' if z.multicast_scouting else 'off'}",
        f"camera    {c.width_px} x {c.height_px} px, sensor {c.sensor_width_mm:g} x "
        f"{c.sensor_height_mm:g} mm ({config.camera_model().pixels_per_mm:.2f} px/mm), "
        f"circle of confusion {c.coc_mm:g} mm",
        f"lens      {ln.backend}: focal length {_num(ln.focal_length_range_mm[0])}-"
        f"{_num(ln.focal_length_range_mm[1])} mm (<= {ln.max_focal_rate_mm_s:g} mm/s), focus "
        f"{_num(ln.focus_distance_range_m[0])}-{_num(ln.focus_distance_range_m[1])} m "
        f"(<= {ln.max_focus_rate_m_s:g} m/s), f/{ln.f_number_range[0]:g}-f/"
        f"{ln.f_number_range[1]:g} (<= {ln.max_f_number_rate_1_s:g} /s)",
        f"mpc       dt {m.dt_s:g} s, N {m.horizon_steps}, {m.solver}, "
        f"budget {m.time_budget_s:g} s, "
        f"<= {m.max_iterations} iterations; slots {settings.max_targets} targets x "
        f"{settings.max_points_per_target} points",
        f"safety    speed <= {s.max_speed_m_s:g} m/s, acceleration <= "
        f"{s.max_acceleration_m_s2:g} m/s^2, gimbal <= {s.max_gimbal_rate_rad_s:g} rad/s, "
        f"pitch {s.gimbal_pitch_min_rad:.3f}..{s.gimbal_pitch_max_rad:.3f} rad, roll <= "
        f"{s.max_camera_roll_rad:g} rad",
        f"          >= {s.min_target_distance_m:g} m from targets, altitude "
        f"{s.altitude_floor_m:g}-{s.altitude_ceiling_m:g} m above home, geofence "
        f"{s.geofence_radius_m:g} m",
    ]
    for t in config.targets:
        pts = ", ".join(f"{n} {list(o)}" for n, o in t.body_points_frd_m.items()) or "none"
        lines.append(f"target    {t.id}: {t.kind}, {t.height_m:g} m; configured points: {pts}")
    tr = config.tracker
    lines.append(
        f"tracker   noise {tr.position_std_m:g} m, heading {tr.heading_std_rad:g} rad, tilt "
        f"{tr.tilt_std_rad:g} rad; coasts until stale after {tr.stale_after_s:g} s"
    )
    end = "until replaced" if math.isinf(script.end_s) else f"{script.end_s:g} s, then holds"
    lines.append(
        f"timeline  {len(script.sequences)} sequence{'s' if len(script.sequences) != 1 else ''}, "
        f"0 s -> {end}" + (f" ({script.name})" if script.name else "")
    )
    for i, seq in enumerate(script.sequences):
        lines += _describe_sequence(i, seq, config)
    return lines


def _resolve(arg: str) -> Path:
    from cinepilot.config.shipped import ShippedConfigNotFoundError, shipped_config_path

    path = Path(arg)
    if path.exists() or "/" in arg or "\\" in arg or arg.endswith(".toml"):
        return path
    try:
        return shipped_config_path(arg)
    except ShippedConfigNotFoundError:
        return path


def run(args: argparse.Namespace) -> int:
    from cinepilot.config.errors import ConfigError
    from cinepilot.config.loader import load_config

    path = _resolve(str(args.config))
    try:
        config = load_config(path)
        lines = describe(config)
    except ConfigError as exc:
        count = len(exc.issues)
        print(f"cinepilot check: {path}: {count} issue{'s' if count != 1 else ''}", file=sys.stderr)
        for issue in exc.issues:
            print(f"  {issue}", file=sys.stderr)
        return 2
    print(f"cinepilot check: {path} is valid")
    for line in lines:
        print(line)
    return 0
