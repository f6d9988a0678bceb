"""Every decoder the network reaches, fuzzed (issue 18): any bytes parse or raise the decoder's own
error; the live-input ones (link, mocap receivers, emulated firmware and Motive) never raise.

Targets and seeds: :mod:`groundstation.fuzz` (also driven by ``bench/bench_fuzz.py`` at 20k cases
each). The minimal inputs that once broke a decoder are fixed cases here, with what they must give.
"""

from __future__ import annotations

import contextlib
import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ardrone_proto import natnet
from ardrone_proto.at import decode_datagram
from ardrone_proto.config import parse_text
from ardrone_proto.errors import ConfigTextError
from ardrone_proto.natnet import FrameOfData, RigidBody
from groundstation.fuzz import REGRESSIONS, Target, mutate, targets
from groundstation.mocap import MocapConfig, NatNetReceiver
from sim_backend.firmware import Firmware

TARGETS = {t.name: t for t in targets()}
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _feed(target: Target, data: bytes) -> None:
    with contextlib.suppress(*target.allowed):
        target.run(data)


@pytest.mark.parametrize("name", sorted(TARGETS))
@FUZZ
@given(data=st.binary(max_size=1500))
def test_random_bytes(name: str, data: bytes) -> None:
    _feed(TARGETS[name], data)


@pytest.mark.parametrize("name", sorted(TARGETS))
@FUZZ
@given(rng=st.randoms(use_true_random=False), pick=st.integers(min_value=0, max_value=10))
def test_mutated_seeds(name: str, rng: random.Random, pick: int) -> None:
    target = TARGETS[name]
    _feed(target, mutate(rng, target.seeds[pick % len(target.seeds)], target.text))


@pytest.mark.parametrize(
    ("name", "data"), [(name, data) for name, cases in REGRESSIONS.items() for data in cases]
)
def test_regressions_do_not_raise(name: str, data: bytes) -> None:
    _feed(TARGETS[name], data)


# --- what the fixed cases must give ----------------------------------------------------------------


def test_a_4301_digit_at_number_is_one_decode_error() -> None:
    result = decode_datagram(b"AT*A=" + b"1" * 4301 + b"\r")
    assert result.commands == () and len(result.errors) == 1
    assert len(str(result.errors[0])) < 400  # the error does not copy the datagram
    result = decode_datagram(b"AT*REF=1," + b"9" * 4301 + b"\rAT*COMWDG=2\r")
    assert len(result.errors) == 1 and len(result.commands) == 1  # the next command still counts


def test_leading_zeros_are_still_a_32_bit_number() -> None:
    result = decode_datagram(b"AT*REF=" + b"0" * 100 + b"7,290717696\r")
    assert len(result.commands) == 1 and result.commands[0].seq == 7


def test_the_firmware_refuses_absurd_limits() -> None:
    firmware = Firmware()
    before = firmware.store.get("control:altitude_max")
    for value in (b"99999999999999999999999", b"-5", b"9" * 5000):
        firmware.receive_at(b'AT*CONFIG=1,"control:altitude_max","' + value + b'"\r', 0.1)
        assert firmware.store.get("control:altitude_max") == before
    firmware.receive_at(b'AT*CONFIG=2,"control:euler_angle_max","3.0"\r', 0.2)
    assert float(firmware.store.get("control:euler_angle_max")) < 0.53
    firmware.receive_at(b'AT*CONFIG=3,"control:altitude_max","5000"\r', 0.3)
    assert firmware.store.get("control:altitude_max") == "5000"  # a sane value still goes in


@pytest.mark.parametrize("text", ["9" * 5000, "1" * 11, "0x1" + "0" * 20, "4294967296"])
def test_config_integers_are_32_bit(text: str) -> None:
    with pytest.raises(ConfigTextError) as err:
        parse_text("int", text)
    assert len(str(err.value)) < 200


@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e30])
def test_an_implausible_natnet_pose_is_bad_input(bad: float) -> None:
    config = MocapConfig(source="natnet", server_ip="127.0.0.1", rigid_body_id=1, natnet_version="3.0")
    rx = NatNetReceiver(config)
    body = RigidBody(id=1, x=bad, y=1.0, z=0.0, qx=0.0, qy=0.0, qz=0.0, qw=1.0, tracking_valid=True)
    frame = natnet.encode_frame(FrameOfData(frame_number=5, rigid_bodies=(body,)))
    assert rx.receive(frame, ("127.0.0.1", 1511), 1.0) is None
    assert rx.counters.bad == 1 and rx.counters.poses == 0
    good = RigidBody(id=1, x=1.0, y=1.0, z=0.0, qx=0.0, qy=0.0, qz=0.0, qw=1.0, tracking_valid=True)
    frame = natnet.encode_frame(FrameOfData(frame_number=6, rigid_bodies=(good,)))
    pose = rx.receive(frame, ("127.0.0.1", 1511), 1.1)
    assert pose is not None and pose.valid


def test_a_navdata_demo_with_a_nan_angle_is_bad_input() -> None:
    from ardrone_proto.link import DroneLink, LinkConfig, NavdataReceived
    from ardrone_proto.navdata import Demo, encode_demo_packet

    link = DroneLink(LinkConfig(drone_ip="127.0.0.1"))
    source = ("127.0.0.1", 5554)
    packet = encode_demo_packet(5, 3, Demo(flight_state=3, theta_rad=math.nan))
    events = link.receive_navdata(packet, source, 1.0)
    assert not any(isinstance(e, NavdataReceived) for e in events)
    assert link.counters.navdata_bad == 1
    events = link.receive_navdata(encode_demo_packet(5, 4, Demo(flight_state=3)), source, 1.1)
    assert any(isinstance(e, NavdataReceived) for e in events)


def test_a_zero_limit_is_refused_by_the_firmware() -> None:
    """Zero tilt or ceiling would make the vehicle model's limits invalid mid-flight."""
    firmware = Firmware()
    for key in ("control:euler_angle_max", "control:altitude_max", "control:control_vz_max"):
        before = firmware.store.get(key)
        firmware.receive_at(f'AT*CONFIG=1,"{key}","0"\r'.encode(), 0.1)
        assert firmware.store.get(key) == before, key


def test_a_zero_tilt_config_does_not_kill_the_emulator() -> None:
    """Before issue 18's ranges, this one datagram raised in the emulator's next step."""
    from groundstation.backends import SimOptions

    emulator = SimOptions().build_emulator(command_port=0, data_port=0)
    emulator.start(0.0)
    emulator.receive(5556, b'AT*CONFIG=1,"control:euler_angle_max","0"\r', ("127.0.0.1", 9), 0.1)
    emulator.datagrams_to_send(0.5)
    assert emulator.firmware.limits.euler_angle_max_rad > 0
