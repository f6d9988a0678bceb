"""PaVE video framing: the real 5-frame capture, byte-exact re-encoding, chunking and resync."""

from __future__ import annotations

import dataclasses
import random
import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto.errors import PaveError
from ardrone_proto.pave import (
    PAVE_MAX_PAYLOAD_BYTES,
    PaveFrame,
    PaveFrameType,
    PaveHeader,
    PaveReassembler,
    decode_pave_header,
    encode_pave_frame,
    encode_pave_header,
)


@pytest.fixture(scope="module")
def capture(ardrone_vectors: Path) -> bytes:
    return (ardrone_vectors / "pave_68byte_header.bin").read_bytes()


def _frame_bytes(capture: bytes) -> list[bytes]:
    out, pos = [], 0
    while pos < len(capture):
        h = decode_pave_header(capture[pos:])
        end = pos + h.header_size + h.payload_size
        out.append(capture[pos:end])
        pos = end
    return out


def test_frame_0_reads_as_the_readme_says(capture: bytes) -> None:
    h = decode_pave_header(capture)
    assert h.signature == b"PaVE" and h.version == 2 and h.video_codec == 4
    assert h.header_size == 68 and len(h.extra) == 4
    assert (h.encoded_width, h.encoded_height, h.display_width, h.display_height) == (640, 368, 640, 360)
    assert h.payload_size == 10180
    assert h.frame_number == 245401
    assert h.timestamp == 8015353
    assert h.frame_type == PaveFrameType.IDR_FRAME
    assert h.stream_id == 1
    assert (h.header1_size, h.header2_size) == (14, 10)
    assert h.reserved3 != b"\x00" * 12  # not zero in this capture, and not validated


def test_capture_is_five_frames_reencoded_byte_exact(capture: bytes) -> None:
    frames = _frame_bytes(capture)
    assert len(frames) == 5
    assert b"".join(frames) == capture
    for raw in frames:
        h = decode_pave_header(raw)
        payload = raw[h.header_size :]
        assert encode_pave_header(h) == raw[: h.header_size]
        assert encode_pave_frame(h, payload) == raw


def test_idr_payload_holds_sps_pps_then_idr_slice(capture: bytes) -> None:
    frames = PaveReassembler().feed(capture)
    idr = frames[0]
    assert idr.sps[:5] == b"\x00\x00\x00\x01\x67" and len(idr.sps) == 14
    assert idr.pps[:5] == b"\x00\x00\x00\x01\x68" and len(idr.pps) == 10
    assert idr.payload[24:29] == b"\x00\x00\x00\x01\x65"
    for p in frames[1:]:
        assert p.header.frame_type == PaveFrameType.P_FRAME
        assert p.payload[:5] == b"\x00\x00\x00\x01\x61"
    assert [f.header.frame_number for f in frames] == list(range(245401, 245406))


def _feed_in(data: bytes, sizes: list[int]) -> tuple[list[PaveFrame], PaveReassembler]:
    r = PaveReassembler()
    frames: list[PaveFrame] = []
    i, k = 0, 0
    while i < len(data):
        n = sizes[k % len(sizes)]
        frames.extend(r.feed(data[i : i + n]))
        i += n
        k += 1
    return frames, r


@pytest.mark.parametrize("sizes", [[1], [7], [68], [4096], [100000]])
def test_any_chunk_size_gives_the_same_five_frames(capture: bytes, sizes: list[int]) -> None:
    expected = PaveReassembler().feed(capture)
    frames, r = _feed_in(capture, sizes)
    assert frames == expected and len(frames) == 5
    assert (r.resyncs, r.bytes_skipped, r.pending, r.frames) == (0, 0, 0, 5)


@pytest.mark.parametrize("seed", range(5))
def test_random_chunk_sizes(capture: bytes, seed: int) -> None:
    rng = random.Random(seed)
    sizes = [rng.randint(1, 3000) for _ in range(200)]
    frames, r = _feed_in(capture, sizes)
    assert frames == PaveReassembler().feed(capture)
    assert r.resyncs == 0


def test_resync_after_garbage(capture: bytes) -> None:
    raw = _frame_bytes(capture)
    garbage1 = b"\x00\x01garbage PaV"  # ends with a partial signature
    garbage2 = b"PaVE\x02\x04\x10\x00junk"  # a signature with header_size 16: not a header
    # the connection joined mid-frame: the tail of frame 3 and garbage1 form one garbage run
    tail = raw[3][30:]
    stream = tail + garbage1 + raw[0] + raw[1] + garbage2 + raw[2] + raw[4]
    for sizes in ([1], [5], [len(stream)]):
        frames, r = _feed_in(stream, sizes)
        assert [f.header.frame_number for f in frames] == [245401, 245402, 245403, 245405]
        assert r.resyncs == 2
        assert r.bytes_skipped == len(tail) + len(garbage1) + len(garbage2)
        assert r.pending == 0


