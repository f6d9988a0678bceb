"""Online identification of the plant's speed response to the command (issue 11).

The cascade inverts the design model's static map and the planner brakes with the design model's
limits: on a plant that answers the command more weakly or more slowly (the physical model's
quadratic drag and tilt-limited acceleration, the paper's Fig. 6 model's 2.5x slower y axis) the
drone overshoots every corner. Here each body axis's gain is identified in flight:

    v(t) = g v_twin(t) + c

``v`` is the filter's body speed, ``v_twin`` the design model's (its LTI block, exact steps)
response to the very commands flown, each acting one AT delay after it was sent, through the
controller's own static map (the one its inverse uses, continued beyond its monotonic range along
its edge slope); ``g`` is the plant's gain relative to the design (1: as designed; a slower plant
shows as a lower ``g`` too, it answers less within the time that matters) and ``c`` a steady offset
(wind, trim) that must not be mistaken for gain. Fitted by recursive least squares with
exponential forgetting, one sample per ``sample_s``. On the design model itself ``g`` is 1
whatever the flight's excitation (the twin sees the same commands).

Guards, so it does nothing harmful before it has evidence:

* the covariance is capped at its prior (no wind-up while nothing excites the axis: hovering at
  rest the gain stays at the prior), and the confidence is how far the information on ``g`` grew
  past the prior; the gain handed out blends 1 with the fit by it;
* residuals are clipped at ``outlier_sigmas`` times a running robust scale (Huber), so a mocap
  glitch or a lost-navdata jump cannot throw the fit; ``g`` is bounded to [gain_min, gain_max];
* within ``gain_deadband`` of 1 the prior is handed out unchanged (the tuned plant flies exactly
  as tuned);
* while the drone flies its own hover (PCMD flag 0, a supervisor hold) no sample is taken and the
  twin restarts from the filter's speed afterwards.

The lag (session 4): a gain alone cannot describe a plant that answers 2-3x more slowly (the
physical model: t63 2-3 s against the design's 1 s); fitted against the design-speed twin its gain
comes out far too low (x ~0.45) and the cascade drives it at twice its command. So each axis runs a
bank of twins, the design's LTI block time-scaled by each of ``lag_scales`` (every pole and zero
divided by ``s``: the time constant ``s T``), each with its own gain fit as above; the scale whose
fit predicts the plant's speed best (its prediction-error power, forgotten at
``lag_forgetting_per_s``; parabolic interpolation between grid points) is the identified lag.
Guards as for the gain: a slower scale must beat the design's power by ``lag_margin``, the scale is
blended with 1 by the gain fit's confidence, bounded by the grid, and within ``lag_deadband`` of 1
the design's lag is handed out (on the design model the design twin predicts exactly). The family
has the design's shape: a plant of that shape gets its scale within ~10 %; a first-order plant,
which starts faster than the second-order design block, is fitted at ~0.8 of its time constant.

The controller (:class:`~groundstation.control.controller.TrajectoryController`) hands ``g`` to
the cascade (the inverse map asks for ``u / g``) and the scale ``s`` too (the acceleration
feed-forward uses ``s T``; the speed loop's kp becomes ``kp + (1 + kp)(s - 1)``, the design's
bandwidth on the slower plant), and re-plans with the drive reach and the box accelerations scaled
by ``min(1, g)``, the drive lag ``s T`` and the braking lag ``speed_lag_s`` times ``max(s)``.
"""

from __future__ import annotations

import bisect
import dataclasses
import itertools
import math
from collections import deque

import numpy as np
import numpy.typing as npt

from groundstation.control.drag_map import DragAxisEstimator, DragFit
from groundstation.control.midlevel import FrictionMap
from sim_backend.models.common import saturate_tilt
from sim_backend.models.simplified import AxisParams, discretise_axis

