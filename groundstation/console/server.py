"""The operator console's web server: aiohttp on its own thread and event loop, never in the tick.

Routes (``docs/console.md``):

* ``GET /`` and ``/static/*``: the page (HTML/JS/CSS shipped with the package, no CDN).
* ``GET /api/state``: the flight now (:meth:`ConsoleModel.snapshot`) plus who holds control.
* ``GET /api/mission``: the room, the route and the drone limits, for the map.
* ``POST /api/command`` ``{"action": ..., "client": ..., ...}``: an operator request; 400 for a bad
  body, 401 without the token (when one is required), 409 when another client holds control or the
  action does not fit the phase; 202 when queued for the tick. A refused request changes nothing.
* ``POST /api/control`` ``{"op": "take" | "release", "client": ...}``: hand-over.
* ``GET /ws?client=ID``: the state at 25 Hz; commands may also be sent on it (same rules).
* ``GET /api/video.jpg`` / ``/api/video.mjpeg``: the latest drone video frame, once a producer calls
  :meth:`VideoFeed.publish` (the video panel shows "no video" until then).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hmac
import importlib.resources
import ipaddress
import json
import logging
import secrets
import socket
import threading
import time
import urllib.parse
from typing import Any

from aiohttp import WSMsgType, web

from groundstation.console.arbiter import ControlArbiter, ControlDenied
from groundstation.console.model import ConsoleModel
from groundstation.errors import UserError
from groundstation.mission import Mission
from groundstation.operator import CommandError, OperatorControl, OperatorRequest, parse_command, refusal

logger = logging.getLogger(__name__)

PUSH_PERIOD_S = 0.04  # 25 Hz to every WebSocket
STATIC_FILES = {"index.html": "text/html", "console.js": "text/javascript", "console.css": "text/css"}


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class VideoFeed:
    """The latest JPEG frame of the drone's video, handed over from any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.frame: bytes | None = None
        self.frames = 0

    def publish(self, jpeg: bytes) -> None:
        if not jpeg.startswith(b"\xff\xd8"):
            raise ValueError("jpeg: expected JPEG bytes (starting FF D8)")
        with self._lock:
            self.frame = jpeg
            self.frames += 1

    def latest(self) -> tuple[int, bytes | None]:
        with self._lock:
            return self.frames, self.frame


def mission_view(mission: Mission) -> dict[str, Any]:
    fence = mission.geofence
    return {
        "name": mission.name,
        "checkpoints": [list(p) for p in mission.checkpoints],
        "checkpoint_radius_m": mission.checkpoint_radius_m,
        "altitude_m": mission.altitude_m,
        "geofence": {
            "x_min_m": fence.x_min_m,
            "x_max_m": fence.x_max_m,
            "y_min_m": fence.y_min_m,
            "y_max_m": fence.y_max_m,
            "z_max_m": fence.z_max_m,
        },
        "drone": {
            "euler_angle_max_rad": mission.drone.euler_angle_max_rad,
            "control_vz_max_mps": mission.drone.control_vz_max_mps,
            "control_yaw_radps": mission.drone.control_yaw_radps,
            "altitude_max_m": mission.drone.altitude_max_m,
        },
    }


