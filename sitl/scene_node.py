"""The simulated perception node on Zenoh: noisy tracks of the scene on ``<prefix>/targets/<id>``.

Publishes :meth:`sitl.scene.Scene.observe` at the clock's time, at ``rate_hz``, one key per
target, encoded with :func:`cinepilot.messages.targets.encode_track`. Fault hooks inject
what a real perception node may send (SPEC section 4): a malformed payload, a NaN, a
future-stamped track, a flood, a target that jumps. One-shot injections go out on the next
tick, so a test can inject and then wait on what it receives.
"""

from __future__ import annotations

import asyncio
import json
import math
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import zenoh

from cinepilot.messages.targets import PositionNed, TargetTrack, encode_track, track_to_dict
from sitl.pacing import check_node_settings, run_paced
from sitl.scene import Scene
from sitl.vehicle import MonotonicClock

DEFAULT_PREFIX = "cinepilot/sim"
#: A truncated JSON object: what a crashed encoder or a cut-off write leaves.
MALFORMED_PAYLOAD = b'{"schema": "cinepilot/target/1", "id": "man", "stamp_s": 1.0, "posi'


class SceneNodeError(ValueError):
    """A scene node was configured, or a fault requested, with impossible settings."""


@dataclass(frozen=True)
class _Teleport:
    target_id: str
    offset_ned_m: tuple[float, float, float]
    from_s: float
    to_s: float


