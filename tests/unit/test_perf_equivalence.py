"""The emulator's hot-path optimisations change no output byte: scripted flights against goldens.

Each scenario flies a scripted session in lockstep (navdata trigger, bootstrap, demo or full mode,
take-off, hover, progressive PCMD with changing values, combined yaw, config changes of the limits
and of ``general:navdata_options``, a watchdog trip, a magnetometer calibration, outdoor mode,
landing, an emergency and its reset, a CTRL 4 dump, a link loss and a re-trigger) and hashes

* ``navdata``: sha256 of the concatenated navdata packets, in the order they were sent;
* ``aux``: sha256 of what is exact: the TCP 5559 output, the firmware counters (integers), the
  navdata sequence, the packet count and the firmware state;
* ``truth``: the final truth state, compared as floats with a tolerance. Its last float64 digits
  differ between CPUs and BLAS builds (a repr hash of it failed on other machines); the navdata
  bytes (float32 fields, the wire's precision) do not.

The navdata goldens were produced by the code before the optimisations (commit b2f75ec, checked out
in a separate git worktree) with ``python tests/unit/test_perf_equivalence.py`` run from that
worktree, which prints the table below; they are not computed by the code under test. The exact
``aux`` digests and the ``truth`` values were recorded later (commit of issue 10), on a machine where
the earlier digests of the old code, truth repr included, still matched bit for bit.
"""

from __future__ import annotations

import hashlib
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from ardrone_proto.at import (
    AtCommand,
    Calib,
    Comwdg,
    Config,
    Ctrl,
    Pcmd,
    Ref,
    encode_command,
)
from sim_backend.emulator import Emulator, EmulatorConfig

CLIENT = ("127.0.0.1", 40123)
ALL_OPTIONS = "268435455"
SOME_OPTIONS = str((1 << 0) | (1 << 2) | (1 << 3) | (1 << 16) | (1 << 20) | (1 << 25) | (1 << 27))


@dataclass(frozen=True)
class Scenario:
    model: str
    full: bool
    seed: int
    physics_dt_s: float = 0.005
    battery: float | None = None

    @property
    def name(self) -> str:
        mode = "full" if self.full else "demo"
        extra = f"-dt{self.physics_dt_s}" if self.physics_dt_s != 0.005 else ""
        extra += f"-bat{self.battery}" if self.battery is not None else ""
        return f"{self.model}-{mode}-s{self.seed}{extra}"


SCENARIOS = [
    Scenario(m, full, seed)
    for m in ("physical", "simplified")
    for full in (True, False)
    for seed in (0, 1, 7)
]
SCENARIOS += [
    Scenario("physical", True, 3, physics_dt_s=0.0025),
    Scenario("physical", True, 5, battery=20.4),
    Scenario("simplified", False, 5, battery=20.4),
]


