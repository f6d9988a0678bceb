"""A real-time serving thread must never starve the machine: the loop blocks in every period (no
spin by default, a spin bounded by time when asked for), the kernel's RLIMIT_RTTIME watchdog
demotes a SCHED_FIFO thread that stops blocking, nothing the thread starts inherits its policy, and
an in-process ``emulate`` leaves its caller's policy, limit and handler as they were.

The loop is checked on a simulated clock (what it asks of the selector and its sleep, never how
long anything took). The watchdog and inheritance are checked on the real kernel in a child
process (the test process itself is never made real-time), skipped where SCHED_FIFO is refused.
"""

from __future__ import annotations

import itertools
import logging
import os
import resource
import selectors
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

import sim_backend.pacing as pacing
import sim_backend.server as server_mod
from groundstation.cli import main
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.pacing import SPIN_S
from sim_backend.server import EmulatorServer

ROOT = Path(__file__).resolve().parents[2]
TICK = 1e-6  # one read of the simulated clock
OVERSHOOT = 50e-6  # a wake-up's lateness


class Trace:
    """The simulated clock; every wait that would block in the kernel is recorded with its time,
    and the most clock reads seen between two such waits (a spin reads the clock in a loop)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.blocks: list[float] = []
        self.reads = 0
        self.max_reads = 0

    def clock(self) -> float:
        self.t += TICK
        self.reads += 1
        self.max_reads = max(self.max_reads, self.reads)
        return self.t

    def block(self, seconds: float) -> None:
        self.blocks.append(self.t)
        self.reads = 0
        self.t += seconds + OVERSHOOT

    def sleep(self, seconds: float) -> None:
        if seconds > 0.0:
            self.block(seconds)


def _stream(
    monkeypatch: pytest.MonkeyPatch, spin_s: float | None, polls: int = 400
) -> tuple[Trace, list[float]]:
    """A server under (simulated) SCHED_FIFO streaming full navdata for ``polls`` iterations."""
    trace = Trace()

    class TracedSelector(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
        def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
            ready: list[tuple[selectors.SelectorKey, int]] = super().select(0)
            if not ready and timeout:
                trace.block(timeout)
            return ready

    monkeypatch.setattr(server_mod.selectors, "DefaultSelector", TracedSelector)
    monkeypatch.setattr(pacing.os, "sched_getscheduler", lambda pid: os.SCHED_FIFO | os.SCHED_RESET_ON_FORK)
    srv = EmulatorServer(
        Emulator(EmulatorConfig()),
        navdata_port=0,
        at_port=0,
        control_port=0,
        video=False,
        ftp=False,
        clock=trace.clock,
        sleep=trace.sleep,
        spin_s=spin_s,
        record_navdata_times=True,
    )
    srv.open()
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as client:
            client.bind(("127.0.0.1", 0))
            client.setblocking(False)
            dest = client.getsockname()
            srv.emulator.receive(5554, b"\x01", dest, trace.t)
            srv.emulator.receive(5556, b'AT*CONFIG=1,"general:navdata_demo","FALSE"\r', dest, trace.t)
            for _ in range(polls):
                srv.poll(0.05)
                while True:  # bounded by what was sent
                    try:
                        client.recv(65535)
                    except BlockingIOError:
                        break
    finally:
        srv.close()
    return trace, srv.navdata_send_times


def _blocked_between_every_packet(trace: Trace, sent: list[float]) -> bool:
    blocks = iter(trace.blocks)
    b = next(blocks, None)
    for before, after in itertools.pairwise(sent):
        while b is not None and b <= before:
            b = next(blocks, None)
        if b is None or b >= after:
            return False
    return True


@pytest.mark.timeout(120)
def test_under_fifo_the_default_loop_blocks_every_period_and_never_spins(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    trace, sent = _stream(monkeypatch, spin_s=None)
    assert len(sent) >= 300
    assert _blocked_between_every_packet(trace, sent)
    # A spin would read the clock ~SPIN_S / TICK = 500 times in a row; the loop reads it a few times.
    assert trace.max_reads < 0.1 * SPIN_S / TICK, trace.max_reads


@pytest.mark.timeout(120)
def test_an_asked_for_spin_is_bounded_by_time(monkeypatch: pytest.MonkeyPatch) -> None:
    trace, sent = _stream(monkeypatch, spin_s=SPIN_S)
    assert len(sent) >= 300
    assert _blocked_between_every_packet(trace, sent)
    spin_reads = SPIN_S / TICK
    assert 0.5 * spin_reads < trace.max_reads < spin_reads + 100  # it spins, and never past spin_s


# The child: made real-time by the code under test, it checks that a thread and a process it
# starts run at the default policy, that a loop sleeping every 5 ms keeps SCHED_FIFO, and that a
# busy loop (bounded: 2 s) is ended by the watchdog's demotion. One line of JSON on stdout.
CHILD = """
import json, logging, os, subprocess, sys, threading, time
logging.basicConfig(level=logging.INFO, stream=sys.stderr)
from sim_backend import pacing
pacing.WATCHDOG_S, pacing.WATCHDOG_HARD_S = 0.05, 3.0  # short: this is the busy loop it must end
status = pacing.enable_realtime(1, lock_memory=False)
out = {"fifo": status.fifo, "refused": status.refused, "watchdog": status.watchdog}
if status.fifo:
    seen = []
    t = threading.Thread(target=lambda: seen.append(pacing.running_realtime()))
    t.start(); t.join()
    code = "import os; print(os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK)"
    out["thread_realtime"] = seen[0]
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    out["child_policy"] = int(child.stdout)
    end = time.monotonic() + 0.3
    while time.monotonic() < end:  # like the serving loop: 1 ms of work, then a sleep, each period
        busy = time.monotonic() + 0.001
        while time.monotonic() < busy:
            pass
        time.sleep(0.004)
    out["after_duty"] = pacing.running_realtime()
    out["trips_after_duty"] = pacing.watchdog_trips()
    end = time.monotonic() + 2.0
    while pacing.running_realtime() and time.monotonic() < end:  # never blocks: the watchdog's case
        pass
    out["after_spin"] = pacing.running_realtime()
    out["trips"] = pacing.watchdog_trips()
