"""Navdata codec: the real captures decode to the values their README lists, and back to the bytes."""

from __future__ import annotations

import json
import math
import re
import struct
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto import navdata as nd
from ardrone_proto.constants import ArdroneState, CtrlState, NavdataTag
from ardrone_proto.errors import ChecksumError, NavdataError
from ardrone_proto.navdata import (
    Demo,
    Gps,
    Magneto,
    Navdata,
    Pwm,
    RawOption,
    Time,
    VisionDetect,
    WindSpeed,
    Zimmu3000,
    checksum_of,
    decode_navdata,
    encode_bootstrap,
    encode_demo_packet,
    encode_navdata,
    encode_option,
    navdata_to_json,
)


def _read(vectors: Path, name: str) -> bytes:
    return (vectors / name).read_bytes()


@pytest.fixture(scope="module")
def full(ardrone_vectors: Path) -> bytes:
    return _read(ardrone_vectors, "navdata_full_sdk20.bin")


@pytest.fixture(scope="module")
def demo_pkt(ardrone_vectors: Path) -> bytes:
    return _read(ardrone_vectors, "navdata_demo_flying.bin")


@pytest.fixture(scope="module")
def boot(ardrone_vectors: Path) -> bytes:
    return _read(ardrone_vectors, "navdata_bootstrap.bin")


def _with_checksum(body: bytes) -> bytes:
    return body + struct.pack("<HHI", 0xFFFF, 8, sum(body) & 0xFFFFFFFF)


# --- the real vectors ------------------------------------------------------------------------


def test_full_sdk20_header_and_state(full: bytes) -> None:
    nav = decode_navdata(full)
    assert len(full) == 1916
    assert nav.header == 0x55667788
    assert int(nav.state) == 0x4F8000D0
    assert nav.sequence == 300711
    assert nav.vision_flag == 1
    s = ArdroneState
    assert not nav.has(s.FLY)
    for bit in (s.ALTITUDE, s.COMMAND, s.CAMERA, s.PIC_VERSION, s.ATCODEC_THREAD_ON, s.NAVDATA_THREAD_ON):
        assert nav.has(bit)
    for bit in (s.VIDEO_THREAD_ON, s.ACQ_THREAD_ON, s.COM_WATCHDOG):
        assert nav.has(bit)
    assert not nav.has(s.NAVDATA_DEMO) and not nav.has(s.NAVDATA_BOOTSTRAP) and not nav.has(s.EMERGENCY)
    expected_bits = s.ALTITUDE | s.COMMAND | s.CAMERA | s.PIC_VERSION | s.COM_WATCHDOG
    expected_bits |= s.ATCODEC_THREAD_ON | s.NAVDATA_THREAD_ON | s.VIDEO_THREAD_ON | s.ACQ_THREAD_ON
    assert nav.state == expected_bits
    assert nav.checksum == 36358 == checksum_of(full, 1908) == sum(full[:1908])
    assert nav.checksum_ok
    assert list(nav.options) == [NavdataTag(t).name.lower() for t in range(28)]
    assert nav.unknown_options == {} and nav.short_options == 0 and nav.trailing_bytes == 0


def test_full_sdk20_demo(full: bytes) -> None:
    demo = decode_navdata(full).demo
    assert demo is not None
    assert demo.ctrl_state == 0x00020000
    assert demo.flight_state == CtrlState.LANDED and demo.minor_state == 0
    assert demo.battery_percent == 50
    assert demo.theta_rad == pytest.approx(math.radians(2.974), rel=1e-12)
    assert demo.phi_rad == pytest.approx(math.radians(0.550), rel=1e-12)
    assert demo.psi_rad == pytest.approx(math.radians(1.933), rel=1e-12)
    assert demo.altitude_m == 0.0
    assert demo.vx_mps == pytest.approx(0.0585307739675045e-3, rel=1e-12)
    assert demo.vy_mps == pytest.approx(-0.8817979097366333e-3, rel=1e-12)
    assert demo.vz_mps == 0.0


