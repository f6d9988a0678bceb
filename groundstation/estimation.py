"""Kalman filter of the seed paper's section 4.1: the simplified model plus constant-wind states.

Model (per body axis, the design model's Fig. 3 blocks): the PCMD fraction goes through the 2D tilt
saturation and the static map to the steady speed ``u`` it would produce; the LTI block
``G(s) = K (s/wz + 1) / ((s/wn)^2 + (2 xi/wn) s + 1)`` (controllable canonical states ``s1, s2``,
exact zero-order-hold discretisation shared with the simulator) gives the body speed ``v = C s``;
the world position integrates the body speed rotated by yaw. The constant wind ``w`` (world frame,
m/s) is the steady drift it causes: it enters each axis's LTI input as ``R(-yaw) w / K``, the way a
constant disturbance moves a drone that holds zero tilt. State (8)::

    x = [px, py, s1x, s2x, s1y, s2y, wx, wy]

Measurements: motion-capture position (world, 2) and the drone's optical-flow velocity (body, 2;
equivalent to fusing it rotated into the world by yaw, but exact because the LTI states are in the
body axes). Each group is gated by its Mahalanobis distance ``y^T S^-1 y`` against ``gate_chi2`` and
skipped (and counted) when it fails; a missing group is simply not fused, both missing is
``update(None)`` (predict only). After ``reacquire_after`` consecutive rejected mocap fixes the
filter starts again from the fix (no wind, the initial covariance), and after as many rejected
navdata speeds the body speeds start again from the measurement, so neither a bad initial guess
nor a diverged speed or wind can lock the filter out.

Link delay (issue 11, :meth:`Estimator.set_delays`): a PCMD sent at ``t`` acts on the drone at
``t + at_delay``, so the prediction over ``[t0, t1]`` uses the command sent ``at_delay`` before the
interval's midpoint; a navdata speed received at ``t`` was measured at ``t - navdata_delay``, and a
mocap fix of age ``a`` at ``t - a``: each is fused as a lagged innovation against the filter's own
history at that time (``z - h(x(t - lag))``), applied to the current state. :meth:`ahead` predicts
the current estimate over ``at_delay`` with the commands already in flight, which is the state the
next command will start acting on (a Smith predictor on the filter).

The identified plant (issue 11, control/adaptation.py): ``input_gain`` scales each axis's
steady-speed input and :attr:`Estimator.lag_scale` is the plant's time constant per the design's;
the config's ``lag_model_fraction`` says how much of it the LTI block takes (exact steps of the
time-scaled block, :func:`scaled_discretisation`) and ``lag_noise_power`` how much the model error
grows with it (docs/estimator.md: what each does on the benchmark's plants).

Implementation (issue 17: the tick's p99 < 1 ms): the textbook Kalman filter (x, P, F, B, Q, H, R)
written out for this model, without filterpy. The per-axis discretisation is a closed form of the
2x2 matrix exponential (no ``expm``, so a jittery real-time ``dt`` costs microseconds); the predict
matrix ``G = [F | su B | L]`` (Q folded in as ``G``'s extra columns) is assembled from per-``dt``
templates and cached for the last few ``(dt, yaw)``; P lives in the corner of a work matrix
``W = blockdiag(P, I6)`` so that the predict and each gated Joseph-form update (filterpy's) are one
``G W G^T`` each; the 2x2 innovation covariance is inverted in closed form, and the mean, gating,
history and estimate are plain Python floats (each numpy call on arrays this small costs about as
much as 50 float operations: issue 17 counts calls, not flops).
``bench/baseline_estimator.py`` keeps the previous filterpy-based version;
``tests/unit/test_estimation_equivalence.py`` checks both give the same estimates.
"""

# Kalman-filter textbook names (F, B, Q, H, R, S, P) are kept upper case on purpose.
# ruff: noqa: N802, N803, N806

from __future__ import annotations

import bisect
import collections
import dataclasses
import math

import numpy as np
import numpy.typing as npt

from sim_backend.models.common import saturate_tilt
from sim_backend.models.simplified import AxisDiscretisation, AxisParams, SimplifiedParams

FloatArray = npt.NDArray[np.float64]
DIM_X = 8
PX, PY, S1X, S2X, S1Y, S2Y, WX, WY = range(DIM_X)


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    mocap_std_m: float = 0.005
    velocity_std_mps: float = 0.1
    input_std_mps: float = 0.3  # model error, as noise on the LTI input (m/s of steady speed)
    wind_walk_mps_per_sqrt_s: float = 0.02  # how fast the "constant" wind may drift
    position_walk_m_per_sqrt_s: float = 0.005
    initial_position_std_m: float = 0.2
    initial_speed_std_mps: float = 0.3
    initial_wind_std_mps: float = 0.3
    gate_chi2: float = 16.0  # 2 dof: 99.97 %; 0 disables the gate
    reacquire_after: int = 10
    use_velocity: bool = True
    # The plant's identified lag scale ``s`` per axis (control/adaptation.py, :attr:`Estimator.
    # lag_scale`): the filter predicts with the design's LTI block ``1 + f (s - 1)`` times slower
    # (``f = lag_model_fraction``; 0: the design's lag) and takes its model error (the input noise)
    # ``s ** lag_noise_power`` times the design's. docs/estimator.md has what each does on the
    # benchmark's plants (the physical plant's identified lag is not a time scale of its
    # response: predicting with it costs more than it gains; the noise is what helps).
    lag_model_fraction: float = 0.0
    lag_noise_power: float = 1.0

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool):
                continue
            if field.name == "lag_model_fraction":
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"lag_model_fraction: got {value!r}, expected a fraction in [0, 1]")
            elif field.name == "lag_noise_power":
                if not 0.0 <= value <= 4.0:
                    raise ValueError(f"lag_noise_power: got {value!r}, expected a number in [0, 4]")
            elif field.name == "gate_chi2":
                if value < 0.0:
                    raise ValueError(f"gate_chi2: got {value!r}, expected a number >= 0 (0 = off)")
            elif field.name == "reacquire_after":
                if value < 1:
                    raise ValueError(f"reacquire_after: got {value!r}, expected at least 1")
            elif not value > 0.0:
                raise ValueError(f"{field.name}: got {value!r}, expected a positive number")


