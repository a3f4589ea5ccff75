"""The MAVSDK backend of :class:`VehicleLink` (``mavsdk`` 4.x, ``mavsdk.asyncio``).

MAVSDK's blocking calls run in its executor and its subscriptions arrive as async
generators, so the loop never blocks; every subscription is a task of this link and its
generator is closed in ``finally`` (which unsubscribes in the C++ core).

What MAVSDK does differently from the pymavlink backend:

- ``start()`` waits for the first autopilot (MAVSDK builds its plugins per system).
- MAVSDK sends the component's HEARTBEAT itself; ``send_heartbeat`` only counts.
- Offboard setpoints are repeated by MAVSDK at 20 Hz until ``offboard.stop()``, and
  cannot leave yaw out (``include_yaw=False`` is refused).
- MAVLink 2 signing is not exposed by the Python API: a key file is refused with
  :class:`SigningNotSupportedError`.
- The gimbal is commanded through ``GimbalAsync`` in STREAM mode, one message per call:
  ArduPilot gets rates (P-term on the measured attitude), PX4 angles (MAVSDK's
  ``set_angles`` carries no feed-forward rate).
- Zoom to a focal length and focus in metres go as raw commands through MAVSDK's
  ``MavlinkDirect`` (``CameraAsync.zoom_range`` is a percentage), as does ``command()``.
- Camera information/settings and the GPS global origin are not read.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import AsyncGenerator, Callable, Sequence
from typing import Any

from cinepilot.adapters.backend import LinkBackend
from cinepilot.adapters.checks import (
    check_gimbal_command,
    check_lens,
    check_setpoint,
    require_finite,
)
from cinepilot.adapters.errors import (
    BackendUnavailableError,
    CommandTimeoutError,
    LinkClosedError,
    SigningNotSupportedError,
    VehicleLinkError,
)
from cinepilot.adapters.gimbal_frames import GimbalReportFrame, gimbal_angle_target, wrap_pi
from cinepilot.adapters.link import Clock
from cinepilot.adapters.mavlink_records import text
from cinepilot.adapters.settings import LinkSettings
from cinepilot.adapters.telemetry import (
    MAV_RESULT_ACCEPTED,
    AttitudeEuler,
    CameraResult,
    CommandResult,
    GeoPoint,
    GimbalAttitude,
    GimbalManagerStatus,
    GlobalPosition,
    LandedState,
    LocalPositionNed,
)
from cinepilot.control.commands import GimbalCommand, VehicleSetpoint

# MAVLink numbers used here (common.xml), to keep pymavlink out of this backend.
_MAV_CMD_DO_SET_MODE = 176
_MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE = 1001
_MAV_CMD_SET_CAMERA_ZOOM = 531
_MAV_CMD_SET_CAMERA_FOCUS = 532
_MAV_CMD_COMPONENT_ARM_DISARM = 400
_MAV_CMD_NAV_TAKEOFF = 22
_MAV_CMD_NAV_LAND = 21
_ZOOM_TYPE_FOCAL_LENGTH = 3
_FOCUS_TYPE_METERS = 3
_MAV_RESULT_FAILED = 4
_MAV_RESULT_DENIED = 2
_COMMAND_NAMES = {
    _MAV_CMD_DO_SET_MODE: "MAV_CMD_DO_SET_MODE",
    _MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE: "MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE",
    _MAV_CMD_SET_CAMERA_ZOOM: "MAV_CMD_SET_CAMERA_ZOOM",
    _MAV_CMD_SET_CAMERA_FOCUS: "MAV_CMD_SET_CAMERA_FOCUS",
    _MAV_CMD_COMPONENT_ARM_DISARM: "MAV_CMD_COMPONENT_ARM_DISARM",
    _MAV_CMD_NAV_TAKEOFF: "MAV_CMD_NAV_TAKEOFF",
    _MAV_CMD_NAV_LAND: "MAV_CMD_NAV_LAND",
}


def _command_name(command_id: int) -> str:
    return _COMMAND_NAMES.get(command_id, f"MAV_CMD_{command_id}")


class MavsdkLink(LinkBackend):
    """:class:`VehicleLink` over MAVSDK; connection strings like ``udpin://127.0.0.1:P``."""

    task_prefix = "mavsdk-link"

    def __init__(self, settings: LinkSettings, clock: Clock = time.monotonic) -> None:
        super().__init__(settings, clock)
        self._takeoff_altitude_error: str | None = None
        if settings.signing_key_file is not None:
            raise SigningNotSupportedError(
                "the MAVSDK backend cannot sign MAVLink 2 traffic; use backend 'pymavlink'"
            )
        self._mavsdk: Any = None
        self._system: Any = None
        self._plugins: dict[str, Any] = {}
        self._gimbal_id = 0

    # ----------------------------------------------------------------- lifecycle
    async def start(self, autopilot_timeout_s: float = 10.0) -> None:
        """Connect and wait up to ``autopilot_timeout_s`` for the autopilot."""
        if self._mavsdk is not None or self._closed:
            raise LinkClosedError("link already started or closed; make a new one")
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.camera import CameraAsync
        from mavsdk.asyncio.plugins.gimbal import GimbalAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        from mavsdk.logging import log_subscribe

        # MAVSDK prints coloured logs to stdout unless a subscriber claims them.
        log_subscribe(lambda *_args: True)
        s = self.settings
        self._loop = asyncio.get_running_loop()
        config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        config.system_id = s.own_system
        config.component_id = s.source_component
        self._mavsdk = Mavsdk(config)
        try:
            await self._mavsdk.add_any_connection(s.connection)
        except MavsdkError as exc:
            raise BackendUnavailableError(f"MAVSDK connection {s.connection!r}: {exc}") from exc
        system = await self._mavsdk.first_autopilot(timeout_s=autopilot_timeout_s)
        if system is None:
            raise BackendUnavailableError(
                f"MAVSDK: no autopilot on {s.connection!r} within {autopilot_timeout_s} s"
            )
        self._system = system
        self._plugins = {
            "telemetry": TelemetryAsync(system),
            "offboard": OffboardAsync(system),
            "gimbal": GimbalAsync(system),
            "camera": CameraAsync(system),
            "action": ActionAsync(system),
            "direct": MavlinkDirectAsync(system),
        }
        tel = self._plugins["telemetry"]
        gim = self._plugins["gimbal"]
        direct = self._plugins["direct"]
        follow: list[tuple[str, AsyncGenerator[Any, None], Callable[[Any, float], None]]] = [
            ("heartbeat", direct.subscribe_message("HEARTBEAT"), self._on_heartbeat),
            ("posvel", tel.subscribe_position_velocity_ned(), self._on_position_velocity),
            ("attitude", tel.subscribe_attitude_euler(), self._on_attitude),
            ("position", tel.subscribe_position(), self._on_position),
            ("home", tel.subscribe_home(), self._on_home),
            ("landed", tel.subscribe_landed_state(), self._on_landed),
            ("gimbals", gim.subscribe_gimbal_list(), self._on_gimbal_list),
            ("gimbal", gim.subscribe_attitude(), self._on_gimbal_attitude),
            ("gimbal-control", gim.subscribe_control_status(), self._on_gimbal_control),
            ("acks", direct.subscribe_message("COMMAND_ACK"), self._on_ack),
            # The gimbal plugin reports nothing for a mount on the autopilot's own component
            # (ArduPilot): the raw status fills in then.
            (
                "gimbal-device",
                direct.subscribe_message("GIMBAL_DEVICE_ATTITUDE_STATUS"),
                self._on_gimbal_device,
            ),
            # Arming readiness, read the way the pymavlink backend reads it.
            ("sys-status", direct.subscribe_message("SYS_STATUS"), self._record("SYS_STATUS")),
            (
                "ekf",
                direct.subscribe_message("EKF_STATUS_REPORT"),
                self._record("EKF_STATUS_REPORT"),
            ),
            ("statustext", direct.subscribe_message("STATUSTEXT"), self._on_status_text),
        ]
        for name, stream, apply in follow:
            self._spawn(self._follow(stream, apply), name)
        self._spawn(self._request_rates(), "rates")

    async def close(self) -> None:
        if self._closed:
            return
        await self._stop_tasks()
        if self._mavsdk is not None:
            # destroy() joins MAVSDK's threads: keep it off the loop thread.
            await asyncio.to_thread(self._mavsdk.destroy)
        self._notify()

    async def _follow(
        self, stream: AsyncGenerator[Any, None], apply: Callable[[Any, float], None]
    ) -> None:
        try:
            async for item in stream:
                apply(item, self._clock())
                self._notify()
        finally:
            await stream.aclose()  # unsubscribes in MAVSDK

    async def _request_rates(self) -> None:
        from mavsdk.asyncio import MavsdkError

        tel = self._plugins["telemetry"]
        fast, slow = self.settings.fast_stream_rate_hz, self.settings.slow_stream_rate_hz
        for request, rate in (
            (tel.set_rate_position_velocity_ned, fast),
            (tel.set_rate_attitude_euler, fast),
            (tel.set_rate_position, slow),
            (tel.set_rate_landed_state, slow),
            (tel.set_rate_home, slow),
        ):
            self._bump("stream_requests")
            try:
                await request(rate)
            except MavsdkError:
                continue  # the default rate then; telemetry still flows
        # SYS_STATUS and (ArduPilot) EKF_STATUS_REPORT say whether the vehicle can arm;
        # ArduPilot sends nothing it was not asked for.
        for msgid in (1.0, 193.0):  # SYS_STATUS, EKF_STATUS_REPORT
            self._bump("stream_requests")
            try:
                await self.command(511, (msgid, 1e6 / slow, 0.0, 0.0, 0.0, 0.0, 0.0))
            except VehicleLinkError:
                continue  # PX4 has no EKF_STATUS_REPORT
        # The gimbal's attitude is not a telemetry-plugin stream: ask for it like the
        # pymavlink backend does, from the autopilot, else from the gimbal device.
        interval_us = 1e6 / fast
        gimbal_status_id = 285.0  # GIMBAL_DEVICE_ATTITUDE_STATUS
        for component in (self.settings.target_component, self.settings.gimbal_component):
            self._bump("stream_requests")
            try:
                result = await self.command(
                    511, (gimbal_status_id, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0), component
                )
            except VehicleLinkError:
                continue
            if result.accepted:
                break

    def _plugin(self, name: str) -> Any:
        if self._system is None or self._closed:
            raise LinkClosedError("vehicle link is not open")
        return self._plugins[name]

    # ----------------------------------------------------------------- telemetry

    def _record(self, kind: str) -> Callable[[Any, float], None]:
        """The handler of a raw message that is only a record (SYS_STATUS, ...)."""

        def apply(msg: Any, now: float) -> None:
            if msg.system_id == self.settings.target_system:
                fields = json.loads(msg.fields_json)
                self._apply_record(kind, fields, now, int(msg.component_id))

        return apply

    def _on_status_text(self, msg: Any, now: float) -> None:
        if msg.system_id == self.settings.target_system:
            self._status_text(text(json.loads(msg.fields_json).get("text", "")))

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        self._bump("messages_received")
        f = json.loads(msg.fields_json)
        system, component = int(msg.system_id), int(msg.component_id)
        self._note_heard(system, component, int(f.get("type", 0)), int(f.get("autopilot", 0)), now)
        if system == self.settings.target_system:
            self._heartbeat_from(component, f, now)

    def _on_position_velocity(self, pv: Any, now: float) -> None:
        p, v = pv.position, pv.velocity
        self._set(
            local_position=LocalPositionNed(
                received_s=now,
                position_ned_m=(p.north_m, p.east_m, p.down_m),
                velocity_ned_m_s=(v.north_m_s, v.east_m_s, v.down_m_s),
            )
        )

    def _on_attitude(self, e: Any, now: float) -> None:
        self._set(
            attitude=AttitudeEuler(
                received_s=now,
                roll_rad=math.radians(e.roll_deg),
                pitch_rad=math.radians(e.pitch_deg),
                yaw_rad=wrap_pi(math.radians(e.yaw_deg)),
                yaw_rate_rad_s=0.0,  # not in MAVSDK's Euler angle
            )
        )

    def _on_position(self, p: Any, now: float) -> None:
        self._set(
            global_position=GlobalPosition(
                received_s=now,
                latitude_deg=p.latitude_deg,
                longitude_deg=p.longitude_deg,
                altitude_amsl_m=p.absolute_altitude_m,
                relative_altitude_m=p.relative_altitude_m,
                heading_rad=None,
            )
        )

    def _on_home(self, h: Any, now: float) -> None:
        self._set(home=GeoPoint(now, h.latitude_deg, h.longitude_deg, h.absolute_altitude_m))

    def _on_landed(self, state: Any, now: float) -> None:
        # MAVSDK's LandedState numbers are MAV_LANDED_STATE's.
        try:
            self._set(landed_state=LandedState(int(state)))
        except ValueError:
            self._set(landed_state=LandedState.UNDEFINED)

    def _on_gimbal_list(self, gimbals: Any, now: float) -> None:
        items = list(gimbals.gimbals)
        if items:
            self._gimbal_id = int(items[0].gimbal_id)

    def _on_gimbal_attitude(self, a: Any, now: float) -> None:
        north, forward = a.euler_angle_north, a.euler_angle_forward
        yaw_north_deg = north.yaw_deg
        if not math.isfinite(yaw_north_deg) and math.isfinite(forward.yaw_deg):
            # A device reporting in the vehicle frame (ArduPilot): MAVSDK leaves the north
            # angles unset, so add the vehicle's own yaw.
            att = self._t.attitude
            if att is None:
                return
            yaw_north_deg = math.degrees(att.yaw_rad) + forward.yaw_deg
        pitch_deg = north.pitch_deg if math.isfinite(north.pitch_deg) else forward.pitch_deg
        roll_deg = north.roll_deg if math.isfinite(north.roll_deg) else forward.roll_deg
        if not (math.isfinite(pitch_deg) and math.isfinite(yaw_north_deg)):
            return
        self._set(
            gimbal=GimbalAttitude(
                received_s=now,
                gimbal_device_id=int(a.gimbal_id),
                roll_rad=math.radians(roll_deg if math.isfinite(roll_deg) else 0.0),
                pitch_rad=math.radians(pitch_deg),
                yaw_earth_rad=wrap_pi(math.radians(yaw_north_deg)),
                yaw_body_rad=(
                    wrap_pi(math.radians(forward.yaw_deg))
                    if math.isfinite(forward.yaw_deg)
                    else None
                ),
                yaw_in_earth_frame=True,  # MAVSDK resolves the frame flags itself
                flags=0,
            )
        )

    def _on_gimbal_device(self, msg: Any, now: float) -> None:
        if msg.system_id != self.settings.target_system:
            return
        gim = self._t.gimbal
        if gim is not None and now - gim.received_s < 0.5 and gim.flags == 0:
            return  # the gimbal plugin is reporting: keep its resolved angles
        f = json.loads(msg.fields_json)
        component = int(msg.component_id)
        self._gimbal_status(
            now,
            int(f.get("gimbal_device_id", 0)) or component,
            [float(v) for v in f.get("q", ())],
            int(f.get("flags", 0)),
            self._report_frame(component),
        )

    def _report_frame(self, component: int) -> GimbalReportFrame:
        """How to read a raw attitude status from ``component``: the profile's rule, with
        the mount's parameters unread (MAVSDK's parameter plugin cannot be used on this link
        before the autopilot is discovered)."""
        from_autopilot = component == self.settings.target_component
        return self.profile.gimbal_report_frame(
            self.settings.gimbal_report_frame, from_autopilot
        ).frame

    def _on_gimbal_control(self, c: Any, now: float) -> None:
        self._set(
            gimbal_status=GimbalManagerStatus(
                received_s=now,
                gimbal_device_id=int(c.gimbal_id),
                primary_control=(int(c.sysid_primary_control), int(c.compid_primary_control)),
                secondary_control=(
                    int(c.sysid_secondary_control),
                    int(c.compid_secondary_control),
                ),
                flags=0,
            )
        )

    def _on_ack(self, msg: Any, now: float) -> None:
        if msg.system_id == self.settings.target_system:
            self._bump("acks_received")

    # ---------------------------------------------------------------- commands
    async def _command_to(
        self, command_id: int, params: Sequence[float], comp: int
    ) -> CommandResult:
        """COMMAND_LONG through MAVSDK's MavlinkDirect, which retries and waits."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectError, MavlinkMessage

        direct = self._plugin("direct")
        s = self.settings
        name = _command_name(command_id)
        p = self._command_params(name, params)
        fields = {
            "target_system": s.target_system,
            "target_component": comp,
            "command": command_id,
            "confirmation": 0,
            **{f"param{i + 1}": v for i, v in enumerate(p)},
        }
        message = MavlinkMessage(
            "COMMAND_LONG",
            s.own_system,
            s.source_component,
            s.target_system,
            comp,
            json.dumps(fields),
        )
        self._bump("commands_sent")
        try:
            ack = await direct.send_command(message)
        except MavlinkDirectError as exc:
            self._bump("command_timeouts")
            raise CommandTimeoutError(
                f"{name}{tuple(p)} to {s.target_system}/{comp}: no COMMAND_ACK ({exc})"
            ) from exc
        ack_fields = json.loads(ack.fields_json)
        code, progress = int(ack_fields["result"]), int(ack_fields.get("progress", 0))
        return self._result(command_id, name, code, comp, p, progress)

    async def _plugin_call(
        self, command_id: int, component: int, call: Callable[[], Any], args: tuple[float, ...]
    ) -> CommandResult:
        """Run a MAVSDK plugin call and express its outcome as a CommandResult."""
        from mavsdk.asyncio import MavsdkError

        self._bump("commands_sent")
        code = MAV_RESULT_ACCEPTED
        detail = ""
        try:
            await call()
        except MavsdkError as exc:
            # MAVSDK reports its own result enum, not MAV_RESULT: DENIED stands for
            # "refused", FAILED for everything else (timeouts, no system, ...).
            result_enum = getattr(exc, "result", None)
            detail = getattr(result_enum, "name", str(exc))
            code = _MAV_RESULT_DENIED if "DENIED" in detail else _MAV_RESULT_FAILED
        return self._result(
            command_id, _command_name(command_id), code, component, args, detail=detail
        )

    # ------------------------------------------------------------ domain verbs
    async def send_heartbeat(self) -> None:
        # MAVSDK sends this component's HEARTBEAT at 1 Hz by itself.
        self._plugin("telemetry")
        self._bump("heartbeats_sent")

    async def send_setpoint(self, setpoint: VehicleSetpoint, include_yaw: bool = True) -> None:
        from mavsdk.asyncio.plugins.offboard import AccelerationNed, PositionNedYaw, VelocityNedYaw

        offboard = self._plugin("offboard")
        pos, vel, acc, yaw = self._checked(lambda: check_setpoint(setpoint))
        if not include_yaw:
            raise BackendUnavailableError("MAVSDK offboard setpoints always carry a yaw")
        yaw_deg = math.degrees(yaw)
        await offboard.set_position_velocity_acceleration_ned(
            PositionNedYaw(*pos, yaw_deg), VelocityNedYaw(*vel, yaw_deg), AccelerationNed(*acc)
        )
        self._bump("setpoints_sent")

    async def take_gimbal_control(self) -> CommandResult:
        from mavsdk.asyncio.plugins.gimbal import ControlMode

        return await self._configure_gimbal(lambda g, gid: g.take_control(gid, ControlMode.PRIMARY))

    async def release_gimbal_control(self) -> CommandResult:
        return await self._configure_gimbal(lambda g, gid: g.release_control(gid))

    async def _configure_gimbal(self, call: Callable[[Any, int], Any]) -> CommandResult:
        """A gimbal plugin call on the current gimbal, reported as DO_GIMBAL_MANAGER_CONFIGURE."""
        gimbal = self._plugin("gimbal")
        self._bump("gimbal_commands_sent")
        gid = self._gimbal_id
        return await self._plugin_call(
            _MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
            self.settings.target_component,
            lambda: call(gimbal, gid),
            (float(gid),),
        )

    async def set_gimbal(self, command: GimbalCommand) -> None:
        from mavsdk.asyncio.plugins.gimbal import GimbalMode, SendMode

        gimbal = self._plugin("gimbal")
        self._checked(lambda: check_gimbal_command(command))
        # Angle targets with an earth-frame yaw on both autopilots (GIMBAL_MANAGER_SET_
        # ATTITUDE, rates unset): ArduPilot and PX4 point the mount at them directly.
        frame = self._report_frame(self.settings.target_component)
        servo_mount = self.profile.precompensates_servo_mount(frame)
        roll, pitch, yaw = gimbal_angle_target(
            command, servo_mount, self._t.attitude, self._clock()
        )
        await gimbal.set_angles(
            self._gimbal_id,
            math.degrees(roll),
            math.degrees(pitch),
            math.degrees(yaw),
            GimbalMode.YAW_LOCK,
            SendMode.STREAM,
        )
        self._bump("gimbal_commands_sent")

    async def set_camera_zoom_focus(
        self, focal_length_mm: float, focus_distance_m: float
    ) -> CameraResult:
        self._plugin("direct")
        self._checked(lambda: check_lens(focal_length_mm, focus_distance_m))
        cam = self.settings.camera_component
        self._bump("camera_commands_sent", 2)
        zoom = await self.command(
            _MAV_CMD_SET_CAMERA_ZOOM, (_ZOOM_TYPE_FOCAL_LENGTH, focal_length_mm), cam
        )
        focus = await self.command(
            _MAV_CMD_SET_CAMERA_FOCUS, (_FOCUS_TYPE_METERS, focus_distance_m), cam
        )
        return CameraResult(zoom=zoom, focus=focus)

    async def arm(self) -> CommandResult:
        self._require_flight_commands("arm")
        action = self._plugin("action")
        return await self._plugin_call(
            _MAV_CMD_COMPONENT_ARM_DISARM, self.settings.target_component, action.arm, (1.0,)
        )

    async def disarm(self) -> CommandResult:
        self._require_flight_commands("disarm")
        action = self._plugin("action")
        return await self._plugin_call(
            _MAV_CMD_COMPONENT_ARM_DISARM, self.settings.target_component, action.disarm, (0.0,)
        )

    async def set_guided_mode(self) -> CommandResult:
        """A firmware whose guided mode needs a live setpoint stream (PX4's OFFBOARD):
        ``offboard.start()``, which needs ``send_setpoint`` first; else DO_SET_MODE."""
        self._require_flight_commands("set_guided_mode")
        profile = self.profile
        if not profile.streams_before_guided:
            return await self.command(_MAV_CMD_DO_SET_MODE, profile.guided_mode_params)
        offboard = self._plugin("offboard")
        params = tuple(float(v) for v in profile.guided_mode_params)
        return await self._plugin_call(
            _MAV_CMD_DO_SET_MODE, self.settings.target_component, offboard.start, params
        )

    async def takeoff(self, altitude_m: float) -> CommandResult:
        self._require_flight_commands("takeoff")
        require_finite("takeoff", altitude_m=altitude_m)
        action = self._plugin("action")

        async def go() -> None:
            # The altitude is a parameter (MIS_TAKEOFF_ALT); an autopilot without parameter
            # support refuses it, and the takeoff then climbs to its default altitude.
            from mavsdk.asyncio.plugins.action import ActionError

            try:
                await action.set_takeoff_altitude(altitude_m)
            except ActionError as exc:
                self._takeoff_altitude_error = str(exc)
            await action.takeoff()

        return await self._plugin_call(
            _MAV_CMD_NAV_TAKEOFF, self.settings.target_component, go, (altitude_m,)
        )

    async def land(self) -> CommandResult:
        self._require_flight_commands("land")
        action = self._plugin("action")
        return await self._plugin_call(
            _MAV_CMD_NAV_LAND, self.settings.target_component, action.land, ()
        )
