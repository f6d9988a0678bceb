"""The emulator's PaVE video stream, sans-I/O: framing, GOP, NAL units, timing, decodability."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from ardrone_proto.pave import PaveCodec, PaveFrame, PaveFrameType, PaveReassembler
from sim_backend.video import (
    NAL_IDR_SLICE,
    NAL_PPS,
    NAL_SLICE,
    NAL_SPS,
    START_CODE,
    FrameSlot,
    VideoConfig,
    VideoSource,
    emulation_prevent,
)


def _nal_units(payload: bytes) -> list[bytes]:
    """Annex-B split on 4-byte start codes (what the generator writes)."""
    assert payload.startswith(START_CODE)
    return [unit for unit in payload.split(START_CODE)[1:]]


def _stream(source: VideoSource, times: list[float]) -> tuple[list[FrameSlot], bytes]:
    session = source.session()
    slots = [slot for t in times for slot in source.due(t)]
    return slots, b"".join(session.encode(slot) for slot in slots)


def _frames(data: bytes, chunk: int = 997) -> list[PaveFrame]:
    reassembler = PaveReassembler()
    frames = [f for i in range(0, len(data), chunk) for f in reassembler.feed(data[i : i + chunk])]
    assert reassembler.resyncs == 0 and reassembler.bytes_skipped == 0 and reassembler.pending == 0
    return frames


@pytest.mark.parametrize("header_size", [68, 64])
def test_stream_parses_back_with_headers_sizes_and_gop(header_size: int) -> None:
    source = VideoSource(VideoConfig(header_size=header_size))
    source.start(0.0)
    slots, data = _stream(source, [k * 0.01 for k in range(1, 201)])  # 2 s in 10 ms polls
    frames = _frames(data)
    assert len(frames) == len(slots) == 61  # frames 0..60 at 30 fps
    for k, (frame, slot) in enumerate(zip(frames, slots, strict=True)):
        h = frame.header
        assert h.header_size == header_size and len(h.extra) == header_size - 64
        assert (h.version, h.video_codec) == (2, PaveCodec.MPEG4_AVC)
        assert (h.encoded_width, h.encoded_height, h.display_width, h.display_height) == (640, 368, 640, 360)
        assert (
            (h.frame_number, h.timestamp) == (slot.frame_number, slot.timestamp_ms) == (k, round(k * 100 / 3))
        )
        assert (h.total_chunks, h.chunk_index, h.total_slices, h.slice_index, h.control) == (1, 0, 1, 0, 0)
        assert h.payload_size == h.advertised_size == len(frame.payload)
        units = _nal_units(frame.payload)
        if k % 15 == 0:
            assert h.frame_type == PaveFrameType.IDR_FRAME
            assert (h.header1_size, h.header2_size) == (14, 10)
            assert frame.sps == START_CODE + units[0] and frame.pps == START_CODE + units[1]
            assert [u[0] for u in units] == [0x67, 0x68, 0x65]  # nal_ref_idc 3, types 7, 8, 5
            assert [u[0] & 0x1F for u in units] == [NAL_SPS, NAL_PPS, NAL_IDR_SLICE]
        else:
            assert h.frame_type == PaveFrameType.P_FRAME
            assert (h.header1_size, h.header2_size) == (0, 0)
            assert [u[0] for u in units] == [0x61] and units[0][0] & 0x1F == NAL_SLICE
    # Byte position: slice bytes of the frames before (parameter sets excluded), as the drone.
    position = 0
    for frame in frames:
        assert frame.header.stream_byte_position == position
        position += frame.header.payload_size - frame.header.header1_size - frame.header.header2_size
    deltas = {b.header.timestamp - a.header.timestamp for a, b in itertools.pairwise(frames)}
    assert deltas == {33, 34}


def test_every_session_starts_with_an_idr_whatever_the_frame_number() -> None:
    source = VideoSource()
    source.start(10.0)
    source.due(10.25)  # frames 0..7 go to nobody
    late = source.session()
    slot = source.due(10.3)
    assert [s.frame_number for s in slot] == [8, 9]
    first, second = _frames(late.encode(slot[0]) + late.encode(slot[1]))
    assert first.header.frame_number == 8 and first.header.frame_type == PaveFrameType.IDR_FRAME
    assert second.header.frame_type == PaveFrameType.P_FRAME
    assert first.header.stream_byte_position == 0  # a new connection's stream starts afresh


def test_a_dropped_frame_restarts_the_gop() -> None:
    source = VideoSource()
    session = source.session()
    slots = [FrameSlot(k, k * 33) for k in range(6)]
    out = [session.encode(slots[0]), session.encode(slots[1])]
    session.drop(slots[2])
    out += [session.encode(s) for s in slots[3:]]
    frames = _frames(b"".join(out))
    assert [f.header.frame_type for f in frames] == [1, 3, 1, 3, 3]
    assert [f.header.frame_number for f in frames] == [0, 1, 3, 4, 5]
    assert session.dropped == 1 and session.frames == 5


def test_frame_times_timer_and_no_replay_after_a_stall() -> None:
    source = VideoSource(VideoConfig(fps=25.0))
    assert source.get_timer() == float("inf")
    source.start(100.0)
    assert source.get_timer() == pytest.approx(100.0)
    assert [s.frame_number for s in source.due(100.0)] == [0]
    assert source.due(100.039) == [] and source.get_timer() == pytest.approx(100.04)
    assert [s.frame_number for s in source.due(100.2)] == [1, 2, 3, 4, 5]
    assert [s.timestamp_ms for s in source.due(100.24)] == [240]
    stalled = source.due(110.0)  # 10 s without a poll: at most one second of frames
    assert len(stalled) == 25 and stalled[-1].frame_number == 250


def test_gop_and_fps_are_configurable_and_checked() -> None:
    source = VideoSource(VideoConfig(gop=4, fps=10.0))
    source.start(0.0)
    _slots, data = _stream(source, [k * 0.1 for k in range(9)])
    assert [f.header.frame_type for f in _frames(data)] == [1, 3, 3, 3, 1, 3, 3, 3, 1]
    for bad in (
        {"header_size": 66},
        {"fps": 0.0},
        {"gop": 0},
        {"encoded_width": 650},
        {"display_height": 370},
        {"fps": float("nan")},
    ):
        with pytest.raises(ValueError, match=next(iter(bad))):
            VideoConfig(**bad)  # type: ignore[arg-type]


def test_emulation_prevention() -> None:
    assert (
        emulation_prevent(b"\x00\x00\x01\x00\x00\x00\x00\x00\x04")
        == b"\x00\x00\x03\x01\x00\x00\x03\x00\x00\x03\x00\x04"
    )
    assert emulation_prevent(b"\x00\x00\x04\x00") == b"\x00\x00\x04\x00"
    source = VideoSource()
    h264 = source.h264
    for unit in (h264.sps, h264.pps, h264.idr_slice(0), h264.idr_slice(300), h264.p_slice(14)):
        body = unit[4:]
        assert all(
            body[i : i + 3] not in (b"\x00\x00\x00", b"\x00\x00\x01", b"\x00\x00\x02")
            for i in range(len(body) - 2)
        )


def test_parameter_sets_are_the_drones(ardrone_vectors: Path) -> None:
    """SPS and PPS carry the parameters of the captured stream: the very same bytes."""
    frames = PaveReassembler().feed((ardrone_vectors / "pave_68byte_header.bin").read_bytes())
    idr = next(f for f in frames if f.header.frame_type == PaveFrameType.IDR_FRAME)
    h264 = VideoSource().h264
    assert (h264.sps, h264.pps) == (idr.sps, idr.pps)
    assert len(h264.sps) == 14 and len(h264.pps) == 10


def test_the_stream_decodes_with_ffmpeg(tmp_path: Path) -> None:
    """OpenCV's FFmpeg decoder reads every frame: 640x360 (cropped), uniform mid-grey."""
    cv2 = pytest.importorskip("cv2")
    source = VideoSource()
    source.start(0.0)
    _slots, data = _stream(source, [k / 30 for k in range(1, 35)])
    frames = _frames(data)
    path = tmp_path / "stream.h264"
    path.write_bytes(b"".join(f.payload for f in frames))
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    assert cap.isOpened()
    decoded = []
    try:
        while True:
            ok, image = cap.read()
            if not ok:
                break
            decoded.append(image)
    finally:
        cap.release()
    assert len(decoded) == len(frames) == 35
    for image in decoded:
        assert image.shape == (360, 640, 3)
        assert int(image.min()) >= 120 and int(image.max()) <= 136  # DC prediction from 128
