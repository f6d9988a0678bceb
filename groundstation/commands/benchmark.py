"""``groundstation benchmark``: the paper's Table 2, the robustness study and the physical limit.

Flies the mission in lockstep through the whole protocol stack, many times, on a process pool (or a
Dask cluster), and writes ``benchmark.json``, ``benchmark.md`` and PNG plots to ``--out``.
Exit 0 when every flight ran (the results, good or bad, are in the files); 2 on bad usage.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from groundstation.benchmark import DEFAULT_MISSION, BenchmarkConfig, dask_available, run_benchmark
from groundstation.errors import UserError


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "benchmark",
        help="reproduce the paper's Table 2, the robustness study and the route-time bound (lockstep)",
        description=(
            "Fly the CEA 2012 route in lockstep for each row of the paper's Table 2 (with sensor noise "
            "and link delay), the robustness cases of its section 4.2 plus Wi-Fi delay, wind and "
            "navdata loss; write a Markdown and JSON table and plots."
        ),
    )
    parser.add_argument(
        "--mission", default=DEFAULT_MISSION, help="mission: a shipped name or a YAML path (default cea2012)"
    )
    parser.add_argument("--runs", type=int, default=5, help="seeded runs per Table 2 row (default 5)")
    parser.add_argument("--robust-runs", type=int, default=1, help="seeded runs per robustness case")
    parser.add_argument("--out", type=Path, default=Path("benchmark-results"), help="output directory")
    parser.add_argument("--executor", choices=("local", "dask"), default="local", help="process pool or Dask")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--scheduler", help="Dask scheduler address (default: a LocalCluster)")
    parser.add_argument("--quick", action="store_true", help="few robustness cases, one profile")
    parser.add_argument("--seed", type=int, default=2012, help="master seed (numpy SeedSequence)")
    parser.add_argument(
        "--combinations", type=int, default=16, help="sign combinations of the ±5 %% LTI changes (max 128)"
    )
    parser.add_argument(
        "--robust-profiles",
        default="high_speed,high_precision",
        help="comma-separated controller profiles of the robustness study",
    )
    parser.add_argument(
        "--quirk",
        action="store_true",
        help="tabulate the kit's signed distance on vertical segments (default: the true distance)",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument(
        "--evaluation",
        action="store_true",
        help="fly the evaluation set instead (held-out plants and conditions, both profiles; "
        "--quick: one case per kind; --robust-runs: runs per case)",
    )
    parser.set_defaults(func=run)


def _run_evaluation(args: argparse.Namespace) -> int:
    from groundstation.evaluation import EvaluationConfig, run_evaluation

    config = EvaluationConfig(
        out_dir=args.out,
        mission=args.mission,
        runs=args.robust_runs,
        quick=args.quick,
        executor=args.executor,
        workers=args.workers,
        scheduler=args.scheduler,
    )
    start = time.perf_counter()
    summary = run_evaluation(config, progress=lambda msg: print(msg, file=sys.stderr))
    print(f"wrote {args.out / 'evaluation.md'} in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    print((args.out / "evaluation.md").read_text(encoding="utf-8"))
    stable = sum(1 for r in summary["rows"] if r["stable"] == r["runs"])
    print(f"evaluation: {stable}/{len(summary['rows'])} cases stable", file=sys.stderr)
    return 0


def run(args: argparse.Namespace) -> int:
    for name in ("runs", "robust_runs", "workers", "combinations"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')}: got {getattr(args, name)}, expected at least 1")
    profiles = tuple(p.strip() for p in str(args.robust_profiles).split(",") if p.strip())
    if not profiles:
        raise UserError("--robust-profiles: expected at least one profile name")
    if args.executor == "dask" and not dask_available():
        raise UserError("--executor dask needs the optional extra: pip install .[dask]")
    if args.evaluation:
        return _run_evaluation(args)
    config = BenchmarkConfig(
        out_dir=args.out,
        mission=args.mission,
        runs=args.runs,
        robust_runs=args.robust_runs,
        quick=args.quick,
        executor=args.executor,
        workers=args.workers,
        scheduler=args.scheduler,
        seed=args.seed,
        combinations=args.combinations,
        robust_profiles=profiles,
        quirk=args.quirk,
        plots=not args.no_plots,
        # Quick mode: a coarser bound (60 steps: ~1 s, ~0.2 s above the 120-step value).
        bound_steps=60 if args.quick else 120,
    )
    start = time.perf_counter()
    summary = run_benchmark(config, progress=lambda msg: print(msg, file=sys.stderr))
    wall = time.perf_counter() - start
    print(
        f"wrote {args.out / 'benchmark.md'} and {args.out / 'benchmark.json'} in {wall:.1f} s",
        file=sys.stderr,
    )
    print((args.out / "benchmark.md").read_text(encoding="utf-8"))
    stable = sum(1 for r in summary["robustness"] if r["stable"] == r["runs"])
    print(f"robustness: {stable}/{len(summary['robustness'])} cases stable", file=sys.stderr)
    return 0