FloatArray = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class AdaptationParams:
    """The online gain identification of :mod:`groundstation.control.adaptation` (profile key
    ``adaptation``)."""

    enabled: bool = True
    sample_s: float = 0.1  # one regression sample per this
    forgetting_per_s: float = 0.05  # exponential forgetting rate (memory ~ 1 / rate seconds)
    prior_std_gain: float = 0.3
    prior_std_offset_mps: float = 0.5
    noise_std_mps: float = 0.2  # initial robust scale of the residual
    noise_floor_mps: float = 0.03
    outlier_sigmas: float = 3.0
    confidence_full: float = 0.8  # information fraction at which the fit is fully trusted
    gain_min: float = 0.4
    gain_max: float = 1.6
    gain_deadband: float = 0.15  # |g - 1| below this: the prior (tuned plant, gust-misled fits)
    replan_change: float = 0.1  # the planner re-plans when a limit moved this much (relative)
    replan_interval_s: float = 1.0
    # The lag (time constant) identification: one twin per candidate time scale of the design
    # model's LTI block (1: as designed, 2: twice as slow), each with its own gain fit; the one
    # that predicts the plant's speed best wins (its prediction-error power, forgotten at
    # ``lag_forgetting_per_s``), but a slower scale only when it beats the design's by
    # ``lag_margin`` (a power ratio) and within ``lag_deadband`` of 1 the design's lag is kept.
    lag_scales: tuple[float, ...] = (1.0, 1.5, 2.0, 2.5, 3.0)
    lag_forgetting_per_s: float = 0.1
    lag_margin: float = 0.7
    lag_deadband: float = 0.2
    # The gain as a function of the command size (session 6): a plant whose answer depends on the
    # command (quadratic drag: weaker than the design's map at moderate commands, about as strong
    # at full command) is fitted as the design's LTI block behind a corrected static map,
    # ``v = LTI(g(|u|) u) + c`` with ``u`` the design map's speed of the command and ``g``
    # piecewise constant over bins of ``|u|``; the bins' inner edges as fractions of the map's
    # reach (empty: off, the scalar gain only). Linear in the bins' gains: one twin per bin, fed
    # the command only while it falls in that bin, and one RLS over (g_1 ... g_n, c). Each bin's
    # gain is handed out blended with 1 by its own confidence and within ``gain_deadband`` of 1
    # as 1 (on the design model: 1 in every bin).
    gain_map_edges: tuple[float, ...] = ()
    # The static map from a drag law (session 7, control/drag_map.py): each axis fits
    # ``dv/dt = p tan(theta) - q v|v| + r``; off by default. The controller swaps an axis's map for
    # the fit's once the plant is identified slow, on an axis whose time constant is as designed.
    drag_map: bool = False
    drag_attitude_lag_s: float = 0.1  # the tilt's first-order lag behind the acting command
    drag_forgetting_per_s: float = 0.0
    drag_rel_std: float = 0.05  # confident below this relative standard error of p and q
    drag_min_speed_mps: float = 1.0  # and once the axis has flown this fast
    drag_p_tolerance: float = 0.5  # and with its tilt gain p within this fraction of g
    # The swap waits while the axis's own identified lag scale is above this (a slow axis keeps
    # the design map: its scalar gain against it is what slows the planner down for the lag).
    drag_swap_max_lag_scale: float = 1.0
    # The filter's wind states enter the twins' input as they enter the filter's and the speed
    # loop's (session 7, docs/delay_wind.md): the twins then predict the speed the plant flies in
    # that wind, so holding still against a steady wind (a command with no speed) is not read as
    # a weak plant. Off: the twins see the commands only (a crosswind in the start hover drove
    # the gain fit to 0.45-0.6, the cascade then drove the plant ~2x too hard).
    wind_in_twin: bool = False
    # Only while the FSM hovers (the start hover, a checkpoint's hover): where the commands hold
    # still against the wind, the case the twins cannot tell from a weak plant; in flight the fit's
    # offset takes the wind (False: always, once ``wind_in_twin``).
    wind_in_twin_hover_only: bool = False

    def __post_init__(self) -> None:
        positive = (
            "sample_s",
            "forgetting_per_s",
            "prior_std_gain",
            "prior_std_offset_mps",
            "noise_std_mps",
            "noise_floor_mps",
            "outlier_sigmas",
            "gain_min",
            "replan_interval_s",
            "lag_forgetting_per_s",
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a positive number")
        scales = self.lag_scales
        if not scales or scales[0] != 1.0 or any(b <= a for a, b in itertools.pairwise(scales)):
            raise ValueError(f"lag_scales: got {scales!r}, expected increasing scales starting at 1.0")
        if not 0.0 < self.lag_margin <= 1.0:
            raise ValueError(f"lag_margin: got {self.lag_margin!r}, expected a fraction in (0, 1]")
        if not self.drag_rel_std > 0.0:
            raise ValueError(f"drag_rel_std: got {self.drag_rel_std!r}, expected a positive number")
        for name in ("gain_deadband", "replan_change", "lag_deadband", "drag_attitude_lag_s",
                     "drag_forgetting_per_s", "drag_min_speed_mps", "drag_swap_max_lag_scale",
                     "drag_p_tolerance"):  # fmt: skip
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a number >= 0")
        if not 0.0 < self.confidence_full <= 1.0:
            raise ValueError(f"confidence_full: got {self.confidence_full!r}, expected a fraction in (0, 1]")
        edges = self.gain_map_edges
        increasing = all(b > a for a, b in itertools.pairwise(edges))
        if edges and (edges[0] <= 0.0 or edges[-1] >= 1.0 or not increasing):
            raise ValueError(
                f"gain_map_edges: got {edges!r}, expected increasing fractions of the reach in (0, 1)"
            )
        if not self.gain_max > 1.0 > self.gain_min:
            raise ValueError(
                f"gain_max: expected gain_min < 1 < gain_max, got {self.gain_min!r}, {self.gain_max!r}"
            )


@dataclasses.dataclass(frozen=True)
class AxisFit:
    """What one axis's identification hands out (the prior blended with the fit)."""

    gain: float  # plant speed per unit of the design model's (1: as designed)
    confidence: float  # 0: the prior only, 1: the fit only
    raw_gain: float  # the fit itself, bounded (for the log)
    offset_mps: float
    samples: int
    outliers: int
    lag_scale: float = 1.0  # the plant's time constant per the design model's (1: as designed)
    raw_lag_scale: float = 1.0  # the best-predicting candidate scale (for the log)
    # The gain per command-size bin (``gain_map_edges``; empty: off) at the bins' design speeds
    # (m/s, positive, increasing): the plant answers ``gain_map[k]`` times the design's there.
    gain_map: tuple[float, ...] = ()
    gain_map_speeds_mps: tuple[float, ...] = ()
    gain_map_raw: tuple[float, ...] = ()  # the bins' fits themselves (for the log)


class AxisGainEstimator:
    """RLS with forgetting on ``v = g v_twin + c`` for one body axis (``v_twin``: the design
    model's speed for the commands flown). Scalar 2x2 algebra on plain floats (issue 17: ten of
    these run per estimate; ``theta`` and ``P`` are built only when read)."""

    __slots__ = ("P0", "_c", "_g", "_p00", "_p01", "_p11", "_q00", "_q11", "outliers", "params", "power",
                 "samples", "scale")  # fmt: skip

    def __init__(self, params: AdaptationParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        p = self.params
        self._g, self._c = 1.0, 0.0
        self.P0: FloatArray = np.diag([p.prior_std_gain**2, p.prior_std_offset_mps**2])
        self._q00, self._q11 = float(self.P0[0, 0]), float(self.P0[1, 1])
        self._p00, self._p01, self._p11 = self._q00, 0.0, self._q11
        self.scale = p.noise_std_mps
        # Prediction-error power (the residual before each update, clipped): what the lag
        # identification compares candidate twins by.
        self.power = p.noise_std_mps**2
        self.samples = 0
        self.outliers = 0

    @property
    def theta(self) -> FloatArray:
        """(gain, offset), a copy (assign to set it; a bank's fit follows at its next update)."""
        return np.array([self._g, self._c])

    @theta.setter
    def theta(self, value: FloatArray) -> None:
        self._g, self._c = float(value[0]), float(value[1])

    @property
    def P(self) -> FloatArray:  # noqa: N802  (the RLS covariance's usual name)
        """The parameters' covariance, a copy (assign to set it)."""
        return np.array([[self._p00, self._p01], [self._p01, self._p11]])

    @P.setter
    def P(self, value: FloatArray) -> None:  # noqa: N802
        self._p00, self._p01, self._p11 = float(value[0, 0]), float(value[0, 1]), float(value[1, 1])

    def update(self, twin_speed_mps: float, speed_mps: float, dt_s: float) -> None:
        """One sample: the design model's speed and the plant's (the filter's) at the same time."""
        p = self.params
        dt = max(dt_s, 0.0)
        inv_lam, decay = math.exp(p.forgetting_per_s * dt), math.exp(-p.lag_forgetting_per_s * dt)
        self._update(twin_speed_mps, speed_mps, inv_lam, decay)

    def _update(self, x: float, speed_mps: float, inv_lam: float, decay: float) -> None:
        """:meth:`update` with the interval's forgetting factors (shared by a bank's estimators)."""
        p = self.params
        g, c = self._g, self._c
        # Forgetting over the interval, with the covariance capped at the prior (no wind-up).
        p00, p01, p11 = self._p00 * inv_lam, self._p01 * inv_lam, self._p11 * inv_lam
        q00, q11 = self._q00, self._q11
        if p00 > q00:
            f = math.sqrt(q00 / p00)
            p00 *= f * f
            p01 *= f
        if p11 > q11:
            f = math.sqrt(q11 / p11)
            p11 *= f * f
            p01 *= f
        resid = speed_mps - (g * x + c)
        limit = p.outlier_sigmas * self.scale
        if abs(resid) > limit:
            self.outliers += 1
            resid = math.copysign(limit, resid)
        self.power = decay * self.power + (1.0 - decay) * resid * resid
        # Robust running scale of the residual (mean absolute, as a std), floored.
        self.scale = max(p.noise_floor_mps, 0.98 * self.scale + 0.02 * 1.25 * abs(resid))
        # P phi with phi = (x, 1)
        a0 = p00 * x + p01
        a1 = p01 * x + p11
        den = self.scale**2 + x * a0 + a1
        k0, k1 = a0 / den, a1 / den
        self._g = min(p.gain_max, max(p.gain_min, g + k0 * resid))
        self._c = c + k1 * resid
        self._p00, self._p01, self._p11 = p00 - k0 * a0, p01 - k0 * a1, p11 - k1 * a1
        self.samples += 1

    def confidence(self) -> float:
        """How far the information on the gain grew past the prior (0 ... 1)."""
        info = 1.0 - math.sqrt(max(self._p00, 0.0) / self._q00)
        return max(0.0, min(1.0, info / self.params.confidence_full))

    def fit(self) -> AxisFit:
        p = self.params
        raw = self._g
        conf = self.confidence()
        gain = 1.0 + conf * (raw - 1.0)
        if abs(gain - 1.0) < p.gain_deadband:
            gain = 1.0
        return AxisFit(gain, conf, raw, self._c, self.samples, self.outliers)


class GainMapEstimator:
    """The command-size gain map of one axis (``gain_map_edges``): RLS with forgetting on
    ``v = sum_k g_k y_k + c``, ``y_k`` the design block's response to the commands that fell in
    bin ``k`` (zero input otherwise), so ``sum_k y_k`` is the design twin's speed. Covariance capped
    at its prior per parameter; residuals clipped at ``outlier_sigmas`` of a running robust scale."""

    def __init__(self, params: AdaptationParams, axis: AxisParams, step_s: float, reach_mps: float) -> None:
        self.params = params
        self.edges_mps = tuple(e * reach_mps for e in params.gain_map_edges)
        n = len(self.edges_mps) + 1
        self.twins = [_Twin(axis, step_s) for _ in range(n)]
        # Each bin's representative design speed: its middle (the last bin's: the reach).
        bounds = (0.0, *self.edges_mps, reach_mps)
        self.speeds_mps = tuple(0.5 * (bounds[k] + bounds[k + 1]) for k in range(n))
        self.P0: FloatArray = np.diag([params.prior_std_gain**2] * n + [params.prior_std_offset_mps**2])
        self._q = np.diag(self.P0).copy()
        self.reset()

    def reset(self) -> None:
        n = len(self.twins)
        self.theta: FloatArray = np.concatenate([np.ones(n), [0.0]])
        self.P: FloatArray = self.P0.copy()
        self.scale = self.params.noise_std_mps
        self.samples = 0
        for t in self.twins:
            t.settle(0.0)

    def bin_of(self, u_mps: float) -> int:
        return bisect.bisect_right(self.edges_mps, abs(u_mps))

    def settle(self, speed_mps: float) -> None:
        """The steady state of ``speed_mps``, all of it in the bin of its command."""
        k = self.bin_of(speed_mps / self.twins[0].d_gain) if self.twins[0].d_gain else 0
        for i, t in enumerate(self.twins):
            t.settle(speed_mps if i == k else 0.0)

    def step(self, pending: list[float]) -> None:
        """Step the bin twins through the pending inputs (each input to its bin's twin only)."""
        edges = self.edges_mps
        for t_i, t in enumerate(self.twins):
            a11, a12, a21, a22, b1, b2 = t.a11, t.a12, t.a21, t.a22, t.b1, t.b2
            s1, s2 = t.s1, t.s2
            for u in pending:
                x = u if bisect.bisect_right(edges, abs(u)) == t_i else 0.0
                s1, s2 = a11 * s1 + a12 * s2 + b1 * x, a21 * s1 + a22 * s2 + b2 * x
            t.s1, t.s2 = s1, s2

    def update(self, speed_mps: float, inv_lam: float) -> None:
        p = self.params
        phi = np.array([t.c0 * t.s1 + t.c1 * t.s2 for t in self.twins] + [1.0])
        P = self.P * inv_lam  # noqa: N806
        d = np.diag(P)
        f = np.sqrt(np.minimum(1.0, self._q / d))
        P = P * np.outer(f, f)  # noqa: N806  (cap each parameter's variance at its prior)
        resid = speed_mps - float(phi @ self.theta)
        limit = p.outlier_sigmas * self.scale
        if abs(resid) > limit:
            resid = math.copysign(limit, resid)
        self.scale = max(p.noise_floor_mps, 0.98 * self.scale + 0.02 * 1.25 * abs(resid))
        a = P @ phi
        k = a / (self.scale**2 + float(phi @ a))
        self.theta = self.theta + k * resid
        n = len(self.twins)
        self.theta[:n] = np.clip(self.theta[:n], p.gain_min, p.gain_max)
        self.P = P - np.outer(k, a)
        self.samples += 1

    def confidences(self) -> tuple[float, ...]:
        n = len(self.twins)
        info = 1.0 - np.sqrt(np.maximum(np.diag(self.P)[:n], 0.0) / self._q[:n])
        return tuple(float(max(0.0, min(1.0, i / self.params.confidence_full))) for i in info)

    def handed_out(self) -> tuple[float, ...]:
        out = []
        for g, c in zip(self.theta[: len(self.twins)], self.confidences(), strict=True):
            gain = 1.0 + c * (float(g) - 1.0)
            out.append(1.0 if abs(gain - 1.0) < self.params.gain_deadband else gain)
        return tuple(out)


def best_scale(scales: tuple[float, ...], powers: list[float], margin: float) -> float:
    """The candidate time scale that predicts best (parabolic interpolation of the prediction-error
    power between grid neighbours); 1 unless it beats the design's power by ``margin``."""
    i = min(range(len(scales)), key=lambda j: powers[j])
    if i == 0 or not powers[i] < margin * powers[0]:
        return 1.0
    if i == len(scales) - 1:
        return scales[i]
    # A parabola through the three points around the minimum (non-uniform grid).
    (x0, x1, x2), (y0, y1, y2) = scales[i - 1 : i + 2], powers[i - 1 : i + 2]
    d01, d12 = (y1 - y0) / (x1 - x0), (y2 - y1) / (x2 - x1)
    curv = (d12 - d01) / (x2 - x0)
    if curv <= 0.0:
        return x1
    vertex = 0.5 * (x0 + x1) - d01 / (2.0 * curv)
    return max(x0, min(x2, vertex))


class AxisLagBank:
    """One body axis: a twin and a gain fit per candidate time scale (``lag_scales``)."""

    def __init__(
        self, params: AdaptationParams, axis: AxisParams, step_s: float, reach_mps: float = 1.0
    ) -> None:
        self.params = params
        self.estimators = [AxisGainEstimator(params) for _ in params.lag_scales]
        self.twins = [_Twin(scaled_axis(axis, s), step_s) for s in params.lag_scales]
        self.gain_map = GainMapEstimator(params, axis, step_s, reach_mps) if params.gain_map_edges else None
        self._fit: AxisFit | None = None  # the fit of the estimators' current state
        # Twin inputs not yet stepped: the twins are read only at a sample, so their steps run
        # there, each twin's recurrence in one tight loop (the same operations in the same order).
        self._pending: list[float] = []

    def reset(self) -> None:
        for est in self.estimators:
            est.reset()
        if self.gain_map is not None:
            self.gain_map.reset()
        self._pending.clear()
        for twin in self.twins:
            twin.settle(0.0)
        self._fit = None

    @property
    def design(self) -> AxisGainEstimator:
        return self.estimators[0]

    @property
    def samples(self) -> int:
        return self.estimators[0].samples

    def settle(self, speed_mps: float) -> None:
        if self.gain_map is not None:
            self.gain_map.settle(speed_mps)
        self._pending.clear()  # a steady state replaces whatever the steps would have given
        for twin in self.twins:
            twin.settle(speed_mps)

    def advance(self, u_mps: float) -> None:
        """One twin step with input ``u_mps`` (run by :meth:`flush`, at the latest at a sample)."""
        self._pending.append(u_mps)
        if len(self._pending) >= 256:
            self.flush()

    def flush(self) -> None:
        """Step every twin through the pending inputs: :meth:`_Twin.advance` per input, inlined
        (issue 17: ten twins per 5 ms step were ~8 % of a flight's CPU as method calls)."""
        pending = self._pending
        if not pending:
            return
        if self.gain_map is not None:
            self.gain_map.step(pending)
        for t in self.twins:
            a11, a12, a21, a22, b1, b2 = t.a11, t.a12, t.a21, t.a22, t.b1, t.b2
            s1, s2 = t.s1, t.s2
            for u in pending:
                s1, s2 = a11 * s1 + a12 * s2 + b1 * u, a21 * s1 + a22 * s2 + b2 * u
            t.s1, t.s2 = s1, s2
        pending.clear()

    def update(self, speed_mps: float, dt_s: float) -> None:
        p = self.params
        self.flush()
        dt = max(dt_s, 0.0)
        inv_lam = math.exp(p.forgetting_per_s * dt)
        decay = math.exp(-p.lag_forgetting_per_s * dt)
        if self.gain_map is not None:
            self.gain_map.update(speed_mps, inv_lam)
        for twin, est in zip(self.twins, self.estimators, strict=True):
            est._update(twin.c0 * twin.s1 + twin.c1 * twin.s2, speed_mps, inv_lam, decay)
        self._fit = None

    def fit(self) -> AxisFit:
        """The gain of the best-predicting scale (interpolated between grid points) and the scale,
        blended with the prior by the gain fit's confidence, in their dead bands the prior. The
        same object until the next update (the controller asks every tick)."""
        if self._fit is None:
            self._fit = self._compute_fit()
        return self._fit

    def _compute_fit(self) -> AxisFit:
        p = self.params
        scales = p.lag_scales
        raw_scale = best_scale(scales, [e.power for e in self.estimators], p.lag_margin)
        j = bisect.bisect_right(scales, raw_scale) - 1
        j = max(0, min(len(scales) - 1, j))
        base = self.estimators[j].fit()
        if j + 1 < len(scales) and raw_scale > scales[j]:
            nxt = self.estimators[j + 1].fit()
            f = (raw_scale - scales[j]) / (scales[j + 1] - scales[j])
            raw_gain = (1.0 - f) * base.raw_gain + f * nxt.raw_gain
            conf = min(base.confidence, nxt.confidence)
            offset = (1.0 - f) * base.offset_mps + f * nxt.offset_mps
        else:
            raw_gain, conf, offset = base.raw_gain, base.confidence, base.offset_mps
        gain = 1.0 + conf * (raw_gain - 1.0)
        if abs(gain - 1.0) < p.gain_deadband:
            gain = 1.0
        lag = 1.0 + conf * (raw_scale - 1.0)
        if abs(lag - 1.0) < p.lag_deadband:
            lag = 1.0
        design = self.design
        fit = AxisFit(gain, conf, raw_gain, offset, design.samples, design.outliers, lag, raw_scale)
        gm = self.gain_map
        if gm is None:
            return fit
        n = len(gm.twins)
        return dataclasses.replace(
            fit,
            gain_map=gm.handed_out(),
            gain_map_speeds_mps=gm.speeds_mps,
            gain_map_raw=tuple(float(g) for g in gm.theta[:n]),
        )


def scaled_axis(axis: AxisParams, scale: float) -> AxisParams:
    """The LTI block ``scale`` times slower (every pole and zero divided by it), same map and K."""
    if scale == 1.0:
        return axis
    wz = None if axis.wz_radps is None else axis.wz_radps / scale
    return dataclasses.replace(axis, wn_radps=axis.wn_radps / scale, wz_radps=wz)


def _reach(fmap: FrictionMap) -> float:
    """The map's smaller end speed (what the bins' fractions are of)."""
    return min(abs(v) for v in fmap.speed_range)


def extended_forward(fmap: FrictionMap, command: float) -> float:
    """The map's steady speed of ``command``, continued beyond its monotonic branch along the
    branch's edge slope (a plant weaker than the map is driven there)."""
    u, v = fmap.commands, fmap.speeds
    if command > u[-1]:
        return v[-1] + (command - u[-1]) * (v[-1] - v[-2]) / (u[-1] - u[-2])
    if command < u[0]:
        return v[0] + (command - u[0]) * (v[1] - v[0]) / (u[1] - u[0])
    return fmap.forward(command)


class _Twin:
    """The design model's LTI block of one axis driven by the same commands (exact ZOH steps).
    The discretisation's coefficients are unpacked into slots: the bank steps ten twins inline."""

    __slots__ = ("a11", "a12", "a21", "a22", "b1", "b2", "c0", "c1", "d", "d_gain", "s1", "s2", "step_s")

    def __init__(self, axis: AxisParams, step_s: float) -> None:
        self.d = discretise_axis(axis, step_s)
        self.step_s = step_s
        (self.a11, self.a12), (self.a21, self.a22) = self.d.ad
        self.b1, self.b2 = self.d.bd
        self.c0, self.c1 = self.d.c
        self.d_gain = axis.K  # steady speed per unit of input
        self.s1 = self.s2 = 0.0

    def advance(self, u_mps: float) -> None:
        # The block's input is the map's steady speed itself (steady output K u).
        s1, s2 = self.s1, self.s2
        self.s1 = self.a11 * s1 + self.a12 * s2 + self.b1 * u_mps
        self.s2 = self.a21 * s1 + self.a22 * s2 + self.b2 * u_mps

    def settle(self, speed_mps: float) -> None:
        """The steady state of ``speed_mps``."""
        self.s1 = speed_mps / self.c0 if self.c0 != 0.0 else 0.0
        self.s2 = 0.0

    @property
    def speed(self) -> float:
        return self.c0 * self.s1 + self.c1 * self.s2


class PlantAdaptation:
    """Both body axes: ``observe(now, vbx, vby, pitch, roll, active)`` once per estimate.

    ``pitch``/``roll`` are the PCMD fractions in effect since the previous call (world senses,
    as the filter gets them), ``active`` false while the drone flies its own hover; a command
    acts on the drone ``at_delay_s`` after it was sent. The twin (the design model's LTI blocks,
    exact steps) is driven by the commands as they act, and restarts from the filter's speed
    after the drone flew its own hover.
    """

    def __init__(
        self,
        params: AdaptationParams,
        map_x: FrictionMap,
        map_y: FrictionMap,
        design_axes: tuple[AxisParams, AxisParams],
        at_delay_s: float = 0.0,
        tilt_max_rad: float | None = None,
    ) -> None:
        self.params = params
        self.maps = (map_x, map_y)
        # The drag-law fits (``drag_map``; they need the tilt a full command means).
        self.tilt_max_rad = tilt_max_rad
        self.drag: tuple[DragAxisEstimator, DragAxisEstimator] | None = None
        if params.drag_map and tilt_max_rad is not None:
            drag = [
                DragAxisEstimator(
                    params.drag_attitude_lag_s, params.drag_forgetting_per_s, params.drag_rel_std,
                    params.drag_min_speed_mps, params.drag_p_tolerance,
                )
                for _ in range(2)
            ]
            self.drag = (drag[0], drag[1])
        self._signs = (map_x.sign, map_y.sign)
        self.banks = (
            AxisLagBank(params, design_axes[0], _TWIN_STEP_S, _reach(map_x)),
            AxisLagBank(params, design_axes[1], _TWIN_STEP_S, _reach(map_y)),
        )
        # The design-scale gain fits (the gain identification alone, as before the lag's).
        self.axes = (self.banks[0].design, self.banks[1].design)
        self.design_axes = design_axes
        self.at_delay_s = at_delay_s
        self.reset()

    def reset(self) -> None:
        for bank in self.banks:
            bank.reset()
        self._twin_t: float | None = None
        self._synced = False
        # (time sent, F_x, F_y, active): long enough for a 0.3 s delay at 200 Hz estimate updates.
        self._commands: deque[tuple[float, float, float, bool]] = deque(maxlen=256)
        self._times: deque[float] = deque(maxlen=256)
        self._drive_q: deque[tuple[float, float]] = deque(maxlen=256)  # with drag_map: tan(theta)
        self._last_sample: float | None = None
        self._last_speeds = (0.0, 0.0)
        if self.drag is not None:
            for d in self.drag:
                d.reset()

    def set_map(self, axis: int, fmap: FrictionMap) -> None:
        """Identify ``axis`` against ``fmap`` from now on: its fits start again (their gain and
        lag were relative to the old map), its twins from the plant's speed now."""
        maps = list(self.maps)
        maps[axis] = fmap
        self.maps = (maps[0], maps[1])
        bank = self.banks[axis]
        bank.reset()
        bank.settle(self._last_speeds[axis])

    def drag_fits(self) -> tuple[DragFit, DragFit] | None:
        if self.drag is None:
            return None
        return self.drag[0].fit(), self.drag[1].fit()

    def _drives(self, pitch: float, roll: float) -> tuple[float, float]:
        """``tan(theta)`` per axis of a saturated command, signed as the speed it drives."""
        tilt = self.tilt_max_rad or 0.0
        return self._signs[0] * math.tan(tilt * pitch), self._signs[1] * math.tan(tilt * roll)

    def _map_speeds(self, pitch: float, roll: float) -> tuple[float, float]:
        """The maps' speeds of a saturated command."""
        return extended_forward(self.maps[0], pitch), extended_forward(self.maps[1], roll)

    def _acting(self, t: float) -> tuple[float, float, bool] | None:
        """The command acting on the drone at ``t`` (sent ``at_delay_s`` before); None before any."""
        i = bisect.bisect_right(self._times, t + 1e-9) - 1
        if i < 0:
            return None
        _, fx, fy, active = self._commands[i]
        return fx, fy, active

    def observe(
        self,
        now: float,
        vbx_mps: float,
        vby_mps: float,
        pitch: float,
        roll: float,
        active: bool,
        disturbance_b: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        """``disturbance_b``: the filter's wind as the steady speed it adds per body axis (the
        twins' input with ``wind_in_twin``)."""
        if not self.params.enabled:
            return
        if self._times and now <= self._times[-1]:
            return
        # The command as the firmware flies it (clamped, then the tilt saturated), once for both uses.
        roll, pitch = saturate_tilt(max(-1.0, min(1.0, roll)), max(-1.0, min(1.0, pitch)))
        fx, fy = self._map_speeds(pitch, roll)
        if self.params.wind_in_twin:
            fx, fy = fx + disturbance_b[0], fy + disturbance_b[1]
        drag = self.drag
        self._commands.append((now, fx, fy, active))
        if drag is not None:
            self._drive_q.append(self._drives(pitch, roll))
        self._last_speeds = (vbx_mps, vby_mps)
        self._times.append(now)
        if self._twin_t is None:
            self._twin_t = now
        while self._twin_t + _TWIN_STEP_S <= now + 1e-9:
            acting = self._acting(self._twin_t + 0.5 * _TWIN_STEP_S - self.at_delay_s)
            self._twin_t += _TWIN_STEP_S
            if acting is None or not acting[2]:
                self._synced = False
                continue
            if drag is not None:
                # The drive acting over the step just taken (the twin's command, as tan(theta)).
                at = self._twin_t - 0.5 * _TWIN_STEP_S - self.at_delay_s + 1e-9
                dx, dy = self._drive_q[bisect.bisect_right(self._times, at) - 1]
                if not self._synced:
                    drag[0].resync()
                    drag[1].resync()
                drag[0].step(dx, _TWIN_STEP_S)
                drag[1].step(dy, _TWIN_STEP_S)
            if not self._synced:
                # Start from the plant's speed, as a steady state (the twin knows nothing before).
                self.banks[0].settle(vbx_mps)
                self.banks[1].settle(vby_mps)
                self._synced = True
                self._last_sample = now
            self.banks[0].advance(acting[0])
            self.banks[1].advance(acting[1])
        if not self._synced or self._last_sample is None or now - self._last_sample < self.params.sample_s:
            return
        dt = now - self._last_sample
        self._last_sample = now
        self.banks[0].update(vbx_mps, dt)
        self.banks[1].update(vby_mps, dt)
        if drag is not None:
            drag[0].sample(vbx_mps, dt)
            drag[1].sample(vby_mps, dt)

    def fits(self) -> tuple[AxisFit, AxisFit]:
        return self.banks[0].fit(), self.banks[1].fit()


_TWIN_STEP_S = 0.005
