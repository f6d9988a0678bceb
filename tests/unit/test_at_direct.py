"""The direct AT encoders (issue 17): ``encode_config``, ``encode_ref``, ``check_config`` and
``AtEncoder.encode_config`` give exactly the bytes of the command objects' path, refuse exactly
what it refuses with the same message (naming the key and the expected value), and the link
sends its CONFIGs through them with unchanged bytes."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto.at import (
    AtEncoder,
    Config,
    ConfigIds,
    Ctrl,
    Pcmd,
    Ref,
    check_config,
    decode_datagram,
    encode_command,
    encode_config,
    encode_ref,
)
from ardrone_proto.config import CONFIG_KEYS
from ardrone_proto.constants import ArdroneState, CtrlState
from ardrone_proto.errors import AtEncodeError
from ardrone_proto.link import DroneLink, LinkConfig
from ardrone_proto.navdata import Demo, encode_demo_packet

_PRINTABLE = "".join(chr(c) for c in range(0x20, 0x7F) if chr(c) != '"')  # '%' included
_KEYS = tuple(CONFIG_KEYS)
_S = ArdroneState
_LANDED = (_S.ALTITUDE | _S.CAMERA | _S.PIC_VERSION | _S.ATCODEC_THREAD_ON | _S.NAVDATA_THREAD_ON) | (
    _S.VIDEO_THREAD_ON | _S.ACQ_THREAD_ON | _S.NAVDATA_DEMO
)

texts = st.one_of(
    st.text(alphabet=_PRINTABLE, max_size=30),
    st.text(alphabet="0123456789ABCDEFabcdef", max_size=12),
    st.sampled_from(["TRUE", "", "50%", "%d", "%%", "a\nb", 'q"', "é", "\x7f"]),
    st.text(max_size=6),  # anything, bad characters included
)
keys = st.one_of(st.sampled_from(_KEYS), texts, st.integers(), st.none())
config_values = st.one_of(texts, st.integers(), st.floats(allow_nan=False), st.none())
seqs = st.one_of(
    st.integers(min_value=0, max_value=2**32 - 1),
    st.integers(min_value=-5, max_value=2**33),
    st.sampled_from([True, False, 1.0, "1", None]),
)
bits = st.one_of(st.booleans(), st.integers(min_value=-2, max_value=3), st.sampled_from([None, "", "x", 0.0]))
others = st.one_of(
    st.integers(min_value=0, max_value=255),  # the usual extra bits
    st.integers(min_value=0, max_value=2**32 - 1),  # anything, base and field bits included
    st.integers(min_value=-3, max_value=2**33),
    st.sampled_from([True, 1.0, "1", None]),
)


def _outcome(fn: object, *args: object) -> tuple[str, object]:
    """("ok", the result), or the error's type and message."""
    assert callable(fn)
    try:
        return ("ok", fn(*args))
    except (AtEncodeError, TypeError, ValueError) as exc:
        return (type(exc).__name__, str(exc))


def _object_config(key: object, value: object, seq: object) -> bytes:
    return encode_command(Config(key, value), seq)  # type: ignore[arg-type]


def _object_ref(seq: object, t: object, e: object, b: object, o: object) -> bytes:
    return encode_command(Ref(t, e, b, o), seq)  # type: ignore[arg-type]


@pytest.mark.timeout(300)
@settings(max_examples=800, deadline=None)
@given(keys, config_values, seqs)
def test_encode_config_is_the_object_path(key: object, value: object, seq: object) -> None:
    expected = _outcome(_object_config, key, value, seq)
    assert _outcome(encode_config, key, value, seq) == expected
    check = _outcome(check_config, key, value)
    if check[0] == "ok":  # it returned (None): the pair is valid, only the seq may be wrong
        assert expected[0] == "ok" or "sequence number" in str(expected[1])
    else:
        assert check == _outcome(Config, key, value)


@pytest.mark.timeout(300)
@settings(max_examples=800, deadline=None)
@given(seqs, bits, bits, bits, others)
def test_encode_ref_is_the_object_path(seq: object, t: object, e: object, b: object, o: object) -> None:
    assert _outcome(encode_ref, seq, t, e, b, o) == _outcome(_object_ref, seq, t, e, b, o)


def test_errors_name_the_key_and_the_expected_value() -> None:
    with pytest.raises(AtEncodeError, match=r"value of 'control:altitude_max' must be a str, got 3000"):
        encode_config("control:altitude_max", 3000, 1)  # type: ignore[arg-type]
    with pytest.raises(AtEncodeError, match=r"value of 'general:ardrone_name' contains '\\n'"):
        encode_config("general:ardrone_name", "a\nb", 1)
    with pytest.raises(AtEncodeError, match=r"value of 'general:ardrone_name' contains '\\n'"):
        check_config("general:ardrone_name", "a\nb")
    with pytest.raises(AtEncodeError, match="key contains 'é'"):
        encode_config("général:x", "1", 1)
    with pytest.raises(AtEncodeError, match="other_bits must not hold the takeoff/emergency bits"):
        encode_ref(1, other_bits=1 << 9)
    with pytest.raises(AtEncodeError, match=r"sequence number must be an int in \[0, 4294967295\]"):
        encode_ref(-1, takeoff=True)


