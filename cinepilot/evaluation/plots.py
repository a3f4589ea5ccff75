"""The paper's plots (figures 3-5), CineMPC against the baseline, as PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cinepilot.core.camera import CameraModel, project
from cinepilot.core.geometry import camera_rpy
from cinepilot.evaluation.metrics import FAR_CAP_M, dof_of, j_image, rotation_errors
from cinepilot.evaluation.offline import FlightLog


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _runs(cine: FlightLog, base: FlightLog | None) -> list[tuple[FlightLog, str]]:
    return [(cine, "-")] + ([(base, ":")] if base is not None else [])


def _window(log: FlightLog, start_s: float, end_s: float):  # type: ignore[no-untyped-def]
    return [t for t in log.ticks if start_s <= t.t_s <= end_s]


def _label(  # type: ignore[no-untyped-def]
    ax, start_s: float, end_s: float, title: str, ylabel: str | None = None,
    legend_columns: int = 1,
) -> None:  # fmt: skip
    """The sequence's window marked, the time axis, the legend and the title."""
    for x in (start_s, end_s):
        ax.axvline(x, color="0.5", linestyle="--", linewidth=0.8)
    ax.set_xlabel("time [s]")
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    ax.legend(fontsize=7, ncol=legend_columns)
    ax.set_title(title)


def _save(plt, fig, out: Path) -> Path:  # type: ignore[no-untyped-def]
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_depth_of_field(
    cine: FlightLog,
    base: FlightLog | None,
    camera: CameraModel,
    start_s: float,
    end_s: float,
    out: Path,
) -> Path:
    """Seq. 3: D_n and D_f against desired, and the intrinsics over time (paper Fig. 3c-d)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    ax = axes[0]
    for log, style in _runs(cine, base):
        ticks = _window(log, cine.t_start_s, end_s)
        t = [k.t_s for k in ticks]
        dofs = [dof_of(k, camera) for k in ticks]
        ax.plot(t, [d.near_m for d in dofs], style, color="tab:red", label=f"D_n {log.controller}")
        ax.plot(t, [min(d.far_m, 40.0) for d in dofs], style, color="tab:blue",
                label=f"D_f {log.controller}")  # fmt: skip
    ticks = _window(cine, cine.t_start_s, end_s)
    t = [k.t_s for k in ticks]
    ax.plot(t, [k.true_reference.focus.near_m for k in ticks], "--", color="tab:red", alpha=0.6,
            label="D_n desired")  # fmt: skip
    ax.plot(t, [min(k.true_reference.focus.far_m, 40.0) for k in ticks], "--", color="tab:blue",
            alpha=0.6, label="D_f desired")  # fmt: skip
    _label(
        ax,
        start_s,
        end_s,
        "Depth of field",
        ylabel="distance [m] (far capped at 40)",
        legend_columns=2,
    )
    ax = axes[1]
    ax.plot(t, [k.focal_length_mm for k in ticks], label="focal length [mm]")
    ax.plot(t, [k.focus_distance_m * 10 for k in ticks], label="focus distance [dm]")
    ax.plot(t, [k.f_number * 10 for k in ticks], label="f-number x10")
    _label(ax, start_s, end_s, "CineMPC intrinsics")
    return _save(plt, fig, out)


def plot_composition(
    cine: FlightLog, base: FlightLog | None, camera: CameraModel, start_s: float, end_s: float,
    out: Path, target_id: str = "woman",
) -> Path:  # fmt: skip
    """Seq. 5: J_im CineMPC vs baseline, the woman's image coordinates, the actuators."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6))
    ax = axes[0]
    for log, style in _runs(cine, base):
        ticks = _window(log, log.t_start_s, end_s)
        ax.semilogy([k.t_s for k in ticks], [max(j_image(k, camera), 1e-3) for k in ticks], style,
                    label=f"J_im {log.controller}")  # fmt: skip
    _label(ax, start_s, end_s, "Composition cost")
    ax = axes[1]
    ticks = _window(cine, cine.t_start_s, end_s)
    t = [k.t_s for k in ticks]
    names = sorted({p.point_name for k in ticks for p in k.true_reference.points
                    if p.target_id == target_id and p.weight > 0})  # fmt: skip
    for name in names:
        u: list[float] = []
        v: list[float] = []
        us: list[float] = []
        vs: list[float] = []
        for k in ticks:
            pts = [p for p in k.true_reference.points if p.target_id == target_id
                   and p.point_name == name]  # fmt: skip
            if not pts:
                for series in (u, v, us, vs):
                    series.append(np.nan)
                continue
            pr = pts[0]
            uv = project(camera, k.camera_rotation, k.camera_ned_m, pr.position_ned_m,
                         k.focal_length_mm)  # fmt: skip
            u.append(float(uv[0]))
            v.append(float(uv[1]))
            us.append(pr.desired_px[0])
            vs.append(pr.desired_px[1])
        ax.plot(t, u, label=f"u {name}")
        ax.plot(t, us, "--", alpha=0.6)
        ax.plot(t, v, label=f"v {name}")
        ax.plot(t, vs, "--", alpha=0.6)
    _label(ax, start_s, end_s, f"{target_id}: image coordinates (dashed: desired)", ylabel="pixels")
    ax = axes[2]
    acc = np.array([np.linalg.norm(k.inputs[0:3]) for k in ticks])
    omega = np.array([np.linalg.norm(k.inputs[3:6]) for k in ticks])
    vf = np.array([k.inputs[6] for k in ticks])
    for arr, label in ((acc, "|a|"), (omega, "|Omega|"), (vf, "v_f")):
        scale = max(float(np.max(np.abs(arr))), 1e-9)
        ax.plot(t, arr / scale, label=f"{label} (/{scale:.2g})")
    _label(ax, start_s, end_s, "Actuators (normalised)")
    return _save(plt, fig, out)


def plot_relative_pose(cine: FlightLog, base: FlightLog | None, start_s: float, end_s: float,
                       out: Path) -> Path:  # fmt: skip
    """Seq. 2: J_p-like rotation error over time and the camera's roll/pitch/yaw vs desired."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6))
    ax = axes[0]
    for log, style in _runs(cine, base):
        ticks = _window(log, log.t_start_s, end_s)
        errs = [max(rotation_errors(k), default=np.nan) for k in ticks]
        ax.plot([k.t_s for k in ticks], errs, style, label=f"rotation error {log.controller}")
    _label(ax, start_s, end_s, "Relative rotation error", ylabel="||R_dt^T - R*||_F")
    ax = axes[1]
    ticks = _window(cine, cine.t_start_s, end_s)
    t = [k.t_s for k in ticks]
    actual = np.array([camera_rpy(k.camera_rotation) for k in ticks])
    desired = []
    for k in ticks:
        rots = [
            tr.desired_camera_rotation for tr in k.true_reference.targets if tr.rotation_weight > 0
        ]
        desired.append(camera_rpy(rots[0]) if rots else (np.nan, np.nan, np.nan))
    desired_a = np.array(desired)
    for j, name in enumerate(("roll", "pitch", "yaw")):
        ax.plot(t, np.unwrap(actual[:, j]) if j == 2 else actual[:, j], label=name)
        ax.plot(t, desired_a[:, j], "--", alpha=0.6)
    _label(ax, start_s, end_s, "Camera orientation (dashed: desired)", ylabel="rad")
    return _save(plt, fig, out)


__all__ = ["FAR_CAP_M", "plot_composition", "plot_depth_of_field", "plot_relative_pose"]
