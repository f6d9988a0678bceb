"""Configuration text of the AR.Drone 2.0: the TCP 5559 dump, typed keys and the custom-id list.

The drone answers ``AT*CTRL=n,4,0`` with its whole configuration as ``section:key = value\\n``
lines ended by one NUL byte, and ``AT*CTRL=n,6,0`` with the ``[applis]`` / ``[profiles]`` /
``[sessions]`` list of custom configurations (``shared/reference/ardrone-protocol.md`` sections 4
and 6). Values travel as text; :data:`CONFIG_KEYS` says how to read and write each known key in the
format a real dump uses (ints plain, floats ``%.7e`` of the float32, ``TRUE``/``FALSE``, vectors
``{ a b c }``).
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

from ardrone_proto.errors import ConfigTextError

__all__ = [
    "CONFIG_KEYS",
    "DUMP_MAX_BYTES",
    "ConfigDumpReader",
    "ConfigKey",
    "ConfigType",
    "ConfigValue",
    "CustomConfigEntry",
    "CustomConfigList",
    "default_config",
    "format_config_dump",
    "format_custom_config_list",
    "format_value",
    "parse_config_dump",
    "parse_custom_config_list",
    "parse_value",
]

ConfigType = Literal["bool", "int", "float", "str", "vector"]
Category = Literal["common", "appli", "user", "session"]
ConfigValue = bool | int | float | str | tuple[float, ...]

DUMP_MAX_BYTES = 64 * 1024
"""A real dump is about 4.5 KB; anything this long without its NUL is not a dump."""

_F32 = struct.Struct("<f")


@dataclass(frozen=True)
class ConfigKey:
    """One configuration key: how its text reads, its default, and who may write it.

    ``writable_in_default`` is False for read-only keys and for the keys that only a custom
    application/session may write (config_keys.h: default RW lacks K_WRITE, custom RW has it);
    ``writable_in_custom`` is False only for the keys that are read-only everywhere.
    """

    key: str
    type: ConfigType
    default: ConfigValue
    category: Category
    unit: str = ""
    writable_in_default: bool = True
    writable_in_custom: bool = True
    description: str = ""

    def __post_init__(self) -> None:
        section, sep, name = self.key.partition(":")
        if not sep or not section or not name:
            raise ValueError(f"key: {self.key!r} is not 'section:name'")
        if self.writable_in_default and not self.writable_in_custom:
            raise ValueError(f"writable_in_default: {self.key} cannot be writable only in the default config")
        # The default must be representable in the key's own text format.
        parse_text(self.type, format_text(self.type, self.default))


# --- value text ------------------------------------------------------------------------------

_F32_MAX = 3.4028234663852886e38
_INT_RE = re.compile(r"[+-]?(?:0[xX][0-9a-fA-F]+|[0-9]+)")
_FLOAT_RE = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _parse_float_text(text: str) -> float:
    t = text.strip()
    if not _FLOAT_RE.fullmatch(t):
        raise ConfigTextError(f"expected a decimal number, got {_clip(text)}")
    value = float(t)
    # The drone stores float32: beyond its range the value cannot be held (nor printed back).
    if not (math.isfinite(value) and abs(value) <= _F32_MAX):
        raise ConfigTextError(f"number out of range: {_clip(text)}")
    return value


def _clip(text: str, limit: int = 40) -> str:
    """``repr`` of at most ``limit`` characters: an error never copies an unbounded value."""
    return repr(text[:limit]) + ("..." if len(text) > limit else "")


def parse_text(type_: ConfigType, text: str) -> ConfigValue:
    """Read ``text`` as a value of ``type_``; raises ``ConfigTextError``."""
    if type_ == "str":
        return text
    t = text.strip()
    if type_ == "bool":
        upper = t.upper()
        if upper == "TRUE":
            return True
        if upper == "FALSE":
            return False
        raise ConfigTextError(f"expected TRUE or FALSE, got {_clip(text)}")
    if type_ == "int":
        if not _INT_RE.fullmatch(t):
            raise ConfigTextError(f"expected an integer, got {_clip(text)}")
        # The drone stores ints in 32 bits: a longer text is out of range, refused before int()
        # (which raises past 4300 digits and is quadratic below).
        body = t.lstrip("+-")
        body = body[2:] if body[:2].lower() == "0x" else body
        if len(body.lstrip("0")) > 10:
            raise ConfigTextError(f"integer out of the 32-bit range, got {_clip(text)}")
        number = int(t, 0) if "x" in t.lower() else int(t, 10)
        if not -(2**31) <= number <= 2**32 - 1:
            raise ConfigTextError(f"integer out of the 32-bit range, got {_clip(text)}")
        return number
    if type_ == "float":
        return _parse_float_text(t)
    if type_ == "vector":
        inner = t[1:-1] if t.startswith("{") and t.endswith("}") else t
        parts = inner.split()
        if not parts:
            raise ConfigTextError(f"expected a vector '{{ a b c }}', got {_clip(text)}")
        return tuple(_parse_float_text(p) for p in parts)
    raise ConfigTextError(f"unknown config type {type_!r}")


def _fmt_float(x: float) -> str:
    # The drone stores floats as float32 and prints them with %.7e (1.5000001e-01 for 0.15).
    if not math.isfinite(x):
        raise ConfigTextError(f"float value must be finite, got {x!r}")
    try:
        f32: float = _F32.unpack(_F32.pack(x))[0]
    except OverflowError as exc:
        raise ConfigTextError(f"float value {x!r} is out of float32 range") from exc
    return f"{f32:.7e}"


def format_text(type_: ConfigType, value: ConfigValue) -> str:
    """Write ``value`` as the drone's dump does for ``type_``; raises ``ConfigTextError``."""
    if isinstance(value, str) and type_ != "str":
        value = parse_text(type_, value)  # already text: normalise it to the dump's spelling
    if type_ == "str":
        if not isinstance(value, str):
            raise ConfigTextError(f"expected a str, got {value!r}")
        return value
    if type_ == "bool":
        if not isinstance(value, bool):
            raise ConfigTextError(f"expected a bool, got {value!r}")
        return "TRUE" if value else "FALSE"
    if type_ == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigTextError(f"expected an int, got {value!r}")
        return str(value)
    if type_ == "float":
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigTextError(f"expected a float, got {value!r}")
        return _fmt_float(float(value))
    if type_ == "vector":
        if not isinstance(value, tuple) or not value:
            raise ConfigTextError(f"expected a non-empty tuple of floats, got {value!r}")
        return "{ " + " ".join(_fmt_float(float(v)) for v in value) + " }"
    raise ConfigTextError(f"unknown config type {type_!r}")


