"""The real-time loop's wait: whole milliseconds on the selector, the rest slept off.

epoll rounds a timeout up to whole milliseconds, so trusting it makes 200 Hz navdata periods
4.5/5.5 ms. These tests check what the loop asks of the selector and of ``time.sleep`` on a
simulated clock (a wait advances it by its timeout), not how long anything took.
"""

from __future__ import annotations

import selectors
import socket
from collections.abc import Iterator

import pytest

import sim_backend.server as server_mod
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.server import EmulatorServer

NOW = 100.0
CLOCK = [NOW]  # the simulated clock, reset per test


class RecordingSelector(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
    """The real selector, polled without blocking; a timeout with nothing ready advances the
    simulated clock by the timeout (plus the 50 us an epoll wake-up typically overshoots)."""

    def __init__(self) -> None:
        super().__init__()
        self.timeouts: list[float | None] = []

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        self.timeouts.append(timeout)
        ready: list[tuple[selectors.SelectorKey, int]] = super().select(0)
        if not ready and timeout:
            CLOCK[0] += timeout + 50e-6
        return ready


@pytest.fixture
def server(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[EmulatorServer, list[float]]]:
    monkeypatch.setattr(server_mod.selectors, "DefaultSelector", RecordingSelector)
    slept: list[float] = []
    monkeypatch.setattr(server_mod.time, "sleep", slept.append)
    CLOCK[0] = NOW
    srv = EmulatorServer(
        Emulator(EmulatorConfig()),
        navdata_port=0,
        at_port=0,
        control_port=0,
        video=False,
        ftp=False,
        clock=lambda: CLOCK[0],
    )
    srv.open()
    try:
        yield srv, slept
    finally:
        srv.close()


def _due_in(srv: EmulatorServer, monkeypatch: pytest.MonkeyPatch, seconds: float) -> None:
    due = CLOCK[0] + seconds
    monkeypatch.setattr(srv.emulator, "get_timer", lambda: due)


@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("due_s", "coarse_s", "rest_s"),
    # rest = due - coarse - the 50 us overshoot (none when the selector was not asked to wait)
    [(0.0043, 0.004, 0.00025), (0.0007, 0.0, 0.0007), (0.005, 0.005, 0.0), (0.0, 0.0, 0.0)],
)
def test_selector_gets_whole_milliseconds_and_the_rest_is_slept(
    server: tuple[EmulatorServer, list[float]],
    monkeypatch: pytest.MonkeyPatch,
    due_s: float,
    coarse_s: float,
    rest_s: float,
) -> None:
    srv, slept = server
    _due_in(srv, monkeypatch, due_s)
    srv.poll(0.05)
    sel = srv._sel
    assert isinstance(sel, RecordingSelector)
    timeout = sel.timeouts[-1]
    assert timeout is not None and timeout == pytest.approx(coarse_s, abs=1e-12)
    assert round(timeout * 1000) == pytest.approx(timeout * 1000, abs=1e-9)  # whole ms
    if rest_s:
        assert slept == [pytest.approx(rest_s, abs=1e-9)]
    else:
        assert slept == []


@pytest.mark.timeout(60)
def test_no_sleep_when_the_wait_is_capped_below_the_deadline(
    server: tuple[EmulatorServer, list[float]], monkeypatch: pytest.MonkeyPatch
) -> None:
    srv, slept = server
    _due_in(srv, monkeypatch, 10.0)  # nothing due for 10 s: an idle wake, not a deadline
    srv.poll(0.0505)
    sel = srv._sel
    assert isinstance(sel, RecordingSelector)
    assert sel.timeouts[-1] == pytest.approx(0.05) and slept == []


@pytest.mark.timeout(60)
def test_input_ready_skips_the_sleep(
    server: tuple[EmulatorServer, list[float]], monkeypatch: pytest.MonkeyPatch
) -> None:
    srv, slept = server
    _due_in(srv, monkeypatch, 0.0043)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.sendto(b"AT*COMWDG=1\r", ("127.0.0.1", srv.ports.at))
        sel = srv._sel
        assert sel is not None
        for _ in range(200):  # bounded: the datagram is on loopback, ready almost at once
            if selectors.DefaultSelector.select(sel, 0.01):  # type: ignore[arg-type]
                break
        srv.poll(0.05)
    assert slept == []  # the loop handles the input and comes back, it does not sleep past it
