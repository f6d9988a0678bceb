"""The console's HTTP and WebSocket API on a real loopback socket (port 0), fed records directly."""

from __future__ import annotations

import asyncio
import json
import re
from collections.abc import Iterator
from typing import Any

import aiohttp
import cv2
import numpy as np
import pytest

from groundstation.console.server import ConsoleServer
from groundstation.mission import load_mission
from groundstation.operator import OperatorControl
from sim_backend.shipped import shipped_file

MISSION = load_mission(shipped_file("missions", "line_short"))


def serve(token: str | None = None) -> ConsoleServer:
    server = ConsoleServer(OperatorControl(), MISSION, host="127.0.0.1", port=0, token=token)
    server.model.log("/operator", 1.0, {"phase": "mission", "mode": "mission", "waiting_for_takeoff": False})
    server.start()
    return server


@pytest.fixture
def server() -> Iterator[ConsoleServer]:
    srv = serve()
    try:
        yield srv
    finally:
        srv.close(linger_s=0.0)


def base(server: ConsoleServer) -> str:
    return f"http://127.0.0.1:{server.port}"


async def post(session: aiohttp.ClientSession, url: str, body: Any, **kw: Any) -> tuple[int, Any]:
    async with session.post(url, **({"json": body} | kw)) as response:
        return response.status, await response.json()


@pytest.mark.timeout(60)
def test_state_has_the_documented_fields_and_the_page_needs_no_network(server: ConsoleServer) -> None:
    async def go() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.get(base(server) + "/api/state") as response:
                state = await response.json()
            for key in (
                "phase",
                "fsm_state",
                "position_m",
                "estimate",
                "battery_percent",
                "navdata_hz",
                "mocap_hz",
                "failsafe",
                "events",
                "control_holder",
            ):
                assert key in state, key
            assert state["phase"] == "mission"
            for path in ("/", "/static/console.js", "/static/console.css"):
                async with session.get(base(server) + path) as response:
                    assert response.status == 200
                    text = await response.text()
                    # Everything is served from here: no CDN, no other host.
                    assert not re.search(r"""(src|href|url)\s*[=(]\s*["']?(https?:)?//""", text), path
                    assert not re.search(r"""(fetch|import)\s*\(?\s*["']https?:""", text), path
            async with session.get(base(server) + "/static/../server.py") as response:
                assert response.status == 404

    asyncio.run(go())


@pytest.mark.timeout(60)
def test_bad_requests_are_refused_and_change_nothing(server: ConsoleServer) -> None:
    url = base(server) + "/api/command"

    async def go() -> None:
        async with aiohttp.ClientSession() as session:
            status, body = await post(
                session, url, None, data="{nope", headers={"Content-Type": "application/json"}
            )
            assert (status, body["error"]) == (400, "body: not valid JSON")
            status, body = await post(session, url, None, data='{"action": "land"}')  # text/plain
            assert status == 415 and "application/json" in body["error"]
            status, body = await post(
                session, url, {"action": "land"}, headers={"Origin": "http://evil.example"}
            )
            assert status == 403 and "Origin" in body["error"]
            status, body = await post(session, url, {"action": "jump"})
            assert status == 400 and "action: got 'jump'" in body["error"]
            status, body = await post(session, base(server) + "/api/control", {"op": "take"})
            assert status == 400 and "client" in body["error"]
        assert server.control.drain() == []
        async with aiohttp.ClientSession() as session:
            status, body = await post(session, url, {"action": "pause", "client": "me"})
            assert status == 202 and body["accepted"] is True
        assert [r.action for r in server.control.drain()] == ["pause"]

    asyncio.run(go())


@pytest.mark.timeout(60)
def test_token_on_every_control_request() -> None:
    srv = serve(token="let-me-fly")
    try:
        url = f"http://127.0.0.1:{srv.port}/api/command"

        async def go() -> None:
            async with aiohttp.ClientSession() as session:
                status, body = await post(session, url, {"action": "land"})
                assert status == 401 and "token" in body["error"]
                status, _ = await post(
                    session, url, {"action": "land"}, headers={"X-Console-Token": "let-me-fly"}
                )
                assert status == 202
                async with session.get(f"http://127.0.0.1:{srv.port}/api/state") as response:
                    assert response.status == 200  # viewing stays open

        asyncio.run(go())
        assert [r.action for r in srv.control.drain()] == ["land"]
    finally:
        srv.close(linger_s=0.0)


@pytest.mark.timeout(60)
def test_websocket_streams_state_and_a_disconnect_in_manual_hovers(server: ConsoleServer) -> None:
    async def go() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.ws_connect(base(server) + "/ws?client=pilot") as ws:
                first = json.loads((await ws.receive(timeout=10)).data)
                assert first["type"] == "state" and first["phase"] == "mission"
                await ws.send_str(json.dumps({"type": "command", "action": "manual", "roll": 0.4}))
                # The tick would now publish manual mode; the model is fed as the runner would.
                server.model.log("/operator", 2.0, {"phase": "mission", "mode": "manual"})
                for _ in range(50):
                    state = json.loads((await ws.receive(timeout=10)).data)
                    if state.get("control_holder") == "pilot":
                        break
                assert state["control_holder"] == "pilot"
                # Another client is read-only meanwhile, and sees who holds control.
                status, body = await post(
                    session, base(server) + "/api/command", {"action": "hover", "client": "x"}
                )
                assert status == 409 and "pilot" in body["error"]
            # The page went away (closed tab, lost Wi-Fi) while flying by hand.
            for _ in range(100):
                if server.clients == 0:
                    break
                await asyncio.sleep(0.05)

    asyncio.run(go())
    requests = server.control.drain()
    assert [(r.action, r.client) for r in requests] == [("manual", "pilot"), ("hover", "pilot")]
    assert requests[0].source == "console" and requests[1].source == "browser disconnected"
    assert server.arbiter.holder(0.0) is None


@pytest.mark.timeout(60)
def test_video_frames_are_served_once_a_producer_publishes(server: ConsoleServer) -> None:
    ok, jpeg = cv2.imencode(".jpg", np.full((48, 64, 3), 90, dtype=np.uint8))
    assert ok

    async def go() -> None:
        async with aiohttp.ClientSession() as session:
            async with session.get(base(server) + "/api/video.jpg") as response:
                assert response.status == 404
            server.video.publish(jpeg.tobytes())
            async with session.get(base(server) + "/api/video.jpg") as response:
                assert response.status == 200 and response.content_type == "image/jpeg"
                assert await response.read() == jpeg.tobytes()
            async with session.get(base(server) + "/api/video.mjpeg") as response:
                assert response.content_type == "multipart/x-mixed-replace"
                chunk = await response.content.readuntil(b"\xff\xd9")
                assert chunk.startswith(b"--frame\r\nContent-Type: image/jpeg") and jpeg.tobytes() in chunk

    asyncio.run(go())
    with pytest.raises(ValueError, match="JPEG"):
        server.video.publish(b"not a jpeg")
