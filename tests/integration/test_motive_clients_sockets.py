"""The fake Motive over real loopback sockets: a client's Bitstream switch changes what it receives,
and a client that exited stops being sent frames after the keep-alive period."""

from __future__ import annotations

import socket
import time

import pytest

from ardrone_proto import natnet
from ardrone_proto.natnet import FrameOfData, MessageId, NatNetVersion
from sim_backend.motive import MotiveConfig, MotiveServer, TruthPose

pytestmark = pytest.mark.timeout(60)


def _truth(now: float) -> TruthPose:
    return TruthPose(now, 0.5, 0.25, 1.0)


def _subscribe(sock: socket.socket, server: MotiveServer, bitstream: str | None = None) -> None:
    target = ("127.0.0.1", server.config.command_port)
    sock.sendto(natnet.encode_connect(), target)
    if bitstream is not None:
        sock.sendto(natnet.encode_request(MessageId.NAT_REQUEST, f"Bitstream,{bitstream}"), target)
    sock.sendto(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF), target)


def _frames(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return out
        if natnet.packet_header(data)[0] == MessageId.NAT_FRAMEOFDATA:
            out.append(data)


def test_bitstream_switch_and_expiry_over_sockets() -> None:
    config = MotiveConfig(
        natnet_version="4.1", delivery="unicast", command_port=0, data_port=0, client_timeout_s=1.0
    )
    with (
        MotiveServer(config) as server,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as old,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as new,
    ):
        for s in (old, new):
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        _subscribe(old, server, bitstream="3.0")
        _subscribe(new, server)
        keep = ("127.0.0.1", server.config.command_port)
        got_old: list[bytes] = []
        got_new: list[bytes] = []
        for _ in range(10):  # 0.5 s, both keep alive
            server.serve_for(0.05, _truth)
            for s in (old, new):
                s.sendto(natnet.encode_request(MessageId.NAT_KEEPALIVE), keep)
            got_old += _frames(old)
            got_new += _frames(new)
        assert len(got_old) > 20 and len(got_new) > 20
        assert {len(f) for f in got_old} == {116} and {len(f) for f in got_new} == {160}
        frame = natnet.decode_packet(got_old[-1], NatNetVersion(3, 0))
        assert isinstance(frame, FrameOfData) and frame.rigid_bodies[0].tracking_valid
        assert frame.timestamp_s > 0  # not the 0 that a 4.1 frame read as 3.0 would give
        # The "old" client exits (says nothing more); the other keeps alive.
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            server.serve_for(0.05, _truth)
            new.sendto(natnet.encode_request(MessageId.NAT_KEEPALIVE), keep)
            _frames(old)
            _frames(new)
        server.serve_for(0.2, _truth)
        assert _frames(old) == []  # expired after client_timeout_s
        assert len(_frames(new)) > 5
        assert server.motive is not None and server.motive.counters.clients_expired == 1
