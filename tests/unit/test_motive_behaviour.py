"""The fake Motive behaves as Motive does towards clients the project does not write itself:
per-client Bitstream switching (or a refusal), expiry of silent unicast clients, no double delivery
in ``both``, and a FrameRate answer with the real rate. Sans-I/O, on :class:`FakeMotive`."""

from __future__ import annotations

import struct

import pytest

from ardrone_proto import natnet
from ardrone_proto.natnet import FrameOfData, MessageId, NatNetVersion
from sim_backend.motive import FakeMotive, MotiveConfig, TruthPose

A = ("127.0.0.1", 40001)
B = ("127.0.0.1", 40002)
TRUTH = TruthPose(0.0, 1.0, 2.0, 0.5)


def _subscribe(
    motive: FakeMotive, client: tuple[str, int], now: float = 0.0, keepalive: bool = False
) -> None:
    motive.handle_command(natnet.encode_connect(), client, now)
    motive.handle_command(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF), client, now)
    if keepalive:
        motive.handle_command(natnet.encode_request(MessageId.NAT_KEEPALIVE), client, now)


def _request(motive: FakeMotive, client: tuple[str, int], command: str, now: float = 0.0) -> bytes:
    (reply,) = motive.handle_command(natnet.encode_request(MessageId.NAT_REQUEST, command), client, now)
    message_id, _ = natnet.packet_header(reply)
    assert message_id == MessageId.NAT_RESPONSE
    return reply[4:]


def _one_frame(motive: FakeMotive) -> bytes:
    frames = motive.step(0.0, TRUTH)
    assert len(frames) == 1
    return frames[0]


def test_bitstream_switch_is_honoured_per_client() -> None:
    motive = FakeMotive(MotiveConfig(natnet_version="4.1", delivery="unicast"))
    _subscribe(motive, A)
    _subscribe(motive, B)
    assert struct.unpack("<i", _request(motive, A, "Bitstream,3.0")) == (0,)
    frame = _one_frame(motive)
    for_a, for_b = motive.frame_for(A, frame), motive.frame_for(B, frame)
    assert for_b == frame  # B did not ask: the server's 4.1
    assert len(for_a) == 116 and len(for_b) == 160  # the documented 3.0 / 4.1 sizes, one body
    decoded = natnet.decode_packet(for_a, NatNetVersion(3, 0))
    assert isinstance(decoded, FrameOfData)
    body = decoded.body(1)
    assert body is not None and body.tracking_valid
    assert (body.x, body.y, body.z) == pytest.approx((1.0, 0.5, -2.0))  # Y-up stream of TRUTH
    assert decoded.frame_number == 1 and decoded.timestamp_s == pytest.approx(0.0)
    # Switching back to the server's version restores the shared stream.
    _request(motive, A, "Bitstream,4.1")
    assert motive.frame_for(A, frame) == frame


@pytest.mark.parametrize(
    ("server", "delivery", "wanted"),
    [("4.1", "multicast", "3.0"), ("3.0", "unicast", "4.1"), ("4.1", "unicast", "2.9")],
)
def test_bitstream_switch_is_refused_where_it_cannot_apply(server: str, delivery: str, wanted: str) -> None:
    motive = FakeMotive(MotiveConfig(natnet_version=server, delivery=delivery))  # type: ignore[arg-type]
    _subscribe(motive, A)
    assert struct.unpack("<i", _request(motive, A, f"Bitstream,{wanted}")) != (0,)
    frame = _one_frame(motive)
    assert motive.frame_for(A, frame) == frame
    assert motive.counters.bitstream_refused == 1


def test_frame_rate_request_answers_the_stream_rate() -> None:
    motive = FakeMotive(MotiveConfig(rate_hz=120.0))
    (rate,) = struct.unpack("<f", _request(motive, A, "FrameRate"))
    assert rate == pytest.approx(120.0)


def test_silent_unicast_clients_expire_after_the_keepalive_period() -> None:
    motive = FakeMotive(MotiveConfig(delivery="unicast", client_timeout_s=5.0))
    _subscribe(motive, A, now=0.0)
    _subscribe(motive, B, now=0.0)
    for t in (1.0, 2.0, 3.0, 4.0, 5.0, 6.0):
        motive.handle_command(natnet.encode_request(MessageId.NAT_KEEPALIVE), B, t)
    assert motive.expire_clients(4.9) == 0
    assert A in {c for _t, c in motive.unicast_deliveries()}
    assert motive.expire_clients(5.5) == 1  # A exited at 0 s and never spoke again
    clients = {c for _t, c in motive.unicast_deliveries()}
    assert clients == {B}
    assert motive.counters.clients_expired == 1


def test_both_does_not_send_a_multicast_client_every_frame_twice() -> None:
    motive = FakeMotive(MotiveConfig(delivery="both", data_port=1511))
    _subscribe(motive, A)  # a multicast client that asked for the model definitions
    assert motive.unicast_deliveries() == []
    _subscribe(motive, B, keepalive=True)  # a unicast client keeping its subscription alive
    assert motive.unicast_deliveries() == [(B, B)]  # once, at its command address


def test_unicast_still_reaches_data_port_and_command_address() -> None:
    motive = FakeMotive(MotiveConfig(delivery="unicast", data_port=1511))
    _subscribe(motive, A)
    assert motive.unicast_targets() == [("127.0.0.1", 1511), A]


def test_bare_bitstream_query_reports_the_clients_version() -> None:
    motive = FakeMotive(MotiveConfig(natnet_version="4.1", delivery="unicast"))
    _subscribe(motive, A)
    assert _request(motive, A, "Bitstream") == b"Bitstream,4.1\0"
    _request(motive, A, "Bitstream,3.0")
    assert _request(motive, A, "Bitstream") == b"Bitstream,3.0\0"
