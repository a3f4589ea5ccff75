"""The lens and scene nodes over real loopback Zenoh sessions (one listens, one connects)."""

from __future__ import annotations

import asyncio
import itertools
import json
from collections.abc import AsyncIterator, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import Any

import pytest
import zenoh

from cinepilot.adapters.zenoh_session import (
    QueueBridge,
    ReceivedSample,
    SampleBridge,
    ZenohConfigError,
    check_loopback_config,
    declare_bridged_subscriber,
    free_tcp_port,
    loopback_config,
    open_session,
)
from cinepilot.messages.errors import MessageError, Reason
from cinepilot.messages.lens import (
    LensCommand,
    LensState,
    encode,
    parse_lens_state,
)
from cinepilot.messages.targets import parse_track
from sitl.lens import LensSim
from sitl.lens_node import LensNode
from sitl.scene import Scene
from sitl.scene_node import SceneNode
from sitl.vehicle import MonotonicClock

pytestmark = pytest.mark.timeout(60)

PREFIX = "cinepilot/test"
TIMEOUT_S = 5.0


# ------------------------------------------------------------------------ config rules


def test_loopback_config_is_loopback_only() -> None:
    port = free_tcp_port()
    config = loopback_config(port, [port + 1 if port < 65535 else port - 1])
    assert json.loads(config.get_json("mode")) == "peer"
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == [f"tcp/127.0.0.1:{port}"]
    check_loopback_config(config)
    # A peer that only connects listens nowhere (the default would be every interface).
    assert json.loads(loopback_config(None, [port]).get_json("listen/endpoints")) == []
    client = loopback_config(None, [port], mode="client")
    check_loopback_config(client)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"listen_port": 1, "mode": "router"}, "mode"),
        ({"listen_port": 0}, "port"),
        ({"listen_port": 70000}, "port"),
        ({"listen_port": True}, "port"),
        ({"listen_port": None, "connect_ports": ["7447"]}, "port"),
        ({"listen_port": 7447, "mode": "client", "connect_ports": [7448]}, "listen"),
        ({"listen_port": None, "mode": "client"}, "connect"),
        ({"listen_port": 7447, "connect_ports": [7447]}, "both"),
    ],
)
def test_loopback_config_refuses(kwargs: dict[str, Any], fragment: str) -> None:
    with pytest.raises(ZenohConfigError, match=fragment):
        loopback_config(**kwargs)


def test_open_session_refuses_a_default_config() -> None:
    # Never opened: the check runs before zenoh.open.
    with pytest.raises(ZenohConfigError):
        open_session(zenoh.Config())
    config = loopback_config(free_tcp_port())
    config.insert_json5("connect/endpoints", '["tcp/0.0.0.0:7447"]')
    with pytest.raises(ZenohConfigError, match=r"127\.0\.0\.1"):
        open_session(config)
    config = loopback_config(free_tcp_port())
    config.insert_json5("scouting/multicast/enabled", "true")
    with pytest.raises(ZenohConfigError, match="multicast"):
        open_session(config)


def test_queue_bridge_drops_oldest_when_full() -> None:
    async def scenario() -> tuple[list[int], int]:
        bridge: QueueBridge[int] = QueueBridge(asyncio.get_running_loop(), maxsize=3)
        for i in range(5):
            bridge.push(i)
        await asyncio.sleep(0)  # let the scheduled puts run
        return [bridge.queue.get_nowait() for _ in range(bridge.queue.qsize())], bridge.dropped

    items, dropped = asyncio.run(scenario())
    assert items == [2, 3, 4]
    assert dropped == 2


# ------------------------------------------------------------------------ the sessions


@contextmanager
def session_pair() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """A listening session (the node's) and a connecting one (the test's)."""
    port = free_tcp_port()
    node = open_session(loopback_config(port))
    try:
        peer = open_session(loopback_config(None, [port]))
        try:
            yield node, peer
        finally:
            peer.close()
    finally:
        node.close()


@asynccontextmanager
async def running(run: Callable[[asyncio.Event], Any], ready: asyncio.Event) -> AsyncIterator[None]:
    stop = asyncio.Event()
    task = asyncio.create_task(run(stop))
    try:
        await asyncio.wait_for(ready.wait(), TIMEOUT_S)
        yield
    finally:
        stop.set()
        await asyncio.wait_for(task, TIMEOUT_S)


async def next_sample(bridge: SampleBridge, timeout_s: float = TIMEOUT_S) -> ReceivedSample:
    return await asyncio.wait_for(bridge.get(), timeout_s)


async def wait_until(predicate: Callable[[], bool], timeout_s: float = TIMEOUT_S) -> None:
    async def poll() -> None:
        while not predicate():
            await asyncio.sleep(0.01)

    await asyncio.wait_for(poll(), timeout_s)


# ---------------------------------------------------------------------------- lens node


