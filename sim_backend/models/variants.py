"""Perturbed plants for the robustness study of seed-paper.md section 4.2.

The paper checked that the controller, designed on the simplified model, stays stable when the plant
differs from the design model:

* simultaneous 5 % changes of the LTI parameters ``{K, xi, wn, wz}`` (:class:`LtiPerturbation`,
  :func:`sign_combinations`, :func:`sample_sign_combinations`);
* one extra pair of under-damped poles, 5-10x faster than each LTI block
  (:class:`FastPoleModel`)::

      G'(s) = G(s) * wf^2 / (s^2 + 2 zf wf s + wf^2),   wf = ratio * wn,  zf ~ 0.3-0.5

  The extra block has unit DC gain, so the static map and the steady speeds are unchanged; only
  the transient (more lag, some ringing) differs.

:class:`PlantVariant` bundles a perturbation and optional fast poles into a picklable model factory
``(EmulatorConfig, VehicleLimits) -> VehicleModel`` for ``SimOptions.model_factory``, so process-pool
sweeps can ship it to the workers.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg

from sim_backend.emulator import DEFAULT_SIMPLIFIED_PARAMS, EmulatorConfig
from sim_backend.models.common import VehicleLimits, VehicleModel, check_finite
from sim_backend.models.simplified import (
    AxisParams,
    SimplifiedModel,
    SimplifiedParams,
    _Axis,
    load_simplified_params,
)

__all__ = [
    "LTI_PARAMETERS",
    "AxisPerturbation",
    "FastPoleModel",
    "FastPoles",
    "LtiPerturbation",
    "PlantVariant",
    "fast_pole_axis_matrices",
    "perturb_axis",
    "perturb_params",
    "random_draw",
    "sample_sign_combinations",
    "sign_combinations",
]

LTI_PARAMETERS: tuple[str, ...] = ("K", "xi", "wn_radps", "wz_radps")
"""The LTI parameters the paper perturbs, in the order of :class:`AxisPerturbation`."""


@dataclass(frozen=True)
class AxisPerturbation:
    """Relative changes of one axis' LTI parameters (``0.05`` = +5 %)."""

    K: float = 0.0  # the paper's symbol
    xi: float = 0.0
    wn_radps: float = 0.0
    wz_radps: float = 0.0

    def __post_init__(self) -> None:
        for name in LTI_PARAMETERS:
            value = getattr(self, name)
            check_finite(name, value)
            if value <= -1.0:
                raise ValueError(f"{name}: got {value}, expected a relative change above -1")

    @property
    def is_nominal(self) -> bool:
        return all(getattr(self, name) == 0.0 for name in LTI_PARAMETERS)

    def label(self) -> str:
        """Compact signs, e.g. ``K+ xi- wn+ wz-`` (zero changes omitted)."""
        parts = []
        for name in LTI_PARAMETERS:
            value = getattr(self, name)
            if value:
                parts.append(f"{name.split('_')[0]}{'+' if value > 0 else '-'}")
        return " ".join(parts) or "nominal"


@dataclass(frozen=True)
class LtiPerturbation:
    """Relative changes of both axes' LTI blocks (x: pitch -> vx, y: roll -> vy)."""

    x: AxisPerturbation = dataclasses.field(default_factory=AxisPerturbation)
    y: AxisPerturbation = dataclasses.field(default_factory=AxisPerturbation)

    @property
    def is_nominal(self) -> bool:
        return self.x.is_nominal and self.y.is_nominal

    def label(self) -> str:
        return f"x[{self.x.label()}] y[{self.y.label()}]"


def perturb_axis(axis: AxisParams, change: AxisPerturbation) -> AxisParams:
    """``axis`` with each LTI parameter scaled by ``1 + change``; an absent zero stays absent."""
    wz = None if axis.wz_radps is None else axis.wz_radps * (1.0 + change.wz_radps)
    return dataclasses.replace(
        axis,
        K=axis.K * (1.0 + change.K),
        xi=axis.xi * (1.0 + change.xi),
        wn_radps=axis.wn_radps * (1.0 + change.wn_radps),
        wz_radps=wz,
    )


def perturb_params(params: SimplifiedParams, perturbation: LtiPerturbation) -> SimplifiedParams:
    if perturbation.is_nominal:
        return params
    return dataclasses.replace(
        params,
        x=perturb_axis(params.x, perturbation.x),
        y=perturb_axis(params.y, perturbation.y),
    )


def _present(axis: AxisParams) -> tuple[str, ...]:
    # The x axis has no zero (Fig. 6 "-"): perturbing it would change nothing, so it is not a
    # dimension of the sign combinations.
    return tuple(name for name in LTI_PARAMETERS if name != "wz_radps" or axis.wz_radps is not None)


