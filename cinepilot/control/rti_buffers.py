"""The real-time iteration's evaluation buffers: its compiled functions and HPIPM bound
once to fixed arrays, so that a step passes no array through Python's call machinery."""

from __future__ import annotations

import casadi as ca
import numpy as np
import numpy.typing as npt

from cinepilot.core.geometry import FloatArray


class Buffers:
    """The iteration's arrays, bound once to the compiled functions' and the QP's own
    argument and result memory (CasADi's ``Function.buffer``): a step passes no array
    through Python's call machinery (measured at N = 5: QP data and QP 0.41 ms a step
    against 0.71 ms through ``Function.__call__``, the same result to the last bit)."""

    def __init__(
        self,
        fn: ca.Function,
        qp: ca.Function,
        rollout: ca.Function,
        g_fn: ca.Function,
        input_qp: npt.NDArray[np.int64],
        input_w: npt.NDArray[np.int64],
    ) -> None:
        self._input_qp, self._input_w = input_qp, input_w
        nw = fn.sparsity_in(0).numel()
        nq = fn.sparsity_out(1).numel()  # the QP's variables: all but x_0's
        self.w = np.zeros(nw)
        self.p = np.zeros(fn.sparsity_in(1).numel())
        self.h = np.zeros(fn.sparsity_out(0).nnz())
        self.grad = np.zeros(nq)
        self.g_qp = np.zeros(fn.sparsity_out(2).numel())
        self.jg = np.zeros(fn.sparsity_out(3).nnz())
        self.lba = np.zeros(self.g_qp.shape)
        self.uba = np.zeros(self.g_qp.shape)
        self.lbx = np.zeros(nq)
        self.ubx = np.zeros(nq)
        self.dw = np.zeros(nq)
        self.stepped = np.zeros(nw)
        self.g = np.zeros(g_fn.sparsity_out(0).numel())
        self._fn = Bound(fn, [self.w, self.p], [self.h, self.grad, self.g_qp, self.jg])
        qp_in = {"h": self.h, "g": self.grad, "a": self.jg, "lba": self.lba, "uba": self.uba}
        qp_in |= {"lbx": self.lbx, "ubx": self.ubx}
        self._qp = Bound(
            qp,
            [qp_in.get(name) for name in qp.name_in()],
            [self.dw if name == "x" else None for name in qp.name_out()],
        )
        self._roll = Bound(rollout, [self.stepped], [self.w])
        self._g = Bound(g_fn, [self.w, self.p], [self.g])

    def qp_data(self) -> None:
        self._fn.run()

    def solve_qp(self) -> bool:
        """The QP at the current data into ``dw``: True where HPIPM says it succeeded."""
        self._qp.run()
        return bool(self._qp.buffer.stats().get("success", False))

    def roll_out(self) -> None:
        """``w``'s inputs stepped by ``dw``'s, the states rolled out from x_0 under them."""
        self.stepped[:] = self.w
        self.stepped[self._input_w] += self.dw[self._input_qp]
        self._roll.run()

    def constraints(self) -> None:
        self._g.run()


class Bound:
    """``fn``'s evaluation buffer over fixed arrays (each one the nonzeros of its argument
    or result; None: a zero argument or a discarded result, owned here). The pointers are
    set again before every evaluation: CasADi's conic (HPIPM) rewrites the buffer's result
    pointers when it runs, and from its second evaluation on left ``x`` unwritten (found
    here: the second QP of an iteration returned the first one's step)."""

    def __init__(
        self, fn: ca.Function, args: list[FloatArray | None], results: list[FloatArray | None]
    ) -> None:
        self.name = fn.name()
        self.buffer, self._run = fn.buffer()
        self._args = [_checked(fn.name_in(i), fn.sparsity_in(i), a) for i, a in enumerate(args)]
        self._results = [
            _checked(fn.name_out(i), fn.sparsity_out(i), r) for i, r in enumerate(results)
        ]

    def run(self) -> None:
        buf = self.buffer
        for i, arr in enumerate(self._args):
            buf.set_arg(i, memoryview(arr))  # type: ignore[arg-type, call-arg]
        for i, arr in enumerate(self._results):
            buf.set_res(i, memoryview(arr))  # type: ignore[arg-type, call-arg]
        self._run()


def _checked(name: str, sp: ca.Sparsity, arr: FloatArray | None) -> FloatArray:
    if arr is None:
        return np.zeros(sp.nnz())
    if arr.shape != (sp.nnz(),) or arr.dtype != np.float64 or not arr.flags.c_contiguous:
        raise ValueError(f"buffer for {name}: {arr.shape} {arr.dtype}, needs ({sp.nnz()},)")
    return arr


def within(
    w: FloatArray,
    g: FloatArray,
    lbw: FloatArray,
    ubw: FloatArray,
    lbg: FloatArray,
    ubg: FloatArray,
    tol: float,
) -> bool:
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(g))):
        return False
    return bool(
        np.all(w >= lbw - tol)
        and np.all(w <= ubw + tol)
        and np.all(g >= lbg - tol)
        and np.all(g <= ubg + tol)
    )
