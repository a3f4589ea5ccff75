"""The daemon's target inputs over a flight: GPS-tagged actors and targets that come and go.

Two defects of issue 26, each driven through the running daemon:
- wgs84 tracks need the autopilot's origin (GPS_GLOBAL_ORIGIN), which the link learns;
  the daemon must hand it to the tracker, or every wgs84 track is rejected as no_origin;
- the tracker holds at most ``max_targets`` ids: the daemon must forget the targets
  unseen for ``forget_after_s`` on a schedule, or a detector that hands out new ids is
  refused as too_many_targets within minutes.
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import replace
from pathlib import Path
from typing import Any, cast

import pytest

from cinepilot.adapters.zenoh_bus import ZenohBus
from cinepilot.adapters.zenoh_session import ReceivedSample
from cinepilot.config.loader import load_config
from cinepilot.config.shipped import shipped_config_path
from cinepilot.core.geodesy import GeodeticPosition, LocalTangentPlane
from cinepilot.daemon.engagement import Engagement
from cinepilot.daemon.service import Daemon, DaemonOptions
from cinepilot.messages.targets import PositionNed, TargetTrack
from sitl import system as sitl_system
from sitl.scene import Scene
from sitl.system import flying_system
from sitl.vehicle import ORIGIN_ALT_M, ORIGIN_LAT_DEG, ORIGIN_LON_DEG
from tests.track_messages import track_object

SIM_CONFIG = load_config(shipped_config_path("sim"))
PREFIX = SIM_CONFIG.key_prefix()
NOW_S = 1000.0


class _ClockedDaemon(Daemon):
    """The daemon on a settable clock, its events kept instead of printed."""

    clock_s = NOW_S

    def __init__(self, log_dir: Path) -> None:
        super().__init__(SIM_CONFIG, DaemonOptions(log_dir=log_dir, echo_events=False))
        self.bus = ZenohBus(cast(Any, None), PREFIX)  # classify needs no session
        self.events: list[tuple[str, str]] = []

    def now(self) -> float:
        return self.clock_s

    def event(self, kind: str, text: str) -> None:
        self.events.append((kind, text))


def _track(target_id: str, stamp_s: float) -> bytes:
    return json.dumps(track_object(target_id, stamp_s, "ned", [10.0, 5.0, 0.0])).encode()


def test_new_ids_over_a_long_flight_are_never_refused(tmp_path: Path) -> None:
    daemon = _ClockedDaemon(tmp_path)
    settings = daemon.tracker.settings
    # A new id every forget_after_s / 20: a third of an hour of ids at the defaults, and
    # ten times max_targets of them, while never more than ~21 are remembered at once.
    period_s = settings.forget_after_s / 20.0
    n = 10 * settings.max_targets
    most = 0
    for i in range(n):
        daemon.clock_s = NOW_S + i * period_s
        daemon.handle_sample(
            ReceivedSample(f"{PREFIX}/targets/p{i}", _track(f"p{i}", daemon.clock_s))
        )
        assert daemon.rejects.get("target:too_many_targets", 0) == 0, f"id {i} refused"
        most = max(most, len(daemon.tracker.target_ids))
    # Forgotten within a prune period (stale_after_s) of forget_after_s.
    assert most <= (settings.forget_after_s + settings.stale_after_s) / period_s + 1
    assert daemon.counters["tracks_accepted"] == n
    remembered = set(daemon.tracker.target_ids)
    assert "p0" not in remembered and f"p{n - 1}" in remembered
    daemon._executor.shutdown(wait=False)


def test_forgotten_targets_leave_the_status(tmp_path: Path) -> None:
    daemon = _ClockedDaemon(tmp_path)
    forget_s = daemon.tracker.settings.forget_after_s
    daemon.handle_sample(ReceivedSample(f"{PREFIX}/targets/old", _track("old", NOW_S)))
    daemon.clock_s = NOW_S + forget_s + 1.0
    daemon.handle_sample(ReceivedSample(f"{PREFIX}/targets/new", _track("new", daemon.clock_s)))
    assert daemon.tracker.target_ids == ("new",)
    assert daemon.status().inputs.targets.keys() == {"new"}
    assert any(k == "targets" and "forgot old" in t for k, t in daemon.events)
    daemon._executor.shutdown(wait=False)


PLANE = LocalTangentPlane(GeodeticPosition(ORIGIN_LAT_DEG, ORIGIN_LON_DEG, ORIGIN_ALT_M))


def _wgs84(track: TargetTrack) -> TargetTrack:
    """The same track, its positions as WGS84 around the mock's GPS_GLOBAL_ORIGIN."""

    def geo(p: Any) -> Any:
        return PLANE.to_geodetic(p.as_array()) if isinstance(p, PositionNed) else p

    return replace(track, position=geo(track.position),
                   body_points={k: geo(p) for k, p in track.body_points.items()})  # fmt: skip


class _Wgs84Scene(Scene):
    """The scene, reported by a perception node that tags its actors with GPS."""

    def observe(self, t_s: float) -> list[TargetTrack]:
        return [_wgs84(t) for t in super().observe(t_s)]


@pytest.mark.timeout(300)
def test_wgs84_tracks_drive_a_flight(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sitl_system, "Scene", _Wgs84Scene)

    async def body() -> None:
        async with flying_system(tmp_path) as s:
            assert s.daemon.tracker.origin is not None
            accepted = s.daemon.counters["tracks_accepted"]
            await asyncio.sleep(2.0)
            # The scene sends 10 Hz per target (two targets), fewer on a loaded machine.
            assert s.daemon.counters["tracks_accepted"] - accepted >= 10, dict(s.daemon.rejects)
            assert s.state() is Engagement.ENGAGED
            assert s.daemon.rejects.get("target:no_origin", 0) == 0
            assert s.daemon.counters["tracks_rejected"] == 0, dict(s.daemon.rejects)
            assert s.daemon.status().inputs.targets.keys() == {"man", "woman"}

    asyncio.run(body())
