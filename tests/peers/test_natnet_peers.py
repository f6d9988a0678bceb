"""Independent NatNet clients decode the fake Motive's frames: ``natnet`` 0.3.0 and ``motioncapture``
1.1 (libmotioncapture, crazyswarm's). Each peer runs in a subprocess with a timeout (motioncapture
blocks with no timeout of its own); the fake Motive is served from this process, loopback only, on
ephemeral ports so tests can run in parallel."""

from __future__ import annotations

import json
import random
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest

from sim_backend.motive import MotiveConfig, MotiveServer, TruthPose

pytestmark = [pytest.mark.peer, pytest.mark.timeout(60)]

QUAT = (0.0, 0.0, 0.38268343, 0.92387953)  # 45 deg yaw in the world frame
PEER_TIMEOUT_S = 15.0


def _truth(t: float) -> TruthPose:
    return TruthPose(t, 1.5, -0.5, 1.0 + 0.01 * t, *QUAT)


def _motive_y_up(t: float) -> tuple[float, float, float]:
    # What Motive streams (Y-up) for the world pose: (x, z, -y).
    truth = _truth(t)
    return (truth.x, truth.z, -truth.y)


NATNET_PEER = textwrap.dedent(
    """
    import json, sys, time
    from natnet import NatNetClient
    cp, dp, group, multicast = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4] == "1"
    frames = []
    client = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                          multicast_address=group, command_port=cp, data_port=dp,
                          use_multicast=multicast)
    client.on_data_frame_received_event.handlers.append(frames.append)
    client.connect(timeout=5.0)
    if not multicast:
        client.request_modeldef()  # the server streams to a unicast client after its MODELDEF
    deadline = time.monotonic() + 5.0
    while len(frames) < 10 and time.monotonic() < deadline:
        client.update_sync()
        time.sleep(0.01)
    info = client.server_info
    out = {"version": str(info.nat_net_protocol_version), "app": info.application_name, "frames": [
        {"n": f.prefix.frame_number, "t": f.suffix.timestamp,
         "bodies": [{"id": b.id_num, "pos": list(b.pos), "rot": list(b.rot), "valid": b.tracking_valid}
                    for b in f.rigid_bodies]} for f in frames]}
    client.shutdown()
    print("RESULT " + json.dumps(out), flush=True)
    """
)

MOTIONCAPTURE_PEER = textwrap.dedent(
    """
    import sys, json, motioncapture
    mc = motioncapture.connect("optitrack", {"hostname": "127.0.0.1", "port_command": sys.argv[1],
                                             "interface_ip": "127.0.0.1"})
    for _ in range(5):
        mc.waitForNextFrame()
    bodies = {name: {"pos": [float(v) for v in b.position],
                     "rot": [b.rotation.x, b.rotation.y, b.rotation.z, b.rotation.w]}
              for name, b in mc.rigidBodies.items()}
    print("RESULT " + json.dumps(bodies), flush=True)
    """
)


def _serve_peer(server: MotiveServer, script: str, args: list[str], log: Path) -> Any:
    """Run ``script`` in a subprocess while serving; return its RESULT json."""
    start = time.monotonic()
    with log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", script, *args], stdout=out, stderr=subprocess.STDOUT, text=True
        )
        try:
            while proc.poll() is None and time.monotonic() - start < PEER_TIMEOUT_S:
                server.serve_for(0.05, lambda now: _truth(now - start))
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=5)
    text = log.read_text()
    lines = [line for line in text.splitlines() if line.startswith("RESULT ")]
    assert lines, f"peer produced no result (exit {proc.returncode}):\n{text[-3000:]}"
    return json.loads(lines[-1][len("RESULT ") :])


def _server(version: str, delivery: str, group: str) -> MotiveServer:
    return MotiveServer(
        MotiveConfig(
            natnet_version=version,  # type: ignore[arg-type]
            rigid_body_id=7,
            rigid_body_name="ardrone",
            rate_hz=100.0,
            delivery=delivery,  # type: ignore[arg-type]
            multicast_group=group,
            command_port=0,
            data_port=0,
        )
    )


def _group() -> str:
    return f"239.255.{random.randint(43, 250)}.{random.randint(1, 250)}"


@pytest.mark.parametrize("version", ["3.0", "4.1"])
@pytest.mark.parametrize("delivery", ["multicast", "unicast"])
def test_natnet_package_decodes_the_emulated_pose(version: str, delivery: str, tmp_path: Path) -> None:
    pytest.importorskip("natnet")
    group = _group()
    with _server(version, delivery, group) as server:
        result = _serve_peer(
            server,
            NATNET_PEER,
            [
                str(server.config.command_port),
                str(server.config.data_port),
                group,
                "1" if delivery == "multicast" else "0",
            ],
            tmp_path / "natnet.log",
        )
    assert result["app"] == "Motive" and result["version"].startswith(version)
    frames = result["frames"]
    assert len(frames) >= 10
    numbers = [f["n"] for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    for frame in frames:
        (body,) = frame["bodies"]
        assert body["id"] == 7 and body["valid"] is True
        assert body["pos"] == pytest.approx(_motive_y_up(frame["t"]), abs=1e-5)
        assert body["rot"] == pytest.approx([QUAT[0], QUAT[2], -QUAT[1], QUAT[3]], abs=1e-6)


@pytest.mark.parametrize("version", ["3.0", "4.1"])
def test_motioncapture_decodes_the_emulated_pose_over_multicast(version: str, tmp_path: Path) -> None:
    pytest.importorskip("motioncapture")
    group = _group()
    with _server(version, "multicast", group) as server:
        result = _serve_peer(
            server, MOTIONCAPTURE_PEER, [str(server.config.command_port)], tmp_path / "motioncapture.log"
        )
    assert set(result) == {"ardrone"}  # the name came from our MODELDEF
    body = result["ardrone"]
    x, y, z = body["pos"]
    # No timestamp is exposed: x and z are constant, the height y climbs 1 cm/s from 1.0 m.
    assert x == pytest.approx(1.5, abs=1e-6) and z == pytest.approx(0.5, abs=1e-6)
    assert 1.0 <= y <= 1.0 + 0.01 * PEER_TIMEOUT_S
    assert body["rot"] == pytest.approx([QUAT[0], QUAT[2], -QUAT[1], QUAT[3]], abs=1e-6)
