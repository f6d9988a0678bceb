"""PaVE (Parrot Video Encapsulation), the framing of the AR.Drone 2.0 video on TCP 5555.

Each H.264 frame is a little-endian header (SDK ``parrot_video_encapsulation_t``,
``video_encapsulation.h``; ``shared/reference/ardrone-protocol.md`` section 5) followed by
``payload_size`` bytes of Annex-B H.264. ``header_size`` is 64 or 68 in practice and must always be
honoured; the reserved bytes are not zero in real captures, so they are kept raw (never validated)
and re-encoding a decoded header gives back the same bytes.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from ardrone_proto.constants import PAVE_SIGNATURE
from ardrone_proto.errors import PaveError

__all__ = [
    "PAVE_BASE_HEADER_SIZE",
    "PAVE_MAX_HEADER_SIZE",
    "PAVE_MAX_PAYLOAD_BYTES",
    "PaveCodec",
    "PaveFrame",
    "PaveFrameType",
    "PaveHeader",
    "PaveReassembler",
    "decode_pave_header",
    "encode_pave_frame",
    "encode_pave_header",
]

# @0 signature, version, video_codec, header_size, payload_size, encoded w/h, display w/h,
# frame_number, timestamp, total_chunks, chunk_index, frame_type, control,
# stream_byte_position_lw/uw, stream_id, total_slices, slice_index, header1_size, header2_size,
# reserved2[2], advertised_size, reserved3[12]
_HEADER = struct.Struct("<4sBBHIHHHHIIBBBBIIHBBBB2sI12s")
PAVE_BASE_HEADER_SIZE = _HEADER.size  # 64
PAVE_MAX_HEADER_SIZE = 255
"""Larger than any real header (64 or 68); a bigger header_size means we are not on a header."""
PAVE_MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
"""A 720p H.264 I-frame is well under 1 MiB; a larger size is garbage, refused before buffering."""

CONTROL_ADVERTISEMENT = 1 << 0  # no payload follows this header
CONTROL_LAST_FRAME = 1 << 1


class PaveCodec:
    """``parrot_video_encapsulation_codecs_t``."""

    UNKNOWN = 0
    VLIB = 1
    P264 = 2
    MPEG4_VISUAL = 3
    MPEG4_AVC = 4  # H.264


class PaveFrameType:
    """``parrot_video_encapsulation_frametypes_t``."""

    UNKNOWN = 0
    IDR_FRAME = 1  # SPS + PPS + I slice
    I_FRAME = 2
    P_FRAME = 3
    HEADERS = 4


def _check_uint(name: str, value: object, bits: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < (1 << bits):
        raise PaveError(f"{name} must be an unsigned {bits}-bit int, got {value!r}")


_UINT_FIELDS: tuple[tuple[str, int], ...] = (
    ("version", 8),
    ("video_codec", 8),
    ("header_size", 16),
    ("payload_size", 32),
    ("encoded_width", 16),
    ("encoded_height", 16),
    ("display_width", 16),
    ("display_height", 16),
    ("frame_number", 32),
    ("timestamp", 32),
    ("total_chunks", 8),
    ("chunk_index", 8),
    ("frame_type", 8),
    ("control", 8),
    ("stream_byte_position_lw", 32),
    ("stream_byte_position_uw", 32),
    ("stream_id", 16),
    ("total_slices", 8),
    ("slice_index", 8),
    ("header1_size", 8),
    ("header2_size", 8),
    ("advertised_size", 32),
)


@dataclass(frozen=True)
class PaveHeader:
    """A PaVE header with the SDK's field names; ``extra`` holds bytes 64..header_size."""

    payload_size: int
    frame_number: int = 0
    timestamp: int = 0  # ms
    frame_type: int = PaveFrameType.P_FRAME
    version: int = 2
    video_codec: int = PaveCodec.MPEG4_AVC
    header_size: int = PAVE_BASE_HEADER_SIZE
    encoded_width: int = 640
    encoded_height: int = 368
    display_width: int = 640
    display_height: int = 360
    total_chunks: int = 1
    chunk_index: int = 0
    control: int = 0
    stream_byte_position_lw: int = 0
    stream_byte_position_uw: int = 0
    stream_id: int = 0
    total_slices: int = 1
    slice_index: int = 0
    header1_size: int = 0
    header2_size: int = 0
    reserved2: bytes = b"\x00" * 2
    advertised_size: int = 0
    reserved3: bytes = b"\x00" * 12
    extra: bytes = b""
    signature: bytes = PAVE_SIGNATURE

    def __post_init__(self) -> None:
        for name, bits in _UINT_FIELDS:
            _check_uint(name, getattr(self, name), bits)
        if self.signature != PAVE_SIGNATURE:
            raise PaveError(f"bad PaVE signature {self.signature!r}")
        if not PAVE_BASE_HEADER_SIZE <= self.header_size <= PAVE_MAX_HEADER_SIZE:
            raise PaveError(
                f"header_size {self.header_size} outside [{PAVE_BASE_HEADER_SIZE}, {PAVE_MAX_HEADER_SIZE}]"
            )
        if len(self.extra) != self.header_size - PAVE_BASE_HEADER_SIZE:
            raise PaveError(f"extra must hold header_size - 64 = {self.header_size - 64} bytes")
        if len(self.reserved2) != 2 or len(self.reserved3) != 12:
            raise PaveError("reserved2 must be 2 bytes and reserved3 12 bytes")
        if self.payload_size > PAVE_MAX_PAYLOAD_BYTES:
            raise PaveError(f"payload_size {self.payload_size} over the {PAVE_MAX_PAYLOAD_BYTES}-byte limit")
        if not self.is_advertisement and self.header1_size + self.header2_size > self.payload_size:
            raise PaveError(
                f"header1_size + header2_size = {self.header1_size + self.header2_size} "
                f"exceeds payload_size {self.payload_size}"
            )

    @property
    def is_advertisement(self) -> bool:
        """Control bit 0: the header announces a frame and no payload follows it."""
        return bool(self.control & CONTROL_ADVERTISEMENT)

    @property
    def wire_payload_size(self) -> int:
        """The number of payload bytes that follow this header in the stream."""
        return 0 if self.is_advertisement else self.payload_size

    @property
    def stream_byte_position(self) -> int:
        return (self.stream_byte_position_uw << 32) | self.stream_byte_position_lw


