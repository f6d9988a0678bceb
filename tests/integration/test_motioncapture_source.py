"""``mocap: source: motioncapture`` (libmotioncapture, crazyswarm2's library) and ``source: qtm``
(qtm-rt) as the flight's mocap input.

The mission's pose comes from the real ``motioncapture`` wheel (its own NatNet client, ``system:
optitrack``) reading the fake Motive of a separate ``groundstation emulate --mocap natnet`` process;
navdata and AT go to the same process over loopback UDP. The same mission also flies with
``source: qtm`` against ``groundstation emulate --mocap qtm`` (the fake QTM, ``sim_backend.qtm``).
Free ports everywhere (a port offset for the drone, ephemeral NatNet/QTM ports, a random multicast
group), so runs can share the machine.
"""

from __future__ import annotations

import contextlib
import dataclasses
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from groundstation.backends import _SocketBackend
from groundstation.commands.fly import load_design_model, load_profile
from groundstation.mission import load_mission
from groundstation.mocap import MocapConfig
from groundstation.mocap_sources import MotionCaptureSource, libmotioncapture_config
from groundstation.runner import FlightRunner
from sim_backend.motive import MotiveConfig, MotiveServer, TruthPose
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def _free_offset(rng: random.Random) -> int:
    for _ in range(50):
        offset = rng.randrange(1000, 20000, 10)
        tcp_ok = True
        for port in (5559 + offset,):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", port))
                except OSError:
                    tcp_ok = False
        if tcp_ok and _udp_free(5554 + offset) and _udp_free(5556 + offset):
            return offset
    pytest.skip("no free port offset for the emulated drone")


def _group(rng: random.Random) -> str:
    return f"239.255.{rng.randrange(100, 250)}.{rng.randrange(1, 250)}"


def test_config_maps_to_libmotioncapture_options() -> None:
    cfg = MocapConfig(source="motioncapture", system="optitrack", host="mocap.lab", command_port=1600)
    assert libmotioncapture_config(cfg) == (
        "optitrack",
        {"hostname": "mocap.lab", "port_command": "1600", "interface_ip": "127.0.0.1"},
    )
    assert libmotioncapture_config(MocapConfig(source="motioncapture", system="vicon", host="10.0.0.5")) == (
        "vicon",
        {"hostname": "10.0.0.5"},
    )
    with pytest.raises(ValueError, match="system"):
        MocapConfig(source="motioncapture")


@pytest.mark.timeout(60)
def test_worker_stamps_frames_at_receipt_and_dies_on_close() -> None:
    pytest.importorskip("motioncapture")
    rng = random.Random()
    config = MotiveConfig(command_port=0, data_port=_free_udp_port(), multicast_group=_group(rng))
    with MotiveServer(config) as server:
        source = MotionCaptureSource(
            MocapConfig(source="motioncapture", system="optitrack", command_port=server.config.command_port)
        )
        source.open()
        try:
            poses = []
            deadline = time.monotonic() + 20.0
            while len(poses) < 50 and time.monotonic() < deadline:
                server.serve_for(0.02, lambda now: TruthPose(now, 1.25, -0.5, 0.75))
                now = time.monotonic()
                got = source.poll(now)
                for pose in got:
                    # Stamped in the worker when the frame arrived: never in the future, and recent.
                    assert pose.t_rx <= now + 1e-6
                    assert now - pose.t_rx < 5.0  # generous: the machine is loaded
                poses.extend(got)
            assert len(poses) >= 50, source.counters
            last = poses[-1]
            # Motive's Y-up stream converted back to the world frame (axis_convention y_up).
            assert (last.x_m, last.y_m, last.z_m) == pytest.approx((1.25, -0.5, 0.75), abs=1e-6)
            assert last.valid and last.source_time_s is None  # libmotioncapture has no timestamp
            stamps = [p.t_rx for p in poses]
            assert stamps == sorted(stamps)
            proc = source._proc
            assert proc is not None and proc.poll() is None
        finally:
            source.close()
        assert proc.poll() is not None  # killed even though it was blocked waiting for a frame


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_mission_flies_with_motioncapture_optitrack_against_emulate(tmp_path: Path) -> None:
    pytest.importorskip("motioncapture")
    rng = random.Random()
    offset = _free_offset(rng)
    command_port, data_port = _free_udp_port(), _free_udp_port()
    group = _group(rng)
    emulate = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "emulate",
            "--model",
            "simplified",
            "--model-file",
            str(shipped_file("models", "paper_fig6")),
            "--mocap",
            "natnet",
            "--mocap-multicast-group",
            group,
            "--port-offset",
            str(offset),
            "--mocap-command-port",
            str(command_port),
            "--mocap-data-port",
            str(data_port),
            "--no-video",
            "--no-ftp",
            "--duration",
            "150",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 15.0
        while _udp_free(command_port) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _udp_free(command_port), "emulate did not bind its NatNet command port"
        mission = load_mission(shipped_file("missions", "line_short"))
        mocap = MocapConfig(
            source="motioncapture",
            system="optitrack",
            host="127.0.0.1",
            local_ip="127.0.0.1",
            command_port=command_port,
            rigid_body_name="ardrone",
            axis_convention="y_up",
        )
        mission = dataclasses.replace(mission, mocap=mocap)
        backend = _SocketBackend("127.0.0.1", 5554 + offset, 5556 + offset, mission.mocap)
        profile = load_profile(mission.controller_path())
        report = FlightRunner(mission, profile, load_design_model(mission), backend).run()
        assert report["completed"] is True, report.get("failsafe")
        assert report["waypoints_reached"] == report["waypoints_total"]
        assert report["mocap"]["poses"] > 300 and report["mocap"]["invalid"] == 0
    finally:
        emulate.terminate()
        try:
            emulate.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emulate.kill()
            emulate.wait(timeout=5)


