"""Safe plans when no fresh solution is available (SPEC section 4: solver fails or late).

"Fly the rest of the previous plan, then hold": the remainder of the last good plan is
replayed from the current time, and once it runs out the vehicle brakes to a stop within
its acceleration limit while the gimbal and the lens hold still.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from cinepilot.control.plan import Plan
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray

#: An acceleration limit: one number for every axis, or (north, east, down) per axis. The
#: horizontal one bounds the horizontal acceleration's norm (SafetyLimits).
AccelerationLimit = float | Sequence[float]


def braking_input(
    x: FloatArray, dt_s: float, max_acceleration_m_s2: AccelerationLimit
) -> FloatArray:
    """Input that brings the velocity towards zero as fast as the limit allows, along the
    velocity (a straight stop, its horizontal norm within the horizontal limit, its
    vertical part within the vertical one); no rotation, no lens motion."""
    box = np.broadcast_to(np.asarray(max_acceleration_m_s2, dtype=float), (3,))
    u = np.zeros(model.NU)
    a = -np.asarray(x[model.V], dtype=float) / dt_s
    horizontal = float(np.hypot(a[0], a[1]))
    if horizontal > box[0]:
        a[0:2] *= box[0] / horizontal
    a[2] = min(max(a[2], -box[2]), box[2])
    u[model.ACC] = a
    return u


def hold_plan(
    x: FloatArray,
    stamp_s: float,
    dt_s: float,
    horizon: int,
    max_acceleration_m_s2: AccelerationLimit,
) -> Plan:
    """Brake to a stop and hold; gimbal and lens keep their current state."""
    kept = np.zeros(horizon, dtype=bool)
    inputs = np.zeros((horizon, model.NU))
    return _rollout(x, stamp_s, dt_s, max_acceleration_m_s2, inputs, kept, "hold")


def shifted_inputs(
    previous: Plan, now_s: float, horizon: int
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """What :func:`continue_plan` flies at each of ``horizon`` steps from ``now_s``:
    ``(inputs, kept)``, the input of ``previous`` at that time where ``kept``, braking
    (from the state reached there, input zero here) where not. Nothing is kept where
    ``previous`` has no planned part left (a hold, or a fallback past its source)."""
    inputs = np.zeros((horizon, model.NU))
    kept = np.zeros(horizon, dtype=bool)
    source_end = previous.end_s if previous.kind == "mpc" else previous.source_end_s
    if source_end is None or now_s >= source_end or now_s >= previous.end_s:
        return inputs, kept
    t = now_s + previous.dt_s * np.arange(horizon)
    # Plan.step_index at every t.
    index = np.floor((t - previous.stamp_s) / previous.dt_s + 1e-9).astype(int)
    kept[:] = t < previous.end_s
    inputs[kept] = previous.inputs[np.clip(index[kept], 0, previous.horizon - 1)]
    return inputs, kept


def continue_plan(
    previous: Plan, now_s: float, horizon: int, max_acceleration_m_s2: AccelerationLimit
) -> Plan:
    """The rest of ``previous`` from ``now_s`` on, then braking: always ``horizon`` steps."""
    x_now, _ = previous.sample(now_s)
    inputs, kept = shifted_inputs(previous, now_s, horizon)
    if not kept.any():
        return hold_plan(x_now, now_s, previous.dt_s, horizon, max_acceleration_m_s2)
    plan = _rollout(x_now, now_s, previous.dt_s, max_acceleration_m_s2, inputs, kept, "previous")
    source_end = previous.end_s if previous.kind == "mpc" else previous.source_end_s
    return replace(plan, source_end_s=source_end)


def _rollout(
    x0: FloatArray,
    stamp_s: float,
    dt_s: float,
    max_acceleration_m_s2: AccelerationLimit,
    inputs: FloatArray,
    kept: npt.NDArray[np.bool_],
    kind: str,
) -> Plan:
    """From ``x0``: ``inputs`` where ``kept``, braking from the state reached elsewhere."""
    horizon = len(kept)
    states = np.zeros((horizon + 1, model.NX))
    flown = np.zeros((horizon, model.NU))
    x = model.renormalise(x0)
    states[0] = x
    for j in range(horizon):
        u = inputs[j].copy() if kept[j] else braking_input(x, dt_s, max_acceleration_m_s2)
        flown[j] = u
        x = model.step(x, u, dt_s)
        states[j + 1] = x
    return Plan(stamp_s=stamp_s, dt_s=dt_s, states=states, inputs=flown, kind=kind)
