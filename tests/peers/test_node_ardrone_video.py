"""node-ar-drone 0.3.3's TCP video stream and PaVE parser read the emulator's live video (TCP 5555)."""

from __future__ import annotations

import base64
import json
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from ardrone_proto.pave import PaveReassembler
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.server import EmulatorServer
from sim_backend.video import FrameSlot, VideoConfig, VideoSession

pytestmark = pytest.mark.peer

HERE = Path(__file__).resolve().parent
MODULES = HERE.parent.parent / ".peers" / "node" / "node_modules"
FRAMES = 40


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node.js is not installed")
    video = MODULES / "ar-drone" / "lib" / "video"
    if not (video / "TcpVideoStream.js").exists() or not (video / "PaVEParser.js").exists():
        pytest.skip(f"ar-drone is not installed: npm install --prefix {MODULES.parent} ar-drone@0.3.3")
    return node


@pytest.fixture(params=[68, 64], ids=["header68", "header64"])
def server(request: pytest.FixtureRequest, serve_emulator: Callable[..., EmulatorServer]) -> EmulatorServer:
    return serve_emulator(
        Emulator(EmulatorConfig(model="simplified", seed=1)),
        video_port=0,
        video_config=VideoConfig(header_size=request.param),
        video_camera=False,  # the grey stream: its bytes are known, compared below
    )


def test_node_ar_drone_parses_the_frames_as_sent(server: EmulatorServer) -> None:
    node = _node()
    assert server.ports.video is not None
    proc = subprocess.run(
        [node, str(HERE / "node_video.js"), str(server.ports.video), str(FRAMES)],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert not [x for x in lines if "error" in x]  # no 1 s silence timeout, no bad signature
    frames = [x["frame"] for x in lines if "frame" in x]
    assert len(frames) == FRAMES and lines[-1] == {"done": True}

    # What the server sent: a fresh session (a new connection) fed the same frame times.
    config = server.video_source.config if server.video_source else VideoConfig()
    session = VideoSession(config)
    sent = PaveReassembler().feed(
        b"".join(session.encode(FrameSlot(f["frame_number"], f["timestamp"])) for f in frames)
    )
    numbers = [f["frame_number"] for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + FRAMES))  # increasing, none lost
    assert [f["frame_type"] for f in frames] == ([1] + [3] * 14) * 2 + [1] + [3] * 9
    for got, want in zip(frames, sent, strict=True):
        h = want.header
        assert got["signature"] == "PaVE" and got["header_size"] == config.header_size
        for name in (
            "version",
            "video_codec",
            "payload_size",
            "encoded_width",
            "encoded_height",
            "display_width",
            "display_height",
            "timestamp",
            "frame_type",
            "header1_size",
            "header2_size",
            "stream_byte_position_lw",
        ):
            assert got[name] == getattr(h, name), name
        assert base64.b64decode(got["payload"]) == want.payload


@pytest.mark.timeout(240)
def test_node_ar_drone_parses_the_synthetic_cameras_stream(
    serve_emulator: Callable[..., EmulatorServer],
) -> None:
    """The camera's libx264 stream, PaVE-framed by the emulator, read by node-ar-drone's parser;
    FFmpeg (PyAV), a second decoder, decodes every payload node handed out."""
    node = _node()
    av = pytest.importorskip("av")
    from sim_backend.camera import CameraSource

    emulator = Emulator(EmulatorConfig(model="simplified", seed=1))
    server = serve_emulator(emulator, video_port=0, video_camera=True)
    source = server.video_source
    assert isinstance(source, CameraSource) and source.wait_ready(90)
    assert server.ports.video is not None
    proc = subprocess.run(
        [node, str(HERE / "node_video.js"), str(server.ports.video), str(FRAMES)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert not [x for x in lines if "error" in x]
    frames = [x["frame"] for x in lines if "frame" in x]
    assert len(frames) == FRAMES
    numbers = [f["frame_number"] for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == FRAMES
    assert frames[0]["frame_type"] == 1 and {f["frame_type"] for f in frames} <= {1, 3}
    for f in frames:
        assert f["header_size"] == 68 and (f["display_width"], f["display_height"]) == (640, 360)
        if f["frame_type"] == 1:
            payload = base64.b64decode(f["payload"])
            assert payload[4] & 0x1F == 7 and payload[f["header1_size"] + 4] & 0x1F == 8  # SPS, PPS
    dec = av.CodecContext.create("h264", "r")
    pictures = [p for f in frames for p in dec.decode(av.Packet(base64.b64decode(f["payload"])))]
    assert len(pictures) == FRAMES and (pictures[0].width, pictures[0].height) == (640, 360)
