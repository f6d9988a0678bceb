"""What the flight log costs a lockstep flight: CPU with the MCAP log against the same flight without.

Run: ``.venv/bin/python bench/bench_flightlog.py [--mission line_short] [--repeat 3]``.

The same deterministic lockstep flight (same seed) is flown in this process with ``log=None`` and
with a :class:`groundstation.flightlog.FlightLogWriter` (every channel, the Foxglove well-known
channels included), alternating, ``--repeat`` times each. CPU time is the process's
(``time.process_time``: every thread, so a writer thread's work counts too). Prints the least CPU
seconds of each and the ratio ``log / no log`` (issue 17's target: <= 1.15). Nothing is asserted.

CPU seconds on a shared, loaded machine vary by tens of percent from run to run; ``--instructions``
counts instructions instead (every user-space instruction, native code included, under valgrind's
callgrind; minutes per flight): three child processes do the imports (foxglove-sdk's included: a
process imports it once, whatever number of flights it logs; a fourth child without it prints that
cost) and one warm-up flight, then nothing, a flight without log, a flight with log (side by side);
the ratio is (log - base) / (none - base), and the log's own cost (log - none) is printed in
instructions per flight too (the ratio rises when the flight itself gets cheaper).
``--compression`` picks the MCAP chunk compression (none, the writer's default; zstd; lz4).

The two figures differ (issue 17, ``docs/flightlog.md``): instructions count work, CPU seconds also
count how fast it runs. The log's code run once per record between control ticks finds its code and
data evicted by the flight's and runs at about half the instructions per cycle it reaches in a
tight loop; and system time (the write calls) is not an instruction. ``--batch-size 1`` writes each
record as it comes (the writer's former behaviour), for comparison with the batched default;
``--pose-period-ms`` sets how often the 3D views' poses (``/pose/*``, ``/tf``) are mapped per stream
(default: the writer's, every control tick).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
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


def fly_once(
    mission_name: str,
    log_dir: Path | None,
    compression: str | None = None,
    batch_size: int | None = None,
    pose_period_ms: float | None = None,
) -> tuple[float, int, bool]:
    """CPU seconds of one flight (set-up included), messages logged, completed."""
    path = resolve_mission_path(mission_name)
    mission = load_mission(path)
    profile = load_profile(mission.controller_path())
    design = load_design_model(mission)
    backend = LockstepBackend(SimOptions(model_file=mission.design_model_path(), seed=0))
    start = time.process_time()
    log = None
    if log_dir is not None:
        # (the writer's default compression passed as no argument: the script also runs on older trees)
        options: dict[str, object] = {} if compression is None else {"compression": compression}
        if batch_size is not None:
            options["batch_size"] = batch_size
        log = FlightLogWriter(log_dir / "flight.mcap", path.read_text(encoding="utf-8"), **options)
        if pose_period_ms is not None and log.channels.mapper is not None:
            log.channels.mapper.pose_period_ns = round(pose_period_ms * 1e6)
    try:
        report = FlightRunner(mission, profile, design, backend, log=log).run()
    finally:
        if log is not None:
            log.close()
    cpu = time.process_time() - start
    return cpu, (log.message_count if log is not None else 0), bool(report["completed"])


def count_instructions(mission: str, compression: str | None) -> int:
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        print("--instructions: valgrind is not installed", file=sys.stderr)
        return 2
    cmd = [valgrind, "--tool=callgrind", "--callgrind-out-file=/dev/null", sys.executable, __file__]
    # The children run side by side (the counts do not depend on the load).
    picked = ["--compression", compression] if compression else []
    children = {
        mode: subprocess.Popen(
            [*cmd, "--mission", mission, *picked, "--child", mode],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for mode in ("bare", "base", "none", "log")
    }
    counts: dict[str, int] = {}
    messages = 0
    for mode, child in children.items():
        out, err = child.communicate()
        match = re.search(r"Collected : (\d+)", err)
        if child.returncode != 0 or match is None:
            print(f"no instruction count from valgrind: {err[-500:]}", file=sys.stderr)
            return 1
        counts[mode] = int(match.group(1))
        if mode == "log":
            messages = int(out.split()[-1])
    sdk_import = counts["base"] - counts["bare"]
    flight = counts["none"] - counts["base"]
    logged = counts["log"] - counts["base"]
    cost = logged - flight
    print(f"mission {mission}: instructions of one lockstep flight (imports and a warm-up flight subtracted)")
    print(f"without log: {flight / 1e9:.3f} G")
    print(f"with log:    {logged / 1e9:.3f} G ({compression or 'default'} chunks)")
    per_message = cost / max(messages, 1)
    print(f"log cost:    {cost / 1e6:.1f} M instructions ({messages} JSON messages, {per_message:.0f} each)")
    print(f"ratio log / no log: {logged / flight:.3f}  (target <= 1.15)")
    print(f"(once per process, not counted above: importing foxglove-sdk, {sdk_import / 1e6:.1f} M)")
    print(
        "RESULT "
        + json.dumps(
            {
                "log_cost_ratio_instructions": round(logged / flight, 4),
                "log_cost_minstructions": round(cost / 1e6, 1),
                "flight_ginstructions": round(flight / 1e9, 4),
            }
        )
    )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="line_short")
    parser.add_argument("--repeat", type=int, default=6)
    parser.add_argument("--instructions", action="store_true", help="count instructions under valgrind")
    parser.add_argument("--compression", choices=("none", "zstd", "lz4"), help="default: the writer's")
    parser.add_argument("--batch-size", type=int, help="records encoded together (default: the writer's)")
    parser.add_argument("--pose-period-ms", type=float, help="the 3D poses' period (default: the writer's)")
    parser.add_argument("--child", choices=("bare", "base", "none", "log"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        if args.child != "bare":
            # The SDK's import is a process's, like the project's own: subtracted with them.
            import foxglove.channels
            import foxglove.mcap
            import foxglove.messages
        fly_once(args.mission, None)
        messages = 0
        if args.child in ("none", "log"):
            with tempfile.TemporaryDirectory(prefix="bench-flightlog-") as tmp:
                _, messages, _ = fly_once(
                    args.mission,
                    Path(tmp) if args.child == "log" else None,
                    args.compression,
                )
        print(messages)
        return 0
    if args.instructions:
        return count_instructions(args.mission, args.compression)
    without: list[float] = []
    with_log: list[float] = []
    messages = 0
    import foxglove.mcap  # noqa: F401  (the SDK's import, once per process: not a flight's cost)

    fly_once(args.mission, None)  # warm-up: imports, caches
    for _ in range(args.repeat):
        cpu, _, ok = fly_once(args.mission, None)
        without.append(cpu)
        with tempfile.TemporaryDirectory(prefix="bench-flightlog-") as tmp:
            cpu_log, messages, ok_log = fly_once(
                args.mission, Path(tmp), args.compression, args.batch_size, args.pose_period_ms
            )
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
    print(
        "RESULT "
        + json.dumps(
            {
                "log_cost_ratio": round(b / a, 4),
                "log_us_per_message": round(1e6 * (b - a) / max(messages, 1), 2),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
