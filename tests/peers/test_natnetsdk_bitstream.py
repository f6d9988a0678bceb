"""NaturalPoint's own sample client (PyPI ``natnetsdk`` 4.1.1, the SDK's NatNetClient.py) switches
the fake Motive's 4.1 unicast stream to NatNet 3.0 with ``Bitstream,3.0`` and then decodes every
frame with the 3.0 layout. Before the fake honoured the switch per client it kept sending 4.1 and
this client decoded 0 rigid bodies with timestamp 0. The client runs in a subprocess with a
timeout (its ``shutdown()`` hangs); the fake Motive is served from this process on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from sim_backend.motive import MotiveConfig, MotiveServer, TruthPose

pytestmark = [pytest.mark.peer, pytest.mark.timeout(90)]

PEER = textwrap.dedent(
    """
    import json, os, sys, time
    from natnetsdk.NatNetClient import NatNetClient
    client = NatNetClient()
    client.set_client_address("127.0.0.1")
    client.set_server_address("127.0.0.1")
    client.set_use_multicast(False)
    client.command_port = int(sys.argv[1])
    frames, bodies = [], []
    client.new_frame_listener = lambda d: frames.append((d["rigid_body_count"], d["timestamp"]))
    client.rigid_body_listener = lambda i, pos, rot: bodies.append((i, list(pos)))
    client.run()
    time.sleep(1.0)  # SERVERINFO
    switched = client.set_nat_net_version(3, 0) if sys.argv[2] == "3.0" else None
    server = ("127.0.0.1", client.command_port)
    client.send_request(client.command_socket, client.NAT_REQUEST_MODELDEF, "", server)
    time.sleep(1.5)
    start = len(frames)
    time.sleep(1.0)
    print("RESULT " + json.dumps({"frames": frames[start:], "bodies": bodies[-3:], "switched": switched,
                                  "version": client.get_nat_net_requested_version()}), flush=True)
    os._exit(0)
    """
)


def _run(version: str, log: Path) -> dict[str, object]:
    pytest.importorskip("natnetsdk")
    config = MotiveConfig(natnet_version="4.1", delivery="unicast", command_port=0, data_port=0)
    start = time.monotonic()
    with MotiveServer(config) as server, log.open("w") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", PEER, str(server.config.command_port), version],
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            while proc.poll() is None and time.monotonic() - start < 30.0:
                server.serve_for(0.05, lambda now: TruthPose(now - start + 1.0, 1.5, -0.5, 1.0))
        finally:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=5)
    lines = [line for line in log.read_text().splitlines() if line.startswith("RESULT ")]
    assert lines, f"natnetsdk produced no result:\n{log.read_text()[-3000:]}"
    result: dict[str, object] = json.loads(lines[-1][len("RESULT ") :])
    return result


def test_official_client_switched_to_3_0_decodes_every_frame(tmp_path: Path) -> None:
    result = _run("3.0", tmp_path / "natnetsdk.log")
    switched = result["switched"]  # bytes sent (the sample's return code); -1 if it could not switch
    assert isinstance(switched, int) and switched > 0 and result["version"] == [3, 0, 0, 0]
    frames = result["frames"]
    assert isinstance(frames, list) and len(frames) > 20
    assert all(count == 1 and timestamp > 0 for count, timestamp in frames)
    bodies = result["bodies"]
    assert isinstance(bodies, list) and bodies
    body_id, position = bodies[-1]
    assert body_id == 1 and position == pytest.approx([1.5, 1.0, 0.5], abs=1e-5)  # Y-up stream


def test_official_client_without_a_switch_reads_4_1(tmp_path: Path) -> None:
    result = _run("none", tmp_path / "natnetsdk.log")
    assert result["version"] == [4, 1, 0, 0]
    frames = result["frames"]
    assert isinstance(frames, list) and len(frames) > 20
    assert all(count == 1 and timestamp > 0 for count, timestamp in frames)
