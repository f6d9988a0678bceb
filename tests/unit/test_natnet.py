"""NatNet codec: real Motive 2.1 captures, exact sizes, round trips, and a fuzz invariant."""

from __future__ import annotations

import contextlib
import struct
from dataclasses import replace
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto import natnet
from ardrone_proto.natnet import (
    V3_0,
    V4_1,
    Connect,
    FrameOfData,
    KeepAlive,
    LabeledMarker,
    MessageId,
    ModelDef,
    NatNetError,
    NatNetVersion,
    Request,
    Response,
    RigidBody,
    RigidBodyDescription,
    ServerInfo,
    UnknownMessage,
    decode_packet,
    encode_frame,
    encode_modeldef,
    encode_packet,
    encode_request,
    encode_response,
    encode_server_info,
)


def _read(vectors: Path, name: str) -> bytes:
    return (vectors / name).read_bytes()


# --- real captures ------------------------------------------------------------------------------


def test_real_frame_decodes_to_the_published_values(natnet_vectors: Path) -> None:
    frame = decode_packet(_read(natnet_vectors, "mocapframe_packet_v3.bin"), V3_0)
    assert isinstance(frame, FrameOfData)
    assert frame.frame_number == 162734
    assert len(frame.rigid_bodies) == 1
    body = frame.rigid_bodies[0]
    assert body.id == 2
    assert (body.x, body.y, body.z) == pytest.approx((0.1744466, 1.4471314, -0.7343040), abs=1e-7)
    assert (body.qx, body.qy, body.qz, body.qw) == pytest.approx(
        (-0.05459423, 0.5099482, 0.04370357, -0.8573577), abs=1e-7
    )
    assert body.mean_error == pytest.approx(0.0005152203, rel=1e-6)
    assert body.tracking_valid
    assert len(frame.labeled_markers) == 6
    # The hi-res stamps are increasing: mid-exposure <= data received <= transmit.
    assert 0 < frame.cam_mid_exposure <= frame.cam_data_received <= frame.transmit
    assert frame.body(2) is body and frame.body(3) is None


def test_real_frame_reencodes_byte_for_byte(natnet_vectors: Path) -> None:
    raw = _read(natnet_vectors, "mocapframe_packet_v3.bin")
    frame = decode_packet(raw, V3_0)
    assert isinstance(frame, FrameOfData)
    encoded = encode_frame(frame, V3_0)
    # Motive 2.1 appends a 4-byte zero end-of-data tag that the reference layout does not list:
    # everything before it must be identical.
    assert raw[4:-4] == encoded[4:]
    assert raw[-4:] == b"\0\0\0\0"


def test_real_server_info(natnet_vectors: Path) -> None:
    raw = _read(natnet_vectors, "serverinfo_packet_v3.bin")
    info = decode_packet(raw)
    assert info == ServerInfo(
        "Motive", NatNetVersion(2, 1), NatNetVersion(3, 0), 3312787, 1511, True, "239.255.42.99"
    )
    # The name field carries garbage after its NUL in the capture; our encoder zero-fills it, the
    # rest of the 279-byte payload must match.
    encoded = encode_server_info(info)
    assert len(encoded) - 4 == 279 == len(raw) - 4
    assert encoded[:10] == raw[:10] and encoded[4 + 256 :] == raw[4 + 256 :]


def test_real_connect(natnet_vectors: Path) -> None:
    msg = decode_packet(_read(natnet_vectors, "connect_packet_v3.bin"))
    assert isinstance(msg, Connect)
    assert msg.sender_name == "NatNetLib"
    assert msg.app_version == NatNetVersion(3, 0, 0, 0)
    assert msg.natnet_version == NatNetVersion(3, 0, 0, 0)


def test_real_modeldef(natnet_vectors: Path) -> None:
    msg = decode_packet(_read(natnet_vectors, "modeldef_packet_v3.bin"), V3_0)
    assert isinstance(msg, ModelDef)
    assert not msg.incomplete
    assert msg.skipped_types == (0, 0)  # two marker sets after the rigid body
    body = msg.body_by_name("RaceQuad")
    assert body is not None and body.id == 2 and body.parent_id == -1
    assert len(body.marker_offsets) == 5 and body.marker_labels == (0,) * 5


