"""A lockstep loop that sleeps until ``Emulator.next_output_time`` (not every physics tick) sees
exactly the datagrams, at exactly the times, of one that wakes at every ``get_timer``.

Two emulators with the same seed and config (navdata in demo and full mode, the fake Motive with
noise, AT and navdata links with delay and jitter) get the same AT session; one is woken at every
tick and delivery, the other only when it may send. Both must give the same (time, port, bytes)
sequence and the same final truth, which is what lets LockstepBackend.wait skip the silent ticks.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from ardrone_proto.at import AtCommand, Config, Pcmd, Ref, encode_command
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.faults import FaultConfig

GS_NAV = ("127.0.0.1", 40001)
GS_AT = ("127.0.0.1", 40002)
GS_MOCAP = ("127.0.0.1", 40003)


def _session(full: bool) -> list[tuple[float, list[AtCommand]]]:
    out: list[tuple[float, list[AtCommand]]] = [
        (0.1, [Config("general:navdata_demo", "FALSE" if full else "TRUE")])
    ]
    t = 0.1
    while t < 6.0:
        t = round(t + 0.033, 6)  # not a multiple of the 5 ms tick: deliveries between ticks
        cmds: list[AtCommand] = [Ref(takeoff=t < 5.0)]
        if t > 1.5:
            cmds.append(Pcmd(1, 0.2 * math.sin(t), -0.3, 0.1 * math.cos(t), 0.05))
        if abs(t - 3.007) < 1e-9:
            cmds.append(Config("general:navdata_demo", "TRUE" if full else "FALSE"))  # mode switch
        out.append((t, cmds))
    return out


def _fly(
    full: bool, by_output: bool
) -> tuple[list[tuple[float, int, tuple[str, int], bytes]], tuple[float, ...]]:
    link = FaultConfig(delay_s=0.0021, jitter_s=0.0013)
    emu = Emulator(
        EmulatorConfig(
            model="simplified",
            seed=4,
            mocap="natnet",
            at_faults=link,
            navdata_faults=link,
        )
    )
    assert emu.motive is not None
    emu.motive.config = dataclasses.replace(emu.motive.config, position_noise_std_m=0.002)
    emu.start(0.0)
    emu.add_mocap_destination(GS_MOCAP)
    now = 0.0
    seen: list[tuple[float, int, tuple[str, int], bytes]] = []
    seq = 1

    def run_until(until: float) -> None:
        nonlocal now
        while True:
            for out in emu.datagrams_to_send(now):
                seen.append((now, out.src_port, out.dest, out.data))
            if now >= until:
                return
            timer = emu.next_output_time() if by_output else emu.get_timer()
            now = max(now, min(until, timer))

    emu.receive(5554, b"\x01", GS_NAV, 0.0)
    for t, cmds in _session(full):
        run_until(t)
        data = b"".join(encode_command(c, seq + i) for i, c in enumerate(cmds))
        seq += len(cmds)
        emu.receive(5556, data, GS_AT, t)
    run_until(7.0)
    truth = emu.truth()
    return seen, (truth.t, truth.x_m, truth.y_m, truth.z_m, truth.vx_mps, truth.yaw_rad)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("full", [False, True])
def test_waking_only_for_outputs_changes_nothing(full: bool) -> None:
    every_tick, truth_a = _fly(full, by_output=False)
    by_output, truth_b = _fly(full, by_output=True)
    assert len(every_tick) > 500  # navdata and mocap frames flowed
    assert {dest for _t, _port, dest, _b in every_tick} == {GS_NAV, GS_MOCAP}
    assert by_output == every_tick
    assert truth_a == truth_b


@pytest.mark.timeout(60)
def test_next_output_time_before_start_is_infinite() -> None:
    assert Emulator(EmulatorConfig(model="simplified")).next_output_time() == math.inf
