"""The ``[[targets]]`` and ``[tracker]`` tables: who is filmed, and how they are tracked.

Body points are held to the tracker's own bound (a point farther from the target than
the tracker accepts would be rejected in flight), and the tracker's defaults are those of
:class:`~cinepilot.estimation.settings.TrackerSettings`.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, field_validator

from cinepilot.config.types import Identifier, PositiveReal, Real, Section
from cinepilot.estimation.settings import TrackerSettings
from cinepilot.shots.targets import BodyPoint, TargetGeometry

# Defaults come from the controller's and camera's own dataclasses: one source of truth.
_TRACKER = TrackerSettings()


class TargetConfig(Section):
    """A target the camera films (a person or an object)."""

    id: Identifier
    """The target's id, as perception publishes it on targets/<id>."""
    kind: Literal["person", "object"] = "person"
    """'person' also gets the standard body points (eyes, chin, shoulders, ...)."""
    height_m: PositiveReal = Field(default=1.75, le=50.0)
    """Standing height, metres (places the standard body points of a person)."""
    body_points_frd_m: dict[Identifier, tuple[Real, Real, Real]] = Field(default_factory=dict)
    """Point name -> [forward, right, down] offset from the tracked position, metres, in the
    target's frame (e.g. nose = [0.1, 0.0, -1.65] with the origin at the feet)."""

    @field_validator("body_points_frd_m")
    @classmethod
    def _near_body(
        cls, v: dict[str, tuple[float, float, float]]
    ) -> dict[str, tuple[float, float, float]]:
        # The tracker rejects body points farther than this, so the config must too.
        limit = _TRACKER.max_body_point_distance_m
        for name, offset in v.items():
            if math.dist(offset, (0.0, 0.0, 0.0)) > limit:
                raise ValueError(
                    f"point {name!r} is more than {limit:g} m from the target's origin"
                )
        return v

    def geometry(self) -> TargetGeometry:
        return TargetGeometry(
            target_id=self.id,
            height_m=self.height_m,
            kind=self.kind,
            body_points=tuple(BodyPoint(n, o) for n, o in self.body_points_frd_m.items()),
        )


class TrackerConfig(Section):
    """Target tracking: measurement noise and staleness (defaults: the tracker's own)."""

    position_std_m: PositiveReal = Field(default=_TRACKER.position_std_m, le=5.0)
    """Standard deviation of measured target positions, per axis, metres (paper: 0.04)."""
    heading_std_rad: PositiveReal = Field(default=_TRACKER.heading_std_rad, le=1.0)
    """Standard deviation of measured target headings, rad (paper: 0.01)."""
    tilt_std_rad: PositiveReal = Field(default=_TRACKER.tilt_std_rad, le=1.0)
    """Standard deviation of measured target roll and pitch, rad (paper: 0.01)."""
    stale_after_s: PositiveReal = Field(default=_TRACKER.stale_after_s, le=60.0)
    """A target without a fused detection for this long is stale, seconds: until then the
    controller coasts on the prediction, then it holds."""