@dataclasses.dataclass(frozen=True)
class StateEstimate:
    """The filtered state the FSM and the mid-level controller use (world frame unless noted)."""

    t: float
    x_m: float
    y_m: float
    vx_mps: float
    vy_mps: float
    wind_x: float  # m/s, world
    wind_y: float
    vx_body_mps: float
    vy_body_mps: float
    std_x_m: float
    std_y_m: float
    mocap_used: bool


@dataclasses.dataclass(frozen=True)
class EstimatorOutput:
    """Everything the log needs: state, covariance, innovations and counters."""

    t: float
    x: tuple[float, ...]
    P: tuple[tuple[float, ...], ...]
    innovation_pos: tuple[float, float] | None  # z - Hx of the last mocap fix (None: none this step)
    nis_pos: float | None  # normalised innovation squared (Mahalanobis distance squared)
    innovation_vel: tuple[float, float] | None
    nis_vel: float | None
    rejected_pos: int
    rejected_vel: int
    mocap_dropouts: int
    reacquisitions: int


def closed_form_discretisation(axis: AxisParams, dt: float) -> AxisDiscretisation:
    """The exact zero-order-hold discretisation of one axis, as
    :func:`sim_backend.models.simplified.discretise_axis` computes it with ``expm``, in closed form.

    ``A = [[0, 1], [-wn^2, 2 sigma]]`` (``sigma = -xi wn``) has ``e^{At} = e^{sigma t} (ch I + sh
    (A - sigma I))`` with ``ch, sh = cosh(d t), sinh(d t)/d`` for ``d^2 = sigma^2 - wn^2 > 0``
    (cos/sin when negative, ``1, t`` at critical damping); ``A`` is invertible (``det = wn^2``), so
    ``Bd = A^-1 (Ad - I) B``, ``Pd = C A^-1 (Ad - I)`` and ``pb = C A^-1 (A^-1 (Ad - I) - t I) B``.
    """
    if not dt > 0.0:
        raise ValueError(f"dt: got {dt!r}, expected a positive number")
    wn, xi, k = axis.wn_radps, axis.xi, axis.K
    w2 = wn * wn
    c0 = k * w2
    c1 = 0.0 if axis.wz_radps is None else c0 / axis.wz_radps
    sigma = -xi * wn
    d2 = sigma * sigma - w2
    if d2 > 0.0:
        d = math.sqrt(d2)
        sh = math.sinh(d * dt) / d
        ch_m1 = 2.0 * math.sinh(0.5 * d * dt) ** 2  # cosh - 1 without the cancellation
    elif d2 < 0.0:
        d = math.sqrt(-d2)
        sh = math.sin(d * dt) / d
        ch_m1 = -2.0 * math.sin(0.5 * d * dt) ** 2
    else:
        sh, ch_m1 = dt, 0.0
    ch = 1.0 + ch_m1
    ex_m1 = math.expm1(sigma * dt)
    ex = 1.0 + ex_m1
    # M = Ad - I, each diagonal term written so that its O(1) parts cancel exactly.
    m00 = ex_m1 * (ch - sh * sigma) + ch_m1 - sh * sigma
    m11 = ex_m1 * (ch + sh * sigma) + ch_m1 + sh * sigma
    m01 = ex * sh
    m10 = -ex * sh * w2
    # A^-1 = [[2 sigma, -1], [wn^2, 0]] / wn^2
    i00 = (2.0 * sigma * m00 - m10) / w2
    i01 = (2.0 * sigma * m01 - m11) / w2
    i10, i11 = m00, m01
    pb = c0 * (2.0 * sigma * i01 - (i11 - dt)) / w2 + c1 * i01
    return AxisDiscretisation(
        dt=dt,
        ad=((1.0 + m00, m01), (m10, 1.0 + m11)),
        bd=(i01, i11),
        c=(c0, c1),
        pd=(c0 * i00 + c1 * i10, c0 * i01 + c1 * i11),
        pb=pb,
        input_per_speed=1.0 / c0,
    )


def scaled_discretisation(axis: AxisParams, dt: float, scale: float) -> AxisDiscretisation:
    """One axis's step with its LTI block ``scale`` times slower (every pole and zero divided by
    ``scale``, as :func:`groundstation.control.adaptation.scaled_axis`), in the realisation
    ``(A / scale, B / scale, C)`` of the design's canonical states.

    ``C`` is the design's whatever the scale, so the speed ``v = C s`` (what the filter fuses and
    hands out) stays continuous when the identified scale changes in flight. With ``tau = t /
    scale`` the step is the design's over ``dt / scale``: ``Ad`` and ``Bd`` are its own, and the
    displacement integrals (over real time) are its ``Pd`` and ``pb`` times ``scale``.
    """
    if scale == 1.0:
        return closed_form_discretisation(axis, dt)
    if not scale > 0.0:
        raise ValueError(f"scale: got {scale!r}, expected a positive number")
    d = closed_form_discretisation(axis, dt / scale)
    return AxisDiscretisation(
        dt=dt,
        ad=d.ad,
        bd=d.bd,
        c=d.c,
        pd=(scale * d.pd[0], scale * d.pd[1]),
        pb=scale * d.pb,
        input_per_speed=d.input_per_speed,
    )


