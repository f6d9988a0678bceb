"""``groundstation identify DATA --out MODEL.yaml``: the simplified model identified from flight data.

Reads the competition's 7-column text or a flight log (MCAP), runs the paper's two-step method and
our position refinement (:mod:`groundstation.identify`), writes the best model as a versioned YAML
that :func:`sim_backend.models.simplified.load_simplified_params` loads (with a header saying how
to regenerate it), and optionally a JSON report and a PNG plot. Prints one summary line per model.
A malformed data file is a user error (exit 2, one line).
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any

from groundstation.commands._args import finite_float, input_file, int_range, output_file, progress_enabled
from groundstation.errors import UserError

if TYPE_CHECKING:  # imported by run(): `identify --help` must not import scipy
    from groundstation.identify import IdentificationIndices, IdentificationOptions, IdentificationResult

DEFAULT_PAPER_MODEL = "paper_fig6"
PAPER_TABLE1 = {
    "set1": {"dx_mean_m": 0.41, "dy_mean_m": 0.40, "dx_max_m": 1.61, "dy_max_m": 1.73},
    "set2": {"dx_mean_m": 0.17, "dy_mean_m": 0.33, "dx_max_m": 0.73, "dy_max_m": 1.35},
}


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "identify",
        help="identify the simplified model from flight data (paper section 3.2)",
        description="Identify the simplified model (static maps + G(s) per axis) from step-experiment "
        "flight data: the CEA 7-column text (t x vx y vy RefPitch RefRoll) or a flight log (MCAP).",
    )
    parser.add_argument("data", metavar="DATA", type=input_file, help="data file")
    parser.add_argument(
        "--format",
        choices=("auto", "cea", "flightlog"),
        default="auto",
        help="what DATA is (default auto: an MCAP file is a flight log, anything else CEA text)",
    )
    parser.add_argument(
        "--out", metavar="MODEL.yaml", type=output_file, required=True, help="model file to write"
    )
    parser.add_argument("--report", metavar="FILE.json", type=output_file, help="write a JSON report")
    parser.add_argument("--plot", metavar="FILE.png", type=output_file, help="write a PNG plot")
    parser.add_argument(
        "--test-fraction",
        metavar="F",
        type=finite_float(0.0, 0.9, high_open=True),
        default=0.0,
        help="hold out the final fraction F (0 <= F < 0.9)",
    )
    parser.add_argument("--no-zero-x", action="store_true", help="never fit a zero on the x axis' G(s)")
    parser.add_argument("--no-zero-y", action="store_true", help="never fit a zero on the y axis' G(s)")
    parser.add_argument("--no-refine", action="store_true", help="the paper's two steps only")
    parser.add_argument(
        "--monotone-only", action="store_true", help="refine with a monotone map only (skip the free map)"
    )
    parser.add_argument(
        "--min-run-s",
        type=finite_float(0.0, 600.0, low_open=True),
        default=4.0,
        help="steady-state runs last at least this (s)",
    )
    parser.add_argument(
        "--window-s",
        type=finite_float(0.0, 600.0, low_open=True),
        default=1.5,
        help="steady-state window at a run's end (s)",
    )
    parser.add_argument(
        "--max-nfev", type=int_range(1, 10_000), default=40, help="refinement evaluations per axis"
    )
    parser.add_argument(
        "--sample-time-s",
        type=finite_float(0.001, 10.0),
        default=0.06,
        help="resampling period of a flight log (s)",
    )
    parser.add_argument(
        "--base",
        metavar="MODEL.yaml",
        default=DEFAULT_PAPER_MODEL,
        help="model whose non-planar parts (vertical/yaw loops, noise, battery) are kept, and that is "
        "scored side by side (default: the paper's Fig. 6 model)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def _options(args: argparse.Namespace) -> IdentificationOptions:
    from groundstation.identify import IdentificationOptions

    try:
        return IdentificationOptions(
            min_run_s=args.min_run_s,
            window_s=args.window_s,
            zero_x=not args.no_zero_x,
            zero_y=not args.no_zero_y,
            refine=not args.no_refine,
            refine_monotone=args.monotone_only,
            refine_max_nfev=args.max_nfev,
            test_fraction=args.test_fraction,
        )
    except ValueError as exc:
        raise UserError(f"options: {exc}") from None


def regenerate_command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (for the model file's header)."""
    parts = ["groundstation", "identify", str(args.data)]
    if args.format != "auto":
        parts += ["--format", args.format]
    parts += ["--out", str(args.out)]
    if args.report is not None:
        parts += ["--report", str(args.report)]
    if args.test_fraction:
        parts += ["--test-fraction", repr(args.test_fraction)]
    for flag in ("no_zero_x", "no_zero_y", "no_refine", "monotone_only"):
        if getattr(args, flag):
            parts.append("--" + flag.replace("_", "-"))
    for name, default in (("min_run_s", 4.0), ("window_s", 1.5), ("max_nfev", 40), ("sample_time_s", 0.06)):
        if getattr(args, name) != default:
            parts += ["--" + name.replace("_", "-"), str(getattr(args, name))]
    if str(args.base) != DEFAULT_PAPER_MODEL:
        parts += ["--base", str(args.base)]
    return shlex.join(parts)


