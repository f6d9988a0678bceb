"""The emulator's hot-path optimisations change no output byte: scripted flights against goldens.

Each scenario flies a scripted session in lockstep (navdata trigger, bootstrap, demo or full mode,
take-off, hover, progressive PCMD with changing values, combined yaw, config changes of the limits
and of ``general:navdata_options``, a watchdog trip, a magnetometer calibration, outdoor mode,
landing, an emergency and its reset, a CTRL 4 dump, a link loss and a re-trigger) and hashes

* ``navdata``: sha256 of the concatenated navdata packets, in the order they were sent;
* ``aux``: sha256 of the TCP 5559 output, the firmware counters and the final truth state.

The goldens were produced by the code before the optimisations (commit b2f75ec, checked out in a
separate git worktree) with ``python tests/unit/test_perf_equivalence.py`` run from that worktree,
which prints the table below; they are not computed by the code under test.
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


def fly(sc: Scenario) -> tuple[str, str, int]:
    """The two digests of a scenario (see the module docstring) and the number of packets."""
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
    aux.update(repr(emu.truth()).encode())
    aux.update(repr((emu.navdata_sequence, emu.packets_built, int(emu.firmware.state))).encode())
    return nav.hexdigest(), aux.hexdigest(), packets


# Produced by the unchanged code (see the module docstring): name -> (navdata sha256, aux sha256).
GOLDEN: dict[str, tuple[str, str]] = {
    "physical-full-s0": (
        "d1a9f3ba7cec72fcc39e00a789f3caa0e3d21287b6f7b1c318c6f07957fdd388",
        "ff00cf73d8e107fdc787b6c760f6050697e4ae46c6bb6cae93c365613f046c3d",
    ),  # 3949 packets
    "physical-full-s1": (
        "32753cce673159a9e0af683f291fca2eff4aeeec8de4b80943df73d77accb133",
        "157b2f1a3c0784b669c6e558208dcc483a88b364c7bff9ddb96327e029bbe8f5",
    ),  # 3949 packets
    "physical-full-s7": (
        "4b5878d7ba1e5171604b9c5b4ed663e6c139e5733e8f3762808e89ba01d69c2a",
        "3b54b7c346c2c8a808d07771dee5226834b8bd4cbd190bb496b9817db5d9d109",
    ),  # 3949 packets
    "physical-demo-s0": (
        "01e99f97ad33f6d63b17f9f1949cfcb3bec3122b8c0877f8cc2e8627ad477c45",
        "749c10cc6400120dd8ad52dcecf4acfb80732442be2860c0ff2633fb356cc02e",
    ),  # 306 packets
    "physical-demo-s1": (
        "ad93c684f7f30f895c790eecc27fe05dd2f40444ad43b4a2ff03479a6b6fae90",
        "096de2aee703455edccb07e2d470cf2b8a787351e173953dbecd0177d3cfa7c4",
    ),  # 306 packets
    "physical-demo-s7": (
        "041d72d521de908d79a36249fd5a3fcbd9a6061bd362623ef844f78cb48f08ba",
        "d9315b6a6d3e009b531bea052a0358295661b34d8e6c02ca1034c3a7096b968a",
    ),  # 306 packets
    "simplified-full-s0": (
        "cdba515ae74f995bdb7e7cdf343b6cec3bde23210947b6eeddf8b10b211d0ed0",
        "41822de7402fcb346dadd1a1e0cf54ce8c7c57690c3c2a06a982e428adf5b115",
    ),  # 3949 packets
    "simplified-full-s1": (
        "a802d738569cf66d249da1e9cceca3a93475af92cbd5607aa11f2fb1d8737814",
        "5325b7d5ea8e51c49af68f081f593614bf5a85e591f61bb74656983f1f715026",
    ),  # 3949 packets
    "simplified-full-s7": (
        "f5013e8064dac4c3e2e8dba330a5d1370906c662caedc7d1410d11a5c22f4e37",
        "f612e6b1d64c7daaeab567634b4d86eb9a6fed8100fdc6ab752b592a062c63fb",
    ),  # 3949 packets
    "simplified-demo-s0": (
        "9a4fa399216973db9360998c2e23e69a13cb0a7e5e01e9f3b6cbd62764f6aaa7",
        "2bb3b917613f5d056b190306bac3326512049c419f0ec9d6db75245f0a01f08e",
    ),  # 306 packets
    "simplified-demo-s1": (
        "d2a4721948bf49f33d06845c936e34c98226442bdf7f47780612c1d38f816a2e",
        "bf9757fa3661f7e975f840bdf273efaa113d3f5ca0f30df8d2029896848666cb",
    ),  # 306 packets
    "simplified-demo-s7": (
        "004c4ad93782879716da6e6f447518c302ad56e2b3f27c9c2b1c8b29d0566217",
        "6bf3f4911f482948b61de7348505783a49186f42b1c05425d133fd100596a336",
    ),  # 306 packets
    "physical-full-s3-dt0.0025": (
        "c67a6e4a3446ae900250b12220a9a34d54748dafa4ef0f486e85707905a7c31b",
        "598ae5968c2c7d3d9bd7cb26468ad928e287cc5eb795a57f62a265fc7f11d3a5",
    ),  # 3949 packets
    "physical-full-s5-bat20.4": (
        "17f5076e4b6704763e189c98961d4446c524df0867fd86bed8e2ee5da91dd01e",
        "90907e7703345e7dc447b5f81033521e76b4c076f02db358d5e8753084a073e0",
    ),  # 3949 packets
    "simplified-demo-s5-bat20.4": (
        "12796a26b0f52c6174121084f8711e7f65fb382c63c35ccd45a215b9334577cb",
        "714be37f2efff6bd908cd9bb7e1f4081170f7a33ab2ad95c00b2c50473619e01",
    ),  # 306 packets
}


@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda s: s.name)
def test_scripted_flight_bytes_unchanged(sc: Scenario) -> None:
    nav_hex, aux_hex, packets = fly(sc)
    assert packets > 300
    assert (nav_hex, aux_hex) == GOLDEN[sc.name]


def test_scenarios_differ() -> None:
    """The goldens are not degenerate: each scenario's packets are its own."""
    assert len({nav_hex for nav_hex, _aux in GOLDEN.values()}) == len(SCENARIOS)


if __name__ == "__main__":
    for scenario in SCENARIOS:
        n, a, k = fly(scenario)
        print(f'    "{scenario.name}": ("{n}", "{a}"),  # {k} packets', file=sys.stdout)
