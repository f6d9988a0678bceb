"""End-to-end (issue 18): flights on real loopback sockets with one hostile input each.

Each test flies the shipped ``square_short`` mission against the emulator served on 127.0.0.1
(free ports), injects its attack mid-mission from a socket of its own, and asserts that the loop
stayed alive and what the drone was commanded: progressive PCMDs continue after the attack, the
mission completes, the landing REF goes out, and no LAND or EMERGENCY failsafe was caused.

* a NatNet frame with tracking valid and X = NaN (it ended ``fly`` in a traceback before);
* ``AT*A=`` and ``AT*REF=`` followed by 4301 digits (it ended the emulator);
* a slowloris on TCP 5559: clients that never read, plus a flood of ``AT*CTRL=1,4,0`` asking for
  the configuration dump (it stopped navdata for 28 s);
* an emulator process whose descriptors are limited (``RLIMIT_NOFILE``) and exhausted by
  connections to its control and FTP ports (it died of EMFILE on accept).
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from ardrone_proto import natnet
from ardrone_proto.at import Pcmd, Ref, decode_datagram
from ardrone_proto.link import Channel
from ardrone_proto.natnet import FrameOfData, RigidBody
from groundstation.backends import SimBackend, SimOptions, _SocketBackend
from groundstation.control.controller import ControllerProfile
from groundstation.mission import load_mission
from groundstation.mocap import MocapConfig
from groundstation.runner import FlightRunner, Phase
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
MISSION_FILE = shipped_file("missions", "square_short")
ATTACK_AFTER_S = 2.0  # seconds into the MISSION phase
LOOPBACK = "127.0.0.1"

OnTick = Callable[[FlightRunner, float], None]


class RecordingSim(SimBackend):
    def __init__(self) -> None:
        super().__init__(SimOptions())
        self.at: list[tuple[float, bytes]] = []
        self.clients_dropped_slow = -1

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        if channel == "at":
            self.at.append((now, data))
        super().send(channel, data, now)

    def close(self) -> None:
        if self._server is not None:
            self.clients_dropped_slow = self._server.clients_dropped_slow
        super().close()


class RecordingSocketBackend(_SocketBackend):
    def __init__(self, navdata_port: int, at_port: int, mocap: MocapConfig) -> None:
        super().__init__(LOOPBACK, navdata_port, at_port, mocap)
        self.at: list[tuple[float, bytes]] = []

    def send(self, channel: Channel, data: bytes, now: float) -> None:
        if channel == "at":
            self.at.append((now, data))
        super().send(channel, data, now)


def _fly(backend: Any, attack: OnTick) -> tuple[dict[str, Any], float]:
    """Fly; ``attack(runner, now)`` runs every tick from ATTACK_AFTER_S into the mission on."""
    mission = load_mission(MISSION_FILE)
    started: dict[str, float] = {}

    def tick(runner: FlightRunner, now: float) -> None:
        start = runner.mission_start_s
        if runner.phase is Phase.MISSION and start is not None and now >= start + ATTACK_AFTER_S:
            started.setdefault("t", now)
            attack(runner, now)

    runner = FlightRunner(
        mission,
        ControllerProfile(name="hostile-tests"),
        load_simplified_params(mission.design_model_path()),
        backend,
        on_tick=tick,
    )
    report = runner.run()
    assert "t" in started, report["failsafe"]
    return report, started["t"]


def _assert_flew_through(report: dict[str, Any], at: list[tuple[float, bytes]], t_attack: float) -> None:
    assert report["crash"] is None
    assert report["completed"], report["failsafe_actions"]
    assert all(a["action"] not in ("LAND", "EMERGENCY_STOP") for a in report["failsafe_actions"])
    commands = [(t, sc.command) for t, data in at for sc in decode_datagram(data).commands]
    after = [(t, c) for t, c in commands if t >= t_attack]
    # The controller kept flying after the attack, then the landing went out; never a motor cut.
    assert len([c for _, c in after if isinstance(c, Pcmd) and c.flag != 0]) > 30
    assert any(isinstance(c, Ref) and not c.takeoff and not c.emergency for _, c in after)
    assert not any(isinstance(c, Ref) and c.emergency for _, c in commands)


@pytest.fixture
def udp() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    try:
        yield sock
    finally:
        sock.close()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_nan_natnet_frame_mid_flight_is_dropped(udp: socket.socket) -> None:
    backend = RecordingSim()
    sent: list[int] = []
    receivers: list[Any] = []

    def attack(runner: FlightRunner, now: float) -> None:
        if len(sent) >= 5:
            return
        mocap = backend._mocap
        assert mocap is not None and mocap._command is not None  # type: ignore[attr-defined]
        body = RigidBody(id=1, x=math.nan, y=1.0, z=0.0, qx=0.0, qy=0.0, qz=0.0, qw=1.0, tracking_valid=True)
        frame = natnet.encode_frame(FrameOfData(frame_number=10**9 + len(sent), rigid_bodies=(body,)))
        udp.sendto(frame, mocap._command.getsockname())  # type: ignore[attr-defined]
        sent.append(1)
        receivers[:] = [mocap.receiver]  # type: ignore[attr-defined]

    report, t_attack = _fly(backend, attack)
    _assert_flew_through(report, backend.at, t_attack)
    counters = receivers[0].counters
    assert counters.bad >= len(sent) == 5  # counted as bad input, never a pose


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_4301_digit_at_number_mid_flight_is_counted(udp: socket.socket) -> None:
    backend = RecordingSim()
    sent: list[bytes] = []
    attacks = [
        b"AT*A=" + b"1" * 4301 + b"\r",
        b"AT*REF=1," + b"9" * 4301 + b"\r",
        b"AT*REF=1," + b"9" * 1000 + b"\r",  # under the 1024-byte limit: reaches the decoder
    ]

    def attack(runner: FlightRunner, now: float) -> None:
        if len(sent) < len(attacks):
            data = attacks[len(sent)]
            udp.sendto(data, (LOOPBACK, backend.at_port))
            sent.append(data)

    report, t_attack = _fly(backend, attack)
    _assert_flew_through(report, backend.at, t_attack)
    emulator = backend._emulator
    # Both are over the firmware's 1024-byte AT limit (issue 16), so they are refused whole before
    # the decoder; the decoder's own 4301-digit case is covered in tests/unit/test_decoder_fuzz.py.
    counters = emulator.firmware.counters if emulator is not None else None
    assert counters is not None and counters.oversize >= 2 and counters.decode_errors >= 1


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_slowloris_on_5559_does_not_stall_navdata(udp: socket.socket) -> None:
    backend = RecordingSim()
    clients: list[socket.socket] = []
    flood = {"sent": 0}
    FLOOD = 2400  # noqa: N806 - the issue's ~2100 dumps of 2.5 kB, past any socket buffer

    def attack(runner: FlightRunner, now: float) -> None:
        server = backend._server
        assert server is not None
        if not clients:
            for _ in range(20):
                c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # fills after a dump or two
                c.setblocking(False)  # a blocking connect past the backlog would stall this tick
                c.connect_ex((LOOPBACK, server.ports.control))
                clients.append(c)  # never read
        if flood["sent"] < FLOOD:
            for _ in range(6):
                # seq 1 is the drone's reset rule: the ground station's next command still counts.
                udp.sendto(b"AT*CTRL=1,4,0\r", (LOOPBACK, backend.at_port))
                flood["sent"] += 1

    try:
        report, t_attack = _fly(backend, attack)
    finally:
        for c in clients:
            c.close()
    _assert_flew_through(report, backend.at, t_attack)
    assert flood["sent"] == FLOOD
    assert backend.clients_dropped_slow >= 1  # the clients that never read were dropped


_FD_LIMITED_SERVER = """
import dataclasses, json, os, resource, sys, threading
from groundstation.backends import SimOptions
from sim_backend.server import EmulatorServer
emulator = SimOptions().build_emulator(command_port=0, data_port=0)
server = EmulatorServer(emulator, bind="127.0.0.1", navdata_port=0, at_port=0, control_port=0,
                        mocap_command_port=0, mocap_data_port=0, ftp_port=0)
