"""Process entry points of the simulated world: ``python -m sitl.run vehicle|world``.

``vehicle``: the mock autopilot on MAVLink/UDP (loopback). ``world``: the scene (tracks)
and the lens on Zenoh, connected to the daemon's loopback endpoint. Both stop on SIGTERM.
The world's clock is UNIX time minus ``--epoch-s``, the same clock the daemon runs on.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys
import time
from collections.abc import Sequence


def _stop_event(loop: asyncio.AbstractEventLoop) -> asyncio.Event:
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    return stop


async def _vehicle(args: argparse.Namespace) -> int:
    from sitl.vehicle import Flavour, MockVehicle, VehicleConfig

    flavour = Flavour.PX4 if args.flavour == "px4" else Flavour.ARDUPILOT
    stop = _stop_event(asyncio.get_running_loop())
    with MockVehicle(VehicleConfig(flavour=flavour, gcs_port=args.gcs_port)) as vehicle:
        print(f"sitl vehicle: {flavour.value} on 127.0.0.1:{vehicle.port} -> {args.gcs_port}",
              flush=True)  # fmt: skip
        for spec in args.inject:
            asyncio.get_running_loop().call_later(
                float(spec.split("@")[1]), _vehicle_fault, vehicle, spec.split("@")[0]
            )
        await stop.wait()
        state = vehicle.state
        print(f"sitl vehicle: setpoints {state.counters.setpoints}, gimbal "
              f"{state.counters.gimbal_commands}, camera {state.counters.camera_commands}",
              flush=True)  # fmt: skip
    return 0


def _vehicle_fault(vehicle: object, kind: str) -> None:
    print(f"sitl vehicle: fault {kind}", flush=True)
    if kind == "heartbeat_loss":
        vehicle.drop_heartbeats(True)  # type: ignore[attr-defined]
        asyncio.get_running_loop().call_later(3.0, vehicle.drop_heartbeats, False)  # type: ignore[attr-defined]
    elif kind == "pilot_takeover":
        vehicle.pilot_set_mode("LOITER" if vehicle.config.flavour.value == "ardupilot"  # type: ignore[attr-defined]
                               else "AUTO.LOITER")  # fmt: skip
    elif kind == "disarm":
        vehicle.pilot_disarm()  # type: ignore[attr-defined]
    elif kind == "packet_loss":
        vehicle.set_packet_loss(0.3, seed=1)  # type: ignore[attr-defined]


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
        for spec in args.inject:
            kind, at = spec.split("@")
            loop.call_later(float(at), _world_fault, scene_node, lens, kind, clock)
        print(f"sitl world: scene {args.scenario!r} and lens on {args.prefix}", flush=True)
        await asyncio.gather(scene_node.run(stop), lens_node.run(stop))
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
    w = sub.add_parser("world")
    w.add_argument("--zenoh-port", type=int, required=True)
    w.add_argument("--prefix", default="cinepilot/sim")
    w.add_argument("--scenario", default="park")
    w.add_argument("--seed", type=int, default=0)
    w.add_argument("--epoch-s", type=float, required=True)
    w.add_argument("--inject", action="append", default=[], help="FAULT@SECONDS")
    args = parser.parse_args(argv)
    if args.what == "vehicle":
        return asyncio.run(_vehicle(args))
    return asyncio.run(_world(args))


if __name__ == "__main__":
    sys.exit(main())
