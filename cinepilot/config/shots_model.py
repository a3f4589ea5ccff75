"""The ``[shots]`` tables of the config file: the director's timeline as written.

These models check each table on its own; references between tables (targets, body
points, the timeline) are checked in :mod:`cinepilot.config.semantic`, which also
expands presets and builds the program's :class:`~cinepilot.shots.script.ShotScript`.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field, StrictStr, ValidationInfo, field_validator

from cinepilot.config.types import (
    Identifier,
    NonNegativeReal,
    Normalised,
    PositiveReal,
    Real,
    RealOrInf,
    Section,
    Weight,
)

Yaw = Annotated[float, Field(strict=True, ge=-2 * math.pi, le=2 * math.pi)]
Pitch = Annotated[float, Field(strict=True, ge=-math.pi / 2, le=math.pi / 2)]
Roll = Annotated[float, Field(strict=True, ge=-math.pi / 2, le=math.pi / 2)]


class WeightsConfig(Section):
    """Weights a sequence uses for the terms it sets without giving a weight (Table I units)."""

    near_weight: Weight = 10.0
    """Weight of the near-limit term w_Dn."""
    far_weight: Weight = 10.0
    """Weight of the far-limit term w_Df."""
    image_weight: Weight = 1.0
    """Weight of each framed body point, per target, w_im (per pixel squared)."""
    rotation_weight: Weight = 5000.0
    """Weight of the relative-rotation term, per target, w_R."""
    distance_weight: Weight = 1.0
    """Weight of the distance term, per target, w_d (per metre squared)."""


def _check_offsets(near: float | None, far: float) -> float:
    if near is not None and far <= near:
        raise ValueError(
            f"far_offset_m must exceed near_offset_m ({near}); e.g. near -2.5, far 1.0"
        )
    return far


class _FocusBase(Section):
    near_weight: Weight | None = None
    """Weight of the near-limit term; default: shots.default_weights.near_weight."""
    far_weight: Weight | None = None
    """Weight of the far-limit term; default: shots.default_weights.far_weight."""

    # Every objective with offsets from a target's distance (relative, isolate, rack)
    # declares near_offset_m before far_offset_m, so the near one is in info.data here.
    @field_validator("far_offset_m", check_fields=False)
    @classmethod
    def _far_after_near(cls, v: float, info: ValidationInfo) -> float:
        return _check_offsets(info.data.get("near_offset_m"), v)


class RelativeFocusConfig(_FocusBase):
    """Near/far limits at signed offsets (m) from a target's distance to the camera."""

    mode: Literal["relative"]
    target: Identifier
    """Id of the target whose distance the offsets are added to."""
    near_offset_m: Real
    """Signed offset of the near limit from the target's distance, metres (paper seq. 3: -2.5)."""
    far_offset_m: RealOrInf
    """Signed offset of the far limit, metres, or inf (paper seq. 3: 1.0)."""


class IsolateFocusConfig(_FocusBase):
    """Only one target sharp: a shallow depth of field around it."""

    mode: Literal["isolate"]
    target: Identifier
    """Id of the target to keep sharp."""
    near_offset_m: Real = -0.5
    """Signed offset of the near limit from the target's distance, metres."""
    far_offset_m: Real = 0.5
    """Signed offset of the far limit from the target's distance, metres."""


class DeepFocusConfig(_FocusBase):
    """Deep focus: from just in front of the nearest target to infinity."""

    mode: Literal["deep"]
    targets: tuple[Identifier, ...] = ()
    """Ids of the targets to keep sharp; empty: every target."""
    near_margin_m: NonNegativeReal = 1.0
    """How far in front of the nearest target the near limit sits, metres."""


class RackFocusConfig(_FocusBase):
    """Rack focus: a shallow depth of field pulled from one target to another."""

    mode: Literal["rack"]
    from_target: Identifier
    """Id of the target in focus when the sequence starts."""
    to_target: Identifier
    """Id of the target in focus at the end of the rack."""
    start_after_s: NonNegativeReal = 0.0
    """When the rack starts, seconds after the sequence starts."""
    rack_duration_s: PositiveReal = 2.0
    """How long the pull takes, seconds."""
    near_offset_m: Real = -0.5
    """Signed offset of the near limit from the focused target's distance, metres."""
    far_offset_m: Real = 0.5
    """Signed offset of the far limit from the focused target's distance, metres."""

    @field_validator("to_target")
    @classmethod
    def _two_targets(cls, v: str, info: ValidationInfo) -> str:
        if v == info.data.get("from_target"):
            raise ValueError("a rack focus goes from one target to another: use two ids")
        return v


