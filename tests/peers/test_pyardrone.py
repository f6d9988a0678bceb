"""pyardrone 0.6.1 flies the emulator; its strict parser must accept every packet we send."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest

from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.server import EmulatorServer

pytestmark = pytest.mark.peer
pyardrone = pytest.importorskip("pyardrone")
from pyardrone import at  # noqa: E402

LANDED, FLYING, HOVERING, TAKEOFF, LANDING = 2, 3, 4, 6, 8


class Drone(pyardrone.HelperMixin, pyardrone.ARDroneBase):  # type: ignore[misc,name-defined]
    """pyardrone's client without its video mixin (the emulator serves no video here)."""


@pytest.fixture
def server(serve_emulator: Callable[..., EmulatorServer]) -> EmulatorServer:
    return serve_emulator(Emulator(EmulatorConfig(model="simplified", seed=2)))


# The waits end as soon as the state is reached; their bounds are sized for a loaded machine (a
# landing seen within 10 s failed once in CI while a wheel build ran beside the suite).
def _wait(cond: Callable[[], bool], timeout: float, every: Callable[[], None] | None = None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if every is not None:
            every()
        if cond():
            return True
        time.sleep(0.03)
    return False


def test_pyardrone_takes_off_flies_hovers_and_lands(server: EmulatorServer) -> None:
    ports = server.ports
    drone = Drone(host="127.0.0.1", at_port=ports.at, navdata_port=ports.navdata)
    seen: list[int] = []
    vx: list[float] = []

    def major() -> int:
        return int(drone.navdata.demo.ctrl_state) >> 16 if hasattr(drone.navdata, "demo") else -1

    def watch() -> None:
        m = major()
        if m >= 0 and (not seen or seen[-1] != m):
            seen.append(m)
        if m == FLYING:
            vx.append(float(drone.navdata.demo.vx))

    try:
        assert drone.navdata_ready.wait(5), "no navdata accepted by pyardrone"
        drone.send(at.CONFIG("general:navdata_demo", "TRUE"))
        assert _wait(lambda: major() == LANDED, 5, watch)
        drone.takeoff()
        assert _wait(lambda: major() == HOVERING, 30, watch)
        assert drone.state.fly_mask
        assert drone.navdata.demo.altitude > 800  # mm
        assert not _wait(lambda: False, 2.0, lambda: (drone.move(forward=0.3), watch()))
        assert vx and max(vx) > 300  # mm/s
        drone.hover()
        assert _wait(lambda: major() == HOVERING, 10, watch)
        drone.land()
        assert _wait(lambda: major() == LANDED, 30, watch)
        assert not drone.state.fly_mask
    finally:
        drone.close()
    assert seen[0] == LANDED and seen[-1] == LANDED
    for state in (TAKEOFF, HOVERING, FLYING, LANDING):
        assert state in seen
    assert server.emulator.firmware.counters.dropped_seq == 0
