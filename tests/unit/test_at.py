"""AT-command codec: the real clients' wire strings, tolerance of sloppy input, and invariants."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto.at import (
    Anim,
    AtCommand,
    AtDatagram,
    AtEncoder,
    AtUnknownCommandError,
    Calib,
    Comwdg,
    Config,
    ConfigIds,
    Ctrl,
    Ftrim,
    Led,
    Misc,
    Pcmd,
    PcmdMag,
    Pmode,
    Pwm,
    Ref,
    SequencedCommand,
    decode_command,
    decode_datagram,
    encode_command,
    float_to_int32,
    int32_to_float,
)
from ardrone_proto.constants import REF_BASE, CtrlMode, PcmdFlag
from ardrone_proto.errors import AtDecodeError, AtEncodeError

# --- the shared vector file ---------------------------------------------------------------------


def _wire_vectors(path: Path) -> list[bytes]:
    wires = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("AT*"):
            wire = line.split("#", 1)[0].strip()
            wires.append(wire.replace("\\r", "\r").encode("ascii"))
    return wires


def _float_vectors(path: Path) -> list[tuple[float, int]]:
    text = path.read_text(encoding="utf-8")
    section = text.split("--- REF ---", 1)[0]
    pairs = [(float(f), int(i)) for f, i in re.findall(r"(-?\d+(?:\.\d+)?)\s*->\s*(-?\d+)", section)]
    # node-ar-drone's animateLeds example, written as floatbits(3) -> 1077936128 in the comments.
    for f, i in re.findall(r"floatbits\((\d+)\)>,\d+\" = \"\d+,(\d+),", text):
        pairs.append((float(f), int(i)))
    return pairs


def test_vector_file_is_parsed_completely(ardrone_vectors: Path) -> None:
    path = ardrone_vectors / "at_command_vectors.txt"
    assert len(_wire_vectors(path)) == 20
    floats = _float_vectors(path)
    assert len(floats) == 12
    assert (-0.8, -1085485875) in floats and (3.0, 1077936128) in floats


def test_every_float_vector(ardrone_vectors: Path) -> None:
    for value, bits in _float_vectors(ardrone_vectors / "at_command_vectors.txt"):
        assert float_to_int32(value) == bits, value
        assert int32_to_float(bits) == pytest.approx(value, rel=1e-7, abs=0)


def test_every_wire_vector_decodes_and_reencodes_exactly(ardrone_vectors: Path) -> None:
    for wire in _wire_vectors(ardrone_vectors / "at_command_vectors.txt"):
        dg = decode_datagram(wire)
        assert dg.errors == () and dg.unknown == (), wire
        assert len(dg.commands) == 1, wire
        sc = dg.commands[0]
        assert encode_command(sc.command, sc.seq) == wire
        assert decode_command(wire.decode("ascii")) == sc


def test_vector_values_read_as_the_clients_meant() -> None:
    assert encode_command(Ref(takeoff=True), 1) == b"AT*REF=1,290718208\r"
    assert encode_command(Ref(), 1) == b"AT*REF=1,290717696\r"
    assert encode_command(Ref(emergency=True), 1) == b"AT*REF=1,290717952\r"
    assert encode_command(Ref(takeoff=True), 26) == b"AT*REF=26,290718208\r"
    assert encode_command(Pcmd.hover(), 1) == b"AT*PCMD=1,0,0,0,0,0\r"
    assert encode_command(Pcmd.progressive(0.25, 0, 0, 0), 1) == b"AT*PCMD=1,1,1048576000,0,0,0\r"
    assert (
        encode_command(Pcmd.progressive(0.5, 1, -0.25, 0, combined_yaw=True), 7)
        == b"AT*PCMD=7,3,1056964608,1065353216,-1098907648,0\r"
    )
    assert (
        encode_command(PcmdMag(1, 0.5, 1, -0.25, 0.5, -0.25, 0.75), 1)
        == b"AT*PCMD_MAG=1,1,1056964608,1065353216,-1098907648,1056964608,-1098907648,1061158912\r"
    )
    assert encode_command(Comwdg(), 100) == b"AT*COMWDG=100\r"
    assert encode_command(Ftrim(), 1) == b"AT*FTRIM=1\r"
    assert encode_command(Calib(), 1) == b"AT*CALIB=1,0\r"
    assert (
        encode_command(Config("control:flight_anim", "19,15"), 2)
        == b'AT*CONFIG=2,"control:flight_anim","19,15"\r'
    )
    assert encode_command(Ctrl(CtrlMode.ACK), 3) == b"AT*CTRL=3,5,0\r"
    assert encode_command(ConfigIds("a", "b", "c"), 4) == b'AT*CONFIG_IDS=4,"a","b","c"\r'
    assert encode_command(Led(0, 2.0, 2), 5) == b"AT*LED=5,0,1073741824,2\r"
    assert encode_command(Anim(8, 2000), 6) == b"AT*ANIM=6,8,2000\r"
    assert encode_command(Pmode(2), 7) == b"AT*PMODE=7,2\r"
    assert encode_command(Misc(2, 20, 2000, 3000), 8) == b"AT*MISC=8,2,20,2000,3000\r"
    assert encode_command(Pwm(1, 2, 3, 4), 9) == b"AT*PWM=9,1,2,3,4\r"


# --- REF ---------------------------------------------------------------------------------------


def test_ref_without_base_bits_still_reads_takeoff_and_emergency() -> None:
    # node-ar-drone: land 0, takeoff 512, emergency 256, no base bits.
    assert Ref.from_value(512) == Ref(takeoff=True, base_bits=False)
    assert Ref.from_value(256) == Ref(emergency=True, base_bits=False)
    assert Ref.from_value(0) == Ref(base_bits=False)
    assert Ref.from_value(REF_BASE | 512) == Ref(takeoff=True)
    assert Ref(takeoff=True, base_bits=False).value == 512


def test_ref_keeps_other_bits_so_the_word_survives() -> None:
    # pyardrone's raw test: AT*REF=100,20 (bits 2 and 4, no base bits).
    ref = decode_command("AT*REF=100,20\r").command
    assert isinstance(ref, Ref)
    assert not ref.takeoff and not ref.emergency and not ref.base_bits and ref.other_bits == 20
    assert ref.value == 20
    partial = Ref.from_value((1 << 18) | 512)  # only one of the base bits
    assert partial.takeoff and not partial.base_bits and partial.value == (1 << 18) | 512


def test_ref_negative_word_read_as_unsigned() -> None:
    word = REF_BASE | 512 | (1 << 31)
    ref = decode_command(f"AT*REF=1,{word - 2**32}").command
    assert ref == Ref(takeoff=True, other_bits=1 << 31)


def test_ref_rejects_ambiguous_other_bits() -> None:
    with pytest.raises(AtEncodeError):
        Ref(other_bits=512)
    with pytest.raises(AtEncodeError):
        Ref(other_bits=1 << 18)  # a base bit while base_bits is on
    with pytest.raises(AtEncodeError):
        Ref(base_bits=False, other_bits=REF_BASE)


# --- PCMD --------------------------------------------------------------------------------------


def test_pcmd_values_are_clamped() -> None:
    p = Pcmd(1, 2.0, -3.0, 1.5, -1.0000001)
    assert (p.roll, p.pitch, p.gaz, p.yaw) == (1.0, -1.0, 1.0, -1.0)
    m = PcmdMag(5, 0, 0, 0, 0, 7.0, -7.0)
    assert (m.psi, m.psi_accuracy) == (1.0, -1.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_pcmd_rejects_non_finite(bad: float) -> None:
    with pytest.raises(AtEncodeError):
        Pcmd(1, bad, 0, 0, 0)
    with pytest.raises(AtEncodeError):
        PcmdMag(1, 0, 0, 0, 0, bad, 0)
    with pytest.raises(AtEncodeError):
        Led(0, bad, 1)
    with pytest.raises(AtEncodeError):
        float_to_int32(bad)


def test_pcmd_flags() -> None:
    assert Pcmd.hover().flag == 0
    assert Pcmd.progressive(0, 0, 0, 0).flag == PcmdFlag.PROGRESSIVE
    assert Pcmd.progressive(0, 0, 0, 0, combined_yaw=True).flag == 3
    with pytest.raises(AtEncodeError):
        Pcmd(True, 0, 0, 0, 0)  # type: ignore[arg-type]
    with pytest.raises(AtEncodeError):
        Pcmd(2**31, 0, 0, 0, 0)


def test_pcmd_stored_as_float32() -> None:
    p = Pcmd(1, 0.1, 0, 0, 0)
    assert p.roll != 0.1 and abs(p.roll - 0.1) < 1e-8
    assert decode_command(encode_command(p, 3).decode()).command == p


def test_nan_on_the_wire_is_a_decode_error() -> None:
    nan_bits = 0x7FC00000
    dg = decode_datagram(f"AT*PCMD=1,1,{nan_bits},0,0,0\r".encode())
    assert dg.commands == () and len(dg.errors) == 1
    assert "PCMD" in dg.errors[0].text


def test_out_of_range_pcmd_on_the_wire_is_clamped() -> None:
    sc = decode_command(f"AT*PCMD=1,1,{float_to_int32(3.0)},0,0,0")
    assert isinstance(sc.command, Pcmd) and sc.command.roll == 1.0


def test_unsigned_float_spelling_accepted() -> None:
    assert int32_to_float(float_to_int32(-1.0) + 2**32) == -1.0
    with pytest.raises(AtDecodeError):
        int32_to_float(2**32)
    with pytest.raises(AtEncodeError):
        float_to_int32(1e39)


# --- strings -----------------------------------------------------------------------------------


@pytest.mark.parametrize("bad", ['a"b', "a\rb", "a\nb", "caf\u00e9", "\x00"])
def test_config_strings_rejected(bad: str) -> None:
    with pytest.raises(AtEncodeError):
        Config("general:ardrone_name", bad)
    with pytest.raises(AtEncodeError):
        Config(bad, "x")
    with pytest.raises(AtEncodeError):
        ConfigIds("00000000", bad, "00000000")


def test_config_with_comma_and_spaces_roundtrips() -> None:
    c = Config("leds:leds_anim", "0,1073741824,2")
    assert decode_command(encode_command(c, 3).decode()).command == c
    c2 = Config("general:ardrone_name", " My, ARDrone ")
    assert decode_command(encode_command(c2, 3).decode()).command == c2


# --- encoder packing ---------------------------------------------------------------------------


def test_encoder_assigns_consecutive_seq_and_packs() -> None:
    enc = AtEncoder()
    out = enc.encode([Ref(takeoff=True), Pcmd.hover()])
    assert out == [b"AT*REF=1,290718208\rAT*PCMD=2,0,0,0,0,0\r"]
    assert enc.next_seq == 3
    assert enc.encode([Comwdg()]) == [b"AT*COMWDG=3\r"]
    assert enc.encode([]) == []
    assert enc.next_seq == 4
    assert AtEncoder(first_seq=0).encode([Ctrl(5)]) == [b"AT*CTRL=0,5,0\r"]


def test_encoder_never_splits_a_command_and_respects_1024() -> None:
    enc = AtEncoder()
    value = "x" * 300
    cmds: list[AtCommand] = [Config("general:ardrone_name", value) for _ in range(10)]
    out = enc.encode(cmds)
    assert all(len(d) <= 1024 for d in out)
    assert len(out) == 4  # each command is 340 bytes: three fit, the fourth would overflow
    decoded = [sc for d in out for sc in decode_datagram(d).commands]
    assert [sc.seq for sc in decoded] == list(range(1, 11))
    assert all(sc.command == cmds[0] for sc in decoded)
    assert b"".join(out).count(b"\r") == 10


def test_encoder_packs_up_to_exactly_1024() -> None:
    # 'AT*CONFIG=1,"k","' + v + '"\r' is 19 + len(v) bytes for a one-digit seq.
    one = Config("k", "v" * (1024 - 19))
    assert len(encode_command(one, 1)) == 1024
    enc = AtEncoder()
    assert [len(d) for d in enc.encode([one])] == [1024]


def test_single_command_over_1024_is_an_error_and_consumes_no_seq() -> None:
    enc = AtEncoder(first_seq=5)
    with pytest.raises(AtEncodeError):
        enc.encode([Comwdg(), Config("k", "v" * 1100)])
    assert enc.next_seq == 5
    assert enc.encode([Comwdg()]) == [b"AT*COMWDG=5\r"]


def test_bad_seq_rejected() -> None:
    with pytest.raises(AtEncodeError):
        encode_command(Comwdg(), -1)
    with pytest.raises(AtEncodeError):
        encode_command(Comwdg(), 2**32)
    with pytest.raises(AtEncodeError):
        AtEncoder(first_seq=-1)


# --- tolerant decoder --------------------------------------------------------------------------


def _cmds(dg: AtDatagram) -> list[tuple[int, AtCommand]]:
    return [(sc.seq, sc.command) for sc in dg.commands]


@pytest.mark.parametrize("sep", [b"\r", b"\n", b"\r\n"])
def test_terminators(sep: bytes) -> None:
    dg = decode_datagram(b"AT*REF=1,290718208" + sep + b"AT*PCMD=2,0,0,0,0,0" + sep)
    assert _cmds(dg) == [(1, Ref(takeoff=True)), (2, Pcmd.hover())]
    assert dg.errors == () and dg.unknown == ()


def test_sloppy_clients() -> None:
    assert _cmds(decode_datagram(b"AT*FTRIM=5,\r")) == [(5, Ftrim())]  # cvdrone
    assert _cmds(decode_datagram(b"AT*CTRL=7,0\r")) == [(7, Ctrl(0))]  # cvdrone, afParrotSdk2
    assert _cmds(decode_datagram(b"AT*COMWDG=3\r\x00")) == [(3, Comwdg())]  # cvdrone's NUL
    assert decode_datagram(b"\r") == AtDatagram()  # PS-Drone's first datagram
    assert decode_datagram(b"") == AtDatagram()
    # PS-Drone start-up: PMODE and MISC raw.
    assert _cmds(decode_datagram(b"AT*PMODE=1,2\rAT*MISC=2,2,20,2000,3000\r")) == [
        (1, Pmode(2)),
        (2, Misc(2, 20, 2000, 3000)),
    ]
    # a last command without its terminator, and two glued together
    assert _cmds(decode_datagram(b'AT*CONFIG=1,"a","AT*x"AT*REF=2,512')) == [
        (1, Config("a", "AT*x")),
        (2, Ref(takeoff=True, base_bits=False)),
    ]


def test_unknown_commands_are_skipped_and_named() -> None:
    dg = decode_datagram(b"AT*ZAP=1,2\rAT*REF=2,0\rAT*MTRIM=3,0,0,0\r")
    assert dg.unknown == ("ZAP", "MTRIM")
    assert _cmds(dg) == [(2, Ref(base_bits=False))]
    assert dg.errors == ()
    with pytest.raises(AtUnknownCommandError):
        decode_command("AT*GAIN=1,2")


def test_smart_quotes_are_reported_not_applied() -> None:
    data = "AT*CONFIG=1,\u201cgeneral:navdata_demo\u201d,\u201cTRUE\u201d\rAT*COMWDG=2\r".encode()
    dg = decode_datagram(data)
    assert _cmds(dg) == [(2, Comwdg())]
    assert len(dg.errors) == 1 and "navdata_demo" in dg.errors[0].text


@pytest.mark.parametrize(
    "text",
    [
        "AT*REF=26",  # pyardrone issue 16: REF without its argument
        "AT*REF=1,abc",
        "AT*REF=1,1_0",
        "AT*REF=x,0",
        "AT*REF=-1,0",
        "AT*PCMD=1,1,0,0,0",
        "AT*CONFIG=1,key,value",
        'AT*CONFIG=1,"key","unterminated',
        "AT*COMWDG",
        "AT*=1",
        "AT*re f=1",
        "REF=1,0",
        "AT*CTRL=1",
        "AT*CTRL=1,4,0,0",
        "AT*FTRIM=1,2",
        "AT*CALIB=1,99999999999",
    ],
)
def test_unreadable_commands_are_errors(text: str) -> None:
    with pytest.raises(AtDecodeError) as info:
        decode_command(text)
    assert not isinstance(info.value, AtUnknownCommandError)
    dg = decode_datagram(text.encode() + b"\rAT*COMWDG=9\r")
    assert len(dg.errors) == 1 and dg.errors[0].text.strip() == text
    assert _cmds(dg) == [(9, Comwdg())]


def test_non_ascii_bytes_do_not_raise() -> None:
    dg = decode_datagram(b"\xff\xfe AT*REF=1,0\r\x80\x81\r")
    assert len(dg.errors) == 2
    assert _cmds(dg) == [(1, Ref(base_bits=False))]


# --- hypothesis invariants ---------------------------------------------------------------------

_i32 = st.integers(min_value=-(2**31), max_value=2**31 - 1)
_unit = st.floats(min_value=-1.5, max_value=1.5, allow_nan=False)
_text = st.text(
    alphabet=st.characters(min_codepoint=32, max_codepoint=126, exclude_characters='"'), max_size=40
)

_commands: st.SearchStrategy[AtCommand] = st.one_of(
    st.builds(
        Ref,
        takeoff=st.booleans(),
        emergency=st.booleans(),
        base_bits=st.booleans(),
        other_bits=st.integers(0, 255),
    ),
    st.builds(Pcmd, flag=_i32, roll=_unit, pitch=_unit, gaz=_unit, yaw=_unit),
    st.builds(PcmdMag, _i32, _unit, _unit, _unit, _unit, _unit, _unit),
    st.just(Ftrim()),
    st.builds(Calib, _i32),
    st.builds(Config, _text, _text),
    st.builds(ConfigIds, _text, _text, _text),
    st.just(Comwdg()),
    st.builds(Ctrl, _i32, _i32),
    st.builds(Led, _i32, st.floats(-1e30, 1e30, allow_nan=False), _i32),
    st.builds(Anim, _i32, _i32),
    st.builds(Pmode, _i32),
    st.builds(Misc, _i32, _i32, _i32, _i32),
    st.builds(Pwm, _i32, _i32, _i32, _i32),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_commands, max_size=12), st.integers(0, 2**31))
def test_decode_of_encode_is_identity(cmds: list[AtCommand], first_seq: int) -> None:
    enc = AtEncoder(first_seq=first_seq)
    datagrams = enc.encode(cmds)
    assert all(len(d) <= 1024 for d in datagrams)
    decoded: list[SequencedCommand] = []
    for d in datagrams:
        dg = decode_datagram(d)
        assert dg.errors == () and dg.unknown == ()
        decoded.extend(dg.commands)
    assert decoded == [SequencedCommand(first_seq + i, c) for i, c in enumerate(cmds)]
    assert enc.next_seq == first_seq + len(cmds)


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=300))
def test_any_bytes_decode_without_raising(data: bytes) -> None:
    dg = decode_datagram(data)
    assert isinstance(dg, AtDatagram)
    assert all(isinstance(e, AtDecodeError) for e in dg.errors)


_fragments = st.sampled_from(
    [b"AT*", b"REF", b"PCMD", b"CONFIG", b"CTRL", b"=", b",", b'"', b"\r", b"\n", b"\x00", b"1", b"-", b"99"]
)


@settings(max_examples=500, deadline=None)
@given(st.lists(_fragments, max_size=40))
def test_at_like_garbage_decodes_without_raising(parts: list[bytes]) -> None:
    dg = decode_datagram(b"".join(parts))
    assert isinstance(dg, AtDatagram)
