"""The emulator's live video (TCP 5555), sans-I/O: PaVE frames around a tiny, valid H.264 stream.

The AR.Drone 2.0 streams H.264 (Baseline, 640x368 coded, cropped to 640x360) in PaVE frames
(``shared/reference/ardrone-protocol.md`` section 5): an IDR frame (PaVE frame_type 1) carrying the
SPS (``header1_size`` 14 bytes with its start code) and PPS (``header2_size`` 10) before the IDR
slice (NAL type 5), then P frames (NAL type 1), a GOP of 15 at about 30 fps.

No H.264 encoder is needed (opencv-python-headless ships none: its FFmpeg has only the absent
v4l2m2m hardware encoder). The bitstream is written by hand and is genuinely decodable: the SPS/PPS
carry the parameters of a real drone's stream (Baseline, log2_max_frame_num 14, POC type 2, one
reference frame, 40x23 macroblocks, 8 lines of bottom crop; PPS pic_init_qp 0, pic_init_qs 12,
deblocking control present), so they are the same bytes as the captured ones; the IDR slice codes
every macroblock as I_16x16 DC prediction without residual (a uniform mid-grey picture, 1 byte per
macroblock) and a P slice skips every macroblock. FFmpeg's decoder (through cv2) reads it back.
It is the fallback of the synthetic camera (:mod:`sim_backend.camera`, :func:`make_video_source`)
when PyAV is not installed.

:class:`VideoSource` is the clock: frame ``k`` is due at ``k / fps`` seconds after the epoch (the
first ``now``), with timestamp ``round(k * 1000 / fps)`` ms. Each TCP connection has its own
:class:`VideoSession`, which starts with an IDR frame whatever the source's frame number, restarts
the GOP after a dropped frame (so that the stream stays decodable) and counts the stream byte
position as the drone does (slice bytes only, parameter sets excluded).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sim_backend.emulator import Emulator

from ardrone_proto.pave import (
    PAVE_BASE_HEADER_SIZE,
    PaveCodec,
    PaveFrameType,
    PaveHeader,
    encode_pave_frame,
)

__all__ = [
    "NAL_IDR_SLICE",
    "NAL_PPS",
    "NAL_SLICE",
    "NAL_SPS",
    "START_CODE",
    "FrameSlot",
    "H264Stream",
    "VideoConfig",
    "VideoSession",
    "VideoSource",
    "emulation_prevent",
    "make_video_source",
]

START_CODE = b"\x00\x00\x00\x01"
NAL_SLICE = 1  # coded slice of a non-IDR picture
NAL_IDR_SLICE = 5
NAL_SPS = 7
NAL_PPS = 8
_NAL_REF_IDC = 3  # every picture is a reference picture (the drone's NAL headers 0x67 0x68 0x65 0x61)

_PROFILE_BASELINE = 66
_CONSTRAINT_SET0 = 0x80
_LEVEL_3_0 = 30
_LOG2_MAX_FRAME_NUM = 14
_PIC_INIT_QP = 0  # pic_init_qp_minus26 = -26; slices set their own QP with slice_qp_delta
_PIC_INIT_QS = 12  # pic_init_qs_minus26 = -14 (only SP/SI slices use it)
_SLICE_QP = 26
_SLICE_TYPE_P_ALL = 5  # slice_type 5..9 = every slice of the picture has the same type
_SLICE_TYPE_I_ALL = 7
_MB_TYPE_I16X16_DC = 3  # I_16x16_2_0_0: DC prediction, no coded luma AC / chroma
_DISABLE_DEBLOCKING = 1


class _BitWriter:
    """MSB-first bit writer with the Exp-Golomb codes of H.264 clause 9.1."""

    def __init__(self) -> None:
        self._bits: list[str] = []

    def u(self, n: int, value: int) -> None:
        if n:
            self._bits.append(format(value, f"0{n}b"))

    def ue(self, value: int) -> None:
        code = format(value + 1, "b")
        self._bits.append("0" * (len(code) - 1) + code)

    def se(self, value: int) -> None:
        self.ue(2 * value - 1 if value > 0 else -2 * value)

    def trailing(self) -> bytes:
        """rbsp_trailing_bits (a stop bit, then zeros to the byte boundary) and the bytes."""
        bits = "".join(self._bits) + "1"
        bits += "0" * (-len(bits) % 8)
        return int(bits, 2).to_bytes(len(bits) // 8, "big")


def emulation_prevent(rbsp: bytes) -> bytes:
    """Insert 0x03 after any two zero bytes followed by a byte <= 3 (H.264 clause 7.4.1)."""
    out = bytearray()
    zeros = 0
    for byte in rbsp:
        if zeros >= 2 and byte <= 3:
            out.append(3)
            zeros = 0
        out.append(byte)
        zeros = zeros + 1 if byte == 0 else 0
    return bytes(out)


def _nal(nal_type: int, rbsp: bytes) -> bytes:
    return START_CODE + bytes([(_NAL_REF_IDC << 5) | nal_type]) + emulation_prevent(rbsp)


@dataclass(frozen=True)
class VideoConfig:
    """The live stream's format and rate (defaults: the AR.Drone 2.0's 360p H.264 stream)."""

    fps: float = 30.0
    gop: int = 15
    header_size: int = 68  # PaVE header: 64 (SDK struct) or 68 (firmware 2.x, four extra bytes)
    encoded_width: int = 640
    encoded_height: int = 368
    display_width: int = 640
    display_height: int = 360
    stream_id: int = 1  # as in the captured stream

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and 0 < self.fps <= 120):
            raise ValueError(f"fps: expected 0 < fps <= 120, got {self.fps!r}")
        if not 1 <= self.gop <= 1 << 14:
            raise ValueError(f"gop: expected 1..16384 frames, got {self.gop}")
        if self.header_size not in (64, 68):
            raise ValueError(f"header_size: expected 64 or 68, got {self.header_size}")
        for name in ("encoded_width", "encoded_height"):
            value = getattr(self, name)
            if not (16 <= value <= 4096 and value % 16 == 0):
                raise ValueError(f"{name}: expected a multiple of 16 in 16..4096, got {value}")
        for name, coded in (("display_width", self.encoded_width), ("display_height", self.encoded_height)):
            value = getattr(self, name)
            if not (2 <= value <= coded and value % 2 == 0):
                raise ValueError(f"{name}: expected an even number in 2..{coded}, got {value}")
        if not 0 <= self.stream_id <= 0xFFFF:
            raise ValueError(f"stream_id: expected 0..65535, got {self.stream_id}")

    @property
    def frame_period_s(self) -> float:
        return 1.0 / self.fps


class H264Stream:
    """The hand-written Baseline H.264 bitstream for one picture size (see the module docstring)."""

    def __init__(self, config: VideoConfig) -> None:
        self.config = config
        self.mbs_wide = config.encoded_width // 16
        self.mbs_high = config.encoded_height // 16
        self.macroblocks = self.mbs_wide * self.mbs_high
        self.sps = self._sps()
        self.pps = self._pps()
        self._idr: dict[int, bytes] = {}
        self._p: dict[int, bytes] = {}

    def _sps(self) -> bytes:
        cfg = self.config
        w = _BitWriter()
        w.u(8, _PROFILE_BASELINE)
        w.u(8, _CONSTRAINT_SET0)
        w.u(8, _LEVEL_3_0)
        w.ue(0)  # seq_parameter_set_id
        w.ue(_LOG2_MAX_FRAME_NUM - 4)
        w.ue(2)  # pic_order_cnt_type 2: output order = decoding order (no B frames)
        w.ue(1)  # max_num_ref_frames
        w.u(1, 0)  # gaps_in_frame_num_value_allowed_flag
        w.ue(self.mbs_wide - 1)
        w.ue(self.mbs_high - 1)
        w.u(1, 1)  # frame_mbs_only_flag
        w.u(1, 0)  # direct_8x8_inference_flag
        right = (cfg.encoded_width - cfg.display_width) // 2  # crop units of 2 luma samples (4:2:0)
        bottom = (cfg.encoded_height - cfg.display_height) // 2
        w.u(1, 1 if right or bottom else 0)  # frame_cropping_flag
        if right or bottom:
            w.ue(0)
            w.ue(right)
            w.ue(0)
            w.ue(bottom)
        w.u(1, 0)  # vui_parameters_present_flag
        return _nal(NAL_SPS, w.trailing())

    @staticmethod
    def _pps() -> bytes:
        w = _BitWriter()
        w.ue(0)  # pic_parameter_set_id
        w.ue(0)  # seq_parameter_set_id
        w.u(1, 0)  # entropy_coding_mode_flag: CAVLC
        w.u(1, 0)  # bottom_field_pic_order_in_frame_present_flag
        w.ue(0)  # num_slice_groups_minus1
        w.ue(0)  # num_ref_idx_l0_default_active_minus1
        w.ue(0)  # num_ref_idx_l1_default_active_minus1
        w.u(1, 0)  # weighted_pred_flag
        w.u(2, 0)  # weighted_bipred_idc
        w.se(_PIC_INIT_QP - 26)
        w.se(_PIC_INIT_QS - 26)
        w.se(0)  # chroma_qp_index_offset
        w.u(1, 1)  # deblocking_filter_control_present_flag
        w.u(1, 0)  # constrained_intra_pred_flag
        w.u(1, 0)  # redundant_pic_cnt_present_flag
        return _nal(NAL_PPS, w.trailing())

    def idr_slice(self, idr_pic_id: int) -> bytes:
        """An IDR picture: every macroblock I_16x16, DC predicted, nothing coded (mid-grey)."""
        key = idr_pic_id & 0xFFFF
        cached = self._idr.get(key)
        if cached is None:
            w = _BitWriter()
            w.ue(0)  # first_mb_in_slice
            w.ue(_SLICE_TYPE_I_ALL)
            w.ue(0)  # pic_parameter_set_id
            w.u(_LOG2_MAX_FRAME_NUM, 0)  # frame_num of an IDR picture
            w.ue(key)  # idr_pic_id
            w.u(1, 0)  # no_output_of_prior_pics_flag
            w.u(1, 0)  # long_term_reference_flag
            w.se(_SLICE_QP - _PIC_INIT_QP)  # slice_qp_delta
            w.ue(_DISABLE_DEBLOCKING)
            for _ in range(self.macroblocks):
                w.ue(_MB_TYPE_I16X16_DC)
                w.ue(0)  # intra_chroma_pred_mode: DC
                w.se(0)  # mb_qp_delta
                w.u(1, 1)  # Intra16x16DCLevel coeff_token, nC 0: TotalCoeff 0 -> "1"
            cached = self._idr[key] = _nal(NAL_IDR_SLICE, w.trailing())
        return cached

    def p_slice(self, frame_num: int) -> bytes:
        """A P picture with every macroblock skipped (a copy of the previous picture)."""
        key = frame_num % (1 << _LOG2_MAX_FRAME_NUM)
        cached = self._p.get(key)
        if cached is None:
            w = _BitWriter()
            w.ue(0)  # first_mb_in_slice
            w.ue(_SLICE_TYPE_P_ALL)
            w.ue(0)  # pic_parameter_set_id
            w.u(_LOG2_MAX_FRAME_NUM, key)
            w.u(1, 0)  # num_ref_idx_active_override_flag
            w.u(1, 0)  # ref_pic_list_modification_flag_l0
            w.u(1, 0)  # adaptive_ref_pic_marking_mode_flag
            w.se(_SLICE_QP - _PIC_INIT_QP)
            w.ue(_DISABLE_DEBLOCKING)
            w.ue(self.macroblocks)  # mb_skip_run: the whole picture
            cached = self._p[key] = _nal(NAL_SLICE, w.trailing())
        return cached


@dataclass(frozen=True)
class FrameSlot:
    """A frame time of the source: its frame number and PaVE timestamp (ms)."""

    frame_number: int
    timestamp_ms: int


class VideoSource:
    """The camera clock: which frames are due by ``now`` (the epoch is the first ``now``)."""

    def __init__(self, config: VideoConfig | None = None) -> None:
        self.config = config if config is not None else VideoConfig()
        self.h264 = H264Stream(self.config)
        self._epoch: float | None = None
        self._next = 0  # index of the next frame to emit

    def start(self, now: float) -> None:
        if self._epoch is None:
            self._epoch = now

    def due(self, now: float) -> list[FrameSlot]:
        """Every frame whose time is at or before ``now`` and was not returned yet.

        After a long stall (over 1 s of frames late) only the latest frame is returned: a camera
        does not replay the past, and a burst would only fill the clients' backlogs.
        """
        self.start(now)
        assert self._epoch is not None
        fps = self.config.fps
        last = math.floor((now - self._epoch) * fps + 1e-9)
        if last < self._next:
            return []
        first = max(self._next, last - math.ceil(fps) + 1) if last - self._next >= fps else self._next
        self._next = last + 1
        return [FrameSlot(k, round(k * 1000.0 / fps) & 0xFFFFFFFF) for k in range(first, last + 1)]

    def get_timer(self) -> float:
        """When the next frame is due (``inf`` before the epoch is set)."""
        if self._epoch is None:
            return math.inf
        return self._epoch + self._next / self.config.fps

    def session(self) -> VideoSession:
        """A new connection's stream state (its first frame is an IDR)."""
        return VideoSession(self.config, self.h264)

    def close(self) -> None:
        """Release what the source holds (nothing here; the camera stops its worker)."""


