"""The emulator's video (TCP 5555) and FTP (TCP 5551) services over loopback."""

from __future__ import annotations

import ftplib
import socket
import threading
import time
from collections.abc import Iterator

import pytest

from ardrone_proto.pave import PaveFrame, PaveFrameType, PaveReassembler
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.ftp import Close, FtpSession, OpenPassive, Reply, Transfer, pasv_reply
from sim_backend.server import EmulatorServer
from sim_backend.video import VideoConfig

HOST = "127.0.0.1"


def _serve(**kwargs: object) -> tuple[EmulatorServer, threading.Event, threading.Thread]:
    server = EmulatorServer(
        Emulator(EmulatorConfig(model="simplified", seed=4)),
        navdata_port=0,
        at_port=0,
        control_port=0,
        **{"video_camera": False, **kwargs},  # type: ignore[arg-type]  # the grey stream's exact bytes
    )
    server.open()
    stop = threading.Event()
    thread = threading.Thread(target=server.serve_forever, kwargs={"stop_event": stop}, daemon=True)
    thread.start()
    return server, stop, thread


@pytest.fixture
def served() -> Iterator[EmulatorServer]:
    server, stop, thread = _serve(video_port=0, ftp_port=0, ftp_media_port=0)
    yield server
    stop.set()
    thread.join(timeout=5)
    server.close()


def _read_frames(sock: socket.socket, count: int, timeout_s: float = 5.0) -> list[PaveFrame]:
    reassembler = PaveReassembler()
    frames: list[PaveFrame] = []
    deadline = time.monotonic() + timeout_s
    while len(frames) < count and time.monotonic() < deadline:
        chunk = sock.recv(65536)
        if not chunk:
            break
        frames.extend(reassembler.feed(chunk))
    assert reassembler.resyncs == 0  # only whole frames, back to back
    return frames


def test_video_clients_each_start_with_an_idr_and_get_every_frame(served: EmulatorServer) -> None:
    port = served.ports.video
    assert port is not None
    with socket.create_connection((HOST, port), timeout=3) as first:
        a = _read_frames(first, 20)
        with socket.create_connection((HOST, port), timeout=3) as second:
            b = _read_frames(second, 20)
    for frames in (a, b):
        assert len(frames) == 20
        numbers = [f.header.frame_number for f in frames]
        assert numbers == list(range(numbers[0], numbers[0] + 20))  # no frame skipped
        assert [f.header.frame_type for f in frames] == [1] + [3] * 14 + [1] + [3] * 4
        assert frames[0].header.header_size == 68 and frames[0].header.header1_size == 14
    assert b[0].header.frame_number > a[0].header.frame_number  # the camera kept running
    assert served.video_connections == 2


