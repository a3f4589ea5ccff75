"""What the estimator hands out: predicted targets (to the shot script and the MPC), and
its one error for questions it cannot answer."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cinepilot.core.geometry import FloatArray


@dataclass(frozen=True)
class TargetPrediction:
    """A target's predicted motion at given times (seconds, the caller's clock).

    Arrays have one row per time in ``times_s``. ``body_points_ned_m`` maps a body point
    name (e.g. "nose", "knees") to its predicted world positions (K x 3).
    """

    target_id: str
    times_s: FloatArray
    positions_ned_m: FloatArray
    velocities_ned_m_s: FloatArray
    heading_rad: FloatArray
    body_points_ned_m: dict[str, FloatArray] = field(default_factory=dict)
    position_std_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    stale: bool = False
    age_s: float = 0.0


class EstimationError(ValueError):
    """A filter was asked something it cannot answer (e.g. predict before any detection)."""