ports = server.open()
spare = int(sys.argv[1])
limit = len(os.listdir("/proc/self/fd")) + spare
resource.setrlimit(resource.RLIMIT_NOFILE, (limit, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))
print(json.dumps(dataclasses.asdict(ports)), flush=True)
stop = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
server.serve_forever(stop_event=stop)
print(json.dumps({"accept_errors": server.accept_errors, "refused": server.connections_refused,
                  "limit": limit}), flush=True)
"""


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="counts descriptors in /proc/self/fd")
def test_an_fd_limited_emulator_survives_emfile_and_flies() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-c", _FD_LIMITED_SERVER, "6"],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    clients: list[socket.socket] = []
    try:
        assert proc.stdout is not None and proc.stdin is not None
        ports = json.loads(proc.stdout.readline())
        mocap = MocapConfig(
            source="natnet",
            server_ip=LOOPBACK,
            local_ip=LOOPBACK,
            command_port=ports["mocap_command"],
            data_port=ports["mocap_data"],
            transport="unicast",
            rigid_body_id=1,
            axis_convention="y_up",
        )
        backend = RecordingSocketBackend(ports["navdata"], ports["at"], mocap)

        def attack(runner: FlightRunner, now: float) -> None:
            if clients:
                return
            for port in (ports["control"], ports["ftp"]) * 20:
                c = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                c.setblocking(False)
                c.connect_ex((LOOPBACK, port))  # completes in the kernel's backlog
                clients.append(c)

        report, t_attack = _fly(backend, attack)
        assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""  # alive after the flight
        _assert_flew_through(report, backend.at, t_attack)
        out, err = proc.communicate("", timeout=30)
        assert proc.returncode == 0, err
        counters = json.loads(out.strip().splitlines()[-1])
        assert counters["accept_errors"] >= 1, counters  # EMFILE was hit, and survived
    finally:
        for c in clients:
            c.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind((LOOPBACK, 0))
        return int(probe.getsockname()[1])


@pytest.mark.skipif(sys.platform == "win32", reason="Windows cannot bind a multicast address")
def test_the_multicast_data_socket_is_bound_to_the_group_not_every_address() -> None:
    from groundstation.mocap import NatNetClient

    port = _free_udp_port()
    client = NatNetClient(MocapConfig(source="natnet", server_ip=LOOPBACK, data_port=port, rigid_body_id=1))
    client.open()
    try:
        data = client._data  # type: ignore[attr-defined]
        assert data is not None
        assert data.getsockname() == (client.config.multicast_group, port)
        # A unicast datagram to the data port (any host may send one) no longer reaches the socket.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            sender.sendto(b"not for the group", (LOOPBACK, port))
        data.settimeout(0.3)
        with pytest.raises(TimeoutError):
            data.recvfrom(100)
    finally:
        client.close()
