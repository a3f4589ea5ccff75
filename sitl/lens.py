"""A simulated cine lens: zoom, focus and iris motors with ranges, rate limits and lag.

Pure: no I/O and no clock; time advances only through :meth:`LensSim.step`.

Each motor follows a moving reference: the commanded setpoint extrapolated with the
command's signed planned rate (feed-forward) for at most ``feedforward_horizon_s`` after
the command arrived, then held; the reference is clamped to the lens's range. The motor
approaches it as a first-order lag (time constant ``time_constant_s``) plus the
feed-forward, and never faster than the lens's rate limit::

    x' = clip(r' + (r - x) / tau, -rate_max, +rate_max),   x in [low, high]

Ranges and rate limits are the controller's own :class:`cinepilot.control.settings.LensLimits`
(the config's ``[lens]`` section), so the simulated lens and the MPC agree by construction.
:mod:`sitl.physics` has a zoom/focus model of a servo camera (normalised motor positions,
no iris, no lag) for the MAVLink camera; it does not describe this lens, so it is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cinepilot.control.settings import Bounds, LensLimits
from cinepilot.messages.lens import LensCommand, LensState

#: The values a camera operator would preset (the paper's baseline): 35 mm, 5 m, f/4.
DEFAULT_FOCAL_LENGTH_MM = 35.0
DEFAULT_FOCUS_DISTANCE_M = 5.0
DEFAULT_F_NUMBER = 4.0


class LensSimError(ValueError):
    """A lens simulator was set up or stepped with impossible values."""


@dataclass(frozen=True)
class _Axis:
    """One motor's reference: setpoint and feed-forward rate, from ``since_s`` on."""

    setpoint: float
    rate_per_s: float
    since_s: float


class LensSim:
    """The lens motors. Mutable: ``command`` sets the goal, ``step`` advances time."""

    def __init__(
        self,
        limits: LensLimits | None = None,
        *,
        time_constant_s: float = 0.15,
        feedforward_horizon_s: float = 0.5,
        initial: LensState | None = None,
    ) -> None:
        self.limits = limits if limits is not None else LensLimits()
        if not (math.isfinite(time_constant_s) and time_constant_s > 0.0):
            raise LensSimError(f"time_constant_s must be > 0, got {time_constant_s}")
        if not (math.isfinite(feedforward_horizon_s) and feedforward_horizon_s >= 0.0):
            raise LensSimError(f"feedforward_horizon_s must be >= 0, got {feedforward_horizon_s}")
        for name in ("focal_rate_mm_s", "focus_rate_m_s", "f_number_rate_1_s"):
            rate = getattr(self.limits, name)
            if not (math.isfinite(rate) and rate > 0.0):
                raise LensSimError(f"limits.{name} must be > 0, got {rate}")
        self.time_constant_s = time_constant_s
        self.feedforward_horizon_s = feedforward_horizon_s
        self._bounds: tuple[Bounds, Bounds, Bounds] = (
            self.limits.focal_length_mm,
            self.limits.focus_distance_m,
            self.limits.f_number,
        )
        self._max_rates = (
            self.limits.focal_rate_mm_s,
            self.limits.focus_rate_m_s,
            self.limits.f_number_rate_1_s,
        )
        start = initial or LensState(
            0.0, DEFAULT_FOCAL_LENGTH_MM, DEFAULT_FOCUS_DISTANCE_M, DEFAULT_F_NUMBER
        )
        self._time_s = start.stamp_s
        self._values = [
            b.clamp(v)
            for b, v in zip(
                self._bounds,
                (start.focal_length_mm, start.focus_distance_m, start.f_number),
                strict=True,
            )
        ]
        self._rates = [0.0, 0.0, 0.0]
        self._goals = [_Axis(v, 0.0, self._time_s) for v in self._values]
        self._silent = False
        self.commands_received = 0

    # ----------------------------------------------------------------- commands and time

    @property
    def time_s(self) -> float:
        """Simulated time [s]: the initial stamp plus every step."""
        return self._time_s

    def command(self, command: LensCommand) -> None:
        """Take a new goal now: setpoints clamped to range, rates as feed-forward.

        Feed-forward rates beyond the lens's rate limits are clamped to them.
        """
        setpoints = (command.focal_length_mm, command.focus_distance_m, command.f_number)
        rates = (command.focal_rate_mm_s, command.focus_rate_m_s, command.f_number_rate_1_s)
        self._goals = [
            _Axis(bounds.clamp(sp), _clip(rate, max_rate), self._time_s)
            for bounds, sp, rate, max_rate in zip(
                self._bounds, setpoints, rates, self._max_rates, strict=True
            )
        ]
        self.commands_received += 1

    def step(self, dt_s: float) -> LensState:
        """Advance the motors by ``dt_s`` seconds (sub-stepped so large steps stay stable)."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise LensSimError(f"dt_s must be finite and >= 0, got {dt_s}")
        # Sub-steps of at most tau/5 keep explicit Euler close to the exact lag and, since
        # each shrinks the error by a factor 1 - h/tau >= 0.8 > 0, never overshoot it.
        n = max(1, math.ceil(dt_s / (self.time_constant_s / 5.0)))
        h = dt_s / n
        for _ in range(n):
            self._time_s += h
            for i in range(3):
                self._step_axis(i, h)
        return self.state()

    def _step_axis(self, i: int, h: float) -> None:
        reference, feedforward = self._reference(i, self._time_s)
        bounds, max_rate = self._bounds[i], self._max_rates[i]
        rate = _clip(feedforward + (reference - self._values[i]) / self.time_constant_s, max_rate)
        value = bounds.clamp(self._values[i] + rate * h)
        self._rates[i] = (value - self._values[i]) / h if h > 0.0 else 0.0
        self._values[i] = value

    def _reference(self, i: int, t_s: float) -> tuple[float, float]:
        goal, bounds = self._goals[i], self._bounds[i]
        elapsed = min(t_s - goal.since_s, self.feedforward_horizon_s)
        reference = goal.setpoint + goal.rate_per_s * elapsed
        moving = elapsed < self.feedforward_horizon_s and bounds.low < reference < bounds.high
        return bounds.clamp(reference), goal.rate_per_s if moving else 0.0

    # ------------------------------------------------------------------------- readback

    def state(self, stamp_s: float | None = None) -> LensState:
        """The lens now, stamped ``stamp_s`` (default: the simulated time)."""
        return LensState(
            stamp_s=self._time_s if stamp_s is None else stamp_s,
            focal_length_mm=self._values[0],
            focus_distance_m=self._values[1],
            f_number=self._values[2],
        )

    @property
    def rates(self) -> tuple[float, float, float]:
        """Motor rates over the last sub-step [mm/s, m/s, 1/s]."""
        return (self._rates[0], self._rates[1], self._rates[2])

    # --------------------------------------------------------------------------- faults

    @property
    def silent(self) -> bool:
        """Fault: the lens keeps moving but its telemetry stops (the node publishes nothing)."""
        return self._silent

    def set_silent(self, silent: bool = True) -> None:
        self._silent = silent


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)
