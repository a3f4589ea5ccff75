"""The ``[mpc]`` (with ``[mpc.regularisation]``) and ``[safety]`` tables.

Defaults are those of the controller's own dataclasses
(:class:`~cinepilot.control.settings.MpcSettings`, ``RegularisationWeights``,
``SafetyLimits``); checks between fields of one table (a solve budget within the step, a
ceiling above the floor) live here, checks against other tables in
:mod:`cinepilot.config.semantic`.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, StrictBool, StrictInt, ValidationInfo, field_validator

from cinepilot.config.types import NonNegativeReal, PositiveReal, Real, Section, Weight, build
from cinepilot.control.settings import (
    Bounds,
    MpcSettings,
    RegularisationWeights,
    SafetyLimits,
)

# Defaults come from the controller's and camera's own dataclasses: one source of truth.
_MPC = MpcSettings()
_REG = RegularisationWeights()
_SAFETY = SafetyLimits()


class RegularisationConfig(Section):
    """Small quadratic penalties on the inputs (dimensionless weights) and the camera roll."""

    acceleration: Weight = _REG.acceleration
    """Weight on the drone acceleration, per (m/s^2)^2."""
    gimbal_rate: Weight = _REG.gimbal_rate
    """Weight on the gimbal angular rate, per (rad/s)^2."""
    focal_rate: Weight = _REG.focal_rate
    """Weight on the zoom rate, per (mm/s)^2."""
    focus_rate: Weight = _REG.focus_rate
    """Weight on the focus rate, per (m/s)^2."""
    f_number_rate: Weight = _REG.f_number_rate
    """Weight on the iris rate, per (1/s)^2."""
    camera_roll: Weight = _REG.camera_roll
    """Weight on the camera roll (keeps the horizon level), per sin(roll)^2."""
    velocity_match: Weight = _REG.velocity_match
    """Weight on the camera's velocity relative to the framed targets' mean velocity, per
    (m/s)^2 at every step of the horizon: damps the overshoot of a short horizon (plans
    at the acceleration limit). 0: the paper's cost."""


class MpcConfig(Section):
    """How the MPC problem is transcribed and solved (defaults: the controller's own)."""

    dt_s: PositiveReal = Field(default=_MPC.dt_s, ge=0.01, le=2.0)
    """Step length of the horizon and period of the control loop, seconds (paper: 0.3)."""
    horizon_steps: StrictInt = Field(default=_MPC.horizon, ge=1, le=100)
    """Number of steps N of the horizon (paper: 5)."""
    solver: Literal["fatrop", "ipopt"] = _MPC.solver
    """NLP solver: 'fatrop' (fast, structure-exploiting) or 'ipopt' (the paper's)."""
    time_budget_s: PositiveReal = _MPC.time_budget_s
    """Wall time a solve may take, seconds; at most dt_s."""
    max_iterations: StrictInt = Field(default=_MPC.max_iterations, ge=1, le=10_000)
    """Solver iteration limit of a warm-started solve."""
    max_iterations_cold: StrictInt = Field(default=_MPC.max_iterations_cold, ge=1, le=100_000)
    """Iteration limit of the first solve, which has no previous solution to start from."""
    tolerance: PositiveReal = Field(default=_MPC.tolerance, le=0.1)
    """Solver convergence tolerance (dimensionless)."""
    barrier_init: PositiveReal = Field(default=_MPC.barrier_init, le=1000.0)
    """Initial barrier parameter of the interior-point solvers (dimensionless)."""
    compiled: StrictBool = _MPC.compiled
    """Generate the problem's functions as C, compile them once with the system compiler
    and cache the library ($XDG_CACHE_HOME/cinepilot, the unit's CacheDirectory=); without
    a compiler the interpreted functions are used (said once at start)."""
    mode: Literal["full", "rti"] = _MPC.mode
    """'rti' (default): real-time iteration, rti_iterations Gauss-Newton steps per tick
    from the shifted previous plan (a cold start: from a hover), on to the first feasible
    iterate (at most three times as many, then once more from braking), the full solve
    where none is feasible. 'full': solve to convergence every tick."""
    rti_iterations: StrictInt = Field(default=_MPC.rti_iterations, ge=1, le=50)
    """Solver iterations per tick in the 'rti' mode (2: as good on the shot as 3 and
    more, measured on the whole script; 1 is not)."""
    rotation_norm_smoothing: PositiveReal = Field(default=_MPC.rotation_norm_smoothing, le=1.0)
    """Pseudo-Huber smoothing of the rotation error norm (dimensionless)."""
    image_huber_px: NonNegativeReal = Field(default=_MPC.image_huber_px or 0.0, le=10_000.0)
    """Pseudo-Huber scale of the image error, pixels: quadratic (as the paper) within it,
    linear beyond, so a point far from its place pulls with a bounded force; 0: the
    paper's quadratic everywhere."""
    max_points_per_target: StrictInt | None = Field(default=None, ge=1, le=16)
    """Image-point slots per target; default: the most the shot script uses. Raise it to
    accept run-time scripts that frame more points."""
    regularisation: RegularisationConfig = Field(default_factory=RegularisationConfig)
    """Input and roll penalties."""
    solver_nice: StrictInt = Field(default=-5, ge=-20, le=19)
    """Scheduling priority (nice value) of the solver process: -5 (default) runs a solve
    ahead of the rest of the companion computer (perception, a simulated autopilot) when
    both want the CPU; 0: as everything else. A value below the inherited one needs
    CAP_SYS_NICE or RLIMIT_NICE (the systemd unit starts the service at Nice=-5); where
    it is not permitted the solver keeps its inherited priority and says so once."""

    @field_validator("time_budget_s")
    @classmethod
    def _budget(cls, v: float, info: ValidationInfo) -> float:
        dt = info.data.get("dt_s")
        if dt is not None and v > dt:
            raise ValueError(f"must not exceed dt_s ({dt} s): a solve must end within its cycle")
        return v


