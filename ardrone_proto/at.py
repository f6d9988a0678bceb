"""AT commands of the AR.Drone 2.0 (UDP 5556): typed values, encoder and a tolerant decoder.

Formats follow the SDK's ``at_msgs.h`` as summarised in ``shared/reference/ardrone-protocol.md``
section 2: ``AT*NAME=seq[,arg]...\\r``; ints in decimal, strings in double quotes (no escaping),
floats as the IEEE-754 single bit pattern read as a signed int32 and printed in decimal.

Commands are frozen dataclasses without a sequence number: the number is assigned when a datagram
is built (:class:`AtEncoder`), and the decoder returns it beside the command
(:class:`SequencedCommand`). The decoder is written for the emulator side and accepts the sloppy
inputs real clients produce (section 2.1); it never raises, it reports.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

from ardrone_proto.config import CONFIG_KEYS
from ardrone_proto.constants import (
    AT_MAX_DATAGRAM_BYTES,
    REF_BASE,
    REF_EMERGENCY_BIT,
    REF_TAKEOFF_BIT,
    PcmdFlag,
)
from ardrone_proto.errors import AtDecodeError, AtEncodeError

__all__ = [
    "Anim",
    "AtCommand",
    "AtDatagram",
    "AtEncoder",
    "AtUnknownCommandError",
    "Calib",
    "Comwdg",
    "Config",
    "ConfigIds",
    "Ctrl",
    "Ftrim",
    "Led",
    "Misc",
    "Pcmd",
    "PcmdMag",
    "Pmode",
    "Pwm",
    "Ref",
    "SequencedCommand",
    "check_config",
    "decode_command",
    "decode_datagram",
    "encode_command",
    "encode_config",
    "encode_ref",
    "float_to_int32",
    "int32_to_float",
]

INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1
UINT32_MAX = 2**32 - 1
SEQ_MAX = UINT32_MAX

_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")

_REF_KNOWN_BITS = REF_BASE | REF_EMERGENCY_BIT | REF_TAKEOFF_BIT
_REF_FIELD_BITS = REF_EMERGENCY_BIT | REF_TAKEOFF_BIT

# Fast paths (the control loop builds a REF and a PCMD per tick): the four PCMD fractions are
# rounded to float32 and read as int32 with one pack of all four and the flag, plain ints stand in for the
# IntFlag members, a REF without extra bits is a shared instance, and REF, PCMD and CONFIG keep
# their whole command as a bytes template: ``_fmt % seq`` costs about half an f-string + encode.
_IF4 = struct.Struct("<i4f")  # flag, then the four fractions as float32
_I5 = struct.Struct("<5i")  # the same bytes read as the five ints the wire carries
_new_object = object.__new__
_PCMD_PROGRESSIVE = int(PcmdFlag.PROGRESSIVE)
_PCMD_PROGRESSIVE_COMBINED = int(PcmdFlag.PROGRESSIVE | PcmdFlag.COMBINED_YAW)


def _at_format(name: str, wire: str) -> bytes:
    """The whole command as a bytes %-template of its sequence number (``_fmt % seq``)."""
    return f"AT*{name}=%d{wire.replace('%', '%%')}\r".encode("ascii")


# REF and CONFIG (immutable commands a link re-sends unchanged) are interned: their class call is
# a cache, so ``Ref(takeoff=True)`` or ``Config(key, value)`` with arguments seen before returns
# the instance built then: a C-level lookup, where a class call through Python ``__new__`` /
# ``__init__`` and their validation costs several times more. Arguments are keyed with their
# types (``typed=True``), so ``1.0`` never stands in for ``1`` nor a ``str`` subclass for a
# ``str``; a call that raises caches nothing, so a bad value raises every time. The cache is an
# unbounded ``lru_cache`` (a dict: no linked list to update, no eviction per miss) that the
# builder clears every ``_INTERN_MAX`` builds, so it stays bounded.
# It is the metaclass's ``__call__`` as a ``staticmethod``: the cache is then called directly,
# without the bound method and the argument tuple with the class prepended that
# ``lru_cache(type.__call__)`` costs. So each such class has its own metaclass and is final
# (its builder makes that class only).
_INTERN_MAX = 256
_ref_builds = 0


class _RefDraft:
    """A :class:`Ref` being filled: the same slots, no frozen ``__setattr__`` (see _ConfigDraft)."""

    __slots__ = ("_fmt", "base_bits", "emergency", "other_bits", "takeoff")
    _fmt: bytes
    base_bits: bool
    emergency: bool
    other_bits: int
    takeoff: bool


def _build_ref(
    takeoff: bool = False, emergency: bool = False, base_bits: bool = True, other_bits: int = 0
) -> Ref:
    """A REF: without other_bits one of eight shared instances (the REF sent every tick costs a
    table lookup on a cache miss too), else built with its template; bad other_bits raise."""
    global _ref_builds
    t = takeoff is True or (takeoff is not False and bool(takeoff))
    e = emergency is True or (emergency is not False and bool(emergency))
    b = base_bits is True or (base_bits is not False and bool(base_bits))
    if type(other_bits) is int and other_bits == 0 and _REF_SHARED:
        return _REF_SHARED[t + 2 * e + 4 * b]
    if (
        type(other_bits) is int
        and 0 <= other_bits <= UINT32_MAX
        and not other_bits & _REF_FIELD_BITS
        and (other_bits & REF_BASE) != REF_BASE
        and not (b and other_bits & REF_BASE)
    ):
        other = other_bits
    else:
        other = _ref_other_checked(other_bits, b)
    value = other | (REF_BASE if b else 0) | (REF_TAKEOFF_BIT if t else 0) | (REF_EMERGENCY_BIT if e else 0)
    self = _RefDraft()
    self.takeoff, self.emergency, self.base_bits, self.other_bits = t, e, b, other
    self._fmt = b"AT*REF=%%d,%d\r" % value
    self.__class__ = Ref  # type: ignore[assignment]
    _ref_builds += 1
    if _ref_builds >= _INTERN_MAX and _REF_SHARED:
        _ref_builds = 0
        _ref_cache_clear()  # this call's result is stored after it returns
    return self  # type: ignore[return-value]


def _ref_other_checked(other_bits: object, base_bits: bool) -> int:
    other = _check_int("other_bits", other_bits, 0, UINT32_MAX)
    if other & _REF_FIELD_BITS:
        raise AtEncodeError("other_bits must not hold the takeoff/emergency bits (use the fields)")
    if (other & REF_BASE) == REF_BASE or (base_bits and other & REF_BASE):
        raise AtEncodeError("other_bits must not hold the base bits (use base_bits)")
    return other


# A CONFIG's first build (issue 17: a ground station sends many distinct ones at start-up).
# - The keys of the registry (and every key validated since, up to _CONFIG_HEADS_MAX) are a
#   precompiled table: key -> the command's %-template up to the value, '%' escaped. A known key
#   costs one dict lookup instead of a pass over its characters.
# - The value is checked with C string predicates, cheapest first: ASCII letters and digits only
#   ("TRUE", "3000", an id) is certainly valid; else printable ASCII without '"' or '%'; anything
#   else takes the checked path, which raises naming the key, or escapes a '%'.
# - The instance is filled as a slotted draft with plain attribute stores and then given its
#   class (same slots, so a layout-compatible __class__ assignment): a frozen dataclass's own
#   route (object.__setattr__ per field, or a materialised __dict__) costs about twice as much.
# - The intern cache is an unbounded lru_cache (a dict: no linked list, no eviction per miss)
#   cleared every _INTERN_MAX builds, so it stays bounded.
_CONFIG_HEADS_MAX = 4096
_CONFIG_HEADS: dict[str, str] = {}
# The same keys for encode_config (no command object, no %-template): key -> ``,"key","``.
_CONFIG_MIDS: dict[str, str] = {}
_config_builds = 0


class _ConfigDraft:
    """A :class:`Config` being filled: the same slots, no frozen ``__setattr__``."""

    __slots__ = ("_fmt", "key", "value")
    _fmt: bytes
    key: str
    value: str


def _config_head(key: str) -> str:
    """``AT*CONFIG=%d,"key","`` as a %-template (a '%' in the key doubled)."""
    return 'AT*CONFIG=%d,"' + key.replace("%", "%%") + '","'


