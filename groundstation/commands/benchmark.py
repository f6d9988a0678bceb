"""``groundstation benchmark``: the paper's Table 2, the robustness study and the physical limit.

Flies the mission in lockstep through the whole protocol stack, many times, on a process pool (or a
Dask cluster), and writes ``benchmark.json``, ``benchmark.md`` and PNG plots to ``--out``.
Exit 0 when every flight ran (the results, good or bad, are in the files); 2 on bad usage.
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path
from typing import Any

from groundstation.commands._args import int_range, output_dir, progress_enabled, seed
from groundstation.errors import UserError

# Here, not imported from groundstation.benchmark: building the parser must not import the benchmark.
DEFAULT_MISSION = "cea2012"
MAX_COMBINATIONS = 128  # 2**7: the signs of the seven +-5 % LTI changes
log = logging.getLogger("groundstation.benchmark")


def _scheduler_address(text: str) -> str:
    """``[tcp|tls|ws|wss://]HOST:PORT``, checked without importing Dask (reachability: when used)."""
    scheme, sep, rest = text.rpartition("://")
    host, colon, port_text = rest.rpartition(":")
    ok_scheme = not sep or scheme in ("tcp", "tls", "ws", "wss")
    if not (ok_scheme and colon and host and port_text.isdigit() and 1 <= int(port_text) <= 65535):
        raise argparse.ArgumentTypeError(f"got {text!r}, expected a scheduler address like tcp://127.0.0.1:8786")
    return text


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
    parser.add_argument(
        "--runs", type=int_range(1, 1000), default=5, help="seeded runs per Table 2 row (default 5)"
    )
    parser.add_argument(
        "--robust-runs", type=int_range(1, 1000), default=1, help="seeded runs per robustness case"
    )
    parser.add_argument(
        "--out", type=output_dir, default=Path("benchmark-results"), help="output directory (created)"
    )
    parser.add_argument("--executor", choices=("local", "dask"), default="local", help="process pool or Dask")
    parser.add_argument("--workers", type=int_range(1, 256), default=2, help="worker processes (default 2)")
    parser.add_argument(
        "--scheduler",
        type=_scheduler_address,
        help="Dask scheduler address, e.g. tcp://127.0.0.1:8786 (default: a LocalCluster on loopback)",
    )
    parser.add_argument(
        "--backend",
        choices=("lockstep", "model"),
        default="lockstep",
        help="lockstep: the full protocol stack (default); model: mocap frames as objects, for large "
        "sweeps (docs/model_backend.md)",
    )
    parser.add_argument("--quick", action="store_true", help="few robustness cases, one profile")
    parser.add_argument("--seed", type=seed, default=2012, help="master seed (numpy SeedSequence, >= 0)")
    parser.add_argument(
        "--combinations",
        type=int_range(1, MAX_COMBINATIONS),
        default=16,
        help=f"sign combinations of the ±5 %% LTI changes (1..{MAX_COMBINATIONS})",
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
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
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
        backend=args.backend,
    )
    start = time.perf_counter()
    summary = run_evaluation(config, progress=log.info)
    log.info("wrote %s in %.1f s", args.out / "evaluation.md", time.perf_counter() - start)
    print((args.out / "evaluation.md").read_text(encoding="utf-8"))
    stable = sum(1 for r in summary["rows"] if r["stable"] == r["runs"])
    log.info("evaluation: %d/%d cases stable", stable, len(summary["rows"]))
    return 0


def _profiles(text: str) -> tuple[str, ...]:
    """The robustness study's profiles, each a shipped controller's name or a profile file."""
    from groundstation.mission import resolve_controller_path
    from sim_backend.shipped import shipped_names

    profiles = tuple(p.strip() for p in text.split(",") if p.strip())
    if not profiles:
        raise UserError("--robust-profiles: expected at least one profile name")
    from sim_backend.configfile import ConfigFileError

    for name in profiles:
        try:
            path = resolve_controller_path(name)
        except ConfigFileError:
            path = None
        if path is None or not path.is_file():
            raise UserError(
                f"--robust-profiles: no controller profile {name!r}; expected a file or one of "
                f"{', '.join(shipped_names('controllers'))}"
            )
    return profiles


def run(args: argparse.Namespace) -> int:
    from groundstation.benchmark import BenchmarkConfig, dask_available, run_benchmark
    from groundstation.mission import resolve_mission_path

    profiles = _profiles(str(args.robust_profiles))
    resolve_mission_path(args.mission)  # a wrong name or path: exit 2 now, not after the pool started
    if args.executor == "dask" and not dask_available():
        raise UserError("--executor dask needs the optional extra: pip install .[dask]")
    if args.scheduler and args.executor != "dask":
        raise UserError("--scheduler: only with --executor dask")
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
        progress_bars=progress_enabled(args),
        backend=args.backend,
    )
    start = time.perf_counter()
    summary = run_benchmark(config, progress=log.info)
    wall = time.perf_counter() - start
    log.info("wrote %s and %s in %.1f s", args.out / "benchmark.md", args.out / "benchmark.json", wall)
    print((args.out / "benchmark.md").read_text(encoding="utf-8"))
    stable = sum(1 for r in summary["robustness"] if r["stable"] == r["runs"])
    log.info("robustness: %d/%d cases stable", stable, len(summary["robustness"]))
    return 0