def test_oversized_payload_rejected_before_buffering(capture: bytes) -> None:
    bogus = bytearray(capture[:68])
    struct.pack_into("<I", bogus, 8, PAVE_MAX_PAYLOAD_BYTES + 1)
    with pytest.raises(PaveError):
        decode_pave_header(bytes(bogus))
    r = PaveReassembler()
    assert r.feed(bytes(bogus) + capture) == PaveReassembler().feed(capture)
    assert r.resyncs == 1 and r.bytes_skipped == 68
    small = PaveReassembler(max_payload_bytes=5000)
    frames = small.feed(capture)
    assert [f.header.frame_number for f in frames] == [245402, 245403, 245404, 245405]


@pytest.mark.parametrize(
    ("offset", "fmt", "value"),
    [(0, "<4s", b"PaVF"), (6, "<H", 63), (6, "<H", 0), (6, "<H", 1000), (8, "<I", 20)],
)
def test_bad_headers(capture: bytes, offset: int, fmt: str, value: object) -> None:
    bogus = bytearray(capture[:200])
    struct.pack_into(fmt, bogus, offset, value)
    with pytest.raises(PaveError):
        decode_pave_header(bytes(bogus))


def test_signature_error_and_truncation(capture: bytes) -> None:
    with pytest.raises(PaveError, match="signature"):
        decode_pave_header(b"\x00" * 68)
    with pytest.raises(PaveError):
        decode_pave_header(capture[:67])  # header_size 68
    with pytest.raises(PaveError):
        decode_pave_header(b"PaV")


def test_header_64_round_trip_and_stream() -> None:
    payloads = [b"\x00\x00\x00\x01\x67" + b"s" * 9 + b"\x00\x00\x00\x01\x68" + b"p" * 5 + b"I" * 50]
    payloads += [b"\x00\x00\x00\x01\x61" + bytes(range(n)) for n in (0, 10, 200)]
    headers = [
        PaveHeader(
            payload_size=len(payloads[0]),
            frame_number=1,
            timestamp=0,
            frame_type=PaveFrameType.IDR_FRAME,
            header1_size=14,
            header2_size=10,
        )
    ] + [
        PaveHeader(payload_size=len(p), frame_number=i + 2, timestamp=33 * (i + 1))
        for i, p in enumerate(payloads[1:])
    ]
    stream = b"".join(encode_pave_frame(h, p) for h, p in zip(headers, payloads, strict=True))
    assert stream[6:8] == b"\x40\x00"
    frames, r = _feed_in(stream, [3])
    assert [(f.header, f.payload) for f in frames] == list(zip(headers, payloads, strict=True))
    assert r.resyncs == 0
    assert frames[0].sps == payloads[0][:14] and frames[0].pps == payloads[0][14:24]


def test_advertisement_has_no_payload() -> None:
    ad = PaveHeader(payload_size=500, control=1, advertised_size=500)
    wire = encode_pave_frame(ad, b"")
    nxt = encode_pave_frame(PaveHeader(payload_size=3), b"abc")
    frames = PaveReassembler().feed(wire + nxt)
    assert [f.payload for f in frames] == [b"", b"abc"]
    assert frames[0].header.is_advertisement


def test_encode_checks_sizes() -> None:
    with pytest.raises(PaveError):
        encode_pave_frame(PaveHeader(payload_size=4), b"abc")
    with pytest.raises(PaveError):
        PaveHeader(payload_size=0, header_size=68)  # extra must then be 4 bytes
    with pytest.raises(PaveError):
        PaveHeader(payload_size=0, header_size=63)
    with pytest.raises(PaveError):
        PaveHeader(payload_size=-1)
    with pytest.raises(PaveError):
        PaveHeader(payload_size=PAVE_MAX_PAYLOAD_BYTES + 1)
    with pytest.raises(PaveError):
        PaveHeader(payload_size=5, header1_size=4, header2_size=2)
    with pytest.raises(PaveError):
        PaveHeader(payload_size=5, reserved3=b"")
    h68 = PaveHeader(payload_size=0, header_size=68, extra=b"\x01\x02\x03\x04")
    assert decode_pave_header(encode_pave_header(h68)) == h68


def test_reset_drops_a_partial_frame(capture: bytes) -> None:
    r = PaveReassembler()
    assert r.feed(capture[:5000]) == []
    assert r.pending == 5000
    r.reset()
    assert r.feed(capture) == PaveReassembler().feed(capture)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400), st.integers(1, 50))
def test_garbage_never_raises(data: bytes, size: int) -> None:
    r = PaveReassembler()
    frames = []
    for i in range(0, len(data), size):
        frames.extend(r.feed(data[i : i + size]))
    assert r.bytes_skipped + r.pending + sum(f.header.header_size + len(f.payload) for f in frames) == len(
        data
    )


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=100), st.integers(1, 300))
def test_real_frames_survive_leading_garbage(data: bytes, size: int) -> None:
    frame = encode_pave_frame(
        dataclasses.replace(PaveHeader(payload_size=4), frame_number=7), b"\x00\x00\x01\x61"
    )
    garbage = data.replace(b"PaVE", b"xxxx")
    frames, r = _feed_in(garbage + frame, [size])
    assert [f.header.frame_number for f in frames] == [7]
    assert r.bytes_skipped == len(garbage)
