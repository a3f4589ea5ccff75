"""Typed settings of the controller. The config loader builds these; nothing else does.

All values carry their units in their names. Defaults are the paper's experiment
(dt = 0.3 s, N = 5) with lens and safety limits of a typical cine drone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from cinepilot.core import model

SolverName = Literal["fatrop", "ipopt"]
#: "full": solve to convergence every tick. "rti": real-time iteration, a few solver
#: iterations per tick from the shifted previous solution (see CineMpc.solve).
SolveMode = Literal["full", "rti"]


class SettingsError(ValueError):
    """Controller settings that cannot describe a solvable problem."""


@dataclass(frozen=True)
class Bounds:
    """A closed interval [low, high] in the unit of the field that holds it."""

    low: float
    high: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise SettingsError(f"bounds must be finite, got [{self.low}, {self.high}]")
        if self.low > self.high:
            raise SettingsError(f"bounds inverted: low {self.low} > high {self.high}")

    def clamp(self, value: float) -> float:
        return min(max(value, self.low), self.high)

    def contains(self, value: float, tol: float = 0.0) -> bool:
        return self.low - tol <= value <= self.high + tol


@dataclass(frozen=True)
class LensLimits:
    """Ranges and rate limits of the lens motors."""

    focal_length_mm: Bounds = field(default_factory=lambda: Bounds(20.0, 300.0))
    focus_distance_m: Bounds = field(default_factory=lambda: Bounds(1.0, 100.0))
    f_number: Bounds = field(default_factory=lambda: Bounds(1.4, 22.0))
    focal_rate_mm_s: float = 20.0
    focus_rate_m_s: float = 5.0
    f_number_rate_1_s: float = 6.0


@dataclass(frozen=True)
class SafetyLimits:
    """Limits every plan and every command respects. Altitudes are above home, metres."""

    max_speed_m_s: float = 5.0
    max_acceleration_m_s2: float = 3.0
    max_gimbal_rate_rad_s: float = 1.0
    gimbal_pitch_rad: Bounds = field(default_factory=lambda: Bounds(-math.pi / 2 + 0.05, 0.5))
    max_camera_roll_rad: float = 0.1
    min_target_distance_m: float = 2.0
    altitude_m: Bounds = field(default_factory=lambda: Bounds(1.0, 30.0))
    geofence_radius_m: float = 60.0
    #: Vertical limits, where the autopilot's guided controller has tighter ones than the
    #: horizontal (ArduPilot: WPNAV_ACCEL_Z 1 m/s^2, WPNAV_SPEED_UP 2.5, _DN 1.5 m/s). None:
    #: the horizontal limits above.
    max_vertical_acceleration_m_s2: float | None = None
    max_climb_rate_m_s: float | None = None
    max_descent_rate_m_s: float | None = None

    @property
    def acceleration_box_m_s2(self) -> tuple[float, float, float]:
        """Per-axis acceleration bound (north, east, down). ``max_acceleration_m_s2``
        bounds the horizontal acceleration's norm (the airframe's tilt, as the
        autopilots' own ArduPilot WPNAV_ACCEL and PX4 MPC_ACC_HOR do), so it is also
        each horizontal axis's bound."""
        a = self.max_acceleration_m_s2
        z = self.max_vertical_acceleration_m_s2
        return (a, a, a if z is None else min(a, z))

    @property
    def plan_acceleration_box_m_s2(self) -> tuple[float, float, float]:
        """What a plan's input does at most along each axis (north, east, down): the
        face of the polygon that bounds its horizontal norm (model.horizontal_face_m_s2),
        the vertical bound."""
        face = model.horizontal_face_m_s2(self.max_acceleration_m_s2)
        return (face, face, self.acceleration_box_m_s2[2])

    @property
    def vertical_speed_m_s(self) -> tuple[float, float]:
        """(climb, descent) speed bounds, m/s, both positive."""
        v = self.max_speed_m_s
        up, down = self.max_climb_rate_m_s, self.max_descent_rate_m_s
        return (v if up is None else min(v, up), v if down is None else min(v, down))


@dataclass(frozen=True)
class RegularisationWeights:
    """Quadratic penalties that keep the problem well posed and the motion smooth (none of
    them is in the paper's cost). The acceleration and velocity-match defaults were set on
    the closed loop (`cinepilot evaluate`, `cinepilot sim`): at 1 and 0 every plan sits at
    the acceleration limit (a short horizon with free acceleration is bang-bang); at 100 and
    100 the image errors of seq. 2/3/5 halve and the share of setpoints at the limit drops
    from 0.74 to 0.24; the price is a slow approach where only a distance term of weight 1
    (the paper's units) pulls."""

    acceleration: float = 100.0
    gimbal_rate: float = 50.0
    focal_rate: float = 0.01
    focus_rate: float = 0.1
    f_number_rate: float = 0.1
    camera_roll: float = 2000.0
    #: Per (m/s)^2 of the camera's velocity relative to the framed targets' mean velocity,
    #: at every step: damps the short horizon's overshoot (not in the paper's cost).
    velocity_match: float = 100.0