def test_full_sdk20_options(full: bytes) -> None:
    nav = decode_navdata(full)
    time = nav.get(Time)
    assert time is not None and time.time == 0x2D4EF0B5
    assert (time.seconds, time.microseconds) == (362, 979125)
    raw = nav.options["raw_measures"]
    assert isinstance(raw, nd.RawMeasures)
    assert raw.raw_accs == (2040, 2036, 2528) and raw.raw_gyros == (-23, 15, 0)
    assert raw.vbat_raw == 11686 and raw.us_association_echo == 3758 and raw.us_courbe_temps == 21423
    assert raw.us_courbe_ref == 120 and raw.flag_echo_ini == 1 and raw.nb_echo == 1
    assert raw.sum_echo == 3539193 and raw.alt_temp_raw == 243
    phys = nav.options["phys_measures"]
    assert isinstance(phys, nd.PhysMeasures)
    assert phys.accs_temp == 45.309303283691406 and phys.gyro_temp == 55738
    assert phys.phys_accs == (80.2970962524414, -33.318603515625, -942.5283203125)
    alt = nav.get(nd.Altitude)
    assert alt is not None and alt.altitude_vision == 243 and alt.altitude_raw == 243
    pressure = nav.get(nd.PressureRaw)
    assert pressure is not None
    assert (pressure.up, pressure.ut, pressure.Temperature_meas, pressure.Pression_meas) == (
        39148,
        32556,
        435,
        101586,
    )
    mag = nav.get(Magneto)
    assert mag is not None and (mag.mx, mag.my, mag.mz) == (30, -56, 80)
    assert mag.heading_fusion_unwrapped == 1.933355689048767 and mag.magneto_calibration_ok == 1
    kalman = nav.get(nd.KalmanPressure)
    assert kalman is not None and kalman.offset_pressure == 101580 and kalman.bool_effet_sol == 1
    assert isinstance(nav.options["zimmu_3000"], Zimmu3000) and "gps" not in nav.options


def test_demo_flying(demo_pkt: bytes) -> None:
    nav = decode_navdata(demo_pkt)
    assert len(demo_pkt) == 500
    assert int(nav.state) == 0x0F8004F5 and nav.sequence == 6069 and nav.vision_flag == 1
    s = ArdroneState
    assert (
        nav.has(s.FLY) and nav.has(s.USER_FEEDBACK_START) and nav.has(s.COMMAND) and nav.has(s.NAVDATA_DEMO)
    )
    assert list(nav.options) == ["demo", "vision_detect"]
    demo = nav.demo
    assert demo is not None
    assert demo.ctrl_state == 0x00030000 and demo.flight_state == CtrlState.FLYING and demo.minor_state == 0
    assert demo.battery_percent == 76
    assert demo.theta_rad == pytest.approx(math.radians(-0.092), rel=1e-12)
    assert demo.phi_rad == pytest.approx(math.radians(-0.440), rel=1e-12)
    assert demo.psi_rad == pytest.approx(math.radians(14.668), rel=1e-12)
    assert demo.altitude_m == pytest.approx(0.534, rel=1e-15)
    # vx/vy are float32 on the wire; the README quotes them to two decimals.
    assert demo.vx_mps * 1000 == pytest.approx(268.48, abs=5e-3)
    assert demo.vy_mps * 1000 == pytest.approx(-195.25, abs=5e-3)
    assert demo.vz_mps == 0.0
    assert demo.detection_camera_type == 3
    detect = nav.get(VisionDetect)
    assert detect is not None and detect.nb_detected == 0
    assert nav.checksum == 9187 and nav.checksum_ok


