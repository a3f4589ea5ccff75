"""Safe plans when no fresh solution is available (SPEC section 4: solver fails or late).

"Fly the rest of the previous plan, then hold": the remainder of the last good plan is
replayed from the current time, and once it runs out the vehicle brakes to a stop within
its acceleration limit while the gimbal and the lens hold still.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from cinepilot.control.plan import Plan
from cinepilot.core import backend as B
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray

#: An acceleration limit: one number for every axis, or (north, east, down) per axis. The
#: horizontal one bounds the horizontal acceleration's norm (SafetyLimits).
AccelerationLimit = float | Sequence[float]


def braking_acceleration(velocity: Any, dt_s: float, box: Any) -> Any:
    """The braking law, written once for numbers and CasADi symbols: the acceleration
    that brings ``velocity`` (NED) to zero within one step ``dt_s`` where the limits allow,
    else along the velocity at the limit (a straight stop: the horizontal part's norm
    within ``box[0]``, the vertical part within ``box[2]``). The fallback's plans and the
    real-time iteration's compiled guess both brake by it."""
    a = -velocity / dt_s
    horizontal = B.sqrt(a[0] * a[0] + a[1] * a[1])
    scale = B.if_else(horizontal > box[0], box[0] / B.fmax(horizontal, 1e-300), 1.0)
    return B.vector([a[0] * scale, a[1] * scale, B.fmin(B.fmax(a[2], -box[2]), box[2])])


def braking_input(
    x: FloatArray, dt_s: float, max_acceleration_m_s2: AccelerationLimit
) -> FloatArray:
    """Input of :func:`braking_acceleration` from state ``x``; no rotation, no lens motion."""
    box = np.broadcast_to(np.asarray(max_acceleration_m_s2, dtype=float), (3,))
    u = np.zeros(model.NU)
    u[model.ACC] = braking_acceleration(np.asarray(x[model.V], dtype=float), dt_s, box)
    return u


def fallback_plan(
    state: FloatArray | None,
    now_s: float,
    previous: Plan | None,
    dt_s: float,
    horizon: int,
    max_acceleration_m_s2: AccelerationLimit,
) -> Plan:
    """The one fallback: the rest of ``previous`` from ``now_s`` (then braking) while it
    lasts, else braking to a hold from ``state``, else (no usable state: not a finite
    vector of the model's size) from the end of ``previous``. With neither, a zero plan
    is the only finite answer: a caller without any vehicle state must not be
    commanding (the daemon's state machine is passive without fresh state)."""
    x = None if state is None else np.asarray(state, dtype=float).reshape(-1)
    usable = x is not None and x.shape == (model.NX,) and bool(np.all(np.isfinite(x)))
    if previous is not None and now_s < previous.end_s:
        return continue_plan(previous, now_s, horizon, max_acceleration_m_s2)
    if usable and x is not None:
        return hold_plan(x, now_s, dt_s, horizon, max_acceleration_m_s2)
    if previous is not None:
        return hold_plan(previous.states[-1], now_s, dt_s, horizon, max_acceleration_m_s2)
    zeros = np.zeros((horizon + 1, model.NX))
    zeros[:, model.ROT] = np.eye(3).reshape(9)
    return Plan(now_s, dt_s, zeros, np.zeros((horizon, model.NU)), kind="hold")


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
