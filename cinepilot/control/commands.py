"""From plans to the commands that leave the process: pure, no I/O, no clock.

A :class:`PlanFollower` holds the latest plan and turns it into vehicle setpoints,
gimbal commands and lens setpoints at any time. When a new plan arrives, the follower
blends from the old plan to the new one over ``blend_s`` (smoothstep), so position,
velocity and the lens stay continuous across re-plans (the paper's spline module): the
new plan starts from the measured state, the old one from an earlier prediction, and
switching at once would put a step into the setpoint stream.

The gimbal is aimed from where the vehicle is. A vehicle follows its setpoints with an
error of its own (PX4 SITL: 0.1-0.2 m while it moves; wind on a real aircraft), and at a
long focal length 0.1 m across the line of sight of a target 10 m away moves it ~40 px in
the image. Given the measured position, the follower points the camera's axis at the
point the plan's axis aims at, at the depth of the shot's framed points
(:func:`aim_depths`): every framed point at that depth keeps its planned place in the
image, to first order. The gimbal corrects within its own response, long before the next
re-plan starts from the measured state.

A gimbal command is held until the next one: the autopilot keeps its earth-frame angles
for a whole stream period while the shot moves on. The follower therefore aims the gimbal
at the plan's camera ``gimbal_lead_s`` ahead (half a stream period: the held angle is then
centred on the interval it is held for, instead of trailing by up to a period). Measured
offline (sim.toml, 20 Hz stream, camera yaw up to 8 deg/s at 70 mm): a camera that lagged
the plan by 0.3-0.47 deg in seq. 3 cost 11-20 px of its 16 px image error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cinepilot.control.plan import Plan
from cinepilot.control.references import HorizonReference
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray, camera_rpy, nearest_rotation, wrap_angle

#: Framed points nearer than this along the axis give no aim point (the correction's
#: angle grows as 1 / depth).
MIN_AIM_DEPTH_M = 1.0
#: The position error the gimbal compensates is clipped to this norm (m): a larger one is
#: not a tracking error but a vehicle elsewhere, which the next re-plan starts from.
MAX_AIM_OFFSET_M = 1.0


@dataclass(frozen=True)
class VehicleSetpoint:
    """SET_POSITION_TARGET_LOCAL_NED content: position + velocity + acceleration + yaw."""

    stamp_s: float
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    acceleration_ned_m_s2: FloatArray
    yaw_rad: float
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class GimbalCommand:
    """Camera pitch and yaw in the earth frame (NED), with their rates (feed-forward)."""

    stamp_s: float
    pitch_rad: float
    yaw_rad: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class LensSetpoint:
    """Lens targets and the planned rates towards them."""

    stamp_s: float
    focal_length_mm: float
    focus_distance_m: float
    f_number: float
    focal_rate_mm_s: float
    focus_rate_m_s: float
    f_number_rate_1_s: float


def aim_depths(states: FloatArray, reference: HorizonReference) -> FloatArray:
    """Per node x_0..x_N of a plan, the weighted mean depth along the camera's optical axis
    of the reference's framed points (weight > 0, in front of the camera), m; 0 where no
    point is framed. Node k uses step k's points (node 0 step 1's: the reference starts at
    x_1)."""
    out = np.zeros(states.shape[0])
    steps = reference.steps
    if not steps:
        return out
    for k in range(states.shape[0]):
        points = [p for p in steps[min(max(k - 1, 0), len(steps) - 1)].points if p.weight > 0.0]
        if not points:
            continue
        rot = states[k, model.ROT].reshape(3, 3)
        axis = rot[:, 2]
        depths = np.array([float(axis @ (p.position_ned_m - states[k, model.P])) for p in points])
        weights = np.array([p.weight for p in points])
        front = depths >= MIN_AIM_DEPTH_M
        if np.any(front) and np.all(np.isfinite(depths)):
            out[k] = float(np.average(depths[front], weights=weights[front]))
    return out


def aimed_from(
    position_ned_m: FloatArray,
    rotation: FloatArray,
    depth_m: float,
    measured_ned_m: FloatArray,
) -> tuple[float, float]:
    """Camera (pitch, yaw) [rad] that points the optical axis, from ``measured_ned_m``, at
    the point ``depth_m`` along the axis of the camera ``rotation`` at ``position_ned_m``.

    The offset between the two positions is clipped to :data:`MAX_AIM_OFFSET_M`; with no
    offset the result is the camera's own pitch and yaw.
    """
    offset = np.asarray(measured_ned_m, dtype=float) - position_ned_m
    norm = float(np.linalg.norm(offset))
    if norm > MAX_AIM_OFFSET_M:
        offset *= MAX_AIM_OFFSET_M / norm
    d = depth_m * rotation[:, 2] - offset
    return math.atan2(-d[2], math.hypot(d[0], d[1])), math.atan2(d[1], d[0])


def with_drag_feed_forward(sp: VehicleSetpoint, drag_1_s: float) -> VehicleSetpoint:
    """``sp`` with ``drag_1_s`` x its horizontal velocity added to its acceleration
    feed-forward: the thrust that holds the planned velocity against a linear drag.

    An autopilot takes the acceleration setpoint as the thrust's acceleration (PX4's
    position control adds its own feedback to it): without the term the vehicle falls
    behind the plan until its velocity integrator has built the drag up (PX4 SITL, drag
    1 /s: 0.6 m behind a 1.3 m/s ramp, 1.6 m behind 4 m/s). On a clamped setpoint the
    result is bounded by the acceleration limit plus drag x the speed limit.
    """
    if drag_1_s <= 0.0:
        return sp
    a = np.array(sp.acceleration_ned_m_s2, dtype=float)
    a[:2] += drag_1_s * np.asarray(sp.velocity_ned_m_s, dtype=float)[:2]
    return replace(sp, acceleration_ned_m_s2=a)


def _smoothstep(a: float) -> float:
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)


class PlanFollower:
    """Samples the current plan, blending in a new plan over ``blend_s`` seconds."""

    def __init__(
        self,
        blend_s: float = 0.3,
        derivative_step_s: float = 0.05,
        accel_window_s: float = 0.0,
        gimbal_lead_s: float = 0.0,
    ) -> None:
        if blend_s < 0.0 or derivative_step_s <= 0.0 or accel_window_s < 0.0:
            raise ValueError("blend_s and accel_window_s must be >= 0 and derivative_step_s > 0")
        if not (math.isfinite(gimbal_lead_s) and gimbal_lead_s >= 0.0):
            raise ValueError(f"gimbal_lead_s must be finite and >= 0, got {gimbal_lead_s!r}")
        self.blend_s = blend_s
        #: The gimbal is aimed at the plan's camera this long after the sample time: half
        #: the period its commands are held for (see the module docstring).
        self.gimbal_lead_s = gimbal_lead_s
        self.derivative_step_s = derivative_step_s
        #: The acceleration feed-forward is the mean of the plan's over this window around
        #: the sample time (the centred difference of the planned velocity): the plan holds
        #: each acceleration for a whole step, and a vehicle that is sent those steps tilts
        #: in steps. 0: the plan's own piecewise-constant acceleration.
        self.accel_window_s = accel_window_s
        self._plan: Plan | None = None
        self._previous: Plan | None = None
        self._blend_start_s = -math.inf

    @property
    def plan(self) -> Plan | None:
        return self._plan

    def reset(self) -> None:
        self._plan = None
        self._previous = None
        self._blend_start_s = -math.inf

    def update(self, plan: Plan, now_s: float) -> None:
        """Adopt ``plan`` from ``now_s`` on, blending from the plan flown until now."""
        self._previous = self._plan
        self._plan = plan
        self._blend_start_s = now_s

    def _blend(self, t_s: float) -> float:
        return _smoothstep((t_s - self._blend_start_s) / self.blend_s) if self.blend_s > 0 else 1.0

    def sample(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """Blended (state, input) at ``t_s``. Raises LookupError before any plan."""
        if self._plan is None:
            raise LookupError("no plan to follow")
        x_new, u_new = self._plan.sample(t_s)
        a = self._blend(t_s)
        if self._previous is None or a >= 1.0:
            return x_new, u_new
        x_old, u_old = self._previous.sample(t_s)
        x = (1.0 - a) * x_old + a * x_new
        x[model.ROT] = nearest_rotation(x[model.ROT].reshape(3, 3)).reshape(9)
        return x, (1.0 - a) * u_old + a * u_new

    def aim_depth(self, t_s: float) -> float:
        """The blended plans' aim depth at ``t_s`` (m; 0: nothing framed, no correction)."""
        if self._plan is None:
            return 0.0
        new = _depth_at(self._plan, t_s)
        a = self._blend(t_s)
        if self._previous is None or a >= 1.0:
            return new
        old = _depth_at(self._previous, t_s)
        return (1.0 - a) * old + a * new if old > 0.0 and new > 0.0 else 0.0

    def _window_acceleration(self, plan: Plan, t_s: float) -> FloatArray:
        """``plan``'s mean acceleration over ``accel_window_s`` around ``t_s`` (m/s^2)."""
        w = self.accel_window_s
        before, _ = plan.sample(t_s - 0.5 * w)
        after, _ = plan.sample(t_s + 0.5 * w)
        return np.asarray((after[model.V] - before[model.V]) / w, dtype=float)

    def commands(
        self, t_s: float, measured_ned_m: FloatArray | None = None
    ) -> tuple[VehicleSetpoint, GimbalCommand, LensSetpoint]:
        """All three commands at ``t_s`` from two samples of the plan (the streamer's call).

        With the vehicle's ``measured_ned_m`` at ``t_s``, the gimbal is aimed from there
        (:func:`aimed_from`) wherever the plan frames a point; the vehicle's setpoint and
        the rates' feed-forward are the plan's. The gimbal's angles are the plan's camera
        ``gimbal_lead_s`` later, aimed from the measured position moved on by the plan's
        motion over that lead.
        """
        x, u = self.sample(t_s)
        x_next, _ = self.sample(t_s + self.derivative_step_s)
        h = self.derivative_step_s
        acceleration = u[model.ACC].copy()
        if self.accel_window_s > 0.0 and self._plan is not None:
            # Each plan's own mean acceleration over the window, blended like the rest: the
            # derivative of the blended velocity would add (v_new - v_old) / blend_s, a
            # pulse at every re-plan whenever the new plan starts off the old one.
            acceleration = self._window_acceleration(self._plan, t_s)
            a = self._blend(t_s)
            if self._previous is not None and a < 1.0:
                old = self._window_acceleration(self._previous, t_s)
                acceleration = (1.0 - a) * old + a * acceleration
        _, pitch, yaw = camera_rpy(x[model.ROT].reshape(3, 3))
        _, pitch_n, yaw_n = camera_rpy(x_next[model.ROT].reshape(3, 3))
        yaw_rate = float(wrap_angle(yaw_n - yaw)) / h
        t_aim = t_s + self.gimbal_lead_s
        x_aim = x if self.gimbal_lead_s == 0.0 else self.sample(t_aim)[0]
        rot_aim = x_aim[model.ROT].reshape(3, 3)
        _, camera_pitch, camera_yaw = camera_rpy(rot_aim)
        if measured_ned_m is not None:
            depth = self.aim_depth(t_aim)
            if depth >= MIN_AIM_DEPTH_M:
                moved = np.asarray(measured_ned_m, dtype=float) + (x_aim[model.P] - x[model.P])
                camera_pitch, camera_yaw = aimed_from(x_aim[model.P], rot_aim, depth, moved)
        vehicle = VehicleSetpoint(
            stamp_s=t_s,
            position_ned_m=x[model.P].copy(),
            velocity_ned_m_s=x[model.V].copy(),
            acceleration_ned_m_s2=acceleration,
            yaw_rad=yaw,
            yaw_rate_rad_s=yaw_rate,
        )
        gimbal = GimbalCommand(
            stamp_s=t_s,
            pitch_rad=camera_pitch,
            yaw_rad=camera_yaw,
            pitch_rate_rad_s=(pitch_n - pitch) / h,
            yaw_rate_rad_s=yaw_rate,
        )
        lens = LensSetpoint(
            stamp_s=t_s,
            focal_length_mm=float(x[model.FOCAL]),
            focus_distance_m=float(x[model.FOCUS]),
            f_number=float(x[model.APERTURE]),
            focal_rate_mm_s=float(u[6]),
            focus_rate_m_s=float(u[7]),
            f_number_rate_1_s=float(u[8]),
        )
        return vehicle, gimbal, lens

    def vehicle_setpoint(self, t_s: float) -> VehicleSetpoint:
        return self.commands(t_s)[0]

    def gimbal_command(self, t_s: float) -> GimbalCommand:
        return self.commands(t_s)[1]

    def lens_setpoint(self, t_s: float) -> LensSetpoint:
        return self.commands(t_s)[2]


def _depth_at(plan: Plan, t_s: float) -> float:
    """``plan``'s aim depth at ``t_s``, linear between nodes (0 if it has none)."""
    d = plan.aim_depth_m
    if d is None:
        return 0.0
    i = plan.step_index(t_s)
    w = min(max((t_s - plan.stamp_s) / plan.dt_s - i, 0.0), 1.0)
    lo, hi = float(d[i]), float(d[i + 1])
    if lo <= 0.0 or hi <= 0.0:
        return hi if w >= 0.5 else lo
    return (1.0 - w) * lo + w * hi


def as_array(values: list[float] | tuple[float, ...] | FloatArray) -> FloatArray:
    return np.asarray(values, dtype=float).reshape(-1)
