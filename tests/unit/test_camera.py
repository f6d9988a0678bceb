"""The synthetic camera's parts without processes or sockets: renderer, encoder, PaVE framing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")
pytest.importorskip("cv2")

from ardrone_proto.pave import PaveFrameType, PaveReassembler  # noqa: E402
from sim_backend.camera import (  # noqa: E402
    CAMERA_BOTTOM,
    CAMERA_FRONT,
    CameraPose,
    CameraRenderer,
    CameraScene,
    CameraSlot,
    CameraSource,
    H264Encoder,
    split_annexb,
)
from sim_backend.video import VideoConfig, VideoSource, make_video_source  # noqa: E402


@pytest.fixture(scope="module")
def renderer() -> CameraRenderer:
    return CameraRenderer()


def _diff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a.astype(np.int16) - b.astype(np.int16))))


def test_the_same_pose_renders_the_same_picture_and_another_pose_another(renderer: CameraRenderer) -> None:
    pose = CameraPose(1.0, 0.5, 1.0, 0.0, 0.0, 0.3)
    a = renderer.render(pose)
    assert a.shape == (360, 640, 3) and a.dtype == np.uint8
    assert np.array_equal(a, renderer.render(pose))
    assert np.array_equal(a, CameraRenderer().render(pose))  # textures are seeded
    moved = renderer.render(CameraPose(1.3, 0.5, 1.0, 0.0, 0.0, 0.3))
    turned = renderer.render(CameraPose(1.0, 0.5, 1.0, 0.0, 0.0, 0.6))
    assert _diff(a, moved) > 5.0 and _diff(a, turned) > 5.0
    assert a.std() > 20.0  # a textured room, not a flat picture


def test_the_bottom_camera_sees_the_floor_and_the_front_camera_the_walls(renderer: CameraRenderer) -> None:
    scene = renderer.scene
    pose = CameraPose(3.3, 1.4, 1.0)  # away from the painted discs and markers: plain tiles
    bottom = renderer.render(pose, CAMERA_BOTTOM)
    front = renderer.render(pose, CAMERA_FRONT)
    # The floor's tiles are grey-brown (B < G < R in the texture's two tones); the walls are coloured.
    floor_mean = bottom.reshape(-1, 3).mean(axis=0)
    assert floor_mean[0] < floor_mean[1] < floor_mean[2] and floor_mean.max() - floor_mean.min() < 40
    # The far wall (x_max, blue-ish: B > R) fills the middle of the front picture.
    mid = front[150:200, 280:360].reshape(-1, 3).mean(axis=0)
    assert mid[0] > mid[2] + 40
    assert scene.x_max_m > pose.x_m
    # Bottom: the view (about 1.1 x 0.6 m at 1 m altitude) spans the tile edge at y = 1 m: both tones.
    gray = bottom.mean(axis=2)
    assert (gray < 120).mean() > 0.1 and (gray > 140).mean() > 0.1


def test_the_front_camera_sees_an_aruco_marker_on_the_far_wall() -> None:
    cv2 = pytest.importorskip("cv2")
    renderer = CameraRenderer(scale=1.0)
    image = renderer.render(CameraPose(10.0, 0.0, 1.0), CAMERA_FRONT)  # 4 m from marker 10 on x_max
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    _, ids, _ = detector.detectMarkers(image)
    assert ids is not None and 10 in ids.ravel().tolist()


def test_bad_scene_values_are_refused() -> None:
    with pytest.raises(ValueError, match="wall_markers"):
        CameraScene(wall_markers=((1, "roof", 0.0, 1.0, 0.5),))
    with pytest.raises(ValueError, match="height_m"):
        CameraScene(height_m=0.5)
    with pytest.raises(ValueError, match="scale"):
        CameraRenderer(scale=2.0)


def test_split_annexb_handles_three_and_four_byte_start_codes() -> None:
    data = b"\x00\x00\x00\x01\x67\x42\x00\x00\x01\x68\xce\x00\x00\x00\x01\x65\x88\x00"
    assert split_annexb(data) == [b"\x67\x42", b"\x68\xce", b"\x65\x88\x00"]
    assert split_annexb(b"garbage") == []


def test_the_encoder_writes_the_drones_layout_and_gop(renderer: CameraRenderer) -> None:
    enc = H264Encoder(gop=15)
    frames = [
        enc.encode(renderer.render(CameraPose(0.02 * i, 0.0, 1.0)), force_idr=(i == 20)) for i in range(36)
    ]
    idr = [i for i, f in enumerate(frames) if f.idr]
    assert idr == [0, 15, 20, 35]  # the GOP, then a forced IDR restarting it (libx264 forced-idr)
    for f in frames:
        units = split_annexb(f.data)
        kinds = [u[0] & 0x1F for u in units]
        assert f.data.startswith(b"\x00\x00\x00\x01")
        if f.idr:
            assert kinds == [7, 8, 5]  # SPS, PPS, one IDR slice (no SEI, like the drone)
            assert f.header1_size == len(units[0]) + 4 and f.header2_size == len(units[1]) + 4
            assert units[0][1] == 66  # profile_idc: Baseline
        else:
            assert kinds == [1] and f.header1_size == f.header2_size == 0
    dec = av.CodecContext.create("h264", "r")
    pictures = [p for f in frames for p in dec.decode(av.Packet(f.data))]
    assert len(pictures) == 36 and (pictures[0].width, pictures[0].height) == (640, 360)


def _camera_slots(renderer: CameraRenderer, count: int) -> list[CameraSlot]:
    enc = H264Encoder(gop=15)
    return [
        CameraSlot(
            100 + i, round((100 + i) * 1000 / 30), enc.encode(renderer.render(CameraPose(0.05 * i, 0, 1)))
        )
        for i in range(count)
    ]


def test_a_camera_session_starts_at_an_idr_and_frames_pave_like_the_drone(renderer: CameraRenderer) -> None:
    source = CameraSource(VideoConfig(header_size=68))  # never started: no worker process
    slots = _camera_slots(renderer, 20)
    late = source.session()
    stream = b"".join(late.encode(s) for s in slots[3:])  # joins mid-GOP: waits for frame 115's IDR
    frames = PaveReassembler().feed(stream)
    assert late.skipped == 12 and source._force_idr  # and it asked the camera for an IDR at once
    assert [f.header.frame_number for f in frames] == list(range(115, 120))
    assert [f.header.frame_type for f in frames] == [PaveFrameType.IDR_FRAME] + [PaveFrameType.P_FRAME] * 4
    head = frames[0].header
    assert head.header_size == 68 and (head.encoded_width, head.encoded_height) == (640, 368)
    assert (head.display_width, head.display_height) == (640, 360)
    assert frames[0].sps[4] & 0x1F == 7 and frames[0].pps[4] & 0x1F == 8
    assert head.timestamp == round(115 * 1000 / 30)
    # The stream byte position counts slice bytes only, as in the real capture.
    pos = [f.header.stream_byte_position for f in frames]
    sizes = [f.header.payload_size - f.header.header1_size - f.header.header2_size for f in frames]
    assert pos == [sum(sizes[:i]) for i in range(len(frames))]
    # A failed worker: the source falls back to the grey stream, which restarts with its own IDR.
    grey = PaveReassembler().feed(late.encode(VideoSource().due(0.0)[0]))
    assert grey[0].header.frame_type == PaveFrameType.IDR_FRAME and grey[0].header.header1_size == 14


def test_make_video_source_picks_the_camera_or_the_grey_stream() -> None:
    assert type(make_video_source(camera=False)) is VideoSource
    assert isinstance(make_video_source(camera=True), CameraSource)
    assert isinstance(make_video_source(), CameraSource)  # PyAV is installed here


def test_the_camera_follows_codec_fps_and_video_channel_from_the_config() -> None:
    from sim_backend.emulator import Emulator, EmulatorConfig

    emu = Emulator(EmulatorConfig(model="simplified"))
    source = CameraSource(VideoConfig(), emu)
    source._epoch = source._epoch0 = 0.0  # a clock without the worker: nothing is sent
    source._settings()
    assert source._camera == CAMERA_FRONT and source.fps == 30.0
    emu.firmware.store.set("video:video_channel", "1")
    emu.firmware.store.set("video:codec_fps", "15")
    source._next = 30  # frames 0..29 taken at 30 fps: frame 30 is due at t = 1 s, then every 1/15 s
    source._settings()
    assert source._camera == CAMERA_BOTTOM and source.fps == 15.0
    assert source.get_timer() == pytest.approx(1.0)
    source._next = 31
    assert source.get_timer() == pytest.approx(1.0 + 1 / 15)


def test_mp4_written_by_the_recorder_reopens_with_every_frame(
    tmp_path: Path, renderer: CameraRenderer
) -> None:
    from groundstation.video import Mp4Recorder, VideoAccessUnit

    path = tmp_path / "v.mp4"
    rec = Mp4Recorder(path)
    slots = _camera_slots(renderer, 20)
    for s in slots[1:]:  # a P frame first: ignored until the IDR
        assert s.frame is not None
        rec.write(
            VideoAccessUnit(
                0.0, s.frame_number, s.timestamp_ms, 1 if s.frame.idr else 3, s.frame.data, 640, 360
            )
        )
    rec.close()
    assert rec.frames == 5  # frames 115..119
    with av.open(str(path)) as f:
        stream = f.streams.video[0]
        assert stream.codec_context.name == "h264" and (stream.width, stream.height) == (640, 360)
        packets = [p for p in f.demux(stream) if p.size]
        assert len(packets) == 5 and packets[0].is_keyframe
        times = [float(p.pts * p.time_base) for p in packets if p.pts is not None]
        assert times == pytest.approx([i / 30 for i in range(5)], abs=0.002)  # PaVE timestamps kept
    with av.open(str(path)) as f:
        assert sum(1 for _ in f.decode(video=0)) == 5
