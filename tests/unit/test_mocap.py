"""Motion-capture receivers and the fake Motive core, without sockets."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import pytest

from ardrone_proto import natnet
from ardrone_proto.natnet import V3_0, V4_1, FrameOfData, MessageId, NatNetVersion, RigidBody
from groundstation.mocap import (
    JsonUdpClient,
    JsonUdpReceiver,
    MocapConfig,
    NatNetClient,
    NatNetReceiver,
    Pose,
    open_mocap,
)
from sim_backend.configfile import ConfigFileError, config_from_mapping
from sim_backend.motive import FakeMotive, MotiveConfig, TruthPose, world_to_motive

SERVER = ("127.0.0.1", 1510)
CLIENT = ("127.0.0.1", 40000)
# A 45 deg yaw plus a bit of roll, as a unit quaternion (x, y, z, w) in the world frame.
_Q = (0.1, 0.05, 0.38, 0.0)
_N = math.sqrt(sum(v * v for v in _Q[:3]) + 0.9**2)
QUAT = (_Q[0] / _N, _Q[1] / _N, _Q[2] / _N, 0.9 / _N)
TRUTH = TruthPose(2.5, 1.5, -0.75, 1.2, *QUAT)


def _handshake(rx: NatNetReceiver, motive: FakeMotive, now: float = 0.0) -> None:
    for reply in motive.handle_command(natnet.encode_connect(), CLIENT, now):
        rx.receive(reply, SERVER, now)
    for reply in motive.handle_command(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF), CLIENT, now):
        rx.receive(reply, SERVER, now)


def _frames(motive: FakeMotive, times: list[float], truth: TruthPose = TRUTH) -> list[tuple[float, bytes]]:
    out = []
    for t in times:
        out.extend((t, d) for d in motive.step(t, replace(truth, t=t)))
    return out


# --- the round trip through FakeMotive and NatNetReceiver: axis conventions ------------------


@pytest.mark.parametrize("version", ["3.0", "4.1"])
@pytest.mark.parametrize("z_up", [False, True])
@pytest.mark.parametrize("by_name", [False, True])
def test_world_pose_survives_motive_and_receiver(version: str, z_up: bool, by_name: bool) -> None:
    motive = FakeMotive(MotiveConfig(natnet_version=version, rigid_body_id=7, z_up=z_up))  # type: ignore[arg-type]
    config = MocapConfig(
        rigid_body_id=None if by_name else 7,
        rigid_body_name="ardrone",
        axis_convention="z_up" if z_up else "y_up",
    )
    rx = NatNetReceiver(config)
    _handshake(rx, motive)
    assert rx.version == NatNetVersion.parse(version) and rx.body_id == 7
    ((_, datagram),) = _frames(motive, [2.5])
    pose = rx.receive(datagram, SERVER, now=100.0)
    assert pose is not None and pose.valid
    assert pose.t_rx == 100.0 and pose.source_time_s == pytest.approx(2.5)
    assert (pose.x_m, pose.y_m, pose.z_m) == pytest.approx((TRUTH.x, TRUTH.y, TRUTH.z), abs=1e-6)
    assert (pose.qx, pose.qy, pose.qz, pose.qw) == pytest.approx(QUAT, abs=1e-6)


def test_y_up_stream_puts_height_on_y() -> None:
    # The documented convention: Motive (X, Y, Z) = world (x, z, -y).
    assert world_to_motive(TRUTH, z_up=False)[:3] == (TRUTH.x, TRUTH.z, -TRUTH.y)
    assert world_to_motive(TRUTH, z_up=False)[3:] == (QUAT[0], QUAT[2], -QUAT[1], QUAT[3])
    assert world_to_motive(TRUTH, z_up=True)[:3] == (TRUTH.x, TRUTH.y, TRUTH.z)


def test_wrong_axis_convention_is_visible() -> None:
    # Reading a Y-up stream as Z-up puts the height on y: the setting matters.
    motive = FakeMotive(MotiveConfig(rigid_body_id=7))
    rx = NatNetReceiver(MocapConfig(rigid_body_id=7, axis_convention="z_up"))
    _handshake(rx, motive)
    pose = rx.receive(_frames(motive, [0.0])[0][1], SERVER, 0.0)
    assert pose is not None and pose.y_m == pytest.approx(TRUTH.z) and pose.z_m == pytest.approx(-TRUTH.y)


def test_real_capture_through_the_receiver(natnet_vectors: Path) -> None:
    rx = NatNetReceiver(MocapConfig(rigid_body_id=None, rigid_body_name="RaceQuad"))
    assert rx.receive((natnet_vectors / "serverinfo_packet_v3.bin").read_bytes(), SERVER, 1.0) is None
    frame = (natnet_vectors / "mocapframe_packet_v3.bin").read_bytes()
    assert rx.receive(frame, SERVER, 1.5) is None  # the name is not resolved yet
    assert rx.needs_modeldef
    assert rx.receive((natnet_vectors / "modeldef_packet_v3.bin").read_bytes(), SERVER, 2.0) is None
    pose = rx.receive(frame, SERVER, 3.0)
    assert pose is not None and pose.valid
    # Motive Y-up (0.1744466, 1.4471314, -0.7343040) -> world (x, -Z, Y): 1.447 m is the height.
    assert (pose.x_m, pose.y_m, pose.z_m) == pytest.approx((0.1744466, 0.7343040, 1.4471314), abs=1e-6)
    assert (pose.qx, pose.qy, pose.qz, pose.qw) == pytest.approx(
        (-0.05459423, -0.04370357, 0.5099482, -0.8573577), abs=1e-7
    )
    assert rx.counters.poses == 1 and rx.counters.bad == 0


def test_mm_units_are_scaled(natnet_vectors: Path) -> None:
    config = MocapConfig(rigid_body_id=2, units="mm", natnet_version="3.0")
    rx = NatNetReceiver(config)
    pose = rx.receive((natnet_vectors / "mocapframe_packet_v3.bin").read_bytes(), SERVER, 0.0)
    assert pose is not None
    assert (pose.x_m, pose.y_m, pose.z_m) == pytest.approx(
        (0.1744466e-3, 0.7343040e-3, 1.4471314e-3), rel=1e-6
    )


# --- receiver behaviour -------------------------------------------------------------------------


def _frame_bytes(frame_number: int, valid: bool = True, body_id: int = 7, params: int = 0) -> bytes:
    body = RigidBody(body_id, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.0, valid)
    return natnet.encode_frame(FrameOfData(frame_number, (body,), timestamp_s=0.5, params=params), V4_1)


def _rx(**kw: object) -> NatNetReceiver:
    return NatNetReceiver(MocapConfig(rigid_body_id=7, natnet_version="4.1", **kw))  # type: ignore[arg-type]


def test_tracking_invalid_gives_an_invalid_pose_not_a_zero_pose() -> None:
    rx = _rx()
    pose = rx.receive(_frame_bytes(1, valid=False), SERVER, 4.0)
    assert isinstance(pose, Pose) and pose.valid is False and pose.t_rx == 4.0
    assert all(math.isnan(v) for v in (pose.x_m, pose.y_m, pose.z_m, pose.qw))
    assert rx.counters.invalid == 1 and rx.counters.poses == 1


def test_datagrams_from_another_host_are_ignored() -> None:
    rx = _rx()
    assert rx.receive(_frame_bytes(1), ("10.0.0.9", 1510), 0.0) is None
    assert rx.counters.ignored == 1 and rx.counters.received == 0
    anyhost = _rx(server_ip="0.0.0.0")
    assert anyhost.receive(_frame_bytes(1), ("10.0.0.9", 1510), 0.0) is not None


def test_counters_for_bad_other_body_duplicate_and_unknown() -> None:
    rx = _rx()
    assert rx.receive(b"\x07\x00", SERVER, 0.0) is None  # shorter than a header
    assert rx.receive(_frame_bytes(1)[:50], SERVER, 0.0) is None  # truncated
    assert rx.counters.bad == 2
    assert rx.receive(_frame_bytes(2, body_id=8), SERVER, 0.0) is None  # not our body
    assert rx.receive(_frame_bytes(3), SERVER, 0.0) is not None
    assert rx.receive(_frame_bytes(3), SERVER, 0.0) is None  # same frame again (unicast copy)
    assert rx.receive(natnet.encode_packet(77, b"x"), SERVER, 0.0) is None
    assert rx.receive(_frame_bytes(4) + b"pad", SERVER, 0.0) is not None
    assert rx.counters.ignored == 3 and rx.counters.received == 5 and rx.counters.poses == 2
    assert rx.counters.size_mismatch == 2  # the truncated frame and the padded one


def test_frames_before_serverinfo_are_ignored_when_the_version_is_unknown() -> None:
    rx = NatNetReceiver(MocapConfig(rigid_body_id=7))
    assert rx.receive(_frame_bytes(1), SERVER, 0.0) is None and rx.counters.ignored == 1
    info = natnet.ServerInfo("Motive", NatNetVersion(3, 1), V4_1, 1000, 1511, True, "239.255.42.99")
    rx.receive(natnet.encode_server_info(info), SERVER, 0.0)
    assert rx.version == V4_1 and rx.receive(_frame_bytes(2), SERVER, 0.0) is not None


def test_models_changed_flag_asks_for_modeldef() -> None:
    rx = NatNetReceiver(MocapConfig(rigid_body_id=None, rigid_body_name="ardrone", natnet_version="4.1"))
    rx.receive(natnet.encode_modeldef([natnet.RigidBodyDescription("ardrone", 7)], V4_1), SERVER, 0.0)
    assert not rx.needs_modeldef and rx.body_id == 7
    assert rx.receive(_frame_bytes(1, params=0x02), SERVER, 0.0) is not None
    assert rx.needs_modeldef


def test_mocap_config_validation_and_yaml_loading() -> None:
    with pytest.raises(ValueError, match="server_ip"):
        MocapConfig(server_ip="motive.local")
    with pytest.raises(ValueError, match="rigid_body_name"):
        MocapConfig(rigid_body_id=None, rigid_body_name=None)
    with pytest.raises(ValueError, match="natnet_version"):
        MocapConfig(natnet_version="2.9")
    cfg = config_from_mapping(
        {"version": 1, "source": "json_udp", "units": "mm", "data_port": 15005},
        MocapConfig,
        file="mocap.yaml",
    )
    assert cfg.source == "json_udp" and cfg.units == "mm"
    with pytest.raises(ConfigFileError, match="axis_convention"):
        config_from_mapping({"version": 1, "axis_convention": "x_up"}, MocapConfig, file="m.yaml")
    assert isinstance(open_mocap(MocapConfig()), NatNetClient)
    assert isinstance(open_mocap(MocapConfig(source="json_udp")), JsonUdpClient)
    assert open_mocap(MocapConfig(source="none")) is None


# --- JSON over UDP ------------------------------------------------------------------------------


def _json(doc: object) -> bytes:
    return json.dumps(doc).encode()


def test_json_udp_pose_with_axis_and_units() -> None:
    doc = {"t": 3.25, "bodies": {"ardrone": {"p": [1000, 2000, 3000], "q": [0, 0, 0, 1], "valid": True}}}
    z_up = JsonUdpReceiver(MocapConfig(source="json_udp", axis_convention="z_up", units="mm"))
    pose = z_up.receive(_json(doc), SERVER, 9.0)
    assert pose == Pose(9.0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, True, 3.25)
    y_up = JsonUdpReceiver(MocapConfig(source="json_udp", axis_convention="y_up"))
    pose = y_up.receive(_json(doc), SERVER, 9.0)
    assert pose is not None and (pose.x_m, pose.y_m, pose.z_m) == (1000.0, -3000.0, 2000.0)


def test_json_udp_invalid_and_malformed() -> None:
    rx = JsonUdpReceiver(MocapConfig(source="json_udp", axis_convention="z_up"))
    invalid = rx.receive(_json({"t": 1, "bodies": {"ardrone": {"valid": False}}}), SERVER, 1.0)
    assert invalid is not None and not invalid.valid and math.isnan(invalid.x_m)
    bad = [
        b"{not json",
        b"\xff\xfe",
        _json([1, 2]),
        _json({"t": "soon", "bodies": {}}),
        _json({"bodies": {"ardrone": {"p": [1, 2], "q": [0, 0, 0, 1]}}}),
        _json({"bodies": {"ardrone": {"p": [1, 2, "x"], "q": [0, 0, 0, 1]}}}),
        _json({"bodies": {"ardrone": {"p": [1, 2, 3], "q": [0, 0, 0, 1], "valid": "yes"}}}),
        _json({"bodies": {"ardrone": 5}}),
        b'{"bodies": {"ardrone": {"p": [NaN, 0, 0], "q": [0, 0, 0, 1]}}}',
    ]
    for data in bad:
        assert rx.receive(data, SERVER, 1.0) is None, data
    assert rx.counters.bad == len(bad)
    assert rx.receive(_json({"bodies": {"other": {}}}), SERVER, 1.0) is None
    assert rx.counters.ignored == 1 and rx.counters.invalid == 1


# --- FakeMotive core ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "payload",
    [b"", b"Ping\0", b"Ping".ljust(265, b"\0") + bytes((4, 1, 0, 0)) + b"\0", None],
    ids=["empty", "natnet-ping", "sdk-4x-ping", "natnetlib-sender"],
)
def test_motive_answers_connect_whatever_the_payload(payload: bytes | None) -> None:
    motive = FakeMotive(MotiveConfig(natnet_version="4.1", data_port=15511))
    data = natnet.encode_connect() if payload is None else natnet.encode_packet(0, payload)
    (reply,) = motive.handle_command(data, CLIENT, 0.0)
    info = natnet.decode_packet(reply)
    assert isinstance(info, natnet.ServerInfo)
    assert info.natnet_version == V4_1 and info.data_port == 15511 and info.is_multicast
    assert len(reply) - 4 == 279


def test_motive_commands() -> None:
    motive = FakeMotive(MotiveConfig(rigid_body_id=3, rigid_body_name="drone"))
    (reply,) = motive.handle_command(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF), CLIENT, 0.0)
    assert len(reply) - 4 == 38  # "drone" is two characters shorter than "ardrone"
    md = natnet.decode_packet(reply, V3_0)
    assert isinstance(md, natnet.ModelDef) and md.body_by_name("drone") == natnet.RigidBodyDescription(
        "drone", 3
    )
    (reply,) = motive.handle_command(
        natnet.encode_request(MessageId.NAT_REQUEST, "Bitstream,4.1"), CLIENT, 0.0
    )
    # A NatNet 3.0 multicast stream cannot be switched: refused, as Motive does (h16).
    assert natnet.decode_packet(reply) == natnet.Response(code=1)
    assert motive.handle_command(natnet.encode_request(MessageId.NAT_KEEPALIVE), CLIENT, 0.0) == []
    (reply,) = motive.handle_command(natnet.encode_packet(55), CLIENT, 0.0)
    assert natnet.packet_header(reply) == (MessageId.NAT_UNRECOGNIZED_REQUEST, 0)
    assert motive.handle_command(b"\x00", CLIENT, 0.0) == [] and motive.counters.bad_commands == 1
    # The stream version is kept after a Bitstream request.
    (reply,) = motive.handle_command(natnet.encode_connect(), CLIENT, 0.0)
    info = natnet.decode_packet(reply)
    assert isinstance(info, natnet.ServerInfo) and info.natnet_version == V3_0


def test_unicast_targets_only_after_modeldef() -> None:
    motive = FakeMotive(MotiveConfig(delivery="unicast", data_port=15511))
    motive.handle_command(natnet.encode_connect(), CLIENT, 0.0)
    assert motive.unicast_targets() == []
    motive.handle_command(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF), CLIENT, 0.0)
    assert motive.unicast_targets() == [("127.0.0.1", 15511), CLIENT]
    assert motive.unicast_targets(own_data_address=("127.0.0.1", 15511)) == [CLIENT]
    motive.handle_command(natnet.encode_request(MessageId.NAT_DISCONNECT), CLIENT, 0.0)
    assert motive.unicast_targets() == []
    multicast = FakeMotive(MotiveConfig())
    multicast.handle_command(natnet.encode_request(MessageId.NAT_REQUEST_MODELDEF), CLIENT, 0.0)
    assert multicast.unicast_targets() == []


def test_motive_rate_and_frame_numbers() -> None:
    motive = FakeMotive(MotiveConfig(rate_hz=50.0))
    frames = _frames(motive, [i * 0.005 for i in range(100)])  # 0.5 s polled at 200 Hz
    assert len(frames) == 25
    numbers = [natnet.decode_packet(d).frame_number for _, d in frames]  # type: ignore[union-attr]
    assert numbers == list(range(1, 26))
    assert motive.get_timer() == pytest.approx(0.5)
    assert motive.step(1.0, None) == []  # no truth, no frame


def test_motive_latency_delays_delivery() -> None:
    motive = FakeMotive(MotiveConfig(rate_hz=10.0, latency_s=0.25))
    frames = _frames(motive, [i * 0.05 for i in range(20)])  # until 0.95 s
    first_time, first = frames[0]
    assert first_time == pytest.approx(0.25)
    frame = natnet.decode_packet(first)
    assert isinstance(frame, FrameOfData) and frame.timestamp_s == pytest.approx(0.0)
    assert (frame.transmit - frame.cam_mid_exposure) == round(0.25 * 10_000_000)
    assert len(frames) == 8  # the 8 frames sampled at 0.0, 0.1 .. 0.7 are out by 0.95
    assert motive.get_timer() is not None


def test_motive_invalid_windows_noise_dropout_and_seed() -> None:
    cfg = MotiveConfig(
        rate_hz=100.0,
        invalid_windows=((0.1, 0.2),),
        position_noise_std_m=0.01,
        dropout_probability=0.3,
        seed=4,
    )
    times = [i * 0.01 for i in range(100)]
    first = _frames(FakeMotive(cfg), times)
    again = _frames(FakeMotive(cfg), times)
    assert first == again  # deterministic for a seed
    other = _frames(FakeMotive(replace(cfg, seed=5)), times)
    assert other != first
    motive = FakeMotive(cfg)
    frames = _frames(motive, times)
    c = motive.counters
    assert c.frames_sampled == 100 and c.frames_emitted == len(frames) == 100 - c.frames_dropped
    assert 10 < c.frames_dropped < 50  # 30 % of 100, far from the bounds for this seed
    decoded = [natnet.decode_packet(d) for _, d in frames]
    bodies = [(t, f.rigid_bodies[0]) for (t, _), f in zip(frames, decoded, strict=True)]  # type: ignore[union-attr]
    assert all(not b.tracking_valid for t, b in bodies if 0.1 <= t < 0.2 - 1e-9)
    valid = [b for t, b in bodies if b.tracking_valid]
    errors = [b.x - TRUTH.x for b in valid]
    assert max(abs(e) for e in errors) < 0.05 and any(e != 0 for e in errors)
    assert c.frames_invalid == sum(1 for t in times if 0.1 <= t < 0.2)


def test_motive_config_validation() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        MotiveConfig(rate_hz=0)
    with pytest.raises(ValueError, match="multicast_group"):
        MotiveConfig(multicast_group="10.0.0.1")
    with pytest.raises(ValueError, match="invalid_windows"):
        MotiveConfig(invalid_windows=((2.0, 1.0),))
    with pytest.raises(ValueError, match="dropout_probability"):
        MotiveConfig(dropout_probability=1.0)
    with pytest.raises(ValueError, match="truth pose"):
        TruthPose.of((1.0, 2.0))


def test_natnet_client_is_inert_until_opened() -> None:
    client = NatNetClient(MocapConfig())
    with pytest.raises(RuntimeError):
        client.poll(0.0)


def test_truth_pose_from_euler_matches_the_quaternion_convention() -> None:
    yaw = TruthPose.from_euler(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2)
    assert (yaw.qx, yaw.qy, yaw.qz, yaw.qw) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    roll = TruthPose.from_euler(0.0, 0.0, 0.0, 0.0, 0.2, 0.0, 0.0)
    assert (roll.qx, roll.qw) == pytest.approx((math.sin(0.1), math.cos(0.1)))
    mixed = TruthPose.from_euler(0.0, 0.0, 0.0, 0.0, 0.1, -0.2, 0.3)
    # Unit norm, and the Z-Y-X order: yaw recovered with the standard formula.
    q = (mixed.qx, mixed.qy, mixed.qz, mixed.qw)
    assert sum(v * v for v in q) == pytest.approx(1.0)
    yaw_back = math.atan2(2 * (q[3] * q[2] + q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2))
    pitch_back = math.asin(2 * (q[3] * q[1] - q[2] * q[0]))
    assert (yaw_back, pitch_back) == pytest.approx((0.3, -0.2))
