"""Identification judged on data the model was not fitted on: blocked cross-validation.

:mod:`groundstation.identify` gives the paper's two-step method. Scored on the very record it was
fitted to, any flexible refinement looks better than it is (a 21-knot free map follows the drift of
the record). This module fits a set of *candidates* on contiguous parts of the record and scores
each on the parts it did not see; the candidate with the lowest mean held-out GPP is the one
shipped, refitted on the requested fit range (the whole record by default).

Folds (:func:`blocked_folds`; ``n`` samples): ``first_70->last_30``, ``first_half->second_half``,
``second_half->first_half`` and ``k`` blocked folds (block ``i`` held out, the rest fitted). Every
fitted and every scored segment is simulated open loop from its own first sample at the measured
position and speed (in equilibrium at that speed), so no segment borrows the end state of another.

Candidates (:data:`CANDIDATE_FAMILIES`):

* ``paper_method``: steps 1 + 2 of the paper, as :mod:`groundstation.identify` does them.
* ``paper_fig6``: the paper's Fig. 6 parameters (not fitted; a reference).
* ``free_map``: the earlier "position refinement" (21 free knots, ``xi, wn, wz`` refined on the
  open-loop position error): what overfits.
* constrained maps on a fixed knot grid (``monotone``, ``odd`` = monotone and odd-symmetric
  ``v(-u) = -v(u)``, ``odd_few_knots``, ``odd_smooth``): the knot speeds are the linear
  least-squares solution of the open-loop position error (plus ``speed_weight_s`` times the speed
  error) over the fitted segments, with the step-2 dynamics, regularised towards the step-1 map
  (``prior``, strength ``lam``) or by a second-difference penalty (``smooth``). ``lam`` is chosen by
  the cross-validation (lowest mean held-out GPP over its grid).
* ``odd_dynamics``: the same, with ``xi, wn, wz`` refined too (variable projection).
* ``odd_delay``: an input delay identified in step 2 (whole samples, lowest speed error of the LTI
  fit over 0 ... ``max_delay_samples``) and used in the map fit and the scoring. The model file has
  no delay field, so this candidate is reported but only shipped when its delay is 0.
* ``odd_disturbance``: the x axis' slowly varying disturbance (see :func:`characterise_drift`: the
  measured position minus the integral of the logged speed is a ~0.9 m, ~78 s sinusoid) enters the
  position fit as a nuisance sinusoid, so the map is not bent to follow it; it is not part of the
  model (a disturbance, like the wind the Kalman filter's wind states estimate) and is not used
  when scoring.

Every fit is deterministic: no random numbers, fixed solver tolerances and evaluation limits, folds
and candidates in a fixed order.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.optimize
import scipy.signal

from groundstation.errors import UserError
from groundstation.identify import (
    _WN_MAX,
    _WN_MIN,
    _WZ_MAX,
    _WZ_MIN,
    _XI_MAX,
    _XI_MIN,
    Axis,
    AxisIdentification,
    FlightRecord,
    IdentificationIndices,
    IdentificationOptions,
    _knot_weights,
    _tilt_scale,
    axis_from_pairs,
    delayed,
    fit_lti,
    identification_indices,
    steady_state_pairs,
)
from groundstation.metrics import IDENTIFICATION_PREFERENCES, gpp_detail
from sim_backend.models.simplified import AxisParams, SimplifiedParams, discretise_axis

__all__ = [
    "CANDIDATE_FAMILIES",
    "CandidateSpec",
    "CvOptions",
    "CvResult",
    "DriftCharacterisation",
    "Fold",
    "blocked_folds",
    "candidate_specs",
    "characterise_drift",
    "cross_validate",
    "fit_candidate",
    "fit_on",
    "segment_indices",
    "segments_indices",
    "spec_by_name",
    "two_step_segments",
]

_log = logging.getLogger(__name__)
FloatArray = npt.NDArray[np.float64]
Segments = tuple[tuple[int, int], ...]

GRID = tuple(round(0.1 * k, 1) for k in range(-10, 11))  # the constrained maps' knots
FEW_KNOTS = (-1.0, -0.7, -0.5, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
# Solver settings are fixed here, not left to library defaults, so a regeneration reproduces.
_LSQ_TOL = 1e-10
_DIFF_STEP = 1e-4


# --- folds -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Fold:
    """Fit on ``fit`` segments, score on ``test`` segments (sample index ranges, stop exclusive)."""

    name: str
    fit: Segments
    test: Segments


def blocked_folds(n: int, k: int = 5, *, quick: bool = False) -> tuple[Fold, ...]:
    """The 70/30 split, both half splits and (unless ``quick``) ``k`` blocked folds."""
    if n < 100:
        raise UserError(f"record: {n} samples, expected at least 100 for cross-validation")
    s70 = round(0.7 * n)
    h = n // 2
    folds = [
        Fold("first_70->last_30", ((0, s70),), ((s70, n),)),
        Fold("first_half->second_half", ((0, h),), ((h, n),)),
        Fold("second_half->first_half", ((h, n),), ((0, h),)),
    ]
    if not quick:
        edges = [round(i * n / k) for i in range(k + 1)]
        for i in range(k):
            a, b = edges[i], edges[i + 1]
            fit = tuple(seg for seg in ((0, a), (b, n)) if seg[1] - seg[0] > 0)
            folds.append(Fold(f"block_{i + 1}_of_{k}", fit, ((a, b),)))
    return tuple(folds)


# --- scoring ---------------------------------------------------------------------------------------


def segment_indices(
    params: SimplifiedParams, record: FlightRecord, start: int, stop: int, delay_samples: int = 0
) -> IdentificationIndices:
    """The kit's indices on ``[start, stop)``, open loop from the measured position and speed there.

    Like :func:`groundstation.identify.identification_indices`, but a segment that starts the record
    starts at rest (as the kit does) and any other at the measured speed; ``delay_samples`` delays
    the commands.
    """
    return identification_indices(params, record, start, stop, delay_samples)


def _pooled(parts: Sequence[tuple[IdentificationIndices, int]]) -> IdentificationIndices:
    """Indices over several segments: sample-weighted means, maxima of maxima, GPP of those."""
    total = sum(n for _, n in parts)
    dxm = sum(i.dx_mean_m * n for i, n in parts) / total
    dym = sum(i.dy_mean_m * n for i, n in parts) / total
    dxx = max(i.dx_max_m for i, _ in parts)
    dyx = max(i.dy_max_m for i, _ in parts)
    score = gpp_detail((dxm, dym, dxx, dyx), IDENTIFICATION_PREFERENCES)
    vx = math.sqrt(sum(i.vx_rms_mps**2 * n for i, n in parts) / total)
    vy = math.sqrt(sum(i.vy_rms_mps**2 * n for i, n in parts) / total)
    return IdentificationIndices(
        dxm, dym, dxx, dyx, score.total, score.zones, vx, vy, parts[0][0].start_s, parts[-1][0].stop_s
    )


def segments_indices(
    params: SimplifiedParams, record: FlightRecord, segments: Segments, delay_samples: int = 0
) -> IdentificationIndices:
    parts = [(segment_indices(params, record, a, b, delay_samples), b - a) for a, b in segments]
    return parts[0][0] if len(parts) == 1 else _pooled(parts)


# --- steps 1 + 2 on segments -----------------------------------------------------------------------


def _slices(record: FlightRecord, segments: Segments) -> list[FlightRecord]:
    return [record.slice(a, b) for a, b in segments]


def _two_step_axis(
    parts: Sequence[FlightRecord], axis: Axis, options: IdentificationOptions
) -> AxisIdentification:
    pairs = tuple(
        p
        for rec in parts
        for p in steady_state_pairs(rec, axis, min_run_s=options.min_run_s, window_s=options.window_s)
    )
    if len(pairs) < 3:
        raise UserError(
            f"axis {axis}: {len(pairs)} steady-state runs in the fitted part, expected at least 3 "
            "(constant command >= min_run_s with the other axis at zero)"
        )
    return axis_from_pairs(parts, axis, pairs, options)


def _refit_delayed(
    parts: Sequence[FlightRecord],
    ident: AxisIdentification,
    options: IdentificationOptions,
    delay: int,
    *,
    warm: bool,
) -> AxisIdentification:
    lti = fit_lti(
        parts,
        ident.axis,
        (ident.knots_command, ident.knots_speed_mps),
        allow_zero=options.zero_x if ident.axis == "x" else options.zero_y,
        zero_gain=options.zero_gain,
        lead_s=options.lead_s,
        tail_s=options.tail_s,
        delay_samples=delay,
        start=ident.lti if warm else None,
    )
    return dataclasses.replace(ident, lti=lti)


@dataclass(frozen=True)
class TwoStep:
    """Steps 1 + 2 on a fold's fitted segments, and the same with the identified input delay."""

    x: AxisIdentification
    y: AxisIdentification
    x_delayed: AxisIdentification
    y_delayed: AxisIdentification
    delay_samples: int  # one delay for both axes (the commands share one link)
    delay_rms: tuple[tuple[float, float], ...]  # per candidate delay: (x, y) speed rms of step 2


