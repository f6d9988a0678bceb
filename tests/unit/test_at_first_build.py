"""The first build of a CONFIG and a REF (issue 17): the fast path (precompiled key table, C string
predicates, slotted draft given its class) gives exactly the bytes of the checked path and of a
reference encoder written from the protocol text, refuses exactly what the checked path refuses
with an error naming the key, and keeps the intern cache bounded."""

from __future__ import annotations

import copy
import dataclasses
import pickle
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ardrone_proto.at as at
from ardrone_proto.at import Config, Ref, encode_command
from ardrone_proto.config import CONFIG_KEYS, format_value
from ardrone_proto.constants import REF_BASE, REF_EMERGENCY_BIT, REF_TAKEOFF_BIT
from ardrone_proto.errors import AtEncodeError

_PRINTABLE = "".join(chr(c) for c in range(0x20, 0x7F) if chr(c) != '"')  # '%' included
_KEYS = tuple(CONFIG_KEYS)


def _reference_config(key: str, value: str, seq: int) -> bytes:
    return f'AT*CONFIG={seq},"{key}","{value}"\r'.encode("ascii")


def _checked_bytes(key: str, value: str, seq: int) -> bytes:
    """The slow path alone (a direct Config.__init__ call never takes the fast one)."""
    obj = object.__new__(Config)
    Config.__init__(obj, key, value)
    return encode_command(obj, seq)


def _fresh(key: str, value: str) -> Config:
    """A first build: the intern cache emptied before the call."""
    at._config_cache_clear()
    return Config(key, value)


values = st.one_of(
    st.text(alphabet=_PRINTABLE, max_size=40),
    st.text(alphabet="0123456789ABCDEFabcdef", max_size=12),  # the letters-and-digits tier
    st.sampled_from(["TRUE", "FALSE", "", "-1", "1.5000001e-01", "{ 1 2 3 }", "50%", "%d", "%%"]),
)
keys = st.one_of(st.sampled_from(_KEYS), st.text(alphabet=_PRINTABLE, max_size=30))


@pytest.mark.timeout(300)
@settings(max_examples=600, deadline=None)
@given(keys, values, st.integers(min_value=0, max_value=2**32 - 1))
def test_first_config_build_gives_the_reference_bytes(key: str, value: str, seq: int) -> None:
    cmd = _fresh(key, value)
    expected = _reference_config(key, value, seq)
    assert encode_command(cmd, seq) == expected
    assert _checked_bytes(key, value, seq) == expected
    if len(expected) <= 1024:
        assert at.AtEncoder(first_seq=seq).encode([cmd]) == [expected]
    assert cmd.wire_args() == f',"{key}","{value}"' and (cmd.key, cmd.value) == (key, value)
    assert Config(key, value) is cmd  # interned after its first build


@pytest.mark.timeout(120)
def test_every_registry_key_with_its_own_value_format() -> None:
    """Every key of the table with values as format_value writes them (what link.configure sends)."""
    rng = random.Random(5)
    for key, spec in CONFIG_KEYS.items():
        for _ in range(5):
            if spec.type == "bool":
                value = format_value(key, rng.random() < 0.5)
            elif spec.type == "int":
                value = format_value(key, rng.randint(-(2**31), 2**31 - 1))
            elif spec.type == "float":
                value = format_value(key, rng.uniform(-1e4, 1e4))
            elif spec.type == "vector":
                value = format_value(key, tuple(rng.uniform(-5, 5) for _ in range(3)))
            else:
                value = "".join(rng.choice(_PRINTABLE) for _ in range(rng.randint(0, 20)))
            seq = rng.randint(0, 2**32 - 1)
            assert encode_command(_fresh(key, value), seq) == _reference_config(key, value, seq)
            assert _checked_bytes(key, value, seq) == _reference_config(key, value, seq)


_BAD_CHARS = ['"', "\r", "\n", "\x00", "\x1f", "\x7f", "\u00e9", "\u2028"]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("bad", _BAD_CHARS)
def test_a_bad_value_is_refused_naming_the_key_and_what_is_expected(bad: str) -> None:
    for key in (*_KEYS[::9], "custom:unknown_key"):
        for value in (bad, f"30{bad}00", f"TRUE{bad}"):
            for _ in range(2):  # never cached: the same refusal every call
                with pytest.raises(AtEncodeError) as err:
                    _fresh(key, value)
                message = str(err.value)
                assert repr(key) in message and "value" in message
                assert "printable ASCII without" in message
            with pytest.raises(AtEncodeError):
                Config.__init__(object.__new__(Config), key, value)  # the checked path agrees


