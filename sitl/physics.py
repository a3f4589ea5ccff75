"""Pure dynamics of the mock vehicle: copter, gimbal and lens motors.

No I/O and no clock: every function takes a state, a target, limits and a step
and returns the next state. Frames: NED (north, east, down) in metres for the
copter; gimbal pitch is positive up, yaw positive to the right and relative to
the vehicle body. The controllers are deliberately simple cascades with a lag so
that tracking is imperfect, as it is on a real copter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

GRAVITY_M_S2 = 9.80665

Vec3 = tuple[float, float, float]
OptVec3 = tuple[float | None, float | None, float | None]

ZERO3: Vec3 = (0.0, 0.0, 0.0)
NONE3: OptVec3 = (None, None, None)


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _clip(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def _clip_norm2(x: float, y: float, limit: float) -> tuple[float, float]:
    norm = math.hypot(x, y)
    if norm <= limit or norm == 0.0:
        return x, y
    scale = limit / norm
    return x * scale, y * scale


@dataclass(frozen=True)
class CopterLimits:
    """Speed, acceleration and jerk limits and controller gains of the copter."""

    max_speed_xy_m_s: float = 8.0
    max_speed_up_m_s: float = 2.5
    max_speed_down_m_s: float = 1.5
    max_accel_xy_m_s2: float = 3.0
    max_accel_z_m_s2: float = 3.0
    max_jerk_m_s3: float = 15.0
    kp_pos_1_s: float = 1.0
    kp_vel_1_s: float = 2.5
    ki_vel_1_s2: float = 0.2
    max_vel_integral_m_s2: float = 1.0
    accel_time_constant_s: float = 0.25
    brake_accel_fraction: float = 0.6  # braking margin for the lag and the jerk limit
    kp_yaw_1_s: float = 2.0
    max_yaw_rate_rad_s: float = math.radians(90.0)
    #: Linear horizontal air drag per unit mass (1/s): the net acceleration is the
    #: commanded one minus drag x velocity, a force the position controller does not know
    #: about and takes up with its velocity integrator, so a moving copter lags its
    #: setpoints and overshoots where they stop.
    drag_1_s: float = 0.0


#: PX4's SITL vehicle: SIH's linear drag (SIH_KDV 1 N/(m/s) on SIH_MASS 1 kg) under PX4's
#: default multicopter position control (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8,
#: MPC_XY_VEL_I_ACC 0.4, tilt up to MPC_TILTMAX_AIR 45 deg). PX4 v1.16.2 SITL sent a
#: setpoint ramp (position, velocity and acceleration) to 1.3 m/s and to 4 m/s lags it by
#: 0.6 / 1.6 m in the cruise and overshoots the stop by 0.5 / 1.1 m; this model by
#: 0.4-0.5 / 1.3-1.4 m and 0.35 / 0.95 m (0.18 / 0.15 m RMS apart over the runs; without
#: the drag 0.49 / 1.12 m apart: it tracked within 0.1 m). Its vertical loop is stiffer
#: (MPC_Z_VEL_P_ACC 4): the drag here is horizontal only.
PX4_SIH_COPTER = CopterLimits(
    max_accel_xy_m_s2=9.8, kp_pos_1_s=0.95, kp_vel_1_s=1.8, ki_vel_1_s2=0.4,
    max_vel_integral_m_s2=3.0, drag_1_s=1.0,
)  # fmt: skip


@dataclass(frozen=True)
class CopterState:
    """Copter state in the local NED frame (origin at home, on the ground)."""

    position_ned_m: Vec3 = ZERO3
    velocity_ned_m_s: Vec3 = ZERO3
    accel_ned_m_s2: Vec3 = ZERO3
    vel_integral_m_s2: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0

    @property
    def on_ground(self) -> bool:
        return self.position_ned_m[2] >= -0.02


@dataclass(frozen=True)
class CopterTarget:
    """What the position controller tracks; None means the field is ignored.

    Position with velocity is a position target with velocity feed-forward;
    acceleration is always feed-forward. An axis with nothing set holds zero
    velocity. Yaw wins over yaw rate when both are set.
    """

    position_ned_m: OptVec3 = NONE3
    velocity_ned_m_s: OptVec3 = NONE3
    accel_ned_m_s2: OptVec3 = NONE3
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    @property
    def has_velocity_or_accel(self) -> bool:
        return any(v is not None for v in (*self.velocity_ned_m_s, *self.accel_ned_m_s2))


def hold_target(position_ned_m: Vec3, yaw_rad: float | None = None) -> CopterTarget:
    """A target that holds a fixed position (and optionally yaw)."""
    return CopterTarget(position_ned_m=position_ned_m, yaw_rad=yaw_rad)


def _sqrt_controller(error_m: float, kp_1_s: float, accel_m_s2: float) -> float:
    """Speed per metre of error: kp near the target, sqrt(2 a d) far from it."""
    linear_m = accel_m_s2 / (kp_1_s * kp_1_s)
    if error_m <= linear_m:
        return kp_1_s
    return math.sqrt(2.0 * accel_m_s2 * (error_m - linear_m / 2.0)) / error_m


def step_copter(
    state: CopterState,
    target: CopterTarget,
    limits: CopterLimits,
    dt_s: float,
    motors_on: bool,
) -> CopterState:
    """Advance the copter by dt_s seconds.

    Cascade: P on position gives a velocity command (plus feed-forward), PI on
    velocity gives an acceleration command (plus feed-forward); the real
    acceleration follows it with a first-order lag and a jerk limit. With the
    motors off the copter is either resting on the ground or falling.
    """
    pos = state.position_ned_m
    vel = state.velocity_ned_m_s
    if not motors_on:
        if state.on_ground:
            return replace(
                state,
                position_ned_m=(pos[0], pos[1], 0.0),
                velocity_ned_m_s=ZERO3,
                accel_ned_m_s2=ZERO3,
                vel_integral_m_s2=ZERO3,
                yaw_rate_rad_s=0.0,
            )
        falling_acc: Vec3 = (0.0, 0.0, GRAVITY_M_S2)
        return _integrate(state, falling_acc, state.vel_integral_m_s2, 0.0, dt_s)

    pos_err = [0.0, 0.0, 0.0]
    vel_cmd: list[float] = [0.0, 0.0, 0.0]
    for axis in range(3):
        p_sp = target.position_ned_m[axis]
        v_sp = target.velocity_ned_m_s[axis]
        vel_cmd[axis] = v_sp if v_sp is not None else 0.0
        if p_sp is not None:
            pos_err[axis] = p_sp - pos[axis]
    # Square-root shaping of the position error, as ArduPilot's sqrt_controller:
    # a plain P term would arrive too fast to brake within the acceleration limit.
    brake_xy = limits.brake_accel_fraction * limits.max_accel_xy_m_s2
    brake_z = limits.brake_accel_fraction * limits.max_accel_z_m_s2
    gain_xy = _sqrt_controller(math.hypot(pos_err[0], pos_err[1]), limits.kp_pos_1_s, brake_xy)
    vel_cmd[0] += gain_xy * pos_err[0]
    vel_cmd[1] += gain_xy * pos_err[1]
    vel_cmd[2] += _sqrt_controller(abs(pos_err[2]), limits.kp_pos_1_s, brake_z) * pos_err[2]
    vel_cmd[0], vel_cmd[1] = _clip_norm2(vel_cmd[0], vel_cmd[1], limits.max_speed_xy_m_s)
    vel_cmd[2] = _clip(vel_cmd[2], -limits.max_speed_up_m_s, limits.max_speed_down_m_s)

    integral = list(state.vel_integral_m_s2)
    acc_cmd: list[float] = [0.0, 0.0, 0.0]
    for axis in range(3):
        err = vel_cmd[axis] - vel[axis]
        # Clamped integrator: enough to remove steady errors, not to wind up.
        integral[axis] = _clip(
            integral[axis] + limits.ki_vel_1_s2 * err * dt_s,
            -limits.max_vel_integral_m_s2,
            limits.max_vel_integral_m_s2,
        )
        a_ff = target.accel_ned_m_s2[axis]
        acc_cmd[axis] = limits.kp_vel_1_s * err + integral[axis] + (a_ff or 0.0)
    acc_cmd[0], acc_cmd[1] = _clip_norm2(acc_cmd[0], acc_cmd[1], limits.max_accel_xy_m_s2)
    acc_cmd[2] = _clip(acc_cmd[2], -limits.max_accel_z_m_s2, limits.max_accel_z_m_s2)

    acc = list(state.accel_ned_m_s2)
    max_delta = limits.max_jerk_m_s3 * dt_s
    for axis in range(3):
        delta = (acc_cmd[axis] - acc[axis]) * dt_s / limits.accel_time_constant_s
        acc[axis] += _clip(delta, -max_delta, max_delta)

    if target.yaw_rad is not None:
        yaw_rate_cmd = limits.kp_yaw_1_s * wrap_pi(target.yaw_rad - state.yaw_rad)
    elif target.yaw_rate_rad_s is not None:
        yaw_rate_cmd = target.yaw_rate_rad_s
    else:
        yaw_rate_cmd = 0.0
    yaw_rate = _clip(yaw_rate_cmd, -limits.max_yaw_rate_rad_s, limits.max_yaw_rate_rad_s)
    integral3: Vec3 = (integral[0], integral[1], integral[2])
    net: Vec3 = (acc[0] - limits.drag_1_s * vel[0], acc[1] - limits.drag_1_s * vel[1], acc[2])
    nxt = _integrate(state, net, integral3, yaw_rate, dt_s)
    if limits.drag_1_s > 0.0:
        # The acceleration state is the controller's (the thrust's tilt), not the net one.
        nxt = replace(nxt, accel_ned_m_s2=(acc[0], acc[1], nxt.accel_ned_m_s2[2]))
    # The lag lets the speed overshoot its command; the limits are hard, so cap the
    # velocity itself (the acceleration state stays smooth for the jerk limit).
    vn, ve = _clip_norm2(nxt.velocity_ned_m_s[0], nxt.velocity_ned_m_s[1], limits.max_speed_xy_m_s)
    vd = _clip(nxt.velocity_ned_m_s[2], -limits.max_speed_up_m_s, limits.max_speed_down_m_s)
    return replace(nxt, velocity_ned_m_s=(vn, ve, vd))


def stopping_point(state: CopterState, limits: CopterLimits) -> Vec3:
    """Where the copter comes to rest braking at its acceleration limit (NED, m)."""
    pos, vel = state.position_ned_m, state.velocity_ned_m_s
    f = limits.brake_accel_fraction
    acc = (f * limits.max_accel_xy_m_s2, f * limits.max_accel_xy_m_s2, f * limits.max_accel_z_m_s2)
    n, e, d = (pos[i] + vel[i] * abs(vel[i]) / (2.0 * acc[i]) for i in range(3))
    return (n, e, d)


def _integrate(
    state: CopterState, acc: Vec3, integral: Vec3, yaw_rate_rad_s: float, dt_s: float
) -> CopterState:
    # Semi-implicit Euler: velocity first, then position with the new velocity.
    vel = [state.velocity_ned_m_s[i] + acc[i] * dt_s for i in range(3)]
    pos = [state.position_ned_m[i] + vel[i] * dt_s for i in range(3)]
    acc_out = list(acc)
    if pos[2] > 0.0:
        # The ground: no sinking into it; a touchdown kills the horizontal drift too.
        pos[2] = 0.0
        vel = [0.0, 0.0, min(vel[2], 0.0)]
        acc_out[2] = min(acc_out[2], 0.0)
    return CopterState(
        position_ned_m=(pos[0], pos[1], pos[2]),
        velocity_ned_m_s=(vel[0], vel[1], vel[2]),
        accel_ned_m_s2=(acc_out[0], acc_out[1], acc_out[2]),
        vel_integral_m_s2=integral,
        yaw_rad=wrap_pi(state.yaw_rad + yaw_rate_rad_s * dt_s),
        yaw_rate_rad_s=yaw_rate_rad_s,
    )


def attitude_from_accel(accel_ned_m_s2: Vec3, yaw_rad: float) -> tuple[float, float]:
    """Roll and pitch (rad) a copter needs to produce this acceleration at this yaw."""
    a_n, a_e, a_d = accel_ned_m_s2
    forward = math.cos(yaw_rad) * a_n + math.sin(yaw_rad) * a_e
    right = -math.sin(yaw_rad) * a_n + math.cos(yaw_rad) * a_e
    lift = max(GRAVITY_M_S2 - a_d, 0.1)
    return math.atan2(right, lift), -math.atan2(forward, lift)


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[float]:
    """[w, x, y, z] for a ZYX (yaw, pitch, roll) rotation."""
    cr, sr = math.cos(roll_rad / 2), math.sin(roll_rad / 2)
    cp, sp = math.cos(pitch_rad / 2), math.sin(pitch_rad / 2)
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def euler_from_quaternion(q: list[float] | tuple[float, ...]) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad) from [w, x, y, z]."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(_clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@dataclass(frozen=True)
class GimbalLimits:
    """Angle limits (vehicle frame) and the slew-rate limit of the gimbal."""

    pitch_min_rad: float = math.radians(-90.0)
    pitch_max_rad: float = math.radians(30.0)
    yaw_min_rad: float = math.radians(-160.0)
    yaw_max_rad: float = math.radians(160.0)
    max_rate_rad_s: float = math.radians(90.0)
    kp_angle_1_s: float = 5.0


@dataclass(frozen=True)
class GimbalState:
    """Gimbal angles relative to the vehicle body, and their rates."""

    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    pitch_rate_rad_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class AxisTarget:
    """One gimbal axis: an angle (with optional rate feed-forward) or a pure rate."""

    angle_rad: float | None = None
    rate_rad_s: float | None = None


def _step_axis(
    angle: float, target: AxisTarget, low: float, high: float, limits: GimbalLimits, dt_s: float
) -> tuple[float, float]:
    if target.angle_rad is not None:
        goal = _clip(target.angle_rad, low, high)
        rate_cmd = limits.kp_angle_1_s * (goal - angle) + (target.rate_rad_s or 0.0)
    else:
        rate_cmd = target.rate_rad_s or 0.0
    rate = _clip(rate_cmd, -limits.max_rate_rad_s, limits.max_rate_rad_s)
    new_angle = _clip(angle + rate * dt_s, low, high)
    return new_angle, (new_angle - angle) / dt_s


def step_gimbal(
    state: GimbalState,
    pitch: AxisTarget,
    yaw: AxisTarget,
    limits: GimbalLimits,
    dt_s: float,
) -> GimbalState:
    """Advance the gimbal: rate-limited slew, clamped to the angle limits."""
    p, p_rate = _step_axis(
        state.pitch_rad, pitch, limits.pitch_min_rad, limits.pitch_max_rad, limits, dt_s
    )
    y, y_rate = _step_axis(state.yaw_rad, yaw, limits.yaw_min_rad, limits.yaw_max_rad, limits, dt_s)
    return GimbalState(pitch_rad=p, yaw_rad=y, pitch_rate_rad_s=p_rate, yaw_rate_rad_s=y_rate)


def servo_demand(
    state: GimbalState, pitch: AxisTarget, yaw: AxisTarget, limits: GimbalLimits
) -> tuple[float, float]:
    """ArduPilot's servo mount (AP_Mount_Servo): the (tilt, body-frame pan) it demands. An
    angle target is demanded at once (written to the servos on every update, no slew),
    clamped to the mount's range; an axis without one keeps ``state``'s angle (a rate
    target is integrated there by :func:`step_gimbal`). ``yaw`` in the body frame."""
    tilt = state.pitch_rad
    if pitch.angle_rad is not None:
        tilt = _clip(pitch.angle_rad, limits.pitch_min_rad, limits.pitch_max_rad)
    pan = state.yaw_rad
    if yaw.angle_rad is not None:
        pan = _clip(yaw.angle_rad, limits.yaw_min_rad, limits.yaw_max_rad)
    return tilt, pan


def step_direct_mount(
    state: GimbalState, pitch: AxisTarget, yaw: AxisTarget, limits: GimbalLimits, dt_s: float
) -> GimbalState:
    """One step of a mount the autopilot drives itself (ArduPilot's servo mount, PX4's
    own gimbal output with MNT_MODE_OUT 0): on its angle targets at once
    (:func:`servo_demand`), rate-only axes integrated (:func:`step_gimbal`); the rates are
    the step's change. ``yaw`` in the body frame."""
    tilt, pan = servo_demand(step_gimbal(state, pitch, yaw, limits, dt_s), pitch, yaw, limits)
    return GimbalState(
        pitch_rad=tilt,
        yaw_rad=pan,
        pitch_rate_rad_s=(tilt - state.pitch_rad) / dt_s,
        yaw_rate_rad_s=wrap_pi(pan - state.yaw_rad) / dt_s,
    )


