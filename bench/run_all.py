"""Every performance benchmark in one command; each figure is printed as a ratio to a baseline
measured in the same run (by the script that measures it).

Run: ``.venv/bin/python bench/run_all.py [--quick] [--only NAME ...]``.

| script | figure | baseline |
|---|---|---|
| bench_navdata.py | navdata decode ns/call | node-ar-drone 0.3.3 parseNavdata on the same bytes |
| bench_at.py | AT encode / decode; PCMD, REF, CONFIG build + encode | naive f-string codec; node-ar-drone |
| bench_emulator.py | lockstep RTF; real-time jitter, quiet and loaded | bare physics; selector-only wait |
| bench_lockstep.py | flight RTF; full vs demo navdata; 2x / 4x routes if completed | bare physics loop; x1 |
| bench_tick.py | ground-station tick p50 / p99, quiet and loaded | the previous estimator; quiet |
| bench_console.py | control tick p99, console + WebSocket client | same flight, no client; no console |
| bench_fuzz.py | crashes / hangs / RSS, 20k fuzzed cases per decoder | the decoder on its seeds |
| bench_video.py | decode RTF; navdata jitter with camera; tick lateness | real time; grey stream; no video |

Each script runs in its own process, one after the other (they time themselves; running them in
parallel would measure each other). Exit status: the number of scripts that failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent

# (script, arguments, quick arguments)
SCRIPTS: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = (
    ("bench_navdata.py", (), ("--n", "2000")),
    ("bench_at.py", (), ("5000",)),
    ("bench_emulator.py", (), ("--seconds", "5", "--realtime", "1")),
    ("bench_lockstep.py", (), ("--quick",)),
    ("bench_tick.py", (), ("--seconds", "40")),
    ("bench_console.py", (), ("--seconds", "10", "--rounds", "1")),
    ("bench_fuzz.py", (), ("--cases", "2000")),
    ("bench_video.py", (), ("--seconds", "4", "--frames", "150")),
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (noisier figures)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these scripts (e.g. bench_tick)")
    a = ap.parse_args(argv)
    failed = 0
    summary: list[str] = []
    for script, args, quick in SCRIPTS:
        name = script.removesuffix(".py")
        if a.only and name not in a.only and script not in a.only:
            continue
        cmd = [sys.executable, str(BENCH / script), *(quick if a.quick else args)]
        print(f"=== {script} {' '.join(cmd[2:])}".rstrip(), flush=True)
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=BENCH.parent)
        print(proc.stdout, end="" if proc.stdout.endswith("\n") else "\n", flush=True)
        if proc.returncode != 0:
            failed += 1
            tail = proc.stderr.strip().splitlines()[-3:]
            print(f"--- {script} exited {proc.returncode}: {' | '.join(tail)}", flush=True)
        elif proc.stderr.strip():
            print(f"--- {script} stderr: {proc.stderr.strip().splitlines()[-1]}", flush=True)
        summary.append(f"{script:20s} exit {proc.returncode}  {time.perf_counter() - start:6.1f} s")
        summary.extend(
            f"    {line.removeprefix('RATIO ')}"
            for line in proc.stdout.splitlines()
            if line.startswith("RATIO ")
        )
    print("=== summary (RATIO lines: figure / baseline of the same run)")
    print("\n".join(summary))
    return failed


if __name__ == "__main__":
    raise SystemExit(main())
