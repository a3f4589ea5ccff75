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
import multiprocessing.connection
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

from cinepilot.control.fallback import continue_plan, hold_plan
from cinepilot.control.plan import FailureReason, Plan, SolveFailure
from cinepilot.control.references import HorizonReference
from cinepilot.control.settings import MpcSettings
from cinepilot.core import model
from cinepilot.core.camera import CameraModel
from cinepilot.core.geometry import FloatArray

#: How long before the next tick is due the idle child warms its solver up, seconds.
WARM_UP_LEAD_S = 0.03


class SolverProcessError(RuntimeError):
    """The solver process could not be started or did not build its problem."""


@dataclass(frozen=True)
class _Spec:
    settings: MpcSettings
    camera: CameraModel
    pinned_lens: Any  # PinnedLens | None (kept Any: the child imports mpc, not the parent)
    cache_dir: Path | None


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
    last_request: float | None = None
    last_solve_s = 0.0
    while True:
        if last_request is not None:
            # Idle until just before the next tick is due, then repeat the last solve
            # (CineMpc.warm_up): measured on the daemon's own problems, a solve after
            # 0.28 s of sleep takes p50 6.5 / p99 11.8 ms, with this 5.0 / 7.9 ms, back
            # to back 3.5 / 4.9 ms. A request that comes early is served at once.
            wait = last_request + spec.settings.dt_s - WARM_UP_LEAD_S - time.monotonic()
            try:
                due = wait <= 0.0 or conn.poll(wait)
            except (EOFError, OSError):
                return
            # Only a call that ends well before the tick (a long cold solve repeated
            # would delay the very solve it warms up for).
            if not due and last_solve_s < 0.5 * WARM_UP_LEAD_S:
                mpc.warm_up()
        try:
            req = conn.recv()
        except (EOFError, OSError):
            return
        if req is None:
            return
        last_request = time.monotonic()
        result = mpc.solve(
            req.state,
            req.reference,
            req.now_s,
            req.warm_start,
            home_ned_m=req.home_ned_m,
            time_budget_s=req.time_budget_s,
        )
        last_solve_s = time.monotonic() - last_request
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
    ) -> None:
        #: Settings of the problem; ``time_budget_s`` is read at every solve (it may be
        #: changed at run time), the rest were fixed when the child built the problem.
        self.settings = settings
        self._spec = _Spec(settings, camera, pinned_lens, cache_dir)
        self._progress = progress
        self._proc: subprocess.Popen[bytes] | None = None
        self._conn: multiprocessing.connection.Connection | None = None
        self._busy = False
        self._restart: asyncio.Task[None] | None = None
        self.code_status = "not started"
        self.restarts = 0
        #: Request -> reply times of the last solves, seconds (the solve plus the pipe).
        self.round_trip_s: deque[float] = deque(maxlen=500)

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
        t0 = time.perf_counter()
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
        self.round_trip_s.append(time.perf_counter() - t0)
        if not isinstance(result, (Plan, SolveFailure)):
            return self._failure(state, now_s, warm_start, f"unexpected reply {type(result)}")
        return result

    def _failure(
        self, state: FloatArray, now_s: float, previous: Plan | None, message: str
    ) -> SolveFailure:
        s = self.settings
        a_max = s.safety.plan_acceleration_box_m_s2
        x = np.asarray(state, dtype=float).reshape(-1)
        if previous is not None and now_s < previous.end_s:
            fallback = continue_plan(previous, now_s, s.horizon, a_max)
        elif x.shape == (model.NX,) and np.all(np.isfinite(x)):
            fallback = hold_plan(x, now_s, s.dt_s, s.horizon, a_max)
        elif previous is not None:
            fallback = hold_plan(previous.states[-1], now_s, s.dt_s, s.horizon, a_max)
        else:
            # No state and no plan: a zero plan is the only finite answer (as CineMpc).
            zeros = np.zeros((s.horizon + 1, model.NX))
            zeros[:, model.ROT] = np.eye(3).reshape(9)
            fallback = Plan(now_s, s.dt_s, zeros, np.zeros((s.horizon, model.NU)), kind="hold")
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
