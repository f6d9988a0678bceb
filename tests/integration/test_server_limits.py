"""The emulator's TCP servers under hostile clients (issue 18), on loopback, one thread.

The server is polled from the test (no thread), so every step is deterministic: the connection cap,
the slow TCP 5559 client dropped while navdata keeps flowing, and the FTP buffers bounded.
"""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest

from groundstation.backends import SimOptions
from sim_backend.ftp import MAX_PENDING_BYTES, Close, FtpSession, Reply
from sim_backend.server import CONTROL_OUT_MAX_BYTES, MAX_CLIENTS_PER_LISTENER, EmulatorServer

LOOPBACK = "127.0.0.1"


@pytest.fixture
def server() -> Iterator[EmulatorServer]:
    emulator = SimOptions().build_emulator(command_port=0, data_port=0)
    srv = EmulatorServer(
        emulator,
        bind=LOOPBACK,
        navdata_port=0,
        at_port=0,
        control_port=0,
        mocap_command_port=0,
        mocap_data_port=0,
        ftp_port=0,
    )
    srv.open()
    try:
        yield srv
    finally:
        srv.close()


def _poll(server: EmulatorServer, times: int = 50) -> None:
    for _ in range(times):
        server.poll(0.005)


def _connect(port: int, rcvbuf: int | None = None) -> socket.socket:
    c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:
        c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    c.setblocking(False)
    c.connect_ex((LOOPBACK, port))
    return c


@pytest.mark.timeout(120)
def test_connections_past_the_cap_are_closed(server: EmulatorServer) -> None:
    clients = []
    try:
        for _ in range(MAX_CLIENTS_PER_LISTENER + 4):
            clients.append(_connect(server.ports.control))
            _poll(server, 4)
        _poll(server)
        assert server.connections_refused == 4
        assert len(server._ctl_clients) == MAX_CLIENTS_PER_LISTENER
    finally:
        for c in clients:
            c.close()


@pytest.mark.timeout(120)
def test_a_client_that_never_reads_5559_is_dropped_and_navdata_flows(server: EmulatorServer) -> None:
    slow = _connect(server.ports.control, rcvbuf=4096)
    good = _connect(server.ports.control)
    at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    nav.bind((LOOPBACK, 0))
    try:
        _poll(server, 10)
        nav.sendto(b"\x01\x00\x00\x00", (LOOPBACK, server.ports.navdata))  # trigger navdata
        received = 0
        good.setblocking(False)
        for _ in range(2400):  # 2400 dumps of 2.5 kB: past the kernel's buffers and the queue
            at.sendto(b"AT*CTRL=1,4,0\r", (LOOPBACK, server.ports.at))
            server.poll(0.0)
            try:
                while good.recv(1 << 16):
                    pass
            except BlockingIOError:
                pass
        _poll(server, 20)
        for queue in server._ctl_out.values():
            assert len(queue) <= CONTROL_OUT_MAX_BYTES
        assert server.clients_dropped_slow == 1  # the slow one; the reading one stays
        assert len(server._ctl_clients) == 1
        nav.setblocking(False)
        try:
            while nav.recv(4096):
                received += 1
        except BlockingIOError:
            pass
        assert received > 0 and server.sent_navdata > 0
    finally:
        for s in (slow, good, at, nav):
            s.close()


def test_ftp_input_behind_a_retr_without_data_connection_is_bounded() -> None:
    session = FtpSession()
    session.receive(b"USER a\r\nPASV\r\n")
    session.passive_opened(LOOPBACK, 5000)
    session.receive(b"RETR version.txt\r\n")  # the client never connects to the data port
    actions: list[object] = []
    for _ in range(2 * MAX_PENDING_BYTES // 6000 + 2):
        actions += session.receive(b"NOOP\r\n" * 1000)
    assert session.closed and len(session._buffer) == 0
    assert any(isinstance(a, Reply) and a.data.startswith(b"421") for a in actions)
    assert any(isinstance(a, Close) for a in actions)


@pytest.mark.timeout(120)
def test_an_ftp_client_that_never_reads_replies_is_dropped(server: EmulatorServer) -> None:
    assert server.ports.ftp is not None
    c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    c.connect((LOOPBACK, server.ports.ftp))
    c.setblocking(False)
    sent = 0
    try:
        chunk = b"NOOP\r\n" * 1000  # 26 bytes of reply for each 6 bytes sent
        while server._ftp_clients or sent == 0:
            assert sent < 64 << 20, "the server kept buffering replies"
            try:
                sent += c.send(chunk)
            except BlockingIOError:
                pass
            except OSError:
                break  # reset by the server: dropped
            _poll(server, 2)
        _poll(server, 5)
        assert server._ftp_clients == {}
        assert server.clients_dropped_slow == 1
    finally:
        c.close()