@dataclass(frozen=True)
class PaveFrame:
    """One header and its payload (Annex-B H.264)."""

    header: PaveHeader
    payload: bytes

    @property
    def sps(self) -> bytes:
        return self.payload[: self.header.header1_size]

    @property
    def pps(self) -> bytes:
        h1 = self.header.header1_size
        return self.payload[h1 : h1 + self.header.header2_size]


def decode_pave_header(data: bytes | bytearray | memoryview) -> PaveHeader:
    """Read the header at the start of ``data`` (bytes after ``header_size`` are ignored)."""
    if len(data) < 8:
        raise PaveError(f"need at least 8 bytes to read a PaVE header, got {len(data)}")
    if bytes(data[:4]) != PAVE_SIGNATURE:
        raise PaveError(f"bad PaVE signature {bytes(data[:4])!r}")
    header_size: int = struct.unpack_from("<H", data, 6)[0]
    if header_size < PAVE_BASE_HEADER_SIZE:
        raise PaveError(f"header_size {header_size} is smaller than {PAVE_BASE_HEADER_SIZE}")
    if len(data) < header_size:
        raise PaveError(f"truncated PaVE header: {len(data)} of {header_size} bytes")
    (
        signature,
        version,
        video_codec,
        header_size,
        payload_size,
        encoded_width,
        encoded_height,
        display_width,
        display_height,
        frame_number,
        timestamp,
        total_chunks,
        chunk_index,
        frame_type,
        control,
        lw,
        uw,
        stream_id,
        total_slices,
        slice_index,
        header1_size,
        header2_size,
        reserved2,
        advertised_size,
        reserved3,
    ) = _HEADER.unpack_from(data, 0)
    return PaveHeader(
        signature=signature,
        version=version,
        video_codec=video_codec,
        header_size=header_size,
        payload_size=payload_size,
        encoded_width=encoded_width,
        encoded_height=encoded_height,
        display_width=display_width,
        display_height=display_height,
        frame_number=frame_number,
        timestamp=timestamp,
        total_chunks=total_chunks,
        chunk_index=chunk_index,
        frame_type=frame_type,
        control=control,
        stream_byte_position_lw=lw,
        stream_byte_position_uw=uw,
        stream_id=stream_id,
        total_slices=total_slices,
        slice_index=slice_index,
        header1_size=header1_size,
        header2_size=header2_size,
        reserved2=reserved2,
        advertised_size=advertised_size,
        reserved3=reserved3,
        extra=bytes(data[PAVE_BASE_HEADER_SIZE:header_size]),
    )


