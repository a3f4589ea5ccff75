"""MAVLink messages' fields turned into telemetry records: pure, one decoder per message.

A decoder takes the message's fields by their common.xml names (pymavlink's
``msg.to_dict()`` or MAVSDK's ``MavlinkDirect`` JSON: the same names), the time it was
received and the sending component, and returns the record it means (or None when the
message carries nothing usable, e.g. a non-finite quaternion). Units become SI here and
only here: 1e-7 degrees, millimetres and centidegrees never reach the snapshot.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from cinepilot.adapters.gimbal_frames import euler_from_quaternion
from cinepilot.adapters.telemetry import (
    AttitudeEuler,
    CameraInformation,
    CameraSettings,
    EkfStatus,
    GeoPoint,
    GimbalManagerInformation,
    GimbalManagerStatus,
    GlobalPosition,
    LandedState,
    LocalPositionNed,
    SysStatus,
)

Fields = Mapping[str, Any]
Decoder = Callable[[Fields, float, int], object | None]


def text(value: Any) -> str:
    """A MAVLink char array as text: a str, bytes or a list of byte values, NUL-ended."""
    if isinstance(value, str):
        return value.split("\0", 1)[0]
    raw = value if isinstance(value, (bytes, bytearray)) else bytes(int(v) for v in value)
    return bytes(raw).split(b"\0", 1)[0].decode("utf-8", errors="replace")


def local_position(f: Fields, now: float, component: int) -> LocalPositionNed:
    return LocalPositionNed(
        received_s=now,
        position_ned_m=(float(f["x"]), float(f["y"]), float(f["z"])),
        velocity_ned_m_s=(float(f["vx"]), float(f["vy"]), float(f["vz"])),
    )


def attitude(f: Fields, now: float, component: int) -> AttitudeEuler:
    return AttitudeEuler(
        received_s=now,
        roll_rad=float(f["roll"]),
        pitch_rad=float(f["pitch"]),
        yaw_rad=float(f["yaw"]),
        yaw_rate_rad_s=float(f["yawspeed"]),
    )


def attitude_quaternion(f: Fields, now: float, component: int) -> AttitudeEuler | None:
    q = (f["q1"], f["q2"], f["q3"], f["q4"])
    if not all(math.isfinite(v) for v in q):
        return None
    roll, pitch, yaw = euler_from_quaternion(q)
    return AttitudeEuler(now, roll, pitch, yaw, float(f["yawspeed"]))


def global_position(f: Fields, now: float, component: int) -> GlobalPosition:
    hdg = f["hdg"]
    return GlobalPosition(
        received_s=now,
        latitude_deg=f["lat"] * 1e-7,
        longitude_deg=f["lon"] * 1e-7,
        altitude_amsl_m=f["alt"] * 1e-3,
        relative_altitude_m=f["relative_alt"] * 1e-3,
        heading_rad=None if hdg == 65535 else math.radians(hdg / 100.0),
    )


def geo_point(f: Fields, now: float, component: int) -> GeoPoint:
    """HOME_POSITION or GPS_GLOBAL_ORIGIN."""
    return GeoPoint(now, f["latitude"] * 1e-7, f["longitude"] * 1e-7, f["altitude"] * 1e-3)


def landed_state(f: Fields, now: float, component: int) -> LandedState:
    try:
        return LandedState(int(f["landed_state"]))
    except ValueError:
        return LandedState.UNDEFINED


def sys_status(f: Fields, now: float, component: int) -> SysStatus:
    return SysStatus(
        received_s=now,
        present=int(f.get("onboard_control_sensors_present", 0)),
        enabled=int(f.get("onboard_control_sensors_enabled", 0)),
        health=int(f.get("onboard_control_sensors_health", 0)),
    )


def ekf_status(f: Fields, now: float, component: int) -> EkfStatus:
    return EkfStatus(received_s=now, flags=int(f.get("flags", 0)))


def gimbal_manager_information(f: Fields, now: float, component: int) -> GimbalManagerInformation:
    return GimbalManagerInformation(
        received_s=now,
        gimbal_device_id=int(f["gimbal_device_id"]),
        cap_flags=int(f["cap_flags"]),
        pitch_min_rad=float(f["pitch_min"]),
        pitch_max_rad=float(f["pitch_max"]),
        yaw_min_rad=float(f["yaw_min"]),
        yaw_max_rad=float(f["yaw_max"]),
    )


def gimbal_manager_status(f: Fields, now: float, component: int) -> GimbalManagerStatus:
    return GimbalManagerStatus(
        received_s=now,
        gimbal_device_id=int(f["gimbal_device_id"]),
        primary_control=(int(f["primary_control_sysid"]), int(f["primary_control_compid"])),
        secondary_control=(int(f["secondary_control_sysid"]), int(f["secondary_control_compid"])),
        flags=int(f["flags"]),
    )


def camera_information(f: Fields, now: float, component: int) -> CameraInformation:
    return CameraInformation(
        received_s=now,
        component_id=component,
        vendor_name=text(f["vendor_name"]),
        model_name=text(f["model_name"]),
        focal_length_mm=float(f["focal_length"]),
        sensor_width_mm=float(f["sensor_size_h"]),
        sensor_height_mm=float(f["sensor_size_v"]),
        resolution_px=(int(f["resolution_h"]), int(f["resolution_v"])),
        flags=int(f["flags"]),
    )


def camera_settings(f: Fields, now: float, component: int) -> CameraSettings:
    return CameraSettings(
        received_s=now,
        component_id=component,
        zoom_level_percent=float(f["zoomLevel"]),
        focus_level_percent=float(f["focusLevel"]),
    )


#: Message name -> (the :class:`VehicleTelemetry` field it sets, its decoder).
RECORDS: dict[str, tuple[str, Decoder]] = {
    "LOCAL_POSITION_NED": ("local_position", local_position),
    "ATTITUDE": ("attitude", attitude),
    "ATTITUDE_QUATERNION": ("attitude", attitude_quaternion),
    "GLOBAL_POSITION_INT": ("global_position", global_position),
    "HOME_POSITION": ("home", geo_point),
    "GPS_GLOBAL_ORIGIN": ("origin", geo_point),
    "EXTENDED_SYS_STATE": ("landed_state", landed_state),
    "SYS_STATUS": ("sys_status", sys_status),
    "EKF_STATUS_REPORT": ("ekf", ekf_status),
    "GIMBAL_MANAGER_INFORMATION": ("gimbal_manager", gimbal_manager_information),
    "GIMBAL_MANAGER_STATUS": ("gimbal_status", gimbal_manager_status),
    "CAMERA_INFORMATION": ("camera", camera_information),
    "CAMERA_SETTINGS": ("camera_settings", camera_settings),
}
