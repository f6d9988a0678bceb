"""Emulator speed and timing: lockstep real-time factor and real-time navdata period jitter.

Run: ``.venv/bin/python bench/bench_emulator.py [--seconds 20] [--model physical]``.
Prints ratios against baselines measured in the same run (the bare physics loop, demo mode, and
full navdata built by the codec, ``encode_navdata`` for every option of every packet, as the
emulator did before its template-and-patch packet builder). The bare loop steps the model with
the very inputs the emulated flight gave it (take-off, then hover), recorded in an untimed run
of the same script, so that both integrate the same flight and differ only by the emulator.
The real-time period is measured quiet and loaded for every mode in ``MODES``: the selector-only
wait (the baseline), the server's pacing at the default policy (``emulate --no-realtime``), under
``SCHED_FIFO`` without a spin (``emulate``'s default), with ``mlockall`` (``--realtime``), with the
0.5 ms spin, each at the server's send (its own clock after ``sendto``) and at a receiver process of
the same priority (a late receiver would otherwise count as a late emulator, or hide one), or of
the default policy; then ``groundstation emulate`` itself in its own process, received by that
plain receiver or by the ground station's ``DroneBackend`` (default, and as ``fly --realtime``).
Loaded = a lockstep
benchmark beside it: ``groundstation benchmark --quick`` on 2 workers (both cores busy;
``--load fly``: one lockstep ``fly`` at a time), back to back, killed with its process group
when the measurement ends. "Quiet" means no load of this script's own; on a shared machine
other work may still be running (the load average is printed).
Targets: lockstep full-navdata RTF >= 100x; real-time navdata period jitter p99 < 1 ms.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

# The checkout this script lives in, not whichever copy the venv has installed.
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim_backend.emulator import CodecPathEmulator, Emulator, EmulatorConfig  # noqa: E402
from sim_backend.models.common import VehicleInput  # noqa: E402
from sim_backend.pacing import DEFAULT_PRIORITY, SPIN_S, enable_realtime, restore_realtime  # noqa: E402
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


# The real-time run's client, its own process as a ground station is (a client thread here would
# share the GIL with the server: an OS preemption while it held the GIL delayed the server a whole
# time slice). It subscribes to full navdata, keeps the watchdog fed every 100 ms, stamps every
# packet on arrival, and when the stream has been silent for 0.5 s (the server stopped) prints the
# arrival times as JSON and exits. argv: navdata port, AT port, SCHED_FIFO priority (0: default).
CLIENT_CODE = """
import json, os, socket, sys, time
nav_port, at_port, prio = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
record_s = float(sys.argv[4]) if len(sys.argv) > 4 else 1e9  # after the first packet
if prio:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))  # the same priority as the server
nav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
at = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
nav.bind(("127.0.0.1", 0))
nav.settimeout(0.01)
nav.sendto(b"\\x01\\x00\\x00\\x00", ("127.0.0.1", nav_port))
for data in FULL_SETUP:
    at.sendto(data, ("127.0.0.1", at_port))
seq, times, clock = 3, [], time.monotonic
give_up = clock() + 120.0
while clock() < give_up:
    at.sendto(b"AT*COMWDG=%d\\r" % seq, ("127.0.0.1", at_port))
    seq += 1
    end = clock() + 0.1
    while clock() < end:
        try:
            nav.recvfrom(65535)
        except TimeoutError:
            continue
        times.append(clock())
    if times and (clock() - times[-1] > 0.5 or clock() - times[0] > record_s):
        break
print(json.dumps(times))
""".replace("FULL_SETUP", repr(FULL))

# The ground station's own receive path as `fly --backend drone` runs it: DroneBackend.wait (epoll,
# woken by the datagram), stamped when wait returns; argv[3] 1: what `fly --realtime` asks for.
GS_CLIENT_CODE = """
import json, sys, time
from groundstation.backends import DroneBackend
from groundstation.mocap import MocapConfig
nav_port, at_port, realtime = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
record_s = float(sys.argv[4])  # after the first packet
if realtime:
    from sim_backend.pacing import enable_realtime
    enable_realtime(lock_memory=False)
backend = DroneBackend("127.0.0.1", MocapConfig(source="none"), navdata_port=nav_port, at_port=at_port)
backend.open()
backend.send("navdata", b"\\x01\\x00\\x00\\x00", 0.0)
for data in FULL_SETUP:
    backend.send("at", data, 0.0)
seq, times, clock = 3, [], time.monotonic
give_up = clock() + 120.0
while clock() < give_up:
    backend.send("at", b"AT*COMWDG=%d\\r" % seq, 0.0)
    seq += 1
    end = backend.clock.now() + 0.1
    while backend.clock.now() < end:
        got = backend.wait(min(end, backend.clock.now() + 0.01))
        stamp = clock()
        times.extend(stamp for _ in got.navdata)
    if times and (clock() - times[-1] > 0.5 or clock() - times[0] > record_s):
        break
