"""The plant's static speed map identified in flight from a drag law (issue 11, session 7).

A quadrotor's body speed along an axis answers the tilt through gravity and air drag::

    dv/dt = p tan(theta) - q v|v| + r

``theta`` is the commanded tilt (PCMD fraction times ``euler_angle_max``) once it has acted (one
AT delay after it was sent, through the attitude's first-order lag), ``p`` the tilt's
acceleration (g for an ideal thrust), ``q`` the quadratic drag per mass, ``r`` a steady offset
(wind, trim: it must not be mistaken for drag). The law is linear in ``(p, q, r)``: over each
sample interval ``dv = p integral(tan theta) - q integral(v|v|) + r dt``, fitted by weighted least
squares with exponential forgetting. Its steady state is the static map

    v(u) = sign(u) sqrt(p tan(theta_max |u|) / q)

over the whole command range, identified from any part of the flight: no steady state has to be
reached (the physical plant's time constant is 2-3 s, the route's straights are shorter). The
sign of each axis's speed per command is the design map's.

The fit is *confident* once its relative standard errors of ``p`` and ``q`` are both below
``rel_std``, the axis has flown at least ``min_speed_mps`` (the quadratic term is only seen at
speed) and ``p`` is within ``p_tolerance`` of g: a thrust-levelled tilt accelerates by
``g tan(theta)``, so a law needing another ``p`` is not this plant's (the paper's Fig. 6 model, a
linear one, fits ``p`` ~ 27 m/s² on x). The controller uses the fit only on a plant the lag
identification has already found slower than the design (:mod:`groundstation.control.controller`;
never the linear cea2013 model), and only on an axis whose time constant is as designed.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from groundstation.control.midlevel import FrictionMap

G_MPS2 = 9.81
# The commands the identified map is tabulated at (the map is odd; 0 included once).
_MAP_COMMANDS = (0.025, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0)


@dataclasses.dataclass(frozen=True)
class DragFit:
    """One axis's drag-law fit (``p`` m/s² per unit of tan(tilt), ``q`` 1/m, ``r`` m/s²)."""

    p: float
    q: float
    r: float
    rel_std_p: float
    rel_std_q: float
    samples: int
    top_speed_mps: float  # the largest |v| the fit has seen
    confident: bool

    def reach_mps(self, tilt_max_rad: float) -> float:
        """The steady speed at full command (0 when the fit has no positive drag)."""
        if not (self.p > 0.0 and self.q > 0.0):
            return 0.0
        return math.sqrt(self.p * math.tan(tilt_max_rad) / self.q)