def _indices_line(ind: IdentificationIndices) -> str:
    return (
        f"dx_mean {ind.dx_mean_m:.3f} dy_mean {ind.dy_mean_m:.3f} dx_max {ind.dx_max_m:.3f} "
        f"dy_max {ind.dy_max_m:.3f} m, GPP {ind.gpp:.2f}"
    )


def model_yaml(result: IdentificationResult, command: str) -> str:
    """The shipped model as YAML, with a header: how to regenerate it, its scores, the sine maps."""
    import yaml

    from sim_backend.models.simplified import params_to_mapping

    model = result.shipped
    header = [
        "# GENERATED by `groundstation identify` (groundstation/identify.py); do not edit by hand.",
        "# Regenerate from the repository root with:",
        f"#   {command}",
        "# Schema: sim_backend/models/simplified.py (module docstring).",
        f"# Model: {result.shipped_name} (the best GPP of the identified models on the fitted data).",
    ]
    for name, ind in result.full.items():
        header.append(f"#   {name:17s} whole record: {_indices_line(ind)}")
    for name, ind in result.test.items():
        header.append(f"#   {name:17s} held-out part: {_indices_line(ind)}")
    header.append(
        "# Controller inverse (paper: the piecewise sine regressor; a controller profile's map_x/map_y):"
    )
    for ident in (result.x, result.y):
        s = ident.sine
        header.append(
            f"#   map_{ident.axis}: {{amplitude_pos_mps: {s.amplitude_pos_mps:.4f}, freq_pos_per_unit: "
            f"{s.freq_pos_per_unit:.4f}, amplitude_neg_mps: {s.amplitude_neg_mps:.4f}, "
            f"freq_neg_per_unit: {s.freq_neg_per_unit:.4f}}}"
        )
    body = yaml.safe_dump(
        _rounded(params_to_mapping(model)), sort_keys=False, default_flow_style=None, width=100
    )
    return "\n".join(header) + "\n" + body