class SceneNode:
    """Runs a :class:`Scene` on a Zenoh session until told to stop.

    ``clock`` returns the shared simulation time [s], which is the scene time (default:
    seconds since this node was built). ``rate_hz`` is in wall-clock time.
    """

    def __init__(
        self,
        session: zenoh.Session,
        scene: Scene,
        *,
        prefix: str = DEFAULT_PREFIX,
        rate_hz: float = 10.0,
        clock: Callable[[], float] | None = None,
    ) -> None:
        check_node_settings(rate_hz, prefix, SceneNodeError)
        self.session = session
        self.scene = scene
        self.prefix = prefix
        self.rate_hz = rate_hz
        self.clock = clock if clock is not None else MonotonicClock().now_s
        #: Set once the publishers are declared.
        self.ready = asyncio.Event()
        self.published = 0
        self.injected: Counter[str] = Counter()
        self._pending: list[tuple[str, str, bytes | None, float]] = []
        self._teleports: list[_Teleport] = []
        self._flood_rate_hz = 0.0
        self._flood_until_s = -math.inf
        self._flood_carry = 0.0

    def key(self, target_id: str) -> str:
        """The Zenoh key of a target's tracks."""
        return f"{self.prefix}/targets/{target_id}"

    # --------------------------------------------------------------------------- faults

    def inject_malformed(self, target_id: str) -> None:
        """Next tick: a truncated JSON payload on the target's key."""
        self._queue("malformed", target_id, MALFORMED_PAYLOAD)

    def inject_nan(self, target_id: str) -> None:
        """Next tick: the target's track with a ``NaN`` north position (JSON literal)."""
        self._queue("nan", target_id, None)

    def inject_future(self, target_id: str, ahead_s: float = 5.0) -> None:
        """Next tick: the target's track stamped ``ahead_s`` seconds in the future."""
        if not (math.isfinite(ahead_s) and ahead_s > 0.0):
            raise SceneNodeError(f"ahead_s must be > 0, got {ahead_s}")
        self._queue("future", target_id, None, ahead_s)

    def flood(self, rate_hz: float, duration_s: float) -> None:
        """From now, ``duration_s`` [s, clock time] of extra copies of every target's track
        at ``rate_hz`` messages per second per target, on top of the normal rate."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise SceneNodeError(f"flood rate_hz must be > 0, got {rate_hz}")
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise SceneNodeError(f"flood duration_s must be > 0, got {duration_s}")
        self._flood_rate_hz = rate_hz
        self._flood_until_s = self.clock() + duration_s
        self._flood_carry = 0.0

    def teleport(
        self, target_id: str, offset_ned_m: Sequence[float], from_s: float, to_s: float
    ) -> None:
        """Tracks of ``target_id`` stamped in [from_s, to_s) jump by ``offset_ned_m`` [m]."""
        self._check_target(target_id)
        offset = tuple(float(v) for v in offset_ned_m)
        if len(offset) != 3 or not all(math.isfinite(v) for v in offset):
            raise SceneNodeError(f"offset_ned_m must be 3 finite numbers, got {offset_ned_m!r}")
        if not (math.isfinite(from_s) and math.isfinite(to_s) and to_s > from_s):
            raise SceneNodeError(f"teleport window [{from_s}, {to_s}) is empty or not finite")
        self._teleports.append(
            _Teleport(target_id, (offset[0], offset[1], offset[2]), from_s, to_s)
        )

    # ------------------------------------------------------------------------------ run

    async def run(self, stop: asyncio.Event) -> None:
        """Publish until ``stop`` is set; undeclares the publishers on the way out."""
        publishers = {t: self.session.declare_publisher(self.key(t)) for t in self.scene.target_ids}
        last_s = self.clock()

        def tick() -> None:
            nonlocal last_s
            now_s = self.clock()
            self._tick(publishers, now_s, max(0.0, now_s - last_s))
            last_s = now_s

        try:
            self.ready.set()
            await run_paced(stop, self.rate_hz, tick)
        finally:
            for publisher in publishers.values():
                publisher.undeclare()
            self.ready.clear()

    def _tick(self, publishers: dict[str, zenoh.Publisher], now_s: float, dt_s: float) -> None:
        tracks = {t.target_id: self._teleported(t) for t in self.scene.observe(max(now_s, 0.0))}
        for track in tracks.values():
            publishers[track.target_id].put(encode_track(track))
            self.published += 1
        if now_s < self._flood_until_s:
            self._flood_carry += self._flood_rate_hz * dt_s
            copies = int(self._flood_carry)
            self._flood_carry -= copies
            for track in tracks.values():
                payload = encode_track(track)
                for _ in range(copies):
                    publishers[track.target_id].put(payload)
                self.injected["flood"] += copies
        pending, self._pending = self._pending, []
        for kind, target_id, fixed, ahead_s in pending:
            data = fixed if fixed is not None else self._faulty(kind, target_id, now_s, ahead_s)
            publishers[target_id].put(data)
            self.injected[kind] += 1

    def _faulty(self, kind: str, target_id: str, now_s: float, ahead_s: float) -> bytes:
        truth = self.scene.truth(now_s)[target_id]
        track = TargetTrack(
            target_id=target_id,
            stamp_s=max(now_s, 0.0) + (ahead_s if kind == "future" else 0.0),
            position=_ned(truth.position_ned_m),
            heading_rad=truth.heading_rad,
        )
        if kind == "future":
            return encode_track(track)
        message = track_to_dict(track)
        message["position"][0] = math.nan
        # allow_nan: emit the bare NaN literal that sloppy encoders produce.
        return json.dumps(message, allow_nan=True).encode()

    def _teleported(self, track: TargetTrack) -> TargetTrack:
        for jump in self._teleports:
            if jump.target_id == track.target_id and jump.from_s <= track.stamp_s < jump.to_s:
                offset = np.array(jump.offset_ned_m)
                if not isinstance(track.position, PositionNed):
                    return track  # the scene only emits ned tracks
                return replace(
                    track,
                    position=_ned(track.position.as_array() + offset),
                    body_points={
                        n: _ned(p.as_array() + offset)
                        for n, p in track.body_points.items()
                        if isinstance(p, PositionNed)
                    },
                )
        return track

    def _queue(
        self, kind: str, target_id: str, payload: bytes | None, ahead_s: float = 0.0
    ) -> None:
        self._check_target(target_id)
        self._pending.append((kind, target_id, payload, ahead_s))

    def _check_target(self, target_id: str) -> None:
        if target_id not in self.scene.target_ids:
            raise SceneNodeError(f"no target {target_id!r} in the scene")


def _ned(v: np.ndarray) -> PositionNed:
    return PositionNed(float(v[0]), float(v[1]), float(v[2]))


__all__ = ["MALFORMED_PAYLOAD", "SceneNode", "SceneNodeError"]