backend.close()
print(json.dumps(times))
""".replace("FULL_SETUP", repr(FULL))


@dataclass(frozen=True)
class Mode:
    """One way of serving: the server class, the policy of its thread, its spin, its receiver."""

    name: str
    key: str  # in RESULT: navdata_period_<quiet|loaded>_<key>_<send|receive>_<p50|p99>_ms
    cls: type[EmulatorServer] = EmulatorServer
    fifo: bool = False  # SCHED_FIFO for the serving thread (as `groundstation emulate` asks)
    spin_s: float | None = None  # None: the server's default for its thread's policy
    lock: bool = False  # mlockall as well
    receiver_fifo: bool | None = None  # None: the receiver at the server's policy
    command: tuple[str, ...] | None = None  # serve with `groundstation emulate <these>` (a process)
    ground_station: bool = False  # the receiver is the ground station's DroneBackend (command only)


@dataclass(frozen=True)
class RealtimeRun:
    """One real-time serving run: |period - 5 ms| (ms) at the server's send and at the receiver."""

    send: list[float]
    receive: list[float]
    packets: int
    fifo: bool  # SCHED_FIFO was granted (only asked for in the real-time modes)


def deviations_ms(times: list[float], skip: int = 20) -> list[float]:
    """|period - 5 ms| in ms of consecutive ``times`` (s), the first ``skip`` (start-up) left out."""
    return [abs((b - a) * 1000.0 - 5.0) for a, b in itertools.pairwise(times[skip:])]