def _commands(sc: Scenario) -> Iterator[tuple[float, list[AtCommand]]]:
    """The scripted session: (time, commands of one datagram), every 30 ms except the gaps."""
    yield 0.15, [Config("general:navdata_demo", "FALSE" if sc.full else "TRUE")]
    if sc.full:
        yield 0.17, [Config("general:navdata_options", ALL_OPTIONS)]
    yield 0.19, [Ctrl(5, 0)]
    t = 0.2
    while t < 20.0:
        t = round(t + 0.03, 6)
        if 8.0 <= t < 8.6 or 15.0 <= t < 17.4:
            continue  # watchdog trip (hover), then link loss (> 2 s)
        cmds: list[AtCommand] = []
        takeoff = not (11.0 <= t < 13.5 or t >= 18.5)
        emergency = 12.5 <= t < 12.6 or 12.8 <= t < 12.9  # set on the ground, then cleared
        cmds.append(Ref(takeoff=takeoff, emergency=emergency))
        if t < 3.0 or 8.6 <= t < 9.6:
            cmds.append(Pcmd(0, 0.0, 0.0, 0.0, 0.0))
        elif t < 5.0:
            cmds.append(Pcmd(1, 0.3 * math.sin(t), -0.4 + 0.1 * math.cos(3 * t), 0.2, 0.1))
        elif t < 6.0:
            cmds.append(Pcmd(3, 0.2, -0.1, 0.0, 0.05))  # combined yaw
        elif t < 8.0:
            cmds.append(Pcmd(1, 0.0, 0.2, 1.0, -0.3))  # climbs into control:altitude_max
        elif t < 11.0:
            cmds.append(Pcmd(1, -0.5, 0.5, -0.1, 0.0))
        else:
            cmds.append(Comwdg())
        if abs(t - 6.02) < 1e-9:
            cmds += [Config("control:euler_angle_max", "0.3"), Config("control:altitude_max", "1500")]
        if abs(t - 8.9) < 1e-9:
            cmds.append(Calib(0))
        if abs(t - 9.71) < 1e-9:
            cmds.append(Config("control:outdoor", "TRUE"))
            if sc.full:
                cmds.append(Config("general:navdata_options", SOME_OPTIONS))
        if abs(t - 10.7) < 1e-9:
            cmds.append(Ctrl(5, 0))
        if abs(t - 14.0) < 1e-9:
            cmds.append(Ctrl(4, 0))
            if sc.full:
                cmds.append(Config("general:navdata_options", ALL_OPTIONS))
        if abs(t - 19.01) < 1e-9:
            cmds.append(Config("control:control_vz_max", "1000"))
        yield t, cmds


TRUTH_FIELDS = ("t", "x_m", "y_m", "z_m", "vx_mps", "vy_mps", "vz_mps", "roll_rad", "pitch_rad", "yaw_rad")


def fly(sc: Scenario) -> tuple[str, str, int, tuple[float, ...]]:
    """The two digests of a scenario (see the module docstring), the number of packets and the
    final truth state (:data:`TRUTH_FIELDS`)."""
    emu = Emulator(
        EmulatorConfig(
            model=sc.model,  # type: ignore[arg-type]
            seed=sc.seed,
            physics_dt_s=sc.physics_dt_s,
            initial_battery_percent=sc.battery,
        )
    )
    emu.start(0.0)
    nav = hashlib.sha256()
    packets = 0
    seq = 1
    now = 0.0

    def drain(until: float) -> None:
        nonlocal now, packets
        while now + 0.005 <= until + 1e-12:
            now = round(now + 0.005, 6)
            for out in emu.datagrams_to_send(now):
                nav.update(out.data)
                packets += 1

    emu.receive(5554, b"\x01", CLIENT, 0.0)
    for t, cmds in _commands(sc):
        drain(t)
        if abs(t - 17.6) < 1e-9:
            emu.receive(5554, b"\x01", CLIENT, t)  # the client re-triggers after the link loss
        data = b""
        for cmd in cmds:
            data += encode_command(cmd, seq)
            seq += 1
        emu.receive(5556, data, CLIENT, t)
    drain(20.5)
    aux = hashlib.sha256()
    for chunk in emu.take_control_output():
        aux.update(chunk)
    aux.update(repr(emu.firmware.counters).encode())
    aux.update(repr((emu.navdata_sequence, emu.packets_built, int(emu.firmware.state))).encode())
    truth = emu.truth()
    return nav.hexdigest(), aux.hexdigest(), packets, tuple(float(getattr(truth, f)) for f in TRUTH_FIELDS)


