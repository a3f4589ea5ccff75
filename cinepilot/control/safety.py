"""The independent clamp before every send (SPEC section 4: geofence / min distance).

Whatever the planner produced, nothing non-finite or beyond a configured limit leaves
the process. The clamp knows only the limits and the latest target estimates; it does
not trust the plan. A command that cannot be made finite is refused (``None``): the
caller then sends nothing, which every autopilot answers with its own hold.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace

import numpy as np

from cinepilot.control.commands import GimbalCommand, LensSetpoint, VehicleSetpoint
from cinepilot.control.problem.keepouts import People, spheres_now
from cinepilot.control.settings import LensLimits, SafetyLimits
from cinepilot.core.geometry import FloatArray


def _finite(*values: object) -> bool:
    for v in values:
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            return False
    return True


def _clip_norm(v: FloatArray, limit: float) -> tuple[FloatArray, bool]:
    n = float(np.linalg.norm(v))
    if n <= limit:
        return v, False
    return v * (limit / n), True


def _without_outward(vec: FloatArray, direction: FloatArray) -> FloatArray:
    out = float(np.dot(vec, direction))
    return vec - out * direction if out > 0.0 else vec


#: The braking envelope assumes this share of the acceleration limit: the vehicle also
#: needs authority to hold its attitude and follow the rest of the setpoint while braking.
BRAKING_SHARE = 0.5


def _braking_cap(v: FloatArray, direction: FloatArray, gap_m: float, decel_m_s2: float) -> bool:
    """Cap the velocity towards a limit ``gap_m`` away so that it can stop before it.

    ``direction`` is the unit vector towards the limit. Returns True when capped.
    """
    toward = float(np.dot(v, direction))
    allowed = math.sqrt(2.0 * decel_m_s2 * max(gap_m, 0.0))
    if toward <= allowed:
        return False
    v -= (toward - allowed) * direction
    return True


def clamp_vehicle_setpoint(
    sp: VehicleSetpoint,
    limits: SafetyLimits,
    home_ned_m: FloatArray,
    targets_ned_m: Iterable[FloatArray] = (),
) -> tuple[VehicleSetpoint | None, tuple[str, ...]]:
    """Clamp position (altitude band, geofence, distance to targets), speed and acceleration.

    Besides the positions, a braking envelope: the velocity towards the geofence, the
    altitude floor and ceiling may not exceed what the vehicle can shed before reaching
    them (``sqrt(2 a d)`` with ``BRAKING_SHARE`` of the acceleration limit), so a vehicle
    that follows the setpoints, or is told to hold when a plan runs out, stops inside.
    """
    if not _finite(sp.position_ned_m, sp.velocity_ned_m_s, sp.acceleration_ned_m_s2, sp.yaw_rad,
                   sp.yaw_rate_rad_s, home_ned_m):  # fmt: skip
        return None, ("non_finite",)
    reasons: list[str] = []
    p = np.array(sp.position_ned_m, dtype=float)
    v = np.array(sp.velocity_ned_m_s, dtype=float)
    a = np.array(sp.acceleration_ned_m_s2, dtype=float)
    home = np.asarray(home_ned_m, dtype=float)

    def stop_along(direction: FloatArray) -> None:
        # At a limit, a velocity or acceleration feed-forward still pointing out of the
        # allowed set would carry the vehicle past the clamped position: remove it.
        nonlocal v, a
        v, a = _without_outward(v, direction), _without_outward(a, direction)

    # The keep-outs first (the planner's own family: the people at the minimum target
    # distance), then the fence and altitude: those must win if they conflict.
    for sphere in spheres_now(limits, {People.name: targets_ned_m}):
        pushed = sphere.push_out(p)
        if pushed is not None:
            p, direction = pushed
            stop_along(-direction)
            reasons.append(sphere.reason)
    horizontal = p[0:2] - home[0:2]
    r = float(np.linalg.norm(horizontal))
    if r > limits.geofence_radius_m:
        p[0:2] = home[0:2] + horizontal * (limits.geofence_radius_m / r)
        stop_along(np.array([horizontal[0] / r, horizontal[1] / r, 0.0]))
        reasons.append("geofence")
    down_low = home[2] - limits.altitude_m.high
    down_high = home[2] - limits.altitude_m.low
    if p[2] < down_low:
        p[2] = down_low
        stop_along(np.array([0.0, 0.0, -1.0]))
        reasons.append("altitude")
    elif p[2] > down_high:
        p[2] = down_high
        stop_along(np.array([0.0, 0.0, 1.0]))
        reasons.append("altitude")
    decel = BRAKING_SHARE * limits.max_acceleration_m_s2
    decel_z = BRAKING_SHARE * limits.acceleration_box_m_s2[2]
    horizontal = p[0:2] - home[0:2]
    r = float(np.linalg.norm(horizontal))
    if r > 1e-6:
        outward = np.array([horizontal[0] / r, horizontal[1] / r, 0.0])
        if _braking_cap(v, outward, limits.geofence_radius_m - r, decel):
            reasons.append("geofence_braking")
    climb = _braking_cap(v, np.array([0.0, 0.0, -1.0]), p[2] - down_low, decel_z)
    sink = _braking_cap(v, np.array([0.0, 0.0, 1.0]), down_high - p[2], decel_z)
    if climb or sink:
        reasons.append("altitude_braking")
    v, cut_v = _clip_norm(v, limits.max_speed_m_s)
    if cut_v:
        reasons.append("speed")
    up_max, down_max = limits.vertical_speed_m_s
    if not -up_max <= v[2] <= down_max:
        v[2] = min(max(v[2], -up_max), down_max)
        reasons.append("vertical_speed")
    # The horizontal acceleration's norm (the tilt), then the vertical bound.
    horizontal_a, cut_a = _clip_norm(a[0:2], limits.max_acceleration_m_s2)
    vertical = limits.acceleration_box_m_s2[2]
    if cut_a or not -vertical <= a[2] <= vertical:
        reasons.append("acceleration")
    a = np.array([horizontal_a[0], horizontal_a[1], min(max(a[2], -vertical), vertical)])
    yaw = math.remainder(sp.yaw_rad, 2.0 * math.pi)
    # The vehicle yaws to carry the camera: its rate is bounded by the camera's.
    w = limits.max_gimbal_rate_rad_s
    yaw_rate = min(max(sp.yaw_rate_rad_s, -w), w)
    out = replace(sp, position_ned_m=p, velocity_ned_m_s=v, acceleration_ned_m_s2=a, yaw_rad=yaw,
                  yaw_rate_rad_s=yaw_rate)  # fmt: skip
    return out, tuple(reasons)


def clamp_gimbal_command(
    cmd: GimbalCommand, limits: SafetyLimits
) -> tuple[GimbalCommand | None, tuple[str, ...]]:
    if not _finite(cmd.pitch_rad, cmd.yaw_rad, cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s):
        return None, ("non_finite",)
    reasons = []
    pitch = limits.gimbal_pitch_rad.clamp(cmd.pitch_rad)
    if pitch != cmd.pitch_rad:
        reasons.append("gimbal_pitch")
    w = limits.max_gimbal_rate_rad_s
    pr = min(max(cmd.pitch_rate_rad_s, -w), w)
    yr = min(max(cmd.yaw_rate_rad_s, -w), w)
    if (pr, yr) != (cmd.pitch_rate_rad_s, cmd.yaw_rate_rad_s):
        reasons.append("gimbal_rate")
    out = replace(cmd, pitch_rad=pitch, yaw_rad=math.remainder(cmd.yaw_rad, 2.0 * math.pi),
                  pitch_rate_rad_s=pr, yaw_rate_rad_s=yr)  # fmt: skip
    return out, tuple(reasons)


def clamp_lens_setpoint(
    cmd: LensSetpoint, lens: LensLimits
) -> tuple[LensSetpoint | None, tuple[str, ...]]:
    values = (cmd.focal_length_mm, cmd.focus_distance_m, cmd.f_number, cmd.focal_rate_mm_s,
              cmd.focus_rate_m_s, cmd.f_number_rate_1_s)  # fmt: skip
    if not _finite(*values):
        return None, ("non_finite",)
    out = replace(
        cmd,
        focal_length_mm=lens.focal_length_mm.clamp(cmd.focal_length_mm),
        focus_distance_m=lens.focus_distance_m.clamp(cmd.focus_distance_m),
        f_number=lens.f_number.clamp(cmd.f_number),
        focal_rate_mm_s=min(max(cmd.focal_rate_mm_s, -lens.focal_rate_mm_s), lens.focal_rate_mm_s),
        focus_rate_m_s=min(max(cmd.focus_rate_m_s, -lens.focus_rate_m_s), lens.focus_rate_m_s),
        f_number_rate_1_s=min(
            max(cmd.f_number_rate_1_s, -lens.f_number_rate_1_s), lens.f_number_rate_1_s
        ),
    )
    return out, (("lens_range",) if out != cmd else ())