class VideoSession:
    """One TCP client's stream: GOP position, IDR count and stream byte position."""

    def __init__(self, config: VideoConfig, h264: H264Stream | None = None) -> None:
        self.config = config
        self.h264 = h264 if h264 is not None else H264Stream(config)
        self._gop_pos = 0  # 0 = the next frame is an IDR
        self._idr_count = 0
        self._position = 0
        self.frames = 0
        self.dropped = 0
        self._extra = b"\x00" * (config.header_size - PAVE_BASE_HEADER_SIZE)

    def restart_gop(self) -> None:
        """The next frame is an IDR (after a dropped frame the references are broken)."""
        self._gop_pos = 0

    def drop(self, slot: FrameSlot) -> None:
        """``slot`` was not sent (slow client): count it and make the next frame an IDR."""
        self.dropped += 1
        self.restart_gop()

    def next_is_idr(self) -> bool:
        return self._gop_pos == 0

    def encode(self, slot: FrameSlot) -> bytes:
        """The PaVE frame (header + Annex-B payload) for ``slot``; advances the GOP."""
        cfg = self.config
        h264 = self.h264
        if self._gop_pos == 0:
            sps, pps = h264.sps, h264.pps
            payload = sps + pps + h264.idr_slice(self._idr_count)
            self._idr_count += 1
            frame_type = PaveFrameType.IDR_FRAME
            header1, header2 = len(sps), len(pps)
        else:
            payload = h264.p_slice(self._gop_pos)
            frame_type = PaveFrameType.P_FRAME
            header1 = header2 = 0
        header = PaveHeader(
            payload_size=len(payload),
            frame_number=slot.frame_number & 0xFFFFFFFF,
            timestamp=slot.timestamp_ms,
            frame_type=frame_type,
            video_codec=PaveCodec.MPEG4_AVC,
            header_size=cfg.header_size,
            encoded_width=cfg.encoded_width,
            encoded_height=cfg.encoded_height,
            display_width=cfg.display_width,
            display_height=cfg.display_height,
            stream_byte_position_lw=self._position & 0xFFFFFFFF,
            stream_byte_position_uw=(self._position >> 32) & 0xFFFFFFFF,
            stream_id=cfg.stream_id,
            header1_size=header1,
            header2_size=header2,
            advertised_size=len(payload),
            extra=self._extra,
        )
        # The drone's byte position counts slice bytes only (the captured stream's positions
        # advance by payload_size - header1_size - header2_size).
        self._position += len(payload) - header1 - header2
        self._gop_pos = (self._gop_pos + 1) % cfg.gop
        self.frames += 1
        return encode_pave_frame(header, payload)


def make_video_source(
    config: VideoConfig | None = None, emulator: Emulator | None = None, *, camera: bool | None = None
) -> VideoSource:
    """The emulator's live video: the synthetic camera (:mod:`sim_backend.camera`) seeing the room
    from ``emulator``'s pose, or this module's grey stream.

    ``camera=None`` picks the camera when PyAV (with libx264) and OpenCV are installed and the grey
    stream otherwise; ``True`` insists on the camera (``ValueError`` without PyAV); ``False`` is the
    grey stream (deterministic bytes, no worker process).
    """
    from sim_backend.camera import CameraSource, camera_available

    if camera is None:
        camera = camera_available()
    elif camera and not camera_available():
        raise ValueError("video camera: needs PyAV with libx264 and OpenCV (pip install av opencv-python)")
    return CameraSource(config, emulator) if camera else VideoSource(config)
