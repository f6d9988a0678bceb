"""Perturbed physical plants (issue 11's fresh held-out cases).

:class:`PhysicalVariant` is a picklable model factory ``(EmulatorConfig, VehicleLimits) ->
VehicleModel`` (like :class:`sim_backend.models.variants.PlantVariant`) for the physical model of
a ``configs/drones/*.yaml`` file with three physical properties changed by stated factors:

* ``mass_scale``: every mass of the Fig. 4 distribution (motors, body, battery, hull), so the mass
  and the inertia scale together; thrust is unchanged, so hover needs more (or less) of it;
* ``drag_scale``: the horizontal friction coefficients ``kx`` and ``ky`` (``F = -k |v| v``);
  with the mass this moves the steady speed at full tilt by ``sqrt(mass_scale / drag_scale)``;
* ``attitude_bandwidth_scale``: the on-board attitude PID retimed by ``a``: ``kp * a^2``,
  ``ki * a^3``, ``kd * a`` (on the double integrator ``s^3 + kd s^2 + kp s + ki`` this scales every
  closed-loop pole by ``a`` and keeps the damping), so ``a < 1`` is a slower attitude response.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from sim_backend.emulator import DEFAULT_PHYSICAL_PARAMS, EmulatorConfig
from sim_backend.models.common import VehicleLimits, VehicleModel, check_positive
from sim_backend.models.physical import PhysicalModel, PhysicalParams, load_physical_params

__all__ = ["PhysicalVariant", "perturb_physical"]


def perturb_physical(
    params: PhysicalParams,
    *,
    mass_scale: float = 1.0,
    drag_scale: float = 1.0,
    attitude_bandwidth_scale: float = 1.0,
) -> PhysicalParams:
    """``params`` with the mass, the horizontal drag and the attitude loop's speed scaled (module
    docstring). Raises ``ValueError`` for a non-positive factor or a drone that cannot lift off."""
    check_positive("mass_scale", mass_scale)
    check_positive("drag_scale", drag_scale)
    check_positive("attitude_bandwidth_scale", attitude_bandwidth_scale)
    m = params.mass
    mass = dataclasses.replace(
        m,
        motor_kg=m.motor_kg * mass_scale,
        body_kg=m.body_kg * mass_scale,
        battery_kg=m.battery_kg * mass_scale,
        hull_kg=m.hull_kg * mass_scale,
    )
    drag = dataclasses.replace(
        params.drag,
        kx_n_s2_per_m2=params.drag.kx_n_s2_per_m2 * drag_scale,
        ky_n_s2_per_m2=params.drag.ky_n_s2_per_m2 * drag_scale,
    )
    a = attitude_bandwidth_scale
    att = params.controller.attitude
    attitude = dataclasses.replace(att, kp=att.kp * a * a, ki=att.ki * a**3, kd=att.kd * a)
    controller = dataclasses.replace(params.controller, attitude=attitude)
    # replace() re-runs PhysicalParams' own check (thrust margin over the new weight).
    return dataclasses.replace(params, mass=mass, drag=drag, controller=controller)


@dataclass(frozen=True)
class PhysicalVariant:
    """A picklable model factory: the physical model of ``params_file`` (default: the shipped
    ``ardrone2_indoor``), perturbed by :func:`perturb_physical`."""

    params_file: str | None = None
    mass_scale: float = 1.0
    drag_scale: float = 1.0
    attitude_bandwidth_scale: float = 1.0

    def __post_init__(self) -> None:
        self.params()  # a bad factor or an unliftable drone fails here, before any flight

    def label(self) -> str:
        def pct(f: float) -> str:
            return f"{(f - 1.0) * 100:+.0f} %"

        return (
            f"mass {pct(self.mass_scale)}, drag {pct(self.drag_scale)}, "
            f"attitude bandwidth {pct(self.attitude_bandwidth_scale)}"
        )

    @property
    def stem(self) -> str:
        return Path(self.params_file).stem if self.params_file else DEFAULT_PHYSICAL_PARAMS.stem

    def params(self, initial_battery_percent: float | None = None) -> PhysicalParams:
        base = load_physical_params(Path(self.params_file) if self.params_file else DEFAULT_PHYSICAL_PARAMS)
        params = perturb_physical(
            base,
            mass_scale=self.mass_scale,
            drag_scale=self.drag_scale,
            attitude_bandwidth_scale=self.attitude_bandwidth_scale,
        )
        if initial_battery_percent is not None:
            battery = dataclasses.replace(params.battery, initial_percent=initial_battery_percent)
            params = dataclasses.replace(params, battery=battery)
        return params

    def __call__(self, config: EmulatorConfig, limits: VehicleLimits) -> VehicleModel:
        return PhysicalModel(self.params(config.initial_battery_percent), limits, config.seed)
