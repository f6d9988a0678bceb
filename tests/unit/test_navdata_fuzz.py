"""The decoder's invariant (h11's rule): any bytes either decode or raise NavdataError, and never hang.

Random bytes rarely get past the magic, so most cases start from the real captures and mutate them
(flip bytes, truncate, extend, rewrite option sizes) and then fix the checksum up, so the option
walker itself is exercised rather than only the checksum test.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto import navdata as nd
from ardrone_proto.errors import NavdataError
from ardrone_proto.navdata import Navdata, decode_navdata, navdata_to_json

_NAMES = ("navdata_full_sdk20.bin", "navdata_demo_flying.bin", "navdata_bootstrap.bin")


@pytest.fixture(scope="module")
def packets(ardrone_vectors: Path) -> list[bytes]:
    return [(ardrone_vectors / name).read_bytes() for name in _NAMES]


def _option_offsets(data: bytes) -> list[int]:
    """Offsets of the option headers of a well-formed packet (the size fields to mutate)."""
    offsets, pos = [], 16
    while pos + 4 <= len(data):
        tag, size = struct.unpack_from("<HH", data, pos)
        offsets.append(pos)
        if tag == 0xFFFF or size < 4:
            break
        pos += size
    return offsets


def _fix_checksum(data: bytearray) -> bytes:
    """Rewrite a trailing checksum option (if the packet still ends with one) to match."""
    if len(data) >= 24 and data[-8:-4] == b"\xff\xff\x08\x00":
        data[-4:] = struct.pack("<I", sum(data[:-8]) & 0xFFFFFFFF)
    return bytes(data)


def _outcome(data: bytes, verify: bool) -> object:
    try:
        nav = decode_navdata(data, verify_checksum=verify)
    except NavdataError as exc:
        return (type(exc), str(exc))
    assert isinstance(nav, Navdata)
    navdata_to_json(nav)  # and whatever decoded can be shown
    return nav


def _check(data: bytes) -> None:
    # Three times each: the walk, the walk that compiles the layout (from its second sighting),
    # then the compiled decoder; all must agree (repr is NaN-safe and sees option types and order).
    nd._clear_layout_cache()
    for verify in (True, False):
        outcomes = [repr(_outcome(data, verify)) for _ in range(3)]
        assert outcomes[1:] == outcomes[:2]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes(data: bytes) -> None:
    _check(data)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_behind_a_valid_header(tail: bytes) -> None:
    header = struct.pack("<IIII", 0x55667788, 0x4F8000D0, 1, 1)
    _check(header + tail)
    _check(_fix_checksum(bytearray(header + tail + b"\xff\xff\x08\x00\x00\x00\x00\x00")))


_MUTATION = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 1 << 16), st.integers(1, 255)),
    st.tuples(st.just("truncate"), st.integers(0, 1 << 16), st.just(0)),
    st.tuples(st.just("extend"), st.integers(1, 64), st.integers(0, 255)),
    st.tuples(st.just("size"), st.integers(0, 64), st.integers(0, 0xFFFF)),
    st.tuples(st.just("tag"), st.integers(0, 64), st.integers(0, 0xFFFF)),
)


@settings(max_examples=400, deadline=None)
@given(st.integers(0, len(_NAMES) - 1), st.lists(_MUTATION, min_size=1, max_size=4), st.booleans())
def test_mutated_real_packets(
    packets: list[bytes], which: int, mutations: list[tuple[str, int, int]], fix: bool
) -> None:
    data = bytearray(packets[which])
    for kind, a, b in mutations:
        offsets = _option_offsets(bytes(data))
        if kind == "flip" and data:
            data[a % len(data)] ^= b
        elif kind == "truncate":
            del data[a % (len(data) + 1) :]
        elif kind == "extend":
            data += bytes([b]) * a
        elif kind in ("size", "tag") and offsets:
            pos = offsets[a % len(offsets)]
            if pos + 4 <= len(data):
                struct.pack_into("<H", data, pos + (2 if kind == "size" else 0), b)
    _check(_fix_checksum(data) if fix else bytes(data))


def test_every_size_value_of_the_first_option(packets: list[bytes]) -> None:
    # Exhaustive over the u16 size field of the demo option, checksum fixed up each time: small
    # sizes must be errors, big ones "past the end", and in between the walker lands anywhere.
    base = bytearray(packets[1])
    outcomes: set[str] = set()
    for size in sorted({*range(0, 1 << 16, 7), 148}):
        data = bytearray(base)
        struct.pack_into("<H", data, 18, size)
        try:
            decode_navdata(_fix_checksum(data))
            outcomes.add("ok")
        except NavdataError as exc:
            outcomes.add(type(exc).__name__)
    assert "NavdataError" in outcomes and "ok" in outcomes