def test_bootstrap(boot: bytes) -> None:
    nav = decode_navdata(boot)
    assert int(nav.state) == 0x4F800C10 and nav.sequence == 1
    assert nav.has(ArdroneState.NAVDATA_BOOTSTRAP) and nav.has(ArdroneState.NAVDATA_DEMO)
    assert nav.has(ArdroneState.COM_WATCHDOG)
    assert nav.options == {} and nav.unknown_options == {} and nav.checksum == 678 and nav.demo is None


def test_vectors_reencode_to_the_same_bytes(full: bytes, demo_pkt: bytes, boot: bytes) -> None:
    for data in (full, demo_pkt, boot):
        nav = decode_navdata(data)
        again = encode_navdata(nav.state, nav.sequence, list(nav.options.values()), nav.vision_flag)  # type: ignore[arg-type]
        assert again == data
        assert decode_navdata(again) == nav


def test_emulator_encoders_reproduce_the_captures(demo_pkt: bytes, boot: bytes) -> None:
    nav = decode_navdata(demo_pkt)
    assert nav.demo is not None
    assert encode_demo_packet(nav.state, nav.sequence, nav.demo) == demo_pkt
    assert encode_bootstrap(0x4F800C10, 1) == boot
    assert len(encode_bootstrap(0, 7)) == 24


def test_demo_from_si_defaults_like_a_real_drone() -> None:
    demo = Demo.from_si(CtrlState.HOVERING, 0, 61, 0.1, -0.2, 3.0, 1.25, 0.5, -0.25, 0.125)
    assert demo.detection_camera_type == 3 and demo.ctrl_state == 4 << 16
    packet = encode_demo_packet(0x0F8004F5, 42, demo)
    assert len(packet) == 500
    back = decode_navdata(packet)
    assert back.sequence == 42 and back.demo is not None
    got = back.demo
    assert (got.flight_state, got.minor_state, got.battery_percent) == (4, 0, 61)
    assert got.altitude_m == 1.25 and got.vx_mps == 0.5 and got.vy_mps == -0.25 and got.vz_mps == 0.125
    for name, value in (("theta_rad", 0.1), ("phi_rad", -0.2), ("psi_rad", 3.0)):
        assert getattr(got, name) == pytest.approx(value, rel=1e-6)  # float32 milli-degrees


def test_demo_rejects_values_the_wire_cannot_carry() -> None:
    with pytest.raises(ValueError, match="flight_state"):
        Demo(flight_state=1 << 16)
    with pytest.raises(ValueError, match="altitude_m"):
        Demo(flight_state=2, altitude_m=float("nan"))
    with pytest.raises(ValueError, match="drone_camera_rot"):
        Demo(flight_state=2, drone_camera_rot=(1.0,))
    with pytest.raises(ValueError):
        encode_option(Time(seconds=2048))
    with pytest.raises(ValueError):
        encode_option(Pwm(motor1=256))
    with pytest.raises(ValueError):
        encode_option(VisionDetect(type=(1, 2)))


# --- header, checksum and the option walker --------------------------------------------------


def test_differential_magic_is_accepted_and_others_are_not(boot: bytes) -> None:
    variant = _with_checksum(struct.pack("<I", 0x55667789) + boot[4:16])
    assert decode_navdata(variant).header == 0x55667789
    with pytest.raises(NavdataError, match="magic"):
        decode_navdata(_with_checksum(struct.pack("<I", 0x55667790) + boot[4:16]))


def test_every_changed_byte_is_a_checksum_error(full: bytes) -> None:
    for i in range(16, 1908):
        data = bytearray(full)
        data[i] ^= 0x01  # one bit: sizes stay walkable in most places, the sum always changes
        try:
            decode_navdata(data)
        except ChecksumError:
            continue
        except NavdataError:
            continue  # a size byte changed so much that the walker failed first: also reported
        pytest.fail(f"changing byte {i} was not reported")


