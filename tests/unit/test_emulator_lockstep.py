"""The sans-I/O emulator in lockstep: deterministic, checked at construction, faults on its links."""

from __future__ import annotations

import math
import random

import pytest

from ardrone_proto import navdata as nav
from ardrone_proto.navdata import decode_navdata
from sim_backend.emulator import (
    CodecPathEmulator,
    Emulator,
    EmulatorConfig,
    InputEvent,
    NavdataPacketBuilder,
    demo_of,
    encode_options,
    replay,
)
from sim_backend.faults import FaultConfig
from sim_backend.models.common import SensorReadings, VehicleInput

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


def _random_sensors(rng: random.Random) -> SensorReadings:
    wide = rng.random() < 0.2  # now and then values far outside a normal flight
    scale = 50.0 if wide else 2.0
    return SensorReadings(
        vx_body_mps=rng.uniform(-scale, scale),
        vy_body_mps=rng.uniform(-scale, scale),
        vz_mps=rng.uniform(-scale, scale),
        altitude_m=rng.choice([0.0, rng.uniform(0.0, 5.0), rng.uniform(0.0, 2000.0) if wide else 1.0]),
        theta_rad=rng.uniform(-math.pi, math.pi),
        phi_rad=rng.uniform(-math.pi, math.pi),
        psi_rad=rng.uniform(-math.pi, math.pi),
        battery_percent=rng.choice([0.0, 100.0, -3.0, 104.0, rng.uniform(0.0, 100.0)]),
    )


@pytest.mark.parametrize("gps_tag27", [False, True])
def test_fast_packet_builder_equals_the_codec_on_random_states(gps_tag27: bool) -> None:
    """The template-and-patch fast path gives encode_navdata's bytes, for any mask and state."""
    rng = random.Random(20240611 + gps_tag27)
    full = (1 << 28) - 1
    masks = [full, 1, (1 << 0) | (1 << 16), 1 << 27, 0, (1 << 9) | (1 << 10)]
    masks += [rng.getrandbits(28) for _ in range(30)]
    checked = 0
    for mask in masks:
        builder = NavdataPacketBuilder(mask, gps_tag27=gps_tag27)
        for _ in range(40):
            sensors = _random_sensors(rng)
            major, minor = rng.randrange(10), rng.randrange(8)
            time_s = rng.choice([0.0, rng.uniform(0.0, 5000.0), 2047.999999, 2048.0])
            vin = VehicleInput(
                gaz=rng.uniform(-1.0, 1.0), motors_on=rng.random() < 0.7, hover=rng.random() < 0.5
            )
            state, seq = rng.getrandbits(32), rng.getrandbits(32)
            fast = builder.build(
                state, seq, sensors, flight_state=major, minor_state=minor, time_s=time_s, vinput=vin
            )
            ref = encode_options(
                state,
                seq,
                mask,
                demo=demo_of(sensors, major, minor),
                sensors=sensors,
                time_s=time_s,
                vinput=vin,
                gps_tag27=gps_tag27,
            )
            assert fast == ref, (mask, sensors, time_s)
            decoded = nav.decode_navdata(fast)  # and the checksum verifies
            assert decoded.sequence == seq and decoded.checksum_ok
            checked += 1
    assert checked == len(masks) * 40


def _session(emu: Emulator, events: list[InputEvent], until_s: float) -> list[bytes]:
    emu.start(0.0)
    out: list[bytes] = []
    for ev in events:
        out.extend(o.data for o in emu.datagrams_to_send(ev.t_s))
        emu.receive(ev.port, ev.data, ev.source, ev.t_s)
    out.extend(o.data for o in emu.datagrams_to_send(until_s))
    return out


@pytest.mark.parametrize("gps_tag27", [False, True])
def test_full_mode_session_bytes_equal_the_codec_path(gps_tag27: bool) -> None:
    """A flight in full mode, with a mask change mid-way: the same bytes as the codec path."""
    cfg = EmulatorConfig(model="physical", seed=5, gps_tag27=gps_tag27)
    events = [
        InputEvent(0.0, 5554, b"\x01", CLIENT),
        InputEvent(0.001, 5556, b'AT*CONFIG=1,"general:navdata_demo","FALSE"\r', CLIENT),
        InputEvent(0.002, 5556, b'AT*CONFIG=2,"general:navdata_options","268435455"\r', CLIENT),
    ]
    seq = 3
    for k in range(50):
        ref = 290718208 if k < 40 else 290717696
        events.append(InputEvent(0.01 + 0.05 * k, 5556, b"AT*REF=%d,%d\r" % (seq, ref), CLIENT))
        seq += 1
        if k == 25:  # demo + time + pwm + altitude only, then back on the next packets
            mask = b"%d" % ((1 << 0) | (1 << 1) | (1 << 9) | (1 << 10))
            events.append(
                InputEvent(
                    0.011 + 0.05 * k,
                    5556,
                    b'AT*CONFIG=%d,"general:navdata_options","%s"\r' % (seq, mask),
                    CLIENT,
                )
            )
            seq += 1
    fast = _session(Emulator(cfg), events, 2.6)
    slow = _session(CodecPathEmulator(cfg), events, 2.6)
    assert fast == slow
    sizes = {len(p) for p in fast}
    # full, then 16 + demo 148 + time 8 + pwm 76 + altitude 56 + cks 8 after the mask change
    assert len(sizes) == 2 and 312 in sizes and len(fast) > 400
    flying = [nav.decode_navdata(p) for p in fast if len(p) > 500]
    assert max(d.demo.altitude_m for d in flying if d.demo) > 0.3