class ExplicitFocusConfig(_FocusBase):
    """Near and far limits in metres from the camera."""

    mode: Literal["explicit"]
    near_m: PositiveReal
    """Near limit of sharpness, metres from the camera."""
    far_m: RealOrInf
    """Far limit of sharpness, metres from the camera, or inf."""

    @field_validator("far_m")
    @classmethod
    def _far_m_after_near_m(cls, v: float, info: ValidationInfo) -> float:
        near = info.data.get("near_m")
        if near is not None and v <= near:
            raise ValueError(f"far_m must exceed near_m ({near}) or be inf")
        return v


FocusConfig = Annotated[
    RelativeFocusConfig
    | IsolateFocusConfig
    | DeepFocusConfig
    | RackFocusConfig
    | ExplicitFocusConfig,
    Field(discriminator="mode"),
]


class DistanceSweepConfig(Section):
    """A desired distance that moves from ``distance_m`` to ``to_m`` (e.g. a dolly zoom)."""

    to_m: PositiveReal
    """Distance at the end of the sweep, metres."""
    duration_s: PositiveReal
    """How long the sweep takes, seconds."""
    start_after_s: NonNegativeReal = 0.0
    """When it starts, seconds after the sequence starts."""


class TargetShotConfig(Section):
    """What a sequence asks of one target (the table's key is the target's id)."""

    presets: tuple[StrictStr, ...] = ()
    """Canonical shots to start from, e.g. ["cowboy", "rule_of_thirds_right", "high_angle"]."""
    composition: dict[Identifier, tuple[Normalised, Normalised]] = Field(default_factory=dict)
    """Body point -> [x, y] image position, normalised 0..1 from the top-left corner."""
    distance_m: PositiveReal | None = None
    """Desired distance from the camera to the target, metres (the paper's d*)."""
    distance_sweep: DistanceSweepConfig | None = None
    """Move the desired distance over time (needs distance_m to start from)."""
    relative_yaw_rad: Yaw | None = None
    """Viewing direction relative to the target's heading, rad (pi: front, -pi/2: its right)."""
    relative_pitch_rad: Pitch | None = None
    """Camera pitch, rad, positive up (paper seq. 2: -0.3)."""
    relative_roll_rad: Roll | None = None
    """Camera roll about the optical axis, rad (0 keeps the horizon level)."""
    image_weight: Weight | None = None
    """Weight of each framed point, w_im; default: shots.default_weights.image_weight."""
    rotation_weight: Weight | None = None
    """Weight of the relative rotation, w_R; default: shots.default_weights.rotation_weight."""
    distance_weight: Weight | None = None
    """Weight of the distance, w_d; default: shots.default_weights.distance_weight."""


class SequenceConfig(Section):
    """One sequence of the timeline."""

    name: StrictStr = Field(min_length=1, max_length=64)
    """A name for logs, status and plots."""
    # Capped at 1e6 s (11 days): beyond that, float sums of starts and durations stop
    # being exact and a sequence could collapse to nothing.
    start_s: Annotated[NonNegativeReal, Field(le=1e6)] | None = None
    """Script time the sequence starts, seconds; default: when the previous one ends."""
    duration_s: Annotated[PositiveReal, Field(le=1e6)] | None = None
    """How long it lasts, seconds; omitted: until the next sequence (or forever if last)."""
    blend_s: NonNegativeReal | None = None
    """Blend from the previous sequence over this long, seconds; default: shots.blend_s
    (the first sequence has nothing to blend from)."""
    focus: FocusConfig | None = None
    """The depth-of-field objective; omitted: focus is not controlled."""
    targets: dict[Identifier, TargetShotConfig] = Field(default_factory=dict)
    """Per target id: composition, distance and viewing angle."""


class ShotsConfig(Section):
    """The shot script: sequences in time order, contiguous from 0 s."""

    name: StrictStr = ""
    """A name for the script, for logs."""
    blend_s: NonNegativeReal = Field(2.0, le=60.0)
    """Default blend time between consecutive sequences, seconds."""
    default_weights: WeightsConfig = Field(default_factory=WeightsConfig)
    """Weights of terms a sequence sets without a weight (the paper's Table I units row)."""
    sequences: tuple[SequenceConfig, ...] = Field(min_length=1)
    """The sequences, in time order."""
