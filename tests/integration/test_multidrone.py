"""``groundstation emulate --drones N``: several emulated drones on shifted ports of 127.0.0.1 and one
fake Motive publishing a rigid body per drone (``ardrone1``, ``ardrone2``); a take-off sent to one
drone moves only its own body."""

from __future__ import annotations

import random
import socket
import time

import pytest

from ardrone_proto.at import AtEncoder, Ref
from groundstation.cli import main
from groundstation.mocap import MocapConfig, NatNetClient, Pose
from sim_backend.emulator import EmulatorConfig
from sim_backend.motive import MotiveConfig
from sim_backend.multidrone import MultiDroneConfig, MultiDroneServer

pytestmark = pytest.mark.timeout(90)


def _free(offset: int, count: int, stride: int) -> bool:
    for i in range(count):
        for port, kind in ((5554, socket.SOCK_DGRAM), (5556, socket.SOCK_DGRAM), (5559, socket.SOCK_STREAM)):
            with socket.socket(socket.AF_INET, kind) as sock:
                try:
                    sock.bind(("127.0.0.1", port + offset + i * stride))
                except OSError:
                    return False
    return True


def _client(server: MultiDroneServer, name: str) -> NatNetClient:
    cfg = server.motive.config
    return NatNetClient(
        MocapConfig(
            source="natnet",
            command_port=cfg.command_port,
            data_port=cfg.data_port,
            transport="unicast",
            rigid_body_name=name,
            axis_convention="y_up",
        )
    )


def _latest(clients: list[NatNetClient], seconds: float, until_all: bool = False) -> list[Pose | None]:
    """The last pose of each client after ``seconds`` (or, ``until_all``, as soon as each has one)."""
    latest: list[Pose | None] = [None] * len(clients)
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (until_all and all(p is not None for p in latest)):
        for i, client in enumerate(clients):
            poses = client.poll(time.monotonic())
            if poses:
                latest[i] = poses[-1]
        time.sleep(0.005)
    return latest


def test_two_drones_one_motive_each_body_follows_its_drone() -> None:
    rng = random.Random()
    offset = next((o for o in (rng.randrange(2000, 30000, 10) for _ in range(50)) if _free(o, 2, 10)), None)
    if offset is None:
        pytest.skip("no free port offsets for two drones")
    config = MultiDroneConfig(
        count=2,
        emulator=EmulatorConfig(model="simplified"),
        motive=MotiveConfig(delivery="unicast", command_port=0, data_port=0),
        base_offset=offset,
        port_stride=10,
        spacing_m=1.5,
    )
    with MultiDroneServer(config) as multi:
        assert [p.at for p in multi.ports] == [5556 + offset, 5566 + offset]
        multi.start()
        clients = [_client(multi, "ardrone1"), _client(multi, "ardrone2")]
        for c in clients:
            c.open()
        try:
            first = _latest(clients, 20.0, until_all=True)
            assert all(p is not None and p.valid for p in first)
            assert first[0] is not None and first[1] is not None
            assert (first[0].x_m, first[1].x_m) == pytest.approx((0.0, 1.5), abs=1e-3)
            # Take off drone 2 only: trigger navdata, then REF with the start bit, repeated.
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as at:
                encoder = AtEncoder()
                end = time.monotonic() + 15.0
                after: list[Pose | None] = [None, None]
                while time.monotonic() < end and not (after[1] is not None and after[1].z_m > 0.5):
                    for datagram in encoder.encode([Ref(takeoff=True)]):
                        at.sendto(datagram, ("127.0.0.1", multi.ports[1].at))
                    after = [n or o for n, o in zip(_latest(clients, 0.03), after, strict=True)]
        finally:
            for c in clients:
                c.close()
    assert after[0] is not None and after[1] is not None
    assert after[1].z_m > 0.5  # drone 2 climbed towards its 1 m take-off height
    assert after[0].z_m == pytest.approx(0.0, abs=0.02)  # drone 1 stayed on the ground


def test_several_drones_need_natnet(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["emulate", "--drones", "2", "--duration", "1"]) == 2
    assert "--mocap natnet or qtm" in capsys.readouterr().err
