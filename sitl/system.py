"""The whole system in one process: mock vehicle, scene, lens and the daemon, on loopback.

Everything real and on loopback: the mock vehicle on a UDP socket, a Zenoh session for the
world connected to the daemon's own, the daemon unchanged. Faults are injected through
the mock's and the world's hooks; assertions read what reached the mock.
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import socket
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path

from cinepilot.adapters.zenoh_session import free_tcp_port, loopback_config, open_session
from cinepilot.config.loader import parse_config
from cinepilot.config.shipped import shipped_config_path
from cinepilot.daemon.engagement import Engagement
from cinepilot.daemon.service import Daemon, DaemonOptions
from cinepilot.messages.lens import LensState
from sitl.lens import LensSim
from sitl.lens_node import LensNode
from sitl.scene import Scene
from sitl.scene_node import SceneNode
from sitl.vehicle import Flavour, MockVehicle, VehicleConfig


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sim_config_text(udp_port: int, zenoh_port: int, autopilot: str = "ardupilot",
                    extra: Callable[[str], str] | None = None) -> str:  # fmt: skip
    text = shipped_config_path("sim").read_text()
    text = re.sub(r'(?m)^connection\s*=\s*"[^"]*"', f'connection = "udpin:127.0.0.1:{udp_port}"',
                  text, count=1)  # fmt: skip
    text = re.sub(r"(?m)^listen\s*=\s*\[[^\]]*\]", f'listen = ["tcp/127.0.0.1:{zenoh_port}"]',
                  text, count=1)  # fmt: skip
    text = re.sub(r'(?m)^autopilot\s*=\s*"[^"]*"', f'autopilot = "{autopilot}"', text, count=1)
    return extra(text) if extra else text


@dataclass
class System:
    daemon: Daemon
    vehicle: MockVehicle
    scene: Scene
    scene_node: SceneNode
    lens: LensSim
    lens_node: LensNode
    log_dir: Path
    session: object = None
    tasks: list[asyncio.Task[object]] = field(default_factory=list)

    async def wait(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> float:
        """Wait for ``predicate`` (polled at 20 Hz); returns the seconds it took."""
        t0 = time.monotonic()
        while not predicate():
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}; "
                                     f"daemon {self.daemon.decision}")  # fmt: skip
            await asyncio.sleep(0.05)
        return time.monotonic() - t0

    def state(self) -> Engagement:
        return self.daemon.decision.state

    def setpoints(self) -> int:
        return self.vehicle.state.counters.setpoints

    async def setpoints_over(self, seconds: float) -> int:
        before = self.setpoints()
        await asyncio.sleep(seconds)
        return self.setpoints() - before


#: How long a test may wait for the daemon's solver to be built: a first build compiles
#: its C code (10-25 s a library here, three libraries); the wait ends when it is ready.
SOLVER_BUILD_TIMEOUT_S = 600.0


@contextlib.asynccontextmanager
async def flying_system(
    tmp_path: Path,
    autopilot: str = "ardupilot",
    extra: Callable[[str], str] | None = None,
    options: dict[str, object] | None = None,
) -> AsyncIterator[System]:
    """A system that has taken off and engaged; torn down cleanly afterwards."""
    udp, zport = free_udp_port(), free_tcp_port()
    config = parse_config(sim_config_text(udp, zport, autopilot, extra))
    epoch = time.time()
    flavour = Flavour.PX4 if autopilot == "px4" else Flavour.ARDUPILOT
    vehicle = MockVehicle(VehicleConfig(flavour=flavour, gcs_port=udp))
    vehicle.start()
    daemon = Daemon(config, DaemonOptions(log_dir=tmp_path, epoch_s=epoch, autostart=True,
                                          **(options or {})))  # type: ignore[arg-type]  # fmt: skip

    def clock() -> float:
        return time.time() - epoch

    session = open_session(loopback_config(None, [zport]))
    scene = Scene("park", seed=3)
    scene_node = SceneNode(session, scene, prefix=config.key_prefix(), clock=clock)
    lens = LensSim(initial=LensState(clock(), 35.0, 5.0, 4.0))
    lens_node = LensNode(session, lens, prefix=config.key_prefix(), clock=clock)
    stop_world = asyncio.Event()
    system = System(daemon, vehicle, scene, scene_node, lens, lens_node, tmp_path, session)
    daemon_task = asyncio.create_task(daemon.run())
    system.tasks = [
        daemon_task,
        asyncio.create_task(scene_node.run(stop_world)),
        asyncio.create_task(lens_node.run(stop_world)),
    ]
    try:
        # The solver first: on a cold cache its code compiles at start (measured 40 s for
        # the three libraries on a loaded CI machine, which ate the engagement's 40 s).
        await system.wait(lambda: daemon.mpc is not None or daemon_task.done(),
                          SOLVER_BUILD_TIMEOUT_S, "the solver")  # fmt: skip
        await system.wait(lambda: system.state() is Engagement.ENGAGED, 40.0, "engagement")
        yield system
    finally:
        daemon.stop_event.set()
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(daemon_task, 15.0)
        stop_world.set()
        await asyncio.gather(*system.tasks[1:], return_exceptions=True)
        session.close()
        vehicle.stop()
