"""The planner: an MPC tick every dt, solved in the solver process, its plan adopted.

The MPC never runs on the loop: it runs in its own process
(:class:`~cinepilot.control.solver_process.SolverProcess`), built off the loop in the
daemon's one-thread executor. Each tick takes the vehicle's snapshot, asks the
:class:`~cinepilot.daemon.controller.TickController` for the reference, solves, and has
the controller adopt the plan from when the solve finished (stamped with the snapshot's
time). The plan goes out on ``plan`` and into the flight log as a ``cinepilot/plan/1``.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from cinepilot.control.mpc import PinnedLens
from cinepilot.control.plan import Plan, SolveFailure
from cinepilot.control.settings import MpcSettings
from cinepilot.control.solver_process import SolverProcess, SolverProcessError
from cinepilot.core import model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray, camera_rpy
from cinepilot.daemon.controller import plan_lead_s
from cinepilot.daemon.host import DaemonError
from cinepilot.daemon.shared import FlightPart, Shared
from cinepilot.messages.plan import PlanMessage
from cinepilot.messages.status import CostTerms, SolveHealth
from cinepilot.recorder import channels as ch


def plan_message(plan: Plan, result: Plan | SolveFailure, waited_s: float) -> PlanMessage:
    """The ``cinepilot/plan/1`` message of the plan followed after a solve's ``result``."""
    stats = result.stats
    return PlanMessage(
        stamp_s=plan.stamp_s, dt_s=plan.dt_s, kind=plan.kind,
        position_ned_m=plan.states[:, model.P].tolist(),
        velocity_ned_m_s=plan.states[:, model.V].tolist(),
        camera_rpy_rad=[list(camera_rpy(s[model.ROT].reshape(3, 3))) for s in plan.states],
        focal_length_mm=plan.states[:, model.FOCAL].tolist(),
        focus_distance_m=plan.states[:, model.FOCUS].tolist(),
        f_number=plan.states[:, model.APERTURE].tolist(),
        solve_time_s=stats.solve_time_s if stats else None,
        solve_cpu_s=stats.cpu_time_s if stats else None,
        solve_wait_s=waited_s,
        success=not isinstance(result, SolveFailure),
    )  # fmt: skip


class Planner(FlightPart):
    """Owns the solver process and the MPC tick; reports the ``solve`` and ``costs``."""

    def __init__(self, shared: Shared, reject: Callable[[str], None], setpoint_hz: float) -> None:
        super().__init__(shared)
        self._reject = reject
        self.plan_lead_s = plan_lead_s(setpoint_hz)
        self.mpc: SolverProcess | None = None
        self.solve_ms: deque[float] = deque(maxlen=200)
        self.solve_failures = 0
        self.last_result: Plan | SolveFailure | None = None
        self.last_tick_s = -math.inf

    @property
    def dt_s(self) -> float:
        return self.controller.limits.dt_s

    async def start(
        self,
        camera: CameraModel,
        executor: ThreadPoolExecutor,
        baseline: bool,
        nice: int | None,
        progress: Callable[[str], None],
    ) -> None:
        """Build the solver process off the loop (loads its compiled code from the cache or
        compiles it the first time: seconds; said with its time)."""
        loop = asyncio.get_running_loop()
        settings: MpcSettings = self.controller.planning
        mpc = SolverProcess(settings, camera, pinned_lens=PinnedLens() if baseline else None,
                            progress=progress, nice=nice)  # fmt: skip
        t0 = time.perf_counter()
        try:
            await loop.run_in_executor(executor, mpc.start)
        except SolverProcessError as exc:
            raise DaemonError(str(exc)) from exc
        self.mpc = mpc
        self.host.event(
            "solver",
            f"ready in {time.perf_counter() - t0:.1f} s: {mpc.code_status}; {mpc.priority}",
        )

    async def close(self) -> None:
        if self.mpc is not None:
            await self.mpc.close()

    async def run(self, epoch: float) -> None:
        """An MPC tick every dt, ``plan_lead_s`` before a setpoint tick: a plan solved in
        less than that reaches the vehicle with that setpoint (on the stream's own phase
        every plan waited a whole stream period)."""
        loop = asyncio.get_running_loop()
        dt = self.dt_s
        next_t = epoch - self.plan_lead_s
        while True:
            next_t += dt
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            if loop.time() - next_t > dt:
                # Fell behind (a long solve): do not burst; keep the phase.
                next_t += dt * math.floor((loop.time() - next_t) / dt)
            snap = self.state.snapshot()
            # On the ground the altitude floor makes every plan infeasible: nothing to solve.
            if snap is None or self.mpc is None or not self.state.airborne():
                continue
            await self.tick(*snap)

    async def tick(self, x: FloatArray, t: float) -> None:
        mpc = self.mpc
        if mpc is None:
            return
        start = self.script.start_s
        try:
            ref = self.controller.reference(x, t, start if start is not None else t)
        except ValueError as exc:
            self._reject("reference")
            self.host.event("reference", str(exc)[:200])
            return
        asked = time.perf_counter()
        result = await mpc.solve(x, ref, t, self.controller.warm_start)
        # What the tick waited for: the solve, the pipe and any warm-up it came during.
        waited_s = time.perf_counter() - asked
        self.last_tick_s = self.host.now()
        self.last_result = result
        if result.stats is not None:
            self.solve_ms.append(result.stats.solve_time_s * 1e3)
        if isinstance(result, SolveFailure):
            self.solve_failures += 1
            self.counters[f"solve_{result.reason.value}"] += 1
        else:
            c = result.costs
            self.host.log(ch.COSTS, {"stamp_s": t, "dof": c.dof, "image": c.image,
                                     "pose": c.pose, "total": c.total})  # fmt: skip
        # The plan takes effect now, when its solve finished (stamped with the snapshot).
        plan = self.controller.adopt(result, self.host.now(), ref)
        body = plan_message(plan, result, waited_s).to_dict()
        del body["schema"]  # the bus adds it; the flight log's channel names it
        self.host.log(ch.PLAN, body)
        if self.host.bus is not None:
            self.host.bus.publish_plan(body)

    # ----------------------------------------------------------------------- health
    def alive(self, now_s: float) -> bool:
        """Whether the MPC ticked lately (the watchdog is fed from this, not a timer)."""
        return now_s - self.last_tick_s < 5.0 * self.dt_s + 1.0

    def health(self) -> SolveHealth:
        solves = list(self.solve_ms)
        return SolveHealth(
            last_ms=solves[-1] if solves else None,
            p99_ms=float(np.percentile(solves, 99)) if solves else None,
            failures=self.solve_failures,
        )

    def costs(self) -> CostTerms | None:
        result = self.last_result
        if not isinstance(result, Plan):
            return None
        c = result.costs
        return CostTerms(dof=c.dof, image=c.image, pose=c.pose, total=c.total)
