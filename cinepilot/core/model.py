"""The one dynamics model (paper eqs. 3 and 6), shared by the MPC, simulator and filter.

State x (18): drone position p (NED, m), velocity v (NED, m/s), camera orientation R
(optical-to-NED, 9 entries row-major), focal length f (mm), focus distance F (m),
aperture A (f-number).
Input u (9): acceleration a (NED, m/s^2), camera angular velocity Omega (optical frame,
rad/s), and the lens rates (mm/s, m/s, 1/s).

Discretisation over one step of ``dt`` with the input held constant: exact for the
double integrator and the lens, and ``R+ = R exp([Omega dt]x)`` on SO(3) (SPEC: never
by adding Euler angles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from cinepilot.core import backend as B
from cinepilot.core.geometry import FloatArray, nearest_rotation, so3_exp

NX = 18
NU = 9

# State slices.
P = slice(0, 3)
V = slice(3, 6)
ROT = slice(6, 15)
FOCAL = 15
FOCUS = 16
APERTURE = 17
LENS = slice(15, 18)
# Input slices.
ACC = slice(0, 3)
OMEGA = slice(3, 6)
LENS_RATES = slice(6, 9)

STATE_NAMES = (
    "north_m", "east_m", "down_m",
    "v_north_m_s", "v_east_m_s", "v_down_m_s",
    "r00", "r01", "r02", "r10", "r11", "r12", "r20", "r21", "r22",
    "focal_length_mm", "focus_distance_m", "f_number",
)  # fmt: skip
INPUT_NAMES = (
    "a_north_m_s2", "a_east_m_s2", "a_down_m_s2",
    "omega_x_rad_s", "omega_y_rad_s", "omega_z_rad_s",
    "focal_rate_mm_s", "focus_rate_m_s", "f_number_rate_1_s",
)  # fmt: skip

#: The horizontal acceleration's norm bound as linear constraints, exact in every QP: a
#: regular polygon of this many faces inscribed in the circle of the bound, its faces
#: normal to the angles j * 2 pi / HORIZONTAL_FACES. The two axis-aligned pairs are the
#: input's own bounds, the others are rows (HORIZONTAL_ACCELERATION_DIRECTIONS). 16: never
#: over the norm, within 1.9 % of it in every direction (an octagon gives up 7.6 %).
HORIZONTAL_FACES = 16
#: (north, east) unit normals of the faces that are not axis-aligned, one per pair.
HORIZONTAL_ACCELERATION_DIRECTIONS: FloatArray = np.array(
    [
        (math.cos(t), math.sin(t))
        for j in range(1, HORIZONTAL_FACES // 2)
        if j != HORIZONTAL_FACES // 4
        for t in [2.0 * math.pi * j / HORIZONTAL_FACES]
    ]
)


def horizontal_face_m_s2(max_horizontal_m_s2: float) -> float:
    """Distance of the polygon's faces from zero: each axis's bound and each row's."""
    return max_horizontal_m_s2 * math.cos(math.pi / HORIZONTAL_FACES)


def rotation_of(x: Any) -> Any:
    """The 3x3 camera orientation held in a state vector (numeric or symbolic)."""
    e = [x[6 + i] for i in range(9)]
    return B.matrix3([e[0:3], e[3:6], e[6:9]])


def _flatten_rotation(r: Any) -> list[Any]:
    return [r[i, j] for i in range(3) for j in range(3)]


def step(x: Any, u: Any, dt_s: float) -> Any:
    """One step of the discrete dynamics ``x+ = g(x, u)`` (numbers or CasADi symbols)."""
    if not B.is_symbolic(x, u):
        x = np.asarray(x, dtype=float).reshape(NX)
        u = np.asarray(u, dtype=float).reshape(NU)
    p = [x[i] for i in range(3)]
    v = [x[3 + i] for i in range(3)]
    a = [u[i] for i in range(3)]
    omega = B.vector([u[3] * dt_s, u[4] * dt_s, u[5] * dt_s])
    r_next = rotation_of(x) @ so3_exp(omega)
    p_next = [p[i] + v[i] * dt_s + 0.5 * a[i] * dt_s * dt_s for i in range(3)]
    v_next = [v[i] + a[i] * dt_s for i in range(3)]
    lens_next = [x[15 + i] + u[6 + i] * dt_s for i in range(3)]
    out = p_next + v_next + _flatten_rotation(r_next) + lens_next
    return ca.vertcat(*out) if B.is_symbolic(x, u) else np.array(out, dtype=float)


def symbolic_step(dt_s: float) -> ca.Function:
    """``g(x, u)`` as a CasADi function (SX, expanded), for the MPC."""
    x = ca.SX.sym("x", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("g", [x, u], [step(x, u, dt_s)], ["x", "u"], ["x_next"])


@dataclass(frozen=True)
class DroneState:
    """The MPC state in named, unit-bearing fields (NED world, optical camera frame)."""

    position_ned_m: FloatArray
    velocity_ned_m_s: FloatArray
    camera_rotation: FloatArray  # optical-to-NED
    focal_length_mm: float
    focus_distance_m: float
    f_number: float

    def to_vector(self) -> FloatArray:
        return np.concatenate(
            [
                np.asarray(self.position_ned_m, dtype=float).reshape(3),
                np.asarray(self.velocity_ned_m_s, dtype=float).reshape(3),
                np.asarray(self.camera_rotation, dtype=float).reshape(9),
                [self.focal_length_mm, self.focus_distance_m, self.f_number],
            ]
        )

    @staticmethod
    def from_vector(x: Any) -> DroneState:
        a = np.asarray(x, dtype=float).reshape(NX)
        return DroneState(
            position_ned_m=a[P].copy(),
            velocity_ned_m_s=a[V].copy(),
            camera_rotation=a[ROT].reshape(3, 3).copy(),
            focal_length_mm=float(a[FOCAL]),
            focus_distance_m=float(a[FOCUS]),
            f_number=float(a[APERTURE]),
        )

    def is_finite(self) -> bool:
        return bool(np.all(np.isfinite(self.to_vector())))


def renormalise(x: Any) -> FloatArray:
    """A numeric state with its rotation block projected back onto SO(3)."""
    a = np.array(x, dtype=float).reshape(NX)
    a[ROT] = nearest_rotation(a[ROT].reshape(3, 3)).reshape(9)
    return a
