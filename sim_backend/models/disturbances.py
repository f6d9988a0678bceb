"""What a real room adds to a vehicle model: gusts on top of the steady wind, and noisier navdata.

:class:`DisturbedModel` wraps any :class:`~sim_backend.models.common.VehicleModel`:

* gusts: the wind the inner model sees is the steady wind (``set_wind``) plus, per world axis,
  ``A (0.6 sin(2 pi t / 3.1 s + phi1) + 0.4 sin(2 pi t / 7.3 s + phi2))`` with seeded phases, so the
  gust peaks near ``A`` and has no mean (the filter's "constant" wind cannot absorb it);
* navdata speed noise: white noise is added to the optical-flow speeds so that their total standard
  deviation is ``navdata_noise_std_mps`` (the inner model's own noise included), the level the CEA
  data shows (0.13-0.27 m/s RMS between the logged speed and d(position)/dt).

:class:`DisturbanceFactory` is the picklable model factory (``SimOptions.model_factory``) that builds
the inner model (a given factory, else the emulator's default) and wraps it.
"""

from __future__ import annotations

import dataclasses
import math
import random
from dataclasses import dataclass
from typing import Any

from sim_backend.emulator import EmulatorConfig, ModelFactory, default_model_factory
from sim_backend.models.common import (
    SensorReadings,
    TruthState,
    VehicleInput,
    VehicleLimits,
    VehicleModel,
    check_non_negative,
)

_GUST_PERIODS_S = (3.1, 7.3)
_GUST_WEIGHTS = (0.6, 0.4)


class DisturbedModel:
    """``inner`` with gusts of amplitude ``gust_mps`` and navdata speed noise (module docstring)."""

    def __init__(
        self, inner: VehicleModel, gust_mps: float = 0.0, navdata_noise_std_mps: float = 0.0, seed: int = 0
    ) -> None:
        check_non_negative("gust_mps", gust_mps)
        check_non_negative("navdata_noise_std_mps", navdata_noise_std_mps)
        self.inner = inner
        self.gust_mps = float(gust_mps)
        rng = random.Random(seed * 7919 + 17)
        self._phases = [[rng.uniform(0.0, math.tau) for _ in _GUST_PERIODS_S] for _ in range(2)]
        self._noise = random.Random(seed * 104729 + 3)
        base = 0.0
        params: Any = getattr(inner, "params", None)
        noise = getattr(params, "noise", None)
        if noise is not None:
            base = float(getattr(noise, "speed_std_mps", 0.0))
        self._extra_std = math.sqrt(max(0.0, navdata_noise_std_mps**2 - base**2))
        self._steady = (0.0, 0.0)
        self._t = 0.0

    def gust(self, t: float) -> tuple[float, float]:
        """The gust (world, m/s) at model time ``t``."""
        if self.gust_mps == 0.0:
            return 0.0, 0.0
        out = []
        for axis in range(2):
            g = sum(
                w * math.sin(math.tau * t / p + self._phases[axis][k])
                for k, (w, p) in enumerate(zip(_GUST_WEIGHTS, _GUST_PERIODS_S, strict=True))
            )
            out.append(self.gust_mps * g)
        return out[0], out[1]

    def step(self, dt: float, vinput: VehicleInput) -> None:
        gx, gy = self.gust(self._t)
        self.inner.set_wind(self._steady[0] + gx, self._steady[1] + gy)
        self.inner.step(dt, vinput)
        self._t += dt

    def truth(self) -> TruthState:
        return self.inner.truth()

    def sensors(self) -> SensorReadings:
        s = self.inner.sensors()
        if self._extra_std == 0.0:
            return s
        return dataclasses.replace(
            s,
            vx_body_mps=s.vx_body_mps + self._noise.gauss(0.0, self._extra_std),
            vy_body_mps=s.vy_body_mps + self._noise.gauss(0.0, self._extra_std),
        )

    @property
    def on_ground(self) -> bool:
        return self.inner.on_ground

    @property
    def landed(self) -> bool:
        return self.inner.landed

    @property
    def battery_percent(self) -> float:
        return self.inner.battery_percent

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, z_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        self.inner.reset(x_m, y_m, z_m, yaw_rad)
        self._t = 0.0

    def set_wind(self, wx_mps: float, wy_mps: float) -> None:
        self._steady = (float(wx_mps), float(wy_mps))
        self.inner.set_wind(wx_mps, wy_mps)

    def __getattr__(self, name: str) -> Any:
        # Anything else the emulator asks of a model (its parameters, limits) is the inner model's.
        return getattr(self.__dict__["inner"], name)


@dataclass(frozen=True)
class DisturbanceFactory:
    """Picklable factory: ``inner`` (None: the emulator's default model) wrapped in disturbances."""

    inner: ModelFactory | None = None
    gust_mps: float = 0.0
    navdata_noise_std_mps: float = 0.0

    def __call__(self, config: EmulatorConfig, limits: VehicleLimits) -> VehicleModel:
        model = (self.inner or default_model_factory)(config, limits)
        return DisturbedModel(model, self.gust_mps, self.navdata_noise_std_mps, config.seed)
