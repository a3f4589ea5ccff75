"""The flight log's channels and their JSON schemas (what Foxglove shows as fields).

One schema per channel, JSON Schema draft 2020-12, ``title`` used as the MCAP schema name.
Every number the daemon logs may be ``null``: the recorder writes a non-finite float as
``null`` (``NaN`` is not JSON), so a NaN that reached a log is visible instead of fatal.
Units are in the field names, frames in the field names (``_ned``: the autopilot's local
NED frame, the world frame of the controller). ``stamp_s`` in a payload is the time the
content refers to (a track's measurement time, a plan's x_0), on the daemon's clock; the
MCAP log time of the record is the time it was logged.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

INPUTS_TARGETS = "/inputs/targets"
INPUTS_LENS = "/inputs/lens"
VEHICLE_STATE = "/vehicle/state"
PLAN = "/plan"
COMMANDS_SETPOINT = "/commands/setpoint"
COMMANDS_GIMBAL = "/commands/gimbal"
COMMANDS_LENS = "/commands/lens"
STATUS = "/status"
COSTS = "/costs"
HEALTH = "/health"
EVENTS = "/events"

JsonSchema = dict[str, Any]

_NUMBER: JsonSchema = {"type": ["number", "null"]}
_INT: JsonSchema = {"type": "integer", "minimum": 0}
_BOOL: JsonSchema = {"type": "boolean"}
_TEXT: JsonSchema = {"type": "string"}
_OPT_TEXT: JsonSchema = {"type": ["string", "null"]}


def _num(description: str) -> JsonSchema:
    return {**_NUMBER, "description": description}


def _vec3(description: str) -> JsonSchema:
    return {
        "type": "array",
        "items": _NUMBER,
        "minItems": 3,
        "maxItems": 3,
        "description": description,
    }


def _series(item: JsonSchema, description: str) -> JsonSchema:
    """One value per horizon node k = 0..N."""
    return {"type": "array", "items": item, "description": description}


def _object(
    title: str, description: str, properties: JsonSchema, required: list[str]
) -> JsonSchema:
    missing = set(required) - set(properties)
    if missing:  # a schema that requires an undeclared field is a typo in this file
        raise ValueError(f"{title}: required fields {sorted(missing)} are not declared")
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": required,
    }


_STAMP = _num("time the content refers to [s], daemon clock")


def _schemas() -> dict[str, JsonSchema]:
    lens_fields = {
        "focal_length_mm": _num("focal length [mm]"),
        "focus_distance_m": _num("focus distance from the camera [m]"),
        "f_number": _num("aperture as f-number [1]"),
    }
    return {
        INPUTS_TARGETS: _object(
            "cinepilot.log.TargetTrack",
            "A target track as received from perception, and what validation made of it.",
            {
                "stamp_s": _STAMP,
                "target_id": _TEXT,
                "position_ned_m": _vec3("target position, local NED [m]"),
                "velocity_ned_m_s": {
                    **_vec3("target velocity, local NED [m/s]"),
                    "type": ["array", "null"],
                },
                "yaw_rad": _num("target heading about NED down [rad]"),
                "accepted": _BOOL,
                "reject_reason": {
                    **_OPT_TEXT,
                    "description": "why it was dropped, null if accepted",
                },
            },
            ["stamp_s", "target_id", "position_ned_m", "accepted"],
        ),
        INPUTS_LENS: _object(
            "cinepilot.log.LensState",
            "Lens telemetry as received from the lens controller.",
            {"stamp_s": _STAMP, **lens_fields},
            ["stamp_s", "focal_length_mm", "focus_distance_m", "f_number"],
        ),
        VEHICLE_STATE: _object(
            "cinepilot.log.VehicleState",
            "The vehicle as the autopilot reports it.",
            {
                "stamp_s": _STAMP,
                "armed": _BOOL,
                "mode": {**_TEXT, "description": "autopilot flight mode name"},
                "airborne": _BOOL,
                "position_ned_m": _vec3("vehicle position, local NED [m]"),
                "velocity_ned_m_s": _vec3("vehicle velocity, local NED [m/s]"),
                "attitude_rpy_rad": _vec3("vehicle roll, pitch, yaw (NED) [rad]"),
                "camera_rpy_rad": _vec3("camera roll, pitch, yaw in NED from the gimbal [rad]"),
            },
            ["stamp_s", "armed", "mode", "position_ned_m", "velocity_ned_m_s"],
        ),
        PLAN: _object(
            "cinepilot.log.Plan",
            "The MPC's predicted horizon, one entry per node k = 0..N at stamp_s + k dt_s.",
            {
                "stamp_s": _num("time of node 0 [s], daemon clock"),
                "dt_s": _num("node spacing [s]"),
                "kind": {**_TEXT, "description": "mpc, previous (rest of an old plan) or hold"},
                "position_ned_m": _series(_vec3("[m]"), "drone position, local NED [m]"),
                "velocity_ned_m_s": _series(_vec3("[m/s]"), "drone velocity, local NED [m/s]"),
                "camera_rpy_rad": _series(_vec3("[rad]"), "camera roll, pitch, yaw in NED [rad]"),
                "focal_length_mm": _series(_NUMBER, "focal length [mm]"),
                "focus_distance_m": _series(_NUMBER, "focus distance [m]"),
                "f_number": _series(_NUMBER, "f-number [1]"),
                "solve_time_s": _num("solver wall time [s]"),
                "solve_cpu_s": _num("solver thread CPU time over the same interval [s]"),
                "solve_wait_s": _num(
                    "what the MPC tick waited for the solve: the solve, the pipe to the "
                    "solver process and a warm-up it came during [s]"
                ),
                "success": _BOOL,
            },
            ["stamp_s", "dt_s", "kind", "position_ned_m"],
        ),
        COMMANDS_SETPOINT: _object(
            "cinepilot.log.VehicleSetpoint",
            "SET_POSITION_TARGET_LOCAL_NED content as sent to the autopilot.",
            {
                "stamp_s": _STAMP,
                "position_ned_m": _vec3("position setpoint, local NED [m]"),
                "velocity_ned_m_s": _vec3("velocity feed-forward, local NED [m/s]"),
                "acceleration_ned_m_s2": _vec3("acceleration feed-forward, local NED [m/s^2]"),
                "yaw_rad": _num("yaw setpoint about NED down [rad]"),
                "yaw_rate_rad_s": _num("yaw rate feed-forward [rad/s]"),
                "clamped": {**_BOOL, "description": "the safety clamp changed the MPC's setpoint"},
            },
            ["stamp_s", "position_ned_m", "velocity_ned_m_s"],
        ),
        COMMANDS_GIMBAL: _object(
            "cinepilot.log.GimbalCommand",
            "Gimbal manager command: camera pitch and yaw in NED, with rates.",
            {
                "stamp_s": _STAMP,
                "pitch_rad": _num("camera pitch in NED [rad]"),
                "yaw_rad": _num("camera yaw in NED [rad]"),
                "pitch_rate_rad_s": _num("pitch rate [rad/s]"),
                "yaw_rate_rad_s": _num("yaw rate [rad/s]"),
            },
            ["stamp_s", "pitch_rad", "yaw_rad", "pitch_rate_rad_s", "yaw_rate_rad_s"],
        ),
        COMMANDS_LENS: _object(
            "cinepilot.log.LensCommand",
            "Lens setpoints and the planned signed rates towards them.",
            {
                "stamp_s": _STAMP,
                **lens_fields,
                "focal_rate_mm_s": _num("focal length rate [mm/s]"),
                "focus_rate_m_s": _num("focus distance rate [m/s]"),
                "f_number_rate_1_s": _num("f-number rate [1/s]"),
            },
            ["stamp_s", "focal_length_mm", "focus_distance_m", "f_number"],
        ),
        STATUS: _object(
            "cinepilot.log.Status",
            "Engagement and the active shot, as published on the status key.",
            {
                "stamp_s": _STAMP,
                "engaged": _BOOL,
                "reason": {**_TEXT, "description": "why engaged or passive"},
                "shot": {**_OPT_TEXT, "description": "active shot name"},
                "solve_time_s": _num("last solve wall time [s]"),
            },
            ["stamp_s", "engaged", "reason"],
        ),
        COSTS: _object(
            "cinepilot.log.Costs",
            "Cost terms of the last plan summed over the horizon (J_DoF, J_im, J_p).",
            {
                "stamp_s": _STAMP,
                "dof": _num("J_DoF"),
                "image": _num("J_im"),
                "pose": _num("J_p"),
                "regularisation": _num("input regularisation"),
                "total": _num("sum of the terms"),
            },
            ["stamp_s", "dof", "image", "pose", "total"],
        ),
        HEALTH: _object(
            "cinepilot.log.Health",
            "Health of every input and of the process.",
            {
                "stamp_s": _STAMP,
                "inputs": {
                    "type": "object",
                    "description": "per input name (mavlink, targets, lens, ...)",
                    "additionalProperties": {
                        "type": "object",
                        "properties": {
                            "ok": _BOOL,
                            "age_s": _num("time since the last valid message [s]"),
                            "dropped": {**_INT, "description": "messages dropped so far"},
                        },
                    },
                },
                "loop_lag_s": _num("event loop lateness [s]"),
                "log_errors": {**_INT, "description": "flight log I/O errors so far"},
            },
            ["stamp_s", "inputs"],
        ),
        EVENTS: _object(
            "cinepilot.log.Event",
            "Something that happened: engagement changes, faults, shot switches, operator notes.",
            {
                "stamp_s": _STAMP,
                "kind": {**_TEXT, "description": "e.g. engaged, passive, fault, shot, info"},
                "text": {**_TEXT, "description": "free text for the human reading the log"},
            },
            ["stamp_s", "kind", "text"],
        ),
    }


#: The channels the daemon logs, topic -> JSON schema. Read-only: copy it to extend.
DEFAULT_CHANNELS: Mapping[str, JsonSchema] = MappingProxyType(_schemas())