def _build_config(key: str, value: str) -> Config:
    global _config_builds
    head = _CONFIG_HEADS.get(key) if type(key) is str else None
    self = _ConfigDraft()
    if (
        head is not None
        and type(value) is str
        and value.isascii()
        and (value.isalnum() or (value.isprintable() and '"' not in value and "%" not in value))
    ):
        self._fmt = f'{head}{value}"\r'.encode()
    else:
        self._fmt = _config_checked(key, value)
    self.key = key
    self.value = value
    self.__class__ = Config  # type: ignore[assignment]
    _config_builds += 1
    if _config_builds >= _INTERN_MAX:
        _config_builds = 0
        _config_cache_clear()  # this call's result is stored after it returns
    return self  # type: ignore[return-value]


def _config_checked(key: object, value: object) -> bytes:
    """The template of a CONFIG off the fast path; raises ``AtEncodeError`` naming the key."""
    _check_string("key", key)  # names the argument and the character
    assert isinstance(key, str)
    if not isinstance(value, str):
        raise AtEncodeError(f"value of {key!r} must be a str, got {value!r}")
    for ch in value:
        if ch == '"' or not " " <= ch <= "~":
            raise AtEncodeError(
                f"value of {key!r} contains {ch!r}: AT strings are printable ASCII without '\"'"
            )
    head = _CONFIG_HEADS.get(key) if type(key) is str else None
    if head is None:
        head = _config_head(key)
        if type(key) is str and len(_CONFIG_HEADS) < _CONFIG_HEADS_MAX:
            _CONFIG_HEADS[key] = head  # validated: its next CONFIG takes the fast path
            _CONFIG_MIDS[key] = ',"' + key + '","'
    return f'{head}{value.replace("%", "%%")}"\r'.encode("ascii")


_ref_call = functools.lru_cache(maxsize=None, typed=True)(_build_ref)
_ref_cache_clear = _ref_call.cache_clear


class _RefCall(type):
    """Metaclass of :class:`Ref`: its class call is interned (see above)."""

    if not TYPE_CHECKING:  # mypy keeps reading the class's own __new__ signature
        __call__ = staticmethod(_ref_call)


_config_call = functools.lru_cache(maxsize=None, typed=True)(_build_config)
_config_cache_clear = _config_call.cache_clear


class _ConfigCall(type):
    """Metaclass of :class:`Config`: its class call is interned (see above)."""

    if not TYPE_CHECKING:  # mypy keeps reading the class's own __init__ signature
        __call__ = staticmethod(_config_call)


# The eight REF values without other_bits, indexed by takeoff + 2 * emergency + 4 * base_bits;
# filled right after the class (empty while it builds them).
_REF_SHARED: tuple[Ref, ...] = ()


class AtUnknownCommandError(AtDecodeError):
    """A well-formed command whose name this codec does not know (``name`` holds it)."""

    def __init__(self, name: str, text: str = "") -> None:
        super().__init__(f"unknown AT command {name!r}", text)
        self.name = name


# --- float-as-int32 ---------------------------------------------------------------------------


def float_to_int32(x: float) -> int:
    """The float32 bit pattern of ``x`` read as a signed int32 (0.5 -> 1056964608)."""
    if not math.isfinite(x):
        raise AtEncodeError(f"float argument must be finite, got {x!r}")
    try:
        packed = _F32.pack(x)
    except OverflowError as exc:
        raise AtEncodeError(f"float argument {x!r} is out of float32 range") from exc
    value: int = _I32.unpack(packed)[0]
    return value


def int32_to_float(i: int) -> float:
    """Inverse of :func:`float_to_int32`; also accepts the unsigned spelling (0..2**32-1)."""
    if not INT32_MIN <= i <= UINT32_MAX:
        raise AtDecodeError(f"float-as-int32 argument {i} is out of the 32-bit range")
    value: float = _F32.unpack(_U32.pack(i & UINT32_MAX))[0]
    return value


def _to_f32(x: float) -> float:
    """Round to the float32 the wire carries, so that decode(encode(cmd)) == cmd."""
    value: float = _F32.unpack(_F32.pack(x))[0]
    return value


