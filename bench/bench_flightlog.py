"""What the flight log costs a lockstep flight: CPU with the MCAP log against the same flight without.

Run: ``/work/venv/bin/python bench/bench_flightlog.py [--mission line_short] [--repeat 3]``.

The same deterministic lockstep flight (same seed) is flown in this process with ``log=None`` and
with a :class:`groundstation.flightlog.FlightLogWriter` (every channel, the Foxglove well-known
channels included), alternating, ``--repeat`` times each. CPU time is the process's
(``time.process_time``: every thread, so a writer thread's work counts too). Prints the least CPU
seconds of each and the ratio ``log / no log`` (issue 17's target: <= 1.15). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from groundstation.backends import LockstepBackend, SimOptions  # noqa: E402
from groundstation.commands.fly import load_design_model, load_profile  # noqa: E402
from groundstation.flightlog import FlightLogWriter  # noqa: E402
from groundstation.mission import load_mission, resolve_mission_path  # noqa: E402
from groundstation.runner import FlightRunner  # noqa: E402


def fly_once(mission_name: str, log_dir: Path | None) -> tuple[float, int, bool]:
    """CPU seconds of one flight (set-up included), messages logged, completed."""
    path = resolve_mission_path(mission_name)
    mission = load_mission(path)
    profile = load_profile(mission.controller_path())
    design = load_design_model(mission)
    backend = LockstepBackend(SimOptions(model_file=mission.design_model_path(), seed=0))
    start = time.process_time()
    log = None
    if log_dir is not None:
        log = FlightLogWriter(log_dir / "flight.mcap", path.read_text(encoding="utf-8"))
    try:
        report = FlightRunner(mission, profile, design, backend, log=log).run()
    finally:
        if log is not None:
            log.close()
    cpu = time.process_time() - start
    return cpu, (log.message_count if log is not None else 0), bool(report["completed"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="line_short")
    parser.add_argument("--repeat", type=int, default=6)
    args = parser.parse_args()
    without: list[float] = []
    with_log: list[float] = []
    messages = 0
    fly_once(args.mission, None)  # warm-up: imports, caches
    for _ in range(args.repeat):
        cpu, _, ok = fly_once(args.mission, None)
        without.append(cpu)
        with tempfile.TemporaryDirectory(prefix="bench-flightlog-") as tmp:
            cpu_log, messages, ok_log = fly_once(args.mission, Path(tmp))
        with_log.append(cpu_log)
        if not (ok and ok_log):
            print("warning: a flight did not complete", file=sys.stderr)
    a, b = min(without), min(with_log)
    print(f"mission {args.mission}, {args.repeat} flights each, {messages} log messages per flight")
    print(f"without log: {a:.3f} CPU-s (least of the runs: the machine is shared)")
    print(
        f"with log:    {b:.3f} CPU-s (least of the runs: the machine is shared), "
        f"{1e6 * (b - a) / max(messages, 1):.1f} us per message"
    )
    print(f"ratio log / no log: {b / a:.3f}  (target <= 1.15)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