@dataclass(frozen=True)
class MpcSettings:
    """How the problem is transcribed and solved."""

    dt_s: float = 0.3
    horizon: int = 5
    solver: SolverName = "fatrop"
    #: Solver that re-solves a problem the main solver failed to converge on, within what is
    #: left of the time budget (Ipopt's restoration phase rescues what fatrop gives up on).
    #: None disables the rescue (the bench measures each solver alone).
    rescue_solver: SolverName | None = "ipopt"
    time_budget_s: float = 0.2
    #: Iteration limit of a warm-started solve. fatrop converges in ~20 iterations on
    #: most ticks; where it has not by 60 (engagement, a target turning: recorded in
    #: control/data/hard_problems.json) it rarely does by 150, and the Ipopt rescue
    #: converges in ~25 from the same start: handing over early cuts the tail.
    max_iterations: int = 60
    #: Iteration limit of a solve with no previous solution to start from (engagement):
    #: from a naive guess a long horizon needs a few hundred iterations once.
    max_iterations_cold: int = 600
    tolerance: float = 1e-4
    #: Initial barrier parameter of the interior-point solvers. Warm-started MPC solves
    #: start near the optimum, so a small value saves iterations.
    barrier_init: float = 1e-1
    #: Generate the problem's functions as C, compile them once with the system compiler
    #: and load them from the cache afterwards (cinepilot.control.codegen). Without a
    #: compiler the interpreted functions are used.
    compiled: bool = True
    #: The default since the measurements of issue 10: on `cinepilot evaluate` its shots
    #: are as good as the full solve's (image px 4.2/11.4/20.8 against 4.3/13.9/20.9) and
    #: on the bench its tail is ten times shorter (N = 5 p99 7.4 ms against 75 ms).
    mode: SolveMode = "rti"
    #: Solver iterations per tick in the "rti" mode; where the last one does not meet
    #: every constraint, up to ``policy.RTI_MAX_STEPS_FACTOR`` times as many, until one does (a
    #: cold start, the engagement, iterates from a zero-input rollout of the state); the
    #: full solve runs only when none does. 2: on the whole script (offline loop, sim.toml,
    #: seed 0) image error 4.0/11.1/21.8 px (seq. 2/3/5) against 4.2/11.4/20.8 with 3;
    #: with 1, 16/27/130 px.
    rti_iterations: int = 2
    max_targets: int = 2
    max_points_per_target: int = 3
    #: Pseudo-Huber smoothing of the Frobenius rotation error (SPEC: the plain norm is not
    #: differentiable at zero): sqrt(e^2 + eps^2) - eps, quadratic within eps (0.3: about
    #: 12 degrees), the paper's norm beyond. At 0.05 the term's curvature at its optimum
    #: (weight / eps, 2e5 for seq. 2's 10000) made the closed loop chatter between the
    #: acceleration limits while a target walked straight (`cinepilot evaluate`: 40 % of
    #: the plans of seq. 2's second half at the limit; none at 0.3).
    rotation_norm_smoothing: float = 0.3
    #: Pseudo-Huber scale of the image error, pixels (costs.image_cost): the paper's
    #: quadratic within it, linear beyond, so that a point far from its place (a new shot,
    #: an engagement) pulls with a bounded force instead of driving the plan to its
    #: acceleration limit. None: quadratic everywhere.
    image_huber_px: float | None = 15.0
    regularisation: RegularisationWeights = field(default_factory=RegularisationWeights)
    lens: LensLimits = field(default_factory=LensLimits)
    safety: SafetyLimits = field(default_factory=SafetyLimits)

    def __post_init__(self) -> None:
        if not (0.01 <= self.dt_s <= 2.0):
            raise SettingsError(f"dt_s must be in [0.01, 2] s, got {self.dt_s}")
        if not (1 <= self.horizon <= 100):
            raise SettingsError(f"horizon must be in [1, 100] steps, got {self.horizon}")
        if self.solver not in ("fatrop", "ipopt"):
            raise SettingsError(f"solver must be 'fatrop' or 'ipopt', got {self.solver!r}")
        if self.mode not in ("full", "rti"):
            raise SettingsError(f"mode must be 'full' or 'rti', got {self.mode!r}")
        if not (1 <= self.rti_iterations <= 50):
            raise SettingsError(f"rti_iterations must be in [1, 50], got {self.rti_iterations}")
        h = self.image_huber_px
        if h is not None and not (math.isfinite(h) and h > 0.0):
            raise SettingsError(f"image_huber_px must be positive (or None), got {h}")
        if not (math.isfinite(self.rotation_norm_smoothing) and self.rotation_norm_smoothing > 0):
            raise SettingsError(
                f"rotation_norm_smoothing must be positive, got {self.rotation_norm_smoothing}"
            )
        if self.max_targets < 1 or self.max_points_per_target < 1:
            raise SettingsError("max_targets and max_points_per_target must be >= 1")
