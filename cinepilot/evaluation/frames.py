"""Rendered frames of a flight: what the camera saw, CineMPC beside the baseline."""

from __future__ import annotations

from pathlib import Path

from cinepilot.core.camera import project
from cinepilot.evaluation.offline import FlightLog, TickRecord, park_scene
from sitl.renderer import (
    PERSON_PALETTE_RGB,
    Figure,
    Overlay,
    contact_sheet,
    render_frame,
    save_png,
    side_by_side,
)


def render_tick(config, tick: TickRecord, props, scale: float = 0.5):  # type: ignore[no-untyped-def]
    """The true camera's view at one tick, with the shot's desired and actual points."""
    camera = config.camera_model()
    ids = sorted(tick.truth)
    figures = [
        Figure(
            target_id=tid,
            position_ned_m=tuple(float(c) for c in tick.truth[tid].position_ned_m),  # type: ignore[arg-type]
            heading_rad=tick.truth[tid].heading_rad,
            height_m=tick.truth[tid].height_m,
            color_rgb=PERSON_PALETTE_RGB[i % len(PERSON_PALETTE_RGB)],
        )
        for i, tid in enumerate(ids)
    ]
    desired, actual = [], []
    for pr in tick.true_reference.points:
        if pr.weight <= 0.0:
            continue
        uv = project(camera, tick.camera_rotation, tick.camera_ned_m, pr.position_ned_m,
                     tick.focal_length_mm)  # fmt: skip
        desired.append((float(pr.desired_px[0]), float(pr.desired_px[1])))
        actual.append((float(uv[0]), float(uv[1])))
    return render_frame(
        camera, tick.camera_rotation, tick.camera_ned_m, tick.focal_length_mm,
        tick.focus_distance_m, tick.f_number, figures, props,
        overlay=Overlay(desired_px=desired, actual_px=actual, thirds=True, legend=True),
        scale=scale,
    )  # fmt: skip


def _nearest(log: FlightLog, t_s: float) -> TickRecord:
    return min(log.ticks, key=lambda k: abs(k.t_s - t_s))


def write_frames(config, cine: FlightLog, base: FlightLog, start_s: float, end_s: float,  # type: ignore[no-untyped-def]
                 out: Path, name: str, count: int = 3, seed: int = 0) -> list[Path]:  # fmt: skip
    """``count`` instants over the sequence, each CineMPC | baseline; plus a contact sheet."""
    props = park_scene(config, seed).static_objects()
    paths, pairs = [], []
    for j in range(count):
        t = start_s + (end_s - start_s) * (j + 1) / (count + 1) if count > 1 else end_s
        left = render_tick(config, _nearest(cine, t), props)
        right = render_tick(config, _nearest(base, t), props)
        pair = side_by_side(left, right, (f"CineMPC t={t:.1f} s", "baseline"))
        path = out / f"{name}_frame{j}.png"
        save_png(pair, path)
        paths.append(path)
        pairs.append(pair)
    sheet = out / f"{name}_contact_sheet.png"
    save_png(contact_sheet(pairs, 1, [p.name for p in paths]), sheet)
    paths.append(sheet)
    return paths
