"""The shot script: a timeline of sequences, each a set of objectives for the MPC.

Script time starts at 0 s when the script starts. Sequence ``k`` is active on
``[start_s, end_s)``; the last one may run "until replaced" (``end_s = inf``), and after
the end of a finite script its last sequence stays active (the camera holds the last
shot) while :meth:`ShotScript.finished` reports the end.

Blending: when sequence ``k`` starts, it takes over from sequence ``k-1`` during its
``blend_in_s``. Over that window the weights move linearly (``weight_alpha`` from 0 to 1)
and the desired values along a smoothstep (``value_alpha = 3a^2 - 2a^3``, slope at most
1.5 / blend_in_s and zero at both ends, so the references have no kink where the blend
starts or stops). Both sequences keep their own clocks during the blend, so time-varying
objectives (rack focus, distance sweeps) stay continuous. A term that only one of the two
sequences has keeps that sequence's desired value while its weight ramps from or to 0.
How resolved values are blended (angles, focus limits in inverse distance) is in
:mod:`cinepilot.shots.references`.

Everything here is in the units its name says: seconds, metres, radians, normalised image
coordinates (0..1, origin top-left, x right, y down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from cinepilot.shots.errors import ShotScriptError
from cinepilot.shots.targets import TargetGeometry

#: Weights above this are almost certainly a typo (the paper's largest is 10^4).
MAX_WEIGHT = 1.0e7


def smoothstep(a: float) -> float:
    """3a^2 - 2a^3 on [0, 1], clamped outside: C1, slope <= 1.5, flat at both ends."""
    a = min(max(a, 0.0), 1.0)
    return a * a * (3.0 - 2.0 * a)


def _check_weight(name: str, value: float) -> None:
    if not (math.isfinite(value) and 0.0 <= value <= MAX_WEIGHT):
        raise ShotScriptError(f"{name} must be in [0, {MAX_WEIGHT:g}], got {value}")


@dataclass(frozen=True)
class ImagePoint:
    """Where body point ``point_name`` should appear: normalised (0..1, origin top-left)."""

    point_name: str
    x: float
    y: float

    def __post_init__(self) -> None:
        if not (0.0 <= self.x <= 1.0 and 0.0 <= self.y <= 1.0):
            raise ShotScriptError(
                f"image point {self.point_name!r} at ({self.x}, {self.y}) is outside [0, 1]^2"
            )


@dataclass(frozen=True)
class DistanceSweep:
    """A desired distance moving from the sequence's ``distance_m`` to ``to_m``.

    The sweep starts ``start_after_s`` after the sequence starts and lasts ``duration_s``,
    along a smoothstep (the drone cannot step its velocity, so the ramp eases in and out).
    """

    to_m: float
    duration_s: float
    start_after_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.to_m) and self.to_m > 0.0):
            raise ShotScriptError(f"distance sweep to_m must be > 0, got {self.to_m}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ShotScriptError(f"distance sweep duration_s must be > 0, got {self.duration_s}")
        if not (math.isfinite(self.start_after_s) and self.start_after_s >= 0.0):
            raise ShotScriptError(f"start_after_s must be >= 0, got {self.start_after_s}")

    def distance_m(self, from_m: float, sequence_time_s: float) -> float:
        s = smoothstep((sequence_time_s - self.start_after_s) / self.duration_s)
        return from_m + (self.to_m - from_m) * s


@dataclass(frozen=True)
class TargetShot:
    """What one sequence asks of one target: composition, distance and viewing angle.

    A quantity left ``None`` is not controlled. Relative yaw is measured from the target's
    heading to the camera's viewing direction (pi: the camera faces the target's face,
    -pi/2: it looks at the target's right side from its right). An unset yaw, with pitch
    or roll set, keeps the side the camera is on (the bearing from camera to target);
    an unset pitch or roll is 0 (a level, eye-level camera).
    """

    target_id: str
    points: tuple[ImagePoint, ...] = ()
    image_weight: float = 0.0
    distance_m: float | None = None
    distance_sweep: DistanceSweep | None = None
    distance_weight: float = 0.0
    relative_yaw_rad: float | None = None
    relative_pitch_rad: float | None = None
    relative_roll_rad: float | None = None
    rotation_weight: float = 0.0
    #: The presets this was expanded from, for display only.
    presets: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("image_weight", "distance_weight", "rotation_weight"):
            _check_weight(f"{self.target_id}: {name}", getattr(self, name))
        names = [p.point_name for p in self.points]
        if len(set(names)) != len(names):
            raise ShotScriptError(f"{self.target_id}: image points repeat: {names}")
        if self.distance_m is not None and not (
            math.isfinite(self.distance_m) and self.distance_m > 0.0
        ):
            raise ShotScriptError(
                f"{self.target_id}: distance_m must be > 0, got {self.distance_m}"
            )
        if self.distance_sweep is not None and self.distance_m is None:
            raise ShotScriptError(
                f"{self.target_id}: a distance sweep needs a distance_m to start from"
            )
        for name in ("relative_yaw_rad", "relative_pitch_rad", "relative_roll_rad"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise ShotScriptError(f"{self.target_id}: {name} must be finite, got {value}")

    @property
    def rotation_active(self) -> bool:
        return (
            self.relative_yaw_rad is not None
            or self.relative_pitch_rad is not None
            or self.relative_roll_rad is not None
        )

    def desired_distance_m(self, sequence_time_s: float) -> float | None:
        """d*(t), metres from the camera, or ``None`` when the distance is not controlled."""
        if self.distance_m is None:
            return None
        if self.distance_sweep is None:
            return self.distance_m
        return self.distance_sweep.distance_m(self.distance_m, sequence_time_s)


@dataclass(frozen=True)
class RelativeFocus:
    """Near/far limits at signed offsets from a target's distance to the camera.

    The paper's seq. 3 is ``near_offset_m = -2.5, far_offset_m = 1.0``. ``far_offset_m``
    may be ``inf`` (sharp to infinity). ``style`` is "isolate" when it came from the
    isolate-target style (a shallow depth of field around one target).
    """

    target_id: str
    near_offset_m: float
    far_offset_m: float
    style: Literal["relative", "isolate"] = "relative"

    def __post_init__(self) -> None:
        if not math.isfinite(self.near_offset_m) or math.isnan(self.far_offset_m):
            raise ShotScriptError("focus offsets must be numbers (far may be inf)")
        if self.near_offset_m >= self.far_offset_m:
            raise ShotScriptError(
                f"near_offset_m {self.near_offset_m} must be below far_offset_m {self.far_offset_m}"
            )


@dataclass(frozen=True)
class DeepFocus:
    """Everything from ``near_margin_m`` in front of the nearest listed target to infinity."""

    target_ids: tuple[str, ...]
    near_margin_m: float = 1.0

    def __post_init__(self) -> None:
        if not self.target_ids:
            raise ShotScriptError("deep focus needs at least one target")
        if not (math.isfinite(self.near_margin_m) and self.near_margin_m >= 0.0):
            raise ShotScriptError(f"near_margin_m must be >= 0, got {self.near_margin_m}")


@dataclass(frozen=True)
class RackFocus:
    """Focus pulled from one target to another: a shallow depth of field that travels.

    Until ``start_after_s`` (from the sequence start) it sits on ``from_target_id``; over
    ``duration_s`` the focused distance moves to ``to_target_id`` along a smoothstep.
    """

    from_target_id: str
    to_target_id: str
    start_after_s: float = 0.0
    duration_s: float = 2.0
    near_offset_m: float = -0.5
    far_offset_m: float = 0.5

    def __post_init__(self) -> None:
        if self.from_target_id == self.to_target_id:
            raise ShotScriptError("a rack focus needs two different targets")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0.0):
            raise ShotScriptError(f"rack duration_s must be > 0, got {self.duration_s}")
        if not (math.isfinite(self.start_after_s) and self.start_after_s >= 0.0):
            raise ShotScriptError(f"start_after_s must be >= 0, got {self.start_after_s}")
        if not (math.isfinite(self.near_offset_m) and math.isfinite(self.far_offset_m)):
            raise ShotScriptError("rack focus offsets must be finite")
        if self.near_offset_m >= self.far_offset_m:
            raise ShotScriptError("rack focus near_offset_m must be below far_offset_m")

    def progress(self, sequence_time_s: float) -> float:
        """0 on the first target, 1 on the second, smooth in between."""
        return smoothstep((sequence_time_s - self.start_after_s) / self.duration_s)


@dataclass(frozen=True)
class ExplicitFocus:
    """Near and far limits in metres from the camera; ``far_m`` may be ``inf``."""

    near_m: float
    far_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.near_m) and self.near_m > 0.0):
            raise ShotScriptError(f"near_m must be > 0, got {self.near_m}")
        if math.isnan(self.far_m) or self.far_m <= self.near_m:
            raise ShotScriptError(f"far_m {self.far_m} must exceed near_m {self.near_m}")


FocusObjective = RelativeFocus | DeepFocus | RackFocus | ExplicitFocus


@dataclass(frozen=True)
class FocusShot:
    """A depth-of-field objective and the weights of its near and far terms."""

    objective: FocusObjective
    near_weight: float
    far_weight: float

    def __post_init__(self) -> None:
        _check_weight("focus near_weight", self.near_weight)
        _check_weight("focus far_weight", self.far_weight)

    def target_ids(self) -> tuple[str, ...]:
        o = self.objective
        if isinstance(o, RelativeFocus):
            return (o.target_id,)
        if isinstance(o, DeepFocus):
            return o.target_ids
        if isinstance(o, RackFocus):
            return (o.from_target_id, o.to_target_id)
        return ()


@dataclass(frozen=True)
class ShotSequence:
    """One sequence: active on [start_s, end_s) of script time, blended in over blend_in_s."""

    name: str
    start_s: float
    end_s: float
    blend_in_s: float = 0.0
    focus: FocusShot | None = None
    targets: tuple[TargetShot, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise ShotScriptError(f"sequence {self.name!r}: start_s must be >= 0")
        if math.isnan(self.end_s) or self.end_s <= self.start_s:
            raise ShotScriptError(f"sequence {self.name!r}: end_s must be after start_s")
        if not (math.isfinite(self.blend_in_s) and 0.0 <= self.blend_in_s <= self.duration_s):
            raise ShotScriptError(
                f"sequence {self.name!r}: blend_in_s {self.blend_in_s} must be in "
                f"[0, duration {self.duration_s}]"
            )
        ids = [t.target_id for t in self.targets]
        if len(set(ids)) != len(ids):
            raise ShotScriptError(f"sequence {self.name!r}: targets repeat: {ids}")

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    def target(self, target_id: str) -> TargetShot | None:
        for shot in self.targets:
            if shot.target_id == target_id:
                return shot
        return None


@dataclass(frozen=True)
class BlendPhase:
    """Which sequences are active at a script time, and how far the blend has gone.

    ``previous`` is ``None`` outside blends; then both alphas are 1.
    """

    current: ShotSequence
    current_time_s: float
    previous: ShotSequence | None = None
    previous_time_s: float = 0.0
    weight_alpha: float = 1.0
    value_alpha: float = 1.0


@dataclass(frozen=True)
class ShotScript:
    """The director's timeline: contiguous sequences from 0 s, and the targets they film."""

    sequences: tuple[ShotSequence, ...]
    targets: tuple[TargetGeometry, ...]
    name: str = ""

    def __post_init__(self) -> None:
        if not self.sequences:
            raise ShotScriptError("a shot script needs at least one sequence")
        if self.sequences[0].start_s != 0.0:
            raise ShotScriptError("the first sequence must start at 0 s")
        for prev, seq in zip(self.sequences[:-1], self.sequences[1:], strict=True):
            if not math.isclose(prev.end_s, seq.start_s, abs_tol=1e-9):
                raise ShotScriptError(
                    f"sequence {seq.name!r} starts at {seq.start_s} s but {prev.name!r} "
                    f"ends at {prev.end_s} s: sequences must neither overlap nor leave gaps"
                )
        ids = [t.target_id for t in self.targets]
        if len(set(ids)) != len(ids):
            raise ShotScriptError(f"target ids repeat: {ids}")
        known = set(ids)
        for seq in self.sequences:
            used = {t.target_id for t in seq.targets}
            if seq.focus is not None:
                used |= set(seq.focus.target_ids())
            if used - known:
                raise ShotScriptError(
                    f"sequence {seq.name!r} refers to unknown targets {sorted(used - known)}"
                )
            for shot in seq.targets:
                geometry = self.target(shot.target_id)
                for point in shot.points:
                    if not geometry.has_point(point.point_name):
                        raise ShotScriptError(
                            f"sequence {seq.name!r}: target {shot.target_id!r} has no body "
                            f"point {point.point_name!r}"
                        )

    @property
    def end_s(self) -> float:
        """Script time at which the last sequence ends (``inf``: until replaced)."""
        return self.sequences[-1].end_s

    def finished(self, time_s: float) -> bool:
        return time_s >= self.end_s

    def target(self, target_id: str) -> TargetGeometry:
        for geometry in self.targets:
            if geometry.target_id == target_id:
                return geometry
        raise ShotScriptError(f"unknown target {target_id!r}")

    def index_at(self, time_s: float) -> int:
        """Index of the sequence active at ``time_s`` (clamped to the first and last)."""
        for i in range(len(self.sequences) - 1, 0, -1):
            if time_s >= self.sequences[i].start_s:
                return i
        return 0

    def phase_at(self, time_s: float) -> BlendPhase:
        """The active sequence at script time ``time_s`` and, during a blend, the previous."""
        if not math.isfinite(time_s):
            raise ShotScriptError(f"script time must be finite, got {time_s}")
        i = self.index_at(time_s)
        current = self.sequences[i]
        local = time_s - current.start_s
        if i == 0 or current.blend_in_s <= 0.0 or local >= current.blend_in_s:
            return BlendPhase(current=current, current_time_s=local)
        previous = self.sequences[i - 1]
        a = max(local, 0.0) / current.blend_in_s
        return BlendPhase(
            current=current,
            current_time_s=local,
            previous=previous,
            previous_time_s=time_s - previous.start_s,
            weight_alpha=a,
            value_alpha=smoothstep(a),
        )

    def max_points_per_target(self) -> int:
        """Most image points one target can carry at once (at least 1): the MPC's slots.

        While a sequence blends in, the outgoing sequence's points are still weighted, so
        each sequence counts together with the one before it.
        """
        counts = [1]
        for i, seq in enumerate(self.sequences):
            pair = self.sequences[max(i - 1, 0) : i + 1]
            for target in seq.targets:
                names = {
                    p.point_name
                    for other in pair
                    for shot in (other.target(target.target_id),)
                    if shot is not None
                    for p in shot.points
                }
                counts.append(len(names))
        return max(counts)


def tracked_point_names(script: ShotScript, target_id: str) -> tuple[str, ...]:
    """Body points of a target worth predicting: those configured and those the script frames."""
    names = [p.name for p in script.target(target_id).body_points]
    for seq in script.sequences:
        shot = seq.target(target_id)
        if shot is not None:
            names += [p.point_name for p in shot.points if p.point_name not in names]
    return tuple(names)