@dataclass(frozen=True)
class LensLimits:
    """Zoom and focus ranges and motor speeds (full travel fraction per second).

    Focus travel is linear in dioptres (1/distance), as on real focus rings.
    """

    focal_min_mm: float = 24.0
    focal_max_mm: float = 240.0
    focus_min_m: float = 0.5
    focus_max_m: float = 200.0
    zoom_motor_speed_1_s: float = 0.1
    focus_motor_speed_1_s: float = 0.5


@dataclass(frozen=True)
class LensState:
    """Motor positions, 0 (wide / near) to 1 (tele / far)."""

    zoom_pos: float = 0.0
    focus_pos: float = 1.0


def focal_mm_from_pos(pos: float, limits: LensLimits) -> float:
    return limits.focal_min_mm + _clip(pos, 0.0, 1.0) * (limits.focal_max_mm - limits.focal_min_mm)


def pos_from_focal_mm(focal_mm: float, limits: LensLimits) -> float:
    span = limits.focal_max_mm - limits.focal_min_mm
    return _clip((focal_mm - limits.focal_min_mm) / span, 0.0, 1.0)


def focus_m_from_pos(pos: float, limits: LensLimits) -> float:
    near, far = 1.0 / limits.focus_min_m, 1.0 / limits.focus_max_m
    return 1.0 / (near + _clip(pos, 0.0, 1.0) * (far - near))


def pos_from_focus_m(focus_m: float, limits: LensLimits) -> float:
    near, far = 1.0 / limits.focus_min_m, 1.0 / limits.focus_max_m
    dioptre = 1.0 / _clip(focus_m, limits.focus_min_m, limits.focus_max_m)
    return _clip((dioptre - near) / (far - near), 0.0, 1.0)


def _move(pos: float, goal: float, speed_1_s: float, dt_s: float) -> float:
    step = speed_1_s * dt_s
    return _clip(pos + _clip(goal - pos, -step, step), 0.0, 1.0)


def step_lens(
    state: LensState, zoom_goal: float, focus_goal: float, limits: LensLimits, dt_s: float
) -> LensState:
    """Move both lens motors towards their goal positions at their speed limits."""
    return LensState(
        zoom_pos=_move(state.zoom_pos, zoom_goal, limits.zoom_motor_speed_1_s, dt_s),
        focus_pos=_move(state.focus_pos, focus_goal, limits.focus_motor_speed_1_s, dt_s),
    )
