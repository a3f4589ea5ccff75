"""The simulated scene: people walking on scripted paths, their noisy tracks, the scenery.

Pure: no I/O and no clock; every call takes the scene time ``t_s`` [s] (0 = the script's
start). Frames: the autopilot's local NED frame, metres; the ground is flat at down = 0.
Headings are yaw from north towards east [rad]; body point offsets are FRD (forward,
right, down) from a person's ground point between the feet, as in the config's
``body_points_frd_m``.

Paths
-----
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

The park (the paper's section V; seven sequences of 15 s, then 5 s to come to rest)
---------------------------------------------------------------------------------
The man walks on the woman's left, 1.8 m apart, unless they are apart (30-60 s).

====  ========  ===========================================================================
blk   time [s]  what happens (positions: the pair's centre, or the person, north/east [m])
====  ========  ===========================================================================
1     0-15      side by side, north at 1.2 m/s, from (-20, 0) to (-2, 0)
2     15-30     a 12 s right turn (radius ~9 m) to the east, then 3 s straight, to
                (6.7, 12.3): seq. 2, the high-angle shot of the man
3     30-45     both stop at (6.7, 14.1) (30-33); the man walks off east to (7.6, 19.5),
                makes a tight left U-turn (39-44) to (10.5, 19.5) and walks back west; the
                woman stands at (5.8, 14.1) and turns in place 45 deg left to watch him:
                seq. 3, only the man in focus, the woman at another depth
4     45-60     the man U-turns left again (50-55) to (7.6, 12.3), walks east and stops back
                at her side at 58; she turns back east; both stand still until 60
5     60-75     side by side again: off east at 1.0 m/s, a left turn to the north, to
                (15.6, 20.5): seq. 5, the cowboy shot of the woman with the man on the left
6     75-90     faster (1.4 m/s), a wide left turn to the west, to (26.8, 8.6)
7     90-105    slower (1.0 m/s), a left turn to the south, to (17.9, 0.2)
-     105-110   they slow down and stop, side by side, at (15.9, 0.2), facing south
====  ========  ===========================================================================

Everyone stays within 33 m of the origin.

Other scenarios: ``walk`` (the man alone, north at 1.2 m/s in a straight line),
``circle`` (the man alone on an 8 m circle round the origin at 1.2 m/s) and ``standing``
(both standing still, facing west, 1.8 m apart, 10 m north of the origin).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from types import MappingProxyType

import numpy as np

from cinepilot.core.geometry import FloatArray, wrap_angle
from cinepilot.messages.targets import PositionNed, TargetTrack

Vec3 = tuple[float, float, float]
Rgb = tuple[int, int, int]

SCENARIOS = ("park", "walk", "circle", "standing")
#: Half the distance between the man and the woman when they walk side by side [m].
PAIR_HALF_SPACING_M = 0.9
#: Integration step of the paths [s].
PATH_STEP_S = 0.01
#: Seed of the scenery layout: the park looks the same whatever the noise seed.
_LAYOUT_SEED = 20220523


class SceneError(ValueError):
    """A scene was asked for something it does not have or cannot do."""


# ------------------------------------------------------------------------------ types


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
class PersonTruth:
    """A person's true state at one time (NED, metres; heading wrapped to [-pi, pi))."""

    target_id: str
    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    heading_rad: float
    height_m: float
    body_points_ned_m: Mapping[str, FloatArray]


@dataclass(frozen=True)
class SceneObject:
    """Scenery for the renderer: an axis-aligned box (or a cylinder for trees and poles).

    ``position_ned_m`` is the centre of its footprint on the ground (down = 0);
    ``size_m`` is (extent along north, extent along east, height) [m].
    """

    kind: str  # "tree", "box", "pole" or "wall"
    position_ned_m: Vec3
    size_m: Vec3
    color_rgb: Rgb


