"""CPU of one benchmark flight through the full protocol stack, and where it goes.

Run: ``.venv/bin/python bench/bench_flight_cpu.py [--flights 5] [--against REF] [--no-profile]``.

* Flies ``groundstation.benchmark.run_episode`` (the ``groundstation benchmark`` episode: lockstep
  backend, emulator with firmware, AT and navdata codecs, fake Motive, NatNet encode and decode,
  estimator, supervisor, controller) for seeds 1..N after one warm-up flight, in a child process,
  and prints the median and least CPU seconds (``time.process_time``: on a shared machine wall time
  measures the neighbours) per flight and flights per CPU-second.
* Baselines in the same run: the bare physics loop of the plant (200 Hz ``step`` + ``sensors``) for
  the same simulated time, and with ``--against REF`` the same flights with the code of git ref
  ``REF`` (e.g. ``main``: before the optimisation), exported with ``git archive`` into a temporary
  directory and flown in a second child process of the same kind, interleaved with this checkout's
  flights so both see the same load. The ratio ``REF CPU / this CPU`` is the speed-up, and both
  must give the same indices for every seed.
* The backend side alone: the seed-1 flight's calls into ``LockstepBackend`` (sends and waits, with
  their times) are recorded, then replayed against a fresh backend in both checkouts, alternating
  one replay each (least CPU of ``--repeat``): the emulator, fake Motive, NatNet encode + decode and
  the wait loop, without the runner, estimator and controller. Deterministic, and far less noisy
  than whole flights.
* The per-component split from cProfile of one flight (inclusive time of each component's entry
  points, so the nested codecs are counted where they are called from; cProfile inflates the call
  overhead of small functions, so the split is a guide, the un-profiled CPU above is the figure).

Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pickle
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from _checkout import JsonWorker, export_ref  # noqa: E402  (re-exported for bench_backend_instructions)

# The lockstep backend side of a flight (emulator, fake Motive, NatNet encode and decode, the
# backend's wait loop) replayed from a recorded call log: the ground station's sends and waits at
# their recorded times. Deterministic, so the replay is the flight's own backend work, without the
# runner, estimator and controller. Executed in this process and in the baseline's child alike.
_REPLAY = r"""
import gc, pickle, time
from groundstation.backends import LockstepBackend
from groundstation.benchmark import EpisodeSpec, design_model_path, plant_path, resolve_profile
from groundstation.mission import load_mission


def episode_sim_options(controller, seed):
    case = EpisodeSpec(case="bench", controller=controller)
    mission = load_mission(case.mission)
    profile, _ = resolve_profile(case.controller)
    return case.sim_options(seed, plant_path(case, design_model_path(case, profile, mission)))


def replay_backend(log_path, controller, seed, repeat):
    with open(log_path, "rb") as fh:
        log = pickle.load(fh)
    best = float("inf")
    poses = navdata = 0
    for _ in range(repeat):
        backend = LockstepBackend(episode_sim_options(controller, seed))
        backend.open()
        clock = backend.clock
        poses = navdata = 0
        gc.collect()  # the same heap state in both checkouts' processes
        t0 = time.process_time()
        for kind, now, a, b in log:
            clock.sleep_until(now)
            if kind == "send":
                backend.send(a, b, now)
            else:
                got = backend.wait(a)
                poses += len(got.poses)
                navdata += len(got.navdata)
        best = min(best, time.process_time() - t0)
        backend.close()
    return {"cpu_s": best, "poses": poses, "navdata": navdata}
"""

# One result per line of JSON on stdout, for one JSON command per line on stdin:
# {"fly": seed} -> {"seed", "cpu_s", "sim_s", "completed", "indices"};
# {"replay": path, "seed": s, "repeat": n} -> {"cpu_s", "poses", "navdata"}.
# Runs inside the checkout under test after _checkout.PRELUDE (its own packages only).
_WORKER = r"""
import json, sys, time
from groundstation.benchmark import EpisodeSpec, run_episode
case = EpisodeSpec(case="bench", controller=sys.argv[2])
ns = {}
exec(sys.argv[3], ns)
for line in sys.stdin:
    cmd = json.loads(line)
    if "replay" in cmd:
        out = ns["replay_backend"](cmd["replay"], sys.argv[2], cmd["seed"], cmd["repeat"])
    else:
        seed = cmd["fly"]
        import gc; gc.collect()
        t0 = time.process_time()
        r = run_episode(case, seed)
        cpu = time.process_time() - t0
        out = {"seed": seed, "cpu_s": cpu, "sim_s": float(r.get("simulated_s", 0.0)),
               "completed": bool(r.get("completed")), "indices": r.get("indices")}
    out["foreign"] = foreign_modules()  # JsonWorker refuses a result computed with another tree's code
    print(json.dumps(out), flush=True)
