"""The real-time loop's wait: whole milliseconds on the selector, then sleep, then a short spin,
to an absolute deadline.

epoll rounds a timeout up to whole milliseconds, so the selector may only wait the whole
milliseconds that end ``spin_s`` before the deadline; the rest is slept off and spun. These tests
check what the loop asks of the selector and of its sleep on a simulated clock (every read of it
advances it by 1 us, a wait by its timeout plus an overshoot), never how long anything took.
"""

from __future__ import annotations

import os
import random
import selectors
import socket
from collections.abc import Callable, Iterator

import pytest

import sim_backend.pacing as pacing
import sim_backend.server as server_mod
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.pacing import SPIN_S, finish_wait, select_timeout
from sim_backend.server import EmulatorServer

NOW = 100.0
TICK = 1e-6  # what one read of the simulated clock costs
OVERSHOOT = 50e-6  # what an epoll or nanosleep wake-up typically overshoots


class FakeTime:
    """The simulated clock, its sleep, and a selector overshoot that tests may vary."""

    def __init__(self) -> None:
        self.t = NOW
        self.slept: list[float] = []
        self.select_overshoot: Callable[[], float] = lambda: OVERSHOOT

    def clock(self) -> float:
        self.t += TICK
        return self.t

    def sleep(self, seconds: float) -> None:
        self.slept.append(seconds)
        self.t += seconds + OVERSHOOT


FAKE = FakeTime()


