"""``groundstation identify DATA --out MODEL.yaml``: the simplified model identified from flight data.

Reads the competition's 7-column text or a flight log (MCAP), cross-validates the candidate
identification methods on contiguous folds of the record (:mod:`groundstation.identify_cv`: the
paper's two-step method, constrained maps, an input delay, a disturbance model), refits the one
with the lowest mean held-out GPP on the fit range (the whole record by default) and writes it as
a versioned YAML that :func:`sim_backend.models.simplified.load_simplified_params` loads (with a
header saying how to regenerate it and how each candidate scored). Optionally a JSON report and a
PNG plot. Data (one summary line per candidate) goes to stdout, progress to stderr.
A malformed data file or option is a user error (exit 2, one line).
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from groundstation.commands._args import (
    finite_float,
    input_file,
    int_range,
    missing_file_message,
    output_file,
    progress_enabled,
)
from groundstation.errors import UserError

if TYPE_CHECKING:
    from groundstation.identify import FlightRecord, IdentificationIndices, IdentificationOptions
    from groundstation.identify_cv import CvResult, Fitted, TwoStep
    from sim_backend.models.simplified import SimplifiedParams

DEFAULT_PAPER_MODEL = "paper_fig6"
PAPER_TABLE1 = {
    "set1": {"dx_mean_m": 0.41, "dy_mean_m": 0.40, "dx_max_m": 1.61, "dy_max_m": 1.73},
    "set2": {"dx_mean_m": 0.17, "dy_mean_m": 0.33, "dx_max_m": 0.73, "dy_max_m": 1.35},
}


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "identify",
        help="identify the simplified model from flight data (paper section 3.2), cross-validated",
        description="Identify the simplified model (static maps + G(s) per axis) from step-experiment "
        "flight data: the CEA 7-column text (t x vx y vy RefPitch RefRoll) or a flight log (MCAP). "
        "Candidate methods are scored on contiguous held-out folds; the best one is written.",
    )
    parser.add_argument("data", metavar="DATA", type=input_file, help="data file")
    parser.add_argument(
        "--format",
        choices=("auto", "cea", "flightlog"),
        default="auto",
        help="data format: the organisers' CEA text file, an MCAP flight log, or auto (by content)",
    )
    parser.add_argument(
        "--out", metavar="MODEL.yaml", type=output_file, required=True, help="model file to write"
    )
    parser.add_argument("--report", metavar="FILE.json", type=output_file, help="write a JSON report")
    parser.add_argument("--plot", metavar="FILE.png", type=output_file, help="write a PNG plot")
    parser.add_argument(
        "--cv",
        choices=("full", "quick", "none"),
        default="full",
        help="cross-validation: full (70/30, both halves, --folds blocked folds, every candidate), "
        "quick (the three splits, a smaller grid), none (fit --candidate only)",
    )
    parser.add_argument("--folds", type=int_range(2, 20), default=5, help="number of blocked folds (full CV)")
    parser.add_argument(
        "--candidate",
        metavar="NAME",
        default="paper_method",
        help="with --cv none: the candidate to fit, e.g. paper_method, odd[lam=3] (default paper_method)",
    )
    parser.add_argument(
        "--fit-range",
        metavar="A:B",
        default="0:1",
        help="fit the written model on this part of the record, as fractions (default 0:1, all of it)",
    )
    parser.add_argument("--no-zero-x", action="store_true", help="never fit a zero on the x axis' G(s)")
    parser.add_argument("--no-zero-y", action="store_true", help="never fit a zero on the y axis' G(s)")
    parser.add_argument(
        "--max-delay-samples", type=int_range(0, 20), default=4, help="input delays tried in step 2"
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
        "--sample-time-s",
        type=finite_float(0.001, 10.0),
        default=0.06,
        help="resampling period of a flight log (s)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--base",
        metavar="MODEL.yaml",
        default=DEFAULT_PAPER_MODEL,
        help="model whose non-planar parts (vertical/yaw loops, noise, battery) are kept, and that is "
        "scored side by side (default: the paper's Fig. 6 model)",
    )
    parser.set_defaults(func=run)


def _fit_range(text: str) -> tuple[float, float]:
    try:
        a_text, b_text = text.split(":")
        a, b = float(a_text), float(b_text)
    except ValueError:
        raise UserError(f"--fit-range: got {text!r}, expected A:B with fractions 0 <= A < B <= 1") from None
    if not (math.isfinite(a) and math.isfinite(b) and 0.0 <= a < b <= 1.0 and b - a >= 0.1):
        raise UserError(f"--fit-range: got {text!r}, expected A:B with 0 <= A < B <= 1 and B - A >= 0.1")
    return a, b


def _options(args: argparse.Namespace) -> tuple[IdentificationOptions, Any]:
    from groundstation.identify import IdentificationOptions
    from groundstation.identify_cv import CvOptions

    try:
        return (
            IdentificationOptions(
                min_run_s=args.min_run_s,
                window_s=args.window_s,
                zero_x=not args.no_zero_x,
                zero_y=not args.no_zero_y,
            ),
            CvOptions(folds=args.folds, quick=args.cv == "quick", max_delay_samples=args.max_delay_samples),
        )
    except ValueError as exc:
        raise UserError(f"options: {exc}") from None


def regenerate_command(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (for the model file's header)."""
    parts = ["groundstation", "identify", str(args.data)]
    if args.format != "auto":
        parts += ["--format", args.format]
    parts += ["--out", str(args.out)]
    if args.cv != "full":
        parts += ["--cv", args.cv]
    if args.cv == "none" and args.candidate != "paper_method":
        parts += ["--candidate", args.candidate]
    if args.fit_range != "0:1":
        parts += ["--fit-range", args.fit_range]
    for flag in ("no_zero_x", "no_zero_y"):
        if getattr(args, flag):
            parts.append("--" + flag.replace("_", "-"))
    defaults = (
        ("folds", 5),
        ("max_delay_samples", 4),
        ("min_run_s", 4.0),
        ("window_s", 1.5),
        ("sample_time_s", 0.06),
    )
    for name, default in defaults:
        if getattr(args, name) != default:
            parts += ["--" + name.replace("_", "-"), str(getattr(args, name))]
    if str(args.base) != DEFAULT_PAPER_MODEL:
        parts += ["--base", str(args.base)]
    return shlex.join(parts)


