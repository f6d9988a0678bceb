"""The AR.Drone 2.0 firmware's observable behaviour, over decoded AT commands (sans-I/O).

What the real drone does, as far as clients can see it (reference §2, §3.1, §4, §8): the flight
state machine driven by REF bits 9 (start) and 8 (select/emergency) and by PCMD, the AT sequence
number rule, the communication watchdog (bit 30 after 250 ms without commands, hover) and the
link loss after 2 s (bit 13, sequence reset, navdata stopped until re-triggered), bootstrap / demo /
full navdata modes, the CONFIG acknowledgement bit 6, the configuration store answering CTRL 4,
battery low and critical. Every method that depends on time takes ``now`` (seconds); nothing here
reads a clock. The vehicle dynamics are elsewhere: :meth:`Firmware.step` turns the firmware's state
into a :class:`~sim_backend.models.VehicleInput` for the model and reads back a
:class:`VehicleFeedback`.
"""

from __future__ import annotations

import enum
import math
import re
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from ardrone_proto import config as cfgtext
from ardrone_proto.at import (
    INT32_MAX,
    INT32_MIN,
    SEQ_MAX,
    UINT32_MAX,
    AtDatagram,
    Calib,
    Comwdg,
    Config,
    ConfigIds,
    Ctrl,
    Ftrim,
    Pcmd,
    PcmdMag,
    Ref,
    SequencedCommand,
    decode_datagram,
)
from ardrone_proto.constants import (
    NAVDATA_OPTION_DEMO_MASK,
    ArdroneState,
    CtrlMode,
    CtrlState,
    PcmdFlag,
)
from ardrone_proto.constants import NAVDATA_OPTION_FULL_MASK as NAVDATA_FULL_MASK
from ardrone_proto.errors import AtDecodeError, AtEncodeError, ConfigTextError
from sim_backend.models.common import VehicleInput, VehicleLimits


class NavdataMode(enum.Enum):
    BOOTSTRAP = "bootstrap"  # header + checksum only, until general:navdata_demo is written
    DEMO = "demo"  # 15 Hz, state bit 10
    FULL = "full"  # 200 Hz


# Minor states (SDK control_states.h), the ones this firmware produces.
class FlyingMinor(enum.IntEnum):
    OK = 0
    COMBINED_YAW = 4


class HoveringMinor(enum.IntEnum):
    OK = 0
    LOST_COM = 8
    MAGNETO_CALIB = 12


class TakeoffMinor(enum.IntEnum):
    GROUND = 0
    AUTO = 1


# Bits a healthy, idle AR.Drone 2.0 always shows (altitude control, camera ready, PIC version ok,
# AT-codec / navdata / video / acquisition threads on): real landed state 0x4F8000D0 minus the
# ack (6) and watchdog (30) bits.
IDLE_STATE = (
    ArdroneState.ALTITUDE
    | ArdroneState.CAMERA
    | ArdroneState.PIC_VERSION
    | ArdroneState.ATCODEC_THREAD_ON
    | ArdroneState.NAVDATA_THREAD_ON
    | ArdroneState.VIDEO_THREAD_ON
    | ArdroneState.ACQ_THREAD_ON
)


# Enum members as plain class attributes: on Python 3.11 a member lookup such as
# ``CtrlState.FLYING`` goes through the enum's descriptor (~0.5 us, ten times a plain
# attribute), and every 5 ms physics tick reads several. Same objects, cheaper to reach.
class _CtrlState:
    FLYING = CtrlState.FLYING
    HOVERING = CtrlState.HOVERING
    LANDED = CtrlState.LANDED
    TRANS_GOTOFIX = CtrlState.TRANS_GOTOFIX
    TRANS_LANDING = CtrlState.TRANS_LANDING
    TRANS_TAKEOFF = CtrlState.TRANS_TAKEOFF


class _HoveringMinor:
    LOST_COM = HoveringMinor.LOST_COM
    MAGNETO_CALIB = HoveringMinor.MAGNETO_CALIB
    OK = HoveringMinor.OK


class _TakeoffMinor:
    AUTO = TakeoffMinor.AUTO
    GROUND = TakeoffMinor.GROUND


class _FlyingMinor:
    COMBINED_YAW = FlyingMinor.COMBINED_YAW
    OK = FlyingMinor.OK


class _NavdataMode:
    BOOTSTRAP = NavdataMode.BOOTSTRAP
    DEMO = NavdataMode.DEMO
    FULL = NavdataMode.FULL


_CONFIG_COMMANDS = (ConfigIds, Config)  # a tuple: ``ConfigIds | Config`` builds a union per command

# PCMD flag bits as plain ints: int & IntFlag builds a new flag object (~2 us per PCMD).
_PCMD_PROGRESSIVE = int(PcmdFlag.PROGRESSIVE)
_PCMD_COMBINED_YAW = int(PcmdFlag.COMBINED_YAW)

_AIRBORNE = frozenset(
    {_CtrlState.TRANS_TAKEOFF, _CtrlState.HOVERING, _CtrlState.FLYING, _CtrlState.TRANS_GOTOFIX}
)
_MOTORS_ON = _AIRBORNE | {_CtrlState.TRANS_LANDING}
_DEFAULT_IDS = "00000000"

