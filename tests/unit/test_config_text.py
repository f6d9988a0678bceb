"""Configuration text (TCP 5559 dump, typed keys, CTRL 6 custom list)."""

from __future__ import annotations

import contextlib
import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto.config import (
    CONFIG_KEYS,
    ConfigDumpReader,
    CustomConfigEntry,
    CustomConfigList,
    default_config,
    format_config_dump,
    format_custom_config_list,
    format_value,
    parse_config_dump,
    parse_custom_config_list,
    parse_value,
)
from ardrone_proto.errors import ConfigTextError

# Lines as section 4 of the reference quotes them from a real dump.
REAL_LINES = (
    b"general:com_watchdog = 2\n"
    b"general:navdata_options = 65537\n"
    b"video:video_codec = 64\n"
    b"control:euler_angle_max = 1.5000001e-01\n"
    b"general:navdata_demo = TRUE\n"
    b"control:accs_offset = { -2.2353198e+03 1.9247540e+03 2.0844270e+03 }\n"
)


def test_parse_real_dump_lines() -> None:
    d = parse_config_dump(REAL_LINES + b"\x00")
    assert d["general:com_watchdog"] == "2"
    assert d["control:euler_angle_max"] == "1.5000001e-01"
    assert parse_value("control:euler_angle_max", d["control:euler_angle_max"]) == pytest.approx(0.15)
    assert parse_value("general:navdata_options", d["general:navdata_options"]) == 65537
    assert parse_value("general:navdata_demo", d["general:navdata_demo"]) is True
    assert parse_value("control:accs_offset", d["control:accs_offset"]) == (-2235.3198, 1924.754, 2084.427)


def test_write_as_the_real_dump_does() -> None:
    assert format_value("control:euler_angle_max", 0.15) == "1.5000001e-01"
    assert format_value("general:navdata_options", 65537) == "65537"
    assert format_value("general:navdata_demo", True) == "TRUE"
    assert format_value("general:navdata_demo", False) == "FALSE"
    assert (
        format_value("control:accs_offset", (-2235.3198, 1924.754, 2084.427))
        == "{ -2.2353198e+03 1.9247540e+03 2.0844270e+03 }"
    )
    assert format_config_dump({"general:com_watchdog": 2, "control:euler_angle_max": 0.15}) == (
        b"general:com_watchdog = 2\ncontrol:euler_angle_max = 1.5000001e-01\n\x00"
    )


def test_dump_format_is_byte_exact_for_real_lines() -> None:
    d = parse_config_dump(REAL_LINES + b"\x00")
    typed = {k: parse_value(k, v) for k, v in d.items()}
    assert format_config_dump(typed) == REAL_LINES + b"\x00"


def test_values_as_clients_send_them() -> None:
    assert parse_value("control:euler_angle_max", "0.25") == 0.25
    assert parse_value("control:control_yaw", "2.05") == 2.05
    assert parse_value("control:control_vz_max", "700") == 700.0
    assert parse_value("control:outdoor", "FALSE") is False
    assert parse_value("control:outdoor", "true") is True
    assert parse_value("video:video_codec", "0x81") == 0x81
    assert parse_value("video:video_codec", "131") == 131
    assert parse_value("control:flight_anim", "16,15") == "16,15"
    # string values already in text are normalised to the dump's spelling
    assert format_value("control:euler_angle_max", "0.25") == "2.5000000e-01"
    assert format_value("general:navdata_demo", "true") == "TRUE"


@pytest.mark.parametrize(
    ("key", "text"),
    [
        ("general:navdata_demo", "YES"),
        ("general:navdata_demo", "1"),
        ("general:navdata_options", "12.5"),
        ("general:navdata_options", "1_000"),
        ("control:euler_angle_max", "nan"),
        ("control:euler_angle_max", "inf"),
        ("control:euler_angle_max", "1e999"),
        ("control:euler_angle_max", "abc"),
        ("control:accs_offset", "{ }"),
        ("control:accs_offset", "{ 1 x 3 }"),
    ],
)
def test_bad_values_rejected(key: str, text: str) -> None:
    with pytest.raises(ConfigTextError) as info:
        parse_value(key, text)
    assert key in str(info.value)


def test_format_rejects_wrong_types() -> None:
    with pytest.raises(ConfigTextError):
        format_value("general:navdata_demo", 1)
    with pytest.raises(ConfigTextError):
        format_value("general:navdata_options", True)
    with pytest.raises(ConfigTextError):
        format_value("control:euler_angle_max", math.nan)
    with pytest.raises(ConfigTextError):
        format_value("general:ardrone_name", 3)


def test_unknown_keys_pass_through() -> None:
    assert parse_value("general:gps_soft", "1.2") == "1.2"
    assert format_value("general:gps_soft", "1.2") == "1.2"
    assert format_value("x:n", 3) == "3"
    assert format_value("x:f", 0.5) == "5.0000000e-01"
    assert format_value("x:b", True) == "TRUE"