def _indices_line(ind: IdentificationIndices) -> str:
    return (
        f"dx_mean {ind.dx_mean_m:.3f} dy_mean {ind.dy_mean_m:.3f} dx_max {ind.dx_max_m:.3f} "
        f"dy_max {ind.dy_max_m:.3f} m, GPP {ind.gpp:.1f}"
    )


SIGNIFICANT = 5


def _round_sig(value: float) -> float:
    """``SIGNIFICANT`` significant digits: regenerating on another machine (last-bit differences of
    the solvers) gives the same text, and 1e-5 relative changes nothing measurable."""
    return float(f"{value:.{SIGNIFICANT}g}")


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return _round_sig(value)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


class Outcome:
    """Everything one run produced (the shipped model, its scores, the cross-validation)."""

    def __init__(
        self,
        *,
        record: FlightRecord,
        fitted: Fitted,
        two_step: TwoStep,
        spec_name: str,
        cv: CvResult | None,
        fit_segment: tuple[int, int],
        whole: dict[str, IdentificationIndices],
        fit_part: dict[str, IdentificationIndices],
        rest: dict[str, IdentificationIndices],
    ) -> None:
        self.record = record
        self.fitted = fitted
        self.two_step = two_step
        self.spec_name = spec_name
        self.cv = cv
        self.fit_segment = fit_segment
        self.whole = whole
        self.fit_part = fit_part
        self.rest = rest


