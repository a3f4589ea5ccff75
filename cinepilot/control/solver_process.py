"""The MPC in its own process, so nothing else in the daemon slows a solve.

In one process the solver shares the GIL with the streamer, the Zenoh callbacks and the
link's reader: every time CasADi returns to Python (and it does, between calls and for
the arguments and results) it waits for them, and the daemon's solve tail was ten times
the bench's. Here the solver runs in a child process (a fresh interpreter started with
``python -m``: no inherited threads or sockets, and unlike multiprocessing's ``spawn``
no re-import of whatever ``__main__`` is) that builds :class:`CineMpc` once, loads the
compiled code from the cache, and
then answers one request at a time over a pipe: (state, reference, time, previous plan,
budget) in, ``Plan | SolveFailure`` out, pickled over a socket pair with
multiprocessing's framing. The event loop never blocks on it: the reply is read when the
socket is readable (``loop.add_reader``).

If the child dies, the solve in flight and every later one until it is back returns a
:class:`SolveFailure` whose fallback is the rest of the previous plan, then a hold (the
same fallback :meth:`CineMpc.solve` gives); a new child is started in the background.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import multiprocessing.connection
import os
import signal
import socket
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cinepilot.control.fallback import fallback_plan
from cinepilot.control.plan import FailureReason, Plan, SolveFailure
from cinepilot.control.references import HorizonReference
from cinepilot.control.settings import MpcSettings
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray

#: Slack between the end of the idle child's warm-up and the request it expects, seconds.
WARM_UP_MARGIN_S = 0.002
#: No warm-up after a solve longer than this, and no lead longer than this plus the
#: margin, seconds: a long cold solve repeated would delay the very request it is for.
WARM_UP_MAX_S = 0.015


class WarmUpSchedule:
    """When the idle child repeats its last solve (:meth:`CineMpc.warm_up`) so that it
    ends just as the next request comes.

    Requests come one tick (``dt_s``) apart. After any pause on this host, even 10 ms
    asleep or 50 ms of other work, a solve takes about twice its back-to-back time, and a
    warm-up helps only if nothing comes between it and the solve: measured on a mock
    flight's 140 recorded problems, interleaved in one process (p50 / p99 ms), back to
    back 2.43 / 3.29, after 0.3 s asleep 3.31 / 4.73, a warm-up ending 30 ms before the
    request 3.19 / 4.05, one ending 2 ms before 2.62 / 3.54. So the warm-up starts its own
    expected duration (the last warm-ups', smoothed) plus :data:`WARM_UP_MARGIN_S` before
    the next request can come: the daemon ticks on a fixed grid and sends each request
    after its snapshot and reference (a few ms, not always the same), so the earliest of
    the last :data:`PHASE_TICKS` arrivals, carried forward by whole ticks, is the grid's
    phase (due at the last arrival plus a tick, 39 of a mock flight's 94 requests came
    during the warm-up; due at the grid's phase, 15 of 92). A request that comes during
    it waits for it (at most its duration, a few ms; the daemon logs what each tick
    waited as ``/plan`` ``solve_wait_s``).

    Pure bookkeeping on the times it is given (no clock of its own)."""

    #: Weight of the newest warm-up in the expected duration.
    SMOOTHING = 0.3
    #: Arrivals the tick's phase is taken from.
    PHASE_TICKS = 8

    def __init__(self, dt_s: float) -> None:
        self.dt_s = dt_s
        self._arrivals: deque[float] = deque(maxlen=self.PHASE_TICKS)
        self._last_solve_s = 0.0
        self._expected_s: float | None = None
        self._waiting = False

    def request(self, at: float, solve_s: float) -> None:
        """A request was read at ``at`` and its solve took ``solve_s``. One that was read
        only after a warm-up came no later than it was due, and is taken as due (read
        late, it would put the tick's phase late by as much)."""
        if self._waiting and self._arrivals:
            at = min(at, self.next_due())
        self._waiting = False
        self._arrivals.append(at)
        self._last_solve_s = solve_s

    def next_due(self) -> float:
        """When the next request can come: the earliest recent arrival on the tick grid."""
        last = self._arrivals[-1]
        return min(
            a + (math.floor((last - a) / self.dt_s + 0.5) + 1) * self.dt_s for a in self._arrivals
        )

    @property
    def lead_s(self) -> float:
        """How long before the next request is due the warm-up starts."""
        expected = self._last_solve_s if self._expected_s is None else self._expected_s
        return min(expected, WARM_UP_MAX_S) + WARM_UP_MARGIN_S

    def wait_s(self, now: float) -> float | None:
        """Seconds from ``now`` until the warm-up should start (<= 0: it is late, skip
        it), None: there is none to wait for (no request yet, or the last solve too
        long to repeat)."""
        if not self._arrivals or self._last_solve_s > WARM_UP_MAX_S:
            return None
        return self.next_due() - self.lead_s - now

    def warmed_up(self, took_s: float, request_waiting: bool) -> None:
        """A warm-up took ``took_s``; ``request_waiting``: a request came during it."""
        self._waiting = request_waiting
        if self._expected_s is None:
            self._expected_s = took_s
        else:
            self._expected_s += self.SMOOTHING * (took_s - self._expected_s)


class SolverProcessError(RuntimeError):
    """The solver process could not be started or did not build its problem."""


@dataclass(frozen=True)
class _Spec:
    settings: MpcSettings
    camera: CameraModel
    pinned_lens: Any  # PinnedLens | None (kept Any: the child imports mpc, not the parent)
    cache_dir: Path | None
    #: The child's nice value (None: the inherited one), see :func:`set_priority`.
    nice: int | None = None


def set_priority(nice: int | None) -> str:
    """Give this process the nice value ``nice`` (None: keep the inherited one); what
    it runs at, said in words. A lower value than the inherited one needs CAP_SYS_NICE or
    RLIMIT_NICE: where it is refused the process keeps its priority and the words say so.

    Why: where the CPU is contended the solve's tail is its wait for a CPU, not its
    work. The daemon's recorded problems at its pace, beside two busy processes on this
    2-core machine: at nice 0 p50 2.7-3.1 / p99 8.9 ms, at -5 1.7-1.8 / 4.0-5.0 ms.
    bench --daemon on PX4 SITL (the firmware and SIH take a core), two pairs of runs: at
    nice 0 solve p99 6.8 and 4.0 ms wall for 4.0 and 3.4 ms of CPU time, at -5 4.1 and
    4.6 ms for 3.6 and 3.5 (the second pair barely contended), setpoint jitter p99 the
    same (3.2-4.1 ms); SCHED_FIFO, tried, made it 9.0 ms: the solver then preempted the
    daemon's own stream."""
    before = os.getpriority(os.PRIO_PROCESS, 0)
    if nice is None or nice == before:
        return f"nice {before}"
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except OSError as exc:
        return (
            f"nice {before}: nice {nice} refused ({exc.strerror}; it needs CAP_SYS_NICE or "
            "RLIMIT_NICE, e.g. the unit's Nice=)"
        )
    return f"nice {os.getpriority(os.PRIO_PROCESS, 0)}"


@dataclass(frozen=True)
class _Request:
    state: FloatArray
    reference: HorizonReference
    now_s: float
    warm_start: Plan | None
    home_ned_m: FloatArray | None
    time_budget_s: float


def _child(conn: multiprocessing.connection.Connection, spec: _Spec) -> None:
    """The child's whole life: build, say ready, answer requests until told or orphaned."""
    # The parent owns shutdown (SIGINT from a terminal, SIGTERM from systemd reach the
    # whole group): the child ends when the parent says so or its pipe closes.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    from cinepilot.control.mpc import CineMpc

    conn.send(("priority", set_priority(spec.nice)))
    try:
        mpc = CineMpc(
            spec.settings,
            spec.camera,
            pinned_lens=spec.pinned_lens,
            cache_dir=spec.cache_dir,
            progress=lambda line: conn.send(("progress", line)),
            compile_rescue=True,
        )
    except Exception as exc:  # anything the build raises is reported, not lost
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", mpc.code_status))
    from cinepilot.control.problems import ProblemRecorder

    recorder = ProblemRecorder.from_environment(spec.settings)
    schedule = WarmUpSchedule(spec.settings.dt_s)
    while True:
        # Idle until the warm-up is due (WarmUpSchedule), repeat the last solve, then wait
        # for the request. A request that comes early is served at once.
        wait = schedule.wait_s(time.monotonic())
        if wait is not None:
            try:
                due = wait <= 0.0 or conn.poll(wait)
                if not due:
                    t = time.monotonic()
                    mpc.warm_up()
                    schedule.warmed_up(time.monotonic() - t, conn.poll(0.0))
            except (EOFError, OSError):
                return
        try:
            req = conn.recv()
        except (EOFError, OSError):
            return
        if req is None:
            return
        arrived = time.monotonic()
        result = mpc.solve(
            req.state,
            req.reference,
            req.now_s,
            req.warm_start,
            home_ned_m=req.home_ned_m,
            time_budget_s=req.time_budget_s,
        )
        schedule.request(arrived, time.monotonic() - arrived)
        try:
            conn.send(result)
        except (BrokenPipeError, OSError):
            return
        if recorder is not None:
            # After the reply: recording never delays a plan, and a full disk never
            # stops the solver.
            with contextlib.suppress(OSError):
                recorder.observe(req.state, req.reference, req.now_s, req.warm_start, result)


class SolverProcess:
    """A :class:`CineMpc` in a child process; ``await solve(...)`` from the event loop."""

    def __init__(
        self,
        settings: MpcSettings,
        camera: CameraModel,
        pinned_lens: Any = None,
        cache_dir: Path | None = None,
        progress: Callable[[str], object] | None = None,
        nice: int | None = None,
    ) -> None:
        #: Settings of the problem; ``time_budget_s`` is read at every solve (it may be
        #: changed at run time), the rest were fixed when the child built the problem.
        self.settings = settings
        self._spec = _Spec(settings, camera, pinned_lens, cache_dir, nice)
        self._progress = progress
        self._proc: subprocess.Popen[bytes] | None = None
        self._conn: multiprocessing.connection.Connection | None = None
        self._busy = False
        self._restart: asyncio.Task[None] | None = None
        self.code_status = "not started"
        #: What the child runs at (set_priority's words), once started.
        self.priority = "not started"
        self.restarts = 0

    @property
    def horizon(self) -> int:
        return self.settings.horizon

    # ------------------------------------------------------------------ process lifetime
    def start(self) -> None:
        """Start the child and wait (blocking: call it off the loop) until it has built
        the problem. Raises :class:`SolverProcessError` if it could not."""
        ours, theirs = socket.socketpair()
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", __name__, str(theirs.fileno())],
                pass_fds=[theirs.fileno()],
                stdin=subprocess.DEVNULL,
            )
        except OSError as exc:
            ours.close()
            raise SolverProcessError(f"cannot start the solver process: {exc}") from exc
        finally:
            theirs.close()
        parent = multiprocessing.connection.Connection(ours.detach())
        parent.send(self._spec)
        while True:
            try:
                kind, text = parent.recv()
            except (EOFError, OSError) as exc:
                parent.close()
                code = proc.wait()
                raise SolverProcessError(
                    f"solver process exited while building (code {code})"
                ) from exc
            if kind == "progress":
                if self._progress is not None:
                    self._progress(text)
            elif kind == "priority":
                self.priority = text
            elif kind == "ready":
                self.code_status = text
                break
            else:
                parent.close()
                proc.wait()
                raise SolverProcessError(f"solver process: {text}")
        self._proc, self._conn = proc, parent

    @property
    def alive(self) -> bool:
        return self._conn is not None and self._proc is not None and self._proc.poll() is None

    async def close(self) -> None:
        """Tell the child to stop and wait for it (at most ~2 s, then kill it)."""
        if self._restart is not None:
            self._restart.cancel()
            with contextlib.suppress(asyncio.CancelledError, SolverProcessError):
                await self._restart
            self._restart = None
        conn, proc = self._conn, self._proc
        self._conn = self._proc = None
        if conn is not None:
            with contextlib.suppress(OSError, ValueError):
                conn.send(None)
            conn.close()
        if proc is not None:
            loop = asyncio.get_running_loop()
            try:
                await loop.run_in_executor(None, proc.wait, 2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                await loop.run_in_executor(None, proc.wait)

    def _lost(self) -> None:
        """The child died: drop it and start another in the background."""
        conn, proc = self._conn, self._proc
        self._conn = self._proc = None
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.close()
        if self._restart is None or self._restart.done():
            # Owned: close() cancels it.
            self._restart = asyncio.get_running_loop().create_task(self._restart_child(proc))

    async def _restart_child(self, dead: subprocess.Popen[bytes] | None) -> None:
        loop = asyncio.get_running_loop()
        if dead is not None:
            if dead.poll() is None:
                dead.kill()
            await loop.run_in_executor(None, dead.wait)
        self.restarts += 1
        await loop.run_in_executor(None, self.start)

    # ----------------------------------------------------------------------------- solve
    async def solve(
        self,
        state: FloatArray,
        reference: HorizonReference,
        now_s: float,
        warm_start: Plan | None = None,
        home_ned_m: FloatArray | None = None,
    ) -> Plan | SolveFailure:
        """:meth:`CineMpc.solve` in the child. Never raises; one solve at a time."""
        conn = self._conn
        if conn is None or not self.alive or self._busy:
            if conn is not None and not self.alive:
                self._lost()
            why = "solver process busy" if self._busy else "solver process not running"
            return self._failure(state, now_s, warm_start, why)
        request = _Request(
            np.asarray(state, dtype=float),
            reference,
            now_s,
            warm_start,
            None if home_ned_m is None else np.asarray(home_ned_m, dtype=float),
            self.settings.time_budget_s,
        )
        loop = asyncio.get_running_loop()
        reply: asyncio.Future[Any] = loop.create_future()

        def readable() -> None:
            loop.remove_reader(conn.fileno())
            if reply.done():
                return
            try:
                reply.set_result(conn.recv())
            except (EOFError, OSError) as exc:
                reply.set_exception(exc)

        self._busy = True
        try:
            conn.send(request)
            loop.add_reader(conn.fileno(), readable)
            result = await reply
        except (EOFError, OSError, ValueError) as exc:
            self._lost()
            return self._failure(state, now_s, warm_start, f"solver process lost: {exc}")
        finally:
            with contextlib.suppress(ValueError, OSError):
                loop.remove_reader(conn.fileno())
            self._busy = False
        if not isinstance(result, (Plan, SolveFailure)):
            return self._failure(state, now_s, warm_start, f"unexpected reply {type(result)}")
        return result

    def _failure(
        self, state: FloatArray, now_s: float, previous: Plan | None, message: str
    ) -> SolveFailure:
        s = self.settings
        box = s.safety.plan_acceleration_box_m_s2
        fallback = fallback_plan(state, now_s, previous, s.dt_s, s.horizon, box)
        return SolveFailure(FailureReason.SOLVER_ERROR, message, fallback)


def _main(argv: list[str]) -> int:
    conn = multiprocessing.connection.Connection(int(argv[1]))
    try:
        spec = conn.recv()
    except (EOFError, OSError):
        return 1
    _child(conn, spec)
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv))