def _free_tcp_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_mission_flies_with_qtm_against_emulate_mocap_qtm() -> None:
    pytest.importorskip("qtm_rt")
    rng = random.Random()
    offset = _free_offset(rng)
    qtm_port = _free_tcp_port()
    emulate = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "emulate",
            "--model",
            "simplified",
            "--model-file",
            str(shipped_file("models", "paper_fig6")),
            "--mocap",
            "qtm",
            "--qtm-port",
            str(qtm_port),
            "--port-offset",
            str(offset),
            "--no-video",
            "--no-ftp",
            "--duration",
            "150",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            with socket.socket() as probe:
                if probe.connect_ex(("127.0.0.1", qtm_port)) == 0:
                    break
            time.sleep(0.1)
        mission = load_mission(shipped_file("missions", "line_short"))
        mocap = MocapConfig(
            source="qtm",
            host="127.0.0.1",
            command_port=qtm_port,
            rigid_body_name="ardrone",
            axis_convention="z_up",
        )
        mission = dataclasses.replace(mission, mocap=mocap)
        backend = _SocketBackend("127.0.0.1", 5554 + offset, 5556 + offset, mission.mocap)
        profile = load_profile(mission.controller_path())
        report = FlightRunner(mission, profile, load_design_model(mission), backend).run()
        assert report["completed"] is True, report.get("failsafe")
        assert report["waypoints_reached"] == report["waypoints_total"]
        assert report["mocap"]["poses"] > 300 and report["mocap"]["invalid"] == 0
    finally:
        emulate.terminate()
        try:
            emulate.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emulate.kill()
            emulate.wait(timeout=5)


PARENT = """
import sys, time
from groundstation.mocap import MocapConfig
from groundstation.mocap_sources import MotionCaptureSource
config = MocapConfig(source="motioncapture", system="optitrack", command_port=int(sys.argv[1]))
source = MotionCaptureSource(config)
source.open()
print(source._proc.pid, flush=True)
time.sleep(60)
"""


@pytest.mark.timeout(60)
def test_worker_dies_with_a_killed_ground_station() -> None:
    pytest.importorskip("motioncapture")
    import os
    import signal

    port = _free_udp_port()  # nothing answers there: the worker blocks in libmotioncapture for good
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, str(port)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    worker = -1
    try:
        assert parent.stdout is not None
        worker = int(parent.stdout.readline())
        time.sleep(1.0)  # let it get into the blocking call
        os.kill(parent.pid, signal.SIGKILL)  # no close(), no finally: only the death signal is left
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        alive = True
        while alive and time.monotonic() < deadline:
            try:
                os.kill(worker, 0)
                with open(f"/proc/{worker}/stat") as stat:
                    alive = stat.read().split()[2] != "Z"  # a zombie has already exited
            except (ProcessLookupError, FileNotFoundError):
                alive = False
            time.sleep(0.05)
        assert not alive, "the libmotioncapture worker outlived the ground station"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=5)
        if worker > 0:
            with contextlib.suppress(ProcessLookupError):
                os.kill(worker, signal.SIGKILL)
