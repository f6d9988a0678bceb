"""Sweep throughput: flights per CPU-second on the ``model`` backend against ``lockstep``, same run.

Run: ``.venv/bin/python bench/bench_model_backend.py [--flights N] [--repeat R] [--against REF]``.

Flies the first ``N`` cases of the quick evaluation set (held-out plants, mocap latency / 30 Hz,
navdata noise, wind, Wi-Fi delay, loss) with the evaluation seeds, each case on both backends one
after the other (so a load spike on this shared machine hits both alike; with ``--repeat R`` each
case ``R`` times per backend, interleaved, keeping the fastest flight of each), through
:func:`groundstation.benchmark.run_episode` exactly as ``benchmark --evaluation [--backend model]``
flies them. Prints, per backend, CPU seconds (``time.process_time``: on a shared machine wall time
measures the neighbours) and flights per CPU-second, the ratio model / lockstep, and whether the
indices of every pair agree (the equivalence the unit tests assert).

Then where a model-backend flight's time goes: the runner's control tick (estimator, supervisor,
FSM and controller: the code both backends share and neither may skip), the backend's ``wait``
(the plant: firmware, 200 Hz physics, fake Motive, fault queues), and the rest (runner loop, link,
AT/navdata codecs, index bookkeeping). The control tick's share bounds what any plumbing can reach:
``1 / (control CPU per flight)`` flights per CPU-second with a plant that costs nothing.
With ``--against REF`` (e.g. ``main``) the same model-backend flights are also flown with the code
of git ref ``REF`` (``git archive`` into a temporary directory), both checkouts in child processes
of the same kind, interleaved case by case: the ratio ``REF CPU / this CPU`` is the speed-up of a
sweep, and whether both give the same indices is printed.

Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
from _checkout import JsonWorker, export_ref  # noqa: E402

sys.path.insert(0, str(ROOT))  # this checkout, not an installed copy

from groundstation import runner as runner_module  # noqa: E402
from groundstation.backends_model import ModelBackend  # noqa: E402
from groundstation.benchmark import EpisodeSpec, episode_seeds, run_episode  # noqa: E402
from groundstation.evaluation import evaluation_cases  # noqa: E402

_KEYS = ("d_mean_m", "d_max_m", "v_mean_mps")


class _Timer:
    """CPU seconds spent inside one method (wrapped on the class for the bench only)."""

    def __init__(self, owner: type, name: str) -> None:
        self.owner, self.name = owner, name
        self.original: Callable[..., Any] = getattr(owner, name)
        self.seconds = 0.0
        self.calls = 0

    def __enter__(self) -> _Timer:
        original = self.original
        timer = self

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                timer.seconds += time.process_time() - t0
                timer.calls += 1

        setattr(self.owner, self.name, timed)
        return self

    def __exit__(self, *exc: object) -> None:
        setattr(self.owner, self.name, self.original)


def _indices(result: dict[str, Any]) -> tuple[Any, ...]:
    measured = result.get("indices") or {}
    truth = result.get("truth_indices") or {}
    return (
        result["completed"],
        result["waypoints_reached"],
        *(measured.get(k) for k in _KEYS),
        *(truth.get(k) for k in _KEYS),
    )


def _max_diff(a: tuple[Any, ...], b: tuple[Any, ...]) -> float:
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        if isinstance(x, float) and isinstance(y, float):
            worst = max(worst, abs(x - y))
        elif x != y:
            return float("inf")
    return worst


# One JSON result per line on stdout for one JSON command per line on stdin: {"fly": i, "repeat": r}
# -> {"cpu_s": least CPU of r flights of quick case i on the model backend, "indices": [...]}.
# Runs inside the checkout under test after _checkout.PRELUDE (its own packages only).
_WORKER = r"""
import dataclasses, gc, json, sys, time
from groundstation.benchmark import EpisodeSpec, episode_seeds, run_episode
from groundstation.evaluation import evaluation_cases
cases = [c for c in evaluation_cases(quick=True) if "unseen:" not in c.case]  # held out: never flown
(seed,) = episode_seeds(2013, 1)
run_episode(EpisodeSpec(case="warm-up", controller="high_speed", backend="model"), 0)
for line in sys.stdin:
    cmd = json.loads(line)
    spec = dataclasses.replace(cases[cmd["fly"]], backend="model")
    best = float("inf")
    for _ in range(cmd["repeat"]):
        gc.collect()
        t0 = time.process_time()
        r = run_episode(spec, seed)
        best = min(best, time.process_time() - t0)
    m, t = r.get("indices") or {}, r.get("truth_indices") or {}
    keys = ("d_mean_m", "d_max_m", "v_mean_mps")
    out = [r["completed"], r["waypoints_reached"], *(m.get(k) for k in keys), *(t.get(k) for k in keys)]
    print(json.dumps({"cpu_s": best, "indices": out, "foreign": foreign_modules()}), flush=True)
"""


class _Child(JsonWorker):
    """A worker process flying model-backend cases with one checkout's code."""

    def __init__(self, checkout: Path) -> None:
        super().__init__(_WORKER, checkout)

    def fly(self, index: int, repeat: int) -> dict[str, Any]:
        return self.ask({"fly": index, "repeat": repeat})


