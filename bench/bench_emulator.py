"""Emulator speed and timing: lockstep real-time factor and real-time navdata period jitter.

Run: ``.venv/bin/python bench/bench_emulator.py [--seconds 20] [--model physical]``.
Prints ratios against baselines measured in the same run (the bare physics loop, demo mode, and
full navdata built by the codec, ``encode_navdata`` for every option of every packet, as the
emulator did before its template-and-patch packet builder). The bare loop steps the model with
the very inputs the emulated flight gave it (take-off, then hover), recorded in an untimed run
of the same script, so that both integrate the same flight and differ only by the emulator.
The real-time jitter is measured quiet and loaded: loaded runs a lockstep benchmark beside it
(``python -m groundstation fly cea2012 --backend lockstep --no-log --quiet`` in a loop, each one
killed when the measurement ends). "Quiet" means no load of this script's own; on a shared
machine other work may still be running (the load average is printed).
Targets: lockstep full-navdata RTF >= 100x; real-time navdata period jitter p99 < 1 ms.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

# The checkout this script lives in, not whichever copy the venv has installed.
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim_backend.emulator import CodecPathEmulator, Emulator, EmulatorConfig  # noqa: E402
from sim_backend.models.common import VehicleInput  # noqa: E402
from sim_backend.server import EmulatorServer  # noqa: E402

CLIENT = ("127.0.0.1", 40999)
FULL = [
    b'AT*CONFIG=1,"general:navdata_demo","FALSE"\r',
    b'AT*CONFIG=2,"general:navdata_options","268435455"\r',
]
DEMO = [b'AT*CONFIG=1,"general:navdata_demo","TRUE"\r']


def lockstep(
    model: str,
    seconds: float,
    setup: list[bytes],
    cls: type[Emulator] = Emulator,
    record: list[VehicleInput] | None = None,
) -> tuple[float, int]:
    """The scripted flight in lockstep: its real-time factor and the packets sent.

    With ``record``, every input the emulator gives its model is appended to it (for the bare
    baseline; the recording costs time, so such a run's speed is not a measurement).
    """
    emu = cls(EmulatorConfig(model=model))  # type: ignore[arg-type]
    if record is not None:
        step = emu.model.step

        def recording_step(dt: float, vinput: VehicleInput) -> None:
            record.append(vinput)
            step(dt, vinput)

        emu.model.step = recording_step  # type: ignore[method-assign]
    emu.start(0.0)
    emu.receive(5554, b"\x01", CLIENT, 0.0)
    for data in setup:
        emu.receive(5556, data, CLIENT, 0.0)
    emu.receive(5556, b"AT*REF=3,290718208\r", CLIENT, 0.0)
    packets = 0
    seq = 4
    steps = round(seconds / 0.005)
    t0 = time.perf_counter()
    for k in range(1, steps + 1):
        now = k * 0.005
        if k % 20 == 0:  # keep-alive every 100 ms, as cvdrone does
            emu.receive(5556, b"AT*COMWDG=%d\r" % seq, CLIENT, now)
            seq += 1
        packets += len(emu.datagrams_to_send(now))
    return seconds / (time.perf_counter() - t0), packets


def flight_inputs(model: str, seconds: float, setup: list[bytes]) -> list[VehicleInput]:
    """The model inputs of :func:`lockstep`'s flight, one per 5 ms physics step."""
    inputs: list[VehicleInput] = []
    lockstep(model, seconds, setup, record=inputs)
    return inputs


def bare_physics(model: str, inputs: list[VehicleInput]) -> float:
    """The model alone (step + sensor read at 200 Hz) flying ``inputs``: its real-time factor."""
    emu = Emulator(EmulatorConfig(model=model))  # type: ignore[arg-type]
    m = emu.model
    t0 = time.perf_counter()
    for vin in inputs:
        m.step(0.005, vin)
        m.sensors()
    return len(inputs) * 0.005 / (time.perf_counter() - t0)


class SelectorOnlyServer(EmulatorServer):
    """The baseline: the server's poll as it was, trusting the selector's (millisecond) timeout."""

    def poll(self, max_wait_s: float = 0.0) -> None:
        sel = self._sel
        if sel is None:
            self.open()
            sel = self._sel
            assert sel is not None
        timer = self.emulator.get_timer()
        wait = max(0.0, min(max_wait_s, timer - self.clock()))
        for key, events in sel.select(wait):
            self._on_ready(key.fileobj, key.data, events)  # type: ignore[arg-type]
        self._flush(self.clock())


# The real-time run's client: subscribes to full navdata, keeps the watchdog fed every 100 ms,
# reads every packet; runs until killed (argv: navdata port, AT port).
CLIENT_CODE = """
import socket, sys, time
nav_port, at_port = int(sys.argv[1]), int(sys.argv[2])
nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
nav.bind(("127.0.0.1", 0))
nav.settimeout(0.01)
nav.sendto(b"\\x01\\x00\\x00\\x00", ("127.0.0.1", nav_port))
for data in FULL_SETUP:
    at.sendto(data, ("127.0.0.1", at_port))
seq = 3
while True:
    at.sendto(b"AT*COMWDG=%d\\r" % seq, ("127.0.0.1", at_port))
    seq += 1
    end = time.monotonic() + 0.1
    while time.monotonic() < end:
        try:
            nav.recvfrom(65535)
        except TimeoutError:
            pass
""".replace("FULL_SETUP", repr(FULL))


def realtime_jitter(
    model: str, seconds: float, cls: type[EmulatorServer] = EmulatorServer
) -> tuple[list[float], int]:
    emu = Emulator(EmulatorConfig(model=model))  # type: ignore[arg-type]
    server = cls(emu, navdata_port=0, at_port=0, control_port=0, record_navdata_times=True)
    ports = server.open()
    # The client is its own process, as a ground station is: a client thread here would share
    # the GIL with the server, and whenever the OS preempted it while it held the GIL the server
    # waited a whole time slice (~4 ms late sends, every ~50 ms, on this loaded machine).
    client = subprocess.Popen(
        [sys.executable, "-c", CLIENT_CODE, str(ports.navdata), str(ports.at)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        server.run_for(seconds)
    finally:
        client.kill()
        client.wait()
        server.close()
    times = server.navdata_send_times[20:]  # skip start-up
    periods_ms = [(b - a) * 1000 for a, b in itertools.pairwise(times)]
    return [abs(p - 5.0) for p in periods_ms], len(times)


LOAD_CMD = [
    sys.executable,
    "-m",
    "groundstation",
    "fly",
    "cea2012",
    "--backend",
    "lockstep",
    "--no-log",
    "--quiet",
]


@contextlib.contextmanager
def lockstep_load() -> Iterator[list[int]]:
    """Lockstep flights back to back in a thread until the block ends; yields the flight count."""
    stop = threading.Event()
    flights = [0]
    current: list[subprocess.Popen[bytes]] = []

    def loop() -> None:
        while not stop.is_set():
            proc = subprocess.Popen(LOAD_CMD, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            current[:] = [proc]
            while proc.poll() is None and not stop.is_set():
                time.sleep(0.05)
            if proc.poll() is None:
                proc.kill()
            proc.wait()
            flights[0] += 1

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    time.sleep(1.0)  # let the first flight get past its imports into flying
    try:
        yield flights
    finally:
        stop.set()
        thread.join(timeout=10)
        for proc in current:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per lockstep run")
    ap.add_argument("--realtime", type=float, default=3.0, help="real seconds of socket serving")
    ap.add_argument("--model", default="physical", choices=("physical", "simplified"))
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time socket run")
    a = ap.parse_args()
    bare = bare_physics(a.model, flight_inputs(a.model, a.seconds, FULL))
    demo, n_demo = lockstep(a.model, a.seconds, DEMO)
    full, n_full = lockstep(a.model, a.seconds, FULL)
    codec, _ = lockstep(a.model, a.seconds, FULL, CodecPathEmulator)
    print(f"model {a.model}, {a.seconds:.0f} s simulated per run")
    print(f"bare physics loop (200 Hz)      RTF {bare:8.1f}x  (same inputs as the emulated flight)")
    print(f"emulator, demo navdata 15 Hz    RTF {demo:8.1f}x  ({n_demo} packets)  {demo / bare:.2f} of bare")
    print(
        f"emulator, full navdata 200 Hz   RTF {full:8.1f}x  ({n_full} packets)  {full / bare:.2f} of bare,"
        f" {full / demo:.2f} of demo   target >= 100x: {'OK' if full >= 100 else 'MISSED'}"
    )
    print(
        f"  same, packets via encode_navdata RTF {codec:8.1f}x  {codec / bare:.2f} of bare;"
        f" packet builder speed-up of the whole loop {full / codec:.2f}x"
    )
    if a.no_realtime:
        return
    print(f"load average before the real-time runs: {os.getloadavg()[0]:.1f} ({os.cpu_count()} CPUs)")
    for label in ("quiet", "loaded"):
        load = lockstep_load() if label == "loaded" else contextlib.nullcontext([0])
        with load as flights:
            # The baseline and ours alternately, so that both see the same load.
            runs = [
                (name, cls, realtime_jitter(a.model, a.realtime, cls))
                for name, cls in (("selector only (before)", SelectorOnlyServer), ("server", EmulatorServer))
            ]
        extra = f", {flights[0]} lockstep flight(s) beside it" if label == "loaded" else ""
        p99s = {name: pct(jitter, 0.99) for name, _, (jitter, _) in runs}
        for name, _, (jitter, n) in runs:
            p50, p99 = pct(jitter, 0.5), pct(jitter, 0.99)
            target = f"   target p99 < 1 ms: {'OK' if p99 < 1 else 'MISSED'}" if name == "server" else ""
            print(
                f"real time ({label}{extra}) {name}: {n} packets in {a.realtime:.1f} s"
                f" ({n / a.realtime:.0f} Hz); |period - 5 ms| p50 {p50:.3f} ms, p99 {p99:.3f} ms,"
                f" max {max(jitter):.3f} ms, mean {statistics.fmean(jitter):.3f} ms{target}"
            )
        ours, before = p99s["server"], p99s["selector only (before)"]
        ratio = f"{ours / before:.3f} ({ours:.3f} / {before:.3f} ms)"
        print(f"RATIO realtime_jitter_p99_{label}_vs_selector_only {ratio}")


if __name__ == "__main__":
    main()
