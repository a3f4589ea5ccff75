"""MAVLink 2 signing end to end with the mock: signed both ways with one key; a wrong key
or unsigned traffic is ignored; a key file others can read stops the daemon at start."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
from contextlib import asynccontextmanager

import pytest

from cinepilot.adapters.vehicle import LinkSettings, open_vehicle_link
from cinepilot.adapters.zenoh_session import free_tcp_port
from sitl.system import free_udp_port, sim_config_text
from sitl.vehicle import Flavour, MockVehicle, VehicleConfig

pytestmark = pytest.mark.timeout(120)

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def key_file(tmp_path, key: bytes, mode: int = 0o600):  # type: ignore[no-untyped-def]
    path = tmp_path / f"key-{mode:o}-{key[0]}"
    path.write_bytes(key)
    os.chmod(path, mode)
    return path


@asynccontextmanager
async def _link_against(tmp_path, vehicle_key, link_key, allow_unsigned=False):  # type: ignore[no-untyped-def]
    """A started mock signing with ``vehicle_key`` and a link with ``link_key`` (None:
    unsigned) to it; the link is closed and the mock stopped however the test ends."""
    port = free_udp_port()
    vehicle = MockVehicle(VehicleConfig(flavour=Flavour.ARDUPILOT, gcs_port=port,
                                        signing_key=vehicle_key))  # fmt: skip
    vehicle.start()
    settings = LinkSettings(
        connection=f"udpin:127.0.0.1:{port}",
        signing_key_file=None if link_key is None else key_file(tmp_path, link_key),
        signing_allow_unsigned=allow_unsigned,
        allow_flight_commands=True,
        command_timeout_s=0.3,
        command_retries=1,
    )
    link = open_vehicle_link("pymavlink", settings)
    await link.start()
    try:
        yield vehicle, link
    finally:
        await link.close()
        vehicle.stop()


def test_signed_both_ways_with_one_key(tmp_path):
    async def body() -> None:
        async with _link_against(tmp_path, KEY, KEY) as (vehicle, link):
            await link.wait_for(lambda t: t.local_position is not None, 5.0)
            result = await link.set_guided_mode()
            assert result.accepted
            assert vehicle.state.mode == "GUIDED"
            assert vehicle.signature_rejects == 0

    asyncio.run(body())


def test_wrong_key_is_ignored_both_ways(tmp_path):
    async def body() -> None:
        async with _link_against(tmp_path, KEY, OTHER) as (vehicle, link):
            await asyncio.sleep(2.5)
            assert not link.link_alive  # its telemetry fails our signature check
            assert link.telemetry.local_position is None
            assert vehicle.signature_rejects > 0  # and it drops what we sign
            assert vehicle.state.counters.commands == 0

    asyncio.run(body())


def test_unsigned_commands_are_dropped_by_a_signing_vehicle(tmp_path):
    async def body() -> None:
        async with _link_against(tmp_path, KEY, None) as (vehicle, link):
            await asyncio.sleep(2.0)
            with pytest.raises(Exception):  # noqa: B017 - no ack ever comes
                await link.set_guided_mode()
            assert vehicle.state.mode != "GUIDED"
            assert vehicle.signature_rejects > 0

    asyncio.run(body())


def test_daemon_refuses_a_key_file_others_can_read(tmp_path):
    key = key_file(tmp_path, KEY, 0o644)
    text = sim_config_text(free_udp_port(), free_tcp_port())
    text = text.replace(
        "component_id = 191\n", f'component_id = 191\nsigning_key_file = "{key}"\n', 1
    )
    cfg = tmp_path / "signed.toml"
    cfg.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "cinepilot", "run", "-c", str(cfg),
                           "--log-dir", str(tmp_path / "logs")],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert "Traceback" not in out
    # The message says what is wrong and how to fix it.
    assert "group/others" in out and "chmod 600" in out
