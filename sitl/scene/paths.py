"""One person's path: legs walked with continuous speed and heading.

Each person follows a list of :class:`Leg` s. In a leg the speed ramps from the previous
leg's speed to the leg's own, and the heading turns by ``turn_rad``, both with a smoothstep
(3x^2 - 2x^3) profile, so speed, heading and therefore velocity are continuous: positions
are C1 (turns are arcs, speed changes are ramped). A leg's ``lateral_m`` walks the person
that far to the right of the described path with the speed a rigid formation needs
(``v - lateral * yaw_rate``): two people given the same legs with opposite lateral offsets
stay exactly side by side through turns. Positions are integrated once, at construction
(Simpson, 10 ms), and interpolated with cubic Hermite splines through the exact velocities.
Before the script a person walks in a straight line with the initial velocity; after it
with the final one (zero, for the park).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from cinepilot.core.geometry import FloatArray

Vec3 = tuple[float, float, float]
#: Integration step of the paths [s].
PATH_STEP_S = 0.01


class SceneError(ValueError):
    """A scene was asked for something it does not have or cannot do."""


@dataclass(frozen=True)
class Leg:
    """One piece of a path: ``duration_s`` long, ending at ``speed_m_s``, turning ``turn_rad``.

    ``turn_rad`` > 0 turns right (north towards east). ``lateral_m`` > 0 puts the person
    that far to the right of the described path (see the module docstring).
    """

    duration_s: float
    speed_m_s: float
    turn_rad: float = 0.0
    lateral_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise SceneError(f"leg duration_s must be > 0, got {self.duration_s}")
        if not (math.isfinite(self.speed_m_s) and self.speed_m_s >= 0.0):
            raise SceneError(f"leg speed_m_s must be >= 0, got {self.speed_m_s}")
        if not (math.isfinite(self.turn_rad) and math.isfinite(self.lateral_m)):
            raise SceneError("leg turn_rad and lateral_m must be finite")


@dataclass(frozen=True)
class PersonScript:
    """Where a person starts and the legs they walk."""

    target_id: str
    height_m: float
    start_north_east_m: tuple[float, float]
    start_heading_rad: float
    start_speed_m_s: float
    legs: tuple[Leg, ...]


@dataclass(frozen=True)
class CircleLeg(Leg):
    """A leg turning at a constant rate (a true circle); heading is only C0 at its ends."""


def _smoothstep(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


class PersonPath:
    """One person's path: legs evaluated analytically, positions integrated once."""

    def __init__(self, script: PersonScript) -> None:
        self.script = script
        durations = [leg.duration_s for leg in script.legs]
        if not durations:
            raise SceneError(f"{script.target_id}: a script needs at least one leg")
        self._starts = [0.0, *np.cumsum(durations).tolist()]
        self.duration_s = self._starts[-1]
        # Heading and centre speed at the start of every leg.
        headings = [script.start_heading_rad]
        speeds = [script.start_speed_m_s]
        for leg in script.legs:
            headings.append(headings[-1] + leg.turn_rad)
            speeds.append(leg.speed_m_s)
        self._headings0 = headings
        self._speeds0 = speeds

        n = max(1, math.ceil(self.duration_s / PATH_STEP_S))
        self._t = np.linspace(0.0, self.duration_s, n + 1)
        h = self.duration_s / n
        v_nodes = self._velocity(self._t)
        v_mid = self._velocity(self._t[:-1] + h / 2.0)
        increments = h / 6.0 * (v_nodes[:-1] + 4.0 * v_mid + v_nodes[1:])
        start = np.array(script.start_north_east_m, dtype=float)
        self._p = np.vstack([start, start + np.cumsum(increments, axis=0)])
        self._v = v_nodes
        self._h = h
        speed = np.hypot(v_nodes[:, 0], v_nodes[:, 1])
        if float(np.min(self._speed(self._t))) < -1e-9:
            raise SceneError(f"{script.target_id}: a turn is too tight for its lateral offset")
        self.max_speed_m_s = float(np.max(speed))

    def _leg_terms(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Heading, yaw rate and person speed at times t within [0, duration]."""
        t = np.asarray(t, dtype=float)
        idx = np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self._starts) - 2)
        heading = np.empty_like(t)
        yaw_rate = np.empty_like(t)
        speed = np.empty_like(t)
        for i in np.unique(idx):
            leg = self.script.legs[int(i)]
            sel = idx == i
            x = np.clip((t[sel] - self._starts[int(i)]) / leg.duration_s, 0.0, 1.0)
            if isinstance(leg, CircleLeg):
                s_turn, ds_turn = x, np.ones_like(x)
            else:
                s_turn, ds_turn = _smoothstep(x)
            s_speed, _ = _smoothstep(x)
            heading[sel] = self._headings0[int(i)] + leg.turn_rad * s_turn
            yaw_rate[sel] = leg.turn_rad * ds_turn / leg.duration_s
            centre = self._speeds0[int(i)] + (leg.speed_m_s - self._speeds0[int(i)]) * s_speed
            speed[sel] = centre - leg.lateral_m * yaw_rate[sel]
        return heading, yaw_rate, speed

    def _speed(self, t: FloatArray) -> FloatArray:
        return self._leg_terms(t)[2]

    def _velocity(self, t: FloatArray) -> FloatArray:
        heading, _, speed = self._leg_terms(t)
        return np.column_stack([speed * np.cos(heading), speed * np.sin(heading)])

    def at(self, t_s: float) -> tuple[FloatArray, FloatArray, float]:
        """North-east position [m], velocity [m/s] and unwrapped heading [rad] at ``t_s``."""
        if t_s <= 0.0 or t_s >= self.duration_s:
            end = t_s >= self.duration_s
            k = -1 if end else 0
            t_ref = self.duration_s if end else 0.0
            heading = self._headings0[-1] if end else self._headings0[0]
            return self._p[k] + self._v[k] * (t_s - t_ref), self._v[k].copy(), heading
        k = min(int(t_s / self._h), len(self._t) - 2)
        h = self._h
        s = (t_s - self._t[k]) / h
        # Cubic Hermite through positions and exact velocities: C1 by construction.
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        p = (
            h00 * self._p[k]
            + h10 * h * self._v[k]
            + h01 * self._p[k + 1]
            + h11 * h * self._v[k + 1]
        )
        heading, speed = self._scalar_terms(t_s)
        velocity = np.array([speed * math.cos(heading), speed * math.sin(heading)])
        return p, velocity, heading

    def _scalar_terms(self, t_s: float) -> tuple[float, float]:
        """Heading and person speed at one time in [0, duration] (the hot path of truth())."""
        i = min(bisect.bisect_right(self._starts, t_s) - 1, len(self.script.legs) - 1)
        leg = self.script.legs[i]
        x = min(max((t_s - self._starts[i]) / leg.duration_s, 0.0), 1.0)
        smooth, d_smooth = x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)
        s_turn, ds_turn = (x, 1.0) if isinstance(leg, CircleLeg) else (smooth, d_smooth)
        yaw_rate = leg.turn_rad * ds_turn / leg.duration_s
        centre = self._speeds0[i] + (leg.speed_m_s - self._speeds0[i]) * smooth
        return self._headings0[i] + leg.turn_rad * s_turn, centre - leg.lateral_m * yaw_rate