# --- sizes and round trips ----------------------------------------------------------------------


def _one_body_frame(valid: bool = True) -> FrameOfData:
    # Values exactly representable in float32, so the round trip can be compared with ==.
    return FrameOfData(
        frame_number=41,
        rigid_bodies=(RigidBody(7, 0.5, 1.25, -2.0, 0.5, -0.5, 0.5, 0.5, 2.0**-10, valid),),
        timestamp_s=12.345,
        cam_mid_exposure=1000,
        cam_data_received=1500,
        transmit=1700,
        precision_ts_sec=17,
        precision_ts_frac=99,
        params=0x02,
    )


@pytest.mark.parametrize(("version", "payload"), [(V3_0, 112), (NatNetVersion(4, 0), 112), (V4_1, 156)])
def test_frame_sizes_and_round_trip(version: NatNetVersion, payload: int) -> None:
    frame = _one_body_frame()
    data = encode_frame(frame, version)
    assert len(data) == payload + 4
    assert struct.unpack_from("<HH", data) == (MessageId.NAT_FRAMEOFDATA, payload)
    back = decode_packet(data, version)
    expected = replace(frame, rigid_bodies=(replace(frame.rigid_bodies[0], params=1),))
    if not version.has_byte_counts:
        # Before 4.1 there are no precision timestamps on the wire.
        expected = replace(expected, precision_ts_sec=0, precision_ts_frac=0)
    assert back == expected
    assert isinstance(back, FrameOfData) and back.tracked_models_changed and not back.recording


def test_tracking_invalid_body_round_trips() -> None:
    data = encode_frame(_one_body_frame(valid=False), V4_1)
    back = decode_packet(data, V4_1)
    assert isinstance(back, FrameOfData)
    assert back.rigid_bodies[0].tracking_valid is False and back.rigid_bodies[0].params == 0


def test_4_1_byte_counts_are_present_for_empty_lists() -> None:
    data = encode_frame(FrameOfData(frame_number=1), V4_1)
    payload = data[4:]
    # frame number, then (count, bytes) pairs for marker sets, other markers, rigid bodies,
    # skeletons, assets, labeled markers, force plates, devices: all zero.
    assert payload[4 : 4 + 8 * 8] == b"\0" * 64
    assert len(payload) == 4 + 64 + 4 + 4 + 8 + 24 + 8 + 2


def test_a_frame_with_every_list_round_trips_in_both_layouts() -> None:
    frame = FrameOfData(
        frame_number=5,
        rigid_bodies=(RigidBody(1, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.5, True, 1),),
        marker_sets=(natnet.MarkerSet("ardrone", ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0))),),
        other_markers=((7.0, 8.0, 9.0),),
        skeletons=(natnet.Skeleton(3, (RigidBody(9, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, False, 0),)),),
        labeled_markers=(LabeledMarker((2 << 16) | 4, 1.0, 2.0, 3.0, 0.015625, 0x0A, 0.25),),
        timestamp_s=1.5,
    )
    for version in (V3_0, V4_1):
        assert decode_packet(encode_frame(frame, version), version) == frame
    marker = frame.labeled_markers[0]
    assert (marker.model_id, marker.marker_id, marker.occluded) == (2, 4, False)


@pytest.mark.parametrize(("version", "payload"), [(V3_0, 40), (NatNetVersion(4, 0), 40), (V4_1, 44)])
def test_modeldef_sizes_and_round_trip(version: NatNetVersion, payload: int) -> None:
    body = RigidBodyDescription("ardrone", 7)
    data = encode_modeldef([body], version)
    assert len(data) - 4 == payload
    assert decode_packet(data, version) == ModelDef((body,))