def test_checksum_error_is_a_navdata_error_and_can_be_ignored(full: bytes) -> None:
    data = bytearray(full)
    data[100] ^= 0xFF
    with pytest.raises(ChecksumError) as info:
        decode_navdata(data)
    assert isinstance(info.value, NavdataError) and isinstance(info.value, ValueError)
    nav = decode_navdata(data, verify_checksum=False)
    assert not nav.checksum_ok and nav.checksum == 36358


def test_every_truncation_is_an_error(full: bytes) -> None:
    for n in range(len(full)):
        with pytest.raises(NavdataError):
            decode_navdata(full[:n])


def test_bad_sizes_are_errors(boot: bytes) -> None:
    header = boot[:16]
    for size in (0, 1, 2, 3):
        with pytest.raises(NavdataError, match="invalid size"):
            decode_navdata(_with_checksum(header + struct.pack("<HH", 5, size)))
    with pytest.raises(NavdataError, match="past the end"):
        decode_navdata(header + struct.pack("<HH", 5, 400) + b"\x00" * 8)
    with pytest.raises(NavdataError, match="checksum option"):
        decode_navdata(header + struct.pack("<HHII", 0xFFFF, 12, 0, 0))
    with pytest.raises(NavdataError, match="over"):
        decode_navdata(b"\x00" * (nd.MAX_NAVDATA_BYTES + 1))
    with pytest.raises(NavdataError, match="shorter"):
        decode_navdata(header[:15])


def test_option_less_and_checksum_less_packets(boot: bytes) -> None:
    assert decode_navdata(boot).options == {}
    with pytest.raises(ChecksumError, match="no checksum"):
        decode_navdata(boot[:16])
    nav = decode_navdata(boot[:16], verify_checksum=False)
    assert nav.checksum is None and not nav.checksum_ok


def test_bytes_after_the_checksum_are_counted_not_summed(boot: bytes) -> None:
    nav = decode_navdata(boot + b"\x01\x02\x03")
    assert nav.checksum_ok and nav.trailing_bytes == 3


def _grown(option: object, extra: bytes) -> bytes:
    encoded = encode_option(option)  # type: ignore[arg-type]
    tag, size = struct.unpack_from("<HH", encoded)
    return struct.pack("<HH", tag, size + len(extra)) + encoded[4:] + extra


@pytest.mark.parametrize(
    ("option", "grown_size"),
    [
        (Pwm(motor1=10, motor4=200, current_motor2=1500, altitude_der=-2.5), 92),
        (Magneto(mx=30, my=-56, heading_fusion_unwrapped=1.5, error_var=7.0), 83),
        (WindSpeed(wind_speed=3.5, magneto_debug3=-1.0), 64),
        (Gps(latitude=48.5, longitude=-1.25, nbsat=9, channels=((1, 40),) * 12, firmwareStatus=3), 480),
        (Zimmu3000(vzimmuLSB=-7, vzfind=0.5), 40),
    ],
)
def test_grown_options_decode_their_known_prefix(option: Any, grown_size: int) -> None:
    known = len(encode_option(option))
    body = struct.pack("<IIII", 0x55667788, 0, 5, 1) + _grown(
        option, bytes(i % 251 for i in range(grown_size - known))
    )
    body += encode_option(Time(seconds=1, microseconds=2))  # the walker must go on after the growth
    nav = decode_navdata(_with_checksum(body))
    assert nav.get(type(option)) == option
    assert nav.get(Time) == Time(seconds=1, microseconds=2)
    assert nav.unknown_options == {} and nav.short_options == 0


def test_tag_27_is_zimmu_or_gps_by_size() -> None:
    zimmu = decode_navdata(encode_navdata(0, 1, [Zimmu3000(vzimmuLSB=3)]))
    gps = decode_navdata(encode_navdata(0, 1, [Gps(elevation=12.5)]))
    assert list(zimmu.options) == ["zimmu_3000"] and list(gps.options) == ["gps"]
    assert len(encode_option(Gps())) == 216
    gps_json = navdata_to_json(gps)["options"]["gps"]  # type: ignore[index]
    assert set(gps_json) == {f.name for f in fields(Gps)}
    assert gps_json["elevation"] == 12.5 and gps_json["channels"] == [[0, 0]] * 12