#: A bound that must exceed another of the table: the other, and the unit its value reads in.
_LOWER = {
    "gimbal_pitch_max_rad": ("gimbal_pitch_min_rad", ""),
    "altitude_ceiling_m": ("altitude_floor_m", " m"),
    "geofence_radius_m": ("min_target_distance_m", " m"),
}


class SafetyConfig(Section):
    """Limits every plan and every setpoint respects."""

    max_speed_m_s: PositiveReal = Field(default=_SAFETY.max_speed_m_s, le=30.0)
    """Fastest drone speed, m/s."""
    max_acceleration_m_s2: PositiveReal = Field(default=_SAFETY.max_acceleration_m_s2, le=20.0)
    """Largest horizontal drone acceleration (its norm, which sets the tilt), m/s^2."""
    max_gimbal_rate_rad_s: PositiveReal = Field(default=_SAFETY.max_gimbal_rate_rad_s, le=10.0)
    """Fastest gimbal rotation, rad/s."""
    gimbal_pitch_min_rad: Real = Field(
        default=_SAFETY.gimbal_pitch_rad.low, ge=-math.pi / 2, le=math.pi / 2
    )
    """Lowest camera pitch, rad (negative: looking down)."""
    gimbal_pitch_max_rad: Real = Field(
        default=_SAFETY.gimbal_pitch_rad.high, ge=-math.pi / 2, le=math.pi / 2
    )
    """Highest camera pitch, rad."""
    max_camera_roll_rad: NonNegativeReal = Field(
        default=_SAFETY.max_camera_roll_rad, le=math.pi / 4
    )
    """Largest camera roll, rad."""
    min_target_distance_m: PositiveReal = Field(
        default=_SAFETY.min_target_distance_m, ge=0.5, le=100.0
    )
    """Closest the camera may come to any target, metres."""
    altitude_floor_m: NonNegativeReal = Field(default=_SAFETY.altitude_m.low, le=120.0)
    """Lowest altitude above home, metres."""
    altitude_ceiling_m: PositiveReal = Field(default=_SAFETY.altitude_m.high, le=120.0)
    """Highest altitude above home, metres (120 m is the usual legal limit)."""
    geofence_radius_m: PositiveReal = Field(default=_SAFETY.geofence_radius_m, le=5000.0)
    """Farthest horizontal distance from home, metres."""
    max_vertical_acceleration_m_s2: PositiveReal | None = Field(default=None, le=20.0)
    """Largest vertical acceleration, m/s^2 (default: max_acceleration_m_s2). Keep it within
    the autopilot's own guided limit (ArduPilot WPNAV_ACCEL_Z, PX4 MPC_ACC_UP_MAX): the
    daemon says at start when the config asks for more than the vehicle will do."""
    max_climb_rate_m_s: PositiveReal | None = Field(default=None, le=30.0)
    """Fastest climb, m/s (default: max_speed_m_s; ArduPilot WPNAV_SPEED_UP, PX4
    MPC_Z_VEL_MAX_UP)."""
    max_descent_rate_m_s: PositiveReal | None = Field(default=None, le=30.0)
    """Fastest descent, m/s (default: max_speed_m_s; ArduPilot WPNAV_SPEED_DN, PX4
    MPC_Z_VEL_MAX_DN)."""

    @field_validator("gimbal_pitch_max_rad", "altitude_ceiling_m", "geofence_radius_m")
    @classmethod
    def _above_its_lower(cls, v: float, info: ValidationInfo) -> float:
        lower, unit = _LOWER[str(info.field_name)]
        low = info.data.get(lower)
        if low is not None and v <= low:
            raise ValueError(f"must exceed {lower} ({low}{unit})")
        return v

    def safety_limits(self) -> SafetyLimits:
        return build(
            SafetyLimits,
            self,
            gimbal_pitch_rad=Bounds(self.gimbal_pitch_min_rad, self.gimbal_pitch_max_rad),
            altitude_m=Bounds(self.altitude_floor_m, self.altitude_ceiling_m),
        )