def test_lens_node_answers_a_command_with_moving_state() -> None:
    async def scenario() -> None:
        with session_pair() as (node_session, peer):
            sim = LensSim()
            clock = MonotonicClock()
            node = LensNode(node_session, sim, prefix=PREFIX, rate_hz=50.0, clock=clock.now_s)
            bridge = SampleBridge(asyncio.get_running_loop(), 256)
            sub = declare_bridged_subscriber(peer, node.state_key, bridge)
            commands = peer.declare_publisher(node.command_key)
            async with running(node.run, node.ready):
                first = parse_lens_state((await next_sample(bridge)).payload)
                assert first.focal_length_mm == pytest.approx(35.0)

                # Garbage first: it is counted, and the node keeps serving.
                commands.put(b"\xff not json")
                commands.put(b'{"schema": "cinepilot/lens_command/1"}')
                goal = LensCommand(clock.now_s(), 120.0, 12.0, 2.8)
                states: list[LensState] = []
                # Until our publisher is matched on the node's side a put may go nowhere:
                # repeat the (idempotent) command until the lens is seen moving.
                while not states or states[-1].focal_length_mm < 40.0:
                    commands.put(encode(goal))
                    states.append(parse_lens_state((await next_sample(bridge)).payload))
                await wait_until(lambda: sum(node.rejects.values()) >= 2)
                while states[-1].focal_length_mm < 60.0:
                    states.append(parse_lens_state((await next_sample(bridge)).payload))

                # Moving towards the goal, never faster than the lens's rate limits.
                limits = sim.limits
                for a, b in itertools.pairwise(states):
                    dt = b.stamp_s - a.stamp_s
                    assert dt > 0.0
                    assert b.focal_length_mm >= a.focal_length_mm - 1e-9
                    assert (b.focal_length_mm - a.focal_length_mm) <= limits.focal_rate_mm_s * (
                        dt + 0.05
                    )
                    assert b.f_number <= a.f_number + 1e-9
                assert node.rejects["malformed"] == 1
                assert node.rejects["missing_field"] == 1
                assert node.commands_accepted >= 1

                # Silent: the lens stops talking; then talks again.
                sim.set_silent(True)
                await wait_until(lambda: bridge.queue.empty())
                published = node.states_published
                with pytest.raises(asyncio.TimeoutError):
                    # Anything still in flight arrives well within this window.
                    while True:
                        await next_sample(bridge, 0.3)
                assert node.states_published == published
                sim.set_silent(False)
                back = parse_lens_state((await next_sample(bridge)).payload)
                assert back.focal_length_mm > states[-1].focal_length_mm
            sub.undeclare()

    asyncio.run(scenario())


# --------------------------------------------------------------------------- scene node


def test_scene_node_tracks_parse_and_faults_arrive() -> None:
    async def scenario() -> None:
        with session_pair() as (node_session, peer):
            scene = Scene("park", seed=3)
            clock = MonotonicClock()
            node = SceneNode(node_session, scene, prefix=PREFIX, rate_hz=20.0, clock=clock.now_s)
            bridge = SampleBridge(asyncio.get_running_loop(), 4096)
            sub = declare_bridged_subscriber(peer, f"{PREFIX}/targets/*", bridge)
            async with running(node.run, node.ready):
                seen: dict[str, int] = {}
                while len(seen) < 2 or min(seen.values()) < 3:
                    sample = await next_sample(bridge)
                    target_id = sample.key.rsplit("/", 1)[1]
                    track = parse_track(sample.payload, expected_id=target_id)
                    truth = scene.truth(track.stamp_s)[target_id]
                    assert abs(track.stamp_s - clock.now_s()) < 2.0
                    error = track.position.as_array() - truth.position_ned_m  # type: ignore[union-attr]
                    assert float(abs(error).max()) < 0.5  # 0.04 m noise, 12 sigma
                    assert set(track.body_points) == {"head_top", "nose", "knees", "feet"}
                    seen[target_id] = seen.get(target_id, 0) + 1
                assert set(seen) == {"man", "woman"}

                async def reason_of_next_bad(key_suffix: str) -> Reason:
                    while True:
                        sample = await next_sample(bridge)
                        if sample.key.rsplit("/", 1)[1] != key_suffix:
                            continue
                        try:
                            parse_track(sample.payload, expected_id=key_suffix)
                        except MessageError as exc:
                            return exc.reason

                node.inject_malformed("man")
                assert await reason_of_next_bad("man") is Reason.MALFORMED
                node.inject_nan("woman")
                assert await reason_of_next_bad("woman") is Reason.NON_FINITE

                node.inject_future("man", ahead_s=30.0)
                while True:
                    sample = await next_sample(bridge)
                    track = parse_track(sample.payload)
                    if track.stamp_s > clock.now_s() + 20.0:
                        break

                # Teleport: a man track jumps 30 m north within the window.
                now = clock.now_s()
                node.teleport("man", (30.0, 0.0, 0.0), now, now + 60.0)
                while True:
                    track = parse_track((await next_sample(bridge)).payload)
                    if track.target_id != "man" or track.stamp_s < now:
                        continue
                    north = track.position.as_array()[0]  # type: ignore[union-attr]
                    assert north - scene.truth(track.stamp_s)["man"].position_ned_m[0] > 29.0
                    break

                # Flood: 200 extra msg/s per target for 0.5 s (clock seconds).
                before = node.published + node.injected["flood"]
                node.flood(200.0, 0.5)
                await wait_until(lambda: node.injected["flood"] >= 150)
                received = 0
                while bridge.queue.qsize() or received < 150:
                    await next_sample(bridge)
                    received += 1
                assert node.published + node.injected["flood"] - before >= 150
            sub.undeclare()
            assert node.injected["malformed"] == 1
            assert node.injected["nan"] == 1
            assert node.injected["future"] == 1

    asyncio.run(scenario())
