"""The MPC in its own process: the same plans as in process, failures that are safe."""

from __future__ import annotations

import asyncio

import numpy as np

from cinepilot.control.mpc import CineMpc
from cinepilot.control.plan import FailureReason, Plan, SolveFailure
from cinepilot.control.settings import MpcSettings
from cinepilot.control.solver_process import SolverProcess
from cinepilot.core.camera import CameraModel
from cinepilot.tools import bench

CAMERA = CameraModel()


def test_solver_process_plans_like_the_solver_and_survives_its_death():
    settings = MpcSettings()
    problems = bench.record_problems(settings.horizon, 6, seed=5)[:3]
    local = CineMpc(settings, CAMERA)

    async def body() -> None:
        lines: list[str] = []
        sp = SolverProcess(settings, CAMERA, progress=lines.append)
        await asyncio.get_running_loop().run_in_executor(None, sp.start)
        try:
            assert sp.code_status.startswith("compiled")
            plan_a = plan_b = None
            for pr in problems:
                a = await sp.solve(pr.state, pr.reference, pr.now_s, plan_a)
                b = local.solve(pr.state, pr.reference, pr.now_s, plan_b)
                assert isinstance(a, Plan) and isinstance(b, Plan)
                np.testing.assert_allclose(a.states, b.states, atol=1e-9)
                plan_a, plan_b = a, b
            # Budget changes reach the child at the next solve (the daemon's fault test).
            sp.settings = MpcSettings(time_budget_s=0.0)
            pr = problems[-1]
            starved = await sp.solve(pr.state, pr.reference, pr.now_s, plan_a)
            assert isinstance(starved, SolveFailure) and starved.reason is FailureReason.NO_TIME
            sp.settings = settings
            # The child dies: a safe fallback now, a new child after.
            assert sp._proc is not None
            sp._proc.kill()
            sp._proc.wait()
            lost = await sp.solve(pr.state, pr.reference, pr.now_s + 0.3, plan_a)
            assert isinstance(lost, SolveFailure) and lost.fallback.kind == "previous"
            assert np.all(np.isfinite(lost.fallback.states))
            assert sp._restart is not None
            await sp._restart
            again = await sp.solve(pr.state, pr.reference, pr.now_s + 0.3, plan_a)
            assert isinstance(again, Plan) and sp.restarts == 1
        finally:
            await sp.close()
        assert not sp.alive

    asyncio.run(body())
