"""The ground tools over mutual TLS as the ``director``, with the shipped access control.

``configs/zenoh-director.json5`` (with a throwaway PKI and a free loopback port) against a
daemon session running ``configs/zenoh-secure.json5``: the console's link gets the
status, the tracks perception publishes, and the verdict on the shot it sent.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path

from cinepilot.adapters.zenoh_session import free_tcp_port
from cinepilot.config.loader import parse_config
from cinepilot.console.link import GroundLink
from cinepilot.messages.shots import shot_verdict_body
from cinepilot.messages.targets import PositionNed, TargetTrack, encode_track
from sitl.system import sim_config_text
from tests.test_console_api import GOOD_SHOT
from tests.test_zenoh_security import (  # noqa: F401 - pki is a fixture
    PREFIX,
    REPO,
    Pki,
    node,
    pki,
    secure_daemon,
)

SHIPPED_TLS_DIR = "/etc/cinepilot/tls/"
SHIPPED_ENDPOINT = '"tls/127.0.0.1:7448"'


def director_variant(pki: Pki, port: int, folder: Path) -> Path:  # noqa: F811
    """The shipped director config with the PKI's folder and ``port``; nothing else changed."""
    text = (REPO / "configs" / "zenoh-director.json5").read_text(encoding="utf-8")
    assert SHIPPED_TLS_DIR in text and SHIPPED_ENDPOINT in text
    text = text.replace(SHIPPED_TLS_DIR, f"{pki.folder}/")
    text = text.replace(SHIPPED_ENDPOINT, json.dumps(f"tls/127.0.0.1:{port}"))
    path = folder / "zenoh-director.json5"
    path.write_text(text, encoding="utf-8")
    return path


def test_console_link_over_mutual_tls_as_director(pki: Pki, tmp_path: Path) -> None:  # noqa: F811
    async def scenario() -> None:
        async with secure_daemon(pki, tmp_path) as daemon:
            director = director_variant(pki, daemon.port, tmp_path)
            text = sim_config_text(14550, free_tcp_port())
            config = parse_config(text + f'\n[console]\nzenoh_config_file = "{director}"\n')
            async with GroundLink(config) as link:
                status = await link.wait_status(10.0)
                assert status["reason"] == "test"

                # A track from perception reaches the director through the daemon.
                async with node(daemon, pki, "perception") as perception:
                    publisher = perception.declare_publisher(f"{PREFIX}/targets/man")
                    track = encode_track(TargetTrack("man", 1.0, PositionNed(1.0, 2.0, 0.0)))
                    deadline = time.monotonic() + 10.0
                    while "man" not in link.tracks:  # until the route is up end to end
                        assert time.monotonic() < deadline, "no track at the console"
                        publisher.put(track)
                        await asyncio.sleep(0.05)
                    publisher.undeclare()

                # The shot reaches the daemon; its verdict comes back to the console.
                push = asyncio.create_task(link.push_shot(GOOD_SHOT, 10.0))
                while True:
                    sample = await daemon.next_sample(10.0)
                    if sample.key == f"{PREFIX}/shot":
                        break
                daemon.bus.publish_shot_verdict(
                    shot_verdict_body(sample.payload, 1.0, GOOD_SHOT["name"])
                )
                verdict = await push
                assert verdict.accepted and verdict.source == "daemon"
                assert verdict.shot == GOOD_SHOT["name"]

    asyncio.run(scenario())
