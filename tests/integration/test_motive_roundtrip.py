"""FakeMotive + MotiveServer -> NatNetClient over loopback (multicast and unicast, 3.0 and 4.1)."""

from __future__ import annotations

import random
import socket
import time
from collections.abc import Iterator

import pytest

from groundstation.mocap import JsonUdpClient, MocapConfig, NatNetClient, Pose
from sim_backend.motive import MotiveConfig, MotiveServer, TruthPose

pytestmark = pytest.mark.timeout(30)

QUAT = (0.0, 0.0, 0.38268343, 0.92387953)  # 45 deg yaw


def _truth(t: float) -> TruthPose:
    # The drone climbs 1 cm per second: each pose can be checked against the time it was sent.
    return TruthPose(t, 1.5, -0.5, 1.0 + 0.01 * t, *QUAT)


def _group() -> str:
    # A per-test group off Motive's default, so parallel runs and a real Motive never mix.
    return f"239.255.{random.randint(43, 250)}.{random.randint(1, 250)}"


@pytest.fixture
def loopback_multicast() -> Iterator[None]:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    except OSError as exc:
        pytest.skip(f"multicast on loopback unavailable here: {exc}")
    finally:
        probe.close()
    yield


def _run(server: MotiveServer, client: NatNetClient, want: int, budget_s: float = 3.0) -> list[Pose]:
    poses: list[Pose] = []
    start = time.monotonic()
    while len(poses) < want and time.monotonic() - start < budget_s:
        now = time.monotonic()
        server.poll(now, _truth(now - start))
        poses.extend(client.poll(now))
        time.sleep(0.002)
    return poses


@pytest.mark.parametrize("version", ["3.0", "4.1"])
@pytest.mark.parametrize("delivery", ["multicast", "unicast"])
@pytest.mark.parametrize("by_name", [False, True], ids=["by-id", "by-name"])
def test_pose_round_trip(version: str, delivery: str, by_name: bool, loopback_multicast: None) -> None:
    group = _group()
    server = MotiveServer(
        MotiveConfig(
            natnet_version=version,  # type: ignore[arg-type]
            rigid_body_id=7,
            rate_hz=200.0,
            delivery=delivery,  # type: ignore[arg-type]
            multicast_group=group,
            command_port=0,
            data_port=0,
        )
    )
    with server:
        config = MocapConfig(
            command_port=server.config.command_port,
            data_port=server.config.data_port,
            multicast_group=group,
            transport=delivery,  # type: ignore[arg-type]
            rigid_body_id=None if by_name else 7,
            rigid_body_name="ardrone",
            retry_period_s=0.05,
            keepalive_period_s=0.1,
        )
        with NatNetClient(config) as client:
            poses = _run(server, client, want=20)
            rx = client.receiver
    assert len(poses) >= 20, f"only {len(poses)} poses: {rx.counters}"
    assert rx.version is not None and str(rx.version).startswith(version)
    assert rx.counters.bad == 0 and rx.counters.invalid == 0
    for pose in poses:
        assert pose.valid and pose.source_time_s is not None
        expected = _truth(pose.source_time_s)
        assert (pose.x_m, pose.y_m, pose.z_m) == pytest.approx((expected.x, expected.y, expected.z), abs=1e-5)
        assert (pose.qx, pose.qy, pose.qz, pose.qw) == pytest.approx(QUAT, abs=1e-6)
    times = [p.t_rx for p in poses]
    assert times == sorted(times)
    # CONNECT always; REQUEST_MODELDEF when the body is named or the server streams unicast.
    needs_modeldef = by_name or delivery == "unicast"
    assert server.motive is not None and server.motive.counters.commands >= (2 if needs_modeldef else 1)


def test_invalid_window_reaches_the_client_as_invalid_poses(loopback_multicast: None) -> None:
    group = _group()
    start = time.monotonic()
    server = MotiveServer(
        MotiveConfig(
            rigid_body_id=7,
            rate_hz=200.0,
            multicast_group=group,
            command_port=0,
            data_port=0,
            invalid_windows=((start - 1.0, start + 1000.0),),  # every frame of this test
        )
    )
    with server:
        config = MocapConfig(
            command_port=server.config.command_port,
            data_port=server.config.data_port,
            multicast_group=group,
            rigid_body_id=7,
            retry_period_s=0.05,
        )
        with NatNetClient(config) as client:
            poses = _run(server, client, want=5)
    assert len(poses) >= 5
    assert all(not p.valid for p in poses)
    assert client.receiver.counters.invalid == len(poses)


def test_serve_for_is_bounded_and_streams(loopback_multicast: None) -> None:
    group = _group()
    server = MotiveServer(MotiveConfig(rate_hz=100.0, multicast_group=group, command_port=0, data_port=0))
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    with server:
        listener.bind(("", server.config.data_port))
        listener.setsockopt(
            socket.IPPROTO_IP,
            socket.IP_ADD_MEMBERSHIP,
            socket.inet_aton(group) + socket.inet_aton("127.0.0.1"),
        )
        started = time.monotonic()
        sent = server.serve_for(0.3, lambda now: _truth(now - started))
        elapsed = time.monotonic() - started
        listener.settimeout(0.5)
        first, source = listener.recvfrom(65536)
    listener.close()
    assert sent >= 5 and elapsed < 5.0
    assert first[:2] == b"\x07\x00"  # NAT_FRAMEOFDATA
    assert source[1] == server.config.data_port  # frames leave from the DataPort socket


def test_json_udp_over_loopback() -> None:
    client = JsonUdpClient(
        MocapConfig(source="json_udp", data_port=0, axis_convention="z_up", rigid_body_name="ardrone")
    )
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        client.open()
        try:
            sender.sendto(b"garbage", client.address)
            sender.sendto(
                b'{"t": 1.0, "bodies": {"ardrone": {"p": [1, 2, 3], "q": [0, 0, 0, 1], "valid": true}}}',
                client.address,
            )
            poses: list[Pose] = []
            deadline = time.monotonic() + 2.0
            while not poses and time.monotonic() < deadline:
                poses = client.poll(time.monotonic())
                time.sleep(0.005)
        finally:
            client.close()
    assert len(poses) == 1 and (poses[0].x_m, poses[0].y_m, poses[0].z_m) == (1.0, 2.0, 3.0)
    assert client.receiver.counters.bad == 1