def encode_pave_header(header: PaveHeader) -> bytes:
    h = header
    return (
        _HEADER.pack(
            h.signature,
            h.version,
            h.video_codec,
            h.header_size,
            h.payload_size,
            h.encoded_width,
            h.encoded_height,
            h.display_width,
            h.display_height,
            h.frame_number,
            h.timestamp,
            h.total_chunks,
            h.chunk_index,
            h.frame_type,
            h.control,
            h.stream_byte_position_lw,
            h.stream_byte_position_uw,
            h.stream_id,
            h.total_slices,
            h.slice_index,
            h.header1_size,
            h.header2_size,
            h.reserved2,
            h.advertised_size,
            h.reserved3,
        )
        + h.extra
    )


def encode_pave_frame(header: PaveHeader, payload: bytes) -> bytes:
    """Header + payload; ``len(payload)`` must be what the header says follows it."""
    if len(payload) != header.wire_payload_size:
        raise PaveError(f"payload is {len(payload)} bytes but the header says {header.wire_payload_size}")
    return encode_pave_header(header) + bytes(payload)


@dataclass
class PaveReassembler:
    """Cuts a TCP 5555 byte stream (chunks of any size) into PaVE frames.

    Bytes that are not a readable header are skipped up to the next "PaVE" signature;
    ``resyncs`` counts those garbage runs and ``bytes_skipped`` their length.
    """

    max_payload_bytes: int = PAVE_MAX_PAYLOAD_BYTES
    resyncs: int = 0
    bytes_skipped: int = 0
    frames: int = 0
    _buffer: bytearray = field(default_factory=bytearray, init=False, repr=False)
    _header: PaveHeader | None = field(default=None, init=False, repr=False)
    _skipping: bool = field(default=False, init=False, repr=False)

    def _skip(self, n: int) -> None:
        if n <= 0:
            return
        if not self._skipping:
            self._skipping = True
            self.resyncs += 1
        self.bytes_skipped += n
        del self._buffer[:n]

    def feed(self, chunk: bytes) -> list[PaveFrame]:
        self._buffer += chunk
        out: list[PaveFrame] = []
        buf = self._buffer
        while True:
            if self._header is None:
                pos = buf.find(PAVE_SIGNATURE)
                if pos < 0:
                    # Keep a tail that could be the start of a signature split across chunks.
                    keep = next((k for k in (3, 2, 1) if buf.endswith(PAVE_SIGNATURE[:k])), 0)
                    self._skip(len(buf) - keep)
                    return out
                self._skip(pos)
                if len(buf) < 8:
                    return out
                header_size = buf[6] | (buf[7] << 8)
                if PAVE_BASE_HEADER_SIZE <= header_size <= PAVE_MAX_HEADER_SIZE and len(buf) < header_size:
                    return out
                try:
                    header = decode_pave_header(buf)
                    if header.payload_size > self.max_payload_bytes:
                        raise PaveError(f"payload_size {header.payload_size} over {self.max_payload_bytes}")
                except PaveError:
                    self._skip(1)  # a "PaVE" inside garbage: look for the next one
                    continue
                self._header = header
                self._skipping = False
            header = self._header
            total = header.header_size + header.wire_payload_size
            if len(buf) < total:
                return out
            out.append(PaveFrame(header, bytes(buf[header.header_size : total])))
            del buf[:total]
            self._header = None
            self.frames += 1

    @property
    def pending(self) -> int:
        """Bytes held towards the next frame."""
        return len(self._buffer)

    def reset(self) -> None:
        """Forget a partial frame (after a reconnect the stream starts afresh)."""
        self._buffer.clear()
        self._header = None
        self._skipping = False
