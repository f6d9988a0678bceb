"""The emulator's per-tick shortcuts into a model (``attitude``, ``pose_euler``,
``sensed_altitude_m``) give the same bytes as going through ``truth()`` and ``sensors()``.

Each model (simplified, physical, the fast-pole variant, and the simplified model wrapped in gusts
and navdata noise) flies the same scripted session twice in lockstep: once as it is, once behind a
wrapper that offers only the VehicleModel protocol, so the emulator falls back to ``truth()`` and
``sensors()``. The navdata and NatNet frames must be identical.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import pytest

from ardrone_proto.at import AtCommand, Config, Pcmd, Ref, encode_command
from sim_backend.emulator import Emulator, EmulatorConfig, default_model_factory
from sim_backend.models.common import SensorReadings, TruthState, VehicleInput, VehicleLimits, VehicleModel
from sim_backend.models.disturbances import DisturbanceFactory
from sim_backend.models.variants import FastPoles, PlantVariant

GS = ("127.0.0.1", 40100)
MOCAP = ("127.0.0.1", 40101)


class ProtocolOnly:
    """``inner`` seen through the VehicleModel protocol only (no shortcut accessors)."""

    def __init__(self, inner: VehicleModel) -> None:
        self._inner = inner

    def step(self, dt: float, vinput: VehicleInput) -> None:
        self._inner.step(dt, vinput)

    def truth(self) -> TruthState:
        return self._inner.truth()

    def sensors(self) -> SensorReadings:
        return self._inner.sensors()

    @property
    def on_ground(self) -> bool:
        return self._inner.on_ground

    @property
    def landed(self) -> bool:
        return self._inner.landed

    @property
    def battery_percent(self) -> float:
        return self._inner.battery_percent

    def reset(self, x_m: float = 0.0, y_m: float = 0.0, z_m: float = 0.0, yaw_rad: float = 0.0) -> None:
        self._inner.reset(x_m, y_m, z_m, yaw_rad)

    def set_wind(self, wx_mps: float, wy_mps: float) -> None:
        self._inner.set_wind(wx_mps, wy_mps)

    def set_limits(self, limits: VehicleLimits) -> None:
        setter = getattr(self._inner, "set_limits", None)
        if callable(setter):
            setter(limits)
        else:
            self._inner.limits = limits  # type: ignore[attr-defined]


def _session() -> list[tuple[float, list[AtCommand]]]:
    out: list[tuple[float, list[AtCommand]]] = [(0.1, [Config("general:navdata_demo", "TRUE")])]
    t = 0.1
    while t < 5.0:
        t = round(t + 0.03, 6)
        cmds: list[AtCommand] = [Ref(takeoff=t < 4.2)]
        if t > 1.2:
            cmds.append(Pcmd(1, 0.3 * math.sin(2 * t), -0.4 * math.cos(t), 0.2 * math.sin(t), 0.3))
        out.append((t, cmds))
    return out


Factory = Callable[[EmulatorConfig, VehicleLimits], VehicleModel]
FACTORIES: dict[str, tuple[str, Factory]] = {
    "simplified": ("simplified", default_model_factory),
    "physical": ("physical", default_model_factory),
    "fast-pole": ("simplified", PlantVariant(fast_poles=FastPoles(5.0, 0.3))),
    "disturbed": ("simplified", DisturbanceFactory(gust_mps=0.3, navdata_noise_std_mps=0.5)),
}


def _fly(name: str, hide: bool) -> list[bytes]:
    kind, factory = FACTORIES[name]
    cfg = EmulatorConfig(model=kind, seed=3, mocap="natnet")  # type: ignore[arg-type]

    def build(config: EmulatorConfig, limits: VehicleLimits) -> VehicleModel:
        model = factory(config, limits)
        return ProtocolOnly(model) if hide else model  # type: ignore[return-value]

    emu = Emulator(cfg, model_factory=build)
    emu.start(0.0)
    emu.add_mocap_destination(MOCAP)
    out: list[bytes] = []
    now = 0.0
    seq = 1
    emu.receive(5554, b"\x01", GS, 0.0)
    for t, cmds in _session():
        while now < t:
            now = min(t, round(now + 0.005, 6))
            out.extend(o.data for o in emu.datagrams_to_send(now))
        emu.receive(5556, b"".join(encode_command(c, seq + i) for i, c in enumerate(cmds)), GS, t)
        seq += len(cmds)
    return out


@pytest.mark.timeout(300)
@pytest.mark.parametrize("name", sorted(FACTORIES))
def test_shortcuts_give_the_bytes_of_truth_and_sensors(name: str) -> None:
    direct = _fly(name, hide=False)
    fallback = _fly(name, hide=True)
    assert len(direct) > 400  # navdata and mocap frames
    assert direct == fallback