class RecordingSelector(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
    """The real selector, polled without blocking; a timeout with nothing ready advances the
    simulated clock by the timeout plus the overshoot."""

    def __init__(self) -> None:
        super().__init__()
        self.timeouts: list[float | None] = []

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        self.timeouts.append(timeout)
        ready: list[tuple[selectors.SelectorKey, int]] = super().select(0)
        if not ready and timeout:
            FAKE.t += timeout + FAKE.select_overshoot()
        return ready


@pytest.fixture
def server(monkeypatch: pytest.MonkeyPatch) -> Iterator[EmulatorServer]:
    global FAKE
    FAKE = FakeTime()
    monkeypatch.setattr(server_mod.selectors, "DefaultSelector", RecordingSelector)
    srv = EmulatorServer(
        Emulator(EmulatorConfig()),
        navdata_port=0,
        at_port=0,
        control_port=0,
        video=False,
        ftp=False,
        clock=FAKE.clock,
        sleep=FAKE.sleep,
        spin_s=SPIN_S,  # the optional spin (EmulatorServer(spin_s=...)); the default has none
    )
    srv.open()
    try:
        yield srv
    finally:
        srv.close()


def _due_in(srv: EmulatorServer, monkeypatch: pytest.MonkeyPatch, seconds: float) -> float:
    due = FAKE.t + seconds
    monkeypatch.setattr(srv.emulator, "get_timer", lambda: due)
    return due


@pytest.mark.parametrize(
    ("wait_s", "spin_s", "expected"),
    [(0.0043, 0.0005, 0.003), (0.005, 0.0005, 0.004), (0.0055, 0.0005, 0.005), (0.0012, 0.0005, 0.0)],
)
def test_select_timeout_is_whole_milliseconds_short_of_the_spin(
    wait_s: float, spin_s: float, expected: float
) -> None:
    assert select_timeout(wait_s, spin_s) == pytest.approx(expected, abs=1e-12)
    assert select_timeout(wait_s, 0.0) == pytest.approx(int(wait_s * 1000 + 1e-6) / 1000, abs=1e-12)


def test_finish_wait_sleeps_to_the_spin_then_spins_to_the_deadline() -> None:
    fake = FakeTime()
    deadline = fake.t + 0.002
    end = finish_wait(deadline, fake.clock, fake.sleep, 0.0005)
    assert fake.slept == [pytest.approx(0.0015, abs=2e-6)]
    assert deadline <= end < deadline + 2 * TICK  # spun up to the deadline, not past it
    late = fake.t + 0.0001  # already inside the spin window: no sleep at all
    fake.slept.clear()
    assert late <= finish_wait(late, fake.clock, fake.sleep, 0.0005) < late + 2 * TICK
    assert fake.slept == []


@pytest.mark.timeout(60)
@pytest.mark.parametrize("due_s", [0.0043, 0.0007, 0.005, 0.0])
def test_poll_selects_whole_milliseconds_then_reaches_the_deadline(
    server: EmulatorServer, monkeypatch: pytest.MonkeyPatch, due_s: float
) -> None:
    due = _due_in(server, monkeypatch, due_s)
    server.poll(0.05)
    sel = server._sel
    assert isinstance(sel, RecordingSelector)
    timeout = sel.timeouts[-1]
    assert timeout == pytest.approx(select_timeout(due_s, SPIN_S), abs=1e-12)
    assert timeout is not None and round(timeout * 1000) == pytest.approx(timeout * 1000, abs=1e-9)
    assert FAKE.t >= due  # the loop did not return before the deadline
    assert FAKE.t < max(due, NOW) + OVERSHOOT + 100 * TICK  # nor long after (no whole-ms rounding)


@pytest.mark.timeout(60)
def test_no_sleep_when_the_wait_is_capped_below_the_deadline(
    server: EmulatorServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    _due_in(server, monkeypatch, 10.0)  # nothing due for 10 s: an idle wake, not a deadline
    server.poll(0.0505)
    sel = server._sel
    assert isinstance(sel, RecordingSelector)
    assert sel.timeouts[-1] == pytest.approx(0.05) and FAKE.slept == []


@pytest.mark.timeout(60)
def test_input_ready_skips_the_sleep(server: EmulatorServer, monkeypatch: pytest.MonkeyPatch) -> None:
    _due_in(server, monkeypatch, 0.0043)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.sendto(b"AT*COMWDG=1\r", ("127.0.0.1", server.ports.at))
        sel = server._sel
        assert sel is not None
        for _ in range(200):  # bounded: the datagram is on loopback, ready almost at once
            if selectors.DefaultSelector.select(sel, 0.01):  # type: ignore[arg-type]
                break
        server.poll(0.05)
    assert FAKE.slept == []  # the loop handles the input and comes back, it does not sleep past it
    assert server.received == 1


@pytest.mark.timeout(120)
def test_navdata_keeps_absolute_deadlines_through_late_wakeups(server: EmulatorServer) -> None:
    """Wake-ups that overshoot (randomly, and one by 12 ms) delay a packet, never the ones after
    it: packet k leaves at epoch + k * 5 ms plus at most the spin's clock reads, except those
    due during the 12 ms stall, and after it the count catches up (no drift)."""
    rng = random.Random(7)
    stall = [False]

    def overshoot() -> float:
        if stall[0]:
            stall[0] = False
            return 0.012
        return rng.uniform(0.0, 0.0009)  # worse than epoll's usual: the spin must absorb it

    emu = server.emulator
    epoch = FAKE.t
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
        client.bind(("127.0.0.1", 0))
        client.setblocking(False)
        dest = client.getsockname()
        # Subscribed to full navdata at the epoch: a packet every 5 ms tick from then on.
        emu.receive(5554, b"\x01", dest, epoch)
        emu.receive(5556, b'AT*CONFIG=1,"general:navdata_demo","FALSE"\r', dest, epoch)
        server.record_navdata_times = True
        FAKE.select_overshoot = overshoot
        for k in range(400):
            if k == 200:
                stall[0] = True
            server.poll(0.05)
            while True:  # keep the receive buffer from filling (bounded by what was sent)
                try:
                    client.recv(65535)
                except BlockingIOError:
                    break
    sent = server.navdata_send_times
    assert len(sent) >= 300
    first = round((sent[0] - epoch) / 0.005)
    late = 0
    for k, t in enumerate(sent):
        deadline = epoch + (first + k) * 0.005
        assert t >= deadline - 1e-9  # never early
        if t - deadline > 200 * TICK:
            late += 1
    assert late <= 4  # the packets due during the 12 ms stall, sent at once when it ended
    # No drift: the last packet is on its own absolute deadline, 400+ polls later.
    assert sent[-1] - (epoch + (first + len(sent) - 1) * 0.005) < 200 * TICK


@pytest.mark.parametrize(
    ("policy", "realtime"),
    [
        (os.SCHED_OTHER, False),
        (os.SCHED_FIFO, True),
        (os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, True),  # as `emulate` sets it
        (os.SCHED_RR, True),
    ],
)
def test_the_default_spin_follows_the_policy(
    monkeypatch: pytest.MonkeyPatch, policy: int, realtime: bool
) -> None:
    """No spin under the default policy; under a real-time one, REALTIME_SPIN_S (none: measured
    unnecessary under SCHED_FIFO, docs/performance.md)."""
    monkeypatch.setattr(pacing.os, "sched_getscheduler", lambda pid: policy)
    assert pacing.running_realtime() is realtime
    spin = pacing.REALTIME_SPIN_S if realtime else 0.0
    assert pacing.default_spin_s() == spin
    srv = EmulatorServer(Emulator(EmulatorConfig()), navdata_port=0, at_port=0, control_port=0)
    assert srv._spin == spin