def two_step_segments(
    record: FlightRecord, segments: Segments, options: IdentificationOptions, max_delay: int = 0
) -> TwoStep:
    """Steps 1 + 2 pooled over the segments, and the input delay (0 ... ``max_delay`` samples).

    Each axis' LTI fit is re-run (warm start) at every delay; the delay is the one of the axis whose
    speed error drops most (relative; an axis with a zero can mimic part of a delay by phase lag
    and shows it less), and both axes are then fitted afresh (multi-start) at that delay.
    """
    parts = _slices(record, segments)
    ix = _two_step_axis(parts, "x", options)
    iy = _two_step_axis(parts, "y", options)
    rms = [(ix.lti.rms_mps, iy.lti.rms_mps)]
    for d in range(1, max_delay + 1):
        rms.append(
            (
                _refit_delayed(parts, ix, options, d, warm=True).lti.rms_mps,
                _refit_delayed(parts, iy, options, d, warm=True).lti.rms_mps,
            )
        )
    best, gain = 0, 2e-3  # a delay must cut the speed error by more than 0.2 %
    for axis_k in (0, 1):
        for d in range(1, len(rms)):
            g = 1.0 - rms[d][axis_k] / rms[0][axis_k]
            if g > gain:
                best, gain = d, g
    if best == 0:
        return TwoStep(ix, iy, ix, iy, 0, tuple(rms))
    dx = _refit_delayed(parts, ix, options, best, warm=False)
    dy = _refit_delayed(parts, iy, options, best, warm=False)
    return TwoStep(ix, iy, dx, dy, best, tuple(rms))