def parse_value(key: str, text: str) -> ConfigValue:
    """Read the text of ``key`` with its registered type; an unknown key's text comes back as is."""
    spec = CONFIG_KEYS.get(key)
    if spec is None:
        return text
    try:
        return parse_text(spec.type, text)
    except ConfigTextError as exc:
        raise ConfigTextError(f"{key}: {exc}") from exc


def format_value(key: str, value: ConfigValue) -> str:
    """Write ``value`` for ``key`` as the dump does; an unknown key is written by Python type."""
    spec = CONFIG_KEYS.get(key)
    if spec is not None:
        try:
            return format_text(spec.type, value)
        except ConfigTextError as exc:
            raise ConfigTextError(f"{key}: {exc}") from exc
    if isinstance(value, bool):
        return format_text("bool", value)
    if isinstance(value, int):
        return format_text("int", value)
    if isinstance(value, float):
        return format_text("float", value)
    if isinstance(value, tuple):
        return format_text("vector", value)
    return value


# --- the registry (reference section 6; config_keys.h order) -----------------------------------
# The fw 2.4.8 key set: the SDK's config_keys.h (ARDroneLib) plus the keys firmware 2.4 adds that
# clients parse from real dumps (cvdrone's config parser: general:gps_*, localtime, battery_type,
# control:flying_camera_*, video:exposure/saturation/whitebalance_mode, syslog:*, flightplan:*,
# rescue:rescue). 137 keys, a ~4.5 KB dump as afParrotSdk2 reports for a real 2.0.


def _k(
    key: str,
    type_: ConfigType,
    default: ConfigValue,
    category: Category,
    unit: str = "",
    access: Literal["rw", "custom", "ro"] = "rw",
    description: str = "",
) -> ConfigKey:
    return ConfigKey(
        key=key,
        type=type_,
        default=default,
        category=category,
        unit=unit,
        writable_in_default=access == "rw",
        writable_in_custom=access != "ro",
        description=description,
    )