class DragAxisEstimator:
    """The drag-law fit of one body axis: :meth:`step` per twin step with the acting drive
    ``tan(theta)`` (signed as the axis's speed), :meth:`sample` with the measured body speed."""

    __slots__ = ("_a", "_b", "_d_int", "_fit", "_lag", "_n", "_syy", "_theta", "_top", "_v_prev",
                 "forgetting_per_s", "lag_s", "min_speed_mps", "p_tolerance", "rel_std")  # fmt: skip

    def __init__(
        self,
        lag_s: float,
        forgetting_per_s: float = 0.0,
        rel_std: float = 0.05,
        min_speed_mps: float = 1.0,
        p_tolerance: float = 0.5,
    ) -> None:
        if not lag_s >= 0.0:
            raise ValueError(f"drag_attitude_lag_s: got {lag_s!r}, expected a number >= 0")
        self.lag_s = lag_s
        self.forgetting_per_s = forgetting_per_s
        self.rel_std = rel_std
        self.min_speed_mps = min_speed_mps
        self.p_tolerance = p_tolerance
        self.reset()

    def reset(self) -> None:
        self._a = np.zeros((3, 3))
        self._b = np.zeros(3)
        self._syy = 0.0
        self._n = 0
        self._top = 0.0
        self._theta: np.ndarray | None = None  # the fit after the last sample
        self._fit: DragFit | None = None  # its summary, built when first asked
        self.resync()

    def resync(self) -> None:
        """Forget the interval in progress (after the drone flew its own hover)."""
        self._lag = 0.0  # the attitude-lagged drive
        self._d_int = 0.0
        self._v_prev: float | None = None

    def step(self, drive: float, dt_s: float) -> None:
        """The acting drive ``tan(theta)`` over one step of ``dt_s``."""
        if self.lag_s > 0.0:
            self._lag += (drive - self._lag) * (1.0 - math.exp(-dt_s / self.lag_s))
        else:
            self._lag = drive
        self._d_int += self._lag * dt_s

    def sample(self, speed_mps: float, dt_s: float) -> None:
        """The measured speed now, ``dt_s`` after the previous sample."""
        v_prev, self._v_prev = self._v_prev, speed_mps
        d_int, self._d_int = self._d_int, 0.0
        if v_prev is None or dt_s <= 0.0:
            return
        quad = 0.5 * (v_prev * abs(v_prev) + speed_mps * abs(speed_mps)) * dt_s
        phi = np.array([d_int, -quad, dt_s])
        y = speed_mps - v_prev
        lam = math.exp(-self.forgetting_per_s * dt_s)
        self._a = lam * self._a + np.outer(phi, phi)
        self._b = lam * self._b + phi * y
        self._syy = lam * self._syy + y * y  # the fit's residual power is syy - theta . b
        self._n += 1
        self._top = max(self._top, abs(speed_mps))
        self._theta = self._solve() if self._n >= 3 else None
        self._fit = None

    def _solve(self) -> np.ndarray | None:
        try:
            return np.linalg.solve(self._a + 1e-12 * np.eye(3), self._b)
        except np.linalg.LinAlgError:
            return None

    def fit(self) -> DragFit:
        """The fit after the last sample (the same object until the next one)."""
        if self._fit is None:
            self._fit = self._compute_fit()
        return self._fit

    def _compute_fit(self) -> DragFit:
        theta = self._theta
        if theta is None:
            return DragFit(0.0, 0.0, 0.0, math.inf, math.inf, self._n, self._top, False)
        p, q, r = (float(x) for x in theta)
        sigma2 = max(self._syy - float(theta @ self._b), 0.0) / max(self._n - 3, 1)
        try:
            cov = sigma2 * np.linalg.inv(self._a)
        except np.linalg.LinAlgError:
            return DragFit(p, q, r, math.inf, math.inf, self._n, self._top, False)
        rel_p = math.sqrt(max(float(cov[0, 0]), 0.0)) / abs(p) if p != 0.0 else math.inf
        rel_q = math.sqrt(max(float(cov[1, 1]), 0.0)) / abs(q) if q != 0.0 else math.inf
        confident = (
            p > 0.0
            and q > 0.0
            and rel_p < self.rel_std
            and rel_q < self.rel_std
            and self._top >= self.min_speed_mps
            and abs(p / G_MPS2 - 1.0) <= self.p_tolerance
        )
        return DragFit(p, q, r, rel_p, rel_q, self._n, self._top, confident)


def drag_map(fit: DragFit, tilt_max_rad: float, sign: float) -> FrictionMap:
    """The fit's static map as knots over [-1, 1]; ``sign``: the axis's speed sign per command."""
    if not (fit.p > 0.0 and fit.q > 0.0):
        raise ValueError("drag map: the fit has no positive tilt gain and drag")
    pos = [math.sqrt(fit.p * math.tan(tilt_max_rad * c) / fit.q) for c in _MAP_COMMANDS]
    commands = [-c for c in reversed(_MAP_COMMANDS)] + [0.0] + list(_MAP_COMMANDS)
    speeds = [-sign * v for v in reversed(pos)] + [0.0] + [sign * v for v in pos]
    return FrictionMap(commands, speeds)
