"""The vehicle's and the camera's limits as declarations: path rows (speed, geofence,
camera pitch and roll), the input's acceleration polygon, and the variable bounds
(altitude band, velocity box, lens ranges, input box), each with its relaxation.

Relaxation, the reason: a state already outside a limit (the vehicle lags its setpoints:
it sinks below the altitude floor the plan keeps, overshoots the speed limit) makes the
stage-k limits unreachable for the first steps, and every solve infeasible until the
autopilot happens to bring it back. Instead each stage's limit is relaxed to what is
reachable from x0 at full authority (plus a little), so the plan returns inside as fast
as the vehicle can and the limit holds again from the first stage that can meet it.
Within the limits nothing changes; the independent clamp (safety.py) still holds the
configured limits on every setpoint.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from cinepilot.control.problem.declare import (
    Constraint,
    FillContext,
    Relaxed,
    Stage,
    VariableBound,
    infinite,
)
from cinepilot.control.settings import LensLimits, SafetyLimits
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray, camera_pitch_sine, camera_roll_sine

#: Slack of a relaxed position bound beyond what full authority reaches (m).
RECOVERY_MARGIN_M = 0.05
#: For the velocity limits, a third of one step's braking: at 0.05 m/s the plan had to
#: brake within 2 % of full authority on the axis that was over, and the QP's interior
#: point stalled on the sliver left (HPIPM "minimum step", Ipopt "infeasible").
SPEED_RECOVERY_MARGIN_FRACTION = 1.0 / 3.0


def escape_m(ctx: FillContext) -> FloatArray:
    """How far full acceleration can move the vehicle off its coasting path by step k
    (k = 1..N), metres, less the recovery margin."""

    def compute() -> FloatArray:
        s = ctx.settings
        t = s.dt_s * np.arange(1, ctx.horizon + 1)
        a = s.safety.plan_acceleration_box_m_s2[0]
        return np.asarray(0.5 * a * t * t - RECOVERY_MARGIN_M, dtype=float)

    return ctx.once("escape_m", compute)


class Speed(Constraint):
    """|v|^2 <= vmax^2, relaxed to the slowest speed braking from x0 reaches by step k
    (along the velocity at the acceleration box's best rate, at most the limit)."""

    kind = "speed"

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits

    def rows(self, stage: Stage) -> Any:
        return ca.sumsqr(stage.x[model.V])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return np.array([-math.inf]), np.array([self.limits.max_speed_m_s**2])

    def relax(self, ctx: FillContext) -> Relaxed:
        x0, dt, vmax = ctx.x0, ctx.settings.dt_s, self.limits.max_speed_m_s
        speed = float(np.linalg.norm(x0[model.V]))
        direction = np.abs(x0[model.V]) / speed if speed > 0.0 else np.zeros(3)
        box = np.array(self.limits.plan_acceleration_box_m_s2)
        a = min(float(box[0]), float(box @ direction))
        k = np.arange(1, ctx.horizon + 1)
        reachable = speed - a * dt * (k - SPEED_RECOVERY_MARGIN_FRACTION)
        return None, np.maximum(vmax, reachable)[:, None] ** 2


class Geofence(Constraint):
    """The squared horizontal distance from home within the fence radius, relaxed to the
    closest the vehicle can get back by step k where it is (or will be) outside."""

    kind = "geofence"

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits

    def rows(self, stage: Stage) -> Any:
        return ca.sumsqr(stage.x[model.P][0:2] - stage.home[0:2])

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return np.array([-math.inf]), np.array([self.limits.geofence_radius_m**2])

    def relax(self, ctx: FillContext) -> Relaxed:
        x0 = ctx.x0
        t = ctx.settings.dt_s * np.arange(1, ctx.horizon + 1)
        coast = x0[0:2] + np.outer(t, x0[3:5]) - ctx.home_ned_m[0:2]
        reach = np.linalg.norm(coast, axis=1) - escape_m(ctx)
        return None, (np.maximum(self.limits.geofence_radius_m, reach) ** 2)[:, None]


class CameraAngle(Constraint):
    """The camera's pitch (kind "pitch": its sine within the gimbal's range) or roll
    ("roll": its sine within +-max_camera_roll)."""

    def __init__(self, limits: SafetyLimits, kind: str) -> None:
        self.kind = kind
        if kind == "pitch":
            b = limits.gimbal_pitch_rad
            self._sine, self._range = camera_pitch_sine, (math.sin(b.low), math.sin(b.high))
        else:
            r = math.sin(limits.max_camera_roll_rad)
            self._sine, self._range = camera_roll_sine, (-r, r)

    def rows(self, stage: Stage) -> Any:
        return self._sine(model.rotation_of(stage.x))

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return np.array([self._range[0]]), np.array([self._range[1]])


def horizontal_acceleration_rows(u: Any) -> Any:
    """The input's horizontal acceleration along the polygon's non-axis face normals
    (model.HORIZONTAL_ACCELERATION_DIRECTIONS), each bounded by +-the face distance."""
    d = model.HORIZONTAL_ACCELERATION_DIRECTIONS
    return ca.vertcat(*[float(c) * u[0] + float(e) * u[1] for c, e in d])


class AccelerationPolygon(Constraint):
    """The horizontal acceleration inside the polygon (its axis faces are the input box)."""

    where = "input"
    kind = "acceleration"

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits

    def rows(self, stage: Stage) -> Any:
        return horizontal_acceleration_rows(stage.u)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        face = self.limits.plan_acceleration_box_m_s2[0]
        n = len(model.HORIZONTAL_ACCELERATION_DIRECTIONS)
        return np.full(n, -face), np.full(n, face)


class AltitudeBand(VariableBound):
    """The down position within the altitude band above home, widened where the best
    climb (or descent) from x0 cannot get there by step k."""

    index = (2,)

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return infinite(1)  # set every tick: home moves the band

    def relax(self, ctx: FillContext) -> Relaxed:
        alt = self.limits.altitude_m
        low, high = ctx.home_ned_m[2] - alt.high, ctx.home_ned_m[2] - alt.low
        a, dt = self.limits.acceleration_box_m_s2[2], ctx.settings.dt_s
        vmax, n, x0 = self.limits.max_speed_m_s, ctx.horizon, ctx.x0
        lo = np.full(n, low)
        hi = np.full(n, high)
        for sign, bound in ((-1.0, hi), (1.0, lo)):
            # sign -1: climbing as hard as allowed (down decreasing) towards the floor.
            z, v = float(x0[2]), float(x0[5])
            for k in range(n):
                acc = sign * a
                v_next = v + acc * dt
                if abs(v_next) > vmax and np.sign(v_next) == sign:
                    v_next = sign * vmax  # the speed limit caps the climb
                    acc = (v_next - v) / dt
                z = z + v * dt + 0.5 * acc * dt * dt
                v = v_next
                if sign < 0 and z > bound[k]:
                    bound[k] = z + RECOVERY_MARGIN_M
                elif sign > 0 and z < bound[k]:
                    bound[k] = z - RECOVERY_MARGIN_M
        return lo[:, None], hi[:, None]


class VelocityBox(VariableBound):
    """Each velocity axis within +-the speed limit, widened on an axis where x0 is faster
    along it than braking at that axis's acceleration bound can undo by step k
    (measured: 6.6 m/s east under a 5 m/s limit, 3 m/s^2 took two steps, and every solve
    from it was infeasible)."""

    index = tuple(range(model.V.start, model.V.stop))

    def __init__(self, limits: SafetyLimits) -> None:
        self.limits = limits

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        vmax = self.limits.max_speed_m_s
        return np.full(3, -vmax), np.full(3, vmax)

    def relax(self, ctx: FillContext) -> Relaxed:
        vmax, dt = self.limits.max_speed_m_s, ctx.settings.dt_s
        box = np.array(self.limits.plan_acceleration_box_m_s2)
        k = np.arange(1, ctx.horizon + 1)[:, None]
        v0 = np.asarray(ctx.x0[model.V], dtype=float)[None, :]
        reach = np.abs(v0) - box[None, :] * dt * (k - SPEED_RECOVERY_MARGIN_FRACTION)
        bound = np.maximum(vmax, reach)
        return np.where(v0 < 0.0, -bound, -vmax), np.where(v0 > 0.0, bound, vmax)


class LensRange(VariableBound):
    """Focal length, focus distance and f-number within the lens's ranges. No bounds on
    the rotation entries anywhere: the dynamics keep R on SO(3), and entries at exactly
    +-1 against a bound would pin the interior-point barrier."""

    index = tuple(range(model.LENS.start, model.LENS.stop))

    def __init__(self, lens: LensLimits) -> None:
        self.lens = lens

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        ln = self.lens
        ranges = (ln.focal_length_mm, ln.focus_distance_m, ln.f_number)
        return np.array([b.low for b in ranges]), np.array([b.high for b in ranges])


class InputBox(VariableBound):
    """Every input within +-its rate limit (acceleration box, gimbal rate, lens rates);
    the lens rates at zero where the lens is pinned (the paper's baseline)."""

    where = "input"
    index = tuple(range(model.NU))

    def __init__(self, limits: SafetyLimits, lens: LensLimits, pinned: bool) -> None:
        self.limits, self.lens, self.pinned = limits, lens, pinned

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        lim, ln = self.limits, self.lens
        hi = np.array(
            list(lim.plan_acceleration_box_m_s2)
            + [lim.max_gimbal_rate_rad_s] * 3
            + [ln.focal_rate_mm_s, ln.focus_rate_m_s, ln.f_number_rate_1_s]
        )
        if self.pinned:
            hi[model.LENS_RATES] = 0.0
        return -hi, hi
