"""CPU of one benchmark flight through the full protocol stack, and where it goes.

Run: ``/work/venv/bin/python bench/bench_flight_cpu.py [--flights 3] [--against REF] [--no-profile]``.

* Flies ``groundstation.benchmark.run_episode`` (the ``groundstation benchmark`` episode: lockstep
  backend, emulator with firmware, AT and navdata codecs, fake Motive, NatNet encode and decode,
  estimator, supervisor, controller) for seeds 1..N after one warm-up flight, and prints the CPU
  seconds (``time.process_time``: on a shared machine wall time measures the neighbours) per flight
  and flights per CPU-second.
* Baselines in the same run: the bare physics loop of the plant (200 Hz ``step`` + ``sensors``) for
  the same simulated time, and with ``--against REF`` the same flights with the code of git ref
  ``REF`` (e.g. ``main``: before the optimisation), exported with ``git archive`` into a temporary
  directory and flown in a child process, interleaved with this checkout's flights so both see the
  same load. The ratio ``REF CPU / this CPU`` is the speed-up.
* The per-component split from cProfile of one flight (inclusive time of each component's entry
  points, so the nested codecs are counted where they are called from; cProfile inflates the call
  overhead of small functions, so the split is a guide, the un-profiled CPU above is the figure).

Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

# One flight per line of JSON on stdout: {"seed": s, "cpu_s": c, "sim_s": d, "completed": b}.
# Runs inside the checkout under test (its own packages first on sys.path).
_WORKER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
from groundstation.benchmark import EpisodeSpec, run_episode
case = EpisodeSpec(case="bench", controller=sys.argv[2])
for line in sys.stdin:
    seed = int(line)
    t0 = time.process_time()
    r = run_episode(case, seed)
    cpu = time.process_time() - t0
    print(json.dumps({"seed": seed, "cpu_s": cpu, "sim_s": float(r.get("simulated_s", 0.0)),
                      "completed": bool(r.get("completed")), "indices": r.get("indices")}), flush=True)
"""

# Components: (label, file fragments). A component's time is the inclusive time of calls into its
# files from outside them.
COMPONENTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("emulator side (sim_backend: firmware, model, fake Motive, NatNet encode)", ("/sim_backend/",)),
    (
        "  of which NatNet encode (ardrone_proto.natnet)",
        ("natnet.py:encode_frame", "natnet.py:encode_rigid_body_frame"),
    ),
    ("NatNet decode + mocap receiver (groundstation.mocap)", ("/groundstation/mocap.py",)),
    ("estimator (groundstation.estimation)", ("/groundstation/estimation.py",)),
    ("LockstepBackend glue (backends.py own time)", ("/groundstation/backends.py",)),
)


class Child:
    """A worker process flying episodes with another checkout's code."""

    def __init__(self, checkout: Path, controller: str) -> None:
        env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _WORKER, str(checkout), controller],
            cwd=checkout,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )

    def fly(self, seed: int) -> dict[str, Any]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"{seed}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("the baseline worker exited")
        result: dict[str, Any] = json.loads(line)
        return result

    def close(self) -> None:
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()
            self.proc.wait(timeout=30)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()


def export_ref(ref: str, dest: Path) -> Path:
    """The tree of git ``ref`` of this repository, unpacked under ``dest``."""
    archive = dest / "ref.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "-C", str(ROOT), "archive", ref], stdout=fh, check=True)
    out = dest / "tree"
    with tarfile.open(archive) as tar:
        tar.extractall(out, filter="data")
    return out


def fly_here(controller: str, seed: int) -> dict[str, Any]:
    from groundstation.benchmark import EpisodeSpec, run_episode

    t0 = time.process_time()
    r = run_episode(EpisodeSpec(case="bench", controller=controller), seed)
    cpu = time.process_time() - t0
    return {
        "seed": seed,
        "cpu_s": cpu,
        "sim_s": float(r["simulated_s"]),
        "completed": r["completed"],
        "indices": json.loads(json.dumps(r["indices"])),  # as the worker's JSON gives them
    }


def bare_physics(sim_s: float) -> float:
    """CPU seconds of the benchmark plant (simplified, its default design model) alone, 200 Hz."""
    from groundstation.benchmark import EpisodeSpec
    from sim_backend.models.common import VehicleInput

    emu = EpisodeSpec(case="bench").sim_options(1).build_emulator()
    m = emu.model
    m.reset(z_m=1.0)
    vin = VehicleInput(-0.1, 0.1, 0.0, 0.0, hover=False, motors_on=True)
    t0 = time.process_time()
    for _ in range(round(sim_s / 0.005)):
        m.step(0.005, vin)
        m.sensors()
    return time.process_time() - t0


