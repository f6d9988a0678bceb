"""The lockstep emulator's per-tick shortcuts (issue 17) give exactly what the plain code gives.

* ``Emulator.wait_datagrams`` (the LockstepBackend wait loop in one call) sees the datagrams, at
  the times, of a loop calling ``datagrams_to_send`` at every tick and delivery.
* ``FakeMotive.step_euler`` (no TruthPose per frame) gives the bytes of ``step(TruthPose...)``.
* ``natnet.encode_one_body_frame`` / ``decode_one_body_frame`` (one pack / unpack) equal the
  rigid-body fast paths; the receiver's one-body shortcut gives the general path's poses.
* The firmware's direct PCMD read equals the AT codec's decoding.
"""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ardrone_proto import natnet
from ardrone_proto.at import AtCommand, Config, Pcmd, Ref, decode_datagram, encode_command
from ardrone_proto.natnet import V3_0, V4_1, FrameOfData, RigidBody
from groundstation.mocap import MocapConfig, NatNetReceiver
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.faults import FaultConfig
from sim_backend.firmware import _plain_pcmd
from sim_backend.motive import FakeMotive, MotiveConfig, TruthPose

SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
GS_NAV = ("127.0.0.1", 40001)
GS_AT = ("127.0.0.1", 40002)
GS_MOCAP = ("127.0.0.1", 40003)


def _session() -> list[tuple[float, list[AtCommand]]]:
    out: list[tuple[float, list[AtCommand]]] = [(0.1, [Config("general:navdata_demo", "TRUE")])]
    t = 0.1
    while t < 5.0:
        t = round(t + 0.031, 6)  # not a multiple of the 5 ms tick: deliveries between ticks
        cmds: list[AtCommand] = [Ref(takeoff=t < 4.2)]
        if t > 1.5:
            cmds.append(Pcmd(1, 0.2 * math.sin(t), -0.3, 0.1 * math.cos(t), 0.05))
        if abs(t - 2.891) < 1e-9:
            cmds.append(Config("general:navdata_demo", "FALSE"))  # to full mode
        out.append((t, cmds))
    return out


def _fly(fused: bool) -> tuple[list[tuple[float, int, tuple[str, int], bytes]], tuple[float, ...]]:
    link = FaultConfig(delay_s=0.0021, jitter_s=0.0013)
    emu = Emulator(
        EmulatorConfig(model="simplified", seed=9, mocap="natnet", at_faults=link, navdata_faults=link)
    )
    assert emu.motive is not None
    emu.motive.config = dataclasses.replace(emu.motive.config, position_noise_std_m=0.002)
    emu.start(0.0)
    emu.add_mocap_destination(GS_MOCAP)
    seen: list[tuple[float, int, tuple[str, int], bytes]] = []
    now = 0.0

    def run_until(until: float) -> None:
        nonlocal now
        while True:
            if fused:
                now, outs = emu.wait_datagrams(now, until)
            else:
                outs = emu.datagrams_to_send(now)
            seen.extend((now, o.src_port, o.dest, o.data) for o in outs)
            if now >= until:
                return
            if not fused:
                now = max(now, min(until, emu.get_timer()))

    emu.receive(5554, b"\x01", GS_NAV, 0.0)
    seq = 1
    for t, cmds in _session():
        run_until(t)
        emu.receive(5556, b"".join(encode_command(c, seq + i) for i, c in enumerate(cmds)), GS_AT, t)
        seq += len(cmds)
    run_until(6.0)
    truth = emu.truth()
    return seen, (truth.t, truth.x_m, truth.y_m, truth.z_m, truth.vx_mps, truth.yaw_rad)


@pytest.mark.timeout(300)
def test_wait_datagrams_sees_what_every_tick_sees() -> None:
    every_tick, truth_a = _fly(fused=False)
    fused, truth_b = _fly(fused=True)
    assert len(every_tick) > 500
    assert {dest for _t, _p, dest, _b in every_tick} == {GS_NAV, GS_MOCAP}
    assert fused == every_tick
    assert truth_a == truth_b


@pytest.mark.timeout(120)
@pytest.mark.parametrize("version", ["3.0", "4.1"])
@pytest.mark.parametrize("z_up", [False, True])
def test_step_euler_gives_the_bytes_of_step(version: str, z_up: bool) -> None:
    def motive() -> FakeMotive:
        return FakeMotive(
            MotiveConfig(
                natnet_version=version,  # type: ignore[arg-type]
                z_up=z_up,
                position_noise_std_m=0.003,
                latency_s=0.012,
                dropout_probability=0.1,
                invalid_windows=((0.3, 0.45),),
                seed=5,
            )
        )

    a, b = motive(), motive()
    out_a: list[bytes] = []
    out_b: list[bytes] = []
    for k in range(1, 200):
        now = k * 0.005
        pose = (now - 0.001, 0.1 * k, -0.02 * k, 1.0 + 0.001 * k, 0.1 * math.sin(k), -0.05, 0.03 * k)
        out_a += a.step(now, TruthPose.from_euler(*pose))
        out_b += b.step_euler(now, *pose)
    assert len(out_a) > 50
    assert out_b == out_a
    assert b.counters == a.counters


