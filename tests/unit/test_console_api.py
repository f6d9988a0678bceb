"""The console API's validation (``handle_command`` / ``handle_control``), without a socket.

A refused request raises :class:`RequestRefused` with its HTTP status and leaves the operator queue
empty: nothing reaches the tick.
"""

from __future__ import annotations

from typing import Any

import pytest

from groundstation.console.model import ConsoleModel
from groundstation.console.server import ConsoleServer, RequestRefused, is_loopback
from groundstation.mission import load_mission
from groundstation.operator import OperatorControl
from sim_backend.shipped import shipped_file


def make_server(phase: str = "mission", mode: str = "mission", token: str | None = None) -> ConsoleServer:
    control = OperatorControl()
    model = ConsoleModel()
    model.log("/operator", 1.0, {"phase": phase, "mode": mode, "waiting_for_takeoff": False})
    mission = load_mission(shipped_file("missions", "line_short"))
    return ConsoleServer(control, mission, port=0, token=token, model=model)


def refused(server: ConsoleServer, payload: Any, **kw: Any) -> RequestRefused:
    with pytest.raises(RequestRefused) as info:
        server.handle_command(payload, **kw)
    assert server.control.drain() == []  # nothing changed
    return info.value


@pytest.mark.parametrize(
    ("payload", "message"),
    [
        ([1, 2], "body: got list, expected a JSON object"),
        ({}, "action: got None"),
        ({"action": "barrel_roll"}, "action: got 'barrel_roll', expected one of takeoff, land"),
        ({"action": "manual", "pitch": 2}, r"pitch: got 2, expected a number in [-1, 1]"),
        ({"action": "manual", "pitch": "fast"}, "pitch: got 'fast'"),
        ({"action": "land", "roll": 0.1}, "roll: teleop axes only go with action 'manual'"),
        ({"action": "land", "speed": 3}, "speed: unknown key"),
        ({"action": "land", "client": ""}, "client: got ''"),
    ],
)
def test_bad_requests_get_400_and_change_nothing(payload: Any, message: str) -> None:
    err = refused(make_server(), payload)
    assert err.status == 400
    assert message in err.message


def test_actions_that_do_not_fit_the_phase_get_409() -> None:
    err = refused(make_server(phase="takeoff"), {"action": "manual", "pitch": -0.2})
    assert err.status == 409 and "needs the drone airborne" in err.message
    err = refused(make_server(phase="mission"), {"action": "takeoff"})
    assert err.status == 409 and "take-off is not waiting" in err.message
    err = refused(make_server(phase="mission", mode="mission"), {"action": "resume"})
    assert err.status == 409 and "not paused" in err.message


def test_a_good_request_is_queued_with_its_client_and_source() -> None:
    server = make_server()
    body = server.handle_command({"action": "manual", "pitch": -0.3, "client": "laptop"})
    assert body["accepted"] is True and body["client"] == "laptop"
    (request,) = server.control.drain()
    assert request.action == "manual" and request.pitch == -0.3 and request.client == "laptop"
    assert request.source == "api"


def test_a_second_client_is_read_only_while_one_holds_control() -> None:
    server = make_server()
    server.handle_command({"action": "pause", "client": "first"})
    server.control.drain()
    err = refused(server, {"action": "manual", "roll": 0.5, "client": "second"})
    assert err.status == 409 and "held by first" in err.message
    # The emergency stop never waits for a hand-over.
    server.handle_command({"action": "emergency", "client": "second"})
    assert [r.action for r in server.control.drain()] == ["emergency"]
    # Hand-over: the holder releases, the other takes.
    with pytest.raises(RequestRefused, match="second does not hold control"):
        server.handle_control({"op": "release", "client": "second"})
    assert server.handle_control({"op": "release", "client": "first"}) == {"control_holder": None}
    assert server.handle_control({"op": "take", "client": "second"}) == {"control_holder": "second"}
    with pytest.raises(RequestRefused, match="op: got 'grab'"):
        server.handle_control({"op": "grab", "client": "second"})


def test_token_is_required_on_every_control_request_when_set() -> None:
    server = make_server(token="s3cret")
    for payload in ({"action": "land"}, {"action": "land", "token": "wrong"}, {"action": "emergency"}):
        err = refused(server, payload)
        assert err.status == 401 and "token" in err.message
    with pytest.raises(RequestRefused, match="token"):
        server.handle_control({"op": "take", "client": "x"})
    server.handle_command({"action": "land", "token": "s3cret"})
    assert [r.action for r in server.control.drain()] == ["land"]


def test_loopback_needs_no_token_and_any_other_address_gets_one() -> None:
    control = OperatorControl()
    mission = load_mission(shipped_file("missions", "line_short"))
    assert ConsoleServer(control, mission, host="127.0.0.1").token is None
    # Constructing binds nothing: only start() opens a socket.
    lan = ConsoleServer(control, mission, host="192.168.1.10")
    assert lan.token is not None and len(lan.token) >= 16
    assert f"?token={lan.token}" in lan.url
    assert is_loopback("::1") and is_loopback("localhost") and not is_loopback("0.0.0.0")


def test_the_flight_being_over_refuses_everything() -> None:
    server = make_server()
    server.model.close()
    err = refused(server, {"action": "emergency"})
    assert err.status == 409 and "over" in err.message
