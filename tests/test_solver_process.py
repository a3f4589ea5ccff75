"""The MPC in its own process: the same plans as in process, failures that are safe."""

from __future__ import annotations

import asyncio
import math
import os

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
        # The child takes the priority it is given (a lower one: always permitted).
        mine = os.getpriority(os.PRIO_PROCESS, 0)
        sp = SolverProcess(settings, CAMERA, progress=lines.append, nice=mine + 1)
        await asyncio.get_running_loop().run_in_executor(None, sp.start)
        try:
            assert sp.code_status.startswith("compiled")
            assert sp.priority == f"nice {mine + 1}"
            assert sp._proc is not None
            assert os.getpriority(os.PRIO_PROCESS, sp._proc.pid) == mine + 1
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


def test_the_warm_up_is_timed_to_end_as_the_next_request_comes():
    from cinepilot.control.solver_process import (
        WARM_UP_MARGIN_S,
        WARM_UP_MAX_S,
        WarmUpSchedule,
    )

    s = WarmUpSchedule(dt_s=0.3)
    assert s.wait_s(0.0) is None  # nothing to repeat before the first request
    s.request(at=10.0, solve_s=0.004)
    # The first lead is the last solve's time: the warm-up repeats that solve.
    assert math.isclose(s.lead_s, 0.004 + WARM_UP_MARGIN_S)
    start = s.wait_s(10.004)
    assert start is not None and math.isclose(10.004 + start, 10.3 - 0.004 - WARM_UP_MARGIN_S)
    # Then the warm-ups' own times, smoothed: one slow warm-up moves the lead only part way.
    s.warmed_up(0.003, request_waiting=False)
    assert math.isclose(s.lead_s, 0.003 + WARM_UP_MARGIN_S)
    s.warmed_up(0.013, request_waiting=False)
    assert 0.003 + WARM_UP_MARGIN_S < s.lead_s < 0.013 + WARM_UP_MARGIN_S
    # However slow they were, the lead stays bounded (a request never waits long).
    for _ in range(20):
        s.warmed_up(1.0, request_waiting=False)
    assert math.isclose(s.lead_s, WARM_UP_MAX_S + WARM_UP_MARGIN_S)
    # No warm-up after a long solve: repeating it would delay the request it is for.
    s.request(at=10.3, solve_s=WARM_UP_MAX_S * 2)
    assert s.wait_s(10.35) is None
    s.request(at=10.6, solve_s=0.004)
    assert s.wait_s(10.61) is not None


def test_a_request_that_came_during_the_warm_up_keeps_the_tick_phase():
    from cinepilot.control.solver_process import WarmUpSchedule

    s = WarmUpSchedule(dt_s=0.3)
    s.request(at=10.0, solve_s=0.004)
    s.warmed_up(0.006, request_waiting=True)  # the request came early, and waited
    # Read only when the warm-up ended (10.301), it was due at 10.3: the next at 10.6.
    s.request(at=10.301, solve_s=0.004)
    start = s.wait_s(10.31)
    assert start is not None and math.isclose(10.31 + start, 10.6 - s.lead_s)
    # The phase is the earliest of the recent arrivals on the tick grid: a request that
    # came late (its snapshot and reference took longer) leaves it where it was, one that
    # came earlier moves it there.
    s.request(at=10.65, solve_s=0.004)
    start = s.wait_s(10.66)
    assert start is not None and math.isclose(10.66 + start, 10.9 - s.lead_s)
    s.request(at=10.895, solve_s=0.004)
    start = s.wait_s(10.9)
    assert start is not None and math.isclose(10.9 + start, 11.195 - s.lead_s)
    # No request at 11.195 (nothing to solve on the ground): no warm-up until one comes.
    start = s.wait_s(11.3)
    assert start is not None and start < 0.0


def _in_child(code: str) -> str:
    """``code`` run in a fresh interpreter (a priority set here would stay on pytest)."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    return done.stdout.strip()


def test_the_solver_process_takes_the_priority_it_is_given():
    out = _in_child(
        "import os\n"
        "from cinepilot.control.solver_process import set_priority\n"
        "start = os.getpriority(os.PRIO_PROCESS, 0)\n"
        "print(set_priority(None), '|', set_priority(start), '|', set_priority(start + 3),"
        " '|', os.getpriority(os.PRIO_PROCESS, 0) - start)\n"
    )
    kept, same, lowered, moved = (part.strip() for part in out.split("|"))
    assert kept == same and kept.startswith("nice ")
    # A higher nice value (a lower priority) is always permitted.
    assert lowered == f"nice {int(kept.split()[1]) + 3}" and moved == "3"


def test_a_priority_that_is_not_permitted_is_said_and_the_process_keeps_its_own():
    # Without CAP_SYS_NICE (root gives it up by becoming nobody) and RLIMIT_NICE at 0, a
    # process cannot lower its nice value.
    out = _in_child(
        "import os, resource\n"
        "from cinepilot.control.solver_process import set_priority\n"
        "resource.setrlimit(resource.RLIMIT_NICE, (0, 0))\n"
        "if os.geteuid() == 0:\n"
        "    os.setuid(65534)\n"
        "start = os.getpriority(os.PRIO_PROCESS, 0)\n"
        "print(set_priority(start - 5), '|', os.getpriority(os.PRIO_PROCESS, 0) - start)\n"
    )
    said, moved = (part.strip() for part in out.split("|"))
    assert "refused" in said and "CAP_SYS_NICE" in said and moved == "0"
