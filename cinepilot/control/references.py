"""What the MPC is asked to achieve at each step of its horizon.

The shot script (``cinepilot.shots``) turns the director's timeline and the predicted
targets into one :class:`StepReference` per predicted state x_1 .. x_N. Weights of zero
switch a term off. Pixels are image pixels (origin top-left, u right, v down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cinepilot.core.geometry import FloatArray


@dataclass(frozen=True)
class PointReference:
    """Where a body point of a target should appear in the image."""

    target_id: str
    point_name: str
    position_ned_m: FloatArray  # predicted world position of the point at this step
    desired_px: tuple[float, float]
    weight: float


@dataclass(frozen=True)
class TargetReference:
    """Relative-pose objective and safety data for one target at one step."""

    target_id: str
    position_ned_m: FloatArray  # predicted target position (distance is measured to it)
    desired_distance_m: float = 5.0
    distance_weight: float = 0.0
    #: Desired optical-to-NED camera orientation, ``R_t R*_dt^T`` of the paper's J_p.
    desired_camera_rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    rotation_weight: float = 0.0


@dataclass(frozen=True)
class FocusReference:
    """Desired near/far limits of sharpness, metres from the camera (far may be inf)."""

    near_m: float = 5.0
    far_m: float = math.inf
    near_weight: float = 0.0
    far_weight: float = 0.0


@dataclass(frozen=True)
class StepReference:
    targets: tuple[TargetReference, ...] = ()
    points: tuple[PointReference, ...] = ()
    focus: FocusReference = field(default_factory=FocusReference)


@dataclass(frozen=True)
class HorizonReference:
    """One :class:`StepReference` per predicted state x_1 .. x_N, and the shot's name."""

    steps: tuple[StepReference, ...]
    shot_name: str = ""