# --- validation helpers --------------------------------------------------------------------


def _check_int(name: str, value: object, low: int = INT32_MIN, high: int = INT32_MAX) -> int:
    # bool is an int subclass; a True flag or mode is always a caller's mistake.
    if isinstance(value, bool) or not isinstance(value, int):
        raise AtEncodeError(f"{name} must be an int, got {value!r}")
    if not low <= value <= high:
        raise AtEncodeError(f"{name} = {value} is outside [{low}, {high}]")
    return int(value)


def _check_unit_float(name: str, value: object) -> float:
    """A PCMD fraction: finite, clamped to [-1, 1], rounded to float32."""
    if type(value) is float or (type(value) is int):
        x = float(value)
    elif isinstance(value, bool) or not isinstance(value, int | float):
        raise AtEncodeError(f"{name} must be a float, got {value!r}")
    else:
        x = float(value)
    if x != x or x in (math.inf, -math.inf):
        raise AtEncodeError(f"{name} must be finite, got {x!r}")
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    f32: float = _F32.unpack(_F32.pack(x))[0]
    return f32


def _check_float(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise AtEncodeError(f"{name} must be a float, got {value!r}")
    x = float(value)
    float_to_int32(x)  # raises AtEncodeError for NaN, Inf, or beyond float32
    return _to_f32(x)


def _check_string(name: str, value: object) -> str:
    # The wire has no escaping: a quote, CR or LF would end the argument or the command.
    if not isinstance(value, str):
        raise AtEncodeError(f"{name} must be a str, got {value!r}")
    for ch in value:
        if ch == '"' or not " " <= ch <= "~":
            raise AtEncodeError(f"{name} contains {ch!r}: AT strings are printable ASCII without '\"'")
    return value


def _set(obj: object, name: str, value: object) -> None:
    object.__setattr__(obj, name, value)


def _fmt_f(x: float) -> str:
    return str(_I32.unpack(_F32.pack(x))[0])


# --- commands ----------------------------------------------------------------------------------


@dataclass(frozen=True, init=False, slots=True)
class Ref(metaclass=_RefCall):
    """``AT*REF``: take-off (bit 9 held), emergency (bit 8), on the always-set base 0x11540000.

    ``other_bits`` keeps whatever else a client set (bits 0-7, a partial base), so that decoding
    any REF and encoding it again gives the same number. Built by :func:`_build_ref` (the
    interned class call).
    """

    takeoff: bool = False
    emergency: bool = False
    base_bits: bool = True
    other_bits: int = 0
    # The command's template, built once (the link re-sends it every 30 ms).
    _fmt: bytes = field(init=False, repr=False, compare=False)
    name: ClassVar[str] = "REF"

    # Only for a direct Ref.__new__ call: Ref(...) itself goes to _build_ref (see above).
    def __new__(
        cls, takeoff: bool = False, emergency: bool = False, base_bits: bool = True, other_bits: int = 0
    ) -> Ref:
        return _build_ref(takeoff, emergency, base_bits, other_bits)

    def __init_subclass__(cls, **kwargs: object) -> None:
        raise TypeError("Ref is final: its interned class call builds a Ref only")

    def __reduce__(self) -> tuple[type[Ref], tuple[bool, bool, bool, int]]:
        # copy/pickle rebuild through the class call (which may return a shared instance).
        return (type(self), (self.takeoff, self.emergency, self.base_bits, self.other_bits))

    @property
    def value(self) -> int:
        v = self.other_bits
        if self.base_bits:
            v |= REF_BASE
        if self.takeoff:
            v |= REF_TAKEOFF_BIT
        if self.emergency:
            v |= REF_EMERGENCY_BIT
        return v

    @classmethod
    def from_value(cls, value: int) -> Ref:
        """Read a REF input word; a word without the base bits still gives takeoff/emergency."""
        v = value & UINT32_MAX  # some clients may print the word as a negative int32
        base = (v & REF_BASE) == REF_BASE
        return cls(
            takeoff=bool(v & REF_TAKEOFF_BIT),
            emergency=bool(v & REF_EMERGENCY_BIT),
            base_bits=base,
            other_bits=v & ~(_REF_KNOWN_BITS if base else REF_EMERGENCY_BIT | REF_TAKEOFF_BIT),
        )

    def wire_args(self) -> str:
        # The template without "AT*REF=%d" and "\r" (REF text holds no '%').
        return self._fmt[9:-1].decode("ascii")


_REF_SHARED = tuple(Ref(bool(i & 1), bool(i & 2), bool(i & 4)) for i in range(8))


@dataclass(frozen=True)
class Pcmd:
    """``AT*PCMD``: flag (``PcmdFlag`` bits; 0 = hover) and four fractions clamped to [-1, 1].

    Values are stored as the float32 the wire carries; NaN/Inf raise ``AtEncodeError``.
    """

    flag: int
    roll: float
    pitch: float
    gaz: float
    yaw: float
    # The command's template, built once: the link re-sends the same PCMD every 30 ms.
    _fmt: bytes = field(init=False, repr=False, compare=False)
    name: ClassVar[str] = "PCMD"

    # By hand: the instance dict filled directly, as in Ref.__new__ (why there).
    def __init__(self, flag: int, roll: float, pitch: float, gaz: float, yaw: float) -> None:
        d = self.__dict__
        if (
            type(flag) is int
            and type(roll) is float
            and type(pitch) is float
            and type(gaz) is float
            and type(yaw) is float
            and INT32_MIN <= flag <= INT32_MAX
            # False for NaN too: those take the checked path below, which raises.
            and -1.0 <= roll <= 1.0
            and -1.0 <= pitch <= 1.0
            and -1.0 <= gaz <= 1.0
            and -1.0 <= yaw <= 1.0
        ):
            packed = _IF4.pack(flag, roll, pitch, gaz, yaw)
            d["flag"], d["roll"], d["pitch"], d["gaz"], d["yaw"] = _IF4.unpack(packed)
            d["_fmt"] = b"AT*PCMD=%%d,%d,%d,%d,%d,%d\r" % _I5.unpack(packed)
            return
        d["flag"] = _check_int("flag", flag)
        d["roll"] = _check_unit_float("roll", roll)
        d["pitch"] = _check_unit_float("pitch", pitch)
        d["gaz"] = _check_unit_float("gaz", gaz)
        d["yaw"] = _check_unit_float("yaw", yaw)
        floats = ",".join(_fmt_f(v) for v in (d["roll"], d["pitch"], d["gaz"], d["yaw"]))
        d["_fmt"] = _at_format("PCMD", f",{d['flag']},{floats}")

    @classmethod
    def hover(cls) -> Pcmd:
        """Flag 0: the drone ignores the values and holds its position."""
        return _PCMD_HOVER if cls is Pcmd else cls(0, 0.0, 0.0, 0.0, 0.0)

    @classmethod
    def progressive(
        cls, roll: float, pitch: float, gaz: float, yaw: float, *, combined_yaw: bool = False
    ) -> Pcmd:
        """Flag 1 (progressive), optionally with bit 1 (combined yaw)."""
        # The runner builds one per control tick: __init__'s fast path inline, on an instance made
        # by object.__new__ (a class call to a Python __init__ costs about a fifth of the build).
        if (
            cls is Pcmd
            and type(roll) is float
            and type(pitch) is float
            and type(gaz) is float
            and type(yaw) is float
            and -1.0 <= roll <= 1.0
            and -1.0 <= pitch <= 1.0
            and -1.0 <= gaz <= 1.0
            and -1.0 <= yaw <= 1.0
        ):
            flag = _PCMD_PROGRESSIVE_COMBINED if combined_yaw else _PCMD_PROGRESSIVE
            self = _new_object(Pcmd)
            d = self.__dict__
            packed = _IF4.pack(flag, roll, pitch, gaz, yaw)
            d["flag"], d["roll"], d["pitch"], d["gaz"], d["yaw"] = _IF4.unpack(packed)
            d["_fmt"] = b"AT*PCMD=%%d,%d,%d,%d,%d,%d\r" % _I5.unpack(packed)
            return self
        return cls(_PCMD_PROGRESSIVE_COMBINED if combined_yaw else _PCMD_PROGRESSIVE, roll, pitch, gaz, yaw)

    def wire_args(self) -> str:
        # The template without "AT*PCMD=%d" and "\r" (PCMD text holds no '%').
        return self._fmt[10:-1].decode("ascii")


_PCMD_HOVER = Pcmd(0, 0.0, 0.0, 0.0, 0.0)  # immutable, so one instance serves every hover


@dataclass(frozen=True)
class PcmdMag:
    """``AT*PCMD_MAG``: PCMD plus the controller's heading psi and its accuracy, both in [-1, 1]."""

    flag: int
    roll: float
    pitch: float
    gaz: float
    yaw: float
    psi: float
    psi_accuracy: float
    _wire: str = field(init=False, repr=False, compare=False)
    name: ClassVar[str] = "PCMD_MAG"

    def __post_init__(self) -> None:
        _set(self, "flag", _check_int("flag", self.flag))
        for f in ("roll", "pitch", "gaz", "yaw", "psi", "psi_accuracy"):
            _set(self, f, _check_unit_float(f, getattr(self, f)))
        values = (self.roll, self.pitch, self.gaz, self.yaw, self.psi, self.psi_accuracy)
        _set(self, "_wire", f",{self.flag}," + ",".join(_fmt_f(v) for v in values))

    def wire_args(self) -> str:
        return self._wire


@dataclass(frozen=True)
class Ftrim:
    """``AT*FTRIM``: flat trim, on the ground only."""

    name: ClassVar[str] = "FTRIM"

    def wire_args(self) -> str:
        return ""


@dataclass(frozen=True)
class Calib:
    """``AT*CALIB``: calibrate a device (0 = magnetometer), in flight only."""

    device: int = 0
    name: ClassVar[str] = "CALIB"

    def __post_init__(self) -> None:
        _set(self, "device", _check_int("device", self.device))

    def wire_args(self) -> str:
        return f",{self.device}"


@dataclass(frozen=True, init=False, slots=True)
class Config(metaclass=_ConfigCall):
    """``AT*CONFIG``: set one configuration key; the value is always sent as a quoted string.

    Built by :func:`_build_config` (the interned class call); key and value must be printable
    ASCII without '"' (the wire has no escaping), else ``AtEncodeError`` names the key.
    """

    key: str
    value: str
    # The command's template, built once (a CONFIG is re-sent until the drone acknowledges it).
    _fmt: bytes = field(init=False, repr=False, compare=False)
    name: ClassVar[str] = "CONFIG"

    # Only for a direct Config.__init__ call: Config(...) itself never runs it (see above).
    def __init__(self, key: str, value: str) -> None:
        fmt = _config_checked(key, value)
        object.__setattr__(self, "key", key)
        object.__setattr__(self, "value", value)
        object.__setattr__(self, "_fmt", fmt)

    def __init_subclass__(cls, **kwargs: object) -> None:
        raise TypeError("Config is final: its interned class call builds a Config only")

    def __reduce__(self) -> tuple[type[Config], tuple[str, str]]:
        # copy/pickle rebuild through the class call: validated, and interned like any other.
        return (type(self), (self.key, self.value))

    def wire_args(self) -> str:
        return f',"{self.key}","{self.value}"'


for _key in CONFIG_KEYS:
    _config_checked(_key, "")  # the registry's keys are valid AT strings (and fill the table)
assert type(Config("general:navdata_demo", "TRUE")) is Config  # the draft's layout is Config's
_config_cache_clear()


@dataclass(frozen=True)
class ConfigIds:
    """``AT*CONFIG_IDS``: the multiconfig ids that must precede CONFIG of non-common keys."""

    session: str
    profile: str
    application: str
    name: ClassVar[str] = "CONFIG_IDS"

    def __post_init__(self) -> None:
        _check_string("session", self.session)
        _check_string("profile", self.profile)
        _check_string("application", self.application)

    def wire_args(self) -> str:
        return f',"{self.session}","{self.profile}","{self.application}"'


@dataclass(frozen=True)
class Comwdg:
    """``AT*COMWDG``: reset the communication watchdog."""

    name: ClassVar[str] = "COMWDG"

    def wire_args(self) -> str:
        return ""


@dataclass(frozen=True)
class Ctrl:
    """``AT*CTRL``: control-thread request (``CtrlMode``: 4 config dump, 5 ack, 6 custom list)."""

    mode: int
    arg: int = 0
    name: ClassVar[str] = "CTRL"

    def __post_init__(self) -> None:
        _set(self, "mode", _check_int("mode", self.mode))
        _set(self, "arg", _check_int("arg", self.arg))

    def wire_args(self) -> str:
        return f",{self.mode},{self.arg}"


@dataclass(frozen=True)
class Led:
    """``AT*LED``: LED animation (deprecated in 2.0 for CONFIG ``leds:leds_anim``)."""

    anim: int
    freq_hz: float
    duration_s: int
    name: ClassVar[str] = "LED"

    def __post_init__(self) -> None:
        _set(self, "anim", _check_int("anim", self.anim))
        _set(self, "freq_hz", _check_float("freq_hz", self.freq_hz))
        _set(self, "duration_s", _check_int("duration_s", self.duration_s))

    def wire_args(self) -> str:
        return f",{self.anim},{_fmt_f(self.freq_hz)},{self.duration_s}"


@dataclass(frozen=True)
class Anim:
    """``AT*ANIM``: flight animation (deprecated in 2.0 for CONFIG ``control:flight_anim``)."""

    anim: int
    duration_ms: int
    name: ClassVar[str] = "ANIM"

    def __post_init__(self) -> None:
        _set(self, "anim", _check_int("anim", self.anim))
        _set(self, "duration_ms", _check_int("duration_ms", self.duration_ms))

    def wire_args(self) -> str:
        return f",{self.anim},{self.duration_ms}"


# The three below are sent by other clients (SDK start-up, PS-Drone); the ground station never
# sends them, but they encode too so that tests can replay those clients.


@dataclass(frozen=True)
class Pmode:
    """``AT*PMODE``: undocumented; the SDK sends mode 2 once at start-up."""

    mode: int
    name: ClassVar[str] = "PMODE"

    def __post_init__(self) -> None:
        _set(self, "mode", _check_int("mode", self.mode))

    def wire_args(self) -> str:
        return f",{self.mode}"


@dataclass(frozen=True)
class Misc:
    """``AT*MISC``: undocumented; the SDK sends 2,20,2000,3000 once at start-up."""

    a: int
    b: int
    c: int
    d: int
    name: ClassVar[str] = "MISC"

    def __post_init__(self) -> None:
        for f in ("a", "b", "c", "d"):
            _set(self, f, _check_int(f, getattr(self, f)))

    def wire_args(self) -> str:
        return f",{self.a},{self.b},{self.c},{self.d}"


@dataclass(frozen=True)
class Pwm:
    """``AT*PWM``: direct motor PWM (PS-Drone ``thrust()``)."""

    m1: int
    m2: int
    m3: int
    m4: int
    name: ClassVar[str] = "PWM"

    def __post_init__(self) -> None:
        for f in ("m1", "m2", "m3", "m4"):
            _set(self, f, _check_int(f, getattr(self, f)))

    def wire_args(self) -> str:
        return f",{self.m1},{self.m2},{self.m3},{self.m4}"


AtCommand = (
    Ref
    | Pcmd
    | PcmdMag
    | Ftrim
    | Calib
    | Config
    | ConfigIds
    | Comwdg
    | Ctrl
    | Led
    | Anim
    | Pmode
    | Misc
    | Pwm
)


@dataclass(frozen=True)
class SequencedCommand:
    """A decoded command with the sequence number it carried."""

    seq: int
    command: AtCommand


@dataclass(frozen=True)
class AtDatagram:
    """Everything read from one AT datagram, in order; nothing in it raised."""

    commands: tuple[SequencedCommand, ...] = ()
    errors: tuple[AtDecodeError, ...] = ()
    unknown: tuple[str, ...] = ()


# --- encoding -----------------------------------------------------------------------------------


def encode_command(cmd: AtCommand, seq: int) -> bytes:
    """``AT*NAME=seq,args\\r`` as ASCII bytes."""
    # An exact int (not a bool, whose class is bool) in range: REF, PCMD and CONFIG carry their
    # whole command as a template, filled with one C-level bytes % (node's serialize(seq)).
    # (type() is specialised by the interpreter: cheaper than reading seq.__class__.)
    if type(seq) is int and 0 <= seq <= 4294967295:  # SEQ_MAX, as a constant
        try:
            return cmd._fmt % seq  # type: ignore[union-attr]
        except AttributeError:
            return f"AT*{cmd.name}={seq}{cmd.wire_args()}\r".encode("ascii")
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= SEQ_MAX:
        raise AtEncodeError(f"sequence number must be an int in [0, {SEQ_MAX}], got {seq!r}")
    # An int subclass in range (an IntEnum): printed as the number it is.
    return _one(cmd, int(seq))


def _one(cmd: AtCommand, seq: int) -> bytes:
    """:func:`encode_command` for a sequence number known to be valid."""
    try:  # REF, PCMD and CONFIG carry their template
        return cmd._fmt % seq  # type: ignore[union-attr]
    except AttributeError:
        # Every string argument was checked to be printable ASCII at construction.
        return f"AT*{cmd.name}={seq}{cmd.wire_args()}\r".encode("ascii")


# --- direct encoding: the command's bytes without a command object ------------------------------
# What the link sends a CONFIG with (and what a client building REFs with extra bits can use):
# the same checks and the same bytes as ``encode_command(Config(key, value), seq)`` /
# ``encode_command(Ref(...), seq)`` (tests/unit/test_at_direct.py), without the interned class
# call, the frozen instance and its template (issue 17: those are ~2/3 of a first build, and
# CPython cannot make them as cheap as node-ar-drone's whole command). The command classes stay
# for everything that keeps or compares commands (the decoder, the tap, users' code).

# The REF input word's known bits for takeoff + 2 * emergency + 4 * base_bits (the checked path;
# encode_ref's fast path spells them as literals).
_REF_WORDS = tuple(
    (REF_BASE if i & 4 else 0) | (REF_EMERGENCY_BIT if i & 2 else 0) | (REF_TAKEOFF_BIT if i & 1 else 0)
    for i in range(8)
)
assert (REF_BASE, REF_EMERGENCY_BIT, REF_TAKEOFF_BIT) == (0x11540000, 0x100, 0x200)
# The fast paths compare with 2**30 - 1 rather than 2**32 - 1: CPython 3.11 specialises a
# comparison of two one-digit ints only (a sequence number or extra bits past it take the checks).


def encode_config(key: str, value: str, seq: int) -> bytes:
    """``AT*CONFIG=seq,"key","value"\r`` as bytes, checked as :class:`Config` checks (an
    ``AtEncodeError`` naming the key and what is expected), without building the command."""
    # Fast path: a key of the table (the registry's and every one validated since), a value of
    # printable ASCII without '"' (C string predicates, cheapest first), an exact int seq below
    # 2**30. One f-string, nothing to escape (no %-template here). Anything else: checked path.
    mid = _CONFIG_MIDS.get(key) if type(key) is str else None
    if (
        mid is not None
        and type(value) is str
        and value.isascii()
        and (value.isalnum() or (value.isprintable() and '"' not in value))
        and type(seq) is int
        and 0 <= seq <= 1073741823  # 2**30 - 1 (see _REF_WORD3)
    ):
        return f'AT*CONFIG={seq}{mid}{value}"\r'.encode()
    fmt = _config_checked(key, value)  # raises naming the key; a valid pair gives its template
    return fmt % _checked_seq(seq)


def check_config(key: str, value: str) -> None:
    """Raise ``AtEncodeError`` (naming the key) unless ``AT*CONFIG`` of ``key`` = ``value`` can
    be sent; builds nothing (what :meth:`DroneLink.configure` checks a queued CONFIG with)."""
    if not (
        type(key) is str
        and key in _CONFIG_MIDS
        and type(value) is str
        and value.isascii()
        and (value.isalnum() or (value.isprintable() and '"' not in value))
    ):
        _config_checked(key, value)


def encode_ref(
    seq: int, takeoff: bool = False, emergency: bool = False, base_bits: bool = True, other_bits: int = 0
) -> bytes:
    """``AT*REF=seq,word\r`` as bytes: ``encode_command(Ref(takeoff, emergency, base_bits,
    other_bits), seq)`` without building the command (same checks, same errors)."""
    # Fast path: exact bools, an exact int seq and other_bits below 2**30, the latter with none
    # of the fields' or the base's bits. Anything else: Ref's own rules, then the seq check.
    # The known bits by identity tests on the three flags (-1: not exact bools, checked path):
    # a fraction of what indexing a table with bools or adding them costs in CPython 3.11.
    # (Literals: REF_BASE 0x11540000, REF_EMERGENCY_BIT 0x100, REF_TAKEOFF_BIT 0x200; asserted.)
    if takeoff is True:
        if emergency is False:
            known = 0x11540200 if base_bits is True else 0x200 if base_bits is False else -1
        elif emergency is True:
            known = 0x11540300 if base_bits is True else 0x300 if base_bits is False else -1
        else:
            known = -1
    elif takeoff is False:
        if emergency is False:
            known = 0x11540000 if base_bits is True else 0 if base_bits is False else -1
        elif emergency is True:
            known = 0x11540100 if base_bits is True else 0x100 if base_bits is False else -1
        else:
            known = -1
    else:
        known = -1
    if (
        known >= 0
        and type(seq) is int
        and 0 <= seq <= 1073741823  # 2**30 - 1 (see _REF_WORDS)
        and type(other_bits) is int
        and 0 <= other_bits <= 1073741823
        and not other_bits & 0x11540300  # REF_BASE | REF_EMERGENCY_BIT | REF_TAKEOFF_BIT
    ):
        return b"AT*REF=%d,%d\r" % (seq, other_bits | known)
    t, e, b = bool(takeoff), bool(emergency), bool(base_bits)
    other = _ref_other_checked(other_bits, b)  # Ref(...) raises these before any seq check
    return b"AT*REF=%d,%d\r" % (_checked_seq(seq), other | _REF_WORDS[t + 2 * e + 4 * b])


def _checked_seq(seq: object) -> int:
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= SEQ_MAX:
        raise AtEncodeError(f"sequence number must be an int in [0, {SEQ_MAX}], got {seq!r}")
    return int(seq)


@dataclass(slots=True)
class AtEncoder:
    """Assigns consecutive sequence numbers and packs commands into datagrams of <= 1024 bytes.

    A command is never split across datagrams; a single command longer than the limit is an
    ``AtEncodeError`` and leaves ``next_seq`` untouched (nothing of that batch is numbered).
    """

    first_seq: int = 1
    max_datagram_bytes: int = AT_MAX_DATAGRAM_BYTES
    next_seq: int = field(init=False)

    def __post_init__(self) -> None:
        # An exact int, so that encode() can trust next_seq without checking it per call.
        if type(self.first_seq) is not int or not 0 <= self.first_seq <= SEQ_MAX:
            raise AtEncodeError(f"first_seq must be an int in [0, {SEQ_MAX}], got {self.first_seq!r}")
        if type(self.max_datagram_bytes) is not int or self.max_datagram_bytes < 1:
            raise AtEncodeError(f"max_datagram_bytes must be a positive int, got {self.max_datagram_bytes!r}")
        self.next_seq = self.first_seq

    def encode(self, commands: Iterable[AtCommand]) -> list[bytes]:
        # A control tick sends one or two commands: no batching then, one datagram. next_seq is
        # an int in [0, SEQ_MAX + 1] (set only here and in __post_init__); a seq past SEQ_MAX
        # and a datagram over the limit leave the short path before anything is numbered.
        if commands.__class__ is list:
            n = len(commands)
            seq = self.next_seq
            if n == 1:
                try:  # REF, PCMD and CONFIG carry their template
                    wire = commands[0]._fmt % seq
                except AttributeError:
                    wire = _one(commands[0], seq)
                if len(wire) <= self.max_datagram_bytes and seq <= SEQ_MAX:
                    self.next_seq = seq + 1
                    return [wire]
            elif n == 2 and seq < SEQ_MAX:
                a, b = commands
                try:
                    wire = a._fmt % seq + b._fmt % (seq + 1)
                except AttributeError:
                    wire = _one(a, seq) + _one(b, seq + 1)
                if len(wire) <= self.max_datagram_bytes:
                    self.next_seq = seq + 2
                    return [wire]
        return self._encode_batch(commands)

    def _encode_batch(self, commands: Iterable[AtCommand]) -> list[bytes]:
        seq = self.next_seq
        wires: list[bytes] = []
        for cmd in commands:
            wire = encode_command(cmd, seq)
            if len(wire) > self.max_datagram_bytes:
                raise AtEncodeError(
                    f"AT*{cmd.name} is {len(wire)} bytes, over the {self.max_datagram_bytes}-byte datagram"
                )
            wires.append(wire)
            seq += 1
        datagrams: list[bytes] = []
        current: list[bytes] = []
        size = 0
        for wire in wires:
            if current and size + len(wire) > self.max_datagram_bytes:
                datagrams.append(b"".join(current))
                current, size = [], 0
            current.append(wire)
            size += len(wire)
        if current:
            datagrams.append(b"".join(current))
        self.next_seq = seq
        return datagrams

    def encode_config(self, key: str, value: str, ids: ConfigIds | None = None) -> list[bytes]:
        """Number and pack one ``AT*CONFIG`` (after its ``AT*CONFIG_IDS`` when ``ids`` is given),
        as :meth:`encode` of ``[ids, Config(key, value)]`` gives it, without building the Config:
        what the link sends a CONFIG with. Raises before numbering anything, as encode does."""
        if type(self) is not AtEncoder:
            # A subclass (the model backend's tap) sees every command as an object in encode().
            return self.encode([Config(key, value)] if ids is None else [ids, Config(key, value)])
        seq = self.next_seq
        if ids is None:
            # encode_config's fast path inline (one Python call less), else the function itself.
            mid = _CONFIG_MIDS.get(key) if type(key) is str else None
            if (
                mid is not None
                and type(value) is str
                and value.isascii()
                and (value.isalnum() or (value.isprintable() and '"' not in value))
            ):
                wire = f'AT*CONFIG={seq}{mid}{value}"\r'.encode()
            elif seq <= SEQ_MAX:
                wire = encode_config(key, value, seq)  # the module's function: checks, bytes
            else:
                wire = b""  # encode's way below
            if wire and len(wire) <= self.max_datagram_bytes and seq <= SEQ_MAX:
                self.next_seq = seq + 1
                return [wire]
        elif seq < SEQ_MAX:
            wire = _one(ids, seq) + encode_config(key, value, seq + 1)
            if len(wire) <= self.max_datagram_bytes:
                self.next_seq = seq + 2
                return [wire]
        # Past the limit (two datagrams, or the over-limit error) or past SEQ_MAX: encode's way.
        return self.encode([Config(key, value)] if ids is None else [ids, Config(key, value)])

    def reset(self, first_seq: int = 1) -> None:
        """Start numbering again (seq 1 always resets the drone's counter)."""
        self.first_seq = first_seq
        self.__post_init__()


# --- decoding -----------------------------------------------------------------------------------

_NAME_CHARS = frozenset("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_")


def _clip(token: str, limit: int = 40) -> str:
    """``repr`` of at most ``limit`` characters of a token: errors never copy a whole datagram."""
    return repr(token[:limit]) + ("..." if len(token) > limit else "")


def _parse_int(token: str, text: str, low: int = INT32_MIN, high: int = UINT32_MAX) -> int:
    t = token.strip(" \t")
    digits = t[1:] if t[:1] in ("-", "+") else t
    # int() alone would also take "1_0", " 5" or non-ASCII digits; the wire has only [0-9].
    if not (digits.isascii() and digits.isdigit()):
        raise AtDecodeError(f"expected an integer, got {_clip(token)}", text)
    # A 32-bit value has at most 10 significant digits: refuse longer ones before int(), which
    # raises past Python's digit limit (4300) and is quadratic below it.
    if len(digits.lstrip("0")) > 10:
        raise AtDecodeError(f"integer of {len(digits)} digits out of range [{low}, {high}]", text)
    value = int(t)
    if not low <= value <= high:
        raise AtDecodeError(f"integer {value} out of range [{low}, {high}]", text)
    return value


def _parse_float(token: str, text: str) -> float:
    return int32_to_float(_parse_int(token, text, INT32_MIN, UINT32_MAX))


def _parse_str(token: str, text: str) -> str:
    if len(token) < 2 or token[0] != '"' or token[-1] != '"':
        raise AtDecodeError(f"expected a quoted string, got {_clip(token)}", text)
    return token[1:-1]


def _split_args(rest: str, text: str) -> list[str]:
    if '"' not in rest:
        return rest.split(",")
    args: list[str] = []
    start = 0
    in_quote = False
    for i, ch in enumerate(rest):
        if ch == '"':
            in_quote = not in_quote
        elif ch == "," and not in_quote:
            args.append(rest[start:i])
            start = i + 1
    if in_quote:
        raise AtDecodeError("unterminated string", text)
    args.append(rest[start:])
    return args


def _arity(name: str, args: Sequence[str], n: int, text: str) -> None:
    if len(args) != n:
        raise AtDecodeError(f"AT*{name} takes {n} arguments after the sequence number, got {len(args)}", text)


def _dec_ref(a: Sequence[str], t: str) -> AtCommand:
    _arity("REF", a, 1, t)
    return Ref.from_value(_parse_int(a[0], t))


def _dec_pcmd(a: Sequence[str], t: str) -> AtCommand:
    _arity("PCMD", a, 5, t)
    f = [_parse_float(x, t) for x in a[1:]]
    return Pcmd(_parse_int(a[0], t, INT32_MIN, INT32_MAX), f[0], f[1], f[2], f[3])


def _dec_pcmd_mag(a: Sequence[str], t: str) -> AtCommand:
    _arity("PCMD_MAG", a, 7, t)
    f = [_parse_float(x, t) for x in a[1:]]
    return PcmdMag(_parse_int(a[0], t, INT32_MIN, INT32_MAX), f[0], f[1], f[2], f[3], f[4], f[5])


def _dec_ftrim(a: Sequence[str], t: str) -> AtCommand:
    _arity("FTRIM", a, 0, t)
    return Ftrim()


def _dec_comwdg(a: Sequence[str], t: str) -> AtCommand:
    _arity("COMWDG", a, 0, t)
    return Comwdg()


def _i32(x: str, t: str) -> int:
    return _parse_int(x, t, INT32_MIN, INT32_MAX)


def _dec_calib(a: Sequence[str], t: str) -> AtCommand:
    _arity("CALIB", a, 1, t)
    return Calib(_i32(a[0], t))


def _dec_config(a: Sequence[str], t: str) -> AtCommand:
    _arity("CONFIG", a, 2, t)
    return Config(_parse_str(a[0], t), _parse_str(a[1], t))


def _dec_config_ids(a: Sequence[str], t: str) -> AtCommand:
    _arity("CONFIG_IDS", a, 3, t)
    return ConfigIds(_parse_str(a[0], t), _parse_str(a[1], t), _parse_str(a[2], t))


def _dec_ctrl(a: Sequence[str], t: str) -> AtCommand:
    # cvdrone and afParrotSdk2 send `AT*CTRL=n,0` without the second field.
    if len(a) == 1:
        return Ctrl(_i32(a[0], t))
    _arity("CTRL", a, 2, t)
    return Ctrl(_i32(a[0], t), _i32(a[1], t))


def _dec_led(a: Sequence[str], t: str) -> AtCommand:
    _arity("LED", a, 3, t)
    return Led(_i32(a[0], t), _parse_float(a[1], t), _i32(a[2], t))


def _dec_anim(a: Sequence[str], t: str) -> AtCommand:
    _arity("ANIM", a, 2, t)
    return Anim(_i32(a[0], t), _i32(a[1], t))


def _dec_pmode(a: Sequence[str], t: str) -> AtCommand:
    _arity("PMODE", a, 1, t)
    return Pmode(_i32(a[0], t))


def _dec_misc(a: Sequence[str], t: str) -> AtCommand:
    _arity("MISC", a, 4, t)
    return Misc(*(_i32(x, t) for x in a))


def _dec_pwm(a: Sequence[str], t: str) -> AtCommand:
    _arity("PWM", a, 4, t)
    return Pwm(*(_i32(x, t) for x in a))


_DECODERS: dict[str, Callable[[Sequence[str], str], AtCommand]] = {
    "REF": _dec_ref,
    "PCMD": _dec_pcmd,
    "PCMD_MAG": _dec_pcmd_mag,
    "FTRIM": _dec_ftrim,
    "CALIB": _dec_calib,
    "CONFIG": _dec_config,
    "CONFIG_IDS": _dec_config_ids,
    "COMWDG": _dec_comwdg,
    "CTRL": _dec_ctrl,
    "LED": _dec_led,
    "ANIM": _dec_anim,
    "PMODE": _dec_pmode,
    "MISC": _dec_misc,
    "PWM": _dec_pwm,
}


def decode_command(text: str) -> SequencedCommand:
    """Read one command (terminator optional); raises ``AtDecodeError`` (``AtUnknownCommandError``
    for a well-formed command of an unknown name)."""
    t = text.strip(" \t\r\n\x00")
    if not t.startswith("AT*"):
        raise AtDecodeError("not an AT command (must start with 'AT*')", text)
    eq = t.find("=", 3)
    if eq < 0:
        raise AtDecodeError("missing '=' and sequence number", text)
    name = t[3:eq]
    if not name or len(name) > 16 or not _NAME_CHARS.issuperset(name):
        raise AtDecodeError(f"bad command name {_clip(name)}", text)
    args = _split_args(t[eq + 1 :], text)
    if len(args) > 1 and args[-1] == "":
        args.pop()  # a trailing comma (cvdrone's `AT*FTRIM=5,`)
    seq = _parse_int(args[0], text, 0, SEQ_MAX)
    decoder = _DECODERS.get(name)
    if decoder is None:
        raise AtUnknownCommandError(name, text)
    try:
        command = decoder(args[1:], text)
    except AtEncodeError as exc:
        # A value the codec refuses to hold (NaN speed, non-ASCII string) is a bad input here.
        raise AtDecodeError(str(exc), text) from exc
    return SequencedCommand(seq, command)


def _split_commands(piece: str) -> list[str]:
    """Split a terminator-free piece at every ``AT*`` outside quotes (commands glued together)."""
    if piece.find("AT*", 1) < 0:
        return [piece]
    parts: list[str] = []
    start = 0
    in_quote = False
    i = 0
    n = len(piece)
    while i < n:
        ch = piece[i]
        if ch == '"':
            in_quote = not in_quote
        elif not in_quote and i > start and ch == "A" and piece.startswith("AT*", i):
            parts.append(piece[start:i])
            start = i
        i += 1
    parts.append(piece[start:])
    return parts


def decode_datagram(data: bytes) -> AtDatagram:
    """Every command of one datagram; never raises.

    Terminators CR, LF, CRLF and NUL are all accepted, blank pieces (a bare ``\\r``) skipped,
    unknown commands skipped and listed in ``unknown``, unreadable ones reported in ``errors``.
    """
    try:
        text = bytes(data).decode("utf-8", errors="replace")
    except TypeError:
        return AtDatagram(errors=(AtDecodeError(f"datagram must be bytes, got {type(data).__name__}"),))
    commands: list[SequencedCommand] = []
    errors: list[AtDecodeError] = []
    unknown: list[str] = []
    for line in text.replace("\n", "\r").replace("\x00", "\r").split("\r"):
        line = line.strip(" \t")
        if not line:
            continue
        for piece in _split_commands(line):
            try:
                commands.append(decode_command(piece))
            except AtUnknownCommandError as exc:
                unknown.append(exc.name)
            except AtDecodeError as exc:
                errors.append(exc)
            except (ValueError, TypeError, ArithmeticError, RecursionError) as exc:
                # The promise is "never raises": a defect in one command's decoder must cost that
                # command, not the emulator (the fuzz suite hunts these down).
                errors.append(AtDecodeError(f"undecodable ({type(exc).__name__})", piece))
    return AtDatagram(tuple(commands), tuple(errors), tuple(unknown))