_KEYS: tuple[ConfigKey, ...] = (
    # general
    _k("general:num_version_config", "int", 1, "common", access="ro"),
    _k("general:num_version_mb", "int", 34, "common", access="ro"),
    _k("general:num_version_soft", "str", "2.4.8", "common", access="ro"),
    _k("general:drone_serial", "str", "", "common", access="ro", description="per drone"),
    _k("general:soft_build_date", "str", "", "common", access="ro", description="per firmware"),
    *(
        _k(f"general:motor{n}_{part}", "str", "", "common", access="ro", description="per drone")
        for n in (1, 2, 3, 4)
        for part in ("soft", "hard", "supplier")
    ),
    _k("general:ardrone_name", "str", "My ARDrone", "common"),
    _k("general:flying_time", "int", 0, "common", "s", "ro"),
    _k(
        "general:navdata_demo",
        "bool",
        False,
        "common",
        description="TRUE demo 15 Hz, FALSE full 200 Hz (drones report TRUE after boot)",
    ),
    _k("general:navdata_options", "int", 65537, "appli", "mask of 1<<tag"),
    _k("general:com_watchdog", "int", 2, "common", "s"),
    _k("general:video_enable", "bool", True, "common"),
    _k("general:vision_enable", "bool", True, "common"),
    _k("general:vbat_min", "int", 9000, "common", "mV", "ro"),
    # fw 2.4.x additions (reference section 4, "edrone inventory"; cvdrone's parser)
    _k("general:gps_soft", "str", "", "common", access="ro"),
    _k("general:gps_hard", "str", "", "common", access="ro"),
    _k("general:localtime", "int", 0, "common", "s"),
    _k("general:timezone", "str", "", "common"),
    _k("general:localtime_zone", "int", 0, "common"),
    _k("general:battery_type", "int", 1, "common", access="ro"),
    # control
    _k("control:accs_offset", "vector", (0.0, 0.0, 0.0), "common", access="ro", description="calibration"),
    _k(
        "control:accs_gains",
        "vector",
        (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        "common",
        access="ro",
        description="calibration (3x3, one line)",
    ),
    _k("control:gyros_offset", "vector", (0.0, 0.0, 0.0), "common", access="ro", description="calibration"),
    _k("control:gyros_gains", "vector", (1.0, 1.0, 1.0), "common", access="ro", description="calibration"),
    _k("control:gyros110_offset", "vector", (0.0, 0.0), "common", access="ro", description="calibration"),
    _k("control:gyros110_gains", "vector", (1.0, 1.0), "common", access="ro", description="calibration"),
    _k("control:magneto_offset", "vector", (0.0, 0.0, 0.0), "common", access="ro", description="calibration"),
    _k("control:magneto_radius", "float", 0.0, "common", access="ro", description="calibration"),
    _k("control:gyro_offset_thr_x", "float", 4.0, "common", access="ro"),
    _k("control:gyro_offset_thr_y", "float", 4.0, "common", access="ro"),
    _k("control:gyro_offset_thr_z", "float", 0.5, "common", access="ro"),
    _k("control:pwm_ref_gyros", "int", 500, "common", access="ro"),
    _k("control:osctun_value", "int", 63, "common", access="ro"),
    _k("control:osctun_test", "bool", True, "common", access="ro"),
    _k("control:altitude_max", "int", 3000, "common", "mm", description="100000 is about unlimited"),
    _k("control:altitude_min", "int", 50, "common", "mm"),
    _k("control:control_level", "int", 0, "appli", "bits", description="bit 1 (value 2): combined yaw"),
    _k("control:euler_angle_max", "float", 0.2094, "user", "rad", description="0 to 0.52"),
    _k("control:control_iphone_tilt", "float", 0.349, "user", "rad"),
    _k("control:control_vz_max", "float", 700.0, "user", "mm/s", description="200 to 2000"),
    _k("control:control_yaw", "float", 1.745, "user", "rad/s", description="0.7 to 6.11"),
    _k("control:outdoor", "bool", False, "common", description="selects the outdoor_* limits"),
    _k("control:flight_without_shell", "bool", False, "common"),
    _k("control:autonomous_flight", "bool", False, "common"),
    _k("control:manual_trim", "bool", False, "common"),
    _k("control:indoor_euler_angle_max", "float", 0.2094, "user", "rad"),
    _k("control:indoor_control_vz_max", "float", 700.0, "user", "mm/s"),
    _k("control:indoor_control_yaw", "float", 1.745, "user", "rad/s"),
    _k("control:outdoor_euler_angle_max", "float", 0.349, "user", "rad"),
    _k("control:outdoor_control_vz_max", "float", 1000.0, "user", "mm/s"),
    _k("control:outdoor_control_yaw", "float", 3.49, "user", "rad/s"),
    _k("control:flying_mode", "int", 0, "session", description="0 free, 1 roundel, 2 oriented roundel"),
    _k("control:hovering_range", "int", 1000, "session", "mm"),
    _k("control:flight_anim", "str", "0,0", "common", description="anim,duration_ms"),
    _k("control:flying_camera_mode", "str", "1,0,0,0,0,0,0,0,0,0", "session"),
    _k("control:flying_camera_enable", "bool", False, "common"),
    # network
    _k("network:ssid_single_player", "str", "", "common", description="per drone; applied on reboot"),
    _k("network:ssid_multi_player", "str", "", "common", description="per drone; applied on reboot"),
    _k("network:wifi_mode", "int", 0, "common", description="0 AP, 1 ad-hoc, 2 station"),
    _k("network:wifi_rate", "int", 0, "common"),
    _k("network:owner_mac", "str", "00:00:00:00:00:00", "common", description="00:..:00 = unpaired"),
    # pic
    _k("pic:ultrasound_freq", "int", 8, "common", description="7 = 22.22 Hz, 8 = 25 Hz"),
    _k("pic:ultrasound_watchdog", "int", 3, "common"),
    _k("pic:pic_version", "int", 0x00040030, "common", access="ro"),
    _k("video:camif_fps", "int", 30, "common", "fps", "ro"),
    # video
    _k("video:codec_fps", "int", 30, "session", "fps", "custom"),
    _k("video:camif_buffers", "int", 2, "common", access="ro"),
    _k("video:num_trackers", "int", 12, "common", access="ro"),
    _k("video:video_codec", "int", 0x81, "session", access="custom", description="0x81 H.264 360p"),
    _k("video:video_slices", "int", 0, "session", access="custom"),
    _k("video:video_live_socket", "int", 0, "session", access="custom"),
    _k("video:bitrate", "int", 1000, "appli", "kbit/s", "custom"),
    _k("video:max_bitrate", "int", 1000, "session", "kbit/s", "custom"),
    _k(
        "video:bitrate_ctrl_mode",
        "int",
        0,
        "appli",
        access="custom",
        description="0 off, 1 dynamic, 2 manual",
    ),
    _k("video:bitrate_storage", "int", 4000, "appli", "kbit/s", "custom"),
    _k("video:video_storage_space", "int", 15360, "common", "kB", "ro"),
    _k("video:video_channel", "int", 0, "session", description="0 front, 1 bottom"),
    _k("video:video_on_usb", "bool", True, "common"),
    _k("video:video_file_index", "int", 1, "common"),
    _k("video:exposure_mode", "str", "0,0,0,0", "session"),
    _k("video:saturation_mode", "int", 0, "session"),
    _k("video:whitebalance_mode", "str", "0,0", "session"),
    # leds
    _k("leds:leds_anim", "str", "0,0,0", "common", description="anim,freq_float_bits,duration_s"),
    # detect
    _k("detect:enemy_colors", "int", 1, "common"),
    _k("detect:groundstripe_colors", "int", 0x10, "common"),
    _k("detect:enemy_without_shell", "int", 0, "common"),
    _k("detect:detect_type", "int", 3, "session", description="CAD_TYPE; 3 none, 10 multiple"),
    _k("detect:detections_select_h", "int", 0, "session", "tag type mask"),
    _k("detect:detections_select_v_hsync", "int", 0, "session", "tag type mask"),
    _k("detect:detections_select_v", "int", 0, "session", "tag type mask"),
    # syslog
    _k("syslog:output", "int", 7, "common", description="UART | WIFI | FLASH"),
    _k("syslog:max_size", "int", 102400, "common", "bytes"),
    _k("syslog:nb_files", "int", 5, "common"),
    # userbox
    _k("userbox:userbox_cmd", "str", "0", "session"),
    # gps (500 means invalid)
    _k("gps:latitude", "float", 500.0, "session", "deg"),
    _k("gps:longitude", "float", 500.0, "session", "deg"),
    _k("gps:altitude", "float", 500.0, "session", "m"),
    _k("gps:accuracy", "float", 0.0, "session", "m"),
    # custom (multiconfiguration)
    _k("custom:application_id", "str", "00000000", "session"),
    _k("custom:application_desc", "str", "Default application configuration", "appli"),
    _k("custom:profile_id", "str", "00000000", "session"),
    _k("custom:profile_desc", "str", "Default profile configuration", "user"),
    _k("custom:session_id", "str", "00000000", "session"),
    _k("custom:session_desc", "str", "Default session configuration", "session"),
    # flightplan (AR.FlightPlan / Director in fw 2.4) and rescue
    _k("flightplan:default_validation_radius", "float", 3.0, "common", "m"),
    _k("flightplan:default_validation_time", "float", 2.0, "common", "s"),
    _k("flightplan:max_distance_from_takeoff", "int", 5000, "common", "m"),
    _k("flightplan:gcs_ip", "int", 0, "common"),
    _k("flightplan:video_stop_delay", "int", 0, "common", "s"),
    _k("flightplan:low_battery_go_home", "bool", True, "common"),
    _k("flightplan:automatic_heading", "bool", False, "common"),
    _k("flightplan:com_lost_action_delay", "int", 5, "common", "s"),
    _k("flightplan:altitude_go_home", "int", 5000, "common", "mm"),
    *(
        _k(f"flightplan:mavlink_js_{name}", "str", str(button), "common")
        for name, button in (
            ("roll_left", "0"),
            ("roll_right", "1"),
            ("pitch_front", "2"),
            ("pitch_back", "3"),
            ("yaw_left", "4"),
            ("yaw_right", "5"),
            ("go_up", "6"),
            ("go_down", "7"),
            ("inc_gains", "8"),
            ("dec_gains", "9"),
            ("select", "10"),
            ("start", "11"),
        )
    ),
    _k("rescue:rescue", "int", 0, "common"),
)

CONFIG_KEYS: Mapping[str, ConfigKey] = MappingProxyType({k.key: k for k in _KEYS})
"""The known keys in the order the drone dumps them."""


# --- the dump ---------------------------------------------------------------------------------


def _decode_text(data: bytes) -> str:
    # ardrone_name and descriptions are user text; a stray byte must not lose the whole dump.
    return bytes(data).decode("utf-8", errors="replace")


def parse_config_dump(data: bytes) -> dict[str, str]:
    """``key = value`` lines up to the first NUL (the NUL itself is optional here).

    Tolerates CR/LF/CRLF, no spaces around ``=``, blank lines, and a vector value wrapped over
    several lines (``{ ... }``); a later repetition of a key wins (multiconfig repeats sections).
    Raises ``ConfigTextError`` for a line that is not ``key = value``.
    """
    text = _decode_text(data.split(b"\x00", 1)[0])
    result: dict[str, str] = {}
    pending_key: str | None = None
    for lineno, raw in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), 1):
        line = raw.strip()
        if not line:
            continue
        if pending_key is not None:
            # The AR.Drone 1 dump wrapped accs_gains' 3x3 matrix over three lines.
            result[pending_key] += " " + line
            if "}" in line:
                pending_key = None
            continue
        key, sep, value = line.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not key:
            raise ConfigTextError(f"line {lineno}: expected 'key = value', got {raw!r}")
        result[key] = value
        if value.startswith("{") and "}" not in value:
            pending_key = key
    if pending_key is not None:
        raise ConfigTextError(f"{pending_key}: vector value without its closing '}}'")
    return result


