"""The NatNet frame fast paths (rigid bodies only) give exactly what the general code gives.

The encoder and decoder read/write the common frame by fixed layouts; everything else, malformed
input included, goes through the general code. These tests compare both paths on random frames,
on mutated datagrams (same value or both raise), and on the real Motive capture.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ardrone_proto import natnet
from ardrone_proto.errors import NatNetError
from ardrone_proto.natnet import V3_0, V4_1, FrameOfData, NatNetVersion, RigidBody

SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
VERSIONS = (V3_0, NatNetVersion(4, 0), V4_1)

f32 = st.floats(width=32, allow_nan=False)
bodies = st.builds(
    RigidBody,
    st.integers(-(2**31), 2**31 - 1),
    f32,
    f32,
    f32,
    f32,
    f32,
    f32,
    f32,
    f32,
    st.booleans(),
    st.one_of(st.none(), st.integers(-(2**15), 2**15 - 1)),
)
frames = st.builds(
    FrameOfData,
    frame_number=st.integers(-(2**31), 2**31 - 1),
    rigid_bodies=st.lists(bodies, max_size=4).map(tuple),
    timestamp_s=st.floats(allow_nan=False),
    timecode=st.integers(0, 2**32 - 1),
    timecode_sub=st.integers(0, 2**32 - 1),
    cam_mid_exposure=st.integers(0, 2**64 - 1),
    cam_data_received=st.integers(0, 2**64 - 1),
    transmit=st.integers(0, 2**64 - 1),
    precision_ts_sec=st.integers(0, 2**32 - 1),
    precision_ts_frac=st.integers(0, 2**32 - 1),
    params=st.integers(-(2**15), 2**15 - 1),
)


def _same(a: object, b: object) -> bool:
    # repr compares NaN payloads of mutated floats as equal where == would not.
    return repr(a) == repr(b)


def _general_or_error(payload: bytes, version: NatNetVersion) -> object:
    try:
        return natnet._decode_frame_general(payload, version)
    except NatNetError:
        return NatNetError


@pytest.mark.timeout(300)
@SETTINGS
@given(frame=frames, version=st.sampled_from(VERSIONS))
def test_fast_encoder_writes_the_general_bytes(frame: FrameOfData, version: NatNetVersion) -> None:
    fast = natnet._frame_payload(frame, version)
    assert fast == natnet._frame_payload_general(frame, version)
    # and the fast decoder reads it back as the general decoder does
    decoded = natnet._decode_frame_fast(fast, version.has_byte_counts)
    assert decoded is not None
    assert _same(decoded, natnet._decode_frame_general(fast, version))


@pytest.mark.timeout(300)
@SETTINGS
@given(
    frame=frames,
    version=st.sampled_from(VERSIONS),
    edits=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4),
    cut=st.integers(-8, 8),
)
def test_fast_decoder_agrees_with_the_general_one_on_mutated_payloads(
    frame: FrameOfData, version: NatNetVersion, edits: list[tuple[int, int]], cut: int
) -> None:
    payload = bytearray(natnet._frame_payload_general(frame, version))
    for pos, value in edits:
        if pos < len(payload):
            payload[pos] = value
    data = bytes(payload[: len(payload) + cut] if cut < 0 else payload + bytes(cut))
    expected = _general_or_error(data, version)
    try:
        got: object = natnet._decode_frame(data, version)
    except NatNetError:
        got = NatNetError
    assert _same(got, expected)


@pytest.mark.timeout(120)
def test_counts_the_fast_path_rejects_go_to_the_general_decoder() -> None:
    # a non-empty skeleton list (3.0 layout): the fast path declines, the general one decodes it
    body = RigidBody(1, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)
    frame = FrameOfData(7, skeletons=(natnet.Skeleton(3, (body,)),))
    payload = natnet._frame_payload(frame, V3_0)
    assert natnet._decode_frame_fast(payload, False) is None
    assert natnet._decode_frame(payload, V3_0) == natnet._decode_frame_general(payload, V3_0)
    # a negative rigid-body count is an error of the general decoder, not a fast-path frame
    bad = struct.pack("<iiii", 1, 0, 0, -1) + bytes(60)
    assert natnet._decode_frame_fast(bad, False) is None
    with pytest.raises(NatNetError):
        natnet._decode_frame(bad, V3_0)


@pytest.mark.timeout(120)
def test_real_capture_reads_the_same_on_both_paths(natnet_vectors: Path) -> None:
    data = (natnet_vectors / "mocapframe_packet_v3.bin").read_bytes()
    _, size = natnet.packet_header(data)
    payload = data[4 : 4 + size]
    fast = natnet._decode_frame(payload, V3_0)
    general = natnet._decode_frame_general(payload, V3_0)
    assert _same(fast, general)
    assert not math.isnan(general.timestamp_s)


@pytest.mark.timeout(300)
@SETTINGS
@given(
    frame=frames,
    version=st.sampled_from(VERSIONS),
    edits=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4),
    cut=st.integers(-8, 8),
)
def test_datagram_fast_reader_gives_decode_packet_values_or_declines(
    frame: FrameOfData, version: NatNetVersion, edits: list[tuple[int, int]], cut: int
) -> None:
    data = bytearray(natnet.encode_frame(frame, version))
    for pos, value in edits:  # header bytes included: message id and payload size
        if pos < len(data):
            data[pos] = value
    datagram = bytes(data[: len(data) + cut] if cut < 0 else data + bytes(cut))
    fast = natnet.decode_rigid_body_frame(datagram, version)
    if fast is None:
        return  # the receiver then uses decode_packet, which reads or rejects it
    message = natnet.decode_packet(datagram, version)  # must not raise when the fast path read it
    assert isinstance(message, FrameOfData)
    frame_number, params, timestamp_s, raw = fast
    assert _same(
        (frame_number, params, timestamp_s),
        (message.frame_number, message.params, message.timestamp_s),
    )
    assert not (message.marker_sets or message.other_markers or message.skeletons or message.labeled_markers)
    expected = [
        (b.id, b.x, b.y, b.z, b.qx, b.qy, b.qz, b.qw, b.mean_error, b.params) for b in message.rigid_bodies
    ]
    assert _same(raw, expected)


@pytest.mark.timeout(60)
def test_datagram_fast_reader_declines_other_messages_and_old_versions() -> None:
    frame = FrameOfData(3, (RigidBody(1, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),))
    assert natnet.decode_rigid_body_frame(natnet.encode_frame(frame, V3_0), V3_0) is not None
    assert natnet.decode_rigid_body_frame(natnet.encode_frame(frame, V3_0), NatNetVersion(2, 9)) is None
    assert natnet.decode_rigid_body_frame(natnet.encode_response(0), V3_0) is None
    assert natnet.decode_rigid_body_frame(b"\x07\x00", V3_0) is None


@pytest.mark.timeout(300)
@SETTINGS
@given(frame=frames, version=st.sampled_from(VERSIONS))
def test_values_encoder_writes_encode_frame_bytes(frame: FrameOfData, version: NatNetVersion) -> None:
    # the fake Motive's encoder: plain values, timecodes / PTP / frame params 0
    frame = dataclasses.replace(
        frame, timecode=0, timecode_sub=0, precision_ts_sec=0, precision_ts_frac=0, params=0
    )
    raw = [
        (
            b.id,
            b.x,
            b.y,
            b.z,
            b.qx,
            b.qy,
            b.qz,
            b.qw,
            b.mean_error,
            ((b.params or 0) & ~1) | int(b.tracking_valid),
        )
        for b in frame.rigid_bodies
    ]
    got = natnet.encode_rigid_body_frame(
        version,
        frame.frame_number,
        raw,
        frame.timestamp_s,
        frame.cam_mid_exposure,
        frame.cam_data_received,
        frame.transmit,
    )
    assert got == natnet.encode_frame(frame, version)


@pytest.mark.timeout(60)
def test_values_encoder_refuses_out_of_range_fields() -> None:
    body = (2**31, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1)
    for bodies in ([body], [body, body]):
        with pytest.raises(NatNetError):
            natnet.encode_rigid_body_frame(V3_0, 1, bodies, 0.0)
    with pytest.raises(NatNetError):
        natnet.encode_rigid_body_frame(NatNetVersion(2, 0), 1, [], 0.0)
