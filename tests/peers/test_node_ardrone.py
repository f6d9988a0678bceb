"""node-ar-drone (npm ``ar-drone`` 0.3.3) flies the emulator: its events and navdata show the flight."""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.server import EmulatorServer

pytestmark = pytest.mark.peer

HERE = Path(__file__).resolve().parent
MODULES = HERE.parent.parent / ".peers" / "node" / "node_modules"


@pytest.fixture
def server(serve_emulator: Callable[..., EmulatorServer]) -> EmulatorServer:
    return serve_emulator(Emulator(EmulatorConfig(model="physical", seed=1)))


def test_node_ar_drone_takes_off_flies_hovers_and_lands(server: EmulatorServer) -> None:
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node.js is not installed")
    if not (MODULES / "ar-drone" / "package.json").exists():
        pytest.skip(f"ar-drone is not installed: npm install --prefix {MODULES.parent} ar-drone@0.3.3")
    ports = server.ports
    proc = subprocess.run(
        [node, str(HERE / "node_fly.js"), str(ports.navdata), str(ports.at)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    lines = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    events = [x["event"] for x in lines if "event" in x]
    assert events[0] in ("landed", "takeoff")
    assert events.index("hovering") < events.index("takeoff-callback") < events.index("flying")
    assert events.index("flying") < events.index("landing") < len(events) - 1 and events[-1] == "landed"
    samples = [x["navdata"] for x in lines if "navdata" in x]
    states = []
    for s in samples:
        if not states or states[-1] != s["state"]:
            states.append(s["state"])
    assert states[0] == "CTRL_LANDED" and states[-1] == "CTRL_LANDED"
    for name in ("CTRL_TRANS_TAKEOFF", "CTRL_HOVERING", "CTRL_FLYING", "CTRL_TRANS_LANDING"):
        assert name in states
    assert max(s["altitude"] for s in samples) > 0.8
    flying = [s for s in samples if s["state"] == "CTRL_FLYING"]
    assert max(s["vx"] for s in flying) > 300  # mm/s forward: front(0.3) tilts nose down
    assert all(not s["emergency"] for s in samples)
    assert any(x.get("done") for x in lines)