LAG_SCALE_STEP = 0.05
"""The filter's lag scale is quantised to this (its step templates are cached per scale: a
continuously moving identified scale would rebuild them every tick)."""


def quantise_scale(scale: float) -> float:
    """The lag scale the filter predicts with: ``scale`` rounded to :data:`LAG_SCALE_STEP`, at
    least that step (1.0 stays exactly 1.0, the design's own step)."""
    q = round(scale / LAG_SCALE_STEP) * LAG_SCALE_STEP
    return max(LAG_SCALE_STEP, round(q, 6))


class _StepTemplate:
    """What one step of ``dt`` needs that does not depend on the heading: both axes'
    discretisations (each at its lag scale), the heading-free part of the fused predict matrix
    ``G0 = [F0 | su B0 | L]`` (``su`` the input noise's standard deviation, ``L L^T`` the random
    walks' part of Q) and the scalars."""

    __slots__ = ("G0", "coef", "mean")

    def __init__(
        self,
        model: SimplifiedParams,
        config: EstimatorConfig,
        dt: float,
        scales: tuple[float, float] = (1.0, 1.0),
    ) -> None:
        f = config.lag_model_fraction
        dx = scaled_discretisation(model.x, dt, 1.0 + f * (scales[0] - 1.0))
        dy = scaled_discretisation(model.y, dt, 1.0 + f * (scales[1] - 1.0))
        # The model error as input noise, per axis, grown with the identified lag: a plant off the
        # design by that much is that much less predictable by it (and a time-scaled model passes
        # only ``1 / scale`` of its input noise to the speed per step: with power 1 the speed's
        # uncertainty per second stays the design's).
        pw = config.lag_noise_power
        sux, suy = config.input_std_mps * scales[0] ** pw, config.input_std_mps * scales[1] ** pw
        G0 = np.zeros((DIM_X, _DIM_G))
        G0[:, :DIM_X] = np.eye(DIM_X)
        G0[S1X, S1X], G0[S1X, S2X] = dx.ad[0]
        G0[S2X, S1X], G0[S2X, S2X] = dx.ad[1]
        G0[S1Y, S1Y], G0[S1Y, S2Y] = dy.ad[0]
        G0[S2Y, S1Y], G0[S2Y, S2Y] = dy.ad[1]
        G0[S1X, DIM_X], G0[S2X, DIM_X] = sux * dx.bd[0], sux * dx.bd[1]
        G0[S1Y, DIM_X + 1], G0[S2Y, DIM_X + 1] = suy * dy.bd[0], suy * dy.bd[1]
        # The random walks' standard deviations over dt (Q0 = their squares on the diagonal).
        wind, pos = (
            config.wind_walk_mps_per_sqrt_s * math.sqrt(dt),
            config.position_walk_m_per_sqrt_s * math.sqrt(dt),
        )
        for col, (row, std) in enumerate(((PX, pos), (PY, pos), (WX, wind), (WY, wind)), start=DIM_X + 2):
            G0[row, col] = std
        G0.setflags(write=False)
        self.G0 = G0
        kx, ky = model.x.K, model.y.K
        self.coef = (
            dx.pd[0], dx.pd[1], dy.pd[0], dy.pd[1], sux * dx.pb, suy * dy.pb,
            dx.pb / kx, dy.pb / ky, dx.bd[0] / kx, dx.bd[1] / kx, dy.bd[0] / ky, dy.bd[1] / ky,
        )  # fmt: skip
        # The same step as scalars, for propagating the mean alone (_mean_step).
        self.mean = (
            dx.ad[0][0], dx.ad[0][1], dx.ad[1][0], dx.ad[1][1], dy.ad[0][0], dy.ad[0][1],
            dy.ad[1][0], dy.ad[1][1], dx.bd[0], dx.bd[1], dy.bd[0], dy.bd[1],
            dx.pd[0], dx.pd[1], dy.pd[0], dy.pd[1], dx.pb, dy.pb, 1.0 / kx, 1.0 / ky,
        )  # fmt: skip


# The covariance lives in the top-left corner of a 14 x 14 work matrix ``W = blockdiag(P, I6)``:
# with ``G = [F | su B | L]`` (``L`` the random walks' standard deviations) the predict
# ``F P F^T + su^2 B B^T + L L^T`` is ``G W G^T``, and with ``G = [I - K H | sqrt(r) K | 0]`` the
# Joseph update ``(I - KH) P (I - KH)^T + r K K^T`` is ``G W G^T`` too: two matrix products per
# predict or update instead of six or seven small numpy calls (each costs about as much as 50
# Python float operations, whatever the size of these arrays).
_DIM_G = DIM_X + 6


def _flat(*cells: tuple[int, int]) -> npt.NDArray[np.intp]:
    # An index array, not a list: numpy would convert a list on every assignment.
    return np.array([r * _DIM_G + c for r, c in cells], dtype=np.intp)