# The state word's bits as plain ints: :attr:`Firmware.state_word` runs for every navdata packet
# and IntFlag arithmetic costs about a microsecond per operation.
_S_IDLE = int(IDLE_STATE)
_S_FLY = int(ArdroneState.FLY)
_S_START = int(ArdroneState.USER_FEEDBACK_START)
_S_COMMAND = int(ArdroneState.COMMAND)
_S_BOOTSTRAP_SET = int(ArdroneState.NAVDATA_BOOTSTRAP | ArdroneState.NAVDATA_DEMO)
_S_BOOTSTRAP_CLEAR = int(ArdroneState.CAMERA)
_S_DEMO = int(ArdroneState.NAVDATA_DEMO)
_S_COM_LOST = int(ArdroneState.COM_LOST)
_S_VBAT_LOW = int(ArdroneState.VBAT_LOW)
_S_ANGLES = int(ArdroneState.ANGLES_OUT_OF_RANGE)
_S_WATCHDOG = int(ArdroneState.COM_WATCHDOG)
_S_EMERGENCY = int(ArdroneState.EMERGENCY)

# Keys of the memoised constant vehicle inputs (Firmware._vehicle_input).
_VI_OFF, _VI_TAKEOFF, _VI_LANDING, _VI_CALIB, _VI_HOVER = range(5)
_VI_PCMD_MEMO_MAX = 256
_AT_MEMO_MAX = 4096  # decoded AT commands kept by Firmware._decode_at
AT_MAX_DATAGRAM_BYTES = 1024  # the firmware's AT datagram limit (reference section 2.1)
_COMBINED_YAW_LEVEL = 1 << 1  # control:control_level bit CONTROL_LEVEL_COMBINED_YAW (= 1, shifted)


