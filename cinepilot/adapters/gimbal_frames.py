"""Pure MAVLink attitude maths: quaternions, and how a gimbal's report and target are read.

No I/O and no state: angles in radians, ZYX Euler (roll, pitch, yaw clockwise from north),
quaternions w-x-y-z as MAVLink carries them.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence

from cinepilot.adapters.telemetry import AttitudeEuler, GimbalAttitude
from cinepilot.control.commands import GimbalCommand
from cinepilot.core import geometry


def wrap_pi(angle_rad: float) -> float:
    return math.atan2(math.sin(angle_rad), math.cos(angle_rad))


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list[float]:
    """w-x-y-z quaternion of ZYX Euler angles (the inverse of ``euler_from_quaternion``)."""
    return [float(v) for v in geometry.rpy_to_quaternion(roll_rad, pitch_rad, yaw_rad)]


def euler_from_quaternion(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians, ZYX convention, from a w-x-y-z quaternion."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


GIMBAL_DEVICE_FLAGS_YAW_LOCK = 16
GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME = 64


def compose_body_mount(
    vehicle_rpy_rad: tuple[float, float, float], mount_rpy_rad: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Earth-frame camera (roll, pitch, yaw) of a mount at body-frame servo angles.

    A servo gimbal holds the camera at ``mount_rpy_rad`` relative to the airframe, so the
    camera's attitude in NED is the vehicle's rotation followed by the mount's.
    """
    rotation = geometry.rpy_to_rotation(*vehicle_rpy_rad) @ geometry.rpy_to_rotation(*mount_rpy_rad)
    return geometry.rotation_to_rpy(rotation)


#: The newest vehicle attitude the servo-mount pre-compensation uses (s): older, the
#: vehicle has moved on and the plain target is sent.
SERVO_MOUNT_ATTITUDE_MAX_AGE_S = 0.5


def gimbal_angle_target(
    command: GimbalCommand,
    servo_mount: bool,
    attitude: AttitudeEuler | None,
    now_s: float,
) -> tuple[float, float, float]:
    """(roll, pitch, earth-frame yaw) [rad] of the GIMBAL_MANAGER_SET_ATTITUDE angle target
    for ``command``.

    A gimbal that stabilises itself takes the command's pitch and yaw as they are. ArduPilot's
    servo mount (``servo_mount``) subtracts the vehicle's lean from the target to first
    order only, which turns the airframe's roll into a camera yaw error of about
    roll x sin(tilt) (0.04 rad, ~50 px at 50 mm, while following at 0.13 rad of roll): for
    it the target is the one whose subtraction holds the camera exactly at the command
    (:func:`geometry.servo_mount_target`), from the newest vehicle attitude."""
    plain = (0.0, command.pitch_rad, command.yaw_rad)
    if (
        not servo_mount
        or attitude is None
        or not (0.0 <= now_s - attitude.received_s <= SERVO_MOUNT_ATTITUDE_MAX_AGE_S)
    ):
        return plain
    vehicle = (attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad)
    if not all(math.isfinite(v) for v in vehicle):
        return plain
    target = geometry.servo_mount_target(command.pitch_rad, command.yaw_rad, vehicle)
    return target if all(math.isfinite(v) for v in target) else plain


class GimbalReportFrame(enum.Enum):
    """How a GIMBAL_DEVICE_ATTITUDE_STATUS quaternion is to be read.

    ``PROTOCOL``: as gimbal protocol v2 says (roll and pitch relative to the horizon, yaw
    in the earth or vehicle frame by the flags): brushless gimbals, PX4's gimbal manager
    without stabilisation. ``BODY``: body-frame mount angles whatever the flags say:
    ArduPilot's servo mount (MNTx_TYPE 1) fills the quaternion with the servo angles it
    demands (earth-frame target minus the vehicle's lean) yet sends flags ROLL_LOCK |
    PITCH_LOCK | YAW_IN_VEHICLE_FRAME; PX4's AUX output with MNT_DO_STAB does the same.
    """

    PROTOCOL = "protocol"
    BODY = "body"


def gimbal_attitude_from_status(
    received_s: float,
    device_id: int,
    q_wxyz: Sequence[float],
    flags: int,
    vehicle_yaw_rad: float | None,
    frame: GimbalReportFrame = GimbalReportFrame.PROTOCOL,
    vehicle_rpy_rad: tuple[float, float, float] | None = None,
) -> GimbalAttitude | None:
    """GIMBAL_DEVICE_ATTITUDE_STATUS (quaternion + flags) as earth-frame camera angles.

    With ``frame`` BODY the quaternion is composed with the vehicle's attitude
    (``vehicle_rpy_rad``; None until an attitude arrived, and then no attitude is
    returned rather than a wrong one).
    """
    q = list(q_wxyz)
    if len(q) != 4 or not all(math.isfinite(v) for v in q):
        return None
    roll, pitch, yaw = euler_from_quaternion(q)
    yaw_earth: float | None
    yaw_body: float | None
    if frame is GimbalReportFrame.BODY:
        if vehicle_rpy_rad is None:
            return None
        roll, pitch, yaw = compose_body_mount(vehicle_rpy_rad, (roll, pitch, yaw))
        earth = False
        yaw_earth, yaw_body = wrap_pi(yaw), wrap_pi(yaw - vehicle_rpy_rad[2])
    else:
        if flags & GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME:
            earth = True
        elif flags & GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME:
            earth = False
        else:
            # Devices older than the frame flags: yaw lock means an earth-frame yaw.
            earth = bool(flags & GIMBAL_DEVICE_FLAGS_YAW_LOCK)
        if earth:
            yaw_earth = yaw
            yaw_body = None if vehicle_yaw_rad is None else wrap_pi(yaw - vehicle_yaw_rad)
        else:
            yaw_body = yaw
            yaw_earth = None if vehicle_yaw_rad is None else wrap_pi(yaw + vehicle_yaw_rad)
    return GimbalAttitude(received_s, device_id, roll, pitch, yaw_earth, yaw_body, earth, flags)