# --- the slowly varying drift ----------------------------------------------------------------------


@dataclass(frozen=True)
class DriftCharacterisation:
    """Measured position minus the integral of the logged speed, per axis, fitted by a sinusoid.

    ``drift(t) = offset_seg + trend t + A sin(2 pi t / period + phase)`` (an offset per segment; the
    period by a grid search). ``explained`` is the share of the drift's variance (after offsets and
    trend) the sinusoid explains; ``speed_bias_amplitude_mps = A 2 pi / period`` is the speed bias
    it implies. ``corr_position`` / ``corr_command``: correlation of the detrended drift with the
    position and with the integrated command (near 0: not a map or scale error).
    """

    axis: Axis
    period_s: float
    amplitude_m: float
    phase_rad: float
    trend_mps: float
    rms_m: float  # detrended drift
    residual_rms_m: float  # after the sinusoid
    explained: float
    speed_bias_amplitude_mps: float
    corr_position: float
    corr_command: float


def _drift(record: FlightRecord, axis: Axis, segments: Segments) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(t, drift, segment id) over the segments; the drift restarts at 0 at each segment's start."""
    ts, ds, ids = [], [], []
    dt = record.sample_time_s
    for k, (a, b) in enumerate(segments):
        v = np.asarray(record.speed(axis)[a:b])
        integ = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)))
        p = np.asarray(record.position(axis)[a:b])
        ts.append(np.asarray(record.t_s[a:b]))
        ds.append(p - p[0] - integ)
        ids.append(np.full(b - a, k))
    return np.concatenate(ts), np.concatenate(ds), np.concatenate(ids)


def _sinusoid_fit(
    t: FloatArray, d: FloatArray, ids: FloatArray, periods: FloatArray
) -> tuple[float, FloatArray, float, float]:
    """Grid search of the period; returns (period, coefficients, residual rms, base rms)."""
    nseg = int(ids.max()) + 1
    base = np.column_stack([(ids == k).astype(float) for k in range(nseg)] + [t])
    c0, *_ = np.linalg.lstsq(base, d, rcond=None)
    base_rms = float(np.std(d - base @ c0))
    best: tuple[float, FloatArray, float] | None = None
    for period in periods:
        w = 2.0 * math.pi / float(period)
        a = np.column_stack((base, np.sin(w * t), np.cos(w * t)))
        c, *_ = np.linalg.lstsq(a, d, rcond=None)
        r = float(np.std(d - a @ c))
        if best is None or r < best[2] - 1e-12:
            best = (float(period), c, r)
    assert best is not None
    return best[0], best[1], best[2], base_rms


def characterise_drift(
    record: FlightRecord, axis: Axis, segments: Segments | None = None
) -> DriftCharacterisation:
    segs = segments if segments is not None else ((0, len(record)),)
    t, d, ids = _drift(record, axis, segs)
    span = float(t.max() - t.min())
    periods = np.arange(20.0, max(min(300.0, 0.8 * span), 21.0), 0.5)
    period, c, resid, base_rms = _sinusoid_fit(t, d, ids, periods)
    nseg = len(segs)
    s, co = float(c[nseg + 1]), float(c[nseg + 2])
    amp = math.hypot(s, co)
    # Detrended drift for the correlations.
    base = np.column_stack([(ids == k).astype(float) for k in range(nseg)] + [t])
    c0, *_ = np.linalg.lstsq(base, d, rcond=None)
    detr = d - base @ c0
    pos = np.concatenate([np.asarray(record.position(axis)[a:b]) for a, b in segs])
    cmd = np.concatenate([np.cumsum(np.asarray(record.command(axis)[a:b])) for a, b in segs])

    def corr(a: FloatArray, b: FloatArray) -> float:
        sa, sb = float(np.std(a)), float(np.std(b))
        return float(np.mean((a - a.mean()) * (b - b.mean())) / (sa * sb)) if sa > 0 and sb > 0 else 0.0

    return DriftCharacterisation(
        axis=axis,
        period_s=period,
        amplitude_m=amp,
        phase_rad=math.atan2(co, s),
        trend_mps=float(c[nseg]),
        rms_m=base_rms,
        residual_rms_m=resid,
        explained=1.0 - (resid / base_rms) ** 2 if base_rms > 0 else 0.0,
        speed_bias_amplitude_mps=amp * 2.0 * math.pi / period,
        corr_position=corr(detr, pos),
        corr_command=corr(detr, cmd),
    )