f32 = st.floats(width=32, allow_nan=True, allow_infinity=True)


@pytest.mark.timeout(300)
@SETTINGS
@given(
    v41=st.booleans(),
    frame=st.integers(0, 2**31 - 1),
    body=st.tuples(
        st.integers(-(2**31), 2**31 - 1),
        f32,
        f32,
        f32,
        f32,
        f32,
        f32,
        f32,
        f32,
        st.integers(-(2**15), 2**15 - 1),
    ),
    stamp=st.floats(allow_nan=False, allow_infinity=False),
    clocks=st.tuples(st.integers(0, 2**63), st.integers(0, 2**63), st.integers(0, 2**63)),
    flip=st.one_of(st.none(), st.tuples(st.integers(0, 200), st.integers(0, 255))),
)
def test_one_body_codec_equals_the_rigid_body_paths(
    v41: bool,
    frame: int,
    body: tuple[int, float, float, float, float, float, float, float, float, int],
    stamp: float,
    clocks: tuple[int, int, int],
    flip: tuple[int, int] | None,
) -> None:
    version = V4_1 if v41 else V3_0
    data = natnet.encode_one_body_frame(v41, frame, body, stamp, *clocks)
    assert data == natnet.encode_rigid_body_frame(version, frame, (body,), stamp, *clocks)
    if flip is not None:  # a mutated datagram: the shortcut reads it as the general fast path, or not at all
        buf = bytearray(data)
        pos, value = flip
        if pos < len(buf):
            buf[pos] = value
        data = bytes(buf)
    one = natnet.decode_one_body_frame(data, v41)
    general = natnet.decode_rigid_body_frame(data, version)
    if one is not None:
        assert general is not None
        fn, params, ts, bodies = general
        assert len(bodies) == 1
        assert struct.pack("<iiid10s", one[0], one[1], 0, one[2], b"") == struct.pack(
            "<iiid10s", fn, params, 0, ts, b""
        )  # bit equality (NaN timestamps included)
        assert struct.pack("<i8fh", *one[3]) == struct.pack("<i8fh", *bodies[0])
    elif flip is None:
        raise AssertionError("an unmodified one-body frame must take the shortcut")


@pytest.mark.timeout(300)
@pytest.mark.parametrize("units", ["m", "mm"])
@pytest.mark.parametrize("axis", ["y_up", "z_up"])
def test_receiver_shortcut_gives_the_general_poses(units: str, axis: str) -> None:
    cfg = MocapConfig(
        source="natnet", server_ip="127.0.0.1", rigid_body_id=3, natnet_version="3.0", units=units,  # type: ignore[arg-type]
        axis_convention=axis,  # type: ignore[arg-type]
    )  # fmt: skip
    fast, general = NatNetReceiver(cfg), NatNetReceiver(cfg)
    values = [0.5, -1.25, 2.0, 1e4, 2e7, math.nan, math.inf, 0.0]
    quats = [(0.0, 0.0, 0.0, 1.0), (0.5, 0.5, 0.5, 0.5), (0.1, 0.0, 0.0, 0.1), (3.0, 0.0, 0.0, 0.0)]
    n = 0
    for i, x in enumerate(values):
        for j, q in enumerate(quats):
            for body_id, valid, params, repeat in (
                (3, True, 0, 1),
                (3, False, 0, 1),
                (4, True, 0, 1),
                (3, True, 2, 2),
            ):
                n += 1
                body = RigidBody(body_id, x, -0.5 * i, 0.25 * j, *q, 0.0, valid, None)
                frame = FrameOfData(frame_number=n, rigid_bodies=(body,), timestamp_s=0.01 * n, params=params)
                data = natnet.encode_frame(frame, V3_0)
                for _ in range(repeat):  # the same frame twice: a duplicate
                    got = fast.receive(data, ("127.0.0.1", 1511), 0.5 * n)
                    message = natnet.decode_packet(data, V3_0)
                    assert isinstance(message, FrameOfData)
                    want = general.receive_frame(message, 0.5 * n)
                    assert repr(got) == repr(want)  # NaN-safe equality
    assert dataclasses.asdict(fast.counters) == dataclasses.asdict(general.counters)
    assert fast.counters.poses > 20 and fast.counters.bad > 5


@pytest.mark.timeout(300)
@SETTINGS
@given(
    st.lists(st.integers(-(2**31) - 2, 2**32 + 1), min_size=5, max_size=5),
    st.sampled_from(["", "-", "+", "0"]),
)
def test_plain_pcmd_read_equals_the_codec(values: list[int], prefix: str) -> None:
    args = ",".join(
        [prefix + str(values[0]) if values[0] >= 0 else str(values[0])] + [str(v) for v in values[1:]]
    )
    got = _plain_pcmd(args)
    dgram = decode_datagram(f"AT*PCMD=7,{args}\r".encode("ascii"))
    if got is not None:
        assert len(dgram.commands) == 1 and not dgram.errors
        assert dgram.commands[0].command == got
        assert dgram.commands[0].command.wire_args() == got.wire_args()
    # None: the firmware hands the line to the codec, which reads or refuses it itself.
