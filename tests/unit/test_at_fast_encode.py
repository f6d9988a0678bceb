"""The fast encode paths (REF/PCMD/CONFIG construction, ``AtEncoder.encode`` of one or two
commands) give exactly the bytes of a reference encoder written from the protocol text."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto.at import AtEncoder, Config, Ftrim, Pcmd, Ref, decode_datagram, encode_command
from ardrone_proto.constants import REF_BASE, PcmdFlag
from ardrone_proto.errors import AtEncodeError


def _ref_f32_bits(x: float) -> int:
    """Reference: clamp to [-1, 1], float32, bits read as signed int32 (protocol section 2)."""
    x = max(-1.0, min(1.0, float(x)))
    bits: int = struct.unpack("<i", struct.pack("<f", x))[0]
    return bits


def _ref_args(cmd: Ref | Pcmd | Config | Ftrim) -> str:
    if isinstance(cmd, Ref):
        word = cmd.other_bits | (REF_BASE if cmd.base_bits else 0)
        word |= (1 << 9 if cmd.takeoff else 0) | (1 << 8 if cmd.emergency else 0)
        return f",{word}"
    if isinstance(cmd, Pcmd):
        return f",{cmd.flag}," + ",".join(
            str(_ref_f32_bits(v)) for v in (cmd.roll, cmd.pitch, cmd.gaz, cmd.yaw)
        )
    if isinstance(cmd, Config):
        return f',"{cmd.key}","{cmd.value}"'
    return ""


def _reference(commands: list[Ref | Pcmd | Config | Ftrim], first_seq: int) -> bytes:
    return "".join(f"AT*{c.name}={first_seq + k}{_ref_args(c)}\r" for k, c in enumerate(commands)).encode(
        "ascii"
    )


# Floats inside and outside [-1, 1], ints, and the float32 edge cases (subnormals, -0.0).
fraction = st.one_of(
    st.floats(min_value=-1.0, max_value=1.0),
    st.floats(min_value=-1e30, max_value=1e30, allow_nan=False),
    st.integers(min_value=-3, max_value=3),
    st.sampled_from([-0.0, 5e-324, -1e-45, 1.0, -1.0, 0.1, 1 / 3]),
)
flag = st.one_of(st.sampled_from([0, 1, 3, PcmdFlag.PROGRESSIVE]), st.integers(-(2**31), 2**31 - 1))
pcmd = st.builds(Pcmd, flag, fraction, fraction, fraction, fraction)
ref = st.builds(
    Ref,
    takeoff=st.booleans(),
    emergency=st.booleans(),
    base_bits=st.booleans(),
    other_bits=st.sampled_from([0, 1, 0xFF, 1 << 30]),
)
text = st.text(
    alphabet=st.characters(min_codepoint=0x20, max_codepoint=0x7E, blacklist_characters='"'), max_size=40
)
config = st.builds(Config, text, text)
command = st.one_of(pcmd, ref, config, st.just(Ftrim()))


@pytest.mark.timeout(300)
@settings(max_examples=400, deadline=None)
@given(st.lists(command, min_size=0, max_size=4), st.integers(min_value=0, max_value=2**32 - 5))
def test_fast_encode_equals_reference(commands: list[Ref | Pcmd | Config | Ftrim], first_seq: int) -> None:
    encoder = AtEncoder(first_seq=first_seq)
    datagrams = encoder.encode(commands)
    assert b"".join(datagrams) == _reference(commands, first_seq)
    assert encoder.next_seq == first_seq + len(commands)
    for k, c in enumerate(commands):
        assert encode_command(c, first_seq + k) == _reference([c], first_seq + k)
        assert c.wire_args() == _ref_args(c)
    decoded = [sc.command for d in datagrams for sc in decode_datagram(d).commands]
    assert decoded == commands


@pytest.mark.timeout(120)
@settings(max_examples=200, deadline=None)
@given(flag, fraction, fraction, fraction, fraction)
def test_pcmd_fast_and_checked_paths_agree(f: int, roll: float, pitch: float, gaz: float, yaw: float) -> None:
    fast = Pcmd(f, roll, pitch, gaz, yaw)

    # A float subclass and an IntFlag flag take the checked path: same values, same bytes.
    class F(float):
        pass

    checked = Pcmd(PcmdFlag(f & 3) if 0 <= f <= 3 else f, F(roll), F(pitch), F(gaz), F(yaw))
    assert fast == checked and type(checked.flag) is int and type(checked.roll) is float
    assert encode_command(fast, 9) == encode_command(checked, 9)
    bits = ",".join(str(_ref_f32_bits(v)) for v in (roll, pitch, gaz, yaw))  # from the inputs
    assert encode_command(fast, 9) == f"AT*PCMD=9,{int(f)},{bits}\r".encode("ascii")
    for v in (fast.roll, fast.pitch, fast.gaz, fast.yaw):
        assert -1.0 <= v <= 1.0 and struct.unpack("<f", struct.pack("<f", v))[0] == v


def test_fast_paths_still_refuse_bad_values() -> None:
    for bad in (math.nan, math.inf, "0.1", True):
        with pytest.raises(AtEncodeError):
            Pcmd(1, bad, 0.0, 0.0, 0.0)  # type: ignore[arg-type]
    with pytest.raises(AtEncodeError, match="flag"):
        Pcmd(2**31, 0.0, 0.0, 0.0, 0.0)
    with pytest.raises(AtEncodeError, match="value"):
        Config("general:navdata_demo", 'TR"UE')
    with pytest.raises(AtEncodeError, match="key"):
        Config("é", "TRUE")
    with pytest.raises(AtEncodeError, match="other_bits"):
        Ref(other_bits=1 << 9)
    with pytest.raises(AtEncodeError, match="sequence"):
        AtEncoder(first_seq=2**32 - 1).encode([Ftrim(), Ftrim()])


def test_two_commands_over_the_limit_split_as_before() -> None:
    encoder = AtEncoder(max_datagram_bytes=60)
    a, b = Pcmd.progressive(0.1, 0.2, 0.3, 0.4), Ref(takeoff=True)
    out = encoder.encode([a, b])
    assert out == [encode_command(a, 1), encode_command(b, 2)]
    with pytest.raises(AtEncodeError, match="over the 10-byte"):
        AtEncoder(max_datagram_bytes=10).encode([b])


def test_shared_ref_instances_survive_copy_pickle_and_replace() -> None:
    import copy
    import dataclasses
    import pickle

    takeoff = Ref(takeoff=True)
    assert takeoff is Ref(True) and Ref() is Ref(False, False, True, 0)
    for clone in (
        copy.copy(takeoff),
        copy.deepcopy(takeoff),
        pickle.loads(pickle.dumps(takeoff)),
        dataclasses.replace(Ref(), takeoff=True),
    ):
        assert clone == takeoff and encode_command(clone, 3) == b"AT*REF=3,290718208\r"
    landed = dataclasses.replace(takeoff, takeoff=False)
    assert landed == Ref() and takeoff.takeoff is True  # the shared instance is untouched
    assert Ref(takeoff=True).takeoff is True and encode_command(Ref(), 1) == b"AT*REF=1,290717696\r"
    odd = Ref(other_bits=1)
    assert pickle.loads(pickle.dumps(odd)) == odd and odd is Ref(other_bits=1)  # interned
    assert Pcmd.hover() is Pcmd.hover() and Pcmd.hover() == Pcmd(0, 0.0, 0.0, 0.0, 0.0)


def test_interned_commands_still_validate_every_call() -> None:
    """REF and CONFIG are interned (the same arguments give the same instance), but a bad value
    is never cached: it raises on every call, and a look-alike of another type is not taken for
    a cached good value."""
    good = Config("general:navdata_demo", "TRUE")
    assert Config("general:navdata_demo", "TRUE") is good
    for _ in range(3):
        with pytest.raises(AtEncodeError, match="value"):
            Config("general:navdata_demo", 'TR"UE')
        with pytest.raises(AtEncodeError, match="other_bits"):
            Ref(other_bits=1 << 9)  # the takeoff bit belongs to its field
    assert Ref(other_bits=1) is Ref(other_bits=1)
    with pytest.raises(AtEncodeError, match="other_bits must be an int"):
        Ref(other_bits=1.0)  # type: ignore[arg-type]  # equal to 1 and same hash, but a float

    class Text(str):
        pass

    assert type(Config(Text("general:navdata_demo"), "TRUE").key) is Text  # its own instance
    assert Ref(takeoff=1) == Ref(takeoff=True) and Ref(takeoff=1).takeoff is True  # type: ignore[arg-type]


def test_encode_command_fast_path_still_checks_the_sequence_number() -> None:
    """``encode_command`` fills a REF/PCMD/CONFIG template directly, but only for an exact int in
    [0, 2**32 - 1]: everything else is refused, for templated and generic commands alike."""
    import enum

    for cmd in (Ref(takeoff=True), Pcmd.hover(), Config("general:navdata_demo", "TRUE"), Ftrim()):
        for bad in (-1, 2**32, True, 1.0, "1", None):
            with pytest.raises(AtEncodeError, match="sequence number"):
                encode_command(cmd, bad)  # type: ignore[arg-type]
        assert encode_command(cmd, 2**32 - 1).startswith(f"AT*{cmd.name}=4294967295".encode())
        assert encode_command(cmd, 0) == _reference([cmd], 0)

    class Seq(enum.IntEnum):
        FIVE = 5

    # An int subclass in range is printed as its number (as before the fast path).
    assert encode_command(Ref(takeoff=True), Seq.FIVE) == b"AT*REF=5,290718208\r"
    assert encode_command(Ftrim(), Seq.FIVE) == b"AT*FTRIM=5\r"


def test_interned_commands_are_final() -> None:
    """The interned class call builds exactly a Ref / Config, so subclasses are refused at class
    creation rather than silently giving instances of the base class."""
    with pytest.raises(TypeError, match="Ref is final"):

        class MyRef(Ref):
            pass

    with pytest.raises(TypeError, match="Config is final"):

        class MyConfig(Config):
            pass

    assert type(Ref(takeoff=True)) is Ref and type(Config("a", "b")) is Config
    with pytest.raises(TypeError):
        Ref(fly=True)  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        Config("only-a-key")  # type: ignore[call-arg]
