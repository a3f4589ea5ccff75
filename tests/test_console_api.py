"""The ground tools against the running system: the console's API, the daemon's shot
verdicts, ``cinepilot shot push`` and ``cinepilot status``.

The daemon flies the mock vehicle in the park scene (sitl.system, everything on
loopback); the console joins its Zenoh network as a client, as on a ground computer.
"""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path
from typing import Any

import aiohttp
import pytest

from cinepilot.adapters.zenoh_session import free_tcp_port
from cinepilot.config.loader import parse_config
from cinepilot.console.link import GroundLink
from cinepilot.messages.shots import SHOT_VERDICT_SCHEMA, encode_shot_message
from sitl.system import flying_system, sim_config_text
from tests.console_serving import serving_console

pytestmark = pytest.mark.timeout(240)

GOOD_SHOT: dict[str, Any] = {
    "name": "ground: man medium shot",
    "sequences": [
        {
            "name": "medium_on_man",
            "focus": {"mode": "deep", "targets": ["man"], "near_margin_m": 1.0},
            "targets": {"man": {"presets": ["medium", "high_angle"], "image_weight": 1.0}},
        }
    ],
}
BAD_SHOT: dict[str, Any] = {
    "name": "ground: broken",
    "sequences": [{"name": "broken", "targets": {"man": {"distance_m": -3.0}}}],
}


def run(coro: Any) -> Any:
    return asyncio.run(coro)


def ground_config_text(system: Any) -> str:
    """The sim config of a running system, as the director's ground computer has it."""
    port = int(system.daemon.config.zenoh.listen[0].rsplit(":", 1)[1])
    return sim_config_text(udp_port=14550, zenoh_port=port)


async def cli(*args: str) -> tuple[int, str, str]:
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "cinepilot", *args,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    return int(proc.returncode or 0), out.decode(), err.decode()


