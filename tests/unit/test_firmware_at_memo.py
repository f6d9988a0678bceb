"""The firmware's AT decode memo gives exactly ``decode_datagram``'s result, datagram by datagram.

A firmware sees a stream of datagrams: repeated commands with new sequence numbers (memo hits),
new values, and hostile text (signs, long or huge sequence numbers, glued commands, quotes,
blanks, NUL / LF terminators, unknown names, bad arguments, non-ASCII). Each must decode as
``decode_datagram`` decodes it, in a stream where the memo has been filled by what came before.
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ardrone_proto.at import Comwdg, Config, Ftrim, Pcmd, Ref, decode_datagram, encode_command
from sim_backend.firmware import Firmware, FirmwareConfig

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

BASE = [
    encode_command(Ref(takeoff=True), 1).decode(),
    encode_command(Pcmd(1, 0.1, -0.2, 0.0, 0.3), 2).decode(),
    encode_command(Pcmd(0, 0.0, 0.0, 0.0, 0.0), 3).decode(),
    encode_command(Comwdg(), 4).decode(),
    encode_command(Ftrim(), 5).decode(),
    encode_command(Config("control:altitude_max", "2000"), 6).decode(),
    "AT*FTRIM=7,",
    "AT*REF=+8,290718208",
    "AT*REF=00000000009,290718208",
    "AT*REF=99999999999,290718208",
    "AT*REF=4294967296,290718208",
    "AT*NOPE=10,1",
    "AT*PCMD=11,1,2",
    "AT*REF=12,290718208AT*REF=13,290717696",
    " AT*REF=14,290718208\t",
    "AT*REF=15,29071820x",
    "AT*REF=1é,290718208",
    "AT*REF 16,1",
    "AT*=17,1",
    "",
]


def _renumber(command: str, seq: int) -> str:
    eq = command.find("=")
    comma = command.find(",", eq + 1)
    if eq < 0 or not command[eq + 1 : comma if comma > 0 else None].strip().isdigit():
        return command
    return command[: eq + 1] + str(seq) + (command[comma:] if comma > 0 else "")


pieces = st.sampled_from(BASE)
terminators = st.sampled_from(["\r", "\n", "\r\n", "\x00", ""])
datagram = st.lists(st.tuples(pieces, terminators, st.integers(0, 2**32 + 5)), min_size=0, max_size=5)


@pytest.mark.timeout(300)
@SETTINGS
@given(stream=st.lists(datagram, min_size=1, max_size=12))
def test_memo_decodes_as_decode_datagram(stream: list[list[tuple[str, str, int]]]) -> None:
    fw = Firmware(FirmwareConfig())
    for dgram in stream:
        text = "".join(_renumber(p, seq) + term for p, term, seq in dgram)
        data = text.encode("utf-8")
        expected = decode_datagram(data)
        got = fw._decode_at(data)
        assert got.commands == expected.commands
        assert [str(e) for e in got.errors] == [str(e) for e in expected.errors]
        assert got.unknown == expected.unknown


@pytest.mark.timeout(60)
def test_a_repeated_command_with_a_new_sequence_number_is_a_memo_hit() -> None:
    fw = Firmware(FirmwareConfig())
    first = encode_command(Pcmd(1, 0.1, -0.2, 0.0, 0.3), 5) + encode_command(Ref(takeoff=True), 6)
    again = encode_command(Pcmd(1, 0.1, -0.2, 0.0, 0.3), 7) + encode_command(Ref(takeoff=True), 8)
    assert fw._decode_at(first) == decode_datagram(first)
    hit = fw._decode_at(again)
    assert hit == decode_datagram(again)
    assert [sc.seq for sc in hit.commands] == [7, 8]
    # the memo's command objects are reused, not rebuilt
    assert hit.commands[0].command is fw._decode_at(first).commands[0].command


@pytest.mark.timeout(300)
@SETTINGS
@given(
    stream=st.lists(
        st.text(alphabet='AT*REFPCMDWG=,0123456789\r\n\x00 \t"+-é', max_size=80).map(str.encode), max_size=10
    ),
    seed=st.lists(st.sampled_from(BASE[:6]), max_size=6),
)
def test_memo_decodes_random_text_as_decode_datagram(stream: list[bytes], seed: list[str]) -> None:
    fw = Firmware(FirmwareConfig())
    fw._decode_at("".join(s + "\r" for s in seed).encode())  # fill the memo
    for data in stream + [("".join(seed)).encode()] + [d + ("\r".join(seed)).encode() for d in stream]:
        expected = decode_datagram(data)
        got = fw._decode_at(data)
        assert got.commands == expected.commands
        assert [str(e) for e in got.errors] == [str(e) for e in expected.errors]
        assert got.unknown == expected.unknown