def test_unknown_and_short_options_are_kept_raw() -> None:
    packet = encode_navdata(
        0,
        9,
        [RawOption(43150, b"\xde\xad"), RawOption(int(NavdataTag.PWM), b"\x01\x02\x03"), Time(seconds=5)],
    )
    nav = decode_navdata(packet)
    assert nav.unknown_options == {43150: b"\xde\xad", 9: b"\x01\x02\x03"}
    assert nav.short_options == 1 and nav.get(Pwm) is None and nav.get(Time) == Time(seconds=5)
    out = navdata_to_json(nav)
    assert out["unknown_options"] == {"43150": "dead", "9": "010203"} and out["short_options"] == 1


def test_fw248_tags_28_and_29() -> None:
    packet = encode_navdata(0, 1, [nd.CameraSettings(temperature=-12), nd.Host(host_flag=1, host_gaz=0.5)])
    nav = decode_navdata(packet)
    assert list(nav.options) == ["camera_settings", "host"]
    assert nav.get(nd.Host) == nd.Host(host_flag=1, host_gaz=0.5)


# --- JSON view -------------------------------------------------------------------------------


def test_json_view_of_the_demo_packet(demo_pkt: bytes) -> None:
    out = navdata_to_json(decode_navdata(demo_pkt))
    text = json.dumps(out, allow_nan=False)
    back = json.loads(text)
    assert back["header"] == 0x55667788 and back["state"] == 0x0F8004F5 and back["sequence"] == 6069
    assert back["vision_flag"] == 1 and back["checksum_ok"] is True
    demo = back["options"]["demo"]
    assert demo["ctrl_state"] == 0x30000 and demo["flight_state"] == 3 and demo["battery_percent"] == 76
    assert (
        demo["theta"] == -92.0
        and demo["phi"] == -440.0
        and demo["psi"] == 14668.0
        and demo["altitude"] == 534
    )
    assert demo["altitude_m"] == 0.534 and demo["vx_mps"] == pytest.approx(0.26848, abs=1e-5)
    for key in ("theta_rad", "phi_rad", "psi_rad", "vy_mps", "vz_mps", "drone_camera_rot"):
        assert key in demo
    assert back["options"]["vision_detect"]["rotation"] == [[0.0] * 9] * 4


def test_json_view_of_the_full_packet_uses_sdk_names(full: bytes) -> None:
    out = navdata_to_json(decode_navdata(full))
    options = out["options"]
    assert isinstance(options, dict)
    assert options["time"] == {"time": 0x2D4EF0B5, "seconds": 362, "microseconds": 979125}
    assert options["raw_measures"]["raw_accs"] == [2040, 2036, 2528]
    assert options["magneto"]["magneto_calibration_ok"] == 1
    points = options["trackers_send"]["point"]
    assert len(points) == 30 and all(isinstance(p, list) and len(p) == 2 for p in points)
    assert set(options) == {NavdataTag(t).name.lower() for t in range(28)}
    json.dumps(out, allow_nan=False)


def test_json_nulls_non_finite_floats() -> None:
    nan_wind = WindSpeed(wind_speed=float("nan"), wind_angle=float("inf"))
    out = navdata_to_json(decode_navdata(encode_navdata(0, 1, [nan_wind])))
    wind = out["options"]["wind_speed"]  # type: ignore[index]
    assert wind["wind_speed"] is None and wind["wind_angle"] is None
    json.dumps(out, allow_nan=False)