print(json.dumps(out))
"""


@pytest.mark.timeout(120)
def test_the_watchdog_demotes_a_fifo_thread_that_stops_sleeping_and_children_do_not_inherit() -> None:
    import json

    proc = subprocess.run(
        [sys.executable, "-c", CHILD], cwd=ROOT, capture_output=True, text=True, timeout=100, check=False
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if not out["fifo"]:
        pytest.skip(f"SCHED_FIFO refused here ({out['refused']}): nothing real-time to guard")
    assert out["watchdog"] is True
    assert out["thread_realtime"] is False  # SCHED_RESET_ON_FORK: a thread it starts
    assert out["child_policy"] == os.SCHED_OTHER  # and a process it starts
    assert out["after_duty"] is True and out["trips_after_duty"] == 0  # a loop that sleeps keeps it
    assert out["after_spin"] is False and out["trips"] == 1  # the busy loop was demoted
    assert "back to the default policy" in proc.stderr


@pytest.mark.timeout(120)
def test_in_process_emulate_leaves_the_callers_policy_limit_and_handler(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The real kernel: `emulate` (default: real-time asked for) serves, then this thread is back
    at its policy, RLIMIT_RTTIME and the SIGXCPU handler as before, whether FIFO was granted or not."""
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    limit = resource.getrlimit(resource.RLIMIT_RTTIME)
    handler = signal.getsignal(signal.SIGXCPU)
    argv = ["emulate", "--no-video", "--no-ftp", "--duration", "0.3"]
    argv += ["--navdata-port", "0", "--at-port", "0", "--control-port", "0"]
    with caplog.at_level(logging.INFO):
        assert main(argv) == 0
    assert (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority) == before
    assert resource.getrlimit(resource.RLIMIT_RTTIME) == limit
    assert signal.getsignal(signal.SIGXCPU) == handler
    lines = [r for r in caplog.records if r.name == "sim_backend.pacing"]
    assert len(lines) == 1 and lines[0].levelno == logging.INFO  # granted, or refused: never a warning
    assert any("served" in r.getMessage() for r in caplog.records)
