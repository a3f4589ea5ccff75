"""The simulated scene: people walking on scripted paths, their noisy tracks, the scenery.

Pure: no I/O and no clock; every call takes the scene time ``t_s`` [s] (0 = the script's
start). Frames: the autopilot's local NED frame, metres; the ground is flat at down = 0.
Headings are yaw from north towards east [rad]; body point offsets are FRD (forward,
right, down) from a person's ground point between the feet, as in the config's
``body_points_frd_m``.

The scene is built from :mod:`~sitl.scene.paths` (how a person walks a script),
:mod:`~sitl.scene.scripts` (who walks what in each scenario) and
:mod:`~sitl.scene.scenery` (the static objects of the park).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from cinepilot.core.geometry import FloatArray, wrap_angle
from cinepilot.messages.targets import PositionNed, TargetTrack
from sitl.scene.paths import PersonPath, SceneError, Vec3
from sitl.scene.scenery import SceneObject, park_objects
from sitl.scene.scripts import scenario_scripts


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
class ObservationNoise:
    """How :meth:`Scene.observe` corrupts the truth. Defaults: the paper's noise."""

    position_std_m: float = 0.04
    """One-sigma Gaussian noise on each NED axis of the position."""
    heading_std_rad: float = 0.01
    """One-sigma Gaussian noise on the heading; the sum is wrapped to [-pi, pi)."""
    velocity_std_m_s: float = 0.05
    """One-sigma Gaussian noise on each NED axis of the velocity, where one is sent."""
    body_point_std_m: float = 0.04
    """One-sigma noise on each axis of every body point, drawn apart from the position's."""
    dropout_probability: float = 0.0
    """Chance that a target's track is left out of one observation."""
    outlier_probability: float = 0.0
    """Chance that one observation of a target jumps by outlier_magnitude_m."""
    outlier_magnitude_m: float = 3.0
    """An outlier's horizontal jump, in a random direction, of position and body points."""
    include_velocity: bool = True
    """Tracks carry velocity_ned_m_s (truth plus noise); off: positions only."""
    include_covariance: bool = True
    """Tracks carry position_covariance_m2: diagonal, position_std_m squared (none if 0)."""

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
        self._paths = {s.target_id: PersonPath(s) for s in scripts}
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
            self._objects = park_objects(self._path_samples())
        return self._objects

    def _path_samples(self) -> FloatArray:
        samples = [
            path.at(float(t))[0]
            for path in self._paths.values()
            for t in np.arange(0.0, max(path.duration_s, 1.0) + 0.5, 0.5)
        ]
        return np.array(samples)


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
