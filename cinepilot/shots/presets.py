"""Canonical shots as presets: each a documented expansion into composition, distance and angle.

A sequence lists presets per target, e.g. ``presets = ["cowboy", "rule_of_thirds_right",
"high_angle"]`` for the woman. Each preset sets some of: the vertical image positions
of body points (a shot *size*), the horizontal position of all of them (a *placement*),
the desired distance d*, the relative yaw (the *side* the camera films from) and the
camera pitch (the *vertical angle*). Presets compose when they set different quantities;
two presets that set the same quantity are an error (say which one you mean). Explicit
values in the sequence override any preset. Points without a placement are centred
(x = 0.5).

Image coordinates are normalised: x from the left edge, y from the top edge, 0..1.
Yaw is relative to the target's heading (pi: the camera faces the target's face; -pi/2:
from the target's right, the paper's seq. 2). Pitch is the camera's, positive up.
Distances are metres from the camera to the target's origin. "–" means "not set".

Sizes frame two body points, so they fix the target's size in the image and the MPC
chooses focal length and distance together; the d* of each size is a distance at which
the default lens (20–300 mm on the 23.76 mm Table II sensor) can frame an adult of
1.5–2.0 m that way (``tests/test_presets.py`` checks it).

| preset | image points (name y) | x | d* (m) | yaw (rad) | pitch (rad) |
| --- | --- | --- | --- | --- | --- |
| extreme_close_up | eyes 0.4, chin 0.75 | – | 3 | – | – |
| close_up | eyes 1/3, shoulders 0.85 | – | 4 | – | – |
| medium | eyes 1/3, waist 0.9 | – | 5 | – | – |
| cowboy | nose 1/3, knees 2/3 | – | 6 | – | – |
| full | head_top 0.1, feet 0.9 | – | 8 | – | – |
| long | head_top 0.45, feet 0.8 | – | 15 | – | – |
| extreme_long | head_top 0.55, feet 0.7 | – | 30 | – | – |
| dolly_zoom_out | nose 0.3, knees 0.7 | – | 6 → 15 in 10 s | – | – |
| dolly_zoom_in | nose 0.3, knees 0.7 | – | 15 → 6 in 10 s | – | – |
| eye_level | – | – | – | – | 0 |
| high_angle | – | – | – | – | -0.3 |
| low_angle | – | – | – | – | 0.2 |
| birds_eye | – | – | – | – | -1.45 |
| front | – | – | – | π | – |
| profile_left | – | – | – | π/2 | – |
| profile_right | – | – | – | -π/2 | – |
| three_quarter_left | – | – | – | 3π/4 | – |
| three_quarter_right | – | – | – | -3π/4 | – |
| over_the_shoulder_left | – | 0.7 | – | 0.35 | – |
| over_the_shoulder_right | – | 0.3 | – | -0.35 | – |
| centered | – | 0.5 | – | – | – |
| rule_of_thirds_left | – | 1/3 | – | – | – |
| rule_of_thirds_right | – | 2/3 | – | – | – |

Notes on individual presets:

- cowboy: the paper's seq. 5 (nose on the upper third line, knees on the lower one).
- high_angle: the paper's seq. 2 pitch; low_angle is mild because the altitude floor
  keeps the camera above about 1 m; birds_eye stays inside the default gimbal pitch
  limit (-pi/2 + 0.05).
- profile_left shows the target's left side (the camera is on its left);
  three_quarter_left films from its front-left.
- over_the_shoulder_right puts the camera behind the target's right shoulder, so the
  target sits on the left of the frame looking into it; pair it with a size and frame
  the other target explicitly.
- dolly zoom (vertigo): two points keep their image positions, so their pixel spacing
  s = beta f h / d is fixed, while d*(t) sweeps (smoothstep). The MPC has no focal-length
  reference; holding s while d grows forces f to grow in proportion to d (about
  4.75 mm per metre for a 1.8 m adult: 28 mm at 6 m, 71 mm at 15 m). It also raises
  the distance weight to 50 so that d follows the sweep instead of the zoom doing all
  the work.
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Iterable
from dataclasses import dataclass, fields, replace
from types import MappingProxyType
from typing import Any

from cinepilot.shots.errors import PresetError
from cinepilot.shots.script import DistanceSweep

_THIRD = 1.0 / 3.0


@dataclass(frozen=True)
class PresetExpansion:
    """The quantities a preset (or a combination of presets) sets; ``None``/empty: unset."""

    #: (body point name, normalised y) pairs: the shot size.
    point_rows: tuple[tuple[str, float], ...] = ()
    #: Normalised x of every framed point: the placement.
    image_x: float | None = None
    distance_m: float | None = None
    distance_sweep: DistanceSweep | None = None
    relative_yaw_rad: float | None = None
    relative_pitch_rad: float | None = None
    #: A distance weight the preset needs to work (only the dolly zoom sets one).
    distance_weight: float | None = None

    def set_quantities(self) -> tuple[str, ...]:
        """Names of the quantities this expansion sets."""
        return tuple(f.name for f in fields(self) if getattr(self, f.name) not in (None, ()))


#: Human-readable names of the quantities, for conflict messages.
QUANTITY_LABELS: MappingProxyType[str, str] = MappingProxyType(
    {
        "point_rows": "the shot size (image rows of body points)",
        "image_x": "the horizontal image position",
        "distance_m": "the distance",
        "distance_sweep": "the distance sweep",
        "relative_yaw_rad": "the side the camera films from (relative yaw)",
        "relative_pitch_rad": "the vertical angle (camera pitch)",
        "distance_weight": "the distance weight",
    }
)


@dataclass(frozen=True)
class ShotPreset:
    name: str
    description: str
    expansion: PresetExpansion


def _size(
    name: str, description: str, rows: tuple[tuple[str, float], ...], d_m: float
) -> ShotPreset:
    return ShotPreset(name, description, PresetExpansion(point_rows=rows, distance_m=d_m))


def _pitch(name: str, description: str, pitch_rad: float) -> ShotPreset:
    return ShotPreset(name, description, PresetExpansion(relative_pitch_rad=pitch_rad))


def _side(name: str, description: str, yaw_rad: float, x: float | None = None) -> ShotPreset:
    return ShotPreset(name, description, PresetExpansion(relative_yaw_rad=yaw_rad, image_x=x))


def _place(name: str, description: str, x: float) -> ShotPreset:
    return ShotPreset(name, description, PresetExpansion(image_x=x))


def _dolly(name: str, description: str, from_m: float, to_m: float) -> ShotPreset:
    return ShotPreset(
        name,
        description,
        PresetExpansion(
            point_rows=(("nose", 0.3), ("knees", 0.7)),
            distance_m=from_m,
            distance_sweep=DistanceSweep(to_m=to_m, duration_s=10.0),
            distance_weight=50.0,
        ),
    )


_ALL = (
    _size(
        "extreme_close_up", "eyes and mouth fill the frame", (("eyes", 0.4), ("chin", 0.75)), 3.0
    ),
    _size("close_up", "head and shoulders", (("eyes", _THIRD), ("shoulders", 0.85)), 4.0),
    _size("medium", "from the waist up", (("eyes", _THIRD), ("waist", 0.9)), 5.0),
    _size(
        "cowboy", "from mid-thigh up (paper seq. 5)", (("nose", _THIRD), ("knees", 2 * _THIRD)), 6.0
    ),
    _size("full", "the whole body, head to feet", (("head_top", 0.1), ("feet", 0.9)), 8.0),
    _size(
        "long",
        "the whole body small in its surroundings",
        (("head_top", 0.45), ("feet", 0.8)),
        15.0,
    ),
    _size("extreme_long", "a figure in a landscape", (("head_top", 0.55), ("feet", 0.7)), 30.0),
    _dolly("dolly_zoom_out", "vertigo: the drone backs away while the lens zooms in", 6.0, 15.0),
    _dolly("dolly_zoom_in", "vertigo: the drone closes in while the lens zooms out", 15.0, 6.0),
    _pitch("eye_level", "level camera", 0.0),
    _pitch("high_angle", "looking down on the target (paper seq. 2)", -0.3),
    _pitch("low_angle", "looking up at the target", 0.2),
    _pitch("birds_eye", "looking straight down", -1.45),
    _side("front", "facing the target", math.pi),
    _side("profile_left", "the target's left side", math.pi / 2),
    _side("profile_right", "the target's right side (paper seq. 2)", -math.pi / 2),
    _side("three_quarter_left", "from the target's front-left", 3 * math.pi / 4),
    _side("three_quarter_right", "from the target's front-right", -3 * math.pi / 4),
    _side("over_the_shoulder_left", "behind the target's left shoulder", 0.35, 0.7),
    _side("over_the_shoulder_right", "behind the target's right shoulder", -0.35, 0.3),
    _place("centered", "points on the vertical centre line", 0.5),
    _place("rule_of_thirds_left", "points on the left third line", _THIRD),
    _place("rule_of_thirds_right", "points on the right third line", 2 * _THIRD),
)

#: Every preset by name.
PRESETS: MappingProxyType[str, ShotPreset] = MappingProxyType({p.name: p for p in _ALL})


def preset(name: str) -> ShotPreset:
    """The preset called ``name``; :class:`PresetError` with a suggestion otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        close = difflib.get_close_matches(name, list(PRESETS), n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise PresetError(
            f"unknown preset {name!r}; {hint}known presets: {', '.join(PRESETS)}"
        ) from None


def expand_presets(names: Iterable[str]) -> PresetExpansion:
    """Combine presets; :class:`PresetError` if two of them set the same quantity."""
    merged: dict[str, Any] = {}
    set_by: dict[str, str] = {}
    for name in names:
        expansion = preset(name).expansion
        for quantity in expansion.set_quantities():
            if quantity in set_by:
                raise PresetError(
                    f"presets {set_by[quantity]!r} and {name!r} both set "
                    f"{QUANTITY_LABELS[quantity]}; keep one of them or set the value explicitly"
                )
            set_by[quantity] = name
            merged[quantity] = getattr(expansion, quantity)
    return replace(PresetExpansion(), **merged)