def model_yaml(outcome: Outcome, command: str) -> str:
    """The shipped model as YAML, with a header: how to regenerate it, how the candidates scored."""
    import yaml

    from sim_backend.models.simplified import params_to_mapping

    a, b = outcome.fit_segment
    n = len(outcome.record)
    header = [
        "# GENERATED by `groundstation identify` (groundstation/identify.py, identify_cv.py); do not edit.",
        "# Regenerate from the repository root with:",
        f"#   {command}",
        "# Schema: sim_backend/models/simplified.py (module docstring).",
        f"# Model: {outcome.spec_name}, fitted on samples [{a}, {b}) of {n}.",
    ]
    cv = outcome.cv
    if cv is not None:
        header.append(
            "# Chosen by blocked cross-validation: lowest geometric-mean held-out GPP over the folds "
            f"({', '.join(f.name for f in cv.folds)})."
        )
        header.append(
            "# Held-out GPP per fold (each family's lam chosen by the same CV), geometric and plain mean:"
        )
        chosen = set(cv.best_per_family.values())
        for sc in cv.scores:
            if sc.spec.name in chosen:
                folds = " ".join(f"{f.test.gpp:.4g}" for f in sc.folds)
                header.append(
                    f"#   {sc.spec.name:26s} {folds} | geo {sc.geo_mean_test_gpp:.4g} "
                    f"mean {sc.mean_test_gpp:.4g}"
                )
    for name, ind in outcome.whole.items():
        header.append(f"#   {name:26s} fitted on all, scored on all: {_indices_line(ind)}")
    header.append(
        "# Controller inverse (paper: the piecewise sine regressor; a controller profile's map_x/map_y):"
    )
    for ident in (outcome.two_step.x, outcome.two_step.y):
        s = ident.sine
        header.append(
            f"#   map_{ident.axis}: {{amplitude_pos_mps: {s.amplitude_pos_mps:.4f}, freq_pos_per_unit: "
            f"{s.freq_pos_per_unit:.4f}, amplitude_neg_mps: {s.amplitude_neg_mps:.4f}, "
            f"freq_neg_per_unit: {s.freq_neg_per_unit:.4f}}}"
        )
    body = yaml.safe_dump(
        _rounded(params_to_mapping(outcome.fitted.params)),
        sort_keys=False,
        default_flow_style=None,
        width=100,
    )
    return "\n".join(header) + "\n" + body


def report_data(outcome: Outcome, command: str, data: Path) -> dict[str, Any]:
    from groundstation.identify import to_plain
    from sim_backend.models.simplified import params_to_mapping

    axes: dict[str, Any] = {}
    for ident in (outcome.two_step.x, outcome.two_step.y):
        axes[ident.axis] = {
            "steady_state_pairs": to_plain(list(ident.pairs)),
            "interpolant": {"command": list(ident.knots_command), "speed_mps": list(ident.knots_speed_mps)},
            "sine_regressor": to_plain(ident.sine),
            "saturation": ident.saturation,
            "decoupling": to_plain(ident.decoupling),
            "lti_fit": to_plain(ident.lti),
        }
    cv = outcome.cv
    cv_data: dict[str, Any] | None = None
    if cv is not None:
        cv_data = {
            "folds": to_plain(list(cv.folds)),
            "winner": cv.winner.name,
            "best_per_family": cv.best_per_family,
            "identified_delay_samples": cv.delays,
            "candidates": {
                sc.spec.name: {
                    "spec": to_plain(sc.spec),
                    "folds": {
                        f.fold: {"fitted_part": to_plain(f.fit), "held_out_part": to_plain(f.test)}
                        for f in sc.folds
                    },
                    "mean_held_out": {
                        k: sc.mean_test(k) for k in ("dx_mean_m", "dy_mean_m", "dx_max_m", "dy_max_m", "gpp")
                    },
                    "geometric_mean_held_out_gpp": sc.geo_mean_test_gpp,
                    "mean_fitted_gpp": sc.mean_fit_gpp,
                }
                for sc in cv.scores
            },
            "drift": to_plain(list(cv.drift)),
        }
    return {
        "data": str(data),
        "command": command,
        "samples": {"fit": list(outcome.fit_segment), "total": len(outcome.record)},
        "shipped": outcome.spec_name,
        "delay_samples": outcome.fitted.delay_samples,
        "axes": axes,
        "model": to_plain(params_to_mapping(outcome.fitted.params)),
        "indices_whole_record": {k: to_plain(v) for k, v in outcome.whole.items()},
        "indices_fit_part": {k: to_plain(v) for k, v in outcome.fit_part.items()},
        "indices_rest": {k: to_plain(v) for k, v in outcome.rest.items()},
        "cross_validation": cv_data,
        "paper_table1": PAPER_TABLE1,
    }