def test_navdata_helpers() -> None:
    nav = Navdata(header=0x55667788, state=ArdroneState.FLY | ArdroneState.VIDEO, sequence=1, vision_flag=0)
    assert nav.has(ArdroneState.FLY) and nav.has(ArdroneState.FLY | ArdroneState.VIDEO)
    assert not nav.has(ArdroneState.FLY | ArdroneState.EMERGENCY)
    assert nd.option_name(Gps()) == "gps" and nd.option_name(Demo(flight_state=2)) == "demo"
    with pytest.raises(TypeError):
        encode_option(object())  # type: ignore[arg-type]


# --- property tests: decode(encode(x)) == x ----------------------------------------------------

_F32 = st.floats(width=32, allow_nan=False)
_INT = {
    "B": st.integers(0, 0xFF),
    "H": st.integers(0, 0xFFFF),
    "h": st.integers(-0x8000, 0x7FFF),
    "I": st.integers(0, 0xFFFFFFFF),
    "i": st.integers(-0x80000000, 0x7FFFFFFF),
}


def _value_strategy(code: str) -> st.SearchStrategy[Any]:
    kind, dims = code[-1], code[:-1]
    scalar: st.SearchStrategy[Any]
    if kind == "f":
        scalar = _F32
    elif kind == "d":
        scalar = st.floats(allow_nan=False)
    else:
        scalar = _INT[kind]
    if not dims:
        return scalar
    if "x" in dims:
        outer, inner = (int(d) for d in dims.split("x"))
        row = st.tuples(*[scalar] * inner)
        return st.tuples(*[row] * outer)
    return st.tuples(*[scalar] * int(dims))


def _option_strategy(layout: Any) -> st.SearchStrategy[Any]:
    codes = dict(item.split(":") for item in layout_spec(layout))
    return st.builds(layout.cls, **{name: _value_strategy(codes[name]) for name in layout.names})


def layout_spec(layout: Any) -> list[str]:
    # Rebuild "name:code" items from the layout's plan and struct format (the test's own reading).
    fmt = layout.struct.format.lstrip("<")
    items = []
    tokens = re.findall(r"(\d*)([a-zA-Z])", fmt)
    for (name, _start, outer, inner), (count, kind) in zip(layout.plan, tokens, strict=True):
        if outer == 0:
            assert count in ("", "1")
            items.append(f"{name}:{kind}")
        elif inner == 0:
            assert int(count) == outer
            items.append(f"{name}:{outer}{kind}")
        else:
            assert int(count) == outer * inner
            items.append(f"{name}:{outer}x{inner}{kind}")
    return items