class RequestRefused(Exception):
    """A request refused with an HTTP status and a message; nothing was changed."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class ConsoleServer:
    """Serve the console for one flight. :meth:`start` binds (a busy port is a :class:`UserError`)."""

    def __init__(
        self,
        control: OperatorControl,
        mission: Mission,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        token: str | None = None,
        model: ConsoleModel | None = None,
        manual_flight: bool = False,
    ) -> None:
        self.control = control
        self.mission = mission
        self.host = host
        self.port = port
        # Any address but loopback needs a token on every control request.
        self.token = (
            token if token is not None else (None if is_loopback(host) else secrets.token_urlsafe(12))
        )
        self.model = model if model is not None else ConsoleModel()
        self.video = VideoFeed()
        self.arbiter = ControlArbiter()
        self.manual_flight = manual_flight
        self.clients = 0
        self.frames_sent = 0
        self._lock = threading.Lock()  # guards the arbiter (web thread; tests call in directly)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._sockets: dict[web.WebSocketResponse, dict[str, Any]] = {}

    # --- life cycle (caller's thread) ---------------------------------------------------------

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        suffix = f"?token={self.token}" if self.token else ""
        return f"http://{host}:{self.port}/{suffix}"

    def start(self, timeout_s: float = 10.0) -> None:
        self._thread = threading.Thread(target=self._thread_main, name="console", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError("the console did not start in time")
        if self._error is not None:
            err = self._error
            if isinstance(err, socket.gaierror):
                raise UserError(
                    f"--console-bind: {self.host!r} is not an address of this machine ({err})"
                ) from None
            if isinstance(err, OSError):
                raise UserError(
                    f"--console-port: cannot serve on {self.host}:{self.port} ({err.strerror or err})"
                ) from None
            raise err

    def close(self, linger_s: float = 1.0) -> None:
        """Mark the flight ended, push it to the pages for ``linger_s``, then stop the server."""
        self.model.close()
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and self._thread is not None:
            time.sleep(linger_s)
            loop.call_soon_threadsafe(stop.set)
            self._thread.join(10.0)
        self._thread = None

    def _thread_main(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # reported to start(); never kills the flight
            self._error = exc
            self._ready.set()

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        app = web.Application(client_max_size=64 * 1024)
        app.router.add_get("/", self._index)
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/api/state", self._state)
        app.router.add_get("/api/mission", self._mission)
        app.router.add_post("/api/command", self._command)
        app.router.add_post("/api/control", self._control)
        app.router.add_get("/api/video.jpg", self._video_jpg)
        app.router.add_get("/api/video.mjpeg", self._video_mjpeg)
        app.router.add_get("/ws", self._ws)
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port, reuse_address=True)
            await site.start()
            server = site._server
            sockets = getattr(server, "sockets", None) or []
            if sockets:
                self.port = int(sockets[0].getsockname()[1])
            self._ready.set()
            pusher = asyncio.create_task(self._push_loop())
            await self._stop.wait()
            await self._push_once()  # the last picture (ended) before the pages lose the socket
            pusher.cancel()
            for ws in list(self._sockets):
                await ws.close()
        finally:
            await runner.cleanup()

    # --- pages ------------------------------------------------------------------------------------

    async def _index(self, request: web.Request) -> web.Response:
        return self._file("index.html")

    async def _static(self, request: web.Request) -> web.Response:
        name = request.match_info["name"]
        if name not in STATIC_FILES:
            raise web.HTTPNotFound(text=f"no such file: {name}")
        return self._file(name)

    def _file(self, name: str) -> web.Response:
        data = importlib.resources.files("groundstation.console").joinpath("static", name).read_bytes()
        return web.Response(body=data, content_type=STATIC_FILES[name], headers={"Cache-Control": "no-store"})

    async def _mission(self, request: web.Request) -> web.Response:
        view = mission_view(self.mission)
        view["manual_flight"] = self.manual_flight
        view["token_required"] = self.token is not None
        return web.json_response(view)

    def _state_body(self, events_after: int = 0) -> dict[str, Any]:
        body = self.model.snapshot(events_after)
        with self._lock:
            body["control_holder"] = self.arbiter.holder(time.monotonic())
        body["clients"] = self.clients
        body["video_frames"] = self.video.frames
        return body

    async def _state(self, request: web.Request) -> web.Response:
        return web.json_response(self._state_body())

    # --- control ----------------------------------------------------------------------------------

    def _check_token(self, given: object) -> None:
        if self.token is None:
            return
        if not isinstance(given, str) or not hmac.compare_digest(given.encode(), self.token.encode()):
            raise RequestRefused(
                401, "token: missing or wrong; use the token printed on the ground station's terminal"
            )

    def handle_command(
        self, payload: object, *, client: str | None = None, source: str = "api"
    ) -> dict[str, Any]:
        """Validate, authorize and queue one command; raises :class:`RequestRefused` (nothing changed)."""
        if not isinstance(payload, dict):
            raise RequestRefused(400, f"body: got {type(payload).__name__}, expected a JSON object")
        self._check_token(payload.get("token"))
        who = client if client is not None else payload.get("client", "api")
        if not isinstance(who, str) or not who or len(who) > 64:
            raise RequestRefused(400, f"client: got {who!r}, expected a name of 1 to 64 characters")
        now = time.monotonic()
        try:
            request = parse_command(payload, client=who, time_s=now)
        except CommandError as exc:
            raise RequestRefused(400, str(exc)) from None
        snap = self.model.snapshot(events_after=1 << 62)
        if snap["ended"]:
            raise RequestRefused(409, "the flight is over")
        operator = snap["operator"]
        why_not = refusal(
            request.action,
            snap["phase"],
            operator.get("mode", "mission"),
            bool(operator.get("waiting_for_takeoff")),
        )
        if why_not is not None:
            raise RequestRefused(409, why_not)
        with self._lock:
            try:
                self.arbiter.authorize(who, request.action, now)
            except ControlDenied as exc:
                raise RequestRefused(409, str(exc)) from None
        self.control.submit(dataclasses.replace(request, source=source))
        return {"accepted": True, "action": request.action, "client": who, "queued_at_s": now}

    async def _json_body(self, request: web.Request) -> Any:
        _check_origin(request)
        if request.content_type != "application/json":
            # A cross-site page can only send "simple" bodies without a CORS preflight we never
            # answer; insisting on application/json keeps other sites' scripts from flying the drone.
            raise RequestRefused(
                415, f"Content-Type: got {request.content_type!r}, expected application/json"
            )
        try:
            return await request.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise RequestRefused(400, "body: not valid JSON") from None

    async def _command(self, request: web.Request) -> web.Response:
        try:
            payload = await self._json_body(request)
            if isinstance(payload, dict) and "token" not in payload and "X-Console-Token" in request.headers:
                payload["token"] = request.headers["X-Console-Token"]
            body = self.handle_command(payload)
        except RequestRefused as exc:
            return web.json_response({"error": exc.message}, status=exc.status)
        return web.json_response(body, status=202)

    def handle_control(self, payload: object) -> dict[str, Any]:
        if not isinstance(payload, dict):
            raise RequestRefused(400, f"body: got {type(payload).__name__}, expected a JSON object")
        self._check_token(payload.get("token"))
        op, who = payload.get("op"), payload.get("client")
        if not isinstance(who, str) or not who or len(who) > 64:
            raise RequestRefused(400, f"client: got {who!r}, expected a name of 1 to 64 characters")
        now = time.monotonic()
        with self._lock:
            if op == "take":
                try:
                    self.arbiter.take(who, now)
                except ControlDenied as exc:
                    raise RequestRefused(409, str(exc)) from None
            elif op == "release":
                if not self.arbiter.release(who):
                    raise RequestRefused(409, f"{who} does not hold control")
                self._hover_if_manual(who, "released control")
            else:
                raise RequestRefused(400, f"op: got {op!r}, expected 'take' or 'release'")
            holder = self.arbiter.holder(now)
        return {"control_holder": holder}

    def _hover_if_manual(self, who: str, why: str) -> None:
        # A controller leaving during manual flight leaves the drone hovering (the dead-man would do
        # it 250 ms later anyway; this makes it immediate and logged).
        if self.model.snapshot(events_after=1 << 62)["operator"].get("mode") == "manual":
            self.control.submit(OperatorRequest("hover", time.monotonic(), client=who, source=why))

    async def _control(self, request: web.Request) -> web.Response:
        try:
            payload = await self._json_body(request)
            if isinstance(payload, dict) and "token" not in payload and "X-Console-Token" in request.headers:
                payload["token"] = request.headers["X-Console-Token"]
            body = self.handle_control(payload)
        except RequestRefused as exc:
            return web.json_response({"error": exc.message}, status=exc.status)
        return web.json_response(body)

    # --- video ------------------------------------------------------------------------------------

    async def _video_jpg(self, request: web.Request) -> web.Response:
        _, frame = self.video.latest()
        if frame is None:
            return web.json_response({"error": "no video source yet"}, status=404)
        return web.Response(body=frame, content_type="image/jpeg", headers={"Cache-Control": "no-store"})

    async def _video_mjpeg(self, request: web.Request) -> web.StreamResponse:
        if self.video.latest()[1] is None:
            return web.json_response({"error": "no video source yet"}, status=404)
        response = web.StreamResponse(headers={"Content-Type": "multipart/x-mixed-replace; boundary=frame"})
        await response.prepare(request)
        seen = -1
        assert self._stop is not None
        while not self._stop.is_set():
            count, frame = self.video.latest()
            if count != seen and frame is not None:
                seen = count
                head = f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {len(frame)}\r\n\r\n"
                await response.write(head.encode() + frame + b"\r\n")
            await asyncio.sleep(0.02)
        return response

    # --- WebSocket --------------------------------------------------------------------------------

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        client = request.query.get("client", "")
        if not client or len(client) > 64:
            raise web.HTTPBadRequest(text="client: expected ?client=ID (1 to 64 characters)")
        try:
            _check_origin(request)
        except RequestRefused as exc:
            raise web.HTTPForbidden(text=exc.message) from None
        ws = web.WebSocketResponse(heartbeat=5.0)
        await ws.prepare(request)
        with self._lock:
            self.arbiter.connect(client)
        self.clients += 1
        self._sockets[ws] = {"client": client, "events_after": 0, "sending": None}
        try:
            async for msg in ws:
                if msg.type is not WSMsgType.TEXT:
                    continue
                reply = self._ws_message(client, msg.data)
                if reply is not None:
                    await ws.send_str(json.dumps(reply))
        finally:
            self._sockets.pop(ws, None)
            self.clients -= 1
            with self._lock:
                was_holder = self.arbiter.disconnect(client)
            if was_holder:
                self._hover_if_manual(client, "browser disconnected")
        return ws

    def _ws_message(self, client: str, text: str) -> dict[str, Any] | None:
        try:
            payload = json.loads(text)
        except json.JSONDecodeError:
            return {"type": "reply", "status": 400, "error": "not valid JSON"}
        if not isinstance(payload, dict):
            return {"type": "reply", "status": 400, "error": "expected a JSON object"}
        kind = payload.pop("type", "command")
        try:
            if kind == "control":
                payload["client"] = client
                return {"type": "reply", "status": 200, **self.handle_control(payload)}
            if kind != "command":
                raise RequestRefused(400, f"type: got {kind!r}, expected 'command' or 'control'")
            payload.pop("client", None)
            body = self.handle_command(payload, client=client, source="console")
        except RequestRefused as exc:
            return {
                "type": "reply",
                "status": exc.status,
                "error": exc.message,
                "action": payload.get("action"),
            }
        if body["action"] == "manual":
            return None  # 20 Hz stick refreshes need no answer
        return {"type": "reply", "status": 202, **body}

    async def _push_loop(self) -> None:
        # Deadline-based, so a busy machine's late wake-ups do not lower the average rate.
        loop = asyncio.get_running_loop()
        next_push = loop.time()
        while True:
            await self._push_once()
            next_push += PUSH_PERIOD_S
            now = loop.time()
            if next_push < now - PUSH_PERIOD_S:
                next_push = now  # far behind (a stall): no burst of frames
            await asyncio.sleep(max(0.0, next_push - now))

    async def _push_once(self) -> None:
        if not self._sockets:
            return
        for ws, info in list(self._sockets.items()):
            sending = info["sending"]
            if sending is not None and not sending.done():
                continue  # a slow page skips frames; it never queues them up
            body = self._state_body(info["events_after"])
            if body["events"]:
                info["events_after"] = body["events"][-1]["seq"]
            body["type"] = "state"
            info["sending"] = asyncio.ensure_future(_send(ws, json.dumps(body, default=str)))
            self.frames_sent += 1


async def _send(ws: web.WebSocketResponse, text: str) -> None:
    with contextlib.suppress(ConnectionError, RuntimeError):  # the page went away mid-frame
        await ws.send_str(text)


def _check_origin(request: web.Request) -> None:
    """A browser request from another site's page (its ``Origin`` is not this server) is refused."""
    origin = request.headers.get("Origin")
    if origin is None:
        return  # not a browser (a script, curl): the token rule applies as usual
    if urllib.parse.urlsplit(origin).netloc != request.host:
        raise RequestRefused(403, f"Origin: {origin} is not this console ({request.host})")