@pytest.mark.timeout(120)
@settings(max_examples=300, deadline=None)
@given(
    keys,
    config_values,
    st.integers(min_value=0, max_value=2**32 + 1),
    st.one_of(st.none(), st.just(("ad1efdac", "992f7f4f", "510acf97"))),
    st.sampled_from([1024, 60, 30]),
)
def test_encoder_encode_config_is_encode_of_the_objects(
    key: object, value: object, first: int, ids: tuple[str, str, str] | None, limit: int
) -> None:
    """Same datagrams, same numbering, same errors (nothing numbered on an error)."""
    direct, objects = (AtEncoder(first_seq=min(first, 2**32 - 1), max_datagram_bytes=limit) for _ in range(2))
    direct.next_seq = objects.next_seq = first  # past SEQ_MAX too (a link that ran out)
    cids = ConfigIds(*ids) if ids is not None else None

    def by_objects() -> list[bytes]:
        cfg = Config(key, value)  # type: ignore[arg-type]
        return objects.encode([cfg] if cids is None else [cids, cfg])

    assert _outcome(direct.encode_config, key, value, cids) == _outcome(by_objects)
    assert direct.next_seq == objects.next_seq


class _Observing(AtEncoder):
    """A subclass that watches encode() (as the model backend's tap does)."""

    __slots__ = ("seen",)

    def __init__(self) -> None:
        super().__init__(first_seq=1)
        self.seen: list[object] = []

    def encode(self, commands):  # type: ignore[no-untyped-def]
        cmds = list(commands)
        self.seen.extend(cmds)
        return super().encode(cmds)


def test_a_subclass_sees_the_config_as_an_object() -> None:
    enc = _Observing()
    ids = ConfigIds("a", "b", "c")
    assert enc.encode_config("general:navdata_demo", "TRUE", ids) == AtEncoder().encode_config(
        "general:navdata_demo", "TRUE", ids
    )
    assert enc.seen == [ids, Config("general:navdata_demo", "TRUE")]


def _fly_link(encoder: AtEncoder | None) -> list[bytes]:
    """A link with several queued CONFIGs (multiconfig: CONFIG_IDS too) against a drone that acks
    each CONFIG (bit 6) and clears the ack on CTRL 5: every AT datagram it sends."""
    cfg = LinkConfig()
    link = DroneLink(cfg, encoder=encoder)
    link.configure("control:altitude_max", 3000)
    link.configure("general:ardrone_name", "ground 50%")
    link.configure("control:euler_angle_max", 0.25)
    source = (cfg.drone_ip, cfg.navdata_port)
    sent: list[bytes] = []
    ack = False
    t = 100.0
    for seq in range(1, 400):
        state = _LANDED | (ArdroneState.COMMAND if ack else 0)
        nav = encode_demo_packet(state, seq, Demo(flight_state=int(CtrlState.LANDED)))
        link.receive_navdata(nav, source, t)
        for channel, data in link.datagrams_to_send(t):
            if channel != "at":
                continue
            sent.append(data)
            for sc in decode_datagram(data).commands:
                if isinstance(sc.command, Config):
                    ack = True
                elif sc.command == Ctrl(5, 0):
                    ack = False
        if link.ready and not ack:
            return sent
        t += 0.03
    raise AssertionError("the link never got ready")


@pytest.mark.timeout(120)
def test_the_link_sends_its_configs_with_the_objects_bytes() -> None:
    direct = _fly_link(None)
    observed = _Observing()
    via_objects = _fly_link(observed)
    assert direct == via_objects
    decoded = [sc.command for d in direct for sc in decode_datagram(d).commands]
    configs = [c for c in decoded if isinstance(c, Config)]
    pairs = [(c.key, c.value) for c in configs]
    assert ("control:altitude_max", "3000") in pairs and ("general:ardrone_name", "ground 50%") in pairs
    assert any(b"AT*CONFIG_IDS=" in d for d in direct)  # euler_angle_max is a non-common key
    assert [c for c in observed.seen if isinstance(c, Config)] == configs


fractions = st.one_of(
    st.floats(min_value=-1.0, max_value=1.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-2, max_value=2),
    st.sampled_from([True, None, "0.5", -0.0, 5e-324]),
)


@pytest.mark.timeout(300)
@settings(max_examples=600, deadline=None)
@given(fractions, fractions, fractions, fractions, st.booleans())
def test_progressive_is_the_class_call(r: object, p: object, g: object, y: object, combined: bool) -> None:
    """Pcmd.progressive builds on object.__new__ (its fast path inline): the same instance as
    Pcmd(flag, ...) in every field, hash, template and bytes, and the same refusals."""
    flag = 3 if combined else 1
    got = _outcome(lambda: Pcmd.progressive(r, p, g, y, combined_yaw=combined))  # type: ignore[arg-type]
    want = _outcome(lambda: Pcmd(flag, r, p, g, y))  # type: ignore[arg-type]
    assert got[0] == want[0]
    if got[0] != "ok":
        assert got == want
        return
    a, b = got[1], want[1]
    assert isinstance(a, Pcmd) and type(a) is Pcmd and a == b and hash(a) == hash(b)
    assert a.__dict__ == b.__dict__ and list(a.__dict__) == list(b.__dict__)
    assert encode_command(a, 7) == encode_command(b, 7)
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.roll = 0.0  # type: ignore[misc]
