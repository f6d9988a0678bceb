"""Benchmark of the CLI's start-up: ``groundstation --help`` / ``fly --help`` against importing the
heavy modules the parser used to pull in (the eager baseline), each in a fresh interpreter.

Run: ``python bench/bench_cli_startup.py [repeats]``. Both are timed in the same run, best of
``repeats`` wall times (CPU seconds too), so the printed ratio (lazy / eager) is comparable across
machines. Nothing here is asserted.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
CASES = {
    "python -c pass": "pass",
    "groundstation --help": "from groundstation.cli import main; main(['--help'])",
    "groundstation fly --help": "from groundstation.cli import main; main(['fly', '--help'])",
    "eager baseline (what the parser imported before)": (
        "import groundstation.benchmark, groundstation.identify, groundstation.runner, "
        "groundstation.flightlog, matplotlib.pyplot"
    ),
}


def _best(code: str, repeats: int) -> tuple[float, float]:
    best_wall = best_cpu = float("inf")
    for _ in range(repeats):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], env=ENV, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        best_wall, best_cpu = min(best_wall, wall), min(best_cpu, cpu)
    return best_wall, best_cpu


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    results = {name: _best(code, repeats) for name, code in CASES.items()}
    _eager_wall, eager_cpu = results["eager baseline (what the parser imported before)"]
    for name, (wall, cpu) in results.items():
        print(
            f"{name:50s} wall {wall * 1000:7.0f} ms  cpu {cpu * 1000:7.0f} ms  "
            f"cpu ratio vs eager {cpu / eager_cpu:5.2f}"
        )


if __name__ == "__main__":
    main()
