"""The daemon's Foxglove output: the scene into the flight log and, when configured, live.

``[foxglove]`` in the config: ``listen = "127.0.0.1:8766"`` starts a Foxglove WebSocket
server (``foxglove-sdk``; Foxglove: *Open connection* -> Foxglove WebSocket ->
``ws://127.0.0.1:8766``) that advertises the channels of
:mod:`cinepilot.recorder.foxglove` and the JSON ``/status``; ``log_scene`` (default on)
writes the same Foxglove channels into the flight log. ``scene_hz`` and ``image_hz``
set their rates; the predicted frame is a PNG drawn off the event loop, at 1 Hz by
default because it costs a few milliseconds.

The output only reads the daemon's state (telemetry, the plan it follows, the tracker's
estimates): it never commands anything and a failure in it is counted, not fatal.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from cinepilot.config.ground import parse_listen
from cinepilot.console.view import CameraPose, TargetNow, add_geometry_points
from cinepilot.core import model
from cinepilot.core.geometry import camera_rpy
from cinepilot.recorder import channels as ch
from cinepilot.recorder import foxglove as fx

if TYPE_CHECKING:
    from cinepilot.daemon.service import Daemon

#: The predicted frame's size relative to the sensor's pixels (480 x 270 by default).
IMAGE_SCALE = 0.5


class FoxgloveOutput:
    """Publishes the daemon's scene at ``scene_hz``; :meth:`run` is one owned task."""

    def __init__(self, daemon: Daemon) -> None:
        self.daemon = daemon
        self.settings = daemon.config.foxglove
        self.server: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self.published: dict[str, int] = dict.fromkeys([*fx.CHANNELS, ch.STATUS], 0)
        self.errors = 0
        self.last_error: str | None = None

    # ------------------------------------------------------------------------- life
    def start(self) -> None:
        """Start the WebSocket server if ``[foxglove] listen`` is set (binds that only)."""
        if self.settings.listen is None:
            return
        import foxglove

        host, port = parse_listen(self.settings.listen)
        cert = key = None
        if self.settings.tls_certificate and self.settings.tls_private_key:
            cert = self.settings.tls_certificate.read_bytes()
            key = self.settings.tls_private_key.read_bytes()
        # Kept: dropping the context closes its channels.
        context = self._context = foxglove.Context()
        for topic, schema in fx.encoded_channels().items():
            self._channels[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=schema.name, encoding=schema.encoding, data=schema.data
                ),
                message_encoding="protobuf",
                context=context,
            )
        self._channels[ch.STATUS] = foxglove.Channel(
            ch.STATUS, schema=dict(ch.DEFAULT_CHANNELS[ch.STATUS]), context=context
        )
        try:
            self.server = foxglove.start_server(
                name=f"cinepilot {self.daemon.config.vehicle.name}",
                host=host,
                port=port,
                context=context,
                tls_cert=cert,
                tls_key=key,
            )
        except (RuntimeError, OSError, ValueError) as exc:
            # A live view that cannot start does not ground the flight: said, and logged.
            self.daemon.event("foxglove", f"cannot serve on {host}:{port}: {exc}")
            return
        self.daemon.event("foxglove", f"Foxglove WebSocket on {host}:{self.server.port}")

    def close(self) -> None:
        if self.server is not None:
            self.server.stop()
            self.server = None
        for channel in self._channels.values():
            channel.close()
        self._channels.clear()
        self._context = None

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.port)

    # -------------------------------------------------------------------------- run
    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / self.settings.scene_hz
        image_every = max(1, round(self.settings.scene_hz / self.settings.image_hz))
        tick = 0
        next_t = loop.time()
        image_task: asyncio.Future[bytes] | None = None
        image_inputs: fx.SceneInputs | None = None
        try:
            while True:
                next_t += period
                await asyncio.sleep(max(0.0, next_t - loop.time()))
                if loop.time() - next_t > period:
                    next_t = loop.time()
                try:
                    inp = self.inputs()
                    self._publish(fx.TRANSFORMS, inp.stamp_s, fx.transforms(inp))
                    self._publish(fx.SCENE, inp.stamp_s, fx.scene(inp))
                    self._publish(fx.PLAN_POSES, inp.stamp_s, fx.plan_poses(inp))
                    cal = fx.calibration(inp, IMAGE_SCALE)
                    if cal is not None:
                        self._publish(fx.CALIBRATION, inp.stamp_s, cal)
                    self._publish_status()
                    if image_task is not None and image_task.done() and image_inputs:
                        png = image_task.result()
                        self._publish(fx.IMAGE, image_inputs.stamp_s, fx.image(image_inputs, png))
                        image_task = None
                    if image_task is None and tick % image_every == 0:
                        # Drawing and PNG-encoding take milliseconds: off the loop.
                        image_inputs = inp
                        script, t_script = self._script_time()
                        image_task = loop.run_in_executor(
                            None, fx.frame_png, inp, script, t_script, IMAGE_SCALE
                        )
                except Exception as exc:  # an observer never takes the service down
                    self.errors += 1
                    self.last_error = repr(exc)
                    if self.errors & (self.errors - 1) == 0:
                        self.daemon.event("foxglove", f"scene not published: {exc!r}")
                tick += 1
        finally:
            if image_task is not None:
                image_task.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await image_task

    def _publish(self, topic: str, stamp_s: float, message: Any) -> None:
        data = message.encode()
        recorder = self.daemon.recorder
        if recorder is not None and self.settings.log_scene:
            recorder.write_encoded(topic, stamp_s, data)
        channel = self._channels.get(topic)
        if channel is not None:
            channel.log(data, log_time=int(max(stamp_s, 0.0) * 1e9))
        self.published[topic] += 1

    def _publish_status(self) -> None:
        channel = self._channels.get(ch.STATUS)
        if channel is None:
            return
        st = self.daemon.status()
        body = {"stamp_s": st.stamp_s, "engaged": st.engaged, "reason": st.reason,
                "state": st.state}  # fmt: skip
        channel.log(json.dumps(body).encode(), log_time=int(max(st.stamp_s, 0.0) * 1e9))
        self.published[ch.STATUS] += 1

    # ------------------------------------------------------------------------ state
    def _script_time(self) -> tuple[Any, float | None]:
        d = self.daemon
        return d.script, d.run_script.time_s(d.now())

    def inputs(self) -> fx.SceneInputs:
        """The scene now, from the daemon's telemetry, plan and tracker."""
        d = self.daemon
        now = d.now()
        tel = d.link.telemetry if d.link is not None else None
        vehicle = rpy = None
        if tel is not None and tel.local_position is not None:
            vehicle = np.array(tel.local_position.position_ned_m, dtype=float)
        if tel is not None and tel.attitude is not None:
            a = tel.attitude
            rpy = (a.roll_rad, a.pitch_rad, a.yaw_rad)
        plan = d.follower.plan
        camera = None
        positions = None
        rotations: list[Any] = []
        if plan is not None:
            x, _ = plan.sample(now)
            r, p, y = camera_rpy(x[model.ROT].reshape(3, 3))
            camera = CameraPose(
                np.array(x[model.P], dtype=float),
                r,
                p,
                y,
                float(x[model.FOCAL]),
                float(x[model.FOCUS]),
                float(x[model.APERTURE]),
            )
            positions = np.asarray(plan.states[:, model.P], dtype=float)
            rotations = [s[model.ROT].reshape(3, 3) for s in plan.states]
        elif vehicle is not None and tel is not None and tel.gimbal is not None:
            g = tel.gimbal
            yaw = g.yaw_earth_rad if g.yaw_earth_rad is not None else (rpy[2] if rpy else 0.0)
            focal, focus, f_number = d.state.lens_now()
            camera = CameraPose(vehicle, g.roll_rad, g.pitch_rad, yaw, focal, focus, f_number)
        targets = []
        geometries = {g.target_id: g for g in d.script.targets}
        for tid, pred in d.tracker.predict_all([now], now).items():
            origin = np.asarray(pred.positions_ned_m[0], dtype=float)
            heading = float(pred.heading_rad[0])
            heading_v = heading if math.isfinite(heading) else None
            points = {n: np.asarray(v[0], dtype=float) for n, v in pred.body_points_ned_m.items()}
            geometry = geometries.get(tid)
            if geometry is not None:
                add_geometry_points(points, geometry, origin, heading_v)
            targets.append(TargetNow(tid, origin, heading_v, points, float(pred.age_s)))
        safety = d.settings.safety
        return fx.SceneInputs(
            stamp_s=now,
            camera_model=d.camera,
            coc_mm=d.config.camera.coc_mm,
            geofence_radius_m=safety.geofence_radius_m,
            min_target_distance_m=safety.min_target_distance_m,
            vehicle_ned_m=vehicle,
            vehicle_rpy_rad=rpy,
            camera=camera,
            plan_positions_ned_m=positions,
            plan_rotations=rotations,
            targets=targets,
        )


__all__ = ["IMAGE_SCALE", "FoxgloveOutput"]
