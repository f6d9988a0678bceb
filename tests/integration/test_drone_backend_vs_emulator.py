"""The ``drone`` backend (the one that flies real hardware) against ``groundstation emulate`` run as a
separate process on 127.0.0.1: the closest this machine gets to a hardware-in-the-loop flight, with
nothing shared between the two processes but loopback UDP.

Both sides take the same probed ``--port-offset``, so the test never depends on the standard ports
being free (another emulator, or another test run, may hold them)."""

from __future__ import annotations

import json
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
# The checkout under test first, whatever the folder the processes run in.
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
PORTS_UDP = (5554, 5556, 1510, 1511)  # navdata, AT, NatNet command and data
PORTS_TCP = (5559,)  # control


def _free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as sock:
        try:
            sock.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _offset_free(offset: int) -> bool:
    return all(_free(p + offset, socket.SOCK_DGRAM) for p in PORTS_UDP) and all(
        _free(p + offset, socket.SOCK_STREAM) for p in PORTS_TCP
    )


def probe_port_offset() -> int:
    """An offset whose ports are all free now, away from the ephemeral range (32768+ on Linux)."""
    rng = random.Random()  # unseeded on purpose: two concurrent runs should not pick the same one
    for _ in range(200):
        offset = rng.randrange(1000, 20000)
        if _offset_free(offset):
            return offset
    raise AssertionError("no free port offset found in 200 tries")


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_drone_backend_flies_a_separate_emulator_process(tmp_path: Path) -> None:
    offset = probe_port_offset()
    mission = (shipped_file("missions", "line_short")).read_text(encoding="utf-8")
    # No mocap section: the defaults of a lab with Motive (NatNet multicast 239.255.42.99, body
    # "ardrone", Y-up), which is also what `groundstation emulate --mocap natnet` serves.
    mission_path = tmp_path / "line_drone.yaml"
    mission_path.write_text(mission, encoding="utf-8")
    model = shipped_file("models", "paper_fig6")
    emulator = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "groundstation",
            "emulate",
            "--model",
            "simplified",
            "--model-file",
            str(model),
            "--mocap",
            "natnet",
            "--no-video",
            "--no-ftp",
            "--port-offset",
            str(offset),
            "--duration",
            "120",
        ],
        cwd=tmp_path,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 60.0
        # The emulator holds its UDP ports exclusively: once a bind fails, it is serving.
        while _free(5554 + offset, socket.SOCK_DGRAM) and time.monotonic() < deadline:
            assert emulator.poll() is None, emulator.communicate()[1]
            time.sleep(0.05)
        report_path = tmp_path / "r.json"
        fly = subprocess.run(
            [
                sys.executable,
                "-m",
                "groundstation",
                "fly",
                str(mission_path),
                "--backend",
                "drone",
                "--drone-ip",
                "127.0.0.1",
                "--port-offset",
                str(offset),
                "--report",
                str(report_path),
                "--no-log",
                "--no-keys",
                "--quiet",
            ],
            cwd=tmp_path,
            env=ENV,
            capture_output=True,
            text=True,
            timeout=150,
        )
        assert fly.returncode == 0, fly.stderr
        report = json.loads(report_path.read_text())
        assert report["backend"] == "drone" and report["completed"] is True
        assert report["link"]["navdata_received"] > 100 and report["mocap"]["poses"] > 500
        options = report["provenance"]["options"]
        assert (options["navdata_port"], options["at_port"]) == (5554 + offset, 5556 + offset)
    finally:
        emulator.terminate()
        try:
            emulator.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emulator.kill()
            emulator.wait(timeout=10)
