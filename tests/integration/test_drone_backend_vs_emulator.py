"""The ``drone`` backend (the one that flies real hardware) against ``groundstation emulate`` run as a
separate process on the standard AR.Drone ports of 127.0.0.1: the closest this machine gets to a
hardware-in-the-loop flight, with nothing shared between the two processes but loopback UDP."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
PORTS_UDP = (5554, 5556, 1510)  # 1511 is shared (SO_REUSEADDR) by multicast receivers


def _ports_free() -> bool:
    for port in PORTS_UDP:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


@pytest.mark.slow
def test_drone_backend_flies_a_separate_emulator_process(tmp_path: Path) -> None:
    if not _ports_free():
        pytest.skip("the standard AR.Drone/NatNet ports of 127.0.0.1 are in use")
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
            "--duration",
            "60",
        ],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 10.0
        while _ports_free() and time.monotonic() < deadline:  # wait until the emulator has bound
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
                "--report",
                str(report_path),
                "--no-log",
                "--no-keys",
                "--quiet",
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=90,
        )
        assert fly.returncode == 0, fly.stderr
        report = json.loads(report_path.read_text())
        assert report["backend"] == "drone" and report["completed"] is True
        assert report["link"]["navdata_received"] > 100 and report["mocap"]["poses"] > 500
    finally:
        emulator.terminate()
        emulator.wait(timeout=10)
