"""Sweep throughput: flights per CPU-second on the ``model`` backend against ``lockstep``, same run.

Run: ``.venv/bin/python bench/bench_model_backend.py [--flights N] [--repeat R]``.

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
Nothing is asserted (not a test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--flights", type=int, default=6, help="evaluation cases flown on each backend")
    parser.add_argument(
        "--repeat", type=int, default=1, help="fly each case this often per backend; keep the fastest"
    )
    args = parser.parse_args(argv)
    cases = evaluation_cases(quick=True)[: max(1, args.flights)]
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
