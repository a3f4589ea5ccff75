"""Settings of the target tracker: noise, gating, timing and validation bounds.

Defaults are the paper's (perception noise sigma = 0.04 m on position and 0.01 rad on
orientation) and values suited to people walking and turning. Every field carries its unit
in its name; see :class:`TrackerSettings` for what each one means.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

#: An offset in a target's FRD frame [m].
OffsetFrd = tuple[float, float, float]


def _default_body_points() -> Mapping[str, OffsetFrd]:
    # Offsets from the target's ground point (between the feet), FRD: negative z is up.
    return MappingProxyType({"nose": (0.1, 0.0, -1.65), "knees": (0.0, 0.0, -0.5)})


class TrackerSettingsError(ValueError):
    """A tracker setting is invalid; the message names the field and what to use instead."""

    def __init__(self, field_name: str, message: str) -> None:
        super().__init__(f"tracker setting {field_name!r}: {message}")
        self.field_name = field_name


@dataclass(frozen=True)
class TrackerSettings:
    """Everything the target tracker is tuned with. Frozen; validated on construction.

    Motion model. Position is filtered by an interacting multiple model (IMM) of two
    constant-velocity models that differ only in their white-noise acceleration: a calm
    *walk* mode (low noise: straight walking is predicted 1.5 s ahead to ~0.1 m) and a
    *manoeuvre* mode (high noise: turns, starts and stops are followed within a few
    tenths of a second). One constant-velocity model with the textbook 0.5-1 m/s^2 would
    have to choose between the two: at 10 Hz and sigma = 0.04 m it predicts 1.5 s ahead
    with ~0.35 m RMS error. The acceleration noise is given as a power spectral density q
    [m^2/s^3]: over a time dt it adds a velocity variance q*dt. Heading uses the same
    two-mode structure on yaw.
    """

    # --- measurement noise (used when the track does not carry its own covariance) ---
    #: Standard deviation of a track's position, per axis [m] (paper: 0.04 m).
    position_std_m: float = 0.04
    #: Floor added (as a variance) to a track's own covariance so that it is never singular.
    min_position_std_m: float = 0.005
    #: Standard deviation of a track's heading [rad] (paper: 0.01 rad).
    heading_std_rad: float = 0.01
    #: Standard deviation of a track's roll and pitch [rad] (paper: 0.01 rad).
    tilt_std_rad: float = 0.01
    #: Standard deviation of a track's velocity, per axis [m/s], when it carries one.
    velocity_std_m_s: float = 0.1
    #: Standard deviation of a track's body point positions, per axis [m].
    body_point_std_m: float = 0.04

    # --- process noise ---
    #: Horizontal acceleration PSD of the walk mode [m^2/s^3] (~0.07 m/s^2 per sqrt(s)).
    walk_accel_psd_m2_s3: float = 0.005
    #: Horizontal acceleration PSD of the manoeuvre mode [m^2/s^3] (~1.7 m/s^2 per sqrt(s)).
    manoeuvre_accel_psd_m2_s3: float = 3.0
    #: Vertical acceleration PSD, both modes [m^2/s^3]: people stay on the ground.
    vertical_accel_psd_m2_s3: float = 0.001
    #: Mean time spent in the walk mode before a manoeuvre [s].
    walk_mean_duration_s: float = 20.0
    #: Mean duration of a manoeuvre [s].
    manoeuvre_mean_duration_s: float = 1.0
    #: Yaw acceleration PSD while holding a course [rad^2/s^3].
    steady_yaw_accel_psd_rad2_s3: float = 0.05
    #: Yaw acceleration PSD while turning [rad^2/s^3] (a 90 deg turn in ~1 s).
    turning_yaw_accel_psd_rad2_s3: float = 40.0
    #: Random-walk PSD of roll and pitch [rad^2/s].
    tilt_psd_rad2_s: float = 0.01
    #: Random-walk PSD of a body point's offset in the target frame [m^2/s].
    body_point_offset_psd_m2_s: float = 0.01
    #: Standard deviation of the velocity of a newly acquired target [m/s].
    initial_velocity_std_m_s: float = 2.0
    #: Standard deviation of the yaw rate of a newly acquired heading [rad/s].
    initial_yaw_rate_std_rad_s: float = 1.0
    #: Below this horizontal speed a track without heading keeps its last motion heading.
    heading_from_velocity_min_speed_m_s: float = 0.5

    # --- gating and re-acquisition ---
    #: Probability mass of the Mahalanobis gate (chi-square quantile, dof = measured dims).
    gate_probability: float = 0.999
    #: Consecutive out-of-gate detections, mutually consistent, that re-acquire a target.
    reacquire_detections: int = 4
    #: Those detections must span at most this long [s].
    reacquire_window_s: float = 1.5
    #: Largest residual of a detection from the candidates' constant-velocity fit [m].
    reacquire_tolerance_m: float = 0.25
    #: The same for angles (heading, tilt) [rad].
    reacquire_tolerance_rad: float = 0.2

    # --- timing ---
    #: A target with no fused detection for longer than this is stale [s].
    stale_after_s: float = 2.0
    #: Tracks stamped later than ``now + future_tolerance_s`` are rejected [s].
    future_tolerance_s: float = 0.2
    #: Tracks stamped earlier than ``now - max_track_age_s`` are rejected [s].
    max_track_age_s: float = 1.0
    #: Late (out-of-order) tracks within this window of the newest are re-filtered [s].
    reorder_window_s: float = 0.5
    #: Targets unseen for longer than this are forgotten by ``prune`` [s].
    forget_after_s: float = 60.0

    # --- validation bounds ---
    #: Largest distance of a target (and its body points) from the origin [m].
    max_distance_m: float = 10_000.0
    #: Largest speed a track may report [m/s].
    max_speed_m_s: float = 50.0
    #: Largest standard deviation (square root of the largest covariance eigenvalue) [m].
    max_position_std_m: float = 10.0
    #: Largest deviation of an orientation quaternion's norm from 1.
    quaternion_norm_tolerance: float = 0.1
    #: Largest distance of a body point from its target's reference point [m].
    max_body_point_distance_m: float = 5.0
    #: Largest number of targets tracked at once (bounds memory against id floods).
    max_targets: int = 32
    #: Largest number of body points filtered per target.
    max_body_points: int = 16

    # --- body points ---
    #: Body points predicted for every target, FRD offsets [m] from its reference point.
    body_points_frd_m: Mapping[str, OffsetFrd] = field(default_factory=_default_body_points)
    #: Per-target replacement of ``body_points_frd_m`` (e.g. a child, a seated person).
    target_body_points_frd_m: Mapping[str, Mapping[str, OffsetFrd]] = field(
        default_factory=lambda: MappingProxyType({})
    )

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("body_points_frd_m", "target_body_points_frd_m"):
                continue
            if f.name in ("reacquire_detections", "max_targets", "max_body_points"):
                if not isinstance(value, int) or isinstance(value, bool):
                    raise TrackerSettingsError(f.name, f"must be an integer, got {value!r}")
                continue
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise TrackerSettingsError(f.name, f"must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise TrackerSettingsError(f.name, f"must be finite and >= 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        positive = (
            "position_std_m",
            "heading_std_rad",
            "tilt_std_rad",
            "velocity_std_m_s",
            "body_point_std_m",
            "walk_accel_psd_m2_s3",
            "manoeuvre_accel_psd_m2_s3",
            "walk_mean_duration_s",
            "manoeuvre_mean_duration_s",
            "steady_yaw_accel_psd_rad2_s3",
            "turning_yaw_accel_psd_rad2_s3",
            "initial_velocity_std_m_s",
            "initial_yaw_rate_std_rad_s",
            "reacquire_window_s",
            "reacquire_tolerance_m",
            "reacquire_tolerance_rad",
            "stale_after_s",
            "max_track_age_s",
            "forget_after_s",
            "max_distance_m",
            "max_speed_m_s",
            "max_position_std_m",
            "max_body_point_distance_m",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise TrackerSettingsError(name, "must be > 0")
        if not 0.5 <= self.gate_probability < 1.0:
            raise TrackerSettingsError(
                "gate_probability", f"must be in [0.5, 1), e.g. 0.999; got {self.gate_probability}"
            )
        if self.reacquire_detections < 3:
            # A constant-velocity fit through two points has no residual to check.
            raise TrackerSettingsError("reacquire_detections", "must be >= 3 (e.g. 4)")
        if self.max_targets < 1:
            raise TrackerSettingsError("max_targets", "must be >= 1")
        if self.max_body_points < 0:
            raise TrackerSettingsError("max_body_points", "must be >= 0")
        if self.quaternion_norm_tolerance >= 1.0:
            raise TrackerSettingsError("quaternion_norm_tolerance", "must be < 1 (e.g. 0.1)")
        if self.forget_after_s < self.stale_after_s:
            raise TrackerSettingsError("forget_after_s", "must be >= stale_after_s")
        object.__setattr__(
            self, "body_points_frd_m", _freeze_points("body_points_frd_m", self.body_points_frd_m)
        )
        if not isinstance(self.target_body_points_frd_m, Mapping):
            raise TrackerSettingsError(
                "target_body_points_frd_m", "must map target ids to body point tables"
            )
        per_target = {
            str(target): _freeze_points(f"target_body_points_frd_m.{target}", points)
            for target, points in self.target_body_points_frd_m.items()
        }
        object.__setattr__(self, "target_body_points_frd_m", MappingProxyType(per_target))

    def body_points_for(self, target_id: str) -> Mapping[str, OffsetFrd]:
        """Configured body points of one target: its override, else the default table."""
        return self.target_body_points_frd_m.get(target_id, self.body_points_frd_m)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> TrackerSettings:
        """Build from a config table (e.g. TOML), rejecting unknown keys by name."""
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                raise TrackerSettingsError(
                    str(key), f"unknown setting; known settings: {', '.join(sorted(known))}"
                )
        return cls(**dict(values))


def _freeze_points(name: str, points: Any) -> Mapping[str, OffsetFrd]:
    if not isinstance(points, Mapping):
        raise TrackerSettingsError(name, "must map body point names to [x, y, z] FRD offsets")
    frozen: dict[str, OffsetFrd] = {}
    for point_name, offset in points.items():
        if not isinstance(point_name, str) or not point_name:
            raise TrackerSettingsError(name, f"body point name {point_name!r} must be a string")
        if not isinstance(offset, (tuple, list)) or len(offset) != 3:
            raise TrackerSettingsError(
                f"{name}.{point_name}", "must be a list of 3 numbers [forward, right, down] m"
            )
        numbers = []
        for v in offset:
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise TrackerSettingsError(f"{name}.{point_name}", f"{v!r} is not a finite number")
            numbers.append(float(v))
        frozen[point_name] = (numbers[0], numbers[1], numbers[2])
    return MappingProxyType(frozen)