"""

# Components: (label, file fragments). A component's time is the inclusive time of calls into its
# files from outside them.
COMPONENTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("emulator side (sim_backend: firmware, model, fake Motive, NatNet encode)", ("/sim_backend/",)),
    (
        "  of which NatNet encode (ardrone_proto.natnet)",
        ("natnet.py:encode_frame", "natnet.py:encode_rigid_body_frame", "natnet.py:encode_one_body_frame"),
    ),
    ("NatNet decode + mocap receiver (groundstation.mocap)", ("/groundstation/mocap.py",)),
    ("estimator (groundstation.estimation)", ("/groundstation/estimation.py",)),
    ("LockstepBackend glue (backends.py own time)", ("/groundstation/backends.py",)),
)


class Child(JsonWorker):
    """A worker process flying episodes with one checkout's code."""

    def __init__(self, checkout: Path, controller: str) -> None:
        super().__init__(_WORKER, checkout, controller, _REPLAY)

    def fly(self, seed: int) -> dict[str, Any]:
        return self.ask({"fly": seed})


def record_backend_log(controller: str, seed: int, path: Path) -> None:
    """Fly one episode with a backend that logs the runner's sends and waits (time, arguments)."""
    import groundstation.benchmark as benchmark
    from groundstation.backends import LockstepBackend

    log: list[tuple[str, float, Any, Any]] = []

    class Recording(LockstepBackend):
        def send(self, channel: Any, data: bytes, now: float) -> None:
            log.append(("send", self.clock.now(), channel, bytes(data)))
            super().send(channel, data, now)

        def wait(self, until: float) -> Any:
            log.append(("wait", self.clock.now(), until, None))
            return super().wait(until)

    saved = benchmark.LockstepBackend
    benchmark.LockstepBackend = Recording  # type: ignore[misc]
    try:
        benchmark.run_episode(benchmark.EpisodeSpec(case="bench", controller=controller), seed)
    finally:
        benchmark.LockstepBackend = saved  # type: ignore[misc]
    with path.open("wb") as fh:
        pickle.dump(log, fh)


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


