"""Frames and rotations. The one module that knows the conventions.

World frame: the autopilot's local NED frame (x north, y east, z down), metres.
Body/gimbal frame: FRD (x forward, y right, z down), the aerospace convention used by
MAVLink ATTITUDE and GIMBAL_DEVICE_ATTITUDE_STATUS.
Camera optical frame: x right, y down, z forward (the pinhole convention of the paper).

A camera orientation ``R`` (3x3) maps optical-frame vectors into the world frame: its
columns are the optical axes expressed in NED. ``R_frd`` maps FRD vectors into NED and
is built from roll-pitch-yaw as ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` (ZYX intrinsic).
Quaternions are (w, x, y, z), Hamilton, rotating FRD into NED as MAVLink's are.

Everything accepts numpy arrays; the functions the MPC needs (``hat``, ``so3_exp``,
``rpy_to_rotation``) also accept CasADi symbols.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cinepilot.core import backend as B

FloatArray = NDArray[np.float64]

#: Columns: optical x (right), y (down), z (forward) expressed in FRD.
R_FRD_FROM_OPTICAL: FloatArray = np.array(
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=float
)
R_OPTICAL_FROM_FRD: FloatArray = R_FRD_FROM_OPTICAL.T.copy()


def wrap_angle(angle_rad: ArrayLike) -> Any:
    """Wrap an angle (or array of angles) to [-pi, pi)."""
    a = np.asarray(angle_rad, dtype=float)
    wrapped = (a + np.pi) % (2.0 * np.pi) - np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def hat(w: Any) -> Any:
    """Skew-symmetric matrix [w]x such that hat(w) @ v == cross(w, v)."""
    return B.matrix3([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee(m: ArrayLike) -> FloatArray:
    """Inverse of :func:`hat`: the axial vector of the skew-symmetric part of ``m``."""
    a = np.asarray(m, dtype=float)
    return 0.5 * np.array([a[2, 1] - a[1, 2], a[0, 2] - a[2, 0], a[1, 0] - a[0, 1]])


def _exp_coefficients(theta_sq: Any) -> tuple[Any, Any]:
    """sin(t)/t and (1-cos t)/t^2 as functions of t^2.

    Numbers use the closed form (with the series near zero); symbols use the Taylor series
    to order t^8, which is smooth at zero for the solver and exact to 1e-10 for
    |t| <= 0.6 rad, far beyond one MPC step of a gimbal (1 rad/s * 0.3 s).
    """
    if B.is_symbolic(theta_sq):
        t2 = theta_sq
        a = 1.0 - t2 / 6.0 + t2**2 / 120.0 - t2**3 / 5040.0 + t2**4 / 362880.0
        b = 0.5 - t2 / 24.0 + t2**2 / 720.0 - t2**3 / 40320.0 + t2**4 / 3628800.0
        return a, b
    t2 = float(theta_sq)
    if t2 < 1e-8:
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    t = math.sqrt(t2)
    return math.sin(t) / t, (1.0 - math.cos(t)) / t2


def so3_exp(w: Any) -> Any:
    """Rotation matrix exp([w]x) of a rotation vector ``w`` [rad] (Rodrigues)."""
    if not B.is_symbolic(w):
        w = np.asarray(w, dtype=float).reshape(3)
    big_w = hat(w)
    a, b = _exp_coefficients(B.sum_squares(w))
    return B.eye3(w) + a * big_w + b * (big_w @ big_w)


def so3_log(rotation: ArrayLike) -> FloatArray:
    """Rotation vector [rad] of a rotation matrix, the inverse of :func:`so3_exp`."""
    r = np.asarray(rotation, dtype=float)
    cos_t = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    theta = math.acos(cos_t)
    if theta < 1e-6:
        return vee(r)
    if math.pi - theta < 1e-4:
        # Near pi the skew part vanishes: take the axis from the symmetric part.
        m = (r + np.eye(3)) / 2.0
        k = int(np.argmax(np.diag(m)))
        axis = m[:, k] / math.sqrt(max(m[k, k], 1e-300))
        axis /= np.linalg.norm(axis)
        # Resolve the sign with the (small) skew part when it carries information.
        if float(np.dot(vee(r), axis)) < 0.0:
            axis = -axis
        return theta * axis
    # vee(R) = sin(theta) * axis.
    return theta / math.sin(theta) * vee(r)


def rpy_to_rotation(roll_rad: Any, pitch_rad: Any, yaw_rad: Any) -> Any:
    """FRD-to-NED rotation ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = B.cos(roll_rad), B.sin(roll_rad)
    cp, sp = B.cos(pitch_rad), B.sin(pitch_rad)
    cy, sy = B.cos(yaw_rad), B.sin(yaw_rad)
    return B.matrix3(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rotation_to_rpy(rotation: ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of an FRD-to-NED rotation; pitch in [-pi/2, pi/2]."""
    r = np.asarray(rotation, dtype=float)
    pitch = -math.asin(float(np.clip(r[2, 0], -1.0, 1.0)))
    if abs(r[2, 0]) > 1.0 - 1e-9:
        # Gimbal lock: roll and yaw are coupled; put it all in yaw.
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    else:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def quaternion_to_rotation(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrix of a (w, x, y, z) quaternion; the quaternion is normalised first."""
    q = np.asarray(q_wxyz, dtype=float).reshape(4)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {q.tolist()} has no direction")
    w, x, y, z = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quaternion(rotation: ArrayLike) -> FloatArray:
    """(w, x, y, z) quaternion with w >= 0 of a rotation matrix (Shepperd's method)."""
    r = np.asarray(rotation, dtype=float)
    tr = float(np.trace(r))
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = np.array(
            [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2.0
        q = np.array(
            [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        )
    elif r[1, 1] > r[2, 2]:
        s = math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2.0
        q = np.array(
            [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
        )
    else:
        s = math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2.0
        q = np.array(
            [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
        )
    q /= np.linalg.norm(q)
    return q if q[0] >= 0.0 else -q


def rpy_to_quaternion(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    return rotation_to_quaternion(rpy_to_rotation(roll_rad, pitch_rad, yaw_rad))


def quaternion_to_rpy(q_wxyz: ArrayLike) -> tuple[float, float, float]:
    return rotation_to_rpy(quaternion_to_rotation(q_wxyz))


def nearest_rotation(m: ArrayLike) -> FloatArray:
    """The rotation closest to ``m`` in Frobenius norm (removes integration drift)."""
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=float))
    d = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(u @ vt)))])
    return u @ d @ vt


def camera_rotation(roll_rad: Any, pitch_rad: Any, yaw_rad: Any) -> Any:
    """Optical-to-NED camera orientation of a gimbal at roll/pitch/yaw (FRD angles).

    Pitch is positive nose-up (so looking down is negative pitch), yaw from north
    towards east, as in GIMBAL_DEVICE_ATTITUDE_STATUS in the earth frame.
    """
    r_frd = rpy_to_rotation(roll_rad, pitch_rad, yaw_rad)
    return r_frd @ R_FRD_FROM_OPTICAL


def camera_rpy(rotation: ArrayLike) -> tuple[float, float, float]:
    """Gimbal (roll, pitch, yaw) [rad] of an optical-to-NED camera orientation."""
    return rotation_to_rpy(np.asarray(rotation, dtype=float) @ R_OPTICAL_FROM_FRD)


def camera_roll_sine(rotation: Any) -> Any:
    """Down component of the optical x axis: zero iff the horizon is level."""
    return rotation[2, 0]


def camera_pitch_sine(rotation: Any) -> Any:
    """Sine of the camera pitch (positive up): minus the down component of the optical axis."""
    return -rotation[2, 2]


def desired_camera_rotation(
    target_yaw_rad: float, relative_yaw_rad: float, pitch_rad: float
) -> FloatArray:
    """Level camera orientation looking along yaw ``target_yaw + relative_yaw`` at ``pitch``.

    A relative yaw of pi looks back at the target's face (front shot); -pi/2 looks at
    its right side from its right (the paper's seq. 2 with pitch -0.3 rad).
    """
    return np.asarray(
        camera_rotation(0.0, pitch_rad, target_yaw_rad + relative_yaw_rad), dtype=float
    )


def heading_rotation(yaw_rad: float) -> FloatArray:
    """FRD-to-NED rotation of an upright target facing ``yaw_rad``."""
    return np.asarray(rpy_to_rotation(0.0, 0.0, yaw_rad), dtype=float)


def look_at(camera_ned_m: ArrayLike, target_ned_m: ArrayLike) -> FloatArray:
    """Level (zero-roll) camera orientation at ``camera_ned_m`` whose axis hits the target."""
    d = np.asarray(target_ned_m, dtype=float) - np.asarray(camera_ned_m, dtype=float)
    horizontal = math.hypot(d[0], d[1])
    if horizontal < 1e-9 and abs(d[2]) < 1e-9:
        raise ValueError("camera and target coincide: no direction to look at")
    yaw = math.atan2(d[1], d[0])
    pitch = math.atan2(-d[2], horizontal)
    return np.asarray(camera_rotation(0.0, pitch, yaw), dtype=float)


def world_to_camera(rotation: Any, camera_ned_m: Any, point_ned_m: Any) -> Any:
    """Optical-frame coordinates [m] of a world point: ``R^T (p - p_cam)``."""
    return rotation.T @ (point_ned_m - camera_ned_m)


def body_to_world(rotation_frd: Any, origin_ned_m: Any, offset_frd_m: Any) -> Any:
    """World position of a point given in a body's FRD frame (e.g. a target's nose)."""
    return origin_ned_m + rotation_frd @ offset_frd_m


def servo_mount_output(
    target_rpy_rad: tuple[float, float, float], vehicle_rpy_rad: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Body-frame servo angles (roll, tilt, pan) [rad] a stabilising servo mount drives for
    an angle target with earth-frame roll and pitch and an earth-frame yaw, the way
    ArduPilot's servo mount does it (AP_Mount_Servo::update_angle_outputs): pan is the
    target yaw less the vehicle's; roll and tilt are the targets less the vehicle's lean,
    the lean rotated into the pan. First order only: the camera, the vehicle's rotation
    followed by these angles, is off the target by about roll x sin(tilt) in yaw."""
    t_roll, t_pitch, t_yaw = target_rpy_rad
    pan = float(wrap_angle(t_yaw - vehicle_rpy_rad[2]))
    lean_roll, lean_pitch = _lean_in_pan(vehicle_rpy_rad, pan)
    return t_roll - lean_roll, t_pitch - lean_pitch, pan


def _lean_in_pan(
    vehicle_rpy_rad: tuple[float, float, float], pan_rad: float
) -> tuple[float, float]:
    """The vehicle's (roll, pitch) rotated by -pan: the lean about the mount's own axes."""
    c, s = math.cos(-pan_rad), math.sin(-pan_rad)
    roll, pitch = vehicle_rpy_rad[0], vehicle_rpy_rad[1]
    return roll * c - pitch * s, roll * s + pitch * c


def servo_mount_target(
    pitch_rad: float, yaw_rad: float, vehicle_rpy_rad: tuple[float, float, float]
) -> tuple[float, float, float]:
    """The angle target (roll, pitch, earth-frame yaw) [rad] for which a servo mount
    (:func:`servo_mount_output`) on a vehicle at ``vehicle_rpy_rad`` holds the camera at
    exactly (roll 0, ``pitch_rad``, ``yaw_rad``): the servo angles of that camera in the
    body frame, plus the lean the mount will take off again. The optical axis does not
    depend on the roll servo, so a mount without one still points exactly."""
    r_v = np.asarray(rpy_to_rotation(*vehicle_rpy_rad), dtype=float)
    r_c = np.asarray(rpy_to_rotation(0.0, pitch_rad, yaw_rad), dtype=float)
    roll, tilt, pan = rotation_to_rpy(r_v.T @ r_c)
    lean_roll, lean_pitch = _lean_in_pan(vehicle_rpy_rad, pan)
    return roll + lean_roll, tilt + lean_pitch, float(wrap_angle(pan + vehicle_rpy_rad[2]))