def test_api_verdicts_and_command_line_tools_against_the_running_system(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with flying_system(tmp_path) as system:
            config = parse_config(ground_config_text(system))
            async with serving_console(config) as (server, link):
                base = server.url.rstrip("/")
                async with aiohttp.ClientSession() as http:
                    await api_checks(system, link, http, base)
                await daemon_verdict_on_the_wire(system, link)
                await command_line_checks(system, tmp_path)

    run(scenario())


async def api_checks(system: Any, link: GroundLink, http: aiohttp.ClientSession, base: str) -> None:
    await link.wait_status(10.0)
    async with http.get(f"{base}/api/status") as r:
        assert r.status == 200
        status = await r.json()
    assert status["schema"] == "cinepilot/status/1"
    assert status["state"] in ("engaged", "holding", "ready", "passive")
    assert status["script_time_s"] is not None
    await system.wait(lambda: link.plan is not None, 10.0, "a plan at the console")
    async with http.get(f"{base}/api/plan") as r:
        assert r.status == 200
        plan = await r.json()
    assert plan["schema"] == "cinepilot/plan/1"
    assert len(plan["position_ned_m"]) == system.daemon.settings.horizon + 1

    # The view: once the planned camera has turned to them, the man's nose is in frame.
    await system.wait(lambda: len(link.tracks) == 2, 10.0, "tracks at the console")
    view: dict[str, Any] = {}

    def nose_in_frame() -> bool:
        frame = view.get("frame") or {}
        return any(
            p["point"] == "nose" and 0 <= p["x"] <= 1 and 0 <= p["y"] <= 1
            for t in frame.get("targets", [])
            if t["id"] == "man"
            for p in t["points"]
        )

    for _ in range(100):  # each GET answers the view of that moment
        async with http.get(f"{base}/api/view") as r:
            view = await r.json()
        if nose_in_frame():
            break
        await asyncio.sleep(0.2)
    assert nose_in_frame(), view["frame"]
    frame = view["frame"]
    assert frame["camera"] is not None and frame["dof"] is not None
    assert {t["id"] for t in frame["targets"]} == {"man", "woman"}
    assert view["map"]["geofence_radius_m"] == system.daemon.config.safety.geofence_radius_m
    assert view["timeline"]["current"] is not None

    # A bad table: the validator's messages, nothing sent, nothing changed.
    before = dict(system.daemon.counters), dict(system.daemon.rejects), system.daemon.script
    async with http.post(f"{base}/api/shot", json=BAD_SHOT) as r:
        assert r.status == 200
        bad = await r.json()
    assert bad["accepted"] is False and bad["source"] == "validator"
    assert any(i["path"] == "shots.sequences[0].targets.man.distance_m" for i in bad["issues"])
    async with http.post(f"{base}/api/validate", json=BAD_SHOT) as r:
        assert (await r.json())["issues"] == bad["issues"]
    assert (dict(system.daemon.counters).get("shots_accepted"), dict(system.daemon.rejects)) == (
        before[0].get("shots_accepted"), before[1])  # fmt: skip
    assert system.daemon.script is before[2]

    # A good one: the daemon's verdict, and the daemon flies it.
    async with http.post(f"{base}/api/shot", json=GOOD_SHOT) as r:
        assert r.status == 200
        good = await r.json()
    assert good == {"accepted": True, "source": "daemon", "shot": GOOD_SHOT["name"], "issues": []}
    assert system.daemon.script.name == GOOD_SHOT["name"]
    assert link.script.name == GOOD_SHOT["name"]  # the console follows what the daemon took

    # A console whose config knows a target the drone's does not: its validator passes
    # the shot, the daemon refuses it, and the console says so with the daemon's reasons.
    stale = parse_config(ground_config_text(system) + '\n[[targets]]\nid = "dog"\n')
    dog_shot = {"name": "the dog", "sequences": [
        {"name": "dog", "targets": {"dog": {"presets": ["long"]}}}]}  # fmt: skip
    async with GroundLink(stale) as other:
        assert not await other.validate(dog_shot)
        verdict = await other.push_shot(dog_shot, 10.0)
    assert verdict.source == "daemon" and not verdict.accepted
    assert any("dog" in f"{i.path} {i.value} {i.message}" for i in verdict.issues), verdict
    assert system.daemon.script.name == GOOD_SHOT["name"]

    # Not a table at all.
    async with http.post(f"{base}/api/shot", data=b"[1, 2") as r:
        assert r.status == 400
        assert (await r.json())["accepted"] is False


async def daemon_verdict_on_the_wire(system: Any, link: GroundLink) -> None:
    """A shot that skips the ground validator: the daemon's own refusal, published."""
    verdicts: asyncio.Queue[dict[str, Any]] = asyncio.Queue()
    loop = asyncio.get_running_loop()
    key = f"{system.daemon.config.key_prefix()}/shot/verdict"

    def on_sample(sample: Any) -> None:
        loop.call_soon_threadsafe(verdicts.put_nowait, json.loads(sample.payload.to_bytes()))

    sub = system.session.declare_subscriber(key, on_sample)
    pub = system.session.declare_publisher(f"{system.daemon.config.key_prefix()}/shot")
    try:
        await system.wait(lambda: pub.matching_status.matching, 5.0, "the daemon's subscription")
        payload = encode_shot_message(BAD_SHOT)
        name = system.daemon.script.name
        pub.put(payload)
        verdict = await asyncio.wait_for(verdicts.get(), 5.0)
        assert verdict["schema"] == SHOT_VERDICT_SCHEMA
        assert verdict["accepted"] is False and verdict["shot"] is None
        assert verdict["issues"][0]["path"] == "shots.sequences[0].targets.man.distance_m"
        import hashlib

        assert verdict["payload_sha256"] == hashlib.sha256(payload).hexdigest()
        assert system.daemon.script.name == name
        pub.put(b'{"schema": "cinepilot/shot/1"}')
        malformed = await asyncio.wait_for(verdicts.get(), 5.0)
        assert malformed["accepted"] is False and malformed["issues"][0]["path"] == "(message)"
    finally:
        sub.undeclare()
        pub.undeclare()


async def command_line_checks(system: Any, tmp_path: Path) -> None:
    cfg = tmp_path / "ground.toml"
    cfg.write_text(ground_config_text(system))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({**GOOD_SHOT, "name": "pushed from the command line"}))
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[shots]\nname = "bad"\n[[shots.sequences]]\nname = "s"\nduration_s = -2.0\n'
        '[shots.sequences.targets.man]\npresets = ["cowboy"]\n'
    )
    code, out, err = await cli("shot", "push", str(good), "-c", str(cfg))
    assert code == 0, err
    assert "accepted by the daemon" in out
    assert system.daemon.script.name == "pushed from the command line"
    accepted = system.daemon.counters["shots_accepted"]
    code, out, err = await cli("shot", "push", str(bad), "-c", str(cfg))
    assert code == 2
    assert "shots.sequences[0].duration_s = -2.0" in err
    assert system.daemon.counters["shots_accepted"] == accepted
    # The same file through `cinepilot check`'s own printer gives the same line.
    code, out, err = await cli("status", "-c", str(cfg), "--json")
    assert code == 0, err
    status = json.loads(out)
    assert status["schema"] == "cinepilot/status/1"
    assert status["shot"] == "pushed from the command line"
    code, out, err = await cli("status", "-c", str(cfg))
    assert code == 0 and out.split()[0] in ("engaged", "holding", "ready", "passive", "failsafe")
    # --follow: one line per status until SIGTERM, then exit 0.
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "cinepilot", "status", "-c", str(cfg), "--follow",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )  # fmt: skip
    assert proc.stdout is not None
    lines = [await asyncio.wait_for(proc.stdout.readline(), 60) for _ in range(3)]
    assert all(b"| link alive" in line for line in lines), lines
    proc.terminate()
    assert await asyncio.wait_for(proc.wait(), 30) == 0


def test_api_answers_503_until_a_status_arrived(tmp_path: Path) -> None:
    async def scenario() -> None:
        # Nobody listens on this port: the client session opens and retries.
        config = parse_config(sim_config_text(14550, free_tcp_port()))
        async with serving_console(config) as (server, _), aiohttp.ClientSession() as http:
            for path in ("/api/status", "/api/plan"):
                async with http.get(server.url.rstrip("/") + path) as r:
                    assert r.status == 503
            async with http.get(server.url) as r:
                assert r.status == 200 and "cinepilot console" in await r.text()
            async with http.post(server.url + "api/shot", json=GOOD_SHOT) as r:
                body = await r.json()
            # Valid, but there is no daemon to answer: said so, not accepted.
            assert body["accepted"] is False and body["source"] in ("timeout", "link")

    run(scenario())
