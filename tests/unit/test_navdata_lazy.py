"""The lazy option view of decoded navdata, and the fw 2.4.8 GPS splice the benchmark decodes."""

from __future__ import annotations

import importlib.util
import pickle
import struct
from dataclasses import fields
from pathlib import Path
from types import ModuleType

import pytest

import ardrone_proto.navdata as nd
from ardrone_proto.errors import ChecksumError, NavdataError
from ardrone_proto.navdata import Demo, Gps, NavdataOptions, decode_navdata, navdata_to_json

pytestmark = pytest.mark.timeout(300)

BENCH = Path(__file__).resolve().parents[2] / "bench" / "bench_navdata.py"


@pytest.fixture(scope="module")
def full(ardrone_vectors: Path) -> bytes:
    return (ardrone_vectors / "navdata_full_sdk20.bin").read_bytes()


@pytest.fixture(scope="module")
def demo_pkt(ardrone_vectors: Path) -> bytes:
    return (ardrone_vectors / "navdata_demo_flying.bin").read_bytes()


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_navdata_under_test", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _every_path(data: bytes | bytearray) -> list[nd.Navdata]:
    """The walk, the walk that compiles the layout, and the compiled checker."""
    nd._clear_layout_cache()
    return [decode_navdata(data) for _ in range(3)]


def test_options_are_built_only_when_read_and_then_cached(full: bytes) -> None:
    for nav in _every_path(full):
        options = nav.options
        assert isinstance(options, NavdataOptions)
        assert options.decoded() == ()
        assert len(options) == 28 and "demo" in options and "gps" not in options
        assert list(options)[:3] == ["demo", "time", "raw_measures"]  # wire order, nothing built
        assert options.decoded() == ()
        demo = nav.demo
        assert isinstance(demo, Demo) and options.decoded() == ("demo",)
        assert options["demo"] is demo and options.get("demo") is demo  # cached
        assert options.get("gps") is None and options.get("gps", 5) == 5
        with pytest.raises(KeyError):
            options["gps"]
        assert options.decoded() == ("demo",)


def test_every_path_builds_the_same_ordinary_objects(full: bytes, demo_pkt: bytes) -> None:
    for data in (full, demo_pkt):
        walked, compiling, compiled = _every_path(data)
        assert walked == compiling == compiled and repr(walked) == repr(compiled)
        for name in walked.options:
            a, b = walked.options[name], compiled.options[name]
            assert type(a) is type(b) and a == b and repr(a) == repr(b)
            # The generated decoders fill the instance as the dataclass __init__ would.
            assert list(vars(b)) == [f.name for f in fields(b)]  # type: ignore[arg-type]
            assert type(b)(**vars(b)) == b
        assert navdata_to_json(walked) == navdata_to_json(compiled)


def test_the_view_behaves_as_the_dict_it_replaces(full: bytes) -> None:
    nav = decode_navdata(full)
    eager = {name: nav.options[name] for name in nav.options}
    fresh = decode_navdata(full)
    assert fresh.options == eager and eager == fresh.options and fresh == nav
    assert dict(fresh.options.items()) == eager and list(fresh.options.values()) == list(eager.values())
    assert repr(decode_navdata(full).options) == repr(eager)
    clone = pickle.loads(pickle.dumps(decode_navdata(full)))
    assert type(clone.options) is dict and clone.options == eager and clone == nav


def test_a_mutated_buffer_does_not_change_what_was_decoded(full: bytes) -> None:
    for _ in range(3):  # each decoding path
        buffer = bytearray(full)
        nav = decode_navdata(buffer)
        buffer[16 + 4 : 16 + 8] = b"\xff\xff\xff\xff"  # the demo's ctrl_state, after the decode
        assert nav.demo is not None and nav.demo.flight_state == 2  # LANDED, as captured


def test_malformed_datagrams_still_fail_at_decode_time(full: bytes) -> None:
    """Nothing is deferred that can fail: framing and checksum errors raise before any read."""
    nd._clear_layout_cache()
    for _ in range(3):
        decode_navdata(full)  # compiles the capture's layout
    corrupt = bytearray(full)
    corrupt[16 + 148 + 4] ^= 0x01  # a payload byte of the time option
    with pytest.raises(ChecksumError):
        decode_navdata(corrupt)
    with pytest.raises(NavdataError, match=r"runs past the end|truncated"):
        decode_navdata(full[:1000])
    bad_size = bytearray(full)
    struct.pack_into("<H", bad_size, 16 + 2, 2)  # the demo option's size field
    with pytest.raises(NavdataError, match="invalid size"):
        decode_navdata(bad_size)
    # Without checksum verification a corrupt payload decodes (and reads) without raising.
    nav = decode_navdata(corrupt, verify_checksum=False)
    assert not nav.checksum_ok and all(nav.options[name] is not None for name in nav.options)


def test_the_spliced_2120_byte_packet_keeps_every_captured_byte_but_tag_27(
    full: bytes, bench: ModuleType
) -> None:
    spliced = bench.splice_gps_248(full)
    assert len(spliced) == 2120 == len(full) - 12 + 216
    cut = 1916 - 8 - 12  # tag 27 (12 bytes) sits right before the checksum option
    assert struct.unpack_from("<HH", full, cut) == (27, 12)
    assert spliced[:cut] == full[:cut]
    assert struct.unpack_from("<HH", spliced, cut) == (27, 216)
    nav, captured = decode_navdata(spliced), decode_navdata(full)
    assert nav.checksum_ok and list(nav.options)[-1] == "gps"
    assert {k: v for k, v in nav.options.items() if k != "gps"} == {
        k: v for k, v in captured.options.items() if k != "zimmu_3000"
    }
    block, gps = bench.gps_248_block()
    assert len(block) == 216 and nav.options["gps"] == gps and isinstance(gps, Gps)


def test_the_gps_block_follows_the_published_248_offsets(bench: ModuleType) -> None:
    """Offsets (option header included) of fw 2.4.8's navdata_gps_t, as listed in
    ../shared/reference/ardrone-protocol.md section 3.5 from Parrot's later navdata_common.h."""
    block, gps = bench.gps_248_block()
    d = struct.unpack_from("<d", block, 4)[0], struct.unpack_from("<d", block, 12)[0]
    assert d == (gps.latitude, gps.longitude)
    assert struct.unpack_from("<I", block, 36)[0] == gps.data_available
    assert struct.unpack_from("<d", block, 48)[0] == gps.lat0
    assert struct.unpack_from("<I", block, 80)[0] == gps.gps_state
    assert struct.unpack_from("<2d", block, 124) == (gps.vdop, gps.pdop)
    assert struct.unpack_from("<f", block, 140)[0] == gps.speed
    assert struct.unpack_from("<I", block, 144)[0] == gps.lastFrameTimestamp
    assert struct.unpack_from("<I", block, 168)[0] == gps.nbsat
    assert struct.unpack_from("<2B", block, 172) == gps.channels[0]
    assert struct.unpack_from("<I", block, 196)[0] == gps.is_gps_plugged
    assert struct.unpack_from("<I", block, 200)[0] == gps.ephemerisStatus
    assert struct.unpack_from("<I", block, 212)[0] == gps.firmwareStatus
    # And our codec's own Gps layout puts the same values at the same bytes.
    assert nd.encode_option(gps) == block
