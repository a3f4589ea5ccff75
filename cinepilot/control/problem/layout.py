"""The parameter vector, derived from the declared blocks: the globals (the measured
state x_0 and home), then one block of every declared per-stage block for k = 1..N, in
declaration order. Offsets are computed here and nowhere else."""

from __future__ import annotations

from typing import Any

import numpy as np

from cinepilot.control.problem.declare import Block, FillContext
from cinepilot.core import model
from cinepilot.core.geometry import FloatArray

#: The global parameters: the measured state (the initial rows) and home (the geofence
#: and the altitude band).
GLOBALS: tuple[tuple[str, int], ...] = (("x_init", model.NX), ("home", 3))


class ParameterLayout:
    """Offsets of the parameter vector of ``blocks`` over a horizon of ``n`` stages."""

    def __init__(self, blocks: tuple[Block, ...], n: int) -> None:
        names = [b.name for b in blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"parameter blocks declared twice: {names}")
        self.blocks = blocks
        self.n = n
        self._global: dict[str, tuple[int, int]] = {}
        at = 0
        for name, size in GLOBALS:
            self._global[name] = (at, size)
            at += size
        self.globals_size = at
        self._in_stage: dict[str, int] = {}
        at = 0
        for b in blocks:
            self._in_stage[b.name] = at
            at += b.width
        self.stage_size = at
        self.size = self.globals_size + n * self.stage_size

    def global_(self, p: Any, name: str) -> Any:
        """Global parameter ``name`` of ``p`` (symbolic or numeric)."""
        at, size = self._global[name]
        return p[at : at + size]

    def stage(self, k: int) -> int:
        """Offset of stage k's blocks (k = 1..N)."""
        return self.globals_size + (k - 1) * self.stage_size

    def offset(self, name: str, k: int, slot: int = 0) -> int:
        """Offset of slot ``slot`` of block ``name`` at stage k."""
        b = next(b for b in self.blocks if b.name == name)
        return self.stage(k) + self._in_stage[name] + slot * b.size

    def stage_blocks(self, p: Any, k: int) -> dict[str, Any]:
        """Every block of stage k, by name (slices of ``p``)."""
        o = self.stage(k)
        return {b.name: p[o + self._in_stage[b.name] : o + self._in_stage[b.name] + b.width]
                for b in self.blocks}  # fmt: skip

    def fill(self, ctx: FillContext) -> FloatArray:
        """The parameter vector of one tick: the globals, then every block's filler."""
        p = np.zeros(self.size)
        self.global_(p, "x_init")[:] = ctx.x0
        self.global_(p, "home")[:] = ctx.home_ned_m
        stages = p[self.globals_size :].reshape(self.n, self.stage_size)
        for b in self.blocks:
            o = self._in_stage[b.name]
            stages[:, o : o + b.width] = np.asarray(b.fill(ctx), dtype=float).reshape(self.n, -1)
        return p
