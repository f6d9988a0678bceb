"""Does the operator console slow the control loop? Control-tick p99 with and without a browser.

Run: ``.venv/bin/python bench/bench_console.py [--seconds 20] [--rounds 2] [--window 2]``.

Each round flies cea2012 on the ``sim`` backend (the loopback emulator on real sockets, real time),
both flights writing the MCAP flight log as ``fly`` does by default:

* ``log``: no console (``fly`` without ``--console``), the baseline flight;
* ``console``: the console attached exactly as ``fly --console`` does it (a QueuedSink in the
  runner's RecordHub, the operator queue drained each tick, ``/operator`` published at 25 Hz), and a
  WebSocket client that connects and disconnects every ``--window`` seconds of the MISSION phase,
  reading every 25 Hz state frame while connected (a browser's load on the server). Ticks are
  labelled ``no client`` / ``client`` by window, so the main ratio compares ticks of the same
  flight, interleaved, which a loaded shared machine's drift cannot bias.

Timed, per control tick of the MISSION phase (``_control_tick``: drain, estimator, supervisor,
controller, the records it publishes): wall time, which includes any wait for the GIL held by the
console's (or the in-process emulator's) threads, and thread-CPU time. Prints p50 / p99 per label,
the ratios client / no client (target <= 1.10 on the p99) and client / log, and the WebSocket frame
rate the client saw (target >= 20 Hz). Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import aiohttp  # noqa: E402

from groundstation.backends import SimBackend, SimOptions  # noqa: E402
from groundstation.commands.fly import load_design_model, load_profile  # noqa: E402
from groundstation.console import open_console  # noqa: E402
from groundstation.flightlog import FlightLogWriter  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.operator import OperatorControl  # noqa: E402
from groundstation.runner import FlightRunner, Phase  # noqa: E402
from sim_backend.shipped import shipped_file  # noqa: E402

LABELS = ("log", "no client", "client")
Samples = dict[str, dict[str, list[float]]]  # label -> {"wall": [...], "cpu": [...]}


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))] if s else float("nan")


class WsReader:
    """A WebSocket client on its own thread and loop, counting state frames until closed."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.frames = 0
        self.first: float | None = None
        self.last: float | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()), daemon=True)
        self._thread.start()

    async def _run(self) -> None:
        async with aiohttp.ClientSession() as session, session.ws_connect(self.url) as ws:
            while not self._stop.is_set():
                try:
                    msg = await ws.receive(timeout=0.2)
                except TimeoutError:
                    continue
                if msg.type is not aiohttp.WSMsgType.TEXT:
                    return
                now = time.perf_counter()
                self.first = self.first if self.first is not None else now
                self.last = now
                self.frames += 1

    def rate_hz(self) -> float | None:
        if self.first is None or self.last is None or self.frames < 10:
            return None
        return (self.frames - 1) / (self.last - self.first)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


def fly(seconds: float, with_console: bool, window_s: float, samples: Samples, rates: list[float]) -> None:
    mission = load_mission(shipped_file("missions", "cea2012"))
    backend = SimBackend(SimOptions(model_file=mission.design_model_path(), seed=0))
    control = OperatorControl() if with_console else None
    with tempfile.TemporaryDirectory() as tmp:
        log = FlightLogWriter(Path(tmp) / "bench.mcap", "version: 1\n")
        console = open_console(control, mission, port=0, bind="127.0.0.1", out=None) if control else None
        reader: list[WsReader] = []
        label = {"now": "log" if console is None else "no client"}

        def on_tick(runner: FlightRunner, now: float) -> None:
            start = runner.mission_start_s
            if start is None:
                return
            if now - start > seconds:
                runner.phase = Phase.DONE  # enough samples: stop here (the bench, not a landing)
                return
            if console is None:
                return
            want = int((now - start) / window_s) % 2 == 1
            if want and not reader:
                reader.append(WsReader(f"http://127.0.0.1:{console.server.port}/ws?client=bench"))
            elif not want and reader:
                r = reader.pop()
                r.close()
                rate = r.rate_hz()
                if rate is not None:
                    rates.append(rate)
            # Label by what the server sees: a client counts once its socket is registered.
            label["now"] = "client" if reader and console.server.clients > 0 else "no client"

        runner = FlightRunner(
            mission,
            load_profile(mission.controller_path()),
            load_design_model(mission),
            backend,
            log=console.attach(log) if console is not None else log,
            on_tick=on_tick,
            control=control,
        )
        control_tick = runner._control_tick

        def timed_tick(now: float) -> None:
            t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
            control_tick(now)
            if runner.phase is Phase.MISSION:
                bucket = samples[label["now"]]
                bucket["wall"].append(time.perf_counter_ns() - t0)
                bucket["cpu"].append(time.thread_time_ns() - c0)

        runner._control_tick = timed_tick  # type: ignore[method-assign]
        try:
            runner.run()
        finally:
            for r in reader:
                r.close()
            if console is not None:
                console.close(linger_s=0.0)
            log.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="MISSION seconds per flight")
    parser.add_argument("--rounds", type=int, default=2, help="pairs of flights (log, console)")
    parser.add_argument("--window", type=float, default=2.0, help="seconds with / without the client")
    args = parser.parse_args()
    samples: Samples = {label: {"wall": [], "cpu": []} for label in LABELS}
    rates: list[float] = []
    for i in range(args.rounds):
        fly(args.seconds, False, args.window, samples, rates)
        fly(args.seconds, True, args.window, samples, rates)
        print(
            f"round {i + 1}: " + ", ".join(f"{k} {len(v['wall'])} ticks" for k, v in samples.items()),
            file=sys.stderr,
        )
    print(
        f"{'control tick (us)':24s}"
        + "".join(f"{label:>12s}" for label in LABELS)
        + "  client/no client  client/log"
    )
    for kind in ("wall", "cpu"):
        for q in (0.5, 0.99):
            v = {label: pct(samples[label][kind], q) for label in LABELS}
            print(
                f"{kind + (' p50' if q == 0.5 else ' p99'):24s}"
                + "".join(f"{v[label] / 1e3:12.1f}" for label in LABELS)
                + f"  {v['client'] / v['no client']:16.3f}  {v['client'] / v['log']:10.3f}"
            )
    print("target: client / no client of the wall p99 <= 1.10")
    if rates:
        mean = sum(rates) / len(rates)
        print(f"websocket state frames: min {min(rates):.1f} Hz, mean {mean:.1f} Hz (target >= 20)")


if __name__ == "__main__":
    main()
