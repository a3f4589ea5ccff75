"""Named exceptions of the shot-script package."""

from __future__ import annotations


class ShotError(ValueError):
    """Base class: a shot script, preset or reference request that cannot be honoured."""


class ShotScriptError(ShotError):
    """A shot script whose timeline or objectives are inconsistent."""


class PresetError(ShotError):
    """An unknown preset, or presets that set the same quantity twice."""


class ShotReferenceError(ShotError):
    """Inputs to the reference function that do not describe the same horizon."""