def test_tolerant_dump_parsing() -> None:
    data = b"a:b=1\r\nc:d =  two words \r\n\r\ne:f= x = y\rg:h =\n\x00trailing garbage"
    assert parse_config_dump(data) == {"a:b": "1", "c:d": "two words", "e:f": "x = y", "g:h": ""}
    # no NUL at all: everything is read
    assert parse_config_dump(b"a:b = 1") == {"a:b": "1"}
    # a vector wrapped over lines (AR.Drone 1 accs_gains)
    wrapped = b"control:accs_gains = { 1 0 0\n 0 1 0\n 0 0 1 }\nx:y = 2\n\x00"
    d = parse_config_dump(wrapped)
    assert d["x:y"] == "2"
    assert parse_value("x:y", d["x:y"]) == "2"
    assert d["control:accs_gains"] == "{ 1 0 0 0 1 0 0 0 1 }"
    # a repeated key: the later one wins (multiconfig repeats the custom section)
    assert parse_config_dump(b"custom:session_id = 0\ncustom:session_id = 1\n\x00") == {
        "custom:session_id": "1"
    }


@pytest.mark.parametrize("data", [b"no equals sign\n\x00", b" = value\n\x00", b"control:v = { 1 2\n\x00"])
def test_bad_dump_lines(data: bytes) -> None:
    with pytest.raises(ConfigTextError):
        parse_config_dump(data)


def test_format_rejects_line_breaking_text() -> None:
    with pytest.raises(ConfigTextError):
        format_config_dump({"general:ardrone_name": "a\nb"})
    with pytest.raises(ConfigTextError):
        format_config_dump({"a=b": "1"})
    with pytest.raises(ConfigTextError):
        format_config_dump([("a:b\x00", "1")])


def test_registry_covers_section_6() -> None:
    expected = {
        "general:navdata_demo": ("bool", False, "common", True),
        "general:navdata_options": ("int", 65537, "appli", True),
        "general:com_watchdog": ("int", 2, "common", True),
        "general:vbat_min": ("int", 9000, "common", False),
        "control:euler_angle_max": ("float", 0.2094, "user", True),
        "control:control_vz_max": ("float", 700.0, "user", True),
        "control:control_yaw": ("float", 1.745, "user", True),
        "control:outdoor_euler_angle_max": ("float", 0.349, "user", True),
        "control:altitude_max": ("int", 3000, "common", True),
        "control:outdoor": ("bool", False, "common", True),
        "control:flight_anim": ("str", "0,0", "common", True),
        "control:flying_mode": ("int", 0, "session", True),
        "video:video_codec": ("int", 0x81, "session", False),
        "video:codec_fps": ("int", 30, "session", False),
        "video:bitrate": ("int", 1000, "appli", False),
        "video:max_bitrate": ("int", 1000, "session", False),
        "video:bitrate_ctrl_mode": ("int", 0, "appli", False),
        "video:bitrate_storage": ("int", 4000, "appli", False),
        "video:video_slices": ("int", 0, "session", False),
        "video:video_live_socket": ("int", 0, "session", False),
        "video:video_channel": ("int", 0, "session", True),
        "leds:leds_anim": ("str", "0,0,0", "common", True),
        "detect:detect_type": ("int", 3, "session", True),
        "pic:ultrasound_freq": ("int", 8, "common", True),
        "userbox:userbox_cmd": ("str", "0", "session", True),
        "gps:latitude": ("float", 500.0, "session", True),
        "custom:session_id": ("str", "00000000", "session", True),
    }
    for key, (type_, default, category, writable) in expected.items():
        spec = CONFIG_KEYS[key]
        assert (spec.type, spec.default, spec.category, spec.writable_in_default) == (
            type_,
            default,
            category,
            writable,
        ), key
    assert CONFIG_KEYS["control:euler_angle_max"].unit == "rad"
    assert CONFIG_KEYS["control:control_vz_max"].unit == "mm/s"
    assert CONFIG_KEYS["control:altitude_max"].unit == "mm"
    # custom-only keys are still writable once a custom config is active; read-only ones never
    assert CONFIG_KEYS["video:video_codec"].writable_in_custom
    assert not CONFIG_KEYS["general:num_version_soft"].writable_in_custom
    assert not CONFIG_KEYS["control:accs_offset"].writable_in_custom


def test_default_dump_round_trips_through_the_registry() -> None:
    defaults = default_config()
    assert list(defaults) == list(CONFIG_KEYS)
    dump = format_config_dump(defaults)
    assert dump.endswith(b"\n\x00") and dump.count(b"\x00") == 1
    parsed = parse_config_dump(dump)
    assert list(parsed) == list(CONFIG_KEYS)
    for key, text in parsed.items():
        value = parse_value(key, text)
        spec = CONFIG_KEYS[key]
        if spec.type == "float":
            assert value == pytest.approx(spec.default, rel=1e-6)
        elif spec.type == "vector":
            assert value == pytest.approx(spec.default)
        else:
            assert value == spec.default
        assert format_value(key, value) == text


