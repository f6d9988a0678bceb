"""Tests against a real drone (see README.md here). Skipped unless GROUNDSTATION_HIL_DRONE_IP is set."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from ardrone_proto.at import Ctrl, encode_command
from ardrone_proto.config import ConfigDumpReader
from ardrone_proto.constants import CONTROL_PORT, ArdroneState, CtrlMode
from ardrone_proto.link import DroneLink, LinkConfig
from groundstation.backends import DroneBackend
from groundstation.mocap import MocapConfig
from sim_backend.shipped import shipped_file

DRONE_IP = os.environ.get("GROUNDSTATION_HIL_DRONE_IP", "")
ROOT = Path(__file__).resolve().parents[2]


def _run_link(link: DroneLink, backend: DroneBackend, seconds: float) -> None:
    clock = backend.clock
    end = clock.now() + seconds
    while clock.now() < end:
        received = backend.wait(min(link.get_timer(), end))
        now = clock.now()
        for data, source in received.navdata:
            link.receive_navdata(data, source, now)
        link.handle_timer(now)
        for channel, data in link.datagrams_to_send(now):
            backend.send(channel, data, now)


def test_link_handshake_and_config_dump() -> None:
    backend = DroneBackend(DRONE_IP, MocapConfig(source="none"))
    backend.open()
    try:
        link = DroneLink(LinkConfig(drone_ip=DRONE_IP))
        _run_link(link, backend, 8.0)
        assert link.connected and link.ready, link.counters
        navdata = link.navdata
        assert navdata is not None and navdata.demo is not None
        assert not navdata.has(ArdroneState.NAVDATA_BOOTSTRAP)
        assert 0 <= navdata.demo.battery_percent <= 100
        with socket.create_connection((DRONE_IP, CONTROL_PORT), timeout=3.0) as control:
            control.settimeout(3.0)
            # seq 1 is always accepted (it resets the drone's counter; the link's next seq is higher)
            backend.send("at", encode_command(Ctrl(CtrlMode.CFG_GET), 1), backend.clock.now())
            _run_link(link, backend, 0.5)
            reader = ConfigDumpReader()
            dump = None
            while dump is None:
                dump = reader.feed(control.recv(65536))
        assert dump["general:navdata_demo"] == "TRUE"
        assert "control:euler_angle_max" in dump
    finally:
        backend.close()


@pytest.mark.skipif(
    os.environ.get("GROUNDSTATION_HIL_ALLOW_FLIGHT") != "1", reason="set GROUNDSTATION_HIL_ALLOW_FLIGHT=1"
)
def test_fly_the_short_mission(tmp_path: Path) -> None:
    from groundstation.cli import main

    mission = os.environ.get(
        "GROUNDSTATION_HIL_MISSION", str(shipped_file("missions", "line_short"))
    )
    code = main(
        [
            "fly",
            mission,
            "--backend",
            "drone",
            "--drone-ip",
            DRONE_IP,
            "--report",
            str(tmp_path / "r.json"),
            "--log",
            str(tmp_path / "f.mcap"),
        ]
    )
    assert code == 0