# navdata: produced by the unchanged code (module docstring); aux (exact parts) and truth: recorded
# with issue 10. name -> (navdata sha256, aux sha256, final truth state).
GOLDEN: dict[str, tuple[str, str, tuple[float, ...]]] = {
    "physical-full-s0": (
        "d1a9f3ba7cec72fcc39e00a789f3caa0e3d21287b6f7b1c318c6f07957fdd388",
        "a0278b15d8650c35468cdd55e00db36c86fb576e80c12b22e974caa933cffbfb",
        (
            20.500000000000206,
            3.050032581508262,
            0.13155685958351326,
            0.018064628048265988,
            -0.0011379633778727874,
            -0.0016899578559469686,
            -0.7003522449607528,
            -1.1523882794235916e-06,
            2.25481582448604e-06,
            -2.636018132432341,
        ),
    ),  # 3949 packets
    "physical-full-s1": (
        "32753cce673159a9e0af683f291fca2eff4aeeec8de4b80943df73d77accb133",
        "a0278b15d8650c35468cdd55e00db36c86fb576e80c12b22e974caa933cffbfb",
        (
            20.500000000000206,
            3.1081327784837325,
            0.14495972636889556,
            0.018061182163015985,
            -0.0013212417732887112,
            0.0012236586388695485,
            -0.7003518602387552,
            3.2488795297019765e-06,
            -8.29303200525665e-07,
            -2.6360531960758298,
        ),
    ),  # 3949 packets
    "physical-full-s7": (
        "4b5878d7ba1e5171604b9c5b4ed663e6c139e5733e8f3762808e89ba01d69c2a",
        "a0278b15d8650c35468cdd55e00db36c86fb576e80c12b22e974caa933cffbfb",
        (
            20.500000000000206,
            3.0710651528009634,
            0.14604929374122821,
            0.013076909505927721,
            -0.0001698654405936895,
            0.002077753733628384,
            -0.7003519817180738,
            2.9555932263917675e-06,
            -3.046020127222957e-07,
            -2.6358872527723656,
        ),
    ),  # 3949 packets
    "physical-demo-s0": (
        "01e99f97ad33f6d63b17f9f1949cfcb3bec3122b8c0877f8cc2e8627ad477c45",
        "b993f51522c4208295008ccffbc67fac7af70781e55d51ce4c3f43495db9522e",
        (
            20.500000000000206,
            3.050032581508262,
            0.13155685958351326,
            0.018064628048265988,
            -0.0011379633778727874,
            -0.0016899578559469686,
            -0.7003522449607528,
            -1.1523882794235916e-06,
            2.25481582448604e-06,
            -2.636018132432341,
        ),
    ),  # 306 packets
    "physical-demo-s1": (
        "ad93c684f7f30f895c790eecc27fe05dd2f40444ad43b4a2ff03479a6b6fae90",
        "b993f51522c4208295008ccffbc67fac7af70781e55d51ce4c3f43495db9522e",
        (
            20.500000000000206,
            3.1081327784837325,
            0.14495972636889556,
            0.018061182163015985,
            -0.0013212417732887112,
            0.0012236586388695485,
            -0.7003518602387552,
            3.2488795297019765e-06,
            -8.29303200525665e-07,
            -2.6360531960758298,
        ),
    ),  # 306 packets
    "physical-demo-s7": (
        "041d72d521de908d79a36249fd5a3fcbd9a6061bd362623ef844f78cb48f08ba",
        "b993f51522c4208295008ccffbc67fac7af70781e55d51ce4c3f43495db9522e",
        (
            20.500000000000206,
            3.0710651528009634,
            0.14604929374122821,
            0.013076909505927721,
            -0.0001698654405936895,
            0.002077753733628384,
            -0.7003519817180738,
            2.9555932263917675e-06,
            -3.046020127222957e-07,
            -2.6358872527723656,
        ),
    ),  # 306 packets
    "simplified-full-s0": (
        "cdba515ae74f995bdb7e7cdf343b6cec3bde23210947b6eeddf8b10b211d0ed0",
        "14c5af441f0e6cdb96a432670ec716d515d16024cc6f41b981088c20f6ffb3d2",
        (
            20.500000000000206,
            3.745916112519052,
            -1.6530258379385674,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 3949 packets
    "simplified-full-s1": (
        "a802d738569cf66d249da1e9cceca3a93475af92cbd5607aa11f2fb1d8737814",
        "14c5af441f0e6cdb96a432670ec716d515d16024cc6f41b981088c20f6ffb3d2",
        (
            20.500000000000206,
            3.772663350100821,
            -1.6584887897132419,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 3949 packets
    "simplified-full-s7": (
        "f5013e8064dac4c3e2e8dba330a5d1370906c662caedc7d1410d11a5c22f4e37",
        "14c5af441f0e6cdb96a432670ec716d515d16024cc6f41b981088c20f6ffb3d2",
        (
            20.500000000000206,
            3.760481040112792,
            -1.65885596463195,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 3949 packets
    "simplified-demo-s0": (
        "9a4fa399216973db9360998c2e23e69a13cb0a7e5e01e9f3b6cbd62764f6aaa7",
        "458bba3f47a44b634d3656b62af0a160a3cfe20d72175ef6d020e6f3e4ae59ec",
        (
            20.500000000000206,
            3.745916112519052,
            -1.6530258379385674,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 306 packets
    "simplified-demo-s1": (
        "d2a4721948bf49f33d06845c936e34c98226442bdf7f47780612c1d38f816a2e",
        "458bba3f47a44b634d3656b62af0a160a3cfe20d72175ef6d020e6f3e4ae59ec",
        (
            20.500000000000206,
            3.772663350100821,
            -1.6584887897132419,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 306 packets
    "simplified-demo-s7": (
        "004c4ad93782879716da6e6f447518c302ad56e2b3f27c9c2b1c8b29d0566217",
        "458bba3f47a44b634d3656b62af0a160a3cfe20d72175ef6d020e6f3e4ae59ec",
        (
            20.500000000000206,
            3.760481040112792,
            -1.65885596463195,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 306 packets
    "physical-full-s3-dt0.0025": (
        "c67a6e4a3446ae900250b12220a9a34d54748dafa4ef0f486e85707905a7c31b",
        "a0278b15d8650c35468cdd55e00db36c86fb576e80c12b22e974caa933cffbfb",
        (
            20.50000000000126,
            3.1024126000680656,
            0.13576173882240097,
            0.004020017025660077,
            0.005043538591568815,
            0.0019648075894678372,
            -0.7003582001522044,
            -1.571035609354861e-06,
            -1.2080790429506083e-06,
            -2.6371670157351854,
        ),
    ),  # 3949 packets
    "physical-full-s5-bat20.4": (
        "17f5076e4b6704763e189c98961d4446c524df0867fd86bed8e2ee5da91dd01e",
        "499445bbf551e1f07857a80e8adb44c386993acbbaadc63b7fb841364c356b8f",
        (
            20.500000000000206,
            3.0613110207869916,
            0.1393087377759038,
            0.0,
            0.0,
            0.0,
            0.0,
            -0.0,
            -0.0,
            -2.636231643020772,
        ),
    ),  # 3949 packets
    "simplified-demo-s5-bat20.4": (
        "12796a26b0f52c6174121084f8711e7f65fb382c63c35ccd45a215b9334577cb",
        "6b0566b698e5cdc4c80b28fef446f26f13d065d0944c6112f05b6e1e30ec6186",
        (
            20.500000000000206,
            3.7536808573350378,
            -1.6584989402977837,
            0.0,
            0.0,
            -0.0,
            0.0,
            0.0,
            0.0,
            -2.5943323288276456,
        ),
    ),  # 306 packets
}


@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda s: s.name)
def test_scripted_flight_bytes_unchanged(sc: Scenario) -> None:
    nav_hex, aux_hex, packets, truth = fly(sc)
    assert packets > 300
    golden_nav, golden_aux, golden_truth = GOLDEN[sc.name]
    assert (nav_hex, aux_hex) == (golden_nav, golden_aux)
    # Metres, m/s, radians after 20 s of simulation: 1e-7 (0.1 um) is far below any behaviour and
    # at the precision of the navdata's float32 fields, which match bit for bit.
    for name, value, expected in zip(TRUTH_FIELDS, truth, golden_truth, strict=True):
        assert value == pytest.approx(expected, rel=1e-7, abs=1e-7), name


def test_scenarios_differ() -> None:
    """The goldens are not degenerate: each scenario's packets are its own."""
    assert len({nav_hex for nav_hex, _aux, _truth in GOLDEN.values()}) == len(SCENARIOS)


if __name__ == "__main__":
    for scenario in SCENARIOS:
        n, a, k, truth = fly(scenario)
        values = ", ".join(f"{v:.12g}" for v in truth)
        print(f'    "{scenario.name}": ("{n}", "{a}", ({values})),  # {k} packets', file=sys.stdout)
