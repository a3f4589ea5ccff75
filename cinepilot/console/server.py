"""``cinepilot console``'s web server (aiohttp): one page, its API and a WebSocket.

Endpoints (stable, for scripts and tests):

- ``GET /api/status``: the latest ``cinepilot/status/1`` object; 503 until one arrived;
- ``GET /api/plan``: the latest ``cinepilot/plan/1`` object; 503 until one arrived;
- ``POST /api/shot``: body a ``[shots]`` table as JSON; validated like ``cinepilot
  check``, then sent as ``cinepilot/shot/1``; answers ``{"accepted": bool, "issues":
  [...], "source": "validator"|"daemon"|"timeout", "shot": name}`` (504 on a timeout);
- ``POST /api/validate``: the same checks without sending: ``{"valid", "issues"}``;
- ``GET /api/view``: what the page draws (frame, map, timeline, health), once;
- ``GET /api/config``: targets and their body points, presets, focus modes, the camera,
  the current ``[shots]`` table: what the shot editor offers;
- ``GET /ws``: a WebSocket that pushes ``/api/view`` at ``view_hz`` (4 Hz by default).

The server binds only the address it is given. Anything but loopback is refused unless
``[console]`` names a TLS certificate and a credentials file; with credentials, every
request needs HTTP basic auth. Requests whose Host is not the address served, and
cross-origin POSTs and WebSockets, are refused (another web page in the director's
browser must not be able to send shots to a console on 127.0.0.1).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import hmac
import json
import ssl
import stat
import time
from collections.abc import Awaitable, Callable
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web

from cinepilot.config.ground import is_loopback
from cinepilot.config.model import CinepilotConfig
from cinepilot.console.link import GroundLink, GroundLinkError, cancel_and_wait
from cinepilot.console.view import (
    TargetNow,
    camera_pose_at,
    frame_view,
    map_view,
    target_points_ned,
    timeline_view,
)
from cinepilot.messages.strict_json import finite_or_null
from cinepilot.shots.presets import PRESETS

_STATIC = ("index.html", "console.js", "console.css")
_CONTENT_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}
#: Largest request body accepted (a [shots] table), bytes.
MAX_BODY_BYTES = 256 * 1024
FOCUS_MODES = ("relative", "isolate", "deep", "rack", "explicit")


class ConsoleError(RuntimeError):
    """The console cannot serve as configured (address, TLS, credentials)."""


def check_listen(config: CinepilotConfig, host: str) -> None:
    """Refuse a non-loopback ``host`` unless the config names TLS and credentials."""
    if is_loopback(host) or config.console.secured:
        return
    raise ConsoleError(
        f"refusing to serve on {host!r}, which is not loopback: set [console] "
        "tls_certificate, tls_private_key and credentials_file for a network address, "
        "or listen on 127.0.0.1"
    )


def read_credentials(path: Path) -> tuple[str, str]:
    """The ``user:password`` line of a credentials file that only its owner can read."""
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConsoleError(f"credentials file {path}: {exc}") from exc
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ConsoleError(f"credentials file {path} is readable by others: chmod 600 it")
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            user, sep, password = line.partition(":")
            if sep and user and password:
                return user, password
    raise ConsoleError(f"credentials file {path}: no 'user:password' line")


def ssl_context(config: CinepilotConfig) -> ssl.SSLContext | None:
    c = config.console
    if c.tls_certificate is None or c.tls_private_key is None:
        return None
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        ctx.load_cert_chain(str(c.tls_certificate), str(c.tls_private_key))
    except (OSError, ssl.SSLError) as exc:
        raise ConsoleError(f"TLS certificate/key: {exc}") from exc
    return ctx


def _static(name: str) -> bytes:
    return resources.files("cinepilot.console").joinpath("static").joinpath(name).read_bytes()


class ConsoleServer:
    """The web page of one :class:`GroundLink`; :meth:`start` binds, :meth:`close` stops."""

    def __init__(
        self,
        config: CinepilotConfig,
        link: GroundLink,
        host: str,
        port: int,
        *,
        view_hz: float = 4.0,
    ) -> None:
        check_listen(config, host)
        self.config = config
        self.link = link
        self.host, self.port = host, port
        self.view_hz = view_hz
        self._ssl = ssl_context(config)
        c = config.console
        self._credentials = (
            read_credentials(c.credentials_file) if c.credentials_file is not None else None
        )
        self._runner: web.AppRunner | None = None
        self._sockets: set[web.WebSocketResponse] = set()
        self._task: asyncio.Task[None] | None = None
        self._seq = 0
        self._camera = config.camera_model()
        self.bound_port: int | None = None

    # ------------------------------------------------------------------------- life
    @property
    def url(self) -> str:
        scheme = "https" if self._ssl else "http"
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{scheme}://{host}:{self.bound_port or self.port}/"

    def app(self) -> web.Application:
        app = web.Application(middlewares=[self._guard], client_max_size=MAX_BODY_BYTES)
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._file)
        app.router.add_get("/api/status", self._status)
        app.router.add_get("/api/plan", self._plan)
        app.router.add_get("/api/view", self._view)
        app.router.add_get("/api/config", self._config)
        app.router.add_post("/api/shot", self._shot)
        app.router.add_post("/api/validate", self._validate)
        app.router.add_get("/ws", self._ws)
        return app

    async def start(self) -> None:
        self._runner = web.AppRunner(self.app(), access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port, ssl_context=self._ssl)
        try:
            await site.start()
        except OSError as exc:
            await self._runner.cleanup()
            self._runner = None
            raise ConsoleError(f"cannot listen on {self.host}:{self.port}: {exc}") from exc
        server = getattr(site, "_server", None)
        sockets = getattr(server, "sockets", None) or []
        self.bound_port = int(sockets[0].getsockname()[1]) if sockets else self.port
        self._task = asyncio.create_task(self._broadcast())

    async def close(self) -> None:
        await cancel_and_wait(self._task)
        self._task = None
        for ws in list(self._sockets):
            await ws.close()
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    # ------------------------------------------------------------------------ guard
    def _allowed_hosts(self) -> set[str]:
        port = self.bound_port or self.port
        names = {self.host, f"[{self.host}]"}
        if is_loopback(self.host):
            names |= {"127.0.0.1", "localhost", "[::1]"}
        return {f"{n}:{port}" for n in names}

    @web.middleware
    async def _guard(
        self, request: web.Request, handler: Callable[[web.Request], Awaitable[web.StreamResponse]]
    ) -> web.StreamResponse:
        if request.host not in self._allowed_hosts():
            # DNS rebinding: a page on another name resolving to us.
            return web.json_response({"error": f"host {request.host!r} not served"}, status=421)
        origin = request.headers.get("Origin")
        guarded = request.method != "GET" or request.path == "/ws"
        if origin is not None and guarded and urlsplit(origin).netloc != request.host:
            return web.json_response({"error": "cross-origin request refused"}, status=403)
        if self._credentials is not None and not self._authorised(request):
            return web.Response(
                status=401,
                text="credentials needed",
                headers={"WWW-Authenticate": 'Basic realm="cinepilot console"'},
            )
        return await handler(request)

    def _authorised(self, request: web.Request) -> bool:
        if self._credentials is None:
            return True
        header = request.headers.get("Authorization", "")
        if not header.startswith("Basic "):
            return False
        try:
            user, _, password = base64.b64decode(header[6:]).decode().partition(":")
        except (ValueError, UnicodeDecodeError):
            return False
        want_user, want_password = self._credentials
        ok_user = hmac.compare_digest(user.encode(), want_user.encode())
        ok_password = hmac.compare_digest(password.encode(), want_password.encode())
        return ok_user and ok_password

    # ------------------------------------------------------------------------ pages
    async def _index(self, request: web.Request) -> web.Response:
        return web.Response(body=_static("index.html"), content_type="text/html")

    async def _file(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in _STATIC:
            raise web.HTTPNotFound()
        return web.Response(body=_static(name), content_type=_CONTENT_TYPES[Path(name).suffix])

    # -------------------------------------------------------------------------- api
    async def _status(self, request: web.Request) -> web.Response:
        status = self.link.status
        if status is None:
            return web.json_response({"error": "no status from the daemon yet"}, status=503)
        return web.json_response(status)

    async def _plan(self, request: web.Request) -> web.Response:
        plan = self.link.plan
        if plan is None:
            return web.json_response({"error": "no plan from the daemon yet"}, status=503)
        return web.json_response(plan)

    async def _view(self, request: web.Request) -> web.Response:
        return web.json_response(self.view())

    async def _config(self, request: web.Request) -> web.Response:
        script = self.link.script
        targets = [
            {"id": t.id, "kind": t.kind,
             "points": list(script.target(t.id).point_names())}
            for t in self.config.targets
        ]  # fmt: skip
        return web.json_response({
            "vehicle": self.config.vehicle.name,
            "key_prefix": self.config.key_prefix(),
            "camera": {"width_px": self._camera.width_px, "height_px": self._camera.height_px},
            "targets": targets,
            "presets": [{"name": p.name, "description": p.description} for p in PRESETS.values()],
            "focus_modes": list(FOCUS_MODES),
            "shots": self.link.shots_table,
        })  # fmt: skip

    async def _table(self, request: web.Request) -> dict[str, Any] | web.Response:
        try:
            body = await request.json(loads=_strict_loads)
        except (ValueError, UnicodeDecodeError) as exc:
            return web.json_response({"accepted": False, "valid": False, "issues": [
                {"path": "(body)", "value": "-", "message": f"not JSON: {exc}",
                 "text": f"(body): not JSON: {exc}"}]}, status=400)  # fmt: skip
        if not isinstance(body, dict):
            message = "the body must be a [shots] table as a JSON object"
            return web.json_response({"accepted": False, "valid": False, "issues": [
                {"path": "shots", "value": "-", "message": message,
                 "text": f"shots: {message}"}]}, status=400)  # fmt: skip
        return body

    async def _validate(self, request: web.Request) -> web.Response:
        table = await self._table(request)
        if isinstance(table, web.Response):
            return table
        issues = await self.link.validate(table)
        return web.json_response({"valid": not issues, "issues": [i.as_dict() for i in issues]})

    async def _shot(self, request: web.Request) -> web.Response:
        table = await self._table(request)
        if isinstance(table, web.Response):
            return table
        try:
            verdict = await self.link.push_shot(table)
        except GroundLinkError as exc:
            return web.json_response({"accepted": False, "source": "link", "issues": [
                {"path": "(link)", "value": "-", "message": str(exc),
                 "text": str(exc)}]}, status=503)  # fmt: skip
        body = verdict.as_dict()
        self._last_verdict = body
        return web.json_response(body, status=504 if verdict.source == "timeout" else 200)

    _last_verdict: dict[str, Any] | None = None

    # -------------------------------------------------------------------- websocket
    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        self._sockets.add(ws)
        try:
            await ws.send_str(json.dumps(self.view(), allow_nan=False))
            async for msg in ws:  # the page sends nothing that matters; drain until closed
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._sockets.discard(ws)
        return ws

    async def _broadcast(self) -> None:
        period = 1.0 / self.view_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            next_t += period
            await asyncio.sleep(max(0.0, next_t - loop.time()))
            if not self._sockets:
                continue
            text = json.dumps(self.view(), allow_nan=False)
            for ws in list(self._sockets):
                if ws.closed:
                    self._sockets.discard(ws)
                    continue
                with contextlib.suppress(ConnectionError, RuntimeError):
                    await ws.send_str(text)

    # ------------------------------------------------------------------------- view
    def view(self) -> dict[str, Any]:
        """Everything the page draws, computed now (a few milliseconds)."""
        self._seq += 1
        link = self.link
        status = link.status
        now = link.daemon_now_s()
        age = link.status_age_s()
        script_time = None
        if status is not None and isinstance(status.get("script_time_s"), int | float):
            script_time = float(status["script_time_s"]) + (age or 0.0)
        plan = link.plan
        pose = camera_pose_at(plan, now) if plan is not None and now is not None else None
        mono = time.monotonic()
        targets: list[TargetNow] = []
        geometries = {g.target_id: g for g in link.script.targets}
        for tid, seen in sorted(link.tracks.items()):
            t_track = now if now is not None else seen.track.stamp_s
            got = target_points_ned(seen.track, geometries.get(tid), t_track)
            if got is None:
                continue
            origin, heading, points = got
            targets.append(TargetNow(tid, origin, heading, points, mono - seen.received_s))
        vehicle = status.get("position_ned_m") if status is not None else None
        frame = frame_view(
            self._camera, link.script, script_time, pose, targets, self.config.camera.coc_mm
        )
        frame["seq"] = self._seq
        return finite_or_null({
            "seq": self._seq,
            "connected": status is not None and age is not None and age < 3.0,
            "status_age_s": age,
            "daemon_time_s": now,
            "status": status,
            "plan_kind": None if plan is None else plan.get("kind"),
            "frame": frame,
            "map": map_view(self.config, plan, pose,
                            vehicle if isinstance(vehicle, list) else None, targets),
            "timeline": {
                **timeline_view(link.script, script_time),
                # A script pushed before this console started: its name only.
                "known": status is None or status.get("shot") == link.script.name,
                "daemon_shot": None if status is None else status.get("shot"),
            },
            "verdict": self._last_verdict or link.last_verdict,
            "counters": dict(link.counters),
        })  # fmt: skip


def _strict_loads(text: str) -> Any:
    def refuse(name: str) -> Any:
        raise ValueError(f"{name} is not JSON")

    return json.loads(text, parse_constant=refuse)


__all__ = ["ConsoleError", "ConsoleServer", "check_listen", "read_credentials", "ssl_context"]
