"""Foxglove: the daemon's live WebSocket server and the well-known schemas in the flight log.

The running system (sitl.system) with ``[foxglove] listen`` on a free loopback port: a
WebSocket client (the Foxglove protocol, as the Foxglove app speaks it) is accepted, sees
the channels advertised and receives scene messages; afterwards the flight log is opened
with the ``mcap`` reader and ``mcap-protobuf-support``'s decoders: every Foxglove channel
is there with its well-known schema and decodes, and the JSON channels are unchanged.
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import struct
from pathlib import Path
from typing import Any

import aiohttp
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from PIL import Image

from cinepilot.adapters.zenoh_session import free_tcp_port
from cinepilot.recorder import channels as ch
from cinepilot.recorder import foxglove as fx
from cinepilot.recorder.reader import read_flight
from sitl.system import flying_system

pytestmark = pytest.mark.timeout(240)

SCHEMAS = {
    fx.TRANSFORMS: "foxglove.FrameTransforms",
    fx.SCENE: "foxglove.SceneUpdate",
    fx.PLAN_POSES: "foxglove.PosesInFrame",
    fx.CALIBRATION: "foxglove.CameraCalibration",
    fx.IMAGE: "foxglove.CompressedImage",
}


def test_live_server_and_flight_log_carry_the_foxglove_scene(tmp_path: Path) -> None:
    port = free_tcp_port()

    def with_foxglove(text: str) -> str:
        return text + f'\n[foxglove]\nlisten = "127.0.0.1:{port}"\nscene_hz = 5.0\nimage_hz = 2.0\n'

    async def scenario() -> None:
        async with flying_system(tmp_path, extra=with_foxglove) as system:
            assert system.daemon.foxglove.port == port
            await live_client(port)
            # The predicted frame is drawn off the loop: wait until a few went out.
            await system.wait(
                lambda: system.daemon.foxglove.published[fx.IMAGE] >= 2, 20.0, "predicted frames"
            )

    asyncio.run(scenario())
    check_log(tmp_path)


async def live_client(port: int) -> None:
    decoders = DecoderFactory()
    async with (
        aiohttp.ClientSession() as http,
        http.ws_connect(
            f"ws://127.0.0.1:{port}", protocols=("foxglove.sdk.v1", "foxglove.websocket.v1")
        ) as ws,
    ):
        channels: dict[str, dict[str, Any]] = {}
        while not set(SCHEMAS) | {ch.STATUS} <= set(channels):
            msg = await asyncio.wait_for(ws.receive(), 10.0)
            assert msg.type == aiohttp.WSMsgType.TEXT
            body = json.loads(msg.data)
            if body["op"] == "serverInfo":
                assert body["name"].startswith("cinepilot")
            if body["op"] == "advertise":
                channels.update({c["topic"]: c for c in body["channels"]})
        for topic, name in SCHEMAS.items():
            assert channels[topic]["schemaName"] == name
            assert channels[topic]["encoding"] == "protobuf"
        assert channels[ch.STATUS]["encoding"] == "json"
        scene = channels[fx.SCENE]
        await ws.send_str(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": scene["id"]}]})
        )
        schema = Schema(
            id=1,
            data=base64.b64decode(scene["schema"]),
            encoding="protobuf",
            name=scene["schemaName"],
        )
        decode = decoders.decoder_for("protobuf", schema)
        assert decode is not None
        ids: set[str] = set()
        while not {"vehicle", "frustum", "target/man", "target/woman"} <= ids:
            msg = await asyncio.wait_for(ws.receive(), 10.0)
            if msg.type != aiohttp.WSMsgType.BINARY:
                continue
            opcode, sub = struct.unpack_from("<BI", msg.data)
            assert (opcode, sub) == (1, 1)  # a message data frame of our subscription
            update = decode(msg.data[13:])
            ids = {e.id for e in update.entities}


def check_log(folder: Path) -> None:
    logs = sorted(folder.glob("flight-*.mcap"))
    assert logs
    seen: dict[str, list[Any]] = {t: [] for t in SCHEMAS}
    with open(logs[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for topic, name in SCHEMAS.items():
            assert names[topic] == name
        # Every channel the log had before is still there, under its name.
        assert set(ch.DEFAULT_CHANNELS) <= set(names)
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(
            topics=list(SCHEMAS)
        ):
            seen[channel.topic].append(decoded)
    for topic in SCHEMAS:
        assert seen[topic], f"no {topic} in the log"
    tf = seen[fx.TRANSFORMS][-1]
    assert {t.child_frame_id for t in tf.transforms} == {fx.VEHICLE, fx.CAMERA}
    assert all(t.parent_frame_id == fx.WORLD for t in tf.transforms)
    last_scene = seen[fx.SCENE][-1]
    ids = {e.id for e in last_scene.entities}
    assert {"vehicle", "frustum", "plan", "geofence", "target/man", "target/woman"} <= ids
    man = next(e for e in last_scene.entities if e.id == "target/man")
    assert len(man.spheres) >= 2 and man.texts[0].text == "man"
    plan = seen[fx.PLAN_POSES][-1]
    assert plan.frame_id == fx.WORLD and len(plan.poses) >= 2
    cal = seen[fx.CALIBRATION][-1]
    image = seen[fx.IMAGE][-1]
    assert image.format == "png" and image.frame_id == fx.CAMERA
    png = Image.open(io.BytesIO(image.data))
    assert png.size == (cal.width, cal.height)
    # The JSON channels read as before, and the recorder's reader skips the protobuf ones.
    topics = {m.channel for m in read_flight(logs[0])}
    assert {ch.STATUS, ch.PLAN, ch.VEHICLE_STATE} <= topics
    assert not topics & set(SCHEMAS)