def test_a_slow_video_client_loses_whole_frames_then_gets_an_idr() -> None:
    # Tiny socket buffers and a fast camera: the backlog overflows within a second or two.
    server, stop, thread = _serve(
        video_port=0,
        video_config=VideoConfig(fps=120.0, gop=4, header_size=64),
        video_backlog_frames=2,
        video_send_buffer_bytes=4096,
    )
    try:
        port = server.ports.video
        assert port is not None
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
        sock.settimeout(3)
        sock.connect((HOST, port))
        with sock:
            deadline = time.monotonic() + 10
            while server.video_frames_dropped < 20 and time.monotonic() < deadline:
                time.sleep(0.05)  # not reading: the server must drop, never block or cut frames
            assert server.video_frames_dropped >= 20
            frames = _read_frames(sock, 400, timeout_s=2.0)
    finally:
        stop.set()
        thread.join(timeout=5)
        server.close()
    assert len(frames) >= 20 and frames[0].header.frame_type == PaveFrameType.IDR_FRAME
    numbers = [f.header.frame_number for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    gaps = [i for i in range(1, len(frames)) if numbers[i] != numbers[i - 1] + 1]
    assert gaps  # frames were dropped ...
    for i in gaps:  # ... and the stream resumed with an IDR each time, so it stays decodable
        assert frames[i].header.frame_type == PaveFrameType.IDR_FRAME
        assert frames[i].header.header1_size == 14 and frames[i].header.header2_size == 10


def test_ftplib_reads_version_txt(served: EmulatorServer) -> None:
    for port in (served.ports.ftp, served.ports.ftp_media):
        assert port is not None
        ftp = ftplib.FTP()
        try:
            assert ftp.connect(HOST, port, timeout=3).startswith("220")
            assert ftp.login().startswith("230")
            assert ftp.pwd() == "/"
            assert ftp.sendcmd("TYPE I").startswith("200")
            assert ftp.size("version.txt") == 6
            pasv = ftp.sendcmd("PASV")
            assert pasv.startswith("227 PASV ok (127,0,0,1,")
            for _ in range(2):  # one transfer per PASV; ftplib sends PASV itself each time
                chunks: list[bytes] = []
                assert ftp.retrbinary("RETR version.txt", chunks.append).startswith("226")
                assert b"".join(chunks) == b"2.4.8\n"
            with pytest.raises(ftplib.error_perm, match="502"):
                ftp.sendcmd("MKD x")
            with pytest.raises(ftplib.error_perm, match="550"):
                ftp.size("nothing.txt")
            assert ftp.quit().startswith("221")
        finally:
            ftp.close()
    assert served.ftp_connections == 2


def test_ftp_raw_dialogue_and_pipelining(served: EmulatorServer) -> None:
    """A cvdrone/afParrotSdk2-style client: no USER, PASV text parsed, commands sent back to back."""
    port = served.ports.ftp
    assert port is not None
    with socket.create_connection((HOST, port), timeout=3) as ctl:
        reader = ctl.makefile("rb")
        assert reader.readline().startswith(b"220")
        ctl.sendall(b"PWD\r\nTYPE A\r\nPASV\r\n")
        assert reader.readline() == b'257 "/"\r\n'
        assert reader.readline().startswith(b"200")
        line = reader.readline().decode()
        numbers = line[line.index("(") + 1 : line.index(")")].split(",")
        assert numbers[:4] == ["127", "0", "0", "1"]
        data_port = int(numbers[4]) * 256 + int(numbers[5])
        with socket.create_connection((HOST, data_port), timeout=3) as data:
            ctl.sendall(b"RETR version.txt\r\nQUIT\r\n")  # QUIT answered only after the 226
            received = b""
            while chunk := data.recv(100):
                received += chunk
        assert received == b"2.4.8\n"
        assert reader.readline().startswith(b"150")
        assert reader.readline().startswith(b"226")
        assert reader.readline().startswith(b"221")
        assert reader.readline() == b""  # closed after QUIT


def test_ftp_session_core() -> None:
    session = FtpSession()
    assert session.greeting() == [Reply(b"220 Operation successful\r\n")]
    assert session.receive(b"RETR version.txt\r\n") == [Reply(b"425 Use PASV first\r\n")]
    assert session.receive(b"SIZE /version.txt\nFOO\r") == [Reply(b"213 6\r\n")]  # LF alone ends a line
    assert session.receive(b"\n") == [Reply(b"502 Command not implemented\r\n")]
    assert session.receive(b"pasv\r\n") == [OpenPassive()]
    assert session.passive_opened("192.168.1.1", 5001) == [Reply(b"227 PASV ok (192,168,1,1,19,137)\r\n")]
    opening, transfer = session.receive(b"RETR version.txt\r\n")
    assert isinstance(opening, Reply) and opening.data.startswith(b"150")
    assert transfer == Transfer(b"2.4.8\n") and session.transferring
    assert session.receive(b"QUIT\r\nPWD\r\n") == []  # held until the data has gone
    assert session.transfer_complete() == [
        Reply(b"226 Operation successful\r\n"),
        Reply(b"221 Goodbye\r\n"),
        Close(),
    ]
    assert session.receive(b"PWD\r\n") == []  # nothing after QUIT
    assert session.unknown == 1
    assert FtpSession(files={"a.bin": b"xyz"}).receive(b"SIZE a.bin\r\n") == [Reply(b"213 3\r\n")]
    with pytest.raises(ValueError, match="IPv4"):
        pasv_reply("::1", 21)
    with pytest.raises(RuntimeError, match="without a Transfer"):
        session.transfer_complete()


def test_explicit_port_servers_serve_video_and_ftp_only_when_asked() -> None:
    server = EmulatorServer(
        Emulator(EmulatorConfig(model="simplified")), navdata_port=0, at_port=0, control_port=0
    )
    with server:
        assert (server.ports.video, server.ports.ftp, server.ports.ftp_media) == (None, None, None)
    server = EmulatorServer(
        Emulator(EmulatorConfig(model="simplified")),
        navdata_port=0,
        at_port=0,
        control_port=0,
        video_port=0,
        video_camera=False,
    )
    with server:
        assert server.ports.video is not None and server.ports.ftp is None
