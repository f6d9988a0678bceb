"""The emulator's fake Motive in multicast (Motive's default), received by a lab-style NatNetClient.

Loopback only: the server's data socket sends with IP_MULTICAST_IF 127.0.0.1 and TTL 0, and the
client joins the group on 127.0.0.1. Ports are free ones, never Motive's 1510/1511.
"""

from __future__ import annotations

import math
import socket
import time
from typing import Literal

import pytest

from ardrone_proto.natnet import ServerInfo
from groundstation.mocap import MocapConfig, NatNetClient, Pose
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.server import EmulatorServer

GROUP = "239.255.42.99"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _server(delivery: Literal["multicast", "unicast", "both"]) -> EmulatorServer:
    emulator = Emulator(
        EmulatorConfig(
            model="simplified", mocap="natnet", mocap_delivery=delivery, mocap_multicast_group=GROUP
        )
    )
    emulator.model.reset(x_m=1.25, y_m=-0.5, z_m=0.0, yaw_rad=0.7)  # a pose that is not all zeros
    return EmulatorServer(
        emulator,
        bind="127.0.0.1",
        navdata_port=0,
        at_port=0,
        control_port=0,
        mocap_command_port=0,
        mocap_data_port=_free_udp_port(),
    )


def _receive(
    server: EmulatorServer, transport: Literal["multicast", "unicast"], want: int = 20, budget_s: float = 4.0
) -> tuple[list[Pose], ServerInfo]:
    """Poll the server and a client in this thread until ``want`` poses came (or the budget ran out)."""
    ports = server.ports
    assert ports.mocap_command is not None and ports.mocap_data is not None
    client = NatNetClient(
        MocapConfig(
            source="natnet",
            server_ip="127.0.0.1",
            local_ip="127.0.0.1",
            transport=transport,
            command_port=ports.mocap_command,
            data_port=ports.mocap_data,
            rigid_body_id=1,
            natnet_version="3.0",
        )
    )
    poses: list[Pose] = []
    with client:
        deadline = time.monotonic() + budget_s
        while len(poses) < want and time.monotonic() < deadline:
            server.poll(0.002)
            poses.extend(client.poll(time.monotonic()))
        info = client.receiver.server_info
    assert info is not None, "no SERVERINFO"
    if info.is_multicast:  # the group's port; unicast servers keep their configured DataPort
        assert info.data_port == ports.mocap_data
    return poses, info


def _check_against_truth(server: EmulatorServer, poses: list[Pose]) -> None:
    assert len(poses) >= 20, f"only {len(poses)} poses"
    truth = server.emulator.truth()
    # The drone sits on the ground, so every pose is the (static) truth, back from Motive's y-up.
    for pose in poses:
        assert pose.valid
        assert math.isclose(pose.x_m, truth.x_m, abs_tol=1e-4)
        assert math.isclose(pose.y_m, truth.y_m, abs_tol=1e-4)
        assert math.isclose(pose.z_m, truth.z_m, abs_tol=1e-4)
        yaw = math.atan2(
            2 * (pose.qw * pose.qz + pose.qx * pose.qy), 1 - 2 * (pose.qy * pose.qy + pose.qz * pose.qz)
        )
        assert math.isclose(yaw, truth.yaw_rad, abs_tol=1e-4)
    assert math.isclose(truth.x_m, 1.25) and math.isclose(truth.yaw_rad, 0.7)


def test_multicast_frames_reach_a_lab_style_client() -> None:
    with _server("multicast") as server:
        poses, info = _receive(server, "multicast")
        _check_against_truth(server, poses)
        assert info.is_multicast and info.multicast_group == GROUP
        motive = server.emulator.motive
        assert motive is not None and motive.unicast_targets() == []  # multicast only


def test_both_serves_multicast_and_unicast_clients() -> None:
    transports: tuple[Literal["multicast", "unicast"], ...] = ("multicast", "unicast")
    for transport in transports:
        with _server("both") as server:
            poses, info = _receive(server, transport)
            _check_against_truth(server, poses)
            assert info.is_multicast and info.multicast_group == GROUP


def test_unicast_still_advertises_unicast() -> None:
    with _server("unicast") as server:
        poses, info = _receive(server, "unicast")
        _check_against_truth(server, poses)
        assert not info.is_multicast


def test_bad_delivery_and_group_are_rejected() -> None:
    with pytest.raises(ValueError, match="mocap_delivery"):
        EmulatorConfig(mocap="natnet", mocap_delivery="broadcast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="mocap_multicast_group"):
        EmulatorConfig(mocap="natnet", mocap_multicast_group="10.0.0.1")