def _against(ref: str, flights: int, repeat: int) -> dict[str, Any]:
    """Model-backend CPU of the first ``flights`` quick cases, this checkout against git ``ref``."""
    with tempfile.TemporaryDirectory(prefix="bench-model-") as tmp:
        tree = export_ref(ref, Path(tmp))
        here, base = _Child(ROOT), _Child(tree)
        try:
            cpu = {"here": 0.0, "base": 0.0}
            same = True
            for i in range(flights):  # interleaved: a load spike hits both alike
                a, b = here.fly(i, repeat), base.fly(i, repeat)
                cpu["here"] += a["cpu_s"]
                cpu["base"] += b["cpu_s"]
                same = same and a["indices"] == b["indices"]
        finally:
            here.close()
            base.close()
    print(f"model backend, this checkout against {ref} ({flights} quick cases, least of {repeat}):")
    for name, label in (("here", "this checkout"), ("base", ref)):
        print(
            f"  {label:14s}: {cpu[name] / flights:5.3f} CPU s per flight, "
            f"{flights / cpu[name]:5.2f} flights per CPU-s"
        )
    print(
        f"  speed-up {ref} CPU / this CPU: {cpu['base'] / cpu['here']:.2f}x; "
        f"same indices for every case: {same}"
    )
    return {"speedup_vs_ref": round(cpu["base"] / cpu["here"], 3), "same_indices_as_ref": same}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--flights", type=int, default=6, help="evaluation cases flown on each backend")
    parser.add_argument(
        "--repeat", type=int, default=1, help="fly each case this often per backend; keep the fastest"
    )
    parser.add_argument("--against", metavar="REF", help="also fly the model backend with git ref REF's code")
    args = parser.parse_args(argv)
    compared = _against(args.against, max(1, args.flights), max(1, args.repeat)) if args.against else {}
    # Cases named "unseen:" are the held-out group: never flown here.
    cases = [c for c in evaluation_cases(quick=True) if "unseen:" not in c.case][: max(1, args.flights)]
    (seed,) = episode_seeds(2013, 1)
    run_episode(EpisodeSpec(case="warm-up", controller="high_speed", backend="model"), 0)  # imports, caches
    cpu = {"lockstep": 0.0, "model": 0.0}  # per case: the fastest of --repeat flights
    worst = 0.0
    for case in cases:
        best = {"lockstep": float("inf"), "model": float("inf")}
        results = {}
        for _ in range(max(1, args.repeat)):
            for backend in ("lockstep", "model"):  # interleaved: a load spike hits both alike
                spec = dataclasses.replace(case, backend=backend)
                t0 = time.process_time()
                results[backend] = run_episode(spec, seed)
                best[backend] = min(best[backend], time.process_time() - t0)
        for backend, seconds in best.items():
            cpu[backend] += seconds
        worst = max(worst, _max_diff(_indices(results["lockstep"]), _indices(results["model"])))
    n = len(cases)
    rate = {b: n / s for b, s in cpu.items()}
    print(f"flights per backend: {n} (quick evaluation set, seed {seed})")
    for b in ("lockstep", "model"):
        print(
            f"  {b:8s}: {cpu[b]:7.2f} CPU s, {cpu[b] / n:5.2f} CPU s per flight, "
            f"{rate[b]:5.2f} flights per CPU-s"
        )
    print(f"  ratio model / lockstep: {rate['model'] / rate['lockstep']:.2f}x")
    result = {
        "model_flights_per_cpu_s": round(rate["model"], 3),
        "lockstep_flights_per_cpu_s": round(rate["lockstep"], 3),
        "model_vs_lockstep": round(rate["model"] / rate["lockstep"], 3),
        "index_max_abs_diff": worst,
        **compared,
    }
    print(
        "  indices (completed, checkpoints, d_mean, d_max, v_mean; measured and true): "
        f"max |diff| {worst:.3g}"
    )

    # Where a model flight's time goes, on the same cases.
    with (
        _Timer(runner_module.FlightRunner, "_control_tick") as control,
        _Timer(ModelBackend, "wait") as wait,
    ):
        t0 = time.process_time()
        for case in cases:
            run_episode(dataclasses.replace(case, backend="model"), seed)
        total = time.process_time() - t0
    rest = total - control.seconds - wait.seconds
    print(f"model flight breakdown ({total / n:.2f} CPU s per flight):")
    print(
        f"  control tick (estimator, supervisor, FSM, controller): {control.seconds / total:5.1%}"
        f"  ({control.calls // n} ticks per flight, "
        f"{1e6 * control.seconds / max(1, control.calls):.0f} us each)"
    )
    print(
        f"  backend wait (plant: firmware, physics, fake Motive, fault queues): {wait.seconds / total:5.1%}"
    )
    print(f"  rest (runner loop, link, AT/navdata codecs, indices): {rest / total:5.1%}")
    print(f"  ceiling with a free plant and free plumbing: {n / control.seconds:.2f} flights per CPU-s")
    result["model_ceiling_flights_per_cpu_s"] = round(n / control.seconds, 3)
    print("RESULT " + json.dumps(result))  # bench/run_all.py's contract
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
