"""The ground station's share of a lockstep benchmark flight's CPU, this tree against a git revision.

Run: ``.venv/bin/python bench/bench_gs_share.py [--against REV] [--flights 3] [--rounds 2]``.

Each tree (this checkout, and ``REV`` extracted with ``git archive`` into a temporary directory)
flies ``--flights`` cea2012 high_speed benchmark flights (``groundstation.benchmark.run_episode``,
full protocol stack, lockstep) in its own process after one warm-up flight, with the thread's CPU
time accumulated per component: the runner's tick, the backend's wait (the emulator and the mocap
server: not the ground station), the control tick, the estimator (step, ahead), the controller,
the supervisor and the benchmark's index bookkeeping. The trees alternate ``--rounds`` times (the
machine is shared; its speed drifts). Prints per-flight seconds and ``RATIO current / baseline``
lines; ``ground station`` is the runner's tick minus the backend's wait, also given per second of
the backend's CPU (which cancels the machine's drift when the backend code is the same in both
trees). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Runs in the tree under test (its path is argv[1]): wraps methods with CPU timers, flies, prints JSON.
CHILD = r"""
import collections, functools, json, sys, time
sys.path.insert(0, sys.argv[1])
import groundstation.backends as BK
import groundstation.benchmark as B
import groundstation.control.controller as C
import groundstation.estimation as E
import groundstation.runner as R
import groundstation.safety as S
assert B.__file__.startswith(sys.argv[1]), B.__file__
acc = collections.Counter()
clock = time.thread_time_ns
def wrap(cls, name, label):
    f = getattr(cls, name)
    @functools.wraps(f)
    def timed(*a, **k):
        t = clock()
        try:
            return f(*a, **k)
        finally:
            acc[label] += clock() - t
    setattr(cls, name, timed)
wrap(R.FlightRunner, "_tick", "runner tick")
wrap(BK.LockstepBackend, "wait", "backend wait (emulator, mocap)")
wrap(R.FlightRunner, "_control_tick", "control tick")
wrap(E.Estimator, "step", "estimator step")
wrap(E.Estimator, "ahead", "estimator ahead")
wrap(C.TrajectoryController, "step", "controller step")
wrap(S.Supervisor, "update", "supervisor update")
wrap(R.FlightRunner, "_competition_sample", "index bookkeeping")
case = B.EpisodeSpec(case="share", controller="high_speed")
B.run_episode(case, 1)
acc.clear()
n = int(sys.argv[2])
t = time.process_time()
done = 0
for i in range(n):
    done += bool(B.run_episode(case, 2 + i)["completed"])
out = {k: v / n / 1e9 for k, v in acc.items()}
out["flight (process CPU)"] = (time.process_time() - t) / n
out["completed"] = done
print(json.dumps(out))
"""


def fly(tree: Path, flights: int) -> dict[str, float]:
    run = subprocess.run(
        [sys.executable, "-c", CHILD, str(tree), str(flights)],
        cwd=tree,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    if run.returncode != 0:
        raise SystemExit(f"error: the flights in {tree} failed:\n{run.stderr[-2000:]}")
    result: dict[str, float] = json.loads(run.stdout.strip().splitlines()[-1])
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--against", default="main", help="git revision of the baseline (default: main)")
    ap.add_argument("--flights", type=int, default=3, help="flights per tree and round")
    ap.add_argument("--rounds", type=int, default=2, help="alternations of the two trees")
    a = ap.parse_args(argv)
    if a.flights < 1 or a.rounds < 1:
        print("error: --flights/--rounds: expected at least 1", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="gs-share-") as tmp:
        base = Path(tmp)
        archive = subprocess.run(
            ["git", "-C", str(ROOT), "archive", a.against], capture_output=True, check=False
        )
        if archive.returncode != 0:
            print(f"error: --against: git archive {a.against!r} failed: {archive.stderr.decode()[:200]}")
            return 2
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
        totals: dict[str, dict[str, float]] = {"current": {}, "baseline": {}}
        for _ in range(a.rounds):
            for kind, tree in (("baseline", base), ("current", ROOT)):
                for key, value in fly(tree, a.flights).items():
                    totals[kind][key] = totals[kind].get(key, 0.0) + value / a.rounds
    for kind in totals:
        t = totals[kind]
        t["ground station (tick - wait)"] = t["runner tick"] - t["backend wait (emulator, mocap)"]
    cur, base_t = totals["current"], totals["baseline"]
    print(f"{a.rounds} x {a.flights} flights per tree; baseline: {a.against}; CPU seconds per flight")
    print(f"{'component':34s} {'baseline':>9s} {'current':>9s}")
    for key in sorted(cur, key=lambda k: -base_t.get(k, 0.0)):
        if key == "completed":
            continue
        print(f"{key:34s} {base_t.get(key, 0.0):9.3f} {cur[key]:9.3f}")
    done = f"baseline {base_t['completed']:.0f}, current {cur['completed']:.0f}"
    print(f"completed flights per round: {done}")
    gs, wait = "ground station (tick - wait)", "backend wait (emulator, mocap)"
    for kind, t in (("baseline", base_t), ("current", cur)):
        share = 100.0 * t[gs] / t["flight (process CPU)"]
        print(f"{kind}: the ground station is {share:.0f} % of a flight's CPU")
    for key in (
        "flight (process CPU)",
        "ground station (tick - wait)",
        "control tick",
        "estimator step",
        "estimator ahead",
        "controller step",
        "supervisor update",
        "backend wait (emulator, mocap)",
    ):
        if base_t.get(key):
            name = key.split(" (")[0].replace(" ", "_")
            print(f"RATIO {name}_current_over_baseline {cur[key] / base_t[key]:.2f}")
    # The machine's speed drifts between the runs; when the backend (emulator, mocap server) is the
    # same code in both trees, the ground station's CPU per second of backend CPU cancels it.
    norm = (cur[gs] / cur[wait]) / (base_t[gs] / base_t[wait])
    print(f"RATIO ground_station_per_backend_cpu_current_over_baseline {norm:.2f} (same backend code)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
