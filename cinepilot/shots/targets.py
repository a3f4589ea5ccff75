"""What the shot script knows about a target's body: named points in the target's FRD frame.

A target's tracked position is its origin. Body points are offsets from it in the target's
FRD frame (x forward along its heading, y to its right, z down), metres. For people the
shipped configs put the origin on the ground between the feet, so the nose of a 1.8 m man
is about ``(0.1, 0.0, -1.65)``.

A target of kind ``"person"`` also has the standard points the presets frame (eyes,
chin, shoulders, ...), placed on its vertical axis at the anthropometric fractions of its
height below; explicitly configured points of the same name win. Objects only have the
points they configure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np

from cinepilot.core.geometry import FloatArray
from cinepilot.shots.errors import ShotError

TargetKind = Literal["person", "object"]

#: Height above the soles of the feet of standard body points, as a fraction of standing
#: height (adult averages of the Drillis & Contini segment table; nose interpolated).
HUMAN_POINT_HEIGHT_FRACTIONS: MappingProxyType[str, float] = MappingProxyType(
    {
        "head_top": 1.0,
        "eyes": 0.936,
        "nose": 0.91,
        "chin": 0.87,
        "shoulders": 0.818,
        "chest": 0.72,
        "waist": 0.60,
        "hips": 0.53,
        "knees": 0.285,
        "feet": 0.0,
    }
)


@dataclass(frozen=True)
class BodyPoint:
    """A named point of a target, as an offset in the target's FRD frame, metres."""

    name: str
    offset_frd_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not self.name:
            raise ShotError("a body point needs a name")
        if not all(math.isfinite(c) for c in self.offset_frd_m):
            raise ShotError(f"body point {self.name!r} has a non-finite offset {self.offset_frd_m}")


@dataclass(frozen=True)
class TargetGeometry:
    """A target's identity, standing height (metres) and the body points it can be framed by."""

    target_id: str
    height_m: float
    kind: TargetKind = "person"
    body_points: tuple[BodyPoint, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.height_m) and self.height_m > 0.0):
            raise ShotError(f"target {self.target_id!r}: height_m must be > 0, got {self.height_m}")
        names = [p.name for p in self.body_points]
        if len(set(names)) != len(names):
            raise ShotError(f"target {self.target_id!r}: body point names repeat: {names}")

    def _standard_offset(self, name: str) -> tuple[float, float, float] | None:
        if self.kind != "person" or name not in HUMAN_POINT_HEIGHT_FRACTIONS:
            return None
        return (0.0, 0.0, -HUMAN_POINT_HEIGHT_FRACTIONS[name] * self.height_m)

    def point_names(self) -> tuple[str, ...]:
        """Every point name this target can be framed by: configured ones first."""
        names = [p.name for p in self.body_points]
        if self.kind == "person":
            names += [n for n in HUMAN_POINT_HEIGHT_FRACTIONS if n not in names]
        return tuple(names)

    def has_point(self, name: str) -> bool:
        return any(p.name == name for p in self.body_points) or (
            self._standard_offset(name) is not None
        )

    def offset_frd_m(self, name: str) -> FloatArray:
        """Offset of body point ``name`` from the target's origin, FRD, metres."""
        for point in self.body_points:
            if point.name == name:
                return np.asarray(point.offset_frd_m, dtype=float)
        standard = self._standard_offset(name)
        if standard is None:
            raise ShotError(
                f"target {self.target_id!r} has no body point {name!r}; "
                f"it has: {', '.join(self.point_names()) or 'none'}"
            )
        return np.asarray(standard, dtype=float)