def _summary(rows: list[dict[str, Any]]) -> tuple[float, float, float, str]:
    """(median CPU, min CPU, mean simulated s, "completed k/n") of some flights. The median: one
    flight caught by a neighbour's burst of load must not decide the figure."""
    cpus = [r["cpu_s"] for r in rows]
    done = f"{sum(bool(r['completed']) for r in rows)}/{len(rows)}"
    return statistics.median(cpus), min(cpus), sum(r["sim_s"] for r in rows) / len(rows), done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=3, help="measured flights per checkout (seeds 1..N)")
    ap.add_argument("--controller", default="high_speed", help="controller profile (a benchmark row's)")
    ap.add_argument("--against", metavar="REF", help="git ref to fly as the before-baseline, e.g. main")
    ap.add_argument(
        "--repeat", type=int, default=3, help="replays of the backend side (the least CPU counts)"
    )
    ap.add_argument("--no-profile", action="store_true", help="skip the cProfile component split")
    a = ap.parse_args(argv)
    for name in ("flights", "repeat"):
        if getattr(a, name) < 1:
            print(f"--{name}: expected an integer >= 1", file=sys.stderr)
            return 2
    sys.path.insert(0, str(ROOT))

    with tempfile.TemporaryDirectory(prefix="bench-flight-") as tmp:
        # Both checkouts fly in child processes of the same kind (no parent/child asymmetry).
        mine = Child(ROOT, a.controller)
        child = Child(export_ref(a.against, Path(tmp)), a.controller) if a.against else None
        try:
            mine.fly(99)  # warm-up: imports, caches
            if child is not None:
                child.fly(99)
            here: list[dict[str, Any]] = []
            base: list[dict[str, Any]] = []
            for seed in range(1, a.flights + 1):  # interleaved: both see the same load
                here.append(mine.fly(seed))
                if child is not None:
                    base.append(child.fly(seed))
            log_path = Path(tmp) / "backend-log.pickle"
            record_backend_log(a.controller, 1, log_path)
            # One replay per request, alternating between the checkouts (the least of each side's
            # counts): three in a row on one side let a burst of neighbour load decide the ratio.
            replay = {"replay": str(log_path), "seed": 1, "repeat": 1}
            runs_here: list[dict[str, Any]] = []
            runs_base: list[dict[str, Any]] = []
            for _ in range(a.repeat):
                runs_here.append(mine.ask(replay))
                if child is not None:
                    runs_base.append(child.ask(replay))
            side_here = min(runs_here, key=lambda r: float(r["cpu_s"]))
            side_base = min(runs_base, key=lambda r: float(r["cpu_s"])) if runs_base else None
        finally:
            mine.close()
            if child is not None:
                child.close()

    cpu, cpu_min, sim, done = _summary(here)
    bare = bare_physics(sim)
    print(f"benchmark flight ({a.controller}, cea2012, lockstep full stack), seeds 1..{len(here)}")
    head = ("case", "CPU s median", "min", "flights/CPU-s", "sim s", "completed")
    print("{:46s} {:>12s} {:>7s} {:>13s} {:>7s} {:>9s}".format(*head))
    row = "{:46s} {:12.3f} {:7.3f} {:13.3f} {:7.1f} {:>9s}"
    print(row.format("this checkout", cpu, cpu_min, 1.0 / cpu, sim, done))
    if base:
        bcpu, bmin, bsim, bdone = _summary(base)
        print(row.format(f"baseline: git ref {a.against}", bcpu, bmin, 1.0 / bcpu, bsim, bdone))
    print(row.format("baseline: bare physics, same sim time", bare, bare, 1.0 / bare, sim, "-"))
    print(f"RATIO flights_per_cpu_s {1.0 / cpu:.3f} (median; {1.0 / cpu_min:.3f} for the least CPU)")
    if base:
        same = all(h["indices"] == b["indices"] for h, b in zip(here, base, strict=True))
        print(f"same indices (d_mean, d_max, route time, GPP) as {a.against} for every seed: {same}")
        print(
            f"RATIO speedup_vs_{a.against} {bcpu / cpu:.3f} (median CPU/flight; {bmin / cpu_min:.3f} least)"
        )
    print(f"RATIO flight_cpu_vs_bare_physics {cpu / bare:.1f}")

    print(
        f"\nbackend side of the seed-1 flight replayed from its call log (emulator, fake Motive, NatNet"
        f" encode + decode, LockstepBackend.wait), least CPU of {a.repeat}"
    )
    counts = f"{side_here['navdata']} navdata, {side_here['poses']} poses"
    print(f"  this checkout: {side_here['cpu_s']:.3f} s ({counts})")
    if side_base is not None:
        print(
            f"  git ref {a.against}: {side_base['cpu_s']:.3f} s ({side_base['navdata']} navdata,"
            f" {side_base['poses']} poses)"
        )
        print(f"RATIO backend_side_speedup_vs_{a.against} {side_base['cpu_s'] / side_here['cpu_s']:.3f}")
    share = 100 * side_here["cpu_s"] / cpu_min
    result: dict[str, object] = {
        "flights_per_cpu_s": round(1.0 / cpu, 3),
        "flight_cpu_s": round(cpu, 3),
        "flight_cpu_vs_bare_physics": round(cpu / bare, 2),
        "backend_share_pct": round(share, 1),
    }
    if base:
        result["speedup_vs_baseline"] = round(bcpu / cpu, 3)
    print(f"  share of this checkout's flight: {share:.0f} % (of the least flight CPU)")

    if not a.no_profile:
        total, rows = component_split(a.controller, 1)
        print(f"\ncProfile split of one flight (seed 1; {total:.2f} s under the profiler)")
        for label, t in rows:
            print(f"  {label:76s} {t:6.2f} s {100 * t / total:5.1f} %")
    print("RESULT " + json.dumps(result))  # bench/run_all.py's contract
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