def write_plot(outcome: Outcome, models: dict[str, SimplifiedParams], path: Path) -> None:
    """Measured vs simulated position per axis (open loop over the whole record) and the maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from groundstation.identify import sine_speed
    from sim_backend.models.simplified import simulate_open_loop

    record = outcome.record
    sims = {
        name: simulate_open_loop(
            m, record.t_s, record.pitch, record.roll, x0_m=float(record.x_m[0]), y0_m=float(record.y_m[0])
        )
        for name, m in models.items()
    }
    fig, axs = plt.subplots(2, 2, figsize=(16, 9), constrained_layout=True)
    t = record.t_s
    a, b = outcome.fit_segment
    for col, axis in enumerate(("x", "y")):
        ax_p, ax_m = axs[0, col], axs[1, col]
        ax_p.plot(t, record.position("x" if axis == "x" else "y"), color="k", lw=0.8, label="measured")
        for name, (_, _, x, y) in sims.items():
            ax_p.plot(t, x if axis == "x" else y, lw=0.8, label=name)
        if (a, b) != (0, len(record)):
            ax_p.axvspan(t[a], t[b - 1], color="grey", alpha=0.15, label="fitted part")
        ax_p.set(title=f"{axis}: measured vs open-loop simulation", xlabel="t (s)", ylabel=f"{axis} (m)")
        ident = outcome.two_step.x if axis == "x" else outcome.two_step.y
        u = np.linspace(-1.0, 1.0, 401)
        ax_m.plot(
            [p.command for p in ident.pairs], [p.speed_mps for p in ident.pairs], "ko", ms=4, label="pairs"
        )
        ax_m.plot(ident.knots_command, ident.knots_speed_mps, "-", lw=1.2, label="interpolant (paper)")
        ax_m.plot(u, sine_speed(ident.sine, u), "--", lw=1.2, label="sine regressor")
        shipped = outcome.fitted.params.x if axis == "x" else outcome.fitted.params.y
        ax_m.plot(shipped.map_command, shipped.map_speed_mps, ":", lw=1.5, label=f"map ({outcome.spec_name})")
        cmd = "RefPitch" if axis == "x" else "RefRoll"
        ax_m.set(title=f"steady-state map {cmd} -> v{axis}", xlabel=cmd, ylabel=f"v{axis} (m/s)")
        for ax in (ax_p, ax_m):
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="best")
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    data: Path = args.data
    if not data.is_file():
        raise UserError(missing_file_message(data))
    fr_a, fr_b = _fit_range(args.fit_range)
    if not 2 <= args.folds <= 20:
        raise UserError(f"--folds: got {args.folds}, expected 2 ... 20")
    options, cv_options = _options(args)
    # Heavy imports here: `groundstation --help` must not load numpy/scipy.
    from tqdm import tqdm

    from groundstation.identify import read_record
    from groundstation.identify_cv import (
        blocked_folds,
        candidate_specs,
        cross_validate,
        fit_on,
        segments_indices,
        spec_by_name,
    )
    from sim_backend.models.simplified import load_simplified_params
    from sim_backend.shipped import resolve_config

    spec = spec_by_name(args.candidate) if args.cv == "none" else None
    record = read_record(data, args.format, args.sample_time_s)
    base: SimplifiedParams = load_simplified_params(resolve_config("models", args.base))
    base = dataclasses_replace_source(base, f"identified from {data.name} by groundstation identify")
    reference = load_simplified_params(resolve_config("models", args.base))
    ref_name = "paper_fig6" if str(args.base) == DEFAULT_PAPER_MODEL else "base"
    command = regenerate_command(args)
    n = len(record)
    cv = None
    if spec is None:
        quick = args.cv == "quick"
        total = len(blocked_folds(n, args.folds, quick=quick)) * len(candidate_specs(quick))
        bar = tqdm(
            total=total,
            desc="identify",
            unit="fit",
            file=sys.stderr,
            disable=not progress_enabled(args),
        )
        try:
            cv = cross_validate(
                record, base, reference, options, cv_options, progress=lambda _msg: bar.update(1)
            )
        finally:
            bar.close()
        spec = cv.winner
    fit_segment = (round(fr_a * n), round(fr_b * n))
    fitted, two_step = fit_on(record, (fit_segment,), spec, base, reference, options, cv_options)
    params = dataclasses_replace_source(
        fitted.params, f"identified from {data.name} by groundstation identify ({spec.name})"
    )
    fitted = type(fitted)(params, fitted.delay_samples)
    whole_segment = ((0, n),)
    # Every family's chosen configuration, fitted on the whole record and scored on it (Table 1's way).
    whole: dict[str, IdentificationIndices] = {}
    names = list(cv.best_per_family.values()) if cv is not None else [spec.name]
    quick = args.cv == "quick"
    for name in names:
        s = spec_by_name(name, quick)
        f, _ = fit_on(record, whole_segment, s, base, reference, options, cv_options)
        whole[name if name != ref_name else ref_name] = segments_indices(
            f.params, record, whole_segment, f.delay_samples
        )
    if ref_name not in whole:
        whole[ref_name] = segments_indices(reference, record, whole_segment)
    rest_segments = tuple(seg for seg in ((0, fit_segment[0]), (fit_segment[1], n)) if seg[1] - seg[0] >= 2)
    fit_part = {spec.name: segments_indices(fitted.params, record, (fit_segment,), fitted.delay_samples)}
    rest = (
        {spec.name: segments_indices(fitted.params, record, rest_segments, fitted.delay_samples)}
        if rest_segments
        else {}
    )
    outcome = Outcome(
        record=record,
        fitted=fitted,
        two_step=two_step,
        spec_name=spec.name,
        cv=cv,
        fit_segment=fit_segment,
        whole=whole,
        fit_part=fit_part,
        rest=rest,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(model_yaml(outcome, command), encoding="utf-8")
    load_simplified_params(args.out)  # what we ship must load
    if args.report is not None:
        report = report_data(outcome, command, data)
        args.report.write_text(json.dumps(report, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    if args.plot is not None:
        write_plot(outcome, {spec.name: fitted.params, ref_name: reference}, args.plot)
    if cv is not None:
        chosen = set(cv.best_per_family.values())
        for sc in cv.scores:
            if sc.spec.name in chosen:
                mark = " (written)" if sc.spec.name == spec.name else ""
                folds = " ".join(f"{f.test.gpp:.1f}" for f in sc.folds)
                print(
                    f"{sc.spec.name}{mark}: held-out GPP per fold {folds}; geometric mean "
                    f"{sc.geo_mean_test_gpp:.1f}, mean {sc.mean_test_gpp:.1f}"
                )
    for name, ind in whole.items():
        print(f"{name}: fitted and scored on the whole record: {_indices_line(ind)}")
    for name, ind in rest.items():
        print(f"{name}: outside the fit range: {_indices_line(ind)}")
    print(f"wrote {args.out}")
    return 0


def dataclasses_replace_source(params: SimplifiedParams, source: str) -> SimplifiedParams:
    import dataclasses

    return dataclasses.replace(params, source=source)