_ANY_OPTION = st.one_of(*[_option_strategy(layout) for layout in nd._LAYOUT_LIST])
_TIME = st.builds(Time, seconds=st.integers(0, 2047), microseconds=st.integers(0, (1 << 21) - 1))
_DEMO_WIRE = st.tuples(
    st.integers(0, 0xFFFFFFFF), st.integers(0, 0xFFFFFFFF), *[_F32] * 3, _INT["i"], *[_F32] * 3,
    _INT["I"], *[_F32] * 12, _INT["I"], _INT["I"], *[_F32] * 12,
)  # fmt: skip


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(_ANY_OPTION, _TIME), max_size=6), _INT["I"], _INT["I"])
def test_decode_encode_roundtrip_of_every_option(options: list[Any], state: int, seq: int) -> None:
    packet = encode_navdata(state, seq, options)
    nav = decode_navdata(packet)
    assert int(nav.state) == state and nav.sequence == seq and nav.checksum_ok
    by_name = {nd.option_name(o): o for o in options}  # a repeated tag: the last one wins
    assert dict(nav.options) == by_name
    json.dumps(navdata_to_json(nav), allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(_DEMO_WIRE)
def test_demo_roundtrip_through_si_units(wire: tuple[Any, ...]) -> None:
    packet = _with_checksum(
        struct.pack("<IIII", 0x55667788, 0, 1, 1)
        + struct.pack("<HH", 0, 148)
        + struct.pack("<IIfffifffI9f3fII9f3f", *wire)
    )
    nav = decode_navdata(packet)
    assert nav.demo is not None
    assert encode_navdata(nav.state, nav.sequence, [nav.demo], nav.vision_flag) == packet
    assert decode_navdata(encode_demo_packet(0, 1, nav.demo)).demo == nav.demo
    assert replace(nav.demo) == nav.demo  # a decoded Demo is also a valid constructed one


# --- the checksum and the per-layout decoders ----------------------------------------------------


def test_checksum_is_the_exact_byte_sum_beyond_adler32s_modulus() -> None:
    # adler32's low half is a sum modulo 65521: the chunked method must not wrap. 3000 bytes of
    # 0xFF sum to 765000 = 11 * 65521 + 44269; the packet's checksum option must carry that.
    packet = encode_navdata(0, 1, [RawOption(4000, b"\xff" * 3000)])
    body_sum = sum(packet[:-8])
    assert body_sum > 11 * 65521
    assert checksum_of(packet, len(packet) - 8) == body_sum
    assert struct.unpack_from("<I", packet, len(packet) - 4)[0] == body_sum
    nd._clear_layout_cache()
    for _ in range(3):  # the walk, the walk that compiles the layout, the compiled decoder
        nav = decode_navdata(packet)
        assert nav.checksum == body_sum and nav.checksum_ok
    assert len(packet) in nd._FAST_BY_LENGTH


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=3000), st.integers(0, 3000))
def test_checksum_of_matches_sum(data: bytes, end: int) -> None:
    end = min(end, len(data))
    assert checksum_of(data, end) == sum(data[:end])
    assert checksum_of(bytearray(data)) == checksum_of(memoryview(data)) == sum(data)


def _decode_thrice(data: bytes | bytearray, verify: bool = True) -> list[object]:
    """What the walk, the compiling walk and the compiled decoder make of ``data``."""
    nd._clear_layout_cache()
    out: list[object] = []
    for _ in range(3):
        try:
            out.append(decode_navdata(data, verify_checksum=verify))
        except NavdataError as exc:
            out.append((type(exc), str(exc)))
    return out


def _same(results: list[object]) -> None:
    first = results[0]
    for other in results[1:]:
        assert type(other) is type(first)
        assert repr(other) == repr(first)  # NaN-safe, and sees dict order and option types
        if isinstance(first, Navdata):
            assert isinstance(other, Navdata)
            for name, option in first.options.items():
                again = other.options[name]
                assert type(again) is type(option)
                assert list(vars(again)) == [f.name for f in fields(again)]  # type: ignore[arg-type]
            assert list(vars(other)) == [f.name for f in fields(Navdata)]


def test_compiled_decoders_agree_with_the_walk_on_the_captures(
    full: bytes, demo_pkt: bytes, boot: bytes
) -> None:
    for data in (full, demo_pkt, boot, boot + b"\x01\x02"):
        results = _decode_thrice(data)
        assert len(data) in nd._FAST_BY_LENGTH
        _same(results)
        assert results[0] == decode_navdata(data)


def test_compiled_decoder_still_checks_magic_and_checksum(demo_pkt: bytes) -> None:
    _decode_thrice(demo_pkt)
    assert len(demo_pkt) in nd._FAST_BY_LENGTH
    bad_sum = bytearray(demo_pkt)
    bad_sum[100] ^= 0x40
    with pytest.raises(ChecksumError, match="mismatch"):
        decode_navdata(bad_sum)
    nav = decode_navdata(bad_sum, verify_checksum=False)
    assert not nav.checksum_ok and nav.checksum == 9187
    bad_magic = bytearray(demo_pkt)
    bad_magic[0] ^= 0x10  # (0x01 would make the valid differential magic)
    with pytest.raises(NavdataError, match="magic"):
        decode_navdata(bad_magic)
    # Same length, other layout (vision_detect's tag rewritten to an unknown one): the walk decides.
    other = bytearray(demo_pkt)
    struct.pack_into("<H", other, 16 + 148, 5000)
    other[-4:] = struct.pack("<I", sum(other[:-8]))
    nav = decode_navdata(other)
    assert nav.options == {"demo": decode_navdata(demo_pkt).options["demo"]}
    assert nav.unknown_options == {5000: bytes(other[16 + 148 + 4 : 16 + 148 + 328])}
    assert nav.short_options == 0
    assert decode_navdata(demo_pkt).options["vision_detect"] == VisionDetect()


