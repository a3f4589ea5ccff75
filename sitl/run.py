"""Process entry points of the simulated world: ``python -m sitl.run vehicle|world``.

``vehicle``: the mock autopilot on MAVLink/UDP (loopback). ``world``: the scene (tracks)
and the lens on Zenoh, connected to the daemon's loopback endpoint. Both stop on SIGTERM.
The world's clock is UNIX time minus ``--epoch-s``, the same clock the daemon runs on.

With ``--wait-for-action`` the people stand on their marks until a line ``action T`` on
standard input (T on that clock: when the daemon's shot script started), so that the
scene and the script line up however long the vehicle took to get ready; ``--inject``
faults are then timed from T. ``cinepilot sim`` sends that line to both processes.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import math
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sitl.vehicle import MockVehicle


async def _action_lines(on_action: Callable[[float], None], stop: asyncio.Event) -> None:
    """Read ``action T`` lines from standard input and hand T over; at EOF set ``stop``.

    Standard input is the pipe from ``cinepilot sim``: its end means the simulator is
    gone (even killed), and the world and the mock vehicle must not outlive it.
    """
    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    while line := await reader.readline():
        word, _, value = line.decode(errors="replace").strip().partition(" ")
        if word == "action":
            try:
                t = float(value)
            except ValueError:
                continue
            if math.isfinite(t):
                on_action(t)
    stop.set()


def _schedule_faults(
    specs: Sequence[str], origin_s: float, clock: Callable[[], float], fire: Callable[[str], None]
) -> None:
    """Call ``fire(kind)`` at ``origin_s + T`` on ``clock`` for every ``kind@T``."""
    loop = asyncio.get_running_loop()
    for spec in specs:
        kind, _, at = spec.partition("@")
        loop.call_later(max(0.0, origin_s + float(at) - clock()), fire, kind)


def _stop_event(loop: asyncio.AbstractEventLoop) -> asyncio.Event:
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    return stop


async def _vehicle(args: argparse.Namespace) -> int:
    from sitl.vehicle import Flavour, MockVehicle, VehicleConfig

    flavour = Flavour(args.flavour)
    stop = _stop_event(asyncio.get_running_loop())
    with MockVehicle(VehicleConfig(flavour=flavour, gcs_port=args.gcs_port)) as vehicle:
        print(f"sitl vehicle: {flavour.value} on 127.0.0.1:{vehicle.port} -> {args.gcs_port}",
              flush=True)  # fmt: skip

        def clock() -> float:
            return time.time() - args.epoch_s

        def fire(kind: str) -> None:
            _vehicle_fault(vehicle, kind)

        tasks: list[asyncio.Task[None]] = []
        if args.wait_for_action:
            tasks.append(asyncio.create_task(_action_lines(
                lambda t: _schedule_faults(args.inject, t, clock, fire), stop)))  # fmt: skip
        else:
            _schedule_faults(args.inject, clock(), clock, fire)
        await stop.wait()
        for task in tasks:
            task.cancel()
        state = vehicle.state
        print(f"sitl vehicle: setpoints {state.counters.setpoints}, gimbal "
              f"{state.counters.gimbal_commands}, camera {state.counters.camera_commands}",
              flush=True)  # fmt: skip
    return 0


def _vehicle_fault(vehicle: MockVehicle, kind: str) -> None:
    print(f"sitl vehicle: fault {kind}", flush=True)
    if kind == "heartbeat_loss":
        vehicle.drop_heartbeats(True)
        asyncio.get_running_loop().call_later(3.0, vehicle.drop_heartbeats, False)
    elif kind == "pilot_takeover":
        vehicle.pilot_set_mode(vehicle.profile.hold_mode)
    elif kind == "disarm":
        vehicle.pilot_disarm()
    elif kind == "packet_loss":
        vehicle.set_packet_loss(0.3, seed=1)


async def _world(args: argparse.Namespace) -> int:
    from cinepilot.adapters.zenoh_session import loopback_config, open_session
    from sitl.lens import LensSim
    from sitl.lens_node import LensNode
    from sitl.scene import Scene
    from sitl.scene_node import SceneNode

    def clock() -> float:
        return time.time() - args.epoch_s

    loop = asyncio.get_running_loop()
    stop = _stop_event(loop)
    session = open_session(loopback_config(None, [args.zenoh_port]))
    try:
        scene = Scene(scenario=args.scenario, seed=args.seed)
        scene_node = SceneNode(session, scene, prefix=args.prefix, clock=clock)
        from cinepilot.messages.lens import LensState

        lens = LensSim(initial=LensState(clock(), 35.0, 5.0, 4.0))
        lens_node = LensNode(session, lens, prefix=args.prefix, clock=clock)

        def fire(kind: str) -> None:
            _world_fault(scene_node, lens, kind, clock)

        def action(t: float) -> None:
            scene.set_action(t)
            print(f"sitl world: action at {t:.3f} s", flush=True)
            _schedule_faults(args.inject, t, clock, fire)

        tasks: list[asyncio.Task[None]] = []
        if args.wait_for_action:
            scene.set_action(math.inf)
            tasks.append(asyncio.create_task(_action_lines(action, stop)))
        else:
            _schedule_faults(args.inject, 0.0, clock, fire)
        print(f"sitl world: scene {args.scenario!r} and lens on {args.prefix}", flush=True)
        try:
            await asyncio.gather(scene_node.run(stop), lens_node.run(stop))
        finally:
            for task in tasks:
                task.cancel()
    finally:
        session.close()
    return 0


def _world_fault(scene_node: object, lens: object, kind: str, clock: object) -> None:
    print(f"sitl world: fault {kind}", flush=True)
    now = clock()  # type: ignore[operator]
    if kind == "target_stale":
        for tid in ("man", "woman"):
            scene_node.scene.stale(tid, now, now + 4.0)  # type: ignore[attr-defined]
    elif kind == "bad_payloads":
        scene_node.inject_malformed("man")  # type: ignore[attr-defined]
        scene_node.inject_nan("man")  # type: ignore[attr-defined]
        scene_node.inject_future("man", 5.0)  # type: ignore[attr-defined]
    elif kind == "lens_silence":
        lens.set_silent(True)  # type: ignore[attr-defined]
    elif kind == "flood":
        scene_node.flood(1000.0, 2.0)  # type: ignore[attr-defined]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.run")
    sub = parser.add_subparsers(dest="what", required=True)
    v = sub.add_parser("vehicle")
    v.add_argument("--flavour", choices=("ardupilot", "px4"), default="ardupilot")
    v.add_argument("--gcs-port", type=int, required=True)
    v.add_argument("--inject", action="append", default=[], help="FAULT@SECONDS")
    v.add_argument("--epoch-s", type=float, default=None, help="clock offset (UNIX time)")
    v.add_argument("--wait-for-action", action="store_true",
                   help="time faults from an 'action T' line on stdin")  # fmt: skip
    w = sub.add_parser("world")
    w.add_argument("--zenoh-port", type=int, required=True)
    w.add_argument("--prefix", default="cinepilot/sim")
    w.add_argument("--scenario", default="park")
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--epoch-s", type=float, required=True)
    w.add_argument("--inject", action="append", default=[], help="FAULT@SECONDS")
    w.add_argument("--wait-for-action", action="store_true",
                   help="people on their marks until an 'action T' line on stdin")  # fmt: skip
    args = parser.parse_args(argv)
    if args.what == "vehicle" and args.epoch_s is None:
        args.epoch_s = time.time()
    if args.what == "vehicle":
        return asyncio.run(_vehicle(args))
    return asyncio.run(_world(args))


if __name__ == "__main__":
    sys.exit(main())
