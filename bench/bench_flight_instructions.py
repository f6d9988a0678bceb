"""Instructions of one whole benchmark flight (full protocol stack), this checkout vs a git ref.

Run: ``.venv/bin/python bench/bench_flight_instructions.py --against REF [--seed 1]
[--controller high_speed]``.

CPU seconds of a flight swing ~2x with the load of this shared machine (``bench_flight_cpu.py``
takes medians for that); instructions do not. In each checkout a child flies the
``groundstation benchmark`` episode once to warm up (imports, memoised discretisations), then the
measured seed under valgrind's callgrind with instrumentation switched on
(``callgrind_control -i on``) only around that flight: the count is the flight's own (runner,
estimator, supervisor, controller, adaptation, link codecs, emulator, fake Motive, NatNet), without
the interpreter's start-up and imports. Both checkouts must give the same indices (printed).
Minutes per checkout.

Prints ``RATIO flight_instructions_speedup_vs_REF``. Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))

from _checkout import PRELUDE, callgrind_window, export_ref  # noqa: E402

# Flies seed 99 (warm-up) then argv[2] in the checkout argv[1]; prints READY before the measured
# flight and waits for the file argv[4]; prints the indices after it and waits for argv[5].
_CHILD = r"""
import gc, json, os, sys, time
from groundstation.benchmark import EpisodeSpec, run_episode
case = EpisodeSpec(case="bench", controller=sys.argv[3])
def wait_for(path):
    while not os.path.exists(path):
        time.sleep(0.05)
run_episode(case, 99)
gc.collect()
print("READY", flush=True)
wait_for(sys.argv[4])
r = run_episode(case, int(sys.argv[2]))
out = {"completed": bool(r.get("completed")), "indices": r.get("indices"), "foreign": foreign_modules()}
print(json.dumps(out), flush=True)
wait_for(sys.argv[5])
"""


def count(checkout: Path, seed: int, controller: str, work: Path) -> tuple[int, dict[str, object]]:
    """Instructions of one warm flight in ``checkout``, and its result."""
    go, stop, out = work / "go", work / "stop", work / "callgrind.out"
    cmd = [
        "valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
        sys.executable, "-c", PRELUDE + _CHILD, str(checkout), str(seed), controller, str(go), str(stop),
    ]  # fmt: skip
    collected, line = callgrind_window(cmd, checkout, go, stop, timeout_s=900)
    if not line.startswith("{"):
        raise RuntimeError("the flight child failed")
    result = json.loads(line)
    if result.pop("foreign"):
        raise RuntimeError(f"the flight child for {checkout} ran modules of another tree")
    return collected, result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REF", required=True, help="git ref to compare with, e.g. main")
    ap.add_argument("--controller", default="high_speed", help="controller profile of the flight")
    ap.add_argument("--seed", type=int, default=1, help="seed of the measured flight")
    args = ap.parse_args(argv)
    for tool in ("valgrind", "callgrind_control"):
        if shutil.which(tool) is None:
            print(f"{tool} is not installed", file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        baseline = export_ref(args.against, work)
        t0 = time.monotonic()
        this, r_this = count(ROOT, args.seed, args.controller, work)
        ref, r_ref = count(baseline, args.seed, args.controller, work)
    print(
        f"seed-{args.seed} {args.controller} benchmark flight, full stack, one warm flight (callgrind, "
        f"{time.monotonic() - t0:.0f} s)"
    )
    print(f"  this checkout: {this / 1e6:10.1f} M instructions")
    print(f"  {args.against}: {ref / 1e6:10.1f} M instructions")
    print(f"same result (completed, indices) as {args.against}: {r_this == r_ref}")
    print(f"RATIO flight_instructions_speedup_vs_{args.against} {ref / this:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
