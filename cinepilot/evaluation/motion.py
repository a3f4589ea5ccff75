"""How the vehicle itself flew while cinepilot flew it, from a flight log.

The shot metrics (:mod:`.metrics`) say what the camera saw; these say what the airframe
did, measured from the autopilot's own telemetry (not from the setpoints): its roll and
pitch, its altitude against the configured band, its distance from home against the
geofence, and how hard it was pushed (acceleration and jerk of the measured velocity,
the camera's angular rate, and how often the acceleration setpoints sat at their limit).
Only the time cinepilot flew counts: the vehicle armed, airborne and in the guided mode,
from the script's start to its stop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

Records = Sequence[tuple[float, dict[str, Any]]]


def _rms(values: np.ndarray) -> float | None:
    return float(math.sqrt(float(np.mean(np.square(values))))) if values.size else None


def _round(v: float | None, digits: int = 4) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, digits)


def flown(states: Records, start_s: float | None, stop_s: float) -> list[dict[str, Any]]:
    """Vehicle states while cinepilot flew: guided, armed, airborne, in [start, stop]."""
    if start_s is None:
        return []
    return [
        s
        for t, s in states
        if start_s <= t <= stop_s
        and s.get("mode") == "guided"
        and s.get("armed")
        and s.get("airborne")
    ]


def motion_metrics(
    states: Records,
    setpoints: Records,
    start_s: float | None,
    stop_s: float,
    acceleration_box_m_s2: Sequence[float],
    altitude_band_m: tuple[float, float],
    geofence_radius_m: float,
    home_ned_m: Sequence[float] = (0.0, 0.0, 0.0),
    drag_1_s: float = 0.0,
) -> dict[str, Any]:
    """Roll/pitch RMS, altitude and geofence extremes, acceleration, jerk and camera rate.

    ``accel_at_limit_fraction``: share of the acceleration setpoints sent in the window
    with a component within 2 % of its bound in ``acceleration_box_m_s2`` (north, east,
    down: the plan's per-axis limits, the vertical one tighter where configured) or a
    horizontal norm within 2 % of the horizontal bound (a bang-bang plan sits there). With
    a ``drag_1_s`` (``vehicle.drag_1_s``) the drag feed-forward, drag x the setpoint's
    horizontal velocity, is taken off first: the limits bound the plan's acceleration.
    Acceleration and jerk are finite differences of the
    measured velocity, so they are what the airframe did.
    """
    flights = flown(states, start_s, stop_s)
    home = np.asarray(home_ned_m, dtype=float)
    out: dict[str, Any] = {"samples": len(flights)}
    if len(flights) >= 3:
        t = np.array([float(s["stamp_s"]) for s in flights])
        p = np.array([s["position_ned_m"] for s in flights], dtype=float)
        v = np.array([s["velocity_ned_m_s"] for s in flights], dtype=float)
        rpy = np.array([s["attitude_rpy_rad"] or [math.nan] * 3 for s in flights], dtype=float)
        ok = np.all(np.isfinite(rpy), axis=1)
        altitude = -(p[:, 2] - home[2])
        radius = np.linalg.norm(p[:, :2] - home[:2], axis=1)
        dt = np.diff(t)
        good = dt > 1e-3
        acc = np.diff(v, axis=0)[good] / dt[good, None]
        tj = 0.5 * (t[1:] + t[:-1])[good]
        jerk = np.diff(acc, axis=0) / np.maximum(np.diff(tj), 1e-3)[:, None]
        cam = [s.get("camera_rpy_rad") for s in flights]
        rates = []
        for i in range(1, len(cam)):
            a, b = cam[i - 1], cam[i]
            if a is None or b is None or t[i] - t[i - 1] <= 1e-3:
                continue
            d_pitch = b[1] - a[1]
            d_yaw = math.atan2(math.sin(b[2] - a[2]), math.cos(b[2] - a[2]))
            rates.append(math.hypot(d_pitch, d_yaw) / (t[i] - t[i - 1]))
        low, high = altitude_band_m
        out.update(
            {
                "roll_rms_rad": _round(_rms(rpy[ok, 0])),
                "pitch_rms_rad": _round(_rms(rpy[ok, 1])),
                "roll_max_rad": _round(float(np.max(np.abs(rpy[ok, 0]))) if ok.any() else None),
                "altitude_min_m": _round(float(altitude.min())),
                "altitude_max_m": _round(float(altitude.max())),
                "below_floor_m": _round(max(0.0, low - float(altitude.min()))),
                "above_ceiling_m": _round(max(0.0, float(altitude.max()) - high)),
                "max_radius_from_home_m": _round(float(radius.max())),
                "outside_geofence_m": _round(max(0.0, float(radius.max()) - geofence_radius_m)),
                "accel_rms_m_s2": _round(_rms(np.linalg.norm(acc, axis=1))),
                "jerk_rms_m_s3": _round(_rms(np.linalg.norm(jerk, axis=1))),
                "camera_rate_rms_rad_s": _round(_rms(np.array(rates))),
            }
        )
    window = [sp for t_s, sp in setpoints if start_s is not None and start_s <= t_s <= stop_s]
    if window:
        a = np.asarray([sp["acceleration_ned_m_s2"] for sp in window], dtype=float)
        if drag_1_s > 0.0:
            v_sp = np.asarray([sp["velocity_ned_m_s"] for sp in window], dtype=float)
            a[:, :2] -= drag_1_s * v_sp[:, :2]
        a = np.abs(a)
        box = 0.98 * np.asarray(acceleration_box_m_s2, dtype=float)
        horizontal = np.linalg.norm(a[:, :2], axis=1)
        at_limit = (horizontal >= box[0]) | np.any(a >= box, axis=1)
        out["accel_at_limit_fraction"] = round(float(np.mean(at_limit)), 4)
        out["setpoint_accel_rms_m_s2"] = _round(_rms(np.linalg.norm(a, axis=1)))
    return out


__all__ = ["flown", "motion_metrics"]
