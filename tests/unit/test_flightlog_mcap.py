"""The flight log's own MCAP writer (groundstation.flightlog_mcap), read back by the mcap library's
readers (streaming with every CRC checked, indexed through the summary, non-seeking) and by walking
every chunk's message index to the record it points at."""

from __future__ import annotations

import shutil
import struct
import zlib
from pathlib import Path

import pytest
from mcap.exceptions import EndOfFile
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Attachment, Channel, Chunk, Footer, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

from groundstation.flightlog_mcap import COMPRESSIONS, MAGIC, McapFile, open_channel

pytestmark = pytest.mark.timeout(120)

T0 = 1_700_000_000_000_000_000


def _write(path: Path, compression: str, chunk_size: int = 256 * 1024) -> dict[str, list[tuple[int, bytes]]]:
    """A file with three channels (one never used), metadata, an attachment between chunks."""
    f = McapFile(path, profile="", library="test/1", compression=compression, chunk_size=chunk_size)
    f.write_metadata("groundstation", {"b": "2", "a": "1"})
    f.attach("mission.yaml", "application/yaml", b"version: 1\n", T0, T0 + 1)
    schema = f.add_schema("groundstation.Tick", "jsonschema", b'{"type": "object"}')
    assert f.add_schema("groundstation.Tick", "jsonschema", b'{"type": "object"}') == schema
    tick = f.add_channel("/tick", "json", schema)
    pose = open_channel(f)("/pose", "foxglove.PoseInFrame", "protobuf", b"\x0a\x00", "protobuf")
    f.add_channel("/unused", "json", schema)
    sent: dict[str, list[tuple[int, bytes]]] = {"/tick": [], "/pose": []}
    for i in range(400):
        ns = T0 + i * 10_000_000
        data = b'{"t_s": %d, "pad": "%s"}' % (i, b"x" * (i % 50))
        tick.log(data, ns)
        sent["/tick"].append((ns, data))
        if i % 3 == 0:
            pose(b"\x08" + bytes((i % 128,)), ns)
            sent["/pose"].append((ns, b"\x08" + bytes((i % 128,))))
        if i == 150:
            f.flush()
        if i == 250:
            f.attach("late.txt", "text/plain", b"late", ns, ns)
    f.close()
    f.close()  # idempotent
    return sent


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_file_reads_back_with_every_crc_checked(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "f.mcap"
    sent = _write(path, compression, chunk_size=4096)
    data = path.read_bytes()
    assert data.startswith(MAGIC) and data.endswith(MAGIC)
    with path.open("rb") as stream:
        records = list(StreamReader(stream, validate_crcs=True).records)
    assert isinstance(records[-1], Footer)
    schemas = {r.id: r for r in records if isinstance(r, Schema)}
    channels = {r.topic: r for r in records if isinstance(r, Channel)}
    assert set(channels) == {"/tick", "/pose", "/unused"}
    assert schemas[channels["/pose"].schema_id].name == "foxglove.PoseInFrame"
    got: dict[str, list[tuple[int, bytes]]] = {"/tick": [], "/pose": []}
    by_id = {c.id: c.topic for c in channels.values()}
    for r in records:
        if isinstance(r, Message):
            got[by_id[r.channel_id]].append((r.log_time, r.data))
            assert r.publish_time == r.log_time
    assert got == sent
    metadata = [r for r in records if isinstance(r, Metadata)]
    assert [(m.name, m.metadata) for m in metadata] == [("groundstation", {"a": "1", "b": "2"})]
    attachments = [r for r in records if isinstance(r, Attachment)]
    assert [(a.name, a.data, a.create_time) for a in attachments] == [
        ("mission.yaml", b"version: 1\n", T0 + 1),
        ("late.txt", b"late", T0 + 2_500_000_000),
    ]


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_summary_and_indexes_locate_every_message(tmp_path: Path, compression: str) -> None:
    path = tmp_path / "f.mcap"
    sent = _write(path, compression, chunk_size=4096)
    with path.open("rb") as stream:
        reader = SeekingReader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        stats = summary.statistics
        assert stats.message_count == 400 + len(sent["/pose"])
        assert (stats.schema_count, stats.channel_count, stats.attachment_count, stats.metadata_count) == (
            2,
            3,
            2,
            1,
        )
        assert stats.chunk_count == len(summary.chunk_indexes) > 3
        assert stats.message_start_time == T0 and stats.message_end_time == T0 + 399 * 10_000_000
        topics = {c.id: c.topic for c in summary.channels.values()}
        assert {topics[k]: v for k, v in stats.channel_message_counts.items()} == {
            "/tick": 400,
            "/pose": len(sent["/pose"]),
        }
        assert {c.compression for c in summary.chunk_indexes} == {
            "" if compression == "none" else compression
        }
        assert [a.name for a in reader.iter_attachments()] == ["mission.yaml", "late.txt"]
        assert [m.name for m in reader.iter_metadata()] == ["groundstation"]
        ticks = [(m.log_time, m.data) for _, _, m in reader.iter_messages(topics=["/tick"])]
        assert ticks == sent["/tick"]
        raw = path.read_bytes()
        for index in summary.chunk_indexes:
            # The chunk record at its offset, and every message index pointing into it.
            assert raw[index.chunk_start_offset] == 0x06
            with path.open("rb") as again:
                again.seek(index.chunk_start_offset)
                chunk = next(iter(StreamReader(again, skip_magic=True, emit_chunks=True).records))
            assert isinstance(chunk, Chunk)
            body, _ = get_chunk_data_stream(chunk, validate_crc=True)
            records = body.read(chunk.uncompressed_size)
            assert zlib.crc32(records) == chunk.uncompressed_crc
            for channel_id, offset in index.message_index_offsets.items():
                with path.open("rb") as again:
                    again.seek(offset)
                    mi = next(iter(StreamReader(again, skip_magic=True).records))
                assert isinstance(mi, MessageIndex) and mi.channel_id == channel_id
                for log_time, at in mi.records:
                    opcode, _, cid, _, t = struct.unpack_from("<BQHIQ", records, at)
                    assert (opcode, cid, t) == (0x05, channel_id, log_time)
    with path.open("rb") as stream:
        assert (
            sum(1 for _ in NonSeekingReader(stream, validate_crcs=True).iter_messages())
            == stats.message_count
        )


def test_a_copy_after_flush_holds_every_flushed_message(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    f = McapFile(path)
    channel = f.add_channel("/tick", "json", f.add_schema("t", "jsonschema", b"{}"))
    for i in range(10):
        channel.log(b"{}", T0 + i)
    f.flush()
    channel.log(b"{}", T0 + 10)  # in the open chunk: not on disk yet
    shutil.copy(path, tmp_path / "killed.mcap")
    f.close()
    records = []
    with (tmp_path / "killed.mcap").open("rb") as stream, pytest.raises(EndOfFile):
        for record in StreamReader(stream, validate_crcs=True).records:  # ends without a footer
            records.append(record)
    assert sum(isinstance(r, Message) for r in records) == 10
    assert not any(isinstance(r, Footer) for r in records)
    with pytest.raises(ValueError, match="closed"):
        f.add_channel("/late", "json", 1)


def test_unknown_compression_is_refused_before_the_file_is_made(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="compression"):
        McapFile(tmp_path / "x.mcap", compression="gzip")
    assert not (tmp_path / "x.mcap").exists()


def test_a_message_larger_than_the_chunk_buffer_grows_it(tmp_path: Path) -> None:
    path = tmp_path / "big.mcap"
    f = McapFile(path, chunk_size=1024)
    channel = f.add_channel("/video", "protobuf", f.add_schema("v", "protobuf", b""))
    frames = [bytes([i]) * size for i, size in enumerate((100, 5000, 10, 70_000, 900))]
    for i, frame in enumerate(frames):
        channel.log(frame, T0 + i)
    f.close()
    with path.open("rb") as stream:
        reader = SeekingReader(stream, validate_crcs=True)
        assert [m.data for _, _, m in reader.iter_messages()] == frames
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) >= 3
