"""Fuzz every decoder the network reaches: crashes, hangs and memory over >= 20k cases each.

Run: ``.venv/bin/python bench/bench_fuzz.py [--cases 20000] [--seed 0]``.

The targets are :func:`groundstation.fuzz.targets` (navdata, the link, PaVE header and stream,
NatNet 3.0 / 4.1 frames, the NatNet receiver, the fake Motive's command port, AT as the emulated
firmware parses it, the config dump, JSON mocap, pcap); the cases are the issue-18 regressions,
random bytes and mutated well-formed seeds (:func:`groundstation.fuzz.cases`). Per target it prints
the cases run, crashes (an exception outside the target's contract), hangs (a case still over
100 ms when re-timed three times, so a loaded machine's pauses are not counted), the slowest case,
the RSS growth, and the ratio of the mean time per fuzzed case to the mean time per well-formed seed
measured in the same run (the baseline). Nothing is asserted (not a test); exit 1 if any crash or
hang was seen.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import psutil
from tqdm import tqdm

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from groundstation.fuzz import Target, cases, targets  # noqa: E402

HANG_S = 0.1


def _time(target: Target, data: bytes) -> tuple[float, BaseException | None]:
    start = time.perf_counter()
    try:
        target.run(data)
    except target.allowed:
        pass
    except Exception as exc:  # a crash: reported, the run goes on
        return time.perf_counter() - start, exc
    return time.perf_counter() - start, None


def _baseline(target: Target, repeats: int = 200) -> float:
    start = time.perf_counter()
    for i in range(repeats):
        _time(target, target.seeds[i % len(target.seeds)])
    return (time.perf_counter() - start) / repeats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=20_000, help="cases per decoder (default 20000)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    process = psutil.Process()
    rss0 = process.memory_info().rss
    print(f"{'decoder':16s} {'cases':>7s} {'crashes':>7s} {'hangs':>5s} {'max ms':>7s} "
          f"{'RSS +MB':>7s} {'fuzz/seed':>9s}")  # fmt: skip
    total_crashes = total_hangs = 0
    for target in targets():
        base = _baseline(target)
        inputs = cases(target, args.cases, args.seed)
        rss_before = process.memory_info().rss
        crashes = hangs = 0
        worst = 0.0
        spent = 0.0
        first_crash: str | None = None
        for data in tqdm(inputs, desc=target.name, disable=not sys.stderr.isatty(), leave=False):
            elapsed, exc = _time(target, data)
            spent += elapsed
            if exc is not None:
                crashes += 1
                first_crash = first_crash or f"{type(exc).__name__}: {str(exc)[:120]} on {data[:40]!r}"
            if elapsed > HANG_S:  # re-time: a pause of a loaded machine is not a hang
                elapsed = min(_time(target, data)[0] for _ in range(3))
                hangs += elapsed > HANG_S
            worst = max(worst, elapsed)
        grown = (process.memory_info().rss - rss_before) / 1e6
        ratio = (spent / len(inputs)) / base if base > 0 else float("nan")
        print(f"{target.name:16s} {len(inputs):7d} {crashes:7d} {hangs:5d} {worst * 1000:7.1f} "
              f"{grown:7.1f} {ratio:9.2f}")  # fmt: skip
        if first_crash:
            print(f"  first crash: {first_crash}")
        total_crashes += crashes
        total_hangs += hangs
    print(f"total: {total_crashes} crashes, {total_hangs} hangs over {HANG_S * 1000:.0f} ms, "
          f"RSS {rss0 / 1e6:.0f} -> {process.memory_info().rss / 1e6:.0f} MB")  # fmt: skip
    return 1 if total_crashes or total_hangs else 0


if __name__ == "__main__":
    sys.exit(main())