@dataclass(frozen=True)
class ObservationNoise:
    """How :meth:`Scene.observe` corrupts the truth. Defaults: the paper's noise."""

    position_std_m: float = 0.04
    heading_std_rad: float = 0.01
    velocity_std_m_s: float = 0.05
    body_point_std_m: float = 0.04
    dropout_probability: float = 0.0
    outlier_probability: float = 0.0
    outlier_magnitude_m: float = 3.0
    include_velocity: bool = True
    include_covariance: bool = True

    def __post_init__(self) -> None:
        for name in (
            "position_std_m",
            "heading_std_rad",
            "velocity_std_m_s",
            "body_point_std_m",
            "outlier_magnitude_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise SceneError(f"{name} must be finite and >= 0, got {value}")
        for name in ("dropout_probability", "outlier_probability"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise SceneError(f"{name} must be in [0, 1], got {value}")


def default_body_points_frd_m(height_m: float) -> dict[str, Vec3]:
    """Body points of an upright person of ``height_m`` (FRD offsets from the feet, m).

    Proportions chosen so a 1.80 m man has the config's nose (0.10, 0, -1.65) and knees
    (0.05, 0, -0.50).
    """
    return {
        "head_top": (0.0, 0.0, -height_m),
        "nose": (0.10, 0.0, -0.9167 * height_m),
        "knees": (0.05, 0.0, -0.2778 * height_m),
        "feet": (0.0, 0.0, 0.0),
    }


# --------------------------------------------------------------------------- scripts


def _pair(legs: Sequence[Leg]) -> tuple[list[Leg], list[Leg]]:
    """The man's (left) and the woman's (right) legs for walking the same path together."""
    d = PAIR_HALF_SPACING_M
    return [replace(g, lateral_m=-d) for g in legs], [replace(g, lateral_m=d) for g in legs]


def park_scripts() -> tuple[PersonScript, PersonScript]:
    """The man and the woman of the paper's park scene (see the module docstring)."""
    half_pi = math.pi / 2.0
    man: list[Leg] = []
    woman: list[Leg] = []

    def together(*legs: Leg) -> None:
        m, w = _pair(legs)
        man.extend(m)
        woman.extend(w)

    together(Leg(15.0, 1.2))  # 1: north, side by side
    together(Leg(12.0, 1.2, half_pi), Leg(3.0, 1.2))  # 2: right turn to the east
    together(Leg(3.0, 0.0))  # 3: both stop
    # 3-4: the man's out-and-back loop closes on itself: out 1.8 + 3.6 m, back 7.2 m, in
    # 1.8 m; the two equal U-turns cancel sideways and along.
    man.extend(
        [
            Leg(3.0, 1.2),
            Leg(3.0, 1.2),
            Leg(5.0, 1.2, -math.pi),
            Leg(6.0, 1.2),
            Leg(5.0, 1.2, -math.pi),
            Leg(3.0, 0.0),
            Leg(2.0, 0.0),
        ]
    )
    woman.extend([Leg(3.0, 0.0, -math.pi / 4), Leg(19.0, 0.0), Leg(3.0, 0.0, math.pi / 4)])
    woman.append(Leg(2.0, 0.0))
    together(Leg(3.0, 1.0), Leg(8.0, 1.0, -half_pi), Leg(4.0, 1.0))  # 5: left, to the north
    together(Leg(3.0, 1.4), Leg(9.0, 1.4, -half_pi), Leg(3.0, 1.4))  # 6: left, to the west
    together(Leg(3.0, 1.0), Leg(8.0, 1.0, -half_pi), Leg(4.0, 1.0))  # 7: left, to the south
    together(Leg(4.0, 0.0), Leg(1.0, 0.0))  # come to rest
    d = PAIR_HALF_SPACING_M
    return (
        PersonScript("man", 1.80, (-20.0, -d), 0.0, 1.2, tuple(man)),
        PersonScript("woman", 1.65, (-20.0, d), 0.0, 1.2, tuple(woman)),
    )


def scenario_scripts(scenario: str) -> tuple[PersonScript, ...]:
    """The people of a named scenario (one of :data:`SCENARIOS`)."""
    if scenario == "park":
        return park_scripts()
    if scenario == "walk":
        return (PersonScript("man", 1.80, (-15.0, 3.0), 0.0, 1.2, (Leg(120.0, 1.2),)),)
    if scenario == "circle":
        radius_m, speed_m_s, duration_s = 8.0, 1.2, 600.0
        # Starting west of the origin heading north, a right turn circles the origin.
        turn = speed_m_s / radius_m * duration_s
        legs = (_CircleLeg(duration_s, speed_m_s, turn),)
        return (PersonScript("man", 1.80, (0.0, -radius_m), 0.0, speed_m_s, legs),)
    if scenario == "standing":
        d = PAIR_HALF_SPACING_M
        west = -math.pi / 2.0
        return (
            PersonScript("man", 1.80, (10.0 - d, 0.0), west, 0.0, (Leg(1.0, 0.0),)),
            PersonScript("woman", 1.65, (10.0 + d, 0.0), west, 0.0, (Leg(1.0, 0.0),)),
        )
    raise SceneError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")


@dataclass(frozen=True)
class _CircleLeg(Leg):
    """A leg turning at a constant rate (a true circle); heading is only C0 at its ends."""


# ------------------------------------------------------------------------------ paths


def _smoothstep(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


class _Path:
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
            if isinstance(leg, _CircleLeg):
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
        s_turn, ds_turn = (x, 1.0) if isinstance(leg, _CircleLeg) else (smooth, d_smooth)
        yaw_rate = leg.turn_rad * ds_turn / leg.duration_s
        centre = self._speeds0[i] + (leg.speed_m_s - self._speeds0[i]) * smooth
        return self._headings0[i] + leg.turn_rad * s_turn, centre - leg.lateral_m * yaw_rate


# ------------------------------------------------------------------------------ scene


class Scene:
    """People on scripted paths, their noisy tracks and the scenery of the park.

    ``seed`` drives the observation noise only: the paths and the scenery are the same for
    every seed. ``body_points_frd_m`` maps a target id to its body points (FRD offsets from
    the feet, metres), replacing :func:`default_body_points_frd_m` for that target.
    """

    def __init__(
        self,
        scenario: str = "park",
        seed: int = 0,
        *,
        body_points_frd_m: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
        noise: ObservationNoise | None = None,
    ) -> None:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise SceneError(f"seed must be a non-negative integer, got {seed!r}")
        self.scenario = scenario
        self.seed = seed
        self.noise = noise if noise is not None else ObservationNoise()
        scripts = scenario_scripts(scenario)
        self._paths = {s.target_id: _Path(s) for s in scripts}
        self._body: dict[str, dict[str, FloatArray]] = {
            s.target_id: _offsets(default_body_points_frd_m(s.height_m)) for s in scripts
        }
        for target_id, points in (body_points_frd_m or {}).items():
            if target_id not in self._paths:
                raise SceneError(f"body points for {target_id!r}, not in scenario {scenario!r}")
            self._body[target_id] = _offsets(points)
        self._stale: list[tuple[str, float, float]] = []
        self._objects: tuple[SceneObject, ...] | None = None
        #: When the people start walking, on the clock ``truth`` and ``observe`` take
        #: ("action"); before it they stand still at their starting marks.
        self.action_s = 0.0

    def set_action(self, t_s: float) -> None:
        """Start the scene at clock time ``t_s`` (``math.inf``: hold everyone on their marks)."""
        if math.isnan(t_s):
            raise SceneError("action time must not be NaN")
        self.action_s = t_s

    @property
    def target_ids(self) -> tuple[str, ...]:
        return tuple(self._paths)

    @property
    def duration_s(self) -> float:
        """When the last person's script ends [s]; they keep their final velocity after."""
        return max(p.duration_s for p in self._paths.values())

    # ---------------------------------------------------------------------------- truth

    def truth(self, t_s: float) -> dict[str, PersonTruth]:
        """Every person's true state at clock time ``t_s`` [s] (scene time + ``action_s``)."""
        if not math.isfinite(t_s):
            raise SceneError(f"t_s must be finite, got {t_s}")
        out: dict[str, PersonTruth] = {}
        scene_t = t_s - self.action_s
        for target_id, path in self._paths.items():
            ne, v_ne, heading = path.at(max(scene_t, 0.0))
            if scene_t < 0.0:
                v_ne = np.zeros(2)  # waiting for "action" on the first mark
            position = _frozen(np.array([ne[0], ne[1], 0.0]))
            c, s = math.cos(heading), math.sin(heading)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            body = {n: _frozen(position + rot @ o) for n, o in self._body[target_id].items()}
            out[target_id] = PersonTruth(
                target_id=target_id,
                position_ned_m=position,
                velocity_ned_m_s=_frozen(np.array([v_ne[0], v_ne[1], 0.0])),
                heading_rad=float(wrap_angle(heading)),
                height_m=path.script.height_m,
                body_points_ned_m=MappingProxyType(body),
            )
        return out

    # ----------------------------------------------------------------------- perception

    def stale(self, target_id: str, from_s: float, to_s: float) -> None:
        """Fault: no tracks of ``target_id`` for scene times in [from_s, to_s)."""
        if target_id not in self._paths:
            raise SceneError(f"no target {target_id!r} in scenario {self.scenario!r}")
        if not (math.isfinite(from_s) and math.isfinite(to_s) and to_s > from_s):
            raise SceneError(f"stale window [{from_s}, {to_s}) is empty or not finite")
        self._stale.append((target_id, from_s, to_s))

    def is_stale(self, target_id: str, t_s: float) -> bool:
        return any(i == target_id and a <= t_s < b for i, a, b in self._stale)

    def observe(self, t_s: float) -> list[TargetTrack]:
        """Noisy tracks (schema ``cinepilot/target/1``, frame ned) stamped ``t_s``.

        The noise is a pure function of (seed, target, t_s): observing the same time twice
        gives the same tracks, whatever was observed in between. Dropped, stale targets
        are missing from the list.
        """
        if not (math.isfinite(t_s) and t_s >= 0.0):
            raise SceneError(f"t_s must be finite and >= 0 to stamp a track, got {t_s}")
        noise = self.noise
        tracks: list[TargetTrack] = []
        for index, (target_id, truth) in enumerate(self.truth(t_s).items()):
            rng = np.random.default_rng([self.seed, index, round(t_s * 1e6)])
            # Draw everything first, in a fixed order, so options do not shift the stream.
            drop = rng.random() < noise.dropout_probability
            outlier = rng.random() < noise.outlier_probability
            outlier_dir = rng.uniform(-math.pi, math.pi)
            position_noise = rng.normal(0.0, 1.0, 3) * noise.position_std_m
            heading_noise = float(rng.normal()) * noise.heading_std_rad
            velocity_noise = rng.normal(0.0, 1.0, 3) * noise.velocity_std_m_s
            names = sorted(truth.body_points_ned_m)
            body_noise = rng.normal(0.0, 1.0, (len(names), 3)) * noise.body_point_std_m
            if drop or self.is_stale(target_id, t_s):
                continue
            shift = np.zeros(3)
            if outlier:
                shift = noise.outlier_magnitude_m * np.array(
                    [math.cos(outlier_dir), math.sin(outlier_dir), 0.0]
                )
            position = truth.position_ned_m + position_noise + shift
            body = {
                name: _ned(truth.body_points_ned_m[name] + body_noise[i] + shift)
                for i, name in enumerate(names)
            }
            variance = noise.position_std_m**2
            covariance = None
            if noise.include_covariance and variance > 0.0:
                covariance = (
                    (variance, 0.0, 0.0),
                    (0.0, variance, 0.0),
                    (0.0, 0.0, variance),
                )
            velocity = None
            if noise.include_velocity:
                v = truth.velocity_ned_m_s + velocity_noise
                velocity = (float(v[0]), float(v[1]), float(v[2]))
            tracks.append(
                TargetTrack(
                    target_id=target_id,
                    stamp_s=t_s,
                    position=_ned(position),
                    velocity_ned_m_s=velocity,
                    heading_rad=float(wrap_angle(truth.heading_rad + heading_noise)),
                    position_covariance_m2=covariance,
                    body_points=body,
                )
            )
        return tracks

    # -------------------------------------------------------------------------- scenery

    def static_objects(self) -> tuple[SceneObject, ...]:
        """The park's scenery, the same for every seed, clear of every person's path.

        Near (benches, lamp posts), middle (the fountain, trees) and far (trees, a hedge,
        a building wall) objects, so a renderer has depth cues at every distance.
        """
        if self._objects is None:
            self._objects = _park_objects(self._path_samples())
        return self._objects

    def _path_samples(self) -> FloatArray:
        samples = [
            path.at(float(t))[0]
            for path in self._paths.values()
            for t in np.arange(0.0, max(path.duration_s, 1.0) + 0.5, 0.5)
        ]
        return np.array(samples)


# --------------------------------------------------------------------------- scenery

_GREEN: Rgb = (46, 110, 50)
_DARK_GREEN: Rgb = (30, 80, 35)
_WOOD: Rgb = (120, 80, 45)
_STONE: Rgb = (150, 155, 165)
_IRON: Rgb = (50, 50, 55)
_BRICK: Rgb = (150, 70, 50)

#: Every object keeps this much ground between its footprint and any path [m].
PATH_CLEARANCE_M = 2.0


def _park_objects(path_ne_m: FloatArray) -> tuple[SceneObject, ...]:
    fixed = [
        SceneObject("box", (-8.0, 14.0, 0.0), (5.0, 5.0, 0.8), _STONE),  # the fountain
        SceneObject("box", (-14.0, -4.5, 0.0), (1.8, 0.5, 0.5), _WOOD),  # benches
        SceneObject("box", (-6.0, 4.0, 0.0), (1.8, 0.5, 0.5), _WOOD),
        SceneObject("box", (3.0, 19.0, 0.0), (0.5, 1.8, 0.5), _WOOD),
        SceneObject("box", (22.0, 26.0, 0.0), (0.5, 1.8, 0.5), _WOOD),
        SceneObject("pole", (-10.0, -4.0, 0.0), (0.15, 0.15, 4.0), _IRON),  # lamp posts
        SceneObject("pole", (0.0, 4.5, 0.0), (0.15, 0.15, 4.0), _IRON),
        SceneObject("pole", (12.0, 8.0, 0.0), (0.15, 0.15, 4.0), _IRON),
        SceneObject("pole", (24.0, 17.0, 0.0), (0.15, 0.15, 4.0), _IRON),
        SceneObject("wall", (-30.0, 10.0, 0.0), (0.8, 30.0, 1.2), _DARK_GREEN),  # a hedge
        SceneObject("wall", (10.0, 48.0, 0.0), (50.0, 1.0, 9.0), _BRICK),  # a building
    ]
    rng = np.random.default_rng(_LAYOUT_SEED)
    trees = []
    for _ in range(60):
        radius = rng.uniform(12.0, 45.0)
        angle = rng.uniform(-math.pi, math.pi)
        crown = rng.uniform(3.0, 5.5)
        height = rng.uniform(5.0, 10.0)
        position = (10.0 + radius * math.cos(angle), 8.0 + radius * math.sin(angle), 0.0)
        trees.append(SceneObject("tree", position, (crown, crown, height), _GREEN))
    kept: list[SceneObject] = []
    for obj in [*fixed, *trees]:
        if _clear_of(obj, path_ne_m) and all(_apart(obj, other) for other in kept):
            kept.append(obj)
    return tuple(kept)


def _half_extent(obj: SceneObject) -> FloatArray:
    return 0.5 * np.array(obj.size_m[:2])


def _distance_to_footprint(obj: SceneObject, points_ne_m: FloatArray) -> FloatArray:
    """Ground distance [m] from each point to the object's rectangular footprint."""
    outside = np.abs(points_ne_m - np.array(obj.position_ned_m[:2])) - _half_extent(obj)
    return np.asarray(np.linalg.norm(np.maximum(outside, 0.0), axis=1))


def _clear_of(obj: SceneObject, path_ne_m: FloatArray) -> bool:
    # Keep the home point (the drone's take-off spot) free too.
    points = np.vstack([path_ne_m, np.zeros((1, 2))])
    return float(np.min(_distance_to_footprint(obj, points))) > PATH_CLEARANCE_M


def _apart(a: SceneObject, b: SceneObject) -> bool:
    gap = np.abs(np.array(a.position_ned_m[:2]) - np.array(b.position_ned_m[:2]))
    gap -= _half_extent(a) + _half_extent(b)
    return bool(np.any(gap > 0.5))


# ---------------------------------------------------------------------------- helpers


def _offsets(points: Mapping[str, Sequence[float]]) -> dict[str, FloatArray]:
    out: dict[str, FloatArray] = {}
    for name, offset in points.items():
        vector = np.asarray(offset, dtype=float)
        if vector.shape != (3,) or not np.all(np.isfinite(vector)):
            raise SceneError(f"body point {name!r} must be 3 finite numbers, got {offset!r}")
        out[name] = vector
    return out


def _frozen(a: FloatArray) -> FloatArray:
    a.flags.writeable = False
    return a


def _ned(v: FloatArray) -> PositionNed:
    return PositionNed(float(v[0]), float(v[1]), float(v[2]))