# The heading-dependent cells of G, in the order Estimator._build_predict fills them.
_G_CELLS = _flat(
    (PX, S1X), (PX, S2X), (PX, S1Y), (PX, S2Y), (PY, S1X), (PY, S2X), (PY, S1Y), (PY, S2Y),
    (PX, WX), (PX, WY), (PY, WX), (PY, WY),
    (S1X, WX), (S1X, WY), (S2X, WX), (S2X, WY), (S1Y, WX), (S1Y, WY), (S2Y, WX), (S2Y, WY),
    (PX, DIM_X), (PY, DIM_X), (PX, DIM_X + 1), (PY, DIM_X + 1),
)  # fmt: skip


_I8 = np.eye(DIM_X)
_I8.setflags(write=False)
_E2 = np.ascontiguousarray(_I8[:, :2])  # H^T of the position fix
_E2.setflags(write=False)
_new_object = object.__new__
_set_attr = object.__setattr__


def _make_estimate(
    t: float,
    x_m: float,
    y_m: float,
    vx_mps: float,
    vy_mps: float,
    wind_x: float,
    wind_y: float,
    vx_body_mps: float,
    vy_body_mps: float,
    std_x_m: float,
    std_y_m: float,
    mocap_used: bool,
) -> StateEstimate:
    """``StateEstimate(...)`` without the frozen dataclass's ``__init__`` (one ``object.__setattr__``
    per field: ~5x a plain constructor, and the filter makes two estimates per tick). The instance
    is the same: same fields, equal, frozen."""
    est: StateEstimate = _new_object(StateEstimate)
    _set_attr(
        est,
        "__dict__",
        {
            "t": t, "x_m": x_m, "y_m": y_m, "vx_mps": vx_mps, "vy_mps": vy_mps, "wind_x": wind_x,
            "wind_y": wind_y, "vx_body_mps": vx_body_mps, "vy_body_mps": vy_body_mps,
            "std_x_m": std_x_m, "std_y_m": std_y_m, "mocap_used": mocap_used,
        },
    )  # fmt: skip
    return est


class _FilterState:
    """The filter's mean and covariance under the textbook names the flight log and the tests read:
    ``x`` (8 x 1 array, a fresh copy on each read; the filter keeps the mean as Python floats in
    ``xl``, cheaper for 8 numbers) and ``P`` (8 x 8, a view of the work matrix ``W``: writes to it
    are the filter's; assigning copies into it)."""

    __slots__ = ("W", "_P", "xl")

    def __init__(self, x: list[float], P: npt.ArrayLike) -> None:
        self.xl = x
        self.W = np.eye(_DIM_G)
        self._P = self.W[:DIM_X, :DIM_X]
        self.P = P

    @property
    def P(self) -> FloatArray:
        return self._P

    @P.setter
    def P(self, value: npt.ArrayLike) -> None:
        values = np.asarray(value, dtype=float)
        if values.shape != (DIM_X, DIM_X):
            raise ValueError(f"P: expected {DIM_X} x {DIM_X} values, got {values.shape}")
        self._P[...] = values

    @property
    def x(self) -> FloatArray:
        return np.array(self.xl).reshape(DIM_X, 1)

    @x.setter
    def x(self, value: npt.ArrayLike) -> None:
        values = np.asarray(value, dtype=float).reshape(-1)
        if values.shape != (DIM_X,):
            raise ValueError(f"x: expected {DIM_X} values, got {values.shape[0]}")
        self.xl = values.tolist()


