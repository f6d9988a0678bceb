"""The emulator behind real loopback sockets: what a client sees, and that it equals lockstep."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest

from ardrone_proto.config import ConfigDumpReader
from ardrone_proto.navdata import decode_navdata
from sim_backend.emulator import Emulator, EmulatorConfig, replay
from sim_backend.server import EmulatorServer

HOST = "127.0.0.1"


@pytest.fixture
def served() -> Iterator[EmulatorServer]:
    cfg = EmulatorConfig(model="simplified", seed=11, record_inputs=True)
    server = EmulatorServer(Emulator(cfg), navdata_port=0, at_port=0, control_port=0)
    server.open()
    stop = threading.Event()
    thread = threading.Thread(target=server.serve_forever, kwargs={"stop_event": stop}, daemon=True)
    thread.start()
    yield server
    stop.set()
    thread.join(timeout=5)
    server.close()


def test_client_session_and_lockstep_replay_give_the_same_navdata(served: EmulatorServer) -> None:
    ports = served.ports
    nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctl = socket.create_connection((HOST, ports.control), timeout=2)
    nav.bind((HOST, 0))
    nav.settimeout(0.01)
    received: list[bytes] = []
    sources: set[tuple[str, int]] = set()

    def drain() -> None:
        while True:
            try:
                data, src = nav.recvfrom(65535)
            except TimeoutError:
                return
            received.append(data)
            sources.add(src)

    try:
        nav.sendto(b"\x01\x00\x00\x00", (HOST, ports.navdata))
        seq = 1
        at.sendto(b'AT*CONFIG=%d,"general:navdata_demo","TRUE"\r' % seq, (HOST, ports.at))
        start = time.monotonic()
        while time.monotonic() - start < 3.0:
            seq += 1
            ref = 290718208 if time.monotonic() - start < 2.5 else 290717696
            at.sendto(b"AT*REF=%d,%d\r" % (seq, ref), (HOST, ports.at))
            drain()
        seq += 1
        at.sendto(b"AT*CTRL=%d,4,0\r" % seq, (HOST, ports.at))
        reader = ConfigDumpReader()
        dump = None
        deadline = time.monotonic() + 3
        while dump is None and time.monotonic() < deadline:
            dump = reader.feed(ctl.recv(65536))
        drain()
    finally:
        nav.close()
        at.close()
        ctl.close()
    assert dump is not None and dump["general:navdata_demo"] == "TRUE"
    assert sources == {(HOST, ports.navdata)}  # navdata comes from the navdata socket
    assert len(received) >= 30
    states = {decode_navdata(p).demo.flight_state for p in received[2:]}  # type: ignore[union-attr]
    assert {6, 4} <= states

    emu = served.emulator
    log = list(emu.input_log)
    lockstep = replay(emu.config, log, until_s=log[-1].t_s)
    n = min(len(received), len(lockstep))
    assert n >= len(received) - 2
    assert received[:n] == lockstep[:n]
