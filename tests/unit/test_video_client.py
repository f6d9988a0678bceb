"""The ground station's video checks and records, sans I/O (frames built in memory or captured)."""

from __future__ import annotations

import base64
from pathlib import Path

import pytest

from ardrone_proto.pave import PaveFrame, PaveFrameType, PaveHeader, PaveReassembler
from groundstation.errors import UserError
from groundstation.video import (
    LogVideoSink,
    StreamChecker,
    VideoAccessUnit,
    VideoClientConfig,
    VideoStats,
    check_video_path,
    video_payload,
)

CAPTURE = (
    Path(__file__).resolve().parents[2].parent / "shared" / "vectors" / "ardrone" / "pave_68byte_header.bin"
)


def _frame(number: int, frame_type: int = PaveFrameType.P_FRAME, codec: int = 4) -> PaveFrame:
    return PaveFrame(
        PaveHeader(payload_size=3, frame_number=number, frame_type=frame_type, video_codec=codec), b"abc"
    )


def test_the_checker_waits_for_an_idr_then_counts_gaps_and_skips_to_the_next_idr() -> None:
    stats = VideoStats()
    checker = StreamChecker(stats)
    idr, p = PaveFrameType.IDR_FRAME, PaveFrameType.P_FRAME
    seq = [(10, p), (11, p), (12, idr), (13, p), (16, p), (17, p), (18, idr), (19, p), (19, p), (17, p)]
    passed = [n for n, t in seq if checker.check(_frame(n, t))]
    assert passed == [12, 13, 18, 19]
    assert stats.dropped == 2  # 14 and 15 never came
    assert stats.skipped_until_idr == 4  # 10, 11 (mid-GOP start) and 16, 17 (references lost)
    assert stats.out_of_order == 2 and stats.idr_frames == 2
    assert (stats.first_frame_number, stats.last_frame_number) == (10, 19)
    # Every frame number is accounted for: passed + skipped + dropped = the numbers' span.
    span = stats.last_frame_number - stats.first_frame_number + 1
    assert len(passed) + stats.skipped_until_idr + stats.dropped == span


def test_the_checker_refuses_other_codecs_and_frame_types_and_restarts_at_reconnect() -> None:
    stats = VideoStats()
    checker = StreamChecker(stats)
    assert not checker.check(_frame(1, PaveFrameType.IDR_FRAME, codec=2))  # P264, not H.264
    assert not checker.check(_frame(2, PaveFrameType.HEADERS))
    assert stats.bad_frames == 2
    assert checker.check(_frame(3, PaveFrameType.IDR_FRAME))
    checker.reset()  # a new connection: P frames are useless until the next IDR
    assert not checker.check(_frame(4))
    assert checker.check(_frame(5, PaveFrameType.I_FRAME))


def test_the_real_captured_stream_passes_the_checks_and_decodes() -> None:
    av = pytest.importorskip("av")
    if not CAPTURE.exists():
        pytest.skip(f"{CAPTURE} is absent (../shared not laid out beside the checkout)")
    frames = PaveReassembler().feed(CAPTURE.read_bytes())
    stats = VideoStats()
    checker = StreamChecker(stats)
    passed = [f for f in frames if checker.check(f)]
    assert len(passed) == 5 and stats.dropped == 0 and stats.first_frame_number == 245401
    dec = av.CodecContext.create("h264", "r")
    pictures = [pic for f in passed for pic in dec.decode(av.Packet(f.payload))]
    assert len(pictures) == 5 and (pictures[0].width, pictures[0].height) == (640, 360)


def test_the_video_record_carries_foxglove_compressed_video_fields() -> None:
    unit = VideoAccessUnit(12.5, 77, 2566, PaveFrameType.IDR_FRAME, b"\x00\x00\x00\x01\x67", 640, 360)
    payload = video_payload(unit, "front")
    assert payload["timestamp_ns"] == 12_500_000_000 and payload["frame_id"] == "front"
    assert payload["format"] == "h264" and base64.b64decode(payload["data_b64"]) == unit.data
    assert (
        payload["keyframe"] is True and payload["frame_number"] == 77 and payload["pave_timestamp_ms"] == 2566
    )

    class Refusing:
        def log(self, channel: str, now: float, payload: object) -> None:
            raise ValueError(f"channel: {channel!r} is unknown")

    sink = LogVideoSink(Refusing())
    sink(unit)
    sink(unit)
    assert sink.published == 0 and sink.failed is not None and "unknown" in sink.failed


def test_bad_client_settings_and_paths_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="port"):
        VideoClientConfig(host="127.0.0.1", port=0)
    with pytest.raises(ValueError, match="silence_timeout_s"):
        VideoClientConfig(host="127.0.0.1", silence_timeout_s=0.0)
    with pytest.raises(UserError, match=r"--video: expected a \.mp4"):
        check_video_path(tmp_path / "x.avi")
    with pytest.raises(UserError, match="does not exist"):
        check_video_path(tmp_path / "no" / "x.mp4")