def test_modeldef_with_several_bodies_and_markers() -> None:
    bodies = [
        RigidBodyDescription("a", 1, -1, 0.1, 0.2, 0.3, ((1.0, 2.0, 3.0),), (5,), ("m1",)),
        RigidBodyDescription("bb", 2),
    ]
    for version in (V4_1, NatNetVersion(4, 0)):
        back = decode_packet(encode_modeldef(bodies, version), version)
        assert isinstance(back, ModelDef)
        assert [b.name for b in back.rigid_bodies] == ["a", "bb"]
        assert back.rigid_bodies[0].marker_names == ("m1",)
        assert back.rigid_bodies[0].offset_y == pytest.approx(0.2)
    back3 = decode_packet(encode_modeldef(bodies, V3_0), V3_0)
    assert isinstance(back3, ModelDef) and back3.rigid_bodies[0].marker_names == ()


def test_4_1_modeldef_skips_unknown_datasets_by_size() -> None:
    body = encode_modeldef([RigidBodyDescription("ardrone", 7)], V4_1)[4:]
    # Prepend a force-plate dataset (type 3) of 10 opaque bytes: a 4.1 reader skips it by size.
    payload = struct.pack("<iii", 2, 3, 10) + b"\x55" * 10 + body[4:]
    back = decode_packet(encode_packet(MessageId.NAT_MODELDEF, payload), V4_1)
    assert isinstance(back, ModelDef)
    assert back.skipped_types == (3,) and back.rigid_bodies[0].name == "ardrone"


def test_3_0_modeldef_stops_at_a_dataset_it_cannot_size() -> None:
    body = encode_modeldef([RigidBodyDescription("ardrone", 7)], V3_0)[4:]
    payload = body[:4].replace(b"\x01", b"\x02", 1) + body[4:] + struct.pack("<i", 4) + b"\x00" * 8
    back = decode_packet(encode_packet(MessageId.NAT_MODELDEF, payload), V3_0)
    assert isinstance(back, ModelDef)
    assert back.incomplete and back.skipped_types == (4,) and len(back.rigid_bodies) == 1


def test_server_info_round_trip_and_size() -> None:
    info = ServerInfo("Motive", NatNetVersion(3, 1), V4_1, 10_000_000, 15511, False, "239.255.42.100")
    data = encode_server_info(info)
    assert len(data) - 4 == 279
    assert decode_packet(data) == info


def test_commands_and_responses() -> None:
    assert decode_packet(encode_request(MessageId.NAT_REQUEST, "Bitstream,4.1")) == Request("Bitstream,4.1")
    assert decode_packet(encode_response(0)) == Response(code=0)
    assert decode_packet(encode_response(text="Bitstream,4.1")) == Response(text="Bitstream,4.1")
    assert isinstance(decode_packet(encode_request(MessageId.NAT_KEEPALIVE)), KeepAlive)
    assert isinstance(decode_packet(encode_request(MessageId.NAT_REQUEST_MODELDEF)), natnet.RequestModelDef)
    assert isinstance(decode_packet(encode_request(MessageId.NAT_DISCONNECT)), natnet.Disconnect)
    assert decode_packet(natnet.encode_message_string("hello")) == natnet.MessageString("hello")
    assert decode_packet(b"\x2a\x00\x02\x00ab") == UnknownMessage(42, b"ab")


@pytest.mark.parametrize(
    "payload",
    [b"", b"Ping\0", b"Ping".ljust(265, b"\0") + bytes((4, 1, 0, 0)) + b"\0"],
    ids=["empty", "natnet-ping", "sdk-4x-ping"],
)
def test_connect_payload_variants(payload: bytes) -> None:
    msg = decode_packet(encode_packet(MessageId.NAT_CONNECT, payload))
    assert isinstance(msg, Connect) and msg.payload == payload
    if len(payload) == 270:
        assert msg.sender_name == "Ping" and msg.natnet_version == V4_1
    elif payload:
        assert msg.sender_name == "Ping"


def test_connect_encoder_is_a_264_byte_sender() -> None:
    data = natnet.encode_connect("ground", NatNetVersion(0, 1), V4_1)
    assert len(data) == 268
    msg = decode_packet(data)
    assert isinstance(msg, Connect) and msg.sender_name == "ground" and msg.natnet_version == V4_1


# --- defensive decoding -------------------------------------------------------------------------