def _check_line_text(what: str, text: str) -> None:
    for ch in ("\r", "\n", "\x00"):
        if ch in text:
            raise ConfigTextError(f"{what} {text!r} contains {ch!r}")


def format_config_dump(items: Mapping[str, ConfigValue] | Iterable[tuple[str, ConfigValue]]) -> bytes:
    """``key = value\\n`` lines (values formatted with :func:`format_value`) and the final NUL."""
    pairs = items.items() if isinstance(items, Mapping) else items
    lines: list[str] = []
    for key, value in pairs:
        text = format_value(key, value)
        _check_line_text("key", key)
        _check_line_text(f"{key} value", text)
        if "=" in key or not key.strip():
            raise ConfigTextError(f"bad key {key!r}")
        lines.append(f"{key} = {text}\n")
    return "".join(lines).encode("utf-8") + b"\x00"


def default_config() -> dict[str, ConfigValue]:
    """Every registered key with its default, in dump order."""
    return {k.key: k.default for k in _KEYS}


@dataclass
class ConfigDumpReader:
    """Collects TCP 5559 chunks of any size; ``feed`` returns the dump once its NUL arrives.

    Bytes after the NUL are kept for the next dump. More than ``max_bytes`` without a NUL is a
    ``ConfigTextError`` (the buffer is then dropped, so the reader can be used again).
    """

    max_bytes: int = DUMP_MAX_BYTES
    _buffer: bytearray = field(default_factory=bytearray, init=False, repr=False)
    _scanned: int = field(default=0, init=False, repr=False)  # bytes known to hold no NUL

    def feed_raw(self, chunk: bytes) -> bytes | None:
        """The raw text before the next NUL, once complete (for the CTRL 6 list too)."""
        self._buffer += chunk
        # Scan only the new bytes, so 1-byte chunks stay linear overall.
        nul = self._buffer.find(b"\x00", self._scanned)
        if nul < 0:
            self._scanned = len(self._buffer)
            if len(self._buffer) > self.max_bytes:
                size = len(self._buffer)
                self.reset()
                raise ConfigTextError(f"{size} bytes without the final NUL (limit {self.max_bytes})")
            return None
        text = bytes(self._buffer[:nul])
        del self._buffer[: nul + 1]
        self._scanned = 0
        if len(text) > self.max_bytes:
            raise ConfigTextError(f"dump of {len(text)} bytes is over the {self.max_bytes}-byte limit")
        return text

    def feed(self, chunk: bytes) -> dict[str, str] | None:
        text = self.feed_raw(chunk)
        return None if text is None else parse_config_dump(text)

    @property
    def pending(self) -> int:
        """Bytes received towards the next dump."""
        return len(self._buffer)

    def reset(self) -> None:
        self._buffer.clear()
        self._scanned = 0


