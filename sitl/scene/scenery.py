"""The park's static objects, laid out once and kept clear of the people's paths."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cinepilot.core.geometry import FloatArray
from sitl.scene.paths import Vec3

Rgb = tuple[int, int, int]
#: Seed of the scenery layout: the park looks the same whatever the noise seed.
_LAYOUT_SEED = 20220523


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


_GREEN: Rgb = (46, 110, 50)
_DARK_GREEN: Rgb = (30, 80, 35)
_WOOD: Rgb = (120, 80, 45)
_STONE: Rgb = (150, 155, 165)
_IRON: Rgb = (50, 50, 55)
_BRICK: Rgb = (150, 70, 50)

#: Every object keeps this much ground between its footprint and any path [m].
PATH_CLEARANCE_M = 2.0


def park_objects(path_ne_m: FloatArray) -> tuple[SceneObject, ...]:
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
