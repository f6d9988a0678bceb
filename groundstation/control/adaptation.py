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

The controller (:class:`~groundstation.control.controller.TrajectoryController`) hands ``g`` to
the cascade (the inverse map asks for ``u / g``) and re-plans with the drive reach and the box
accelerations scaled by ``min(1, g)`` and the drive lag by ``1 / min(1, g)``.
"""

# Recursive-least-squares textbook names (P) are kept upper case on purpose.
# ruff: noqa: N806

from __future__ import annotations

import bisect
import dataclasses
import math
from collections import deque

import numpy as np
import numpy.typing as npt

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
        )
        for name in positive:
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a positive number")
        for name in ("gain_deadband", "replan_change"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: got {getattr(self, name)!r}, expected a number >= 0")
        if not 0.0 < self.confidence_full <= 1.0:
            raise ValueError(f"confidence_full: got {self.confidence_full!r}, expected a fraction in (0, 1]")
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


class AxisGainEstimator:
    """RLS with forgetting on ``v = g v_twin + c`` for one body axis (``v_twin``: the design
    model's speed for the commands flown)."""

    def __init__(self, params: AdaptationParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        p = self.params
        self.theta: FloatArray = np.array([1.0, 0.0])
        self.P0: FloatArray = np.diag([p.prior_std_gain**2, p.prior_std_offset_mps**2])
        self.P: FloatArray = self.P0.copy()
        self.scale = p.noise_std_mps
        self.samples = 0
        self.outliers = 0

    def update(self, twin_speed_mps: float, speed_mps: float, dt_s: float) -> None:
        """One sample: the design model's speed and the plant's (the filter's) at the same time."""
        p = self.params
        phi = np.array([twin_speed_mps, 1.0])
        # Forgetting over the interval, with the covariance capped at the prior (no wind-up).
        lam = math.exp(-p.forgetting_per_s * max(dt_s, 0.0))
        P = self.P / lam
        for i in range(2):
            if P[i, i] > self.P0[i, i]:
                f = math.sqrt(self.P0[i, i] / P[i, i])
                P[i, :] *= f
                P[:, i] *= f
        resid = speed_mps - float(phi @ self.theta)
        limit = p.outlier_sigmas * self.scale
        if abs(resid) > limit:
            self.outliers += 1
            resid = math.copysign(limit, resid)
        # Robust running scale of the residual (mean absolute, as a std), floored.
        self.scale = max(p.noise_floor_mps, 0.98 * self.scale + 0.02 * 1.25 * abs(resid))
        Pphi = P @ phi
        k = Pphi / (self.scale**2 + float(phi @ Pphi))
        self.theta = self.theta + k * resid
        self.theta[0] = min(p.gain_max, max(p.gain_min, float(self.theta[0])))
        P = P - np.outer(k, Pphi)
        self.P = 0.5 * (P + P.T)
        self.samples += 1

    def confidence(self) -> float:
        """How far the information on the gain grew past the prior (0 ... 1)."""
        info = 1.0 - math.sqrt(max(self.P[0, 0], 0.0) / self.P0[0, 0])
        return max(0.0, min(1.0, info / self.params.confidence_full))

    def fit(self) -> AxisFit:
        p = self.params
        raw = float(self.theta[0])
        conf = self.confidence()
        gain = 1.0 + conf * (raw - 1.0)
        if abs(gain - 1.0) < p.gain_deadband:
            gain = 1.0
        return AxisFit(gain, conf, raw, float(self.theta[1]), self.samples, self.outliers)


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
    """The design model's LTI block of one axis driven by the same commands (exact ZOH steps)."""

    def __init__(self, axis: AxisParams, step_s: float) -> None:
        self.d = discretise_axis(axis, step_s)
        self.step_s = step_s
        self.s1 = self.s2 = 0.0

    def advance(self, u_mps: float) -> None:
        (a11, a12), (a21, a22) = self.d.ad
        b1, b2 = self.d.bd
        # The block's input is the map's steady speed itself (steady output K u).
        self.s1, self.s2 = (
            a11 * self.s1 + a12 * self.s2 + b1 * u_mps,
            a21 * self.s1 + a22 * self.s2 + b2 * u_mps,
        )

    def settle(self, speed_mps: float) -> None:
        """The steady state of ``speed_mps``."""
        self.s1 = speed_mps / self.d.c[0] if self.d.c[0] != 0.0 else 0.0
        self.s2 = 0.0

    @property
    def speed(self) -> float:
        return self.d.c[0] * self.s1 + self.d.c[1] * self.s2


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
    ) -> None:
        self.params = params
        self.maps = (map_x, map_y)
        self.axes = (AxisGainEstimator(params), AxisGainEstimator(params))
        self.design_axes = design_axes
        self.at_delay_s = at_delay_s
        self.reset()

    def reset(self) -> None:
        for axis in self.axes:
            axis.reset()
        self._twins = (_Twin(self.design_axes[0], _TWIN_STEP_S), _Twin(self.design_axes[1], _TWIN_STEP_S))
        self._twin_t: float | None = None
        self._synced = False
        # (time sent, F_x, F_y, active): long enough for a 0.3 s delay at 200 Hz estimate updates.
        self._commands: deque[tuple[float, float, float, bool]] = deque(maxlen=256)
        self._times: deque[float] = deque(maxlen=256)
        self._last_sample: float | None = None

    def _map_speeds(self, pitch: float, roll: float) -> tuple[float, float]:
        roll, pitch = saturate_tilt(max(-1.0, min(1.0, roll)), max(-1.0, min(1.0, pitch)))
        return extended_forward(self.maps[0], pitch), extended_forward(self.maps[1], roll)

    def _acting(self, t: float) -> tuple[float, float, bool] | None:
        """The command acting on the drone at ``t`` (sent ``at_delay_s`` before); None before any."""
        i = bisect.bisect_right(self._times, t + 1e-9) - 1
        if i < 0:
            return None
        _, fx, fy, active = self._commands[i]
        return fx, fy, active

    def observe(
        self, now: float, vbx_mps: float, vby_mps: float, pitch: float, roll: float, active: bool
    ) -> None:
        if not self.params.enabled:
            return
        if self._times and now <= self._times[-1]:
            return
        fx, fy = self._map_speeds(pitch, roll)
        self._commands.append((now, fx, fy, active))
        self._times.append(now)
        if self._twin_t is None:
            self._twin_t = now
        while self._twin_t + _TWIN_STEP_S <= now + 1e-9:
            acting = self._acting(self._twin_t + 0.5 * _TWIN_STEP_S - self.at_delay_s)
            self._twin_t += _TWIN_STEP_S
            if acting is None or not acting[2]:
                self._synced = False
                continue
            if not self._synced:
                # Start from the plant's speed, as a steady state (the twin knows nothing before).
                self._twins[0].settle(vbx_mps)
                self._twins[1].settle(vby_mps)
                self._synced = True
                self._last_sample = now
            self._twins[0].advance(acting[0])
            self._twins[1].advance(acting[1])
        if not self._synced or self._last_sample is None or now - self._last_sample < self.params.sample_s:
            return
        dt = now - self._last_sample
        self._last_sample = now
        self.axes[0].update(self._twins[0].speed, vbx_mps, dt)
        self.axes[1].update(self._twins[1].speed, vby_mps, dt)

    def fits(self) -> tuple[AxisFit, AxisFit]:
        return self.axes[0].fit(), self.axes[1].fit()


_TWIN_STEP_S = 0.005
