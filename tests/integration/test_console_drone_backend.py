"""``groundstation console --backend drone --port-offset N`` flown by hand over the HTTP API against
a separate ``groundstation emulate --port-offset N`` process on 127.0.0.1 (real UDP sockets both
ways, NatNet mocap by multicast on loopback as a lab's Motive sends it)."""

from __future__ import annotations

import json
import os
import random
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from ardrone_proto.constants import AT_PORT, NAVDATA_PORT
from groundstation.flightlog import read_flight_log_info

ROOT = Path(__file__).resolve().parents[2]
NATNET_COMMAND_PORT = 1510


def _free(offset: int) -> bool:
    for port in (NAVDATA_PORT, AT_PORT, 5559, NATNET_COMMAND_PORT):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", port + offset))
            except OSError:
                return False
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", 5559 + offset))
        except OSError:
            return False
    return True


def _offset() -> int:
    rng = random.Random(os.getpid())
    for _ in range(50):
        offset = rng.randrange(20000, 40000)
        if _free(offset):
            return offset
    pytest.skip("no free block of loopback ports for the emulator")


def _spawn(argv: list[str]) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, "-m", "groundstation", *argv],
        cwd=ROOT,
        env=env,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _call(url: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            result: dict[str, Any] = json.load(response)
    except urllib.error.HTTPError as exc:
        result = {"status": exc.code, **json.load(exc)}
    return result


def _wait(what: str, check: Callable[[], Any], timeout_s: float) -> Any:
    deadline = time.monotonic() + timeout_s
    last: Any = None
    while time.monotonic() < deadline:
        last = check()
        if last:
            return last
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


@pytest.mark.timeout(240)
def test_manual_flight_on_the_drone_backend_with_a_port_offset(tmp_path: Path) -> None:
    # The console's flight log is written off the tick (a queue and a thread) and compressed as asked.
    log_path = tmp_path / "console.mcap"
    offset = _offset()
    emulator = _spawn(
        [
            "emulate",
            "--port-offset",
            str(offset),
            "--mocap",
            "natnet",
            "--no-video",
            "--no-ftp",
            "--duration",
            "180",
        ]
    )
    console = None
    try:
        _wait("the emulator's ports", lambda: not _free(offset) or emulator.poll() is not None, 30)
        assert emulator.poll() is None, emulator.stderr.read() if emulator.stderr else ""
        console = _spawn(
            [
                "console",
                "--backend",
                "drone",
                "--drone-ip",
                "127.0.0.1",
                "--port-offset",
                str(offset),
                "--console-port",
                "0",
                "--no-keys",
                "--log",
                str(log_path),
                "--log-compression",
                "zstd",
            ]
        )
        lines: list[str] = []
        assert console.stderr is not None
        stderr = console.stderr
        threading.Thread(target=lambda: lines.extend(stderr), daemon=True).start()
        url = _wait(
            "the console URL",
            lambda: next(
                (m.group(1) for ln in lines if (m := re.search(r"console: (http://\S+)", ln))), None
            ),
            60,
        )
        state = lambda: _call(url + "api/state")  # noqa: E731
        _wait("waiting for take-off", lambda: state()["operator"].get("waiting_for_takeoff"), 60)
        assert _call(url + "api/command", {"action": "takeoff", "client": "t"})["accepted"] is True
        _wait("airborne", lambda: state()["phase"] == "mission", 60)
        start = state()["position_m"]
        end = time.monotonic() + 1.5
        while time.monotonic() < end:  # W held: 20 Hz stick refreshes, forward
            _call(url + "api/command", {"action": "manual", "pitch": -0.5, "client": "t"})
            time.sleep(0.05)
        moved = state()
        assert moved["position_m"][0] > start[0] + 0.15, (start, moved["position_m"])
        _wait("the dead-man", lambda: state()["operator"]["deadman"], 10)
        assert _call(url + "api/command", {"action": "land", "client": "t"})["accepted"] is True
        out, _ = console.communicate(timeout=60)
        assert console.returncode == 0, "".join(lines)
        summary = json.loads(out.strip().splitlines()[-1])
        assert summary["failsafe"]["reasons"] == ["operator: land"]
        with log_path.open("rb") as stream:
            assert {c.compression for c in make_reader(stream).get_summary().chunk_indexes} == {"zstd"}
        info = read_flight_log_info(log_path)
        assert info.complete and "/tick" in info.channels
    finally:
        for proc in (console, emulator):
            if proc is not None and proc.poll() is None:
                proc.kill()
            if proc is not None:
                proc.wait(10)
