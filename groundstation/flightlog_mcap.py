"""The flight log's MCAP file, written here record by record (the format's public specification,
https://mcap.dev/spec): one ``bytearray`` append per message, whole chunks to the file.

Why not the SDK's writer (issue 17): a native ``BaseChannel.log`` call per message cost ~12 µs inside
a flight (~2.4 µs when called in a tight loop): every call runs the SDK's sink fan-out, locks, the
chunk and index bookkeeping and buffered writes through cold caches between two control ticks. Here
a message costs one ``struct`` pack and two ``bytearray`` appends in the tick; the message indexes,
the compression and the file write happen once per chunk (at each flush, ~1 s of log time).

File layout (as foxglove-sdk's writer lays it out, so every reader sees the same structure): magic,
Header, Metadata and Attachments outside chunks, Chunks (Schema and Channel records inside the first
chunk that uses them, then Messages) each followed by its MessageIndex records, DataEnd, the summary
(Schemas, Channels, Statistics, ChunkIndexes, AttachmentIndexes, MetadataIndexes), the summary
offsets, Footer, magic. Chunks are written whole: a killed process leaves complete chunks and at
most a partial tail, which readers stop at.
"""

from __future__ import annotations

import os
import struct
import sys
import zlib
from array import array
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

MAGIC = b"\x89MCAP0\r\n"

_OP_HEADER = 0x01
_OP_FOOTER = 0x02
_OP_SCHEMA = 0x03
_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_MESSAGE_INDEX = 0x07
_OP_CHUNK_INDEX = 0x08
_OP_ATTACHMENT = 0x09
_OP_ATTACHMENT_INDEX = 0x0A
_OP_STATISTICS = 0x0B
_OP_METADATA = 0x0C
_OP_METADATA_INDEX = 0x0D
_OP_SUMMARY_OFFSET = 0x0E
_OP_DATA_END = 0x0F

# opcode, record length, channel id, sequence, log time, publish time (the data follows).
_MESSAGE_HEAD_STRUCT = struct.Struct("<BQHIQQ")
_MESSAGE_HEAD_INTO = _MESSAGE_HEAD_STRUCT.pack_into
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD_STRUCT.size
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_RECORD_HEAD = struct.Struct("<BQ").pack
_U16 = struct.Struct("<H").pack
_U32 = struct.Struct("<I").pack
_U64 = struct.Struct("<Q").pack
_LITTLE = sys.byteorder == "little"

COMPRESSIONS = ("none", "zstd", "lz4")
Buffer = bytes | bytearray | memoryview


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return _U32(len(data)) + data