def _free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def command_run(model: str, seconds: float, mode: Mode) -> RealtimeRun:
    """The shipped command itself: `groundstation emulate` in its own process, measured at the
    receiver only (its send times stay in that process). ``fifo``: it logged SCHED_FIFO."""
    assert mode.command is not None
    nav, at, ctl = (
        _free_port(socket.SOCK_DGRAM),
        _free_port(socket.SOCK_DGRAM),
        _free_port(socket.SOCK_STREAM),
    )
    ports = ["--navdata-port", str(nav), "--at-port", str(at), "--control-port", str(ctl)]
    # Served until the receiver (whose imports take seconds on a loaded machine) has recorded
    # ``seconds`` from its first packet; then Ctrl-C (its clean exit).
    argv = ["emulate", "--model", model, "--no-video", "--no-ftp", *ports, "--duration", str(seconds + 60)]
    emulate = subprocess.Popen(
        [sys.executable, "-m", "groundstation", *argv, *mode.command],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    client = None
    lines: list[str] = []
    try:
        assert emulate.stderr is not None
        while not any("emulating" in line for line in lines):  # its sockets are bound: subscribe
            line = emulate.stderr.readline()
            if not line:
                raise RuntimeError("groundstation emulate exited before serving: " + "".join(lines))
            lines.append(line)
        if mode.ground_station:
            code, arg = GS_CLIENT_CODE, str(int(bool(mode.receiver_fifo)))
        else:
            code, arg = CLIENT_CODE, str(DEFAULT_PRIORITY if mode.receiver_fifo else 0)
        client = subprocess.Popen(
            [sys.executable, "-c", code, str(nav), str(at), arg, str(seconds)],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        out, _ = client.communicate(timeout=60 + seconds)
        emulate.send_signal(signal.SIGINT)  # its clean exit, unless SIGINT is ignored (a background job)
        try:
            emulate.wait(timeout=10)
        except subprocess.TimeoutExpired:
            emulate.kill()
            emulate.wait()
        rest = emulate.stderr.read()  # not communicate(): the lines buffered by readline stay here
        received = json.loads(out) if out.strip() else []
    finally:
        for proc in (client, emulate):
            if proc is not None and proc.poll() is None:
                proc.kill()
            if proc is not None:
                proc.wait()
    said = "".join(lines) + rest
    fifo = "real-time: SCHED_FIFO" in said
    if mode.fifo and not fifo:
        print("  (emulate said: " + " | ".join(x for x in said.splitlines() if "real-time" in x) + ")")
    return RealtimeRun([], deviations_ms(received), len(received), fifo)


def realtime_run(model: str, seconds: float, mode: Mode) -> RealtimeRun:
    if mode.command is not None:
        return command_run(model, seconds, mode)
    emu = Emulator(EmulatorConfig(model=model))  # type: ignore[arg-type]
    server = mode.cls(
        emu, navdata_port=0, at_port=0, control_port=0, record_navdata_times=True, spin_s=mode.spin_s
    )
    ports = server.open()
    receiver_fifo = mode.fifo if mode.receiver_fifo is None else mode.receiver_fifo
    prio = DEFAULT_PRIORITY if receiver_fifo else 0
    client = subprocess.Popen(
        [sys.executable, "-c", CLIENT_CODE, str(ports.navdata), str(ports.at), str(prio)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    fifo = False
    try:
        status = None
        if mode.fifo:  # this thread only (Linux policies are per thread); undone below
            status = enable_realtime(DEFAULT_PRIORITY, lock_memory=mode.lock)
            fifo = status.fifo
        try:
            server.run_for(seconds)
        finally:
            restore_realtime(status)
            server.close()
        out, _ = client.communicate(timeout=30)
        received = json.loads(out) if out.strip() else []
    finally:
        if client.poll() is None:
            client.kill()
        client.wait()
    sent = server.navdata_send_times
    return RealtimeRun(deviations_ms(sent), deviations_ms(received), len(sent), fifo)


# The load: lockstep flights back to back, in a process of their own (a load thread in this
# process would hold the GIL at times the server needs it, a priority inversion with --realtime).
LOAD_CODE = """
import subprocess, sys
cmd = sys.argv[1:]
while True:
    subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    print("flight", flush=True)
"""
LOAD_CMDS = {
    "benchmark": [
        *(sys.executable, "-m", "groundstation", "benchmark", "--quick", "--runs", "1", "--no-plots"),
        *("--quiet", "--workers", "2", "--out", "OUT"),
    ],
    "fly": [
        sys.executable,
        "-m",
        "groundstation",
        "fly",
        "cea2012",
        "--backend",
        "lockstep",
        "--no-log",
        "--quiet",
    ],
}


@contextlib.contextmanager
def lockstep_load(kind: str = "benchmark") -> Iterator[list[int]]:
    """Lockstep runs back to back until the block ends (all killed); yields [runs finished]."""
    flights = [0]
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryDirectory() as tmp:
        cmd = [tmp if arg == "OUT" else arg for arg in LOAD_CMDS[kind]]
        proc = subprocess.Popen(
            [sys.executable, "-c", LOAD_CODE, *cmd],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # its own process group: the flight in progress dies with it
        )
        try:
            time.sleep(3.0)  # let the first run get past its imports into flying
            yield flights
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            out.seek(0)
            flights[0] = out.read().count("flight")


def pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


MODES: tuple[Mode, ...] = (
    Mode("selector only (baseline)", "baseline", SelectorOnlyServer),
    Mode("server, default policy (emulate --no-realtime)", "server"),
    Mode("server, SCHED_FIFO, no spin (emulate's default)", "server_rt", fifo=True, spin_s=0.0),
    Mode(
        "same, receiver at the default policy (the ground station)",
        "server_rt_rxdefault",
        fifo=True,
        spin_s=0.0,
        receiver_fifo=False,
    ),
    Mode("server, SCHED_FIFO + mlockall, no spin", "server_rt_lock", fifo=True, spin_s=0.0, lock=True),
    Mode(
        "server, SCHED_FIFO + mlockall + 0.5 ms spin", "server_rt_spin", fifo=True, spin_s=SPIN_S, lock=True
    ),
    Mode(
        "`groundstation emulate` (its default), receiver FIFO",
        "cmd",
        fifo=True,
        receiver_fifo=True,
        command=(),
    ),
    Mode(
        "`groundstation emulate --no-realtime`, receiver default",
        "cmd_no_rt",
        receiver_fifo=False,
        command=("--no-realtime",),
    ),
    Mode(
        "`groundstation emulate`, received by the ground station's DroneBackend (fly's default)",
        "gs",
        fifo=True,
        receiver_fifo=False,
        command=(),
        ground_station=True,
    ),
    Mode(
        "same, the DroneBackend under `fly --realtime`'s SCHED_FIFO",
        "gs_rt",
        fifo=True,
        receiver_fifo=True,
        command=(),
        ground_station=True,
    ),
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per lockstep run")
    ap.add_argument("--realtime", type=float, default=3.0, help="real seconds of socket serving per run")
    ap.add_argument("--model", default="physical", choices=("physical", "simplified"))
    ap.add_argument("--no-realtime", action="store_true", help="skip the real-time socket runs")
    ap.add_argument("--no-lockstep", action="store_true", help="skip the lockstep speed runs")
    ap.add_argument("--load", choices=tuple(LOAD_CMDS), default="benchmark", help="what runs beside 'loaded'")
    ap.add_argument(
        "--modes", help=f"comma-separated modes to run (default all: {','.join(m.key for m in MODES)})"
    )
    ap.add_argument("--repeat", type=int, default=1, help="rounds of every mode, interleaved (default 1)")
    a = ap.parse_args()
    result: dict[str, object] = {}
    if not a.no_lockstep:
        bare = bare_physics(a.model, flight_inputs(a.model, a.seconds, FULL))
        demo, n_demo = lockstep(a.model, a.seconds, DEMO)
        full, n_full = lockstep(a.model, a.seconds, FULL)
        codec, _ = lockstep(a.model, a.seconds, FULL, CodecPathEmulator)
        print(f"model {a.model}, {a.seconds:.0f} s simulated per run")
        print(f"bare physics loop (200 Hz)      RTF {bare:8.1f}x  (same inputs as the emulated flight)")
        ratio = demo / bare
        print(f"emulator, demo navdata 15 Hz    RTF {demo:8.1f}x  ({n_demo} packets)  {ratio:.2f} of bare")
        print(
            f"emulator, full navdata 200 Hz   RTF {full:8.1f}x  ({n_full} packets)"
            f"  {full / bare:.2f} of bare,"
            f" {full / demo:.2f} of demo   target >= 100x: {'OK' if full >= 100 else 'MISSED'}"
        )
        print(
            f"  same, packets via encode_navdata RTF {codec:8.1f}x  {codec / bare:.2f} of bare;"
            f" packet builder speed-up of the whole loop {full / codec:.2f}x"
        )
        result.update(lockstep_rtf_full=full, lockstep_rtf_demo=demo, bare_rtf=bare, full_vs_bare=full / bare)
    if not a.no_realtime:
        modes = MODES if a.modes is None else tuple(m for m in MODES if m.key in a.modes.split(","))
        result["loadavg_before"] = round(os.getloadavg()[0], 2)
        print(f"load average before the real-time runs: {os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs)")
        print("|period - 5 ms| of 200 Hz navdata, at the server's send and at a receiver process")
        for label in ("quiet", "loaded"):
            load = lockstep_load(a.load) if label == "loaded" else contextlib.nullcontext([0])
            with load as flights:
                result[f"loadavg_{label}"] = round(os.getloadavg()[0], 2)
                # Every mode one after the other under the same load, --repeat rounds interleaved.
                runs: dict[str, RealtimeRun] = {}
                for _round in range(a.repeat):
                    for mode in modes:
                        run = realtime_run(a.model, a.realtime, mode)
                        prev = runs.get(mode.key)
                        runs[mode.key] = (
                            run
                            if prev is None
                            else RealtimeRun(
                                prev.send + run.send,
                                prev.receive + run.receive,
                                prev.packets + run.packets,
                                prev.fifo and run.fifo,
                            )
                        )
            extra = f", lockstep {a.load} beside it ({flights[0]} finished)" if label == "loaded" else ""
            print(f"{label}: load average {result[f'loadavg_{label}']:.2f}{extra}")
            for mode in modes:
                run = runs[mode.key]
                figures = {
                    side: (pct(dev, 0.5), pct(dev, 0.99), max(dev, default=math.nan))
                    for side, dev in (("send", run.send), ("receive", run.receive))
                }
                fifo = "" if not mode.fifo else f" (SCHED_FIFO {'on' if run.fifo else 'REFUSED'})"
                target = ""
                if mode.key != "baseline":
                    ok = all(p99 < 1.0 for _p50, p99, _mx in figures.values() if math.isfinite(p99))
                    target = f"   target p99 < 1 ms: {'OK' if ok else 'MISSED'}"
                print(
                    f"  {mode.name}{fifo}: {run.packets} packets in {a.realtime * a.repeat:.1f} s;"
                    + "".join(
                        f" {side} p50 {p50:.3f} p99 {p99:.3f} max {mx:.3f} ms;"
                        for side, (p50, p99, mx) in figures.items()
                    )
                    + target
                )
                for side, (p50, p99, _mx) in figures.items():
                    result[f"navdata_period_{label}_{mode.key}_{side}_p50_ms"] = round(p50, 4)
                    result[f"navdata_period_{label}_{mode.key}_{side}_p99_ms"] = round(p99, 4)
                if mode.fifo:
                    suffix = mode.key.removeprefix("server_rt")
                    suffix = "_" + suffix if suffix == mode.key else suffix
                    result[f"realtime_fifo_{label}{suffix}"] = run.fifo
            base = runs.get("baseline")
            for mode in modes:
                if base is None or mode.key == "baseline":
                    continue
                for side in ("send", "receive"):
                    ours = pct(getattr(runs[mode.key], side), 0.99)
                    before = pct(getattr(base, side), 0.99)
                    print(
                        f"RATIO navdata_period_p99_{label}_{mode.key}_{side}_vs_selector_only"
                        f" {ours / before:.3f} ({ours:.3f} / {before:.3f} ms)"
                    )
            result[f"load_flights_{label}"] = flights[0]
        result["loadavg_after"] = round(os.getloadavg()[0], 2)
        result["load"] = a.load
    # bench/run_all.py's contract: one flat JSON object on the last line (NaN: not measured).
    clean = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in result.items()}
    print("RESULT " + json.dumps(clean))


if __name__ == "__main__":
    main()
