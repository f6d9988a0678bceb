"""The emulator's camera seen by the ground station's video client, over loopback TCP.

Real sockets on 127.0.0.1 and free ports; the camera's worker process is stopped with its server.
"""

from __future__ import annotations

import base64
import json
import socket
import threading
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

av = pytest.importorskip("av")
pytest.importorskip("cv2")

from groundstation.backends import SimBackend, SimOptions  # noqa: E402
from groundstation.cli import main  # noqa: E402
from groundstation.commands.fly import load_design_model, load_profile  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.runner import FlightRunner  # noqa: E402
from groundstation.video import FlightVideo, LogVideoSink, VideoClient, VideoClientConfig, switch_camera  # noqa: E402
from sim_backend.camera import CAMERA_BOTTOM, CAMERA_FRONT, CameraPose, CameraRenderer, CameraSource  # noqa: E402
from sim_backend.emulator import Emulator, EmulatorConfig  # noqa: E402
from sim_backend.server import EmulatorServer  # noqa: E402
from sim_backend.shipped import shipped_dir  # noqa: E402

HOST = "127.0.0.1"


class ListSink:
    """A RecordSink keeping every record (thread-safe enough: list.append)."""

    def __init__(self) -> None:
        self.records: list[tuple[str, float, Mapping[str, Any]]] = []

    def log(self, channel: str, now: float, payload: Mapping[str, Any]) -> None:
        self.records.append((channel, now, payload))


