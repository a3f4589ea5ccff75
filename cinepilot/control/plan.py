"""Typed results of a solve: a plan, or a failure carrying a safe fallback plan."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from cinepilot.core import model
from cinepilot.core.geometry import FloatArray


@dataclass(frozen=True)
class CostBreakdown:
    """Cost terms of a plan summed over the horizon (paper's J_DoF, J_im, J_p)."""

    dof: float = 0.0
    image: float = 0.0
    pose: float = 0.0
    regularisation: float = 0.0

    @property
    def total(self) -> float:
        return self.dof + self.image + self.pose + self.regularisation


@dataclass(frozen=True)
class SolveStats:
    solver: str
    success: bool
    iterations: int
    #: Wall time of the whole ``CineMpc.solve`` call: the problem's set-up (parameters,
    #: bounds, guess) and every solver it ran.
    solve_time_s: float
    status: str
    #: CPU time the solving thread spent over the same interval as ``solve_time_s``
    #: (``time.thread_time``): where the wall time is longer, the solver waited for a
    #: CPU (another process ran) rather than worked.
    cpu_time_s: float | None = None


@dataclass(frozen=True)
class Plan:
    """States x_0..x_N and inputs u_0..u_{N-1} at ``stamp_s + k dt_s``.

    ``stamp_s`` is the time of x_0, the snapshot the plan was computed from (the caller's
    clock). All numbers are finite: a plan is only ever built from finite arrays.
    """

    stamp_s: float
    dt_s: float
    states: FloatArray  # (N+1, NX)
    inputs: FloatArray  # (N, NU)
    costs: CostBreakdown = field(default_factory=CostBreakdown)
    stats: SolveStats | None = None
    kind: str = "mpc"  # "mpc", "previous" (rest of an earlier plan), "hold"
    #: End of the last solved plan this one descends from (a "previous" plan replays it,
    #: then brakes); None for a hold. Past it, a fallback is a hold.
    source_end_s: float | None = None
    #: Per node x_0..x_N, how far along the camera's optical axis the shot's framed points
    #: lie (their weighted mean depth, m); 0 where nothing is framed. The follower aims
    #: the gimbal at that point from where the vehicle is, not where it was planned to be.
    aim_depth_m: FloatArray | None = None

    def __post_init__(self) -> None:
        if self.states.ndim != 2 or self.states.shape[1] != model.NX:
            raise ValueError(f"states must be (N+1, {model.NX}), got {self.states.shape}")
        if self.inputs.shape != (self.states.shape[0] - 1, model.NU):
            raise ValueError(f"inputs must be (N, {model.NU}), got {self.inputs.shape}")
        if not (np.all(np.isfinite(self.states)) and np.all(np.isfinite(self.inputs))):
            raise ValueError("a plan must be finite")
        if self.aim_depth_m is not None:
            d = self.aim_depth_m
            if d.shape != (self.states.shape[0],) or not np.all(np.isfinite(d)) or np.any(d < 0):
                raise ValueError(f"aim_depth_m must be (N+1,) finite and >= 0, got {d!r}")

    @property
    def horizon(self) -> int:
        return int(self.inputs.shape[0])

    @property
    def end_s(self) -> float:
        return self.stamp_s + self.horizon * self.dt_s

    def times_s(self) -> FloatArray:
        return np.asarray(self.stamp_s + self.dt_s * np.arange(self.horizon + 1), dtype=float)

    def step_index(self, t_s: float) -> int:
        """Index k of the step that contains time ``t_s`` (clamped to the horizon)."""
        k = int(np.floor((t_s - self.stamp_s) / self.dt_s + 1e-9))
        return min(max(k, 0), self.horizon - 1)

    def sample(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """(state, input) at time ``t_s``, integrating the held input inside its step.

        Exact for the model: position, velocity and lens are continuous in time, the
        acceleration is piecewise constant. Beyond the plan's end the last state is held
        with zero input.
        """
        if t_s >= self.end_s:
            return self.states[-1].copy(), np.zeros(model.NU)
        k = self.step_index(t_s)
        tau = max(t_s - (self.stamp_s + k * self.dt_s), 0.0)
        u = self.inputs[k]
        if tau <= 0.0:
            return self.states[k].copy(), u.copy()
        return model.step(self.states[k], u, tau), u.copy()


class FailureReason(enum.Enum):
    INVALID_INPUT = "invalid_input"  # non-finite state or reference: nothing was solved
    NO_TIME = "no_time"  # the budget was spent before the solver could run
    TIMEOUT = "timeout"  # the solver ran past its wall-time budget
    NOT_CONVERGED = "not_converged"  # infeasible, iteration limit, restoration failure
    NON_FINITE = "non_finite"  # the solver returned NaN/inf
    SOLVER_ERROR = "solver_error"  # the solver raised


@dataclass(frozen=True)
class SolveFailure:
    """A solve that produced no usable plan. ``fallback`` is safe to fly."""

    reason: FailureReason
    message: str
    fallback: Plan
    stats: SolveStats | None = None