def component_split(controller: str, seed: int) -> tuple[float, list[tuple[str, float]]]:
    from groundstation.benchmark import EpisodeSpec, run_episode

    prof = cProfile.Profile()
    prof.enable()
    run_episode(EpisodeSpec(case="bench", controller=controller), seed)
    prof.disable()
    stats: dict[Any, Any] = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    total = sum(v[2] for v in stats.values())

    def key(func: tuple[str, int, str]) -> str:
        return f"{func[0]}:{func[2]}"

    rows = []
    for label, parts in COMPONENTS:

        def inside(func: tuple[str, int, str], parts: tuple[str, ...] = parts) -> bool:
            return any(p in key(func) for p in parts)

        if label.startswith("LockstepBackend"):
            t = sum(v[2] for f, v in stats.items() if inside(f))  # own time only
        else:
            t = sum(
                ct
                for f, (_cc, _nc, _tt, _ct, callers) in stats.items()
                if inside(f)
                for caller, (_c2, _n2, _t2, ct) in callers.items()
                if not inside(caller)
            )
        rows.append((label, t))
    return total, rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=3, help="measured flights per checkout (seeds 1..N)")
    ap.add_argument("--controller", default="high_speed", help="controller profile (a benchmark row's)")
    ap.add_argument("--against", metavar="REF", help="git ref to fly as the before-baseline, e.g. main")
    ap.add_argument("--no-profile", action="store_true", help="skip the cProfile component split")
    a = ap.parse_args(argv)
    if a.flights < 1:
        print("--flights: expected an integer >= 1", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))

    with tempfile.TemporaryDirectory(prefix="bench-flight-") as tmp:
        child = Child(export_ref(a.against, Path(tmp)), a.controller) if a.against else None
        try:
            fly_here(a.controller, 99)  # warm-up: imports, caches
            if child is not None:
                child.fly(99)
            here: list[dict[str, Any]] = []
            base: list[dict[str, Any]] = []
            for seed in range(1, a.flights + 1):
                here.append(fly_here(a.controller, seed))
                if child is not None:
                    base.append(child.fly(seed))
        finally:
            if child is not None:
                child.close()

    cpu = sum(r["cpu_s"] for r in here) / len(here)
    sim = sum(r["sim_s"] for r in here) / len(here)
    bare = bare_physics(sim)
    print(f"benchmark flight ({a.controller}, cea2012, lockstep full stack), {len(here)} seeds")
    print(f"{'case':46s} {'CPU s/flight':>12s} {'flights/CPU-s':>13s} {'sim s':>7s} {'completed':>9s}")
    row = "{:46s} {:12.3f} {:13.3f} {:7.1f} {:>9s}"
    done = f"{sum(bool(r['completed']) for r in here)}/{len(here)}"
    print(row.format("this checkout", cpu, 1.0 / cpu, sim, done))
    if base:
        bcpu = sum(r["cpu_s"] for r in base) / len(base)
        bsim = sum(r["sim_s"] for r in base) / len(base)
        bdone = f"{sum(bool(r['completed']) for r in base)}/{len(base)}"
        print(row.format(f"baseline: git ref {a.against}", bcpu, 1.0 / bcpu, bsim, bdone))
    print(row.format("baseline: bare physics, same sim time", bare, 1.0 / bare, sim, "-"))
    print(f"RATIO flights_per_cpu_s {1.0 / cpu:.3f}")
    if base:
        same = all(h["indices"] == b["indices"] for h, b in zip(here, base, strict=True))
        print(f"same indices (d_mean, d_max, route time, GPP) as {a.against} for every seed: {same}")
        print(f"RATIO speedup_vs_{a.against} {bcpu / cpu:.3f} ({a.against} CPU / this CPU per flight)")
    print(f"RATIO flight_cpu_vs_bare_physics {cpu / bare:.1f}")
    for r in here + base:
        if not r["completed"]:
            print(f"note: seed {r['seed']} did not complete", file=sys.stderr)

    if not a.no_profile:
        total, rows = component_split(a.controller, 1)
        print(f"\ncProfile split of one flight (seed 1; {total:.2f} s under the profiler)")
        for label, t in rows:
            print(f"  {label:76s} {t:6.2f} s {100 * t / total:5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