def test_negative_and_oversized_counts_are_rejected() -> None:
    good = encode_frame(_one_body_frame(), V3_0)
    rb_count_at = 4 + 4 + 4 + 4  # header, frame number, marker sets, other markers
    for bad_count in (-1, 2, 10**6):
        data = bytearray(good)
        struct.pack_into("<i", data, rb_count_at, bad_count)
        with pytest.raises(NatNetError):
            decode_packet(bytes(data), V3_0)


def test_never_reads_past_the_declared_payload() -> None:
    good = encode_frame(_one_body_frame(), V3_0)
    short = bytearray(good)
    struct.pack_into("<H", short, 2, len(good) - 4 - 2)  # declare 2 bytes fewer
    with pytest.raises(NatNetError):
        decode_packet(bytes(short), V3_0)
    # Trailing bytes after the declared payload are tolerated and ignored.
    assert decode_packet(good + b"junk", V3_0) == decode_packet(good, V3_0)
    assert natnet.payload_size_mismatch(good + b"junk") and not natnet.payload_size_mismatch(good)


def test_truncated_datagrams_raise() -> None:
    good = encode_frame(_one_body_frame(), V4_1)
    for cut in range(len(good)):
        with pytest.raises(NatNetError):
            decode_packet(good[:cut], V4_1)


def test_4_1_section_byte_count_overrun_is_an_error() -> None:
    data = bytearray(encode_frame(_one_body_frame(), V4_1))
    rb_bytes_at = 4 + 4 + 8 + 8 + 4  # header, frame, marker sets pair, others pair, rb count
    struct.pack_into("<i", data, rb_bytes_at, 37)  # one 38-byte body cannot fit in 37
    with pytest.raises(NatNetError):
        decode_packet(bytes(data), V4_1)


def test_unsupported_version_and_bad_encoder_input() -> None:
    with pytest.raises(NatNetError):
        decode_packet(encode_frame(_one_body_frame(), V3_0), NatNetVersion(2, 9))
    with pytest.raises(NatNetError):
        encode_frame(FrameOfData(frame_number=2**40))
    with pytest.raises(NatNetError):
        encode_packet(MessageId.NAT_MESSAGESTRING, b"x" * 70000)
    with pytest.raises(ValueError, match="major"):
        NatNetVersion(256)
    assert NatNetVersion.parse("4.1") == V4_1 and str(V4_1) == "4.1.0.0"
    with pytest.raises(ValueError):
        NatNetVersion.parse("four")


# --- fuzz: any bytes either decode or raise NatNetError -----------------------------------------

VERSIONS = st.sampled_from([V3_0, NatNetVersion(4, 0), V4_1])


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400), version=VERSIONS)
def test_random_bytes_decode_or_raise_natnet_error(data: bytes, version: NatNetVersion) -> None:
    with contextlib.suppress(NatNetError):
        decode_packet(data, version)


@settings(max_examples=300, deadline=None)
@given(
    message_id=st.sampled_from([1, 5, 7]),
    body=st.binary(max_size=400),
    version=VERSIONS,
)
def test_random_payloads_of_parsed_types_decode_or_raise(
    message_id: int, body: bytes, version: NatNetVersion
) -> None:
    with contextlib.suppress(NatNetError):
        decode_packet(encode_packet(message_id, body), version)


_REAL: dict[str, bytes] = {}


def _real_frame() -> bytes:
    path = Path(__file__).resolve().parents[2].parent / "shared/vectors/natnet/mocapframe_packet_v3.bin"
    if not path.exists():
        pytest.skip(f"{path} is absent: this test mutates a real capture from ../shared")
    return _REAL.setdefault("frame", path.read_bytes())


@settings(max_examples=300, deadline=None)
@given(
    edits=st.lists(st.tuples(st.integers(0, 335), st.integers(0, 255)), min_size=1, max_size=8),
    cut=st.integers(0, 336),
    version=VERSIONS,
)
def test_mutated_real_frames_decode_or_raise(
    edits: list[tuple[int, int]], cut: int, version: NatNetVersion
) -> None:
    data = bytearray(_real_frame())
    for offset, value in edits:
        data[offset] = value
    with contextlib.suppress(NatNetError):
        decode_packet(bytes(data[:cut] if cut else data), version)