def _serve(server: EmulatorServer) -> Iterator[EmulatorServer]:
    server.open()
    stop = threading.Event()
    thread = threading.Thread(target=server.serve_forever, kwargs={"stop_event": stop}, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        stop.set()
        thread.join(timeout=10)
        server.close()  # stops the camera's worker process


@pytest.fixture
def served() -> Iterator[EmulatorServer]:
    emulator = Emulator(EmulatorConfig(model="simplified", seed=2))
    yield from _serve(EmulatorServer(emulator, navdata_port=0, at_port=0, control_port=0, video_port=0))


def _pixels(frame: Any) -> np.ndarray:
    return np.asarray(frame.to_ndarray(format="bgr24"), np.int16)


@pytest.mark.timeout(180)
def test_the_client_records_the_camera_and_sees_the_switch_to_the_bottom_camera(
    served: EmulatorServer, tmp_path: Path
) -> None:
    source = served.video_source
    assert isinstance(source, CameraSource) and source.wait_ready(90)
    assert served.ports.video is not None
    path = tmp_path / "rec.mp4"
    published = ListSink()
    client = VideoClient(VideoClientConfig(HOST, served.ports.video), record=path)
    client.add_sink(LogVideoSink(published, "front"))
    with client:
        assert client.wait_for_frames(20, 60)
        truth = served.emulator.truth()
        pose = CameraPose(truth.x_m, truth.y_m, truth.z_m, truth.roll_rad, truth.pitch_rad, truth.yaw_rad)
        renderer = CameraRenderer()
        front, bottom = renderer.render(pose, CAMERA_FRONT), renderer.render(pose, CAMERA_BOTTOM)
        seen = _pixels(client.latest_frame())
        assert np.abs(seen - front).mean() < 0.5 * np.abs(seen - bottom).mean()  # the front camera
        acked = switch_camera(HOST, "bottom", navdata_port=served.ports.navdata, at_port=served.ports.at)
        assert acked and served.emulator.firmware.store.get("video:video_channel") == "1"
        target = client.stats.decoded + 30  # a second of frames taken after the switch
        assert client.wait_for_frames(target, 60)
        seen = _pixels(client.latest_frame())
        assert np.abs(seen - bottom).mean() < 0.5 * np.abs(seen - front).mean()  # now it sees the floor
        jpeg = client.latest_jpeg()
        assert jpeg is not None and jpeg[:2] == b"\xff\xd8"
    stats = client.stats
    assert stats.bad_frames == 0 and stats.resyncs == 0 and stats.decode_errors == 0
    assert stats.first_frame_number is not None and stats.last_frame_number is not None
    span = stats.last_frame_number - stats.first_frame_number + 1
    # Every frame number in the stream is recorded, or counted as dropped / skipped for a lost reference.
    assert client.recorder is not None
    assert client.recorder.frames == stats.accepted
    assert span - stats.dropped - stats.skipped_until_idr == stats.accepted
    with av.open(str(path)) as mp4:
        assert sum(1 for _ in mp4.decode(video=0)) == client.recorder.frames
    # The /video records decode as they are (an IDR first, carrying SPS/PPS).
    payloads = [p for ch, _, p in published.records if ch == "/video"]
    assert len(payloads) == stats.accepted and payloads[0]["keyframe"]
    dec = av.CodecContext.create("h264", "r")
    pictures = [pic for p in payloads for pic in dec.decode(av.Packet(base64.b64decode(p["data_b64"])))]
    assert len(pictures) == len(payloads)


@pytest.mark.timeout(180)
def test_a_dead_camera_worker_leaves_the_grey_stream_and_the_client_follows(served: EmulatorServer) -> None:
    source = served.video_source
    assert isinstance(source, CameraSource) and source.wait_ready(90)
    assert served.ports.video is not None and source._proc is not None
    with VideoClient(VideoClientConfig(HOST, served.ports.video)) as client:
        assert client.wait_for_frames(10, 60)
        assert _pixels(client.latest_frame()).std() > 20  # the room
        source._proc.kill()
        assert client.wait_for_frames(client.stats.decoded + 40, 60)
        assert _pixels(client.latest_frame()).std() < 2  # the uniform grey picture
    assert client.stats.decode_errors == 0 and client.stats.reconnects == 0


@pytest.mark.timeout(60)
def test_the_client_reconnects_after_the_stream_stops(tmp_path: Path) -> None:
    capture = (
        Path(__file__).resolve().parents[2].parent
        / "shared"
        / "vectors"
        / "ardrone"
        / "pave_68byte_header.bin"
    )
    if not capture.exists():
        pytest.skip(f"{capture} is absent (../shared not laid out beside the checkout)")
    data = capture.read_bytes()  # 5 real frames: an IDR and 4 P frames
    listener = socket.create_server((HOST, 0))
    port = listener.getsockname()[1]

    def drone() -> None:  # serves the capture, hangs up; twice
        for _ in range(2):
            conn, _ = listener.accept()
            with conn:
                conn.sendall(data)

    thread = threading.Thread(target=drone, daemon=True)
    thread.start()
    client = VideoClient(VideoClientConfig(HOST, port, reconnect_delay_s=0.1), record=tmp_path / "r.mp4")
    try:
        client.start()
        assert client.wait_for_frames(5, 30)
        deadline = time.monotonic() + 30
        while client.stats.out_of_order < 5 and time.monotonic() < deadline:
            time.sleep(0.05)  # the second connection's replay
    finally:
        client.close()
        listener.close()
        thread.join(timeout=5)
    st = client.stats
    assert st.connects >= 2 and st.reconnects >= 1
    assert st.accepted == 5  # the replayed frame numbers are not above the last: refused the 2nd time
    assert st.out_of_order == 5 and st.decoded == 5


@pytest.mark.timeout(300)
def test_a_sim_flight_video_changes_when_the_drone_moves_and_not_when_it_stays(tmp_path: Path) -> None:
    missions = shipped_dir("missions")
    mission = load_mission(missions / "line_short.yaml")
    backend = SimBackend(SimOptions(model="simplified", model_file=mission.design_model_path(), video=True))
    records = ListSink()
    video = FlightVideo(tmp_path / "flight.mp4", backend, records)
    try:
        runner = FlightRunner(
            mission,
            load_profile(mission.controller_path()),
            load_design_model(mission),
            backend,
            log=video.log_sink,
        )
        report = runner.run()
    finally:
        video.close()
    assert report["completed"] is True
    mocap = [(t, p["x_m"], p["y_m"], p["z_m"]) for ch, t, p in records.records if ch.startswith("/mocap")]
    frames = [(t, p) for ch, t, p in records.records if ch == "/video"]
    assert len(mocap) > 100 and len(frames) > 30
    track = np.array(mocap)
    dec = av.CodecContext.create("h264", "r")
    times: list[float] = []
    pixels: list[np.ndarray] = []
    # Capture times on the runner's clock: the PaVE timestamps (the camera's ms) shifted by the
    # smallest arrival delay, so that a frame that waited in the encoder is placed when it was taken.
    offset = min(t - p["pave_timestamp_ms"] / 1000.0 for t, p in frames)
    for _, p in frames:
        for pic in dec.decode(av.Packet(base64.b64decode(p["data_b64"]))):
            times.append(p["pave_timestamp_ms"] / 1000.0 + offset)
            pixels.append(_pixels(pic))
    assert len(pixels) == len(frames)

    def motion(t0: float, t1: float) -> float:
        """How far the drone went between t0 and t1 (m), from the fake Motive's poses."""
        sel = track[(track[:, 0] >= t0 - 0.15) & (track[:, 0] <= t1 + 0.15)]
        if len(sel) < 2:
            return float("nan")
        return float(np.max(np.linalg.norm(sel[:, 1:] - sel[0, 1:], axis=1)))

    still, moving = [], []
    for i in range(1, len(pixels)):
        change = float(np.abs(pixels[i] - pixels[i - 1]).mean())
        went = motion(times[i - 1], times[i])
        if went < 0.002:
            still.append(change)
        elif went > 0.04:
            moving.append(change)
    assert len(still) >= 5 and len(moving) >= 5, (len(still), len(moving))
    assert max(still) < 1.5  # standing still (landed, or hovering in place): the same picture
    assert np.median(moving) > 4 * max(np.median(still), 0.25)
    # The recording reopens with every recorded frame.
    recorder = video.client.recorder
    assert recorder is not None and recorder.frames == len(frames)
    with av.open(str(tmp_path / "flight.mp4")) as mp4:
        assert sum(1 for _ in mp4.decode(video=0)) == recorder.frames


@pytest.mark.timeout(300)
def test_fly_cli_records_the_flight_video(tmp_path: Path) -> None:
    from groundstation.flightlog import CHANNEL_SCHEMAS, read_flight_log

    video, log = tmp_path / "fly.mp4", tmp_path / "fly.mcap"
    argv = ["fly", "line_short", "--backend", "sim", "--video", str(video), "--log", str(log)]
    assert main([*argv, "--quiet", "--no-keys"]) == 0
    with av.open(str(video)) as mp4:
        stream = mp4.streams.video[0]
        assert (stream.width, stream.height) == (640, 360)
        assert sum(1 for _ in mp4.decode(video=0)) > 30  # several seconds (30 fps, less if loaded)
    messages = list(read_flight_log(log))
    assert any(ch == "/mocap" for ch, _, _ in messages)  # the log is whole beside the video thread
    if "/video" in CHANNEL_SCHEMAS:  # the flight log knows the channel (docs/video.md): it decodes
        payloads = [p for ch, _, p in messages if ch == "/video"]
        dec = av.CodecContext.create("h264", "r")
        pictures = [pic for p in payloads for pic in dec.decode(av.Packet(base64.b64decode(p["data_b64"])))]
        assert payloads and len(pictures) == len(payloads)


def _standard_ports_emulator() -> tuple[EmulatorServer, int]:
    """An emulator on the standard ports + an offset that is free (probed)."""
    for offset in range(2000, 60000, 997):
        server = EmulatorServer(Emulator(EmulatorConfig(model="simplified")), port_offset=offset, ftp=False)
        try:
            server.open()
        except OSError:
            server.close()
            continue
        return server, offset
    pytest.skip("no free port offset for the standard ports")


@pytest.mark.timeout(180)
def test_groundstation_video_records_the_bottom_camera(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    server, offset = _standard_ports_emulator()
    stop = threading.Event()
    thread = threading.Thread(target=server.serve_forever, kwargs={"stop_event": stop}, daemon=True)
    thread.start()
    try:
        source = server.video_source
        assert isinstance(source, CameraSource) and source.wait_ready(90)
        path = tmp_path / "cli.mp4"
        argv = ["video", "--drone-ip", HOST, "--port-offset", str(offset), "--camera", "bottom"]
        code = main([*argv, "--record", str(path), "--duration", "5", "--quiet"])
        assert server.emulator.firmware.store.get("video:video_channel") == "1"
    finally:
        stop.set()
        thread.join(timeout=10)
        server.close()
    out = capsys.readouterr().out
    summary = json.loads(out.strip().splitlines()[-1])
    # How many frames arrive in 5 s depends on the machine's load (9 in 3 s once on a loaded CI, 91
    # idle): the test asks for a recording that starts at an IDR and decodes whole, not a rate.
    assert code == 0 and summary["idr_frames"] >= 1 and summary["recorded_frames"] >= 1
    assert summary["bad_frames"] == 0 and summary["decode_errors"] == 0
    with av.open(str(path)) as mp4:
        assert sum(1 for _ in mp4.decode(video=0)) == summary["recorded_frames"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["video", "--record", "x.avi"], "--record: expected a .mp4 file"),
        (["video", "--record", "x.mp4", "--duration", "0"], "--duration"),
        (["video", "--drone-ip", "drone", "--record", "x.mp4"], "--drone-ip"),
        (["fly", "line_short", "--video", "x.avi", "--no-log"], "--video: expected a .mp4 file"),
    ],
)
def test_bad_video_options_exit_2_with_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
