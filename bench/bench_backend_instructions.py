"""Instructions of the lockstep backend side of one benchmark flight, this checkout vs a git ref.

Run: ``.venv/bin/python bench/bench_backend_instructions.py --against REF [--controller high_speed]``.

CPU seconds of the backend side (``bench_flight_cpu.py``'s replay) swing with the load of a shared
machine; instructions do not. This records the seed-1 benchmark flight's calls into
``LockstepBackend`` (sends and waits with their times, as ``bench_flight_cpu.py`` does), then in
each checkout replays them once to warm up and once more under valgrind's callgrind with
instrumentation switched on (``callgrind_control -i on``) only around the second replay: the
count is the replay's own (emulator, firmware, model, fake Motive, NatNet encode and decode, the
backend's wait loop), without the interpreter's start-up and imports. Minutes per checkout.

Prints ``RATIO backend_instructions_speedup_vs_REF``. Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))  # this checkout's packages (the flight is recorded with them)

from _checkout import PRELUDE, callgrind_window  # noqa: E402
from bench_flight_cpu import _REPLAY, export_ref, record_backend_log  # noqa: E402

# Replays the log twice in the checkout given as argv[1]; prints READY before the second replay
# and waits for the file argv[3], prints DONE after it and waits for argv[4].
_CHILD = r"""
import gc, os, pickle, sys, time
ns = {}
exec(sys.argv[5], ns)
from groundstation.backends import LockstepBackend
with open(sys.argv[2], "rb") as fh:
    log = pickle.load(fh)
def wait_for(path):
    while not os.path.exists(path):
        time.sleep(0.05)
for rep in range(2):
    backend = LockstepBackend(ns["episode_sim_options"](sys.argv[6], 1))
    backend.open()
    clock = backend.clock
    gc.collect()
    if rep == 1:
        print("READY", flush=True)
        wait_for(sys.argv[3])
    for kind, now, a, b in log:
        clock.sleep_until(now)
        if kind == "send":
            backend.send(a, b, now)
        else:
            backend.wait(a)
    if rep == 1:
        print("DONE" if not foreign_modules() else f"FOREIGN {foreign_modules()}", flush=True)
        wait_for(sys.argv[4])
    backend.close()
"""


def count(checkout: Path, log: Path, controller: str, work: Path) -> int:
    """Instructions of one warm replay of ``log`` in ``checkout``."""
    go, stop, out = work / "go", work / "stop", work / "callgrind.out"
    cmd = [
        "valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
        sys.executable, "-c", PRELUDE + _CHILD,
        str(checkout), str(log), str(go), str(stop), _REPLAY, controller,
    ]  # fmt: skip
    collected, done = callgrind_window(cmd, checkout, go, stop, timeout_s=600)
    if done != "DONE":
        raise RuntimeError(f"the replay child failed: {done or 'no output'}")
    return collected


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", metavar="REF", required=True, help="git ref to compare with, e.g. main")
    ap.add_argument("--controller", default="high_speed", help="controller profile of the flight")
    args = ap.parse_args(argv)
    for tool in ("valgrind", "callgrind_control"):
        if shutil.which(tool) is None:
            print(f"{tool} is not installed", file=sys.stderr)
            return 2
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        log = work / "backend_log.pkl"
        record_backend_log(args.controller, 1, log)
        baseline = export_ref(args.against, work)
        t0 = time.monotonic()
        this = count(ROOT, log, args.controller, work)
        ref = count(baseline, log, args.controller, work)
        print(f"backend side of the seed-1 {args.controller} flight, one warm replay (callgrind, "
              f"{time.monotonic() - t0:.0f} s)")  # fmt: skip
        print(f"  this checkout: {this / 1e6:10.1f} M instructions")
        print(f"  {args.against}: {ref / 1e6:10.1f} M instructions")
        print(f"RATIO backend_instructions_speedup_vs_{args.against} {ref / this:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
