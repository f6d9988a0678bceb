"""Does the operator console slow the control loop? Tick work p99 with and without a browser.

Run: ``/work/venv/bin/python bench/bench_console.py [--seconds 15] [--rounds 2]``.

Each round flies cea2012 on the ``sim`` backend (the loopback emulator on real sockets, real time)
for ``--seconds`` of the MISSION phase, three times: ``none`` without a console (the baseline, as
``fly`` without ``--console``); ``console`` with the console attached exactly as ``fly --console``
does it (a QueuedSink in the runner's RecordHub, the operator queue drained each tick, ``/operator``
published at 25 Hz) but no page open; ``client`` the same with one WebSocket client reading every
25 Hz state frame (a browser's load on the server). The three alternate so that the machine's drift
hits all of them.

Timed, in the MISSION phase: ``tick_wall`` / ``tick_cpu``, the wall and thread-CPU time of each
control tick (``_control_tick``: drain, estimator, supervisor, controller, the records it
publishes); ``iteration_wall`` and
``iteration_cpu``, the wall and thread-CPU time of each loop iteration with a control tick, from
``backend.wait`` returning to the next call (navdata, mocap, the tick, AT send). Wall times include
any wait for the GIL held by the console's (or the in-process emulator's) threads. Prints the p99s
and their ratios (target: client/none <= 1.10 on the control tick) and the WebSocket frame rate the
client saw (target >= 20 Hz). Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import aiohttp  # noqa: E402

from groundstation.backends import Received, SimBackend, SimOptions  # noqa: E402
from groundstation.commands.fly import load_design_model, load_profile  # noqa: E402
from groundstation.console import open_console  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.operator import OperatorControl  # noqa: E402
from groundstation.runner import FlightRunner, Phase  # noqa: E402
from sim_backend.shipped import shipped_file  # noqa: E402


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


class WsReader:
    """A WebSocket client on its own thread and loop, counting state frames."""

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
                    msg = await ws.receive(timeout=0.5)
                except TimeoutError:
                    continue
                if msg.type is not aiohttp.WSMsgType.TEXT:
                    return
                now = time.perf_counter()
                self.first = self.first if self.first is not None else now
                self.last = now
                self.frames += 1

    def rate_hz(self) -> float:
        if self.first is None or self.last is None or self.last <= self.first:
            return 0.0
        return (self.frames - 1) / (self.last - self.first)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


Samples = dict[str, list[float]]
KEYS = ("tick_wall", "tick_cpu", "iteration_wall", "iteration_cpu")


def fly(seconds: float, console_mode: str) -> tuple[Samples, float | None]:
    """One flight; ``console_mode`` is "none", "console" (no client) or "client" (one WebSocket)."""
    mission = load_mission(shipped_file("missions", "cea2012"))
    backend = SimBackend(SimOptions(model_file=mission.design_model_path(), seed=0))
    samples: Samples = {k: [] for k in KEYS}
    state: dict[str, Any] = {"back": None, "cpu": None, "ticks": 0}
    runner_box: list[FlightRunner] = []
    wait = backend.wait

    def timed_wait(until: float) -> Received:
        runner = runner_box[0]
        if (
            state["back"] is not None
            and runner.phase is Phase.MISSION
            and runner.stats.control_ticks != state["ticks"]
        ):
            samples["iteration_wall"].append(time.perf_counter_ns() - state["back"])
            samples["iteration_cpu"].append(time.thread_time_ns() - state["cpu"])
        state["ticks"] = runner.stats.control_ticks
        received = wait(until)
        state["back"], state["cpu"] = time.perf_counter_ns(), time.thread_time_ns()
        return received

    backend.wait = timed_wait  # type: ignore[method-assign]
    control = OperatorControl() if console_mode != "none" else None
    console = open_console(control, mission, port=0, bind="127.0.0.1", out=None) if control else None
    reader: WsReader | None = None

    def on_tick(runner: FlightRunner, now: float) -> None:
        nonlocal reader
        start = runner.mission_start_s
        if console is not None and console_mode == "client" and reader is None and start is not None:
            reader = WsReader(f"http://127.0.0.1:{console.server.port}/ws?client=bench")
        if start is not None and now - start > seconds:
            runner.phase = Phase.DONE  # enough samples: stop here (the bench, not a landing)

    runner = FlightRunner(
        mission,
        load_profile(mission.controller_path()),
        load_design_model(mission),
        backend,
        log=console.attach(None) if console is not None else None,
        on_tick=on_tick,
        control=control,
    )
    control_tick = runner._control_tick

    def timed_tick(now: float) -> None:
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        control_tick(now)
        if runner.phase is Phase.MISSION:
            samples["tick_wall"].append(time.perf_counter_ns() - t0)
            samples["tick_cpu"].append(time.thread_time_ns() - c0)

    runner._control_tick = timed_tick  # type: ignore[method-assign]
    runner_box.append(runner)
    try:
        runner.run()
    finally:
        rate = None
        if reader is not None:
            rate = reader.rate_hz()
            reader.close()
        if console is not None:
            console.close(linger_s=0.0)
    return samples, rate


MODES = ("none", "console", "client")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0, help="MISSION seconds per flight")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of the three flights")
    args = parser.parse_args()
    total: dict[str, Samples] = {m: {k: [] for k in KEYS} for m in MODES}
    rates: list[float] = []
    for i in range(args.rounds):
        for mode in MODES:
            samples, rate = fly(args.seconds, mode)
            for key, values in samples.items():
                total[mode][key] += values
            if rate is not None:
                rates.append(rate)
            print(
                f"round {i + 1} {mode:8s}: control tick p99 {pct(samples['tick_wall'], 0.99) / 1e3:7.1f} us "
                f"({len(samples['tick_wall'])} ticks)" + (f", ws {rate:.1f} Hz" if rate is not None else ""),
                file=sys.stderr,
            )
    print(f"{'p99 (us)':22s}" + "".join(f"{m:>12s}" for m in MODES) + "   client/none  client/console")
    for key, q in [(k, 0.99) for k in KEYS] + [("tick_wall", 0.5), ("tick_cpu", 0.5)]:
        p99 = {m: pct(total[m][key], q) for m in MODES}
        print(
            f"{key + ('' if q == 0.99 else ' p50'):22s}"
            + "".join(f"{p99[m] / 1e3:12.1f}" for m in MODES)
            + f"   {p99['client'] / p99['none']:11.3f}  {p99['client'] / p99['console']:14.3f}"
        )
    print("target: the client/none ratio of the control tick p99 <= 1.10")
    print(f"websocket state frames: {min(rates) if rates else 0:.1f} Hz min over flights (target >= 20)")


if __name__ == "__main__":
    main()