def test_a_decoded_option_is_an_ordinary_instance(full: bytes) -> None:
    import copy
    import pickle

    _decode_thrice(full)
    nav = decode_navdata(full)  # compiled
    for option in nav.options.values():
        rebuilt = type(option)(**{f.name: getattr(option, f.name) for f in fields(option)})  # type: ignore[arg-type]
        assert option == rebuilt and hash(option) == hash(rebuilt) and repr(option) == repr(rebuilt)
        assert pickle.loads(pickle.dumps(option)) == option and copy.copy(option) == option
        assert replace(option) == option  # type: ignore[type-var]
        with pytest.raises(AttributeError):
            option.x = 1  # type: ignore[attr-defined]
    assert pickle.loads(pickle.dumps(nav)) == nav


def test_layout_cache_is_bounded() -> None:
    nd._clear_layout_cache()
    for i in range(nd._MAX_COMPILED_LAYOUTS + 5):
        packet = encode_navdata(0, 1, [RawOption(100 + i, bytes(i))])
        decode_navdata(packet)
        assert decode_navdata(packet).unknown_options == {100 + i: bytes(i)}
        assert decode_navdata(packet).unknown_options == {100 + i: bytes(i)}
    assert len(nd._FAST_BY_LAYOUT) <= nd._MAX_COMPILED_LAYOUTS
    assert len(nd._FAST_BY_LENGTH) <= nd._MAX_COMPILED_LAYOUTS
    for i in range(nd._MAX_SEEN_LAYOUTS + 5):
        decode_navdata(encode_navdata(0, 1, [RawOption(200, bytes(i))]))
    assert len(nd._SEEN_LAYOUTS) <= nd._MAX_SEEN_LAYOUTS


_RAW = st.builds(RawOption, st.integers(30, 0xFFFE), st.binary(max_size=40))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(_ANY_OPTION, _TIME, _RAW), max_size=6), st.binary(max_size=6), st.booleans())
def test_compiled_decoders_agree_with_the_walk(options: list[Any], trailing: bytes, corrupt: bool) -> None:
    packet = bytearray(encode_navdata(0x4F8000D0, 7, options) + trailing)
    if corrupt:
        packet[16 if len(packet) == 24 + len(trailing) else 20] ^= 0x01
    for verify in (True, False):
        _same(_decode_thrice(packet, verify))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from([o for o in (Pwm(motor1=3), Magneto(mx=2), WindSpeed(state_x1=1.5),
                                            Gps(nbsat=4), Zimmu3000(vzfind=2.0), Time(seconds=3))]),
                min_size=1, max_size=5),
       st.lists(st.integers(0, 24), min_size=5, max_size=5))  # fmt: skip
def test_compiled_decoders_agree_on_grown_and_short_options(options: list[Any], growth: list[int]) -> None:
    body = struct.pack("<IIII", 0x55667788, 0, 5, 1)
    for option, extra in zip(options, growth, strict=False):
        encoded = encode_option(option)
        if extra % 3 == 0 and len(encoded) > 8:  # cut short: kept raw
            body += struct.pack("<HH", encoded[0], len(encoded) - 4) + encoded[4:-4]
        else:
            body += _grown(option, bytes(range(extra)))
    _same(_decode_thrice(_with_checksum(body)))
