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
the earlier digests of the old code, truth repr included, still matched bit for bit. All were
regenerated at the merge of issue 16's intended firmware changes (full mode carries every tag unless
the client wrote the mask, magneto headings follow psi, combined yaw needs control:control_level bit
1, the CTRL 4 dump holds the fw 2.4.8 key set); their navdata digests equal issue 16's own.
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
        "2f72d9bb4d874486b5c74d5b1bf46364c5e141111bad6427fd5b77a3db272a9f",
        "85267a2688f556d59d80e3822f8a38957b20668cf96ad67283fa44e135103ad2",
        (
            20.5,
            3.20375596606,
            -0.526652988993,
            0.0180646280483,
            -0.000474808164134,
            -0.00198128125503,
            -0.700352244961,
            -1.15238827943e-06,
            2.25481582449e-06,
            -2.27860175466,
        ),
    ),  # 3949 packets
    "physical-full-s1": (
        "d2d992fd690671410890febe641c727c25b354ffe53b0ecdf13514d4dd72f183",
        "85267a2688f556d59d80e3822f8a38957b20668cf96ad67283fa44e135103ad2",
        (
            20.5,
            3.25708480173,
            -0.499530312077,
            0.018061182163,
            -0.00166584549333,
            0.000684089965086,
            -0.700351860239,
            3.2488795297e-06,
            -8.29303200526e-07,
            -2.27863979893,
        ),
    ),  # 3949 packets
    "physical-full-s7": (
        "0d92ce867a5e6c30c1c4e6cf9289fe8a09a5eeb562f5cedd303d5d89e73c3573",
        "85267a2688f556d59d80e3822f8a38957b20668cf96ad67283fa44e135103ad2",
        (
            20.5,
            3.21636674485,
            -0.505157446078,
            0.0130769095059,
            -0.000886172109919,
            0.00188695888591,
            -0.700351981718,
            2.95559322643e-06,
            -3.04602012724e-07,
            -2.27840258484,
        ),
    ),  # 3949 packets
    "physical-demo-s0": (
        "99c9896f71e705c1b43b6d301ac78b03e9781cd0c62a380626602e0c3e169d6e",
        "04aac9713f8ca421fe097b17b66edadd1a6698d8249cc55ec3eda723929bc5d8",
        (
            20.5,
            3.20375596606,
            -0.526652988993,
            0.0180646280483,
            -0.000474808164134,
            -0.00198128125503,
            -0.700352244961,
            -1.15238827943e-06,
            2.25481582449e-06,
            -2.27860175466,
        ),
    ),  # 306 packets
    "physical-demo-s1": (
        "e345ed81115286a39866953b1db2b8e4c16a50755eabc755ff83e93c60233a18",
        "04aac9713f8ca421fe097b17b66edadd1a6698d8249cc55ec3eda723929bc5d8",
        (
            20.5,
            3.25708480173,
            -0.499530312077,
            0.018061182163,
            -0.00166584549333,
            0.000684089965086,
            -0.700351860239,
            3.2488795297e-06,
            -8.29303200526e-07,
            -2.27863979893,
        ),
    ),  # 306 packets
    "physical-demo-s7": (
        "5c8563e08c576b1bc29f5fb07e47244d74212f5e92bcf5e1cadc824df57ed4ec",
        "04aac9713f8ca421fe097b17b66edadd1a6698d8249cc55ec3eda723929bc5d8",
        (
            20.5,
            3.21636674485,
            -0.505157446078,
            0.0130769095059,
            -0.000886172109919,
            0.00188695888591,
            -0.700351981718,
            2.95559322643e-06,
            -3.04602012724e-07,
            -2.27840258484,
        ),
    ),  # 306 packets
    "simplified-full-s0": (
        "c1f0ffeac41390f4b8c2b7e1f28ff4069233ba21dc0635b93d1a881b7148ed8c",
        "863791f3927424cd4de08be66df17e8c590ac93ca4aa34cf40a091850254f287",
        (
            20.5,
            4.1399662529,
            -1.97714601826,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
        ),
    ),  # 3949 packets
    "simplified-full-s1": (
        "0b5bf013d8fcc4ba82601c3e4b6d20ab9d93b133602906e0ac5714e1fa078cb4",
        "863791f3927424cd4de08be66df17e8c590ac93ca4aa34cf40a091850254f287",
        (
            20.5,
            4.16738514024,
            -1.97598878157,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
        ),
    ),  # 3949 packets
    "simplified-full-s7": (
        "dafbabe7042e4e8dd754fda240c8ac79a6c6ddc48d8ef57f6c3e4852f9ecb4e0",
        "863791f3927424cd4de08be66df17e8c590ac93ca4aa34cf40a091850254f287",
        (
            20.5,
            4.1543518548,
            -1.9773577381,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
        ),
    ),  # 3949 packets
    "simplified-demo-s0": (
        "91ca71c49dff8a43c5678acdd748497c77f479a5aee6a34638444f2a8c275279",
        "8964df3c478343ae8fad27df56c8423db636b0eebd09e5a248c6b991c24a0e89",
        (
            20.5,
            4.1399662529,
            -1.97714601826,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
        ),
    ),  # 306 packets
    "simplified-demo-s1": (
        "59aa9c854917e29671c5285e477f90536ddec8414597137546fb686604252b6c",
        "8964df3c478343ae8fad27df56c8423db636b0eebd09e5a248c6b991c24a0e89",
        (
            20.5,
            4.16738514024,
            -1.97598878157,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
        ),
    ),  # 306 packets
    "simplified-demo-s7": (
        "77092d0b917b1396ca59db9fb5fcd50042655a4352ba39f628c4cb0e26765df5",
        "8964df3c478343ae8fad27df56c8423db636b0eebd09e5a248c6b991c24a0e89",
        (
            20.5,
            4.1543518548,
            -1.9773577381,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
        ),
    ),  # 306 packets
    "physical-full-s3-dt0.0025": (
        "b49720af812f4091892bcf5d8b0396f11e44de50e108aefc7316839e03dddc6d",
        "85267a2688f556d59d80e3822f8a38957b20668cf96ad67283fa44e135103ad2",
        (
            20.5,
            3.25072427539,
            -0.509539252985,
            0.00402001702566,
            0.00403385057824,
            0.00360912730459,
            -0.700358200152,
            -1.57103560932e-06,
            -1.20807904295e-06,
            -2.2787642922,
        ),
    ),  # 3949 packets
    "physical-full-s5-bat20.4": (
        "66de78dfcc33fc1ea99a13cd65d2e5e7920264faedb1f74fd948dab1e357f67b",
        "abb58e8eb258739c747214d5e8d2b171914bc01ddf22769c5d1da36f5f4bdfa5",
        (
            20.5,
            3.20921887164,
            -0.512231533268,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.27876284116,
        ),
    ),  # 3949 packets
    "simplified-demo-s5-bat20.4": (
        "0e1df5e1a6cbd63a4c4de515bbf5480ba59277ac6f1aa401d272952f85e6a6ef",
        "781746b56f7691d6d410f7ca4bb7b16039ec434f53f42c4826595b33f829c53e",
        (
            20.5,
            4.14775210802,
            -1.97767451835,
            0,
            0,
            0,
            0,
            0,
            0,
            -2.24009732355,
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