def _rounded(value: Any) -> Any:
    """Floats to 7 significant digits: readable, and 1e-7 relative changes nothing measurable."""
    if isinstance(value, float):
        return float(f"{value:.7g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def report_data(result: IdentificationResult, command: str, data: Path, total: int) -> dict[str, Any]:
    from groundstation.identify import to_plain
    from sim_backend.models.simplified import params_to_mapping

    axes: dict[str, Any] = {}
    for ident in (result.x, result.y):
        axes[ident.axis] = {
            "steady_state_pairs": to_plain(list(ident.pairs)),
            "interpolant": {"command": list(ident.knots_command), "speed_mps": list(ident.knots_speed_mps)},
            "sine_regressor": to_plain(ident.sine),
            "saturation": ident.saturation,
            "decoupling": to_plain(ident.decoupling),
            "lti_fit": to_plain(ident.lti),
        }
    return {
        "data": str(data),
        "command": command,
        "samples": {"fit": result.fit_stop, "total": total},
        "shipped": result.shipped_name,
        "axes": axes,
        "models": {name: to_plain(params_to_mapping(m)) for name, m in result.models.items()},
        "indices_fit_part": {k: to_plain(v) for k, v in result.train.items()},
        "indices_whole_record": {k: to_plain(v) for k, v in result.full.items()},
        "indices_test_part": {k: to_plain(v) for k, v in result.test.items()},
        "paper_table1": PAPER_TABLE1,
    }


def write_plot(result: IdentificationResult, record: Any, path: Path) -> None:
    """Measured vs simulated speed and position per axis, and the steady-state maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from groundstation.identify import sine_speed
    from sim_backend.models.simplified import simulate_open_loop

    shown = {
        name: result.models[name]
        for name in (result.shipped_name, "paper_method", "paper_fig6")
        if name in result.models
    }
    sims = {
        name: simulate_open_loop(
            m, record.t_s, record.pitch, record.roll, x0_m=float(record.x_m[0]), y0_m=float(record.y_m[0])
        )
        for name, m in shown.items()
    }
    fig, axs = plt.subplots(3, 2, figsize=(16, 12), constrained_layout=True)
    t = record.t_s
    for col, axis in enumerate(("x", "y")):
        ax_v, ax_p, ax_m = axs[0, col], axs[1, col], axs[2, col]
        ax_v.plot(t, record.speed(axis), color="k", lw=0.8, label="measured")
        ax_p.plot(t, record.position(axis), color="k", lw=0.8, label="measured")
        for name, (vx, vy, x, y) in sims.items():
            ax_v.plot(t, vx if axis == "x" else vy, lw=0.8, label=name)
            ax_p.plot(t, x if axis == "x" else y, lw=0.8, label=name)
        if result.fit_stop < len(record):
            for a in (ax_v, ax_p):
                a.axvline(t[result.fit_stop], color="grey", ls="--", lw=1, label="held-out from here")
        ax_v.set(title=f"v{axis}: measured vs open-loop simulation", xlabel="t (s)", ylabel=f"v{axis} (m/s)")
        ax_p.set(title=f"{axis}: measured vs open-loop simulation", xlabel="t (s)", ylabel=f"{axis} (m)")
        ident = result.x if axis == "x" else result.y
        u = np.linspace(-1.0, 1.0, 401)
        pairs = [p for p in ident.pairs]
        ax_m.plot(
            [p.command for p in pairs], [p.speed_mps for p in pairs], "ko", ms=4, label="steady-state pairs"
        )
        ax_m.plot(ident.knots_command, ident.knots_speed_mps, "-", lw=1.2, label="interpolant (paper)")
        ax_m.plot(u, sine_speed(ident.sine, u), "--", lw=1.2, label="sine regressor")
        shipped_axis = result.shipped.x if axis == "x" else result.shipped.y
        if result.shipped_name != "paper_method":
            ax_m.plot(
                shipped_axis.map_command,
                shipped_axis.map_speed_mps,
                ":",
                lw=1.2,
                label=f"interpolant ({result.shipped_name})",
            )
        cmd = "RefPitch" if axis == "x" else "RefRoll"
        ax_m.set(title=f"steady-state map {cmd} -> v{axis}", xlabel=cmd, ylabel=f"v{axis} (m/s)")
        for a in (ax_v, ax_p, ax_m):
            a.grid(True, alpha=0.3)
            a.legend(fontsize=8, loc="best")
    fig.savefig(path, dpi=80)
    plt.close(fig)


IDENTIFY_STAGES = ("read", "identify", "write", "plot")


def run(args: argparse.Namespace) -> int:
    from groundstation.identify import identify, read_record
    from groundstation.progress import StageBar
    from sim_backend.models.simplified import SimplifiedParams, load_simplified_params
    from sim_backend.shipped import resolve_config

    data: Path = args.data
    options = _options(args)
    base: SimplifiedParams = load_simplified_params(resolve_config("models", args.base))
    command = regenerate_command(args)
    stages = IDENTIFY_STAGES if args.plot is not None else IDENTIFY_STAGES[:-1]
    with StageBar(stages, progress_enabled(args), "identify") as bar:
        with bar.stage("read"):
            record = read_record(data, args.format, args.sample_time_s)
        with bar.stage("identify"):
            result = identify(
                record,
                options,
                base=base,
                source=f"identified from {data.name} by groundstation identify",
                reference_models={"paper_fig6" if str(args.base) == DEFAULT_PAPER_MODEL else "base": base},
            )
        with bar.stage("write"):
            args.out.write_text(model_yaml(result, command), encoding="utf-8")
            load_simplified_params(args.out)  # what we ship must load
            if args.report is not None:
                report = report_data(result, command, data, len(record))
                args.report.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
        if args.plot is not None:
            with bar.stage("plot"):
                write_plot(result, record, args.plot)
    for name, ind in result.full.items():
        mark = " (written)" if name == result.shipped_name else ""
        print(f"{name}{mark}: whole record: {_indices_line(ind)}")
    for name, ind in result.test.items():
        print(f"{name}: held-out part: {_indices_line(ind)}")
    print(f"wrote {args.out}")
    return 0