def _string_map(values: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in sorted(values.items()))
    return _U32(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEAD(opcode, len(body)) + body


def _compressor(compression: str, zstd_level: int) -> tuple[str, Callable[[Buffer], bytes] | None]:
    """The chunk's compression name in the file and its function (None: stored as is)."""
    if compression == "none":
        return "", None
    if compression == "zstd":
        import zstandard

        return "zstd", zstandard.ZstdCompressor(level=zstd_level).compress
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return "lz4", lz4.frame.compress
    raise ValueError(f"compression: expected one of {', '.join(COMPRESSIONS)}, got {compression!r}")


class McapChannel:
    """One channel of an :class:`McapFile`; :meth:`log` is the per-message hot path."""

    __slots__ = ("_file", "count", "id")

    def __init__(self, file: McapFile, channel_id: int) -> None:
        self._file = file
        self.id = channel_id
        self.count = 0

    def log(self, data: bytes, log_time_ns: int) -> None:
        """Append one message (``data``: the encoded message) at ``log_time_ns`` (also its publish time)."""
        f = self._file
        pos = f.size
        end = pos + _MESSAGE_HEAD_SIZE + len(data)
        if end > f.capacity:
            pos = f.make_room(_MESSAGE_HEAD_SIZE + len(data))
            end = pos + _MESSAGE_HEAD_SIZE + len(data)
        buf = f.chunk
        # Packed in place: the chunk's buffer is allocated once (no growth, no temporary bytes).
        _MESSAGE_HEAD_INTO(
            buf, pos, _OP_MESSAGE, _MESSAGE_FIXED + len(data), self.id, self.count, log_time_ns, log_time_ns
        )
        buf[pos + _MESSAGE_HEAD_SIZE : end] = data
        f.size = end
        f.index.append((self.id, log_time_ns, pos))
        self.count += 1


class McapFile:
    """A chunked, indexed MCAP file (``compression``: none, zstd or lz4 chunks).

    Messages accumulate in the open chunk (the first :attr:`size` bytes of :attr:`chunk`, a buffer
    of ``chunk_size`` bytes allocated once; :attr:`index`); :meth:`finish_chunk` writes it with its
    message indexes in one ``writev`` call when the next message would not fit, or on
    :meth:`flush`. Metadata and attachments are written outside chunks (the open chunk first).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        profile: str = "",
        library: str = "",
        compression: str = "none",
        chunk_size: int = 256 * 1024,
        zstd_level: int = 1,
    ) -> None:
        self._compression, self._compress = _compressor(compression, zstd_level)
        self.path = Path(path)
        self._stream = open(self.path, "wb", buffering=0)  # noqa: SIM115 (closed by close())
        self._fd = self._stream.fileno()
        self.capacity = chunk_size
        self.chunk = bytearray(chunk_size)
        self.size = 0
        """Bytes of :attr:`chunk` in use: the open chunk's records."""
        self.index: list[tuple[int, int, int]] = []
        """The open chunk's messages: ``(channel id, log time, offset in the chunk)``."""
        self.closed = False
        self._position = 0
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._schema_records: list[bytes] = []
        self._channels: list[McapChannel] = []
        self._channel_records: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._message_start = -1
        self._message_end = 0
        self._write(MAGIC + _record(_OP_HEADER, _string(profile) + _string(library)))

    # --- records outside the hot path ---------------------------------------------------------

    def _write(self, *parts: Buffer) -> None:
        """Append ``parts`` to the file in one system call (no joined copy of a chunk)."""
        total = sum(len(p) for p in parts)
        written = os.writev(self._fd, parts) if len(parts) > 1 else self._stream.write(parts[0])
        if written != total:  # a short write (a full disk, a signal): the rest the plain way
            self._stream.write(b"".join(parts)[written or 0 :])
        self._position += total

    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        """The id of a schema (the same schema twice: the same id)."""
        key = (name, encoding, bytes(data))
        schema_id = self._schemas.get(key)
        if schema_id is None:
            schema_id = self._schemas[key] = len(self._schemas) + 1
            record = _record(
                _OP_SCHEMA, _U16(schema_id) + _string(name) + _string(encoding) + _U32(len(data)) + data
            )
            self._schema_records.append(record)
            self._put(record)  # before the messages that need it, for streaming readers
        return schema_id

    def add_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Mapping[str, str] | None = None
    ) -> McapChannel:
        """A new channel on ``topic`` (its Channel record goes into the open chunk)."""
        if self.closed:
            raise ValueError("log: the MCAP file is closed")
        channel = McapChannel(self, len(self._channels) + 1)
        record = _record(
            _OP_CHANNEL,
            _U16(channel.id)
            + _U16(schema_id)
            + _string(topic)
            + _string(message_encoding)
            + _string_map(metadata or {}),
        )
        self._channels.append(channel)
        self._channel_records.append(record)
        self._put(record)
        return channel

    def write_metadata(self, name: str, metadata: Mapping[str, str]) -> None:
        self.finish_chunk()
        offset = self._position
        record = _record(_OP_METADATA, _string(name) + _string_map(metadata))
        self._write(record)
        self._metadata_indexes.append(
            _record(_OP_METADATA_INDEX, _U64(offset) + _U64(len(record)) + _string(name))
        )

    def attach(self, name: str, media_type: str, data: bytes, log_time: int, create_time: int) -> None:
        self.finish_chunk()
        offset = self._position
        body = (
            _U64(log_time) + _U64(create_time) + _string(name) + _string(media_type) + _U64(len(data)) + data
        )
        record = _record(_OP_ATTACHMENT, body + _U32(zlib.crc32(body)))
        self._write(record)
        self._attachment_indexes.append(
            _record(
                _OP_ATTACHMENT_INDEX,
                _U64(offset)
                + _U64(len(record))
                + _U64(log_time)
                + _U64(create_time)
                + _U64(len(data))
                + _string(name)
                + _string(media_type),
            )
        )

    # --- chunks ------------------------------------------------------------------------------

    def _put(self, record: bytes) -> None:
        pos = self.size
        if pos + len(record) > self.capacity:
            pos = self.make_room(len(record))
        self.chunk[pos : pos + len(record)] = record
        self.size = pos + len(record)

    def make_room(self, need: int) -> int:
        """Finish the open chunk (if it holds a message) so that ``need`` more bytes fit; the buffer
        grows when a single record is larger. Returns where the next record goes."""
        self.finish_chunk()
        if self.size + need > self.capacity:
            self.chunk.extend(bytes(self.size + need - self.capacity))
            self.capacity = len(self.chunk)
        return self.size

    def finish_chunk(self) -> None:
        """Write the open chunk (if it holds a message) and its message indexes to the file."""
        index = self.index
        if not index:
            return  # schema and channel records wait for the chunk of their first message
        view = memoryview(self.chunk)
        records = view[: self.size]  # written as is: no copy of the chunk's bytes
        self.size = 0
        self.index = []
        per_channel: dict[int, list[int]] = {}
        start = end = index[0][1]
        for channel_id, ns, offset in index:
            entries = per_channel.get(channel_id)
            if entries is None:
                entries = per_channel[channel_id] = []
            entries.append(ns)
            entries.append(offset)
            if ns < start:
                start = ns
            elif ns > end:
                end = ns
        stored = records if self._compress is None else self._compress(records)
        fields = (
            _U64(start)
            + _U64(end)
            + _U64(len(records))
            + _U32(zlib.crc32(records))
            + _string(self._compression)
            + _U64(len(stored))
        )
        chunk_length = 9 + len(fields) + len(stored)
        parts: list[Buffer] = [_RECORD_HEAD(_OP_CHUNK, len(fields) + len(stored)) + fields, stored]
        chunk_offset = self._position
        index_offsets = []
        position = chunk_offset + chunk_length
        for channel_id in sorted(per_channel):
            pairs = array("Q", per_channel[channel_id])
            if not _LITTLE:
                pairs.byteswap()
            raw = pairs.tobytes()
            record = (
                _RECORD_HEAD(_OP_MESSAGE_INDEX, 2 + 4 + len(raw)) + _U16(channel_id) + _U32(len(raw)) + raw
            )
            index_offsets.append(_U16(channel_id) + _U64(position))
            parts.append(record)
            position += len(record)
        offsets = b"".join(index_offsets)
        self._chunk_indexes.append(
            _record(
                _OP_CHUNK_INDEX,
                _U64(start)
                + _U64(end)
                + _U64(chunk_offset)
                + _U64(chunk_length)
                + _U32(len(offsets))
                + offsets
                + _U64(position - chunk_offset - chunk_length)
                + _string(self._compression)
                + _U64(len(stored))
                + _U64(len(records)),
            )
        )
        if self._message_start < 0 or start < self._message_start:
            self._message_start = start
        if end > self._message_end:
            self._message_end = end
        self._write(*parts)
        records.release()
        view.release()

    def flush(self) -> None:
        """Write the open chunk: every message logged so far is in the file (survives a crash)."""
        if not self.closed:
            self.finish_chunk()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file. Idempotent."""
        if self.closed:
            return
        try:
            if self.size and not self.index:
                # Channels that never carried a message: their records still belong in the data.
                self._write(bytes(self.chunk[: self.size]))
                self.size = 0
            self.finish_chunk()
            # No data section CRC (0: "not computed", as the format allows): each chunk has its own.
            self._write(_record(_OP_DATA_END, _U32(0)))
            summary_start = self._position
            groups: list[tuple[int, list[bytes]]] = [
                (_OP_SCHEMA, self._schema_records),
                (_OP_CHANNEL, self._channel_records),
                (_OP_STATISTICS, [self._statistics()]),
                (_OP_CHUNK_INDEX, self._chunk_indexes),
                (_OP_ATTACHMENT_INDEX, self._attachment_indexes),
                (_OP_METADATA_INDEX, self._metadata_indexes),
            ]
            summary = bytearray()
            offsets = bytearray()
            for opcode, records in groups:
                if records:
                    group = b"".join(records)
                    offsets += _record(
                        _OP_SUMMARY_OFFSET,
                        bytes((opcode,)) + _U64(summary_start + len(summary)) + _U64(len(group)),
                    )
                    summary += group
            summary_offset_start = summary_start + len(summary)
            tail = bytes(summary + offsets)
            footer_head = (
                _RECORD_HEAD(_OP_FOOTER, 8 + 8 + 4) + _U64(summary_start) + _U64(summary_offset_start)
            )
            crc = zlib.crc32(footer_head, zlib.crc32(tail))
            self._stream.write(tail + footer_head + _U32(crc) + MAGIC)
        finally:
            self.closed = True
            self._stream.close()

    def _statistics(self) -> bytes:
        counts = b"".join(_U16(c.id) + _U64(c.count) for c in self._channels if c.count)
        return _record(
            _OP_STATISTICS,
            _U64(sum(c.count for c in self._channels))
            + _U16(len(self._schema_records))
            + _U32(len(self._channels))
            + _U32(len(self._attachment_indexes))
            + _U32(len(self._metadata_indexes))
            + _U32(len(self._chunk_indexes))
            + _U64(max(self._message_start, 0))
            + _U64(self._message_end)
            + _U32(len(counts))
            + counts,
        )


def open_channel(file: McapFile) -> Callable[[str, str, str, bytes, str], Callable[[bytes, int], None]]:
    """The ``open(topic, schema name, schema encoding, schema data, message encoding)`` of a file."""

    def opener(topic: str, name: str, encoding: str, data: bytes, message_encoding: str) -> Any:
        return file.add_channel(topic, message_encoding, file.add_schema(name, encoding, data)).log

    return opener