class Estimator:
    """``step(now, pitch, roll, mocap_xy, velocity_body, yaw) -> StateEstimate`` once per tick.

    ``command_pitch``/``command_roll`` are the PCMD fractions *in effect since the previous step*
    (the ones sent at the previous tick; 0, 0 while the drone hovers on its own).
    """

    def __init__(
        self,
        design_model: SimplifiedParams,
        config: EstimatorConfig,
        dt: float,
        x0_m: float = 0.0,
        y0_m: float = 0.0,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"dt: got {dt!r}, expected a positive number")
        self.model = design_model
        self.config = config
        self.dt = dt
        self._gate = config.gate_chi2
        self._templates: dict[tuple[float, float, float], _StepTemplate] = {}  # (dt, scale x, scale y)
        self._steps: dict[float, _StepTemplate] = {}  # by exact dt at the current scales (no rounding)
        self._scales = (1.0, 1.0)
        self._raw_scales = (1.0, 1.0)  # the last value set, before quantising
        self._predicts: dict[tuple[_StepTemplate, float], FloatArray] = {}
        # C of each axis does not depend on dt: the body speeds are v = C s.
        cx = closed_form_discretisation(design_model.x, dt).c
        cy = closed_form_discretisation(design_model.y, dt).c
        self._cx, self._cy = cx, cy
        Hv = np.zeros((2, DIM_X))
        Hv[0, S1X], Hv[0, S2X] = cx
        Hv[1, S1Y], Hv[1, S2Y] = cy
        Hv.setflags(write=False)
        HvT = np.zeros((_DIM_G, 2))  # P H^T = W[:8] HvT (zero rows past the state)
        HvT[:DIM_X] = Hv.T
        self._Hv, self._HvT = Hv, HvT
        self._r_pos = config.mocap_std_m**2
        self._r_vel = config.velocity_std_mps**2
        # The update matrices G = [I - K H | sqrt(r) K], one per measurement (the position's keeps
        # its identity columns 2..7 for good), and views of the parts each update rewrites.
        self._G_pos = np.zeros((DIM_X, _DIM_G))
        self._G_pos[:, :DIM_X] = _I8
        self._G_pos_IKH, self._G_pos_K = self._G_pos[:, :2], self._G_pos[:, DIM_X : DIM_X + 2]
        self._G_vel = np.zeros((DIM_X, _DIM_G))
        self._G_vel_IKH, self._G_vel_K = self._G_vel[:, :DIM_X], self._G_vel[:, DIM_X : DIM_X + 2]
        # The steady speeds of the last few (pitch, roll, gains): a command stays in effect over
        # several steps, and a tick's step and ``ahead`` ask for two or three different ones.
        self._inputs: dict[tuple[float, float, float, float], tuple[float, float]] = {}
        self.at_delay_s = 0.0
        self.navdata_delay_s = 0.0
        self.input_gain = (1.0, 1.0)  # the plant's identified gain per body axis (control/adaptation.py)
        self.kf = _FilterState([0.0] * DIM_X, np.eye(DIM_X))
        self.reset(x0_m, y0_m)

    @property
    def lag_scale(self) -> tuple[float, float]:
        """The plant's time constant per body axis relative to the design model's (1, 1: as
        designed), quantised (:func:`quantise_scale`): the filter predicts with the design model's
        LTI block that many times slower (control/adaptation.py identifies it in flight). Without
        it a slower plant's lag ends up in the wind states after every corner."""
        return self._scales

    @lag_scale.setter
    def lag_scale(self, value: tuple[float, float]) -> None:
        if value == self._raw_scales:
            return  # the common case, every tick: nothing to quantise
        self._raw_scales = value
        scales = (quantise_scale(value[0]), quantise_scale(value[1]))
        if scales != self._scales:
            self._scales = scales
            self._steps.clear()  # its templates are the old scales'

    def set_delays(self, at_delay_s: float, navdata_delay_s: float) -> None:
        """The one-way link delays to propagate over (measured or configured; 0: none)."""
        if not (at_delay_s >= 0.0 and navdata_delay_s >= 0.0):
            raise ValueError("delay: expected numbers >= 0 s")
        self.at_delay_s = float(at_delay_s)
        self.navdata_delay_s = float(navdata_delay_s)

    def _initial_variances(self) -> FloatArray:
        """The diagonal of the covariance at a (re)start."""
        cfg = self.config
        ax, ay = self.model.x, self.model.y
        # s1 per m/s of speed is 1/(K wn^2); the initial speed spread maps onto s1.
        s1x_std = cfg.initial_speed_std_mps / (ax.K * ax.wn_radps**2)
        s1y_std = cfg.initial_speed_std_mps / (ay.K * ay.wn_radps**2)
        return np.array(
            [
                cfg.initial_position_std_m**2,
                cfg.initial_position_std_m**2,
                s1x_std**2,
                (s1x_std * ax.wn_radps) ** 2,
                s1y_std**2,
                (s1y_std * ay.wn_radps) ** 2,
                cfg.initial_wind_std_mps**2,
                cfg.initial_wind_std_mps**2,
            ]
        )

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, now: float | None = None) -> None:
        kf = self.kf
        kf.xl = [float(x_m), float(y_m)] + [0.0] * (DIM_X - 2)
        kf.P = np.diag(self._initial_variances())
        self._last_now = now
        self._innov_pos: tuple[float, float] | None = None
        self._innov_vel: tuple[float, float] | None = None
        self._nis_pos: float | None = None
        self._nis_vel: float | None = None
        self.rejected_pos = 0
        self.rejected_vel = 0
        self.mocap_dropouts = 0
        self.reacquisitions = 0
        self._consecutive_rejects = 0
        self._consecutive_vel_rejects = 0
        self._mocap_used = False
        self._t = 0.0 if now is None else now
        # (time sent, pitch, roll) of the commands, and (t, px, py, vbx, vby) of the estimate:
        # enough history for the largest delay the link may have.
        self._commands: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=64)
        self._history: collections.deque[tuple[float, float, float, float, float]] = collections.deque(
            maxlen=64
        )
        self._history_t: collections.deque[float] = collections.deque(maxlen=64)  # bisect without a key

    def _template(self, dt: float) -> _StepTemplate:
        template = self._steps.get(dt)
        if template is not None:
            return template
        # Keyed to the nanosecond: lockstep steps (k * period differences) share one entry (a
        # sub-nanosecond step keeps its own length).
        step = round(dt, 9) or dt
        sx, sy = self._scales
        key = (step, sx, sy)
        template = self._templates.get(key)
        if template is None:
            if len(self._templates) > 32:  # a jittery real-time dt must not grow it without bound
                self._templates.clear()
                self._predicts.clear()
            template = self._templates[key] = _StepTemplate(self.model, self.config, step, self._scales)
        if len(self._steps) > 64:
            self._steps.clear()
        self._steps[dt] = template
        return template

    def transition(self, dt: float, yaw_rad: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """F, B (per steady-speed input, body x/y) and Q for one step of ``dt`` at heading ``yaw``
        (fresh arrays). The filter itself propagates the mean with :meth:`_mean_step` (the same
        ``F x + B u``) and the covariance with the fused ``G = [F | su B]`` (``F P F^T + Q``)."""
        G = self._predict_matrix(dt, yaw_rad)
        F = G[:, :DIM_X].copy()
        pw = self.config.lag_noise_power
        su = self.config.input_std_mps
        B = G[:, DIM_X : DIM_X + 2] / np.array([su * self._scales[0] ** pw, su * self._scales[1] ** pw])
        noise = G[:, DIM_X:]
        return F, B, noise @ noise.T

    def _predict_matrix(self, dt: float, yaw_rad: float) -> FloatArray:
        """``G = [F | su B | L]`` of one ``(dt, yaw)`` step, cached for the last few (a tick's steps
        share the heading of the last navdata packet; shared array, callers must not modify it)."""
        tpl = self._template(dt)
        key = (tpl, yaw_rad)  # the template stands for its rounded dt
        G = self._predicts.get(key)
        if G is None:
            G = self._build_predict(tpl, yaw_rad)
            if len(self._predicts) > 8:  # the heading changes with every navdata packet
                self._predicts.clear()
            self._predicts[key] = G
        return G

    @staticmethod
    def _build_predict(tpl: _StepTemplate, yaw_rad: float) -> FloatArray:
        pdx0, pdx1, pdy0, pdy1, pbx, pby, pbx_k, pby_k, bx0_k, bx1_k, by0_k, by1_k = tpl.coef
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        # LTI states: s' = Ad s + Bd (u + wind_body / K); body displacement dpb = Pd s + pb (u +
        # wind_body / K), world = R(yaw) dpb; wind_body = R(-yaw) w: x = c wx + s wy, y = -s wx + c wy.
        cs = c * s * (pbx_k - pby_k)
        G = tpl.G0.copy()
        G.ravel()[_G_CELLS] = (  # a view: G0.copy() is contiguous
            c * pdx0, c * pdx1, -s * pdy0, -s * pdy1, s * pdx0, s * pdx1, c * pdy0, c * pdy1,
            c * c * pbx_k + s * s * pby_k, cs, cs, s * s * pbx_k + c * c * pby_k,
            c * bx0_k, s * bx0_k, c * bx1_k, s * bx1_k, -s * by0_k, c * by0_k, -s * by1_k, c * by1_k,
            c * pbx, s * pbx, -s * pby, c * pby,
        )  # fmt: skip
        G.setflags(write=False)
        return G

    @staticmethod
    def _mean_step(
        x: list[float], mean: tuple[float, ...], c: float, s: float, ux: float, uy: float
    ) -> list[float]:
        """``F x + B u`` of one step (the template's ``mean`` scalars) at heading ``(c, s) = (cos,
        sin) yaw``, in scalars (the mean alone is ~30 multiplications: cheaper than any array
        operation)."""
        (ax00, ax01, ax10, ax11, ay00, ay01, ay10, ay11, bx0, bx1, by0, by1,
         px0, px1, py0, py1, pbx, pby, ikx, iky) = mean  # fmt: skip
        px, py, s1x, s2x, s1y, s2y, wx, wy = x
        # Each body axis's LTI input: the command's steady speed plus the wind's, R(-yaw) w / K.
        inx = ux + (c * wx + s * wy) * ikx
        iny = uy + (c * wy - s * wx) * iky
        dbx = px0 * s1x + px1 * s2x + pbx * inx  # body displacement over the step
        dby = py0 * s1y + py1 * s2y + pby * iny
        return [
            px + c * dbx - s * dby,
            py + s * dbx + c * dby,
            ax00 * s1x + ax01 * s2x + bx0 * inx,
            ax10 * s1x + ax11 * s2x + bx1 * inx,
            ay00 * s1y + ay01 * s2y + by0 * iny,
            ay10 * s1y + ay11 * s2y + by1 * iny,
            wx,
            wy,
        ]

    def _gain(
        self, PHT: FloatArray, s00: float, s01: float, s10: float, s11: float, y0: float, y1: float
    ) -> tuple[FloatArray, float] | tuple[None, float]:
        """``K = P H^T S^-1`` and the innovation's ``y^T S^-1 y`` with the 2x2 ``S`` inverted in
        closed form; ``K`` None when the gate rejects the innovation."""
        det = s00 * s11 - s01 * s10
        i00, i01, i10, i11 = s11 / det, -s01 / det, -s10 / det, s00 / det
        nis = y0 * (i00 * y0 + i01 * y1) + y1 * (i10 * y0 + i11 * y1)  # d^2 = y^T S^-1 y
        if self._gate > 0.0 and nis > self._gate:
            return None, nis
        return PHT @ np.array(((i00, i01), (i10, i11))), nis

    def _correct(self, K: FloatArray, y0: float, y1: float, G: FloatArray, r: float, KG: FloatArray) -> None:
        """The mean ``x + K y`` and the Joseph-form covariance ``G W G^T`` (``G``'s ``[I - K H]``
        part already written), filterpy's equations: ``P - K S K^T`` is cheaper but measurably
        less accurate here (the first mocap fix shrinks P 1000-fold)."""
        kf = self.kf
        (k00, k01), (k10, k11), (k20, k21), (k30, k31), (k40, k41), (k50, k51), (k60, k61), (k70, k71) = (
            K.tolist()
        )
        x0, x1, x2, x3, x4, x5, x6, x7 = kf.xl
        kf.xl = [
            x0 + k00 * y0 + k01 * y1,
            x1 + k10 * y0 + k11 * y1,
            x2 + k20 * y0 + k21 * y1,
            x3 + k30 * y0 + k31 * y1,
            x4 + k40 * y0 + k41 * y1,
            x5 + k50 * y0 + k51 * y1,
            x6 + k60 * y0 + k61 * y1,
            x7 + k70 * y0 + k71 * y1,
        ]
        KG[...] = K * math.sqrt(r)
        np.matmul(G @ kf.W, G.T, out=kf._P)

    def _update_pos(self, y0: float, y1: float) -> tuple[bool, tuple[float, float], float]:
        """Gated update with the position fix (``H = [I2 0]``, ``R = r I``), innovation ``z - H x``."""
        kf = self.kf
        W, r = kf.W, self._r_pos
        K, nis = self._gain(
            kf._P[:, :2], W.item(0) + r, W.item(1), W.item(_DIM_G), W.item(_DIM_G + 1) + r, y0, y1
        )
        if K is None:
            return False, (y0, y1), nis
        self._G_pos_IKH[...] = _E2 - K
        self._correct(K, y0, y1, self._G_pos, r, self._G_pos_K)
        return True, (y0, y1), nis

    def _update_vel(self, y0: float, y1: float) -> tuple[bool, tuple[float, float], float]:
        """Gated update with the body speeds (``H = Hv``, ``R = r I``), innovation ``z - H x``."""
        kf = self.kf
        r = self._r_vel
        PHT = kf.W[:DIM_X] @ self._HvT  # rows of W: contiguous
        (cx0, cx1), (cy0, cy1) = self._cx, self._cy
        _, _, (a0, a1), (b0, b1), (c0, c1), (d0, d1), _, _ = PHT.tolist()
        s00 = cx0 * a0 + cx1 * b0 + r  # S = H P H^T + R: Hv picks rows 2..5 of P H^T
        s01 = cx0 * a1 + cx1 * b1
        s10 = cy0 * c0 + cy1 * d0
        s11 = cy0 * c1 + cy1 * d1 + r
        K, nis = self._gain(PHT, s00, s01, s10, s11, y0, y1)
        if K is None:
            return False, (y0, y1), nis
        self._G_vel_IKH[...] = _I8 - K @ self._Hv
        self._correct(K, y0, y1, self._G_vel, r, self._G_vel_K)
        return True, (y0, y1), nis

    def step(
        self,
        now: float,
        command_pitch: float,
        command_roll: float,
        mocap_xy: tuple[float, float] | None,
        velocity_body: tuple[float, float] | None,
        yaw_rad: float,
        mocap_age_s: float = 0.0,
    ) -> StateEstimate:
        """``mocap_age_s``: how long before ``now`` the fix was taken (its frame time)."""
        kf = self.kf
        last = self._last_now
        dt = self.dt if last is None else now - last
        self._last_now = now
        self._t = now
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        if dt > 0.0:
            # The command given here was sent at the previous step; with an AT delay the one acting
            # now was sent ``at_delay`` earlier.
            self._commands.append((now - dt, command_pitch, command_roll))
            ux, uy = self._input(*self._command_at(now - 0.5 * dt - self.at_delay_s))
            tpl = self._template(dt)
            kf.xl = self._mean_step(kf.xl, tpl.mean, c, s, ux, uy)  # x = F x + B u
            G = self._predict_matrix(dt, yaw_rad)
            np.matmul(G @ kf.W, G.T, out=kf._P)  # P = F P F^T + Q
        self._innov_pos = self._innov_vel = None
        self._nis_pos = self._nis_vel = None
        self._mocap_used = False
        if mocap_xy is None:
            self.mocap_dropouts += 1
        else:
            zx, zy = mocap_xy
            xl = kf.xl
            px, py = xl[PX], xl[PY]
            if mocap_age_s > 0.0:
                then = self._past(now - mocap_age_s)
                zx, zy = zx + (px - then[0]), zy + (py - then[1])
            ok, self._innov_pos, self._nis_pos = self._update_pos(float(zx - px), float(zy - py))
            if ok:
                self._consecutive_rejects = 0
                self._mocap_used = True
            else:
                self.rejected_pos += 1
                self._consecutive_rejects += 1
                if self._consecutive_rejects >= self.config.reacquire_after:
                    self._reacquire(mocap_xy)
        if velocity_body is not None and self.config.use_velocity:
            zx, zy = velocity_body
            vbx, vby = self._body_speeds(kf.xl)
            if self.navdata_delay_s > 0.0:
                then = self._past(now - self.navdata_delay_s)
                zx, zy = zx + (vbx - then[2]), zy + (vby - then[3])
            ok, self._innov_vel, self._nis_vel = self._update_vel(float(zx - vbx), float(zy - vby))
            if ok:
                self._consecutive_vel_rejects = 0
            else:
                self.rejected_vel += 1
                self._consecutive_vel_rejects += 1
                if self._consecutive_vel_rejects >= self.config.reacquire_after:
                    self._reacquire_speed(float(zx), float(zy))
        x = kf.xl
        vbx, vby = self._body_speeds(x)
        self._history.append((now, x[PX], x[PY], vbx, vby))
        self._history_t.append(now)
        W = kf.W
        return _make_estimate(
            now, x[PX], x[PY], c * vbx - s * vby, s * vbx + c * vby, x[WX], x[WY], vbx, vby,
            math.sqrt(max(W.item(0), 0.0)), math.sqrt(max(W.item(_DIM_G + 1), 0.0)), self._mocap_used,
        )  # fmt: skip

    def _body_speeds(self, x: list[float]) -> tuple[float, float]:
        (cx0, cx1), (cy0, cy1) = self._cx, self._cy
        return cx0 * x[S1X] + cx1 * x[S2X], cy0 * x[S1Y] + cy1 * x[S2Y]

    def _input(self, pitch: float, roll: float) -> tuple[float, float]:
        """Map-linearised command: the steady speed each body axis is driven towards."""
        gx, gy = self.input_gain
        key = (pitch, roll, gx, gy)
        u = self._inputs.get(key)
        if u is None:
            roll, pitch = saturate_tilt(max(-1.0, min(1.0, roll)), max(-1.0, min(1.0, pitch)))
            u = (gx * self.model.x.static_speed(pitch), gy * self.model.y.static_speed(roll))
            if len(self._inputs) > 16:
                self._inputs.clear()
            self._inputs[key] = u
        return u

    def _command_at(self, t: float) -> tuple[float, float]:
        """The command the drone executes at ``t``: the last one sent at or before it (0, 0 before
        the first)."""
        t += 1e-9
        for t_sent, pitch, roll in reversed(self._commands):
            if t_sent <= t:
                return pitch, roll
        return 0.0, 0.0

    def _past(self, t: float) -> tuple[float, float, float, float]:
        """The filter's (px, py, vbx, vby) at ``t``, interpolated in its history (the oldest one
        before it; the current state when there is no history)."""
        hist = self._history
        if not hist:
            x = self.kf.xl
            vbx, vby = self._body_speeds(x)
            return x[PX], x[PY], vbx, vby
        if t <= hist[0][0]:
            return hist[0][1:]
        i = bisect.bisect_left(self._history_t, t)  # the first record at or after t
        if i >= len(hist):
            return hist[-1][1:]
        prev, rec = hist[i - 1], hist[i]
        span = rec[0] - prev[0]
        f = 0.0 if span <= 0.0 else (t - prev[0]) / span
        return (
            prev[1] + f * (rec[1] - prev[1]),
            prev[2] + f * (rec[2] - prev[2]),
            prev[3] + f * (rec[3] - prev[3]),
            prev[4] + f * (rec[4] - prev[4]),
        )

    def ahead(self, yaw_rad: float) -> StateEstimate:
        """The estimate predicted over the AT delay with the commands already sent (the state the
        next command starts acting on); the estimate itself without an AT delay."""
        horizon = self.at_delay_s
        if horizon <= 0.0 or self._last_now is None:
            return self.estimate(yaw_rad)
        x = self.kf.xl
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        t, end = self._last_now, self._last_now + horizon
        step = self.dt
        while t < end - 1e-9:
            h = min(step, end - t)
            ux, uy = self._input(*self._command_at(t + 0.5 * h - horizon))
            x = self._mean_step(x, self._template(h).mean, c, s, ux, uy)
            t += h
        return self._estimate_of(x, yaw_rad, self._t + horizon)

    def _reacquire(self, xy: tuple[float, float]) -> None:
        """``reacquire_after`` fixes in a row disagreed with the prediction: the filter has diverged,
        so it starts again as at take-off, from the fix, with no wind and the initial covariance.
        Re-initialising the position alone kept the cause (a wrong wind or speed): the estimate ran
        off again within a few ticks, for good (a speed the navdata gate rejects as well). The body
        speeds' means stay: the navdata checks them (and re-initialises them, below)."""
        kf = self.kf
        x = kf.xl
        x[PX], x[PY] = float(xy[0]), float(xy[1])
        x[WX] = x[WY] = 0.0
        kf.P = np.diag(self._initial_variances())
        self._consecutive_rejects = 0
        self.reacquisitions += 1
        self._mocap_used = True

    def _reacquire_speed(self, vbx: float, vby: float) -> None:
        """``reacquire_after`` navdata speeds in a row disagreed: the body speed states start again
        at the measured speeds (steady: no acceleration) with their initial covariance. Counted
        with the position re-acquisitions."""
        kf = self.kf
        x = kf.xl
        (cx0, _), (cy0, _) = self._cx, self._cy
        x[S1X], x[S2X] = vbx / cx0, 0.0
        x[S1Y], x[S2Y] = vby / cy0, 0.0
        initial = self._initial_variances()
        P = kf.P
        for i in (S1X, S2X, S1Y, S2Y):
            P[i, :] = P[:, i] = 0.0
            P[i, i] = initial[i]
        self._consecutive_vel_rejects = 0
        self.reacquisitions += 1

    def estimate(self, yaw_rad: float) -> StateEstimate:
        return self._estimate_of(self.kf.xl, yaw_rad, self._t)

    def _estimate_of(self, x: list[float], yaw_rad: float, t: float) -> StateEstimate:
        vbx, vby = self._body_speeds(x)
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        W = self.kf.W
        return _make_estimate(
            t, x[PX], x[PY], c * vbx - s * vby, s * vbx + c * vby, x[WX], x[WY], vbx, vby,
            math.sqrt(max(W.item(0), 0.0)), math.sqrt(max(W.item(_DIM_G + 1), 0.0)), self._mocap_used,
        )  # fmt: skip

    @property
    def output(self) -> EstimatorOutput:
        kf = self.kf
        return EstimatorOutput(
            t=self._t,
            x=tuple(kf.xl),
            P=tuple(tuple(row) for row in kf.P.tolist()),
            innovation_pos=self._innov_pos,
            nis_pos=self._nis_pos,
            innovation_vel=self._innov_vel,
            nis_vel=self._nis_vel,
            rejected_pos=self.rejected_pos,
            rejected_vel=self.rejected_vel,
            mocap_dropouts=self.mocap_dropouts,
            reacquisitions=self.reacquisitions,
        )