@dataclass(frozen=True)
class FirmwareConfig:
    """Timings and thresholds of the emulated firmware (defaults from reference §2.2, §8)."""

    watchdog_s: float = 0.25  # general:com_watchdog: "fixed delay of 250 ms" -> hover
    link_loss_s: float = 2.0  # no AT for > 2 s: client gone
    takeoff_altitude_m: float = 1.0  # TRANS_TAKEOFF ends in HOVERING at about 1 m
    takeoff_gaz: float = 1.0
    takeoff_timeout_s: float = 6.0
    landing_gaz: float = -0.7
    vbat_low_percent: float = 20.0
    vbat_critical_percent: float = 10.0
    angles_out_of_range_rad: float = math.radians(70.0)
    calib_duration_s: float = 3.0
    calib_yaw: float = 0.5

    def __post_init__(self) -> None:
        for name in ("watchdog_s", "link_loss_s", "takeoff_altitude_m", "takeoff_timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        if self.link_loss_s <= self.watchdog_s:
            raise ValueError("link_loss_s: must be longer than watchdog_s")
        if not 0 <= self.vbat_critical_percent <= self.vbat_low_percent <= 100:
            raise ValueError("vbat_low_percent: need 0 <= critical <= low <= 100")


@dataclass(frozen=True)
class VehicleFeedback:
    """What the firmware reads back from the vehicle each step."""

    altitude_m: float
    landed: bool
    battery_percent: float
    roll_rad: float = 0.0
    pitch_rad: float = 0.0


@dataclass(frozen=True)
class FirmwareCounters:
    datagrams: int
    commands: int
    accepted: int
    dropped_seq: int
    decode_errors: int
    unknown: int
    takeoffs_refused: int
    configs_ignored: int
    link_losses: int
    ftrims: int
    calibrations: int
    oversize: int = 0


def _is_true(text: str) -> bool:
    return text.strip().upper() == "TRUE"


class ConfigStore:
    """The drone's configuration: every key of ``CONFIG_KEYS`` with its default, as dump text."""

    def __init__(self, overrides: Mapping[str, str] | None = None) -> None:
        self._values: dict[str, str] = {
            key: cfgtext.format_value(key, spec.default) for key, spec in cfgtext.CONFIG_KEYS.items()
        }
        for key, value in (overrides or {}).items():
            self._values[key] = self._canonical(key, value)
        # Bumped by every change: values derived from the store are cached against it.
        self.version = 0
        self._dump: tuple[int, bytes] | None = None

    @staticmethod
    def _canonical(key: str, text: str) -> str:
        return cfgtext.format_value(key, cfgtext.parse_value(key, text))

    def __contains__(self, key: object) -> bool:
        return key in self._values

    def get(self, key: str) -> str:
        return self._values[key]

    def items(self) -> list[tuple[str, str]]:
        return list(self._values.items())

    def writable(self, key: str, custom_active: bool) -> bool:
        spec = cfgtext.CONFIG_KEYS.get(key)
        if spec is None:
            return False
        # Keys read-only in the default configuration become writable once a custom
        # application/session is active; the truly read-only ones stay read-only (reference §6).
        return spec.writable_in_custom if custom_active else spec.writable_in_default

    def set(self, key: str, text: str) -> bool:
        """Store a value; ``False`` if the text is not a valid value of the key or out of the
        range the firmware accepts for it (``CONFIG_RANGES``)."""
        try:
            canonical = self._canonical(key, text)
            bounds = CONFIG_RANGES.get(key)
            if bounds is not None:
                value = cfgtext.parse_value(key, canonical)
                if not isinstance(value, int | float) or not bounds[0] <= float(value) <= bounds[1]:
                    return False
        except (ConfigTextError, ValueError, TypeError):
            return False
        self._values[key] = canonical
        self.version += 1
        return True

    def dump(self) -> bytes:
        # Cached per version: a flood of CTRL 4 (config dump requests) must not cost ~1 ms each.
        cached = self._dump
        if cached is not None and cached[0] == self.version:
            return cached[1]
        data = cfgtext.format_config_dump(self.items())
        self._dump = (self.version, data)
        return data

    def custom_list(self, ids: tuple[str, str, str]) -> bytes:
        """The CTRL 6 answer: the custom configurations that exist (the active non-default ids)."""
        session, profile, application = ids

        def entries(ident: str, desc_key: str) -> tuple[cfgtext.CustomConfigEntry, ...]:
            if ident == _DEFAULT_IDS:
                return ()
            return (cfgtext.CustomConfigEntry(ident, self._values.get(desc_key, "")),)

        return cfgtext.format_custom_config_list(
            cfgtext.CustomConfigList(
                applis=entries(application, "custom:application_desc"),
                profiles=entries(profile, "custom:profile_desc"),
                sessions=entries(session, "custom:session_desc"),
            )
        )


# The ranges the firmware accepts (reference section 6, "range" column); a CONFIG outside them is
# ignored like an unparsable one, so a hostile client cannot store an absurd limit.
# Zero is refused too: the vehicle model needs a positive limit (VehicleLimits), and a zero tilt or
# ceiling is not a flight. 0.53 rad lets 30 degrees (0.5236) through.
_LIMIT_RANGES: dict[str, tuple[float, float]] = {
    "euler_angle_max": (0.001, 0.53),
    "control_vz_max": (200.0, 2000.0),
    "control_yaw": (0.7, 6.11),
}
CONFIG_RANGES: dict[str, tuple[float, float]] = {
    # 2.0 firmware: "any value", 100000 is about unlimited; negative or past 100 km is absurd.
    "control:altitude_max": (1.0, 100_000.0),
    "control:altitude_min": (0.0, 100_000.0),
    **{
        f"control:{variant}{name}": bounds
        for name, bounds in _LIMIT_RANGES.items()
        for variant in ("", "indoor_", "outdoor_")
    },
}


_new = object.__new__


# PCMD arguments the direct read takes: five plain decimal ints (ASCII digits, at most 10, an
# optional minus sign); anything else (a '+', spaces, 11 digits) goes through the codec.
_PLAIN_PCMD_ARGS = re.compile(r"-?[0-9]{1,10}(?:,-?[0-9]{1,10}){4}")
_U32X4 = struct.Struct("<4I")
_F32X4 = struct.Struct("<4f")


def _plain_pcmd(args: str) -> Pcmd | None:
    """``AT*PCMD``'s decoding (``flag,roll,pitch,gaz,yaw`` as the at codec reads them: the flag an
    int32, the values float32 bit patterns in the signed or unsigned spelling) for arguments that
    are plain ``-?[0-9]{1,10}`` in range; None for anything else, which the codec then reads (and
    reports)."""
    if _PLAIN_PCMD_ARGS.fullmatch(args) is None:
        return None
    flag, roll, pitch, gaz, yaw = map(int, args.split(","))
    if not (
        INT32_MIN <= flag <= INT32_MAX
        and INT32_MIN <= roll <= UINT32_MAX
        and INT32_MIN <= pitch <= UINT32_MAX
        and INT32_MIN <= gaz <= UINT32_MAX
        and INT32_MIN <= yaw <= UINT32_MAX
    ):
        return None
    # int32_to_float of each, in one pack and unpack.
    values = _F32X4.unpack(
        _U32X4.pack(roll & UINT32_MAX, pitch & UINT32_MAX, gaz & UINT32_MAX, yaw & UINT32_MAX)
    )
    try:
        return Pcmd(flag, *values)
    except (AtDecodeError, AtEncodeError):  # a NaN or infinite value: the codec's error path
        return None


class Firmware:
    """The drone's state machine over AT commands; pure, every time-dependent call takes ``now``."""

    def __init__(
        self, config: FirmwareConfig | None = None, drone_config: Mapping[str, str] | None = None
    ) -> None:
        self.config = config if config is not None else FirmwareConfig()
        self.store = ConfigStore(drone_config)
        self.major = _CtrlState.LANDED
        self.minor = 0
        self.emergency = False
        self.navdata_mode = _NavdataMode.BOOTSTRAP
        self.streaming = False  # navdata flows to the last trigger's source
        self._ack = False
        self._start_seen = False  # REF bit 9 as last seen (echoed in state bit 5)
        self._select_prev = False  # REF bit 8 as last seen: the first REF counts as from 0
        self._start_release_needed = False  # bit 9 must be seen at 0 before it takes off again
        self._last_seq: int | None = None
        self._last_at: float | None = None
        self._watchdog = True  # a fresh drone shows bit 30 until the first command
        self._link_lost = False
        self._pcmd: Pcmd | None = None
        self._phase_start = 0.0
        self._calib_until: float | None = None
        self._battery = 100.0
        self._angles_bad = False
        self._ids = (_DEFAULT_IDS, _DEFAULT_IDS, _DEFAULT_IDS)  # session, profile, application
        self._ids_pending = False  # a CONFIG_IDS with the current ids just came
        self._control_out: list[bytes] = []
        self.limits_dirty = True  # take_limits_change() has new limits (read per tick)
        # Derived from the store, valid while store.version is the recorded one (-1: never).
        self._limits_cache: VehicleLimits | None = None
        self._limits_version = -1
        self._options_cache = NAVDATA_OPTION_DEMO_MASK
        self._options_version = -1
        # Vehicle inputs repeat for long stretches: built once (validated) and handed out again.
        self._vi_const: dict[int, VehicleInput] = {}
        self._vi_pcmd: dict[tuple[str, bool, bool], VehicleInput] = {}
        self._vi_last: tuple[Pcmd, bool, bool, VehicleInput] | None = None  # (pcmd, capped, combined, vi)
        self._at_memo: dict[tuple[str, str | None], Any] = {}  # (AT*NAME, args) -> command (_decode_at)
        self._c = dict.fromkeys(
            (
                "datagrams",
                "commands",
                "accepted",
                "dropped_seq",
                "decode_errors",
                "unknown",
                "takeoffs_refused",
                "configs_ignored",
                "link_losses",
                "ftrims",
                "calibrations",
                "oversize",
            ),
            0,
        )
        self._level_cache = 0
        self._level_version = -1
        # general:navdata_options set by a client (or given in the initial configuration)
        self._options_written = "general:navdata_options" in (drone_config or {})

    # --- inputs ---------------------------------------------------------------------------

    def receive_at(self, data: bytes, now: float) -> AtDatagram:
        """One datagram received on UDP 5556 at ``now``; returns what was decoded.

        A datagram over 1024 bytes is rejected entirely, as the firmware does (Developer Guide:
        max 1024 bytes per AT datagram, a longer one is dropped), and counted in ``oversize``.
        """
        self._c["datagrams"] += 1
        if len(data) > AT_MAX_DATAGRAM_BYTES:
            self._c["oversize"] += 1
            return decode_datagram(b"")
        dgram = self._decode_at(data)
        self._c["decode_errors"] += len(dgram.errors)
        self._c["unknown"] += len(dgram.unknown)
        if dgram.commands or dgram.unknown:
            self._traffic(now)
        for sc in dgram.commands:
            self.handle_command(sc, now)
        return dgram

    def _decode_at(self, data: bytes) -> AtDatagram:
        """``decode_datagram(data)``; a datagram of plain commands each seen before (the same text
        but for the sequence number) is rebuilt from a memo of their (frozen) commands instead.

        Only the simple shape takes the shortcut: ASCII, no quotes, no glued commands, every command
        ``AT*NAME=<decimal seq>[,<args>]``. Its decoding is ``SequencedCommand(int(seq),
        f(NAME, args))`` (decode_command reads the sequence number apart from the arguments), so a
        memo of ``f`` on ``(NAME, args)`` filled from full decodes gives the same datagram. Anything
        else, and any command not in the memo, goes through ``decode_datagram``."""
        try:
            text = bytes(data).decode("ascii")
        except (UnicodeDecodeError, TypeError):
            return decode_datagram(data)
        if '"' in text:
            return decode_datagram(data)
        memo = self._at_memo
        keys: list[tuple[str, str | None]] = []
        seqs: list[int] = []
        hits: list[Any] = []
        complete = True  # every command so far found in the memo
        for line in text.replace("\n", "\r").replace("\x00", "\r").split("\r"):
            line = line.strip(" \t")
            if not line:
                continue
            eq = line.find("=", 3)
            if eq < 0 or not line.startswith("AT*") or line.find("AT*", 1) >= 0:
                return decode_datagram(data)
            comma = line.find(",", eq + 1)
            seq_text = line[eq + 1 :] if comma < 0 else line[eq + 1 : comma]
            if not (0 < len(seq_text) <= 10 and seq_text.isdigit()):  # ASCII already
                return decode_datagram(data)
            seq = int(seq_text)
            if seq > SEQ_MAX:
                return decode_datagram(data)
            key = (line[:eq], None if comma < 0 else line[comma + 1 :])
            keys.append(key)
            seqs.append(seq)
            if complete:
                command = memo.get(key)
                if command is None and key[0] == "AT*PCMD" and key[1] is not None:
                    # A progressive PCMD with new values (most are): read directly, then kept.
                    command = _plain_pcmd(key[1])
                    if command is not None:
                        if len(memo) >= _AT_MEMO_MAX:
                            memo.clear()
                        memo[key] = command
                if command is None:
                    # A new command: decoded alone (decode_datagram reads lines independently, so
                    # this is its part of the whole datagram's result); one clean command is kept.
                    alone = decode_datagram(line.encode("ascii"))
                    if len(alone.commands) == 1 and not alone.errors and not alone.unknown:
                        sc = alone.commands[0]
                        if sc.seq == seq:
                            command = sc.command
                            if len(memo) >= _AT_MEMO_MAX:
                                memo.clear()
                            memo[key] = command
                if command is None:
                    complete = False
                else:
                    hits.append(command)
        if complete and keys:
            # Built with their instance dicts filled directly (frozen dataclasses; the same objects).
            commands = []
            for q, c in zip(seqs, hits, strict=True):
                sc = _new(SequencedCommand)
                sc.__dict__.update(seq=q, command=c)
                commands.append(sc)
            dgram = _new(AtDatagram)
            dgram.__dict__.update(commands=tuple(commands), errors=(), unknown=())
            return dgram
        dgram = decode_datagram(data)
        if not dgram.errors and not dgram.unknown and len(dgram.commands) == len(keys):
            if len(memo) + len(keys) > _AT_MEMO_MAX:
                memo.clear()
            for key, seq, sc in zip(keys, seqs, dgram.commands, strict=True):
                if sc.seq == seq:
                    memo[key] = sc.command
        return dgram

    def receive_commands(self, commands: Iterable[SequencedCommand], now: float) -> None:
        """Already-decoded commands, as if they came in one datagram."""
        cmds = list(commands)
        if cmds:
            self._traffic(now)
        for sc in cmds:
            self.handle_command(sc, now)

    def navdata_trigger(self, now: float) -> None:
        """Any datagram on UDP 5554: (re)start the stream. A re-trigger never resets the sequence."""
        del now  # the stream's timing is the emulator's; kept for a uniform signature
        self.streaming = True

    def handle_command(self, sc: SequencedCommand, now: float) -> bool:
        """Apply one command if the sequence rule accepts it; returns whether it was executed."""
        self._c["commands"] += 1
        seq = sc.seq
        # Rule accepting every client (reference §2.2): seq > last, or seq <= 1 (a reset;
        # node-ar-drone starts at 0, the SDK at 1).
        if self._last_seq is not None and seq > 1 and seq <= self._last_seq:
            self._c["dropped_seq"] += 1
            return False
        self._last_seq = seq
        self._c["accepted"] += 1
        cmd = sc.command
        if not isinstance(cmd, _CONFIG_COMMANDS):
            self._ids_pending = False
        if isinstance(cmd, Ref):
            self._on_ref(cmd, now)
        elif isinstance(cmd, Pcmd):
            self._on_pcmd(cmd)
        elif isinstance(cmd, PcmdMag):
            self._on_pcmd(Pcmd(cmd.flag, cmd.roll, cmd.pitch, cmd.gaz, cmd.yaw))
        elif isinstance(cmd, Config):
            self._on_config(cmd)
        elif isinstance(cmd, ConfigIds):
            self._ids_pending = (cmd.session.lower(), cmd.profile.lower(), cmd.application.lower()) == (
                tuple(i.lower() for i in self._ids)
            )
        elif isinstance(cmd, Ctrl):
            self._on_ctrl(cmd)
        elif isinstance(cmd, Ftrim):
            if self.major == _CtrlState.LANDED and not self.emergency:
                self._c["ftrims"] += 1
        elif isinstance(cmd, Calib):
            if self.major in (_CtrlState.HOVERING, _CtrlState.FLYING) and cmd.device == 0:
                self._c["calibrations"] += 1
                self._calib_until = now + self.config.calib_duration_s
                self._set_state(_CtrlState.HOVERING, _HoveringMinor.MAGNETO_CALIB, now)
        elif isinstance(cmd, Comwdg):
            pass  # its effect (watchdog cleared) is that of any traffic, done in _traffic
        # LED, ANIM, PMODE, MISC, PWM: accepted, no visible effect in this emulator.
        return True

    def observe_battery(self, percent: float) -> None:
        """The battery level before the first :meth:`step` (the drone knows it from boot)."""
        self._battery = percent

    # --- time -----------------------------------------------------------------------------

    def step(self, now: float, feedback: VehicleFeedback) -> VehicleInput:
        """Advance timers and transitions to ``now`` given the vehicle's state; the model's input."""
        return self.step_values(
            now,
            feedback.altitude_m,
            feedback.landed,
            feedback.battery_percent,
            feedback.roll_rad,
            feedback.pitch_rad,
        )

    def step_values(
        self,
        now: float,
        altitude_m: float,
        landed: bool,
        battery_percent: float,
        roll_rad: float = 0.0,
        pitch_rad: float = 0.0,
    ) -> VehicleInput:
        """:meth:`step` with the :class:`VehicleFeedback` fields as arguments (the emulator's tick).

        The returned input is shared while it stays the same (it is frozen).
        """
        cfg = self.config
        self._battery = battery_percent
        last_at = self._last_at
        if last_at is not None:
            idle = now - last_at
            self._watchdog = idle > cfg.watchdog_s
            if idle > cfg.link_loss_s and not self._link_lost:
                self._link_lost = True
                self._c["link_losses"] += 1
                self._last_seq = None  # "reset every time a client disconnects from the AT port"
                self.streaming = False  # stops all communication until the client re-triggers
                if self.major in (_CtrlState.HOVERING, _CtrlState.FLYING):
                    self._set_state(_CtrlState.HOVERING, _HoveringMinor.LOST_COM, now)
        if self._watchdog and self.major == _CtrlState.FLYING:
            self._pcmd = None
            self._set_state(_CtrlState.HOVERING, _HoveringMinor.OK, now)
        # max(|roll|, |pitch|) with max()'s own rule (the first wins unless the second is larger).
        a_roll = abs(roll_rad)
        a_pitch = abs(pitch_rad)
        angles_bad = (a_pitch if a_pitch > a_roll else a_roll) > cfg.angles_out_of_range_rad
        if angles_bad:
            if self.major in _MOTORS_ON and not self.emergency:
                self._angles_bad = True
                self._enter_emergency(now)
        else:
            self._angles_bad = False
        major = self.major
        if (
            major in _AIRBORNE
            and battery_percent <= cfg.vbat_critical_percent
            and major != _CtrlState.TRANS_LANDING
        ):
            self._start_release_needed = True  # a held start bit must not take off again
            self._set_state(_CtrlState.TRANS_LANDING, 0, now)
            major = self.major
        if major == _CtrlState.TRANS_TAKEOFF:
            if self.minor == _TakeoffMinor.GROUND and not landed:
                self.minor = _TakeoffMinor.AUTO
            reached = altitude_m >= cfg.takeoff_altitude_m
            if reached or now - self._phase_start > cfg.takeoff_timeout_s:
                self._set_state(_CtrlState.HOVERING, _HoveringMinor.OK, now)
        elif major == _CtrlState.TRANS_LANDING and landed:
            self._set_state(_CtrlState.LANDED, 0, now)
        if self._calib_until is not None and now >= self._calib_until:
            self._calib_until = None
            if self.major == _CtrlState.HOVERING and self.minor == _HoveringMinor.MAGNETO_CALIB:
                self.minor = _HoveringMinor.OK
        return self._vehicle_input(altitude_m)

    def _vehicle_input(self, altitude_m: float) -> VehicleInput:
        major = self.major
        pcmd = self._pcmd
        if major == _CtrlState.FLYING and pcmd is not None and not self.emergency:
            return self._pcmd_input(pcmd, altitude_m)  # the common case, tested first (same result)
        if self.emergency or major not in _MOTORS_ON:
            key = _VI_OFF
        elif major == _CtrlState.TRANS_TAKEOFF:
            key = _VI_TAKEOFF
        elif major == _CtrlState.TRANS_LANDING:
            key = _VI_LANDING
        elif major == _CtrlState.HOVERING:
            key = _VI_CALIB if self.minor == _HoveringMinor.MAGNETO_CALIB else _VI_HOVER
        elif self._pcmd is None:
            key = _VI_HOVER
        else:
            return self._pcmd_input(self._pcmd, altitude_m)
        vi = self._vi_const.get(key)
        if vi is None:
            vi = self._vi_const[key] = self._constant_input(key)
        return vi

    def _constant_input(self, key: int) -> VehicleInput:
        cfg = self.config
        if key == _VI_OFF:
            return VehicleInput(0.0, 0.0, 0.0, 0.0, hover=False, motors_on=False)
        if key == _VI_TAKEOFF:
            return VehicleInput(0.0, 0.0, cfg.takeoff_gaz, 0.0, hover=False, motors_on=True)
        if key == _VI_LANDING:
            return VehicleInput(0.0, 0.0, cfg.landing_gaz, 0.0, hover=False, motors_on=True)
        if key == _VI_CALIB:
            return VehicleInput(0.0, 0.0, 0.0, cfg.calib_yaw, hover=False, motors_on=True)
        return VehicleInput(0.0, 0.0, 0.0, 0.0, hover=True, motors_on=True)

    def _pcmd_input(self, pcmd: Pcmd, altitude_m: float) -> VehicleInput:
        """The input of a progressive PCMD, memoised on its wire values and the altitude cap."""
        capped = pcmd.gaz > 0 and altitude_m >= self.limits.altitude_max_m
        combined = self.control_level & _COMBINED_YAW_LEVEL != 0
        # The same (frozen) command object as the last tick, same cap and level: the same input
        # (the common case: a PCMD is repeated for many ticks until the next one arrives).
        last = self._vi_last
        if last is not None and last[0] is pcmd and last[1] == capped and last[2] == combined:
            return last[3]
        # The wire text is the exact float32 bit patterns of flag and values (the sign of a zero
        # included), which is all the input depends on besides the cap.
        key = (pcmd.wire_args(), capped, combined)
        vi = self._vi_pcmd.get(key)
        if vi is None:
            gaz = 0.0 if capped else pcmd.gaz  # control:altitude_max caps the climb
            yaw = pcmd.yaw
            if self._combined_yaw(pcmd):
                yaw = max(-1.0, min(1.0, yaw + pcmd.roll))  # roll also yaws, like an aeroplane
            # Built with its dict filled directly: the values are the PCMD's, already finite and
            # within [-1, 1] (Pcmd checks them; the yaw is clamped above), which is all that
            # VehicleInput's __post_init__ would check and clamp. The same object.
            vi = _new(VehicleInput)
            vi.__dict__.update(
                roll=pcmd.roll, pitch=pcmd.pitch, gaz=gaz, yaw=yaw, hover=False, motors_on=True
            )
            if len(self._vi_pcmd) >= _VI_PCMD_MEMO_MAX:
                self._vi_pcmd.clear()
            self._vi_pcmd[key] = vi
        self._vi_last = (pcmd, capped, combined, vi)
        return vi

    def next_deadline(self) -> float:
        """When the watchdog or the link loss will fire if nothing comes (``inf`` if neither)."""
        if self._last_at is None:
            return math.inf
        if not self._watchdog:
            return self._last_at + self.config.watchdog_s
        if not self._link_lost:
            return self._last_at + self.config.link_loss_s
        return math.inf

    # --- outputs --------------------------------------------------------------------------

    @property
    def state(self) -> ArdroneState:
        """The navdata header's state word, every bit derived from the current state."""
        return ArdroneState(self.state_word)

    @property
    def state_word(self) -> int:
        """:attr:`state` as a plain int (what the navdata header carries; cheap, per packet)."""
        s = _S_IDLE
        if self.emergency:
            s |= _S_EMERGENCY
        elif self.major in _MOTORS_ON:
            s |= _S_FLY
        if self._start_seen:
            s |= _S_START
        if self._ack:
            s |= _S_COMMAND
        mode = self.navdata_mode
        if mode is _NavdataMode.BOOTSTRAP:
            # The real bootstrap word 0x4F800C10 carries the demo bit too, not yet camera-ready.
            s = (s & ~_S_BOOTSTRAP_CLEAR) | _S_BOOTSTRAP_SET
        elif mode is _NavdataMode.DEMO:
            s |= _S_DEMO
        if self._link_lost:
            s |= _S_COM_LOST
        if self._battery < self.config.vbat_low_percent:
            s |= _S_VBAT_LOW
        if self._angles_bad:
            s |= _S_ANGLES
        if self._watchdog:
            s |= _S_WATCHDOG
        return s

    @property
    def ctrl_state(self) -> int:
        """Demo ``ctrl_state``: (major << 16) | minor."""
        return (int(self.major) << 16) | int(self.minor)

    @property
    def navdata_options(self) -> int:
        """The ``general:navdata_options`` mask (which options a packet carries)."""
        version = self.store.version
        if version != self._options_version:
            try:
                self._options_cache = int(self.store.get("general:navdata_options"), 0)
            except (KeyError, ValueError):
                self._options_cache = NAVDATA_OPTION_DEMO_MASK
            self._options_version = version
        return self._options_cache

    @property
    def control_level(self) -> int:
        """``control:control_level`` as an int (0 if unreadable)."""
        version = self.store.version
        if version != self._level_version:
            try:
                self._level_cache = int(self.store.get("control:control_level"), 0)
            except (KeyError, ValueError):
                self._level_cache = 0
            self._level_version = version
        return self._level_cache

    def _combined_yaw(self, pcmd: Pcmd) -> bool:
        """The SDK's rule: PCMD flag bit 1 asks for combined yaw, and it applies only when
        ``control:control_level`` has the CONTROL_LEVEL_COMBINED_YAW bit (value 2) set. FreeFlight
        sets the flag only when that level bit is on; a client sending flag 3 (PS-Drone's move())
        on a drone left at control_level 0 gets plain roll, no yaw."""
        return bool(pcmd.flag & _PCMD_COMBINED_YAW) and bool(self.control_level & _COMBINED_YAW_LEVEL)

    @property
    def navdata_mask(self) -> int:
        """The options the next packet carries: ``general:navdata_options`` in demo mode; in full
        mode every SDK tag (0..27, as in the real full-mode captures) unless a client wrote the
        mask itself (ardrone_autonomy and pyardrone do; then it is honoured)."""
        if self.navdata_mode is _NavdataMode.FULL and not self._options_written:
            return NAVDATA_FULL_MASK
        return self.navdata_options

    @property
    def limits(self) -> VehicleLimits:
        """The configured control:* limits, in SI units, as the vehicle model takes them."""
        version = self.store.version
        cached = self._limits_cache
        if cached is None or version != self._limits_version:
            # Built (and validated) again only after the store changed; raises like it always did.
            cached = VehicleLimits(
                euler_angle_max_rad=self._float("control:euler_angle_max"),
                control_vz_max_mps=self._float("control:control_vz_max") / 1000.0,
                control_yaw_radps=self._float("control:control_yaw"),
                altitude_max_m=self._float("control:altitude_max") / 1000.0,
            )
            self._limits_cache = cached
            self._limits_version = version
        return cached

    def take_limits_change(self) -> VehicleLimits | None:
        """The new limits if a CONFIG changed them since the last call (for the model)."""
        if not self.limits_dirty:
            return None
        self.limits_dirty = False
        return self.limits

    def take_control_output(self) -> list[bytes]:
        """Bytes to write to the TCP 5559 clients (config dumps, custom lists), oldest first."""
        out, self._control_out = self._control_out, []
        return out

    @property
    def ack(self) -> bool:
        return self._ack

    @property
    def watchdog_tripped(self) -> bool:
        return self._watchdog

    @property
    def link_lost(self) -> bool:
        return self._link_lost

    @property
    def counters(self) -> FirmwareCounters:
        return FirmwareCounters(**self._c)

    # --- handlers -------------------------------------------------------------------------

    def _traffic(self, now: float) -> None:
        self._last_at = now
        self._watchdog = False
        self._link_lost = False
        if self.major == _CtrlState.HOVERING and self.minor == _HoveringMinor.LOST_COM:
            self.minor = _HoveringMinor.OK

    def _set_state(self, major: CtrlState, minor: int, now: float) -> None:
        if major != self.major:
            self._phase_start = now
        self.major = major
        self.minor = minor
        if major not in (_CtrlState.FLYING, _CtrlState.HOVERING):
            self._pcmd = None

    def _enter_emergency(self, now: float) -> None:
        self.emergency = True
        self._start_release_needed = True
        self._calib_until = None
        self._set_state(_CtrlState.LANDED, 0, now)  # motors cut: the drone drops

    def _on_ref(self, ref: Ref, now: float) -> None:
        select, start = ref.emergency, ref.takeoff
        edge = select and not self._select_prev
        self._select_prev = select
        self._start_seen = start
        if edge:
            if self.emergency:
                if not self._angles_bad:  # cleared only if the cause is gone
                    self.emergency = False
            else:
                self._enter_emergency(now)
        if not start:
            self._start_release_needed = False
        if self.emergency:
            return  # bit 9 is ignored in emergency (and until seen at 0, above)
        if start and self.major == _CtrlState.LANDED and not self._start_release_needed:
            if self._battery < self.config.vbat_low_percent:
                self._c["takeoffs_refused"] += 1
                self._start_release_needed = True  # refused once, not retried every REF
                return
            self._set_state(_CtrlState.TRANS_TAKEOFF, _TakeoffMinor.GROUND, now)
        elif not start and self.major in _AIRBORNE:
            self._calib_until = None
            self._set_state(_CtrlState.TRANS_LANDING, 0, now)

    def _on_pcmd(self, pcmd: Pcmd) -> None:
        if self.major not in (_CtrlState.HOVERING, _CtrlState.FLYING) or self.emergency:
            return  # ignored on the ground and during take-off / landing
        if self.minor == _HoveringMinor.MAGNETO_CALIB and self.major == _CtrlState.HOVERING:
            return
        if pcmd.flag & _PCMD_PROGRESSIVE:
            self._pcmd = pcmd
            minor = _FlyingMinor.COMBINED_YAW if self._combined_yaw(pcmd) else _FlyingMinor.OK
            self.major, self.minor = _CtrlState.FLYING, int(minor)
        else:
            self._pcmd = None
            self.major, self.minor = _CtrlState.HOVERING, int(_HoveringMinor.OK)

    def _on_config(self, cmd: Config) -> None:
        self._ack = True  # the drone acknowledges every CONFIG it processed
        key, value = cmd.key, cmd.value
        ids_ok = self._ids_pending
        self._ids_pending = False
        if key == "general:navdata_demo":
            # Leaves bootstrap whatever the value; TRUE -> demo, anything else -> full.
            self.navdata_mode = _NavdataMode.DEMO if _is_true(value) else _NavdataMode.FULL
        if key in ("custom:session_id", "custom:profile_id", "custom:application_id"):
            self._switch_id(key, value)
            return
        custom_active = self._ids != (_DEFAULT_IDS, _DEFAULT_IDS, _DEFAULT_IDS)
        if key not in self.store or not self.store.writable(key, custom_active):
            self._c["configs_ignored"] += 1
            return
        spec = cfgtext.CONFIG_KEYS[key]
        if custom_active and spec.category in ("appli", "user", "session") and not ids_ok:
            # Multiconfig: a non-common key needs CONFIG_IDS with the current ids first.
            self._c["configs_ignored"] += 1
            return
        if not self.store.set(key, value):
            self._c["configs_ignored"] += 1
            return
        if key == "general:navdata_options":
            self._options_written = True
        if key == "control:outdoor":
            self._apply_outdoor()
        elif key.startswith("control:") and key.split(":", 1)[1] in _LIMIT_NAMES:
            variant = "outdoor_" if _is_true(self.store.get("control:outdoor")) else "indoor_"
            twin = "control:" + variant + key.split(":", 1)[1]
            if twin in self.store:
                self.store.set(twin, self.store.get(key))
            self.limits_dirty = True
        elif key == "control:altitude_max":
            self.limits_dirty = True

    def _apply_outdoor(self) -> None:
        variant = "outdoor_" if _is_true(self.store.get("control:outdoor")) else "indoor_"
        for name in _LIMIT_NAMES:
            twin = "control:" + variant + name
            if twin in self.store:
                self.store.set("control:" + name, self.store.get(twin))
        self.limits_dirty = True

    def _switch_id(self, key: str, value: str) -> None:
        text = value.strip().lower()
        if text.startswith("-"):
            return  # "-<id>" / "-all" delete configurations: nothing to switch to
        if len(text) != 8 or any(c not in "0123456789abcdef" for c in text):
            self._c["configs_ignored"] += 1
            return
        session, profile, application = self._ids
        if key == "custom:session_id":
            session = text
        elif key == "custom:profile_id":
            profile = text
        else:
            application = text
        self._ids = (session, profile, application)
        if key in self.store:
            self.store.set(key, text)

    def _on_ctrl(self, cmd: Ctrl) -> None:
        if cmd.mode == CtrlMode.CFG_GET:
            self._control_out.append(self.store.dump())
            self._ack = True
        elif cmd.mode == CtrlMode.CUSTOM_CFG_GET:
            self._control_out.append(self.store.custom_list(self._ids))
            self._ack = True
        elif cmd.mode == CtrlMode.ACK:
            self._ack = False

    def _float(self, key: str) -> float:
        return float(self.store.get(key))


_LIMIT_NAMES = ("euler_angle_max", "control_vz_max", "control_yaw")
