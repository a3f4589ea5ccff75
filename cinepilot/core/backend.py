"""Dispatch of elementary functions between numpy (numbers) and CasADi (symbols).

The optics, camera and dynamics are written once and evaluated either on floats and
numpy arrays (simulator, filter, renderer, tests) or on CasADi expressions (the MPC).
Only the few functions whose spelling differs between the two go through here.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

Scalar = Any  # float, numpy scalar/array or a CasADi SX/MX/DM: the same code serves all.

_SYMBOLIC = (ca.SX, ca.MX, ca.DM)


def is_symbolic(*values: object) -> bool:
    """True when any value is a CasADi matrix (SX, MX or DM)."""
    return any(isinstance(v, _SYMBOLIC) for v in values)


def sqrt(x: Scalar) -> Scalar:
    return ca.sqrt(x) if is_symbolic(x) else np.sqrt(x)


def sin(x: Scalar) -> Scalar:
    return ca.sin(x) if is_symbolic(x) else np.sin(x)


def cos(x: Scalar) -> Scalar:
    return ca.cos(x) if is_symbolic(x) else np.cos(x)


def atan(x: Scalar) -> Scalar:
    return ca.atan(x) if is_symbolic(x) else np.arctan(x)


def fabs(x: Scalar) -> Scalar:
    return ca.fabs(x) if is_symbolic(x) else np.abs(x)


def matrix3(rows: list[list[Scalar]]) -> Any:
    """A 3x3 matrix from nested rows, numpy or CasADi depending on the entries."""
    flat = [e for row in rows for e in row]
    if is_symbolic(*flat):
        return ca.vertcat(*[ca.horzcat(*row) for row in rows])
    return np.array(rows, dtype=float)


def vector(entries: list[Scalar]) -> Any:
    """A column (CasADi) or 1-D array (numpy) from entries."""
    if is_symbolic(*entries):
        return ca.vertcat(*entries)
    return np.array(entries, dtype=float)


def eye3(like: object) -> Any:
    return ca.DM.eye(3) if is_symbolic(like) else np.eye(3)


def dot(a: Any, b: Any) -> Scalar:
    if is_symbolic(a, b):
        return ca.dot(a, b)
    return float(np.dot(np.ravel(a), np.ravel(b)))


def sum_squares(a: Any) -> Scalar:
    if is_symbolic(a):
        return ca.sumsqr(a)
    return float(np.sum(np.square(a)))


def if_else(condition: Any, if_true: Scalar, if_false: Scalar) -> Scalar:
    """``if_true`` where ``condition`` holds, else ``if_false`` (both evaluated)."""
    if is_symbolic(condition, if_true, if_false):
        return ca.if_else(condition, if_true, if_false)
    return np.where(condition, if_true, if_false)


def fmin(a: Scalar, b: Scalar) -> Scalar:
    return ca.fmin(a, b) if is_symbolic(a, b) else np.minimum(a, b)


def fmax(a: Scalar, b: Scalar) -> Scalar:
    return ca.fmax(a, b) if is_symbolic(a, b) else np.maximum(a, b)