@pytest.mark.timeout(60)
def test_a_bad_key_or_a_non_str_is_refused() -> None:
    for bad in _BAD_CHARS:
        with pytest.raises(AtEncodeError, match="key contains"):
            _fresh(f"general:{bad}name", "1")
    with pytest.raises(AtEncodeError, match="key must be a str"):
        Config(3, "1")  # type: ignore[arg-type]
    for value in (3000, 1.5, True, None, b"TRUE"):
        with pytest.raises(AtEncodeError, match=r"value of 'control:altitude_max' must be a str"):
            Config("control:altitude_max", value)  # type: ignore[arg-type]


@pytest.mark.timeout(60)
def test_str_subclasses_take_the_checked_path_and_keep_their_type() -> None:
    class Text(str):
        def __format__(self, spec: str) -> str:
            return "formatted"

    cmd = _fresh(Text("control:altitude_max"), Text("3000"))
    assert type(cmd.key) is Text and type(cmd.value) is Text
    assert encode_command(cmd, 7) == b'AT*CONFIG=7,"control:altitude_max","3000"\r'
    assert cmd == Config("control:altitude_max", "3000") and cmd is not Config("control:altitude_max", "3000")


@pytest.mark.timeout(60)
def test_the_first_build_is_still_a_frozen_config() -> None:
    cmd = _fresh("control:altitude_max", "3000")
    assert type(cmd) is Config and dataclasses.is_dataclass(cmd)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cmd.key = "x"  # type: ignore[misc]
    same = Config("control:altitude_max", "3000")
    assert cmd == same and hash(cmd) == hash(same)
    assert repr(cmd) == "Config(key='control:altitude_max', value='3000')"
    for clone in (copy.copy(cmd), copy.deepcopy(cmd), pickle.loads(pickle.dumps(cmd))):
        assert clone == cmd and encode_command(clone, 2) == encode_command(cmd, 2)
    other = dataclasses.replace(cmd, value="50")
    assert encode_command(other, 1) == b'AT*CONFIG=1,"control:altitude_max","50"\r'
    assert [f.name for f in dataclasses.fields(Config)] == ["key", "value", "_fmt"]


@pytest.mark.timeout(60)
def test_intern_caches_stay_bounded() -> None:
    for i in range(3 * at._INTERN_MAX):
        Config("control:altitude_max", str(i))
        Ref(other_bits=i & 0xFF, emergency=bool(i & 0x100))
    assert at._config_call.cache_info().currsize <= at._INTERN_MAX
    assert at._ref_call.cache_info().currsize <= at._INTERN_MAX + 8


other_bits = st.integers(min_value=0, max_value=2**32 - 1).filter(
    lambda v: not v & (REF_EMERGENCY_BIT | REF_TAKEOFF_BIT) and (v & REF_BASE) != REF_BASE
)


@pytest.mark.timeout(300)
@settings(max_examples=600, deadline=None)
@given(st.booleans(), st.booleans(), st.booleans(), other_bits, st.integers(min_value=0, max_value=2**32 - 1))
def test_first_ref_build_gives_the_reference_bytes(
    takeoff: bool, emergency: bool, base: bool, other: int, seq: int
) -> None:
    at._ref_cache_clear()
    if base and other & REF_BASE:
        with pytest.raises(AtEncodeError, match="base bits"):
            Ref(takeoff, emergency, base, other)
        return
    cmd = Ref(takeoff=takeoff, emergency=emergency, base_bits=base, other_bits=other)
    word = other | (REF_BASE if base else 0) | (REF_TAKEOFF_BIT if takeoff else 0)
    word |= REF_EMERGENCY_BIT if emergency else 0
    assert encode_command(cmd, seq) == f"AT*REF={seq},{word}\r".encode("ascii")
    assert cmd.wire_args() == f",{word}" and cmd.value == word
    assert (cmd.takeoff, cmd.emergency, cmd.base_bits, cmd.other_bits) == (takeoff, emergency, base, other)
    assert Ref.from_value(word) == cmd and type(cmd) is Ref
    if other == 0:
        assert cmd is Ref(takeoff, emergency, base)  # one of the eight shared instances


@pytest.mark.timeout(60)
def test_bad_ref_bits_are_refused_on_every_call() -> None:
    for _ in range(2):
        at._ref_cache_clear()
        with pytest.raises(AtEncodeError, match="takeoff/emergency"):
            Ref(other_bits=REF_TAKEOFF_BIT | 1)
        with pytest.raises(AtEncodeError, match="base bits"):
            Ref(other_bits=REF_BASE)
        with pytest.raises(AtEncodeError, match="other_bits"):
            Ref(other_bits=-1)
        with pytest.raises(AtEncodeError, match="other_bits"):
            Ref(other_bits=2**32)
        with pytest.raises(AtEncodeError, match="other_bits must be an int"):
            Ref(other_bits=1.0)  # type: ignore[arg-type]
    with pytest.raises(dataclasses.FrozenInstanceError):
        Ref(other_bits=3).takeoff = True  # type: ignore[misc]