def sign_combinations(params: SimplifiedParams, fraction: float = 0.05) -> list[LtiPerturbation]:
    """Every simultaneous ``±fraction`` change of the LTI parameters present on both axes.

    With the paper's model (no zero on x) that is ``2^(3 + 4) = 128`` combinations, in a fixed
    order (all ``-`` first, all ``+`` last).
    """
    if not (math.isfinite(fraction) and 0.0 < fraction < 1.0):
        raise ValueError(f"fraction: got {fraction!r}, expected 0 < fraction < 1")
    names_x, names_y = _present(params.x), _present(params.y)
    out: list[LtiPerturbation] = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(names_x) + len(names_y)):
        sx = dict(zip(names_x, signs[: len(names_x)], strict=True))
        sy = dict(zip(names_y, signs[len(names_x) :], strict=True))
        out.append(
            LtiPerturbation(
                x=AxisPerturbation(**{k: fraction * v for k, v in sx.items()}),
                y=AxisPerturbation(**{k: fraction * v for k, v in sy.items()}),
            )
        )
    return out


def sample_sign_combinations(
    params: SimplifiedParams, count: int, seed: int, fraction: float = 0.05
) -> list[LtiPerturbation]:
    """``count`` distinct sign combinations: the two extremes (all ``-``, all ``+``) then a seeded
    sample of the others without replacement (all of them when ``count`` is at least their number).
    """
    if count < 1:
        raise ValueError(f"count: got {count}, expected at least 1")
    every = sign_combinations(params, fraction)
    if count >= len(every):
        return every
    extremes = [every[0], every[-1]]
    if count <= 2:
        return extremes[:count]
    rng = np.random.default_rng(seed)
    middle = rng.choice(np.arange(1, len(every) - 1), size=count - 2, replace=False)
    return [*extremes, *(every[int(i)] for i in sorted(middle))]


def random_draw(params: SimplifiedParams, seed: int, fraction: float = 0.1) -> SimplifiedParams:
    """``params`` with every LTI parameter and every map knot's speed scaled by an independent
    uniform factor in ``[1 - fraction, 1 + fraction]`` (seeded; the zero speed knot stays zero)."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction: got {fraction!r}, expected 0 < fraction < 1")
    rng = np.random.default_rng(seed)

    def draw(axis: AxisParams) -> AxisParams:
        f = rng.uniform(1.0 - fraction, 1.0 + fraction, size=4 + len(axis.map_speed_mps))
        speeds = tuple(float(v * k) for v, k in zip(axis.map_speed_mps, f[4:], strict=True))
        return dataclasses.replace(
            axis,
            map_speed_mps=speeds,
            K=axis.K * float(f[0]),
            xi=axis.xi * float(f[1]),
            wn_radps=axis.wn_radps * float(f[2]),
            wz_radps=None if axis.wz_radps is None else axis.wz_radps * float(f[3]),
        )

    return dataclasses.replace(params, x=draw(params.x), y=draw(params.y))


# --- the extra fast pole pair ---------------------------------------------------------------------


@dataclass(frozen=True)
class FastPoles:
    """The extra pole pair: ``wf = ratio * wn`` of each axis, damping ``zeta``."""

    ratio: float = 7.0
    zeta: float = 0.4

    def __post_init__(self) -> None:
        check_finite("ratio", self.ratio)
        check_finite("zeta", self.zeta)
        if self.ratio <= 1.0:
            raise ValueError(f"ratio: got {self.ratio}, expected a pole pair faster than wn (> 1)")
        if not 0.0 < self.zeta < 1.0:
            raise ValueError(f"zeta: got {self.zeta}, expected under-damped poles (0 < zeta < 1)")

    def label(self) -> str:
        return f"wf={self.ratio:g}wn zf={self.zeta:g}"


def fast_pole_axis_matrices(axis: AxisParams, poles: FastPoles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous state space ``(A, B, C)`` of ``G'(s)`` for one axis; output = speed.

    States ``(s1, s2, f1, f2)``: ``(s1, s2)`` the controllable canonical form of
    ``G(s) = K wn^2 (1 + s/wz) / (s^2 + 2 xi wn s + wn^2)`` (as in the simplified model), whose output
    ``v0 = K wn^2 (s1 + s2/wz)`` drives the fast block ``f1'' + 2 zf wf f1' + wf^2 f1 = wf^2 v0``;
    the speed is ``f1``.
    """
    wn, xi, k = axis.wn_radps, axis.xi, axis.K
    wf, zf = poles.ratio * wn, poles.zeta
    c2 = 0.0 if axis.wz_radps is None else 1.0 / axis.wz_radps
    c0 = (k * wn * wn, k * wn * wn * c2)
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[1, 0] = -wn * wn
    a[1, 1] = -2.0 * xi * wn
    a[2, 3] = 1.0
    a[3, 0] = wf * wf * c0[0]
    a[3, 1] = wf * wf * c0[1]
    a[3, 2] = -wf * wf
    a[3, 3] = -2.0 * zf * wf
    b = np.array([[0.0], [1.0], [0.0], [0.0]])
    c = np.array([[0.0, 0.0, 1.0, 0.0]])
    return a, b, c