# --- constrained maps: linear least squares on the position error ------------------------------------


def _zero_state(axis: AxisParams, dt: float, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Speed and position responses from rest (columns of ``u``: LTI inputs held per sample).

    The same exact ZOH discretisation and filter form as the model's own uniform-step simulator.
    """
    d = discretise_axis(axis, dt)
    num, den = scipy.signal.ss2tf(np.array(d.ad), np.array(d.bd).reshape(2, 1), np.eye(2), np.zeros((2, 1)))
    s1 = scipy.signal.lfilter(num[0], den, u, axis=0)
    s2 = scipy.signal.lfilter(num[1], den, u, axis=0)
    v: FloatArray = d.c[0] * s1 + d.c[1] * s2
    dp = d.pd[0] * s1 + d.pd[1] * s2 + d.pb * u
    p: FloatArray = np.vstack((np.zeros((1, u.shape[1])), np.cumsum(dp[:-1], axis=0)))
    return v, p


@dataclass(frozen=True)
class _Design:
    """Position/speed of every fitted segment as ``affine + matrix @ knot_speeds``."""

    pos: FloatArray
    spd: FloatArray
    b_pos: FloatArray
    b_spd: FloatArray
    t: FloatArray
    seg: FloatArray


def _design(
    record: FlightRecord, axis: Axis, lti: AxisParams, knots: Sequence[float], segments: Segments, delay: int
) -> _Design:
    dt = record.sample_time_s
    if float(np.ptp(np.diff(record.t_s))) > 1e-6 * dt:
        raise UserError("record: non-uniform sample times; resample it (flight logs are) to cross-validate")
    ps, vs, bps, bvs, ts, ids = [], [], [], [], [], []
    for k, (a, b) in enumerate(segments):
        sl = slice(a, b)
        cmd = np.clip(record.command(axis)[sl], -1.0, 1.0) * _tilt_scale(record.pitch[sl], record.roll[sl])
        w = _knot_weights(delayed(np.asarray(cmd), delay), knots)
        moving = a > 0
        v0 = float(record.speed(axis)[a]) if moving else 0.0
        u0 = v0 / lti.K
        v, p = _zero_state(lti, dt, np.column_stack((w, np.ones(b - a))))
        tt = dt * np.arange(b - a)
        ps.append(p[:, :-1])
        vs.append(v[:, :-1])
        # Equilibrium start at v0: v0 t plus the zero-state response to (u - u0).
        pos = np.asarray(record.position(axis)[sl])
        bps.append(pos - pos[0] - (v0 * tt - u0 * p[:, -1]))
        bvs.append(np.asarray(record.speed(axis)[sl]) - (v0 - u0 * v[:, -1]))
        ts.append(np.asarray(record.t_s[sl]))
        ids.append(np.full(b - a, float(k)))
    return _Design(
        np.vstack(ps),
        np.vstack(vs),
        np.concatenate(bps),
        np.concatenate(bvs),
        np.concatenate(ts),
        np.concatenate(ids),
    )


def _second_difference(knots: Sequence[float]) -> FloatArray:
    """Second divided differences of the knot speeds, per 0.1 command unit (smoothness penalty)."""
    c = np.asarray(knots)
    m = np.zeros((len(c) - 2, len(c)))
    for i in range(1, len(c) - 1):
        h0, h1 = c[i] - c[i - 1], c[i + 1] - c[i]
        m[i - 1, i - 1 : i + 2] = (0.1 / h0, -0.1 / h0 - 0.1 / h1, 0.1 / h1)
    return m


def _parametrisation(
    knots: Sequence[float], increasing: bool, monotone: bool, odd: bool, side_gain: float = 1.0
) -> tuple[FloatArray, FloatArray]:
    """``v = M y`` with bounds ``y >= lo``: increments >= 0 (monotone), mirrored halves (odd)."""
    c = np.asarray(knots)
    nk = c.size
    sign = 1.0 if increasing else -1.0
    if odd:
        pos = [i for i in range(nk) if c[i] > 0.0]
        m = np.zeros((nk, len(pos)))
        for j, i in enumerate(pos):
            mirror = int(np.argmin(np.abs(c + c[i])))
            if abs(c[mirror] + c[i]) > 1e-9:
                raise ValueError("odd map: the knot grid is not symmetric")
            m[i, j] = 1.0
            m[mirror, j] = -side_gain  # odd: 1; else the negative side is this much faster
        if monotone:
            m = m @ (np.tril(np.ones((len(pos), len(pos)))) * sign)
            return m, np.zeros(len(pos))
        return m, np.full(len(pos), -np.inf)
    if monotone:
        m = np.tril(np.ones((nk, nk))) * sign
        m[:, 0] = 1.0
        return m, np.concatenate(([-np.inf], np.zeros(nk - 1)))
    return np.eye(nk), np.full(nk, -np.inf)


def _disturbance_columns(design: _Design, period_s: float) -> FloatArray:
    """A sinusoid of the given period, 0 at each segment's start (the fit starts at the measured x)."""
    w = 2.0 * math.pi / period_s
    cols = np.column_stack((np.sin(w * design.t), np.cos(w * design.t)))
    out = np.empty_like(cols)
    for k in np.unique(design.seg):
        sel = design.seg == k
        first = int(np.flatnonzero(sel)[0])
        out[sel] = cols[sel] - cols[first]
    return out


def _solve_map(
    design: _Design,
    prior: FloatArray,
    knots: Sequence[float],
    *,
    increasing: bool,
    monotone: bool,
    odd: bool,
    lam_prior: float,
    lam_smooth: float,
    speed_weight_s: float,
    disturbance: FloatArray | None,
    side_gain: float = 1.0,
) -> tuple[FloatArray, FloatArray, float]:
    """Knot speeds (and disturbance coefficients) minimising the regularised position error, and
    that minimum (the regularised cost)."""
    nk = len(knots)
    n = design.pos.shape[0]
    m, lo = _parametrisation(knots, increasing, monotone, odd, side_gain)
    q = 0 if disturbance is None else disturbance.shape[1]
    top = np.vstack((design.pos, speed_weight_s * design.spd)) @ m
    if disturbance is not None:
        top = np.hstack((top, np.vstack((disturbance, np.zeros((n, q))))))
    rhs = [design.b_pos, speed_weight_s * design.b_spd]
    rows = [top]
    # Penalties scale with the number of samples, so lam means the same on every fold.
    if lam_prior > 0.0:
        rows.append(np.hstack((math.sqrt(lam_prior * n) * m, np.zeros((nk, q)))))
        rhs.append(math.sqrt(lam_prior * n) * prior)
    if lam_smooth > 0.0:
        d2 = _second_difference(knots)
        rows.append(np.hstack((math.sqrt(lam_smooth * n) * d2 @ m, np.zeros((nk - 2, q)))))
        rhs.append(np.zeros(nk - 2))
    # A faint pull to the prior keeps knots no sample touches at their step-1 values.
    rows.append(np.hstack((1e-3 * m, np.zeros((nk, q)))))
    rhs.append(1e-3 * prior)
    a = np.vstack(rows)
    b = np.concatenate(rhs)
    lo_all = np.concatenate((lo, np.full(q, -np.inf)))
    # Solve on the normal equations' Cholesky factor (small), the same minimiser as the tall matrix.
    gram = a.T @ a
    chol = np.linalg.cholesky(gram + 1e-12 * np.trace(gram) * np.eye(gram.shape[0]))
    r = np.linalg.solve(chol, a.T @ b)
    if np.all(np.isinf(lo_all)):
        y = np.linalg.solve(chol.T, r)
    else:
        sol = scipy.optimize.lsq_linear(
            chol.T, r, bounds=(lo_all, np.full(lo_all.size, np.inf)), method="bvls", tol=_LSQ_TOL
        )
        y = sol.x
    speeds: FloatArray = m @ y[: m.shape[1]]
    cost = float(np.sum((a @ y - b) ** 2))
    return speeds, y[m.shape[1] :], cost


# --- candidates ------------------------------------------------------------------------------------

MapKind = Literal["two_step", "reference", "free", "monotone", "odd"]


@dataclass(frozen=True)
class CandidateSpec:
    """One candidate configuration (a family and, where it has one, a regularisation strength)."""

    family: str
    kind: MapKind
    knots: tuple[float, ...] = GRID
    lam_prior: float = 0.0
    lam_smooth: float = 0.0
    dynamics: bool = False  # refine xi, wn, wz on the position error too
    delay: bool = False  # use the delay identified in step 2
    disturbance: bool = False  # x: a nuisance sinusoid in the position fit
    side_gain: bool = False  # odd shape, but the negative side scaled by a fitted gain

    @property
    def name(self) -> str:
        if self.lam_prior > 0.0:
            return f"{self.family}[lam={self.lam_prior:g}]"
        if self.lam_smooth > 0.0:
            return f"{self.family}[smooth={self.lam_smooth:g}]"
        return self.family


CANDIDATE_FAMILIES = (
    "paper_method",
    "paper_fig6",
    "free_map",
    "monotone",
    "odd",
    "odd_few_knots",
    "odd_smooth",
    "odd_side_gain",
    "odd_disturbance",
    "odd_delay",
    "odd_dynamics",
)
LAM_GRID = (0.3, 1.0, 3.0, 10.0)
LAM_GRID_QUICK = (1.0, 3.0)
SMOOTH_GRID = (0.03, 0.3, 3.0)


def spec_by_name(name: str, quick: bool = False) -> CandidateSpec:
    """A configuration by its report name (``odd[lam=3]``); a UserError lists the valid ones."""
    specs = {s.name: s for s in candidate_specs(quick)}
    if name not in specs:
        raise UserError(f"--candidate: got {name!r}, expected one of {', '.join(specs)}")
    return specs[name]


def candidate_specs(quick: bool = False) -> tuple[CandidateSpec, ...]:
    lams = LAM_GRID_QUICK if quick else LAM_GRID
    specs: list[CandidateSpec] = [
        CandidateSpec("paper_method", "two_step"),
        CandidateSpec("paper_fig6", "reference"),
    ]
    if not quick:
        # The earlier refinement: a free knot per command level of the data (knots=()).
        specs.append(CandidateSpec("free_map", "free", knots=(), dynamics=True))
    specs += [CandidateSpec("monotone", "monotone", lam_prior=lam) for lam in lams]
    specs += [CandidateSpec("odd", "odd", lam_prior=lam) for lam in lams]
    specs += [CandidateSpec("odd_few_knots", "odd", knots=FEW_KNOTS, lam_prior=lam) for lam in lams]
    if not quick:
        specs += [CandidateSpec("odd_smooth", "odd", lam_smooth=lam) for lam in SMOOTH_GRID]
    specs += [CandidateSpec("odd_side_gain", "odd", lam_prior=lam, side_gain=True) for lam in lams]
    specs += [CandidateSpec("odd_disturbance", "odd", lam_prior=lam, disturbance=True) for lam in lams]
    specs += [CandidateSpec("odd_delay", "odd", lam_prior=lam, delay=True) for lam in lams]
    if not quick:
        specs += [CandidateSpec("odd_dynamics", "odd", lam_prior=lam, dynamics=True) for lam in (1.0, 3.0)]
    return tuple(specs)


@dataclass(frozen=True)
class CvOptions:
    folds: int = 5
    quick: bool = False  # 3 folds, a smaller grid, no dynamics refinement (tests)
    speed_weight_s: float = 0.3
    max_delay_samples: int = 4
    dynamics_max_nfev: int = 12

    def __post_init__(self) -> None:
        if not 2 <= self.folds <= 20:
            raise ValueError(f"folds: got {self.folds!r}, expected 2 ... 20")
        if self.speed_weight_s < 0.0:
            raise ValueError(f"speed_weight_s: got {self.speed_weight_s!r}, expected >= 0")
        if not 0 <= self.max_delay_samples <= 20:
            raise ValueError(f"max_delay_samples: got {self.max_delay_samples!r}, expected 0 ... 20")
        if self.dynamics_max_nfev < 1:
            raise ValueError(f"dynamics_max_nfev: got {self.dynamics_max_nfev!r}, expected >= 1")


@dataclass(frozen=True)
class Fitted:
    params: SimplifiedParams
    delay_samples: int


class _FoldCache:
    """Per fitted-segment set: the two-step result and the design matrices (reused over lam)."""

    def __init__(
        self, record: FlightRecord, segments: Segments, options: IdentificationOptions, cv: CvOptions
    ):
        self.record = record
        self.segments = segments
        self.options = options
        self.cv = cv
        self.two_step = two_step_segments(record, segments, options, cv.max_delay_samples)
        self.designs: dict[tuple[object, ...], _Design] = {}
        self._drift_period: float | None = None

    def design(self, axis: Axis, lti: AxisParams, knots: Sequence[float], delay: int) -> _Design:
        key = (axis, lti.K, lti.xi, lti.wn_radps, lti.wz_radps, tuple(knots), delay)
        d = self.designs.get(key)
        if d is None:
            d = _design(self.record, axis, lti, knots, self.segments, delay)
            self.designs[key] = d
        return d

    def drift_period(self) -> float:
        if self._drift_period is None:
            self._drift_period = characterise_drift(self.record, "x", self.segments).period_s
        return self._drift_period


def _axis_params(ident: AxisIdentification) -> AxisParams:
    return ident.axis_params()


def _prior(ident: AxisIdentification, knots: Sequence[float], odd: bool) -> FloatArray:
    v = np.interp(np.asarray(knots), ident.knots_command, ident.knots_speed_mps)
    if odd:
        v = 0.5 * (v - v[::-1])  # the grid is symmetric: v[::-1] is v(-u)
    out: FloatArray = v
    return out


def _fit_axis(cache: _FoldCache, axis: Axis, spec: CandidateSpec) -> AxisParams:
    ts = cache.two_step
    ident = (ts.x_delayed if axis == "x" else ts.y_delayed) if spec.delay else (ts.x if axis == "x" else ts.y)
    delay = ts.delay_samples if spec.delay else 0
    base = _axis_params(ident)
    odd = spec.kind == "odd"
    monotone = spec.kind in ("monotone", "odd")
    knots = spec.knots if spec.knots else ident.knots_command  # (): the step-1 levels
    prior = _prior(ident, knots, odd and not spec.side_gain)
    increasing = ident.knots_speed_mps[-1] >= ident.knots_speed_mps[0]
    lam_prior = spec.lam_prior
    lam_smooth = spec.lam_smooth
    use_dist = spec.disturbance and axis == "x"

    def solve(lti: AxisParams) -> tuple[FloatArray, FloatArray, _Design]:
        d = cache.design(axis, lti, knots, delay)
        dist = _disturbance_columns(d, cache.drift_period()) if use_dist else None

        def at(gain: float) -> tuple[FloatArray, FloatArray, float]:
            return _solve_map(
                d,
                prior,
                knots,
                increasing=increasing,
                monotone=monotone,
                odd=odd,
                lam_prior=lam_prior,
                lam_smooth=lam_smooth,
                speed_weight_s=cache.cv.speed_weight_s,
                disturbance=dist,
                side_gain=gain,
            )

        if not spec.side_gain:
            speeds, coef, _ = at(1.0)
            return speeds, coef, d
        # The side gain by a bounded scalar search (fixed tolerance), the rest linear inside it.
        sol = scipy.optimize.minimize_scalar(
            lambda g: at(float(g))[2], bounds=(0.8, 1.25), method="bounded", options={"xatol": 1e-5}
        )
        speeds, coef, _ = at(float(sol.x))
        return speeds, coef, d

    def with_map(lti: AxisParams, speeds: FloatArray) -> AxisParams:
        return AxisParams(
            tuple(knots), tuple(float(v) for v in speeds), lti.K, lti.xi, lti.wn_radps, lti.wz_radps
        )

    lti = AxisParams(
        tuple(knots), tuple(float(v) for v in prior), base.K, base.xi, base.wn_radps, base.wz_radps
    )
    if spec.dynamics:
        use_zero = lti.wz_radps is not None

        def make(theta: FloatArray) -> AxisParams:
            return dataclasses.replace(
                lti,
                xi=float(theta[0]),
                wn_radps=float(theta[1]),
                wz_radps=float(theta[2]) if use_zero else None,
            )

        def residual(theta: FloatArray) -> FloatArray:
            cand = make(theta)
            speeds, coef, d = solve(cand)
            fit = d.pos @ speeds
            if use_dist:
                fit = fit + _disturbance_columns(d, cache.drift_period()) @ coef
            r: FloatArray = np.concatenate(
                (fit - d.b_pos, cache.cv.speed_weight_s * (d.spd @ speeds - d.b_spd))
            )
            return r

        theta0 = [lti.xi, lti.wn_radps] + ([lti.wz_radps] if use_zero and lti.wz_radps is not None else [])
        lo = [_XI_MIN, _WN_MIN] + ([_WZ_MIN] if use_zero else [])
        hi = [_XI_MAX, _WN_MAX] + ([_WZ_MAX] if use_zero else [])
        theta0 = [
            min(max(float(v), l_ * 1.0001), h_ * 0.9999) for v, l_, h_ in zip(theta0, lo, hi, strict=True)
        ]
        sol = scipy.optimize.least_squares(
            residual,
            x0=theta0,
            bounds=(lo, hi),
            x_scale="jac",
            max_nfev=cache.cv.dynamics_max_nfev,
            diff_step=_DIFF_STEP,
            ftol=1e-8,
            xtol=1e-8,
            gtol=1e-8,
        )
        lti = make(sol.x)
        cache.designs.clear()  # one-off matrices of the search: do not keep them
    speeds, _, _ = solve(lti)
    return with_map(lti, speeds)


def fit_candidate(
    cache: _FoldCache, spec: CandidateSpec, template: SimplifiedParams, reference: SimplifiedParams
) -> Fitted:
    """The candidate fitted on the cache's segments (the reference is returned as it is)."""
    ts = cache.two_step
    if spec.kind == "reference":
        return Fitted(reference, 0)
    if spec.kind == "two_step":
        return Fitted(dataclasses.replace(template, x=ts.x.axis_params(), y=ts.y.axis_params()), 0)
    x = _fit_axis(cache, "x", spec)
    y = _fit_axis(cache, "y", spec)
    return Fitted(dataclasses.replace(template, x=x, y=y), ts.delay_samples if spec.delay else 0)


# --- the cross-validation --------------------------------------------------------------------------


@dataclass(frozen=True)
class FoldScore:
    fold: str
    fit: IdentificationIndices
    test: IdentificationIndices


@dataclass(frozen=True)
class CandidateScore:
    spec: CandidateSpec
    folds: tuple[FoldScore, ...]

    @property
    def mean_test_gpp(self) -> float:
        return float(np.mean([f.test.gpp for f in self.folds]))

    @property
    def geo_mean_test_gpp(self) -> float:
        """The selection criterion: GPP zones are steps of n^2 on a log scale, so the geometric
        mean treats one zone more on any fold alike (an arithmetic mean is one fold's score)."""
        return float(np.exp(np.mean([math.log(max(f.test.gpp, 1e-3)) for f in self.folds])))

    @property
    def mean_fit_gpp(self) -> float:
        return float(np.mean([f.fit.gpp for f in self.folds]))

    def mean_test(self, key: str) -> float:
        return float(np.mean([getattr(f.test, key) for f in self.folds]))


@dataclass(frozen=True)
class CvResult:
    folds: tuple[Fold, ...]
    scores: tuple[CandidateScore, ...]  # every configuration, in candidate_specs order
    best_per_family: dict[str, str]  # family -> the configuration its lam grid chose
    winner: CandidateSpec
    delays: dict[str, int]  # fold -> the delay identified in step 2 (samples)
    drift: tuple[DriftCharacterisation, ...]  # x and y over the whole record


def cross_validate(
    record: FlightRecord,
    template: SimplifiedParams,
    reference: SimplifiedParams,
    options: IdentificationOptions | None = None,
    cv: CvOptions | None = None,
    progress: Callable[[str], None] | None = None,
) -> CvResult:
    """Fit every candidate on every fold's fitted part, score it on the fitted and held-out parts.

    The winner is the configuration with the lowest geometric-mean held-out GPP over the folds
    among those the model file can carry (no delay); ties go to the earlier (simpler) candidate.
    """
    opts = options if options is not None else IdentificationOptions()
    cvo = cv if cv is not None else CvOptions()
    folds = blocked_folds(len(record), cvo.folds, quick=cvo.quick)
    specs = candidate_specs(cvo.quick)
    per_spec: dict[str, list[FoldScore]] = {s.name: [] for s in specs}
    delays: dict[str, int] = {}
    used: list[Fold] = []
    for fold in folds:
        try:
            cache = _FoldCache(record, fold.fit, opts, cvo)
        except UserError as exc:  # too little step data in this fold's fitted part: skip the fold
            _log.warning("fold %s skipped: %s", fold.name, exc)
            if progress is not None:
                for _ in specs:
                    progress(f"{fold.name}: skipped")
            continue
        used.append(fold)
        delays[fold.name] = cache.two_step.delay_samples
        for spec in specs:
            if progress is not None:
                progress(f"{fold.name}: {spec.name}")
            fitted = fit_candidate(cache, spec, template, reference)
            fit_ind = segments_indices(fitted.params, record, fold.fit, fitted.delay_samples)
            test_ind = segments_indices(fitted.params, record, fold.test, fitted.delay_samples)
            per_spec[spec.name].append(FoldScore(fold.name, fit_ind, test_ind))
    if not used:
        raise UserError("cross-validation: no fold has enough step data in its fitted part (use --cv none)")
    scores = tuple(CandidateScore(s, tuple(per_spec[s.name])) for s in specs)
    best: dict[str, CandidateScore] = {}
    for sc in scores:
        cur = best.get(sc.spec.family)
        if cur is None or sc.geo_mean_test_gpp < cur.geo_mean_test_gpp * (1.0 - 1e-9):
            best[sc.spec.family] = sc
    shippable = [
        sc
        for sc in best.values()
        if sc.spec.kind != "reference" and not (sc.spec.delay and any(delays.values()))
    ]
    winner = min(shippable, key=lambda sc: sc.geo_mean_test_gpp)
    drift = (characterise_drift(record, "x"), characterise_drift(record, "y"))
    return CvResult(
        folds=tuple(used),
        scores=scores,
        best_per_family={fam: sc.spec.name for fam, sc in best.items()},
        winner=winner.spec,
        delays=delays,
        drift=drift,
    )


def fit_on(
    record: FlightRecord,
    segments: Segments,
    spec: CandidateSpec,
    template: SimplifiedParams,
    reference: SimplifiedParams,
    options: IdentificationOptions | None = None,
    cv: CvOptions | None = None,
) -> tuple[Fitted, TwoStep]:
    """One candidate fitted on the given segments (the shipped model: the winner on the fit range)."""
    cache = _FoldCache(record, segments, options or IdentificationOptions(), cv or CvOptions())
    return fit_candidate(cache, spec, template, reference), cache.two_step