# --- CTRL 6: the custom configuration list ----------------------------------------------------

_HEX8 = re.compile(r"[0-9a-fA-F]{8}")
_SECTIONS = ("applis", "profiles", "sessions")


@dataclass(frozen=True)
class CustomConfigEntry:
    """One custom configuration: its 8-hex-digit id and description."""

    id: str
    description: str

    def __post_init__(self) -> None:
        if not _HEX8.fullmatch(self.id):
            raise ConfigTextError(f"custom config id must be 8 hex digits, got {self.id!r}")
        _check_line_text("description", self.description)


@dataclass(frozen=True)
class CustomConfigList:
    """The answer to ``AT*CTRL=n,6,0``."""

    applis: tuple[CustomConfigEntry, ...] = ()
    profiles: tuple[CustomConfigEntry, ...] = ()
    sessions: tuple[CustomConfigEntry, ...] = ()


def parse_custom_config_list(data: bytes) -> CustomConfigList:
    """Read ``[applis]`` / ``[profiles]`` / ``[sessions]`` sections of ``id,description`` lines."""
    text = _decode_text(data.split(b"\x00", 1)[0])
    sections: dict[str, list[CustomConfigEntry]] = {name: [] for name in _SECTIONS}
    current: str | None = None
    for raw in text.replace("\r\n", "\n").replace("\r", "\n").split("\n"):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("[") and line.endswith("]"):
            name = line[1:-1].strip().lower()
            if name not in sections:
                raise ConfigTextError(f"unknown section {line!r}")
            current = name
            continue
        if current is None:
            raise ConfigTextError(f"entry {line!r} before any [section]")
        ident, sep, desc = line.partition(",")
        if not sep:
            raise ConfigTextError(f"expected 'id,description', got {line!r}")
        sections[current].append(CustomConfigEntry(ident.strip(), desc.strip()))
    return CustomConfigList(*(tuple(sections[name]) for name in _SECTIONS))


def format_custom_config_list(lst: CustomConfigList) -> bytes:
    """Lines ended by CR (the SDK's parser splits on ``\\r``) and the final NUL."""
    lines: list[str] = []
    for name in _SECTIONS:
        lines.append(f"[{name}]\r")
        lines.extend(f"{e.id},{e.description}\r" for e in getattr(lst, name))
    return "".join(lines).encode("utf-8") + b"\x00"