class _FastPoleAxis(_Axis):
    """One axis of ``G'(s)``, advanced with the exact ZOH discretisation (cached per ``dt``)."""

    __slots__ = ("_a", "_b", "_steps", "f1", "f2")

    def __init__(self, params: AxisParams, poles: FastPoles) -> None:
        super().__init__(params)
        a, b, _ = fast_pole_axis_matrices(params, poles)
        self._a, self._b = a, b
        self._steps: dict[float, tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]] = {}
        self.f1 = 0.0
        self.f2 = 0.0

    def _step_matrices(self, dt: float) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
        cached = self._steps.get(dt)
        if cached is None:
            if len(self._steps) > 64:
                self._steps.clear()
            # Augmented generator over (s1, s2, f1, f2, p, u): one expm gives the state transition,
            # the input column and the exact integral of the speed (the displacement).
            m = np.zeros((6, 6))
            m[:4, :4] = self._a
            m[:4, 5:6] = self._b
            m[4, 2] = 1.0
            e = scipy.linalg.expm(m * dt)
            rows = tuple(tuple(float(v) for v in e[i, :4]) for i in range(5))
            cols = tuple(float(e[i, 5]) for i in range(5))
            cached = (rows, cols)
            self._steps[dt] = cached
        return cached

    @property
    def speed(self) -> float:
        return self.f1

    def set_speed(self, v: float) -> None:
        super().set_speed(v)
        self.f1 = v  # the fast block has unit DC gain: at equilibrium its output equals its input
        self.f2 = 0.0

    def advance(self, dt: float, u: float) -> float:
        rows, cols = self._step_matrices(dt)
        x = (self.s1, self.s2, self.f1, self.f2)
        new = [sum(r * xi for r, xi in zip(rows[i], x, strict=True)) + cols[i] * u for i in range(5)]
        self.s1, self.s2, self.f1, self.f2 = new[0], new[1], new[2], new[3]
        return new[4]


class FastPoleModel(SimplifiedModel):
    """The simplified model with the extra pole pair after each LTI block (module docstring)."""

    _fx: _FastPoleAxis | None = None  # class defaults: the parent's constructor runs reset() first
    _fy: _FastPoleAxis | None = None

    def __init__(
        self,
        params: SimplifiedParams,
        limits: VehicleLimits | None = None,
        seed: int = 0,
        poles: FastPoles | None = None,
    ) -> None:
        super().__init__(params, limits, seed)
        self.poles = poles if poles is not None else FastPoles()
        self._fx = _FastPoleAxis(params.x, self.poles)
        self._fy = _FastPoleAxis(params.y, self.poles)
        self._x, self._y = self._fx, self._fy
        self.reset()

    def _body_speed(self) -> tuple[float, float]:
        if self._fx is None or self._fy is None:
            return super()._body_speed()
        return (self._fx.speed, self._fy.speed)


@dataclass(frozen=True)
class PlantVariant:
    """A picklable model factory: the simplified model, perturbed, optionally with fast poles.

    ``params_file`` is the simplified-model parameter file (default: the paper's Fig. 6 model).
    """

    params_file: str | None = None
    perturbation: LtiPerturbation = dataclasses.field(default_factory=LtiPerturbation)
    fast_poles: FastPoles | None = None
    # A random draw (issue 11's evaluation set): every LTI parameter and every map knot's speed
    # scaled by an independent uniform factor in [1 - draw_fraction, 1 + draw_fraction].
    draw_seed: int | None = None
    draw_fraction: float = 0.1

    def label(self) -> str:
        parts = []
        if self.draw_seed is not None:
            parts.append(f"random ±{self.draw_fraction * 100:g} % draw {self.draw_seed}")
        if not self.perturbation.is_nominal:
            parts.append(self.perturbation.label())
        if self.fast_poles is not None:
            parts.append(self.fast_poles.label())
        return ", ".join(parts) or "nominal"

    def params(self, initial_battery_percent: float | None = None) -> SimplifiedParams:
        base = load_simplified_params(
            Path(self.params_file) if self.params_file else DEFAULT_SIMPLIFIED_PARAMS
        )
        params = perturb_params(base, self.perturbation)
        if self.draw_seed is not None:
            params = random_draw(params, self.draw_seed, self.draw_fraction)
        if initial_battery_percent is not None:
            battery = dataclasses.replace(params.battery, initial_percent=initial_battery_percent)
            params = dataclasses.replace(params, battery=battery)
        return params

    def __call__(self, config: EmulatorConfig, limits: VehicleLimits) -> VehicleModel:
        params = self.params(config.initial_battery_percent)
        if self.fast_poles is None:
            return SimplifiedModel(params, limits, config.seed)
        return FastPoleModel(params, limits, config.seed, self.fast_poles)
