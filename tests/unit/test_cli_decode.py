"""``groundstation decode``: raw datagrams, pcap / pcapng captures built here from the real vectors."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.pcap import LINKTYPE_ETHERNET, LINKTYPE_LINUX_SLL, LINKTYPE_RAW, read_udp_datagrams


def _ipv4_udp(payload: bytes, src: str, sport: int, dst: str, dport: int, proto: int = 17) -> bytes:
    udp = struct.pack(">HHHH", sport, dport, 8 + len(payload), 0) + payload
    total = 20 + len(udp)
    addr = bytes(int(x) for x in src.split(".")) + bytes(int(x) for x in dst.split("."))
    return struct.pack(">BBHHHBBH", 0x45, 0, total, 1, 0, 64, proto, 0) + addr + udp


def _link(linktype: int, ip: bytes) -> bytes:
    if linktype == LINKTYPE_ETHERNET:
        return b"\x00" * 12 + b"\x08\x00" + ip
    if linktype == LINKTYPE_LINUX_SLL:
        return struct.pack(">HHH8sH", 0, 1, 6, b"\x00" * 8, 0x0800) + ip
    return ip


def _pcap(frames: list[bytes], linktype: int, order: str = "<") -> bytes:
    out = struct.pack(order + "IHHiIII", 0xA1B2C3D4, 2, 4, 0, 0, 65535, linktype)
    for i, frame in enumerate(frames):
        out += struct.pack(order + "IIII", 1000 + i, 250000, len(frame), len(frame)) + frame
    return out


def _block(block_type: int, body: bytes) -> bytes:
    body += b"\x00" * (-len(body) % 4)
    return struct.pack("<II", block_type, 12 + len(body)) + body + struct.pack("<I", 12 + len(body))


def _pcapng(frames: list[bytes], linktype: int) -> bytes:
    shb = _block(0x0A0D0D0A, struct.pack("<IHHq", 0x1A2B3C4D, 1, 0, -1))
    tsresol = struct.pack("<HHB3x", 9, 1, 6) + struct.pack("<HH", 0, 0)
    idb = _block(1, struct.pack("<HHI", linktype, 0, 65535) + tsresol)
    other = _block(5, b"statistics")  # an interface statistics block: skipped
    out = shb + idb + other
    for i, frame in enumerate(frames):
        ts = (2000 + i) * 1_000_000
        out += _block(6, struct.pack("<IIIII", 0, ts >> 32, ts & 0xFFFFFFFF, len(frame), len(frame)) + frame)
    out += _block(3, struct.pack("<I", len(frames[0])) + frames[0])  # a simple packet block
    return out


@pytest.fixture(scope="module")
def vectors(ardrone_vectors: Path) -> dict[str, bytes]:
    return {
        name: (ardrone_vectors / f"navdata_{name}.bin").read_bytes()
        for name in ("demo_flying", "full_sdk20", "bootstrap")
    }


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, list[dict[str, object]], str]:
    code = main(["decode", *argv])
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    return code, lines, captured.err


def test_raw_datagrams(tmp_path: Path, vectors: dict[str, bytes], capsys: pytest.CaptureFixture[str]) -> None:
    expected = {"demo_flying": 6069, "full_sdk20": 300711, "bootstrap": 1}
    for name, data in vectors.items():
        path = tmp_path / f"{name}.bin"
        path.write_bytes(data)
        code, lines, _ = _run(capsys, str(path))
        assert code == 0 and len(lines) == 1
        assert lines[0]["sequence"] == expected[name] and lines[0]["checksum_ok"] is True
    code, lines, _ = _run(capsys, str(tmp_path / "demo_flying.bin"), "--kind", "navdata")
    demo = lines[0]["options"]["demo"]  # type: ignore[index]
    assert demo["flight_state"] == 3 and demo["battery_percent"] == 76 and demo["altitude_m"] == 0.534


def _frames(vectors: dict[str, bytes], linktype: int) -> list[bytes]:
    corrupt = bytearray(vectors["demo_flying"])
    corrupt[40] ^= 0xFF  # checksum no longer matches
    ip = [
        _ipv4_udp(vectors["bootstrap"], "192.168.1.1", 5554, "192.168.1.2", 40000),
        _ipv4_udp(b"\x01\x00\x00\x00", "192.168.1.2", 40000, "192.168.1.1", 5554),  # the trigger
        _ipv4_udp(b"AT*REF=1,290718208\r", "192.168.1.2", 40001, "192.168.1.1", 5556),  # not navdata
        _ipv4_udp(b"x" * 8, "192.168.1.2", 40000, "192.168.1.1", 5554, proto=6),  # TCP: skipped
        _ipv4_udp(vectors["demo_flying"], "192.168.1.1", 5554, "192.168.1.2", 40000),
        _ipv4_udp(bytes(corrupt), "192.168.1.1", 5554, "192.168.1.2", 40000),
        _ipv4_udp(vectors["full_sdk20"], "192.168.1.1", 5554, "192.168.1.2", 40000),
    ]
    return [_link(linktype, p) for p in ip]


def _check_capture_output(lines: list[dict[str, object]], extra_simple_block: bool) -> None:
    assert len(lines) == 5 + (1 if extra_simple_block else 0)
    boot, trigger, demo, bad, full = lines[:5]
    assert boot["sequence"] == 1 and boot["packet"]["src"] == "192.168.1.1:5554"  # type: ignore[index]
    assert "error" in trigger and trigger["packet"]["dst"] == "192.168.1.1:5554"  # type: ignore[index]
    assert demo["sequence"] == 6069 and demo["packet"]["index"] == 4  # type: ignore[index]
    assert bad["error_type"] == "ChecksumError"
    assert full["sequence"] == 300711 and "gps" not in full["options"]  # type: ignore[operator]


@pytest.mark.parametrize("linktype", [LINKTYPE_ETHERNET, LINKTYPE_LINUX_SLL, LINKTYPE_RAW])
@pytest.mark.parametrize("order", ["<", ">"])
def test_pcap(
    tmp_path: Path, vectors: dict[str, bytes], capsys: pytest.CaptureFixture[str], linktype: int, order: str
) -> None:
    path = tmp_path / "capture.pcap"
    path.write_bytes(_pcap(_frames(vectors, linktype), linktype, order))
    code, lines, _ = _run(capsys, str(path))
    assert code == 0
    _check_capture_output(lines, extra_simple_block=False)
    assert lines[0]["packet"]["timestamp_s"] == 1000.25  # type: ignore[index]


def test_pcapng(tmp_path: Path, vectors: dict[str, bytes], capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "capture.pcapng"
    path.write_bytes(_pcapng(_frames(vectors, LINKTYPE_ETHERNET), LINKTYPE_ETHERNET))
    code, lines, _ = _run(capsys, str(path))
    assert code == 0
    _check_capture_output(lines, extra_simple_block=True)
    assert lines[0]["packet"]["timestamp_s"] == 2000.0  # type: ignore[index]
    assert lines[5]["sequence"] == 1  # the simple packet block repeats the bootstrap frame


def test_no_verify_checksum_flag(
    tmp_path: Path, vectors: dict[str, bytes], capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "capture.pcap"
    path.write_bytes(_pcap(_frames(vectors, LINKTYPE_ETHERNET), LINKTYPE_ETHERNET))
    code, lines, _ = _run(capsys, str(path), "--no-verify-checksum")
    assert code == 0 and lines[3]["checksum_ok"] is False and "error" not in lines[3]


def test_reader_skips_fragments_and_reports_truncation(vectors: dict[str, bytes]) -> None:
    ip = bytearray(_ipv4_udp(vectors["bootstrap"], "10.0.0.1", 5554, "10.0.0.2", 9))
    fragment = bytearray(ip)
    struct.pack_into(">H", fragment, 6, 0x2000)  # more-fragments flag
    short = bytes(ip[:-4])
    capture = _pcap([bytes(fragment), bytes(ip), short], LINKTYPE_RAW)
    datagrams = list(read_udp_datagrams(capture))
    assert [d.index for d in datagrams] == [1, 2]
    assert datagrams[0].payload == vectors["bootstrap"] and not datagrams[0].truncated
    assert datagrams[1].truncated and len(datagrams[1].payload) == 20


def test_unreadable_files_exit_2(
    tmp_path: Path, vectors: dict[str, bytes], capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(capsys, str(tmp_path / "missing.bin"))
    assert code == 2 and "no such file" in err and "Traceback" not in err
    code, _, err = _run(capsys, str(tmp_path))
    assert code == 2 and "directory" in err
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(b"hello, not navdata")
    code, _, err = _run(capsys, str(garbage))
    assert code == 2 and "not a navdata datagram" in err
    cut = tmp_path / "cut.pcap"
    cut.write_bytes(_pcap(_frames(vectors, LINKTYPE_ETHERNET), LINKTYPE_ETHERNET)[:-10])
    code, lines, err = _run(capsys, str(cut))
    assert code == 2 and "runs past the end" in err and len(lines) == 4  # what came before is printed
    code, _, _ = _run(capsys, str(garbage), "--kind", "bogus")
    assert code == 2


def test_pave_stream(ardrone_vectors: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, lines, _ = _run(capsys, str(ardrone_vectors / "pave_68byte_header.bin"), "--kind", "pave")
    assert code == 0 and len(lines) == 5
    first = lines[0]["header"]
    assert isinstance(first, dict)
    assert first["signature"] == "PaVE" and first["version"] == 2 and first["video_codec"] == 4
    assert first["header_size"] == 68 and first["encoded_width"] == 640 and first["encoded_height"] == 368
    assert first["display_width"] == 640 and first["display_height"] == 360
    assert (
        first["payload_size"] == 10180 and first["frame_number"] == 245401 and first["timestamp"] == 8015353
    )
    assert first["frame_type"] == 1 and first["stream_id"] == 1
    assert first["header1_size"] == 14 and first["header2_size"] == 10
    assert lines[0]["payload_length"] == 10180
    not_pave = tmp_path / "x.bin"
    not_pave.write_bytes(b"\x00" * 100)
    code, _, err = _run(capsys, str(not_pave), "--kind", "pave")
    assert code == 2 and "no PaVE frame" in err