# --- ConfigDumpReader --------------------------------------------------------------------------


def _chunks(data: bytes, sizes: list[int]) -> list[bytes]:
    out, i, k = [], 0, 0
    while i < len(data):
        n = sizes[k % len(sizes)]
        out.append(data[i : i + n])
        i += n
        k += 1
    return out


@pytest.mark.parametrize("sizes", [[1], [7], [4096], [3, 1000, 1, 50]])
def test_reader_any_chunk_size(sizes: list[int]) -> None:
    dump = format_config_dump(default_config())
    reader = ConfigDumpReader()
    results = [r for c in _chunks(dump, sizes) if (r := reader.feed(c)) is not None]
    assert results == [parse_config_dump(dump)]
    assert reader.pending == 0


def test_reader_random_chunks_and_two_dumps_back_to_back() -> None:
    rng = random.Random(5559)
    one = format_config_dump({"a:b": 1})
    two = format_config_dump({"a:b": 2, "c:d": "x"})
    stream = one + two
    reader = ConfigDumpReader()
    got = []
    i = 0
    while i < len(stream):
        n = rng.randint(1, 9)
        r = reader.feed(stream[i : i + n])
        i += n
        if r is not None:
            got.append(r)
    # a chunk holding the end of one dump and the start of the next keeps the rest for later
    while (r := reader.feed(b"")) is not None:
        got.append(r)
    assert got == [{"a:b": "1"}, {"a:b": "2", "c:d": "x"}]
    assert reader.pending == 0


def test_reader_returns_second_dump_held_in_the_same_chunk() -> None:
    reader = ConfigDumpReader()
    assert reader.feed(b"a:b = 1\n\x00c:d = 2\n\x00") == {"a:b": "1"}
    assert reader.feed(b"") == {"c:d": "2"}
    assert reader.feed(b"") is None


def test_reader_is_bounded() -> None:
    reader = ConfigDumpReader()
    line = b"general:ardrone_name = " + b"x" * 1000 + b"\n"
    with pytest.raises(ConfigTextError):
        for _ in range(70):
            reader.feed(line)
    assert reader.pending == 0
    assert reader.feed(b"a:b = 1\n\x00") == {"a:b": "1"}  # usable again


def test_reader_accepts_exactly_the_limit() -> None:
    reader = ConfigDumpReader(max_bytes=100)
    body = b"k:v = " + b"x" * 93 + b"\n"
    assert len(body) == 100
    assert reader.feed(body) is None
    assert reader.feed(b"\x00") == {"k:v": "x" * 93}


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=400))
def test_reader_never_raises_anything_but_config_errors(data: bytes) -> None:
    reader = ConfigDumpReader(max_bytes=256)
    with contextlib.suppress(ConfigTextError):
        reader.feed(data)


_keys = st.from_regex(r"[a-z]{1,8}:[a-z_]{1,12}", fullmatch=True)
_vals = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=30).map(str.strip)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(_keys, _vals, max_size=20))
def test_dump_round_trip(items: dict[str, str]) -> None:
    items = {k: v for k, v in items.items() if k not in CONFIG_KEYS and not v.startswith("{")}
    assert parse_config_dump(format_config_dump(items)) == items


# --- CTRL 6 custom list ------------------------------------------------------------------------


def test_custom_list_round_trip() -> None:
    lst = CustomConfigList(
        applis=(CustomConfigEntry("0a100407", "ps-drone"), CustomConfigEntry("03016321", "my app")),
        profiles=(CustomConfigEntry("ABCDEF01", "pilot, one"),),
        sessions=(),
    )
    data = format_custom_config_list(lst)
    assert data == (
        b"[applis]\r0a100407,ps-drone\r03016321,my app\r[profiles]\rABCDEF01,pilot, one\r[sessions]\r\x00"
    )
    assert parse_custom_config_list(data) == lst


def test_custom_list_tolerant_line_ends() -> None:
    data = b"[applis]\r\n0a100407,app\n[sessions]\r\n00000001 , s1\r\n\x00"
    lst = parse_custom_config_list(data)
    assert lst.applis == (CustomConfigEntry("0a100407", "app"),)
    assert lst.profiles == ()
    assert lst.sessions == (CustomConfigEntry("00000001", "s1"),)


@pytest.mark.parametrize(
    "data", [b"0a100407,x\r\x00", b"[games]\r\x00", b"[applis]\rxyz,desc\r\x00", b"[applis]\r0a100407\r\x00"]
)
def test_custom_list_errors(data: bytes) -> None:
    with pytest.raises(ConfigTextError):
        parse_custom_config_list(data)
