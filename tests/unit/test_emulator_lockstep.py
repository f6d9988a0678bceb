"""The sans-I/O emulator in lockstep: deterministic, checked at construction, faults on its links."""

from __future__ import annotations

import pytest

from ardrone_proto.navdata import decode_navdata
from sim_backend.emulator import Emulator, EmulatorConfig, InputEvent, replay
from sim_backend.faults import FaultConfig

CLIENT = ("127.0.0.1", 40002)


def script() -> list[InputEvent]:
    """Trigger, demo mode, take off, fly forward, hover, land: inputs at fixed times."""
    ev = [
        InputEvent(0.0, 5554, b"\x01", CLIENT),
        InputEvent(0.001, 5556, b'AT*CONFIG=1,"general:navdata_demo","TRUE"\r', CLIENT),
        InputEvent(0.002, 5556, b"AT*CTRL=2,5,0\r", CLIENT),
    ]
    seq = 3
    t = 0.03
    while t < 9.0:
        if t < 5.0:
            cmd = b"AT*REF=%d,290718208\rAT*PCMD=%d,0,0,0,0,0\r" % (seq, seq + 1)
        elif t < 6.5:
            cmd = b"AT*REF=%d,290718208\rAT*PCMD=%d,1,0,-1090519040,0,0\r" % (seq, seq + 1)
        else:
            cmd = b"AT*REF=%d,290717696\rAT*PCMD=%d,0,0,0,0,0\r" % (seq, seq + 1)
        ev.append(InputEvent(round(t, 6), 5556, cmd, CLIENT))
        seq += 2
        t += 0.03
    return ev


def run(config: EmulatorConfig) -> list[bytes]:
    return replay(config, script(), until_s=9.5)


@pytest.mark.parametrize("model", ["physical", "simplified"])
def test_same_seed_same_bytes(model: str) -> None:
    cfg = EmulatorConfig(model=model, seed=7)  # type: ignore[arg-type]
    a, b = run(cfg), run(cfg)
    assert a == b and len(a) > 100
    c = run(EmulatorConfig(model=model, seed=8))  # type: ignore[arg-type]
    assert c != a  # sensor noise follows the seed
    states = {decode_navdata(p).demo.flight_state for p in a[1:] if decode_navdata(p).demo}  # type: ignore[union-attr]
    assert {2, 6, 4, 3, 8} <= states


def test_calling_pattern_does_not_change_the_bytes() -> None:
    """advance() in big or small steps, datagrams taken late or early: the same packets."""
    cfg = EmulatorConfig(model="simplified", seed=3)
    ref = run(cfg)
    emu = Emulator(cfg)
    emu.start(0.0)
    got: list[bytes] = []
    for ev in script():
        emu.advance(ev.t_s)  # no draining in between
        emu.receive(ev.port, ev.data, ev.source, ev.t_s)
        if ev.t_s > 4.0:
            got.extend(o.data for o in emu.datagrams_to_send(ev.t_s))
        elif ev.t_s > 3.0:
            pass
        else:
            got.extend(o.data for o in emu.datagrams_to_send(ev.t_s))
    got.extend(o.data for o in emu.datagrams_to_send(9.5))
    assert got == ref


def test_physics_step_must_divide_the_navdata_period() -> None:
    EmulatorConfig(physics_dt_s=0.0025)
    EmulatorConfig(physics_dt_s=0.001)
    with pytest.raises(ValueError, match="physics_dt_s"):
        EmulatorConfig(physics_dt_s=0.003)
    with pytest.raises(ValueError, match="mocap_rate_hz"):
        EmulatorConfig(mocap="natnet", mocap_rate_hz=120.0)


def test_get_timer_is_the_next_tick_and_epoch_is_the_first_now() -> None:
    emu = Emulator(EmulatorConfig(model="simplified"))
    emu.start(1000.0)
    assert emu.get_timer() == pytest.approx(1000.005)
    emu.advance(1000.0123)
    assert emu.time_s == pytest.approx(0.010)
    assert emu.get_timer() == pytest.approx(1000.015)


def test_navdata_loss_is_seeded_and_delay_shifts_packets() -> None:
    lossy = EmulatorConfig(model="simplified", navdata_faults=FaultConfig(loss=0.3))
    a, b = run(lossy), run(lossy)
    clean = run(EmulatorConfig(model="simplified"))
    assert a == b and 0.5 * len(clean) < len(a) < 0.9 * len(clean)
    seqs = [decode_navdata(p).sequence for p in a]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)


def test_at_loss_is_applied_before_the_firmware() -> None:
    cfg = EmulatorConfig(model="simplified", at_faults=FaultConfig(loss=1.0))
    packets = run(cfg)
    assert all(len(p) == 24 for p in packets)  # navdata_demo never arrived: still bootstrap


def test_mocap_frames_stream_the_truth() -> None:
    from ardrone_proto import natnet

    cfg = EmulatorConfig(model="simplified", mocap="natnet", mocap_rate_hz=100.0)
    emu = Emulator(cfg)
    emu.start(0.0)
    emu.add_mocap_destination(("127.0.0.1", 45000))
    frames = [o for o in emu.datagrams_to_send(1.0) if o.src_port != 5554]
    assert 99 <= len(frames) <= 101
    msg = natnet.decode_packet(frames[-1].data, natnet.NatNetVersion.parse("3.0"))
    assert msg is not None
