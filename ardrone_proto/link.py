"""The sans-I/O drone link: everything the ground station does on the wire to fly an AR.Drone 2.0.

A pure state machine in the style of aioquic: the caller feeds it navdata datagrams
(:meth:`DroneLink.receive_navdata`), asks it what to send (:meth:`DroneLink.datagrams_to_send`),
and wakes it at :meth:`DroneLink.get_timer` (:meth:`DroneLink.handle_timer`). Every method takes
``now`` (seconds, any monotonic origin); nothing here reads a clock or touches a socket.

Wire behaviour (``shared/reference/ardrone-protocol.md`` sections 2, 3.1, 6, 8, 9):

* **Start-up.** Navdata is triggered with ``01 00 00 00`` on 5554 and re-triggered after
  ``navdata_retrigger_s`` of silence. The configuration queue starts with
  ``general:navdata_demo`` (this is what leaves the bootstrap state, bit 11), then the multiconfig
  ids (``custom:session_id``, ``custom:profile_id``, ``custom:application_id``, each preceded by
  CONFIG_IDS carrying the new ids), then ``general:navdata_options``, then whatever the caller
  queued with :meth:`DroneLink.configure`, in order.
* **CONFIG handshake** (section 2.4, the SDK's sequence, without node-ar-drone's stall): one
  CONFIG outstanding at a time, alone in its datagram with its CONFIG_IDS (for non-common keys).
  If bit 6 is already set, CTRL 5 is sent every tick until it clears; then the CONFIG is sent;
  bit 6 set in a later navdata is the acknowledgement; CTRL 5 is then repeated every tick until bit
  6 clears again. Each wait has ``config_ack_timeout_s``; a timeout costs one of ``config_retries``
  retries; when they are spent a :class:`ConfigFailed` event is recorded and the queue goes on.
  While the link is lost the handshake is frozen (an outstanding CONFIG is sent again on reconnect
  without costing a retry). A drone that goes back to bootstrap (it rebooted) gets the start-up
  sequence and every acknowledged caller key again.
* **Every tick** (``tick_period_s``, 30 ms): REF (current take-off level; emergency bit only while
  an emergency change is wanted and navdata does not show it yet) and PCMD (:meth:`set_pcmd`,
  hover by default) in one datagram, plus COMWDG once per navdata packet showing bit 30 (not in
  bootstrap), CTRL 5 when needed, and queued one-shot commands (FTRIM, CALIB).
* **REF only with a known state.** Until navdata has been received (and again after a link loss,
  until navdata resumes) REF is not sent at all, so that connecting to - or getting back to - a
  drone that is flying (or landed itself meanwhile) does not change its flight state blindly
  (ground-station-practice 3.1: read the state before sending anything that changes it). On
  (re)connection the take-off level is set from the navdata FLY bit. Only an explicit
  :meth:`land` or :meth:`emergency_stop` sends REF without a fresh state.
* **AT sequence numbers** increase by one per command and survive short losses. Rule chosen: if
  navdata was silent for more than ``at_seq_reset_after_s`` (2 s, the drone's own "client
  disconnected" delay), the first datagram after navdata resumes restarts at seq 1. Why: seq 1 is
  the one value the drone accepts whatever its counter holds, so it is right in every case - the
  drone reset its counter (it did not hear us for 2 s), it did not (only navdata was lost), or it
  rebooted and another client (FreeFlight...) drove its counter above ours meanwhile; continuing
  would silently fail in that last case. Below 2 s we keep counting, since restarting mid-stream
  could let a delayed datagram with a higher number shadow the new ones.
* **Navdata acceptance.** Only from ``(drone_ip, navdata_port)`` (pyardrone's rule); a sequence
  number not above the last accepted one is dropped and counted, except that the expectation
  resets when bit 30 (com watchdog) is seen or after ``navdata_seq_reset_after_s`` of silence (the
  SDK's rule; node-ar-drone never resets and ignores a rebooted drone forever). Undecodable
  packets are counted and reported as :class:`BadNavdata`; nothing from the network raises.
* **Flight goals.** :meth:`takeoff` / :meth:`land` set the REF bit 9 level (repeated every tick)
  and wait for the FLY bit with a timeout (:class:`CommandTimeout`). :meth:`emergency_stop` and
  :meth:`clear_emergency` are state-aware (ground-station-practice 3.3): bit 8 is a toggle on the
  drone, so it is held only while navdata shows that the change is still needed, released as soon
  as bit 31 shows it, never sent blindly; if navdata received ``emergency_repress_s`` after the
  press still shows no change, bit 8 is released for ``emergency_release_ticks`` ticks and pressed
  again (a new 0 -> 1 edge). FTRIM only when landed, CALIB only when flying.

Events are queued; :meth:`receive_navdata` and :meth:`handle_timer` return (and clear) every event
queued since the last drain, and :meth:`next_event` pops one at a time (aioquic's style).
"""

from __future__ import annotations

import math
import re
import zlib
from collections import deque
from dataclasses import dataclass
from typing import Literal

from ardrone_proto.at import (
    AtCommand,
    AtEncoder,
    Calib,
    Comwdg,
    ConfigIds,
    Ctrl,
    Ftrim,
    Pcmd,
    PcmdMag,
    Ref,
    check_config,
)
from ardrone_proto.config import CONFIG_KEYS, format_value
from ardrone_proto.constants import (
    AT_PORT,
    DRONE_DEFAULT_IP,
    NAVDATA_OPTION_DEMO_MASK,
    NAVDATA_OPTION_FULL_MASK,
    NAVDATA_PORT,
    NAVDATA_TRIGGER_UNICAST,
    ArdroneState,
    CtrlMode,
)
from ardrone_proto.errors import LinkError, NavdataError
from ardrone_proto.navdata import Navdata, decode_navdata

__all__ = [
    "DEFAULT_APPLICATION_ID",
    "DEFAULT_PROFILE_ID",
    "DEFAULT_SESSION_ID",
    "BadNavdata",
    "Channel",
    "CommandTimeout",
    "ConfigAcked",
    "ConfigFailed",
    "Connected",
    "DroneLink",
    "DroppedNavdata",
    "EmergencyChanged",
    "Landed",
    "LinkConfig",
    "LinkCounters",
    "LinkEvent",
    "LinkLost",
    "NavdataReceived",
    "Ready",
    "TookOff",
    "make_id",
]

Channel = Literal["at", "navdata"]
"""``"at"``: to (drone_ip, at_port); ``"navdata"``: the trigger to (drone_ip, navdata_port)."""

NavdataMode = Literal["demo", "full"]

_HEX8 = re.compile(r"[0-9a-fA-F]{8}")


def make_id(name: str) -> str:
    """A multiconfig id as the SDK derives them: ``%08x`` of the CRC-32 of a name."""
    return f"{zlib.crc32(name.encode('utf-8')) & 0xFFFFFFFF:08x}"


DEFAULT_APPLICATION_ID = make_id("groundstation")
DEFAULT_PROFILE_ID = make_id("groundstation:profile")
DEFAULT_SESSION_ID = make_id("groundstation:session")

_ID_KEYS = ("custom:session_id", "custom:profile_id", "custom:application_id")


def _needs_ids(key: str) -> bool:
    """Whether a CONFIG of ``key`` must follow CONFIG_IDS: every key outside the COMMON category
    (reference section 6). An unknown key gets them too, which is harmless for a common key."""
    spec = CONFIG_KEYS.get(key)
    return spec is None or spec.category != "common"


# --- configuration ------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkConfig:
    """Everything tunable about the link; defaults are the real drone's."""

    drone_ip: str = DRONE_DEFAULT_IP
    navdata_port: int = NAVDATA_PORT
    at_port: int = AT_PORT
    tick_period_s: float = 0.030  # the guide's 30 ms for smooth control
    navdata_retrigger_s: float = 0.100  # node-ar-drone's re-trigger after 100 ms of silence
    navdata_seq_reset_after_s: float = 1.0  # the SDK's navdata receive timeout
    link_lost_after_s: float = 1.0
    at_seq_reset_after_s: float = 2.0  # the drone resets its AT counter after 2 s without us
    config_ack_timeout_s: float = 0.5  # node-ar-drone's 500 ms
    config_retries: int = 3
    takeoff_timeout_s: float = 5.0
    land_timeout_s: float = 10.0
    emergency_timeout_s: float = 2.0
    emergency_repress_s: float = 0.5
    emergency_release_ticks: int = 2
    multiconfig: bool = True
    session_id: str = DEFAULT_SESSION_ID
    profile_id: str = DEFAULT_PROFILE_ID
    application_id: str = DEFAULT_APPLICATION_ID
    navdata_mode: NavdataMode = "demo"
    navdata_options: int | None = None  # None: DEMO + VISION_DETECT in demo mode, all in full

    def __post_init__(self) -> None:
        if not isinstance(self.drone_ip, str) or not self.drone_ip:
            raise ValueError("drone_ip: must be a non-empty address string")
        for name in ("navdata_port", "at_port"):
            port = getattr(self, name)
            if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
                raise ValueError(f"{name}: must be a port in 1..65535, got {port!r}")
        for name in (
            "tick_period_s",
            "navdata_retrigger_s",
            "navdata_seq_reset_after_s",
            "link_lost_after_s",
            "at_seq_reset_after_s",
            "config_ack_timeout_s",
            "takeoff_timeout_s",
            "land_timeout_s",
            "emergency_timeout_s",
            "emergency_repress_s",
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ValueError(f"{name}: must be a finite number of seconds, got {value!r}")
            if value <= 0:
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        for name in ("config_retries", "emergency_release_ticks"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name}: must be an int >= 0, got {value!r}")
        if self.emergency_release_ticks < 1:
            raise ValueError("emergency_release_ticks: must be >= 1 (a release needs one tick)")
        for name in ("session_id", "profile_id", "application_id"):
            value = getattr(self, name)
            if not isinstance(value, str) or not _HEX8.fullmatch(value):
                raise ValueError(f"{name}: must be 8 hex digits, got {value!r}")
        if self.navdata_mode not in ("demo", "full"):
            raise ValueError(f"navdata_mode: must be 'demo' or 'full', got {self.navdata_mode!r}")
        opts = self.navdata_options
        if opts is not None and (
            isinstance(opts, bool) or not isinstance(opts, int) or not 0 <= opts <= 0xFFFFFFFF
        ):
            raise ValueError(f"navdata_options: must be a 32-bit mask, got {opts!r}")

    @property
    def effective_navdata_options(self) -> int:
        if self.navdata_options is not None:
            return self.navdata_options
        return NAVDATA_OPTION_DEMO_MASK if self.navdata_mode == "demo" else NAVDATA_OPTION_FULL_MASK


# --- events ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkEvent:
    """Base class of everything the link reports."""


@dataclass(frozen=True)
class NavdataReceived(LinkEvent):
    navdata: Navdata


@dataclass(frozen=True)
class BadNavdata(LinkEvent):
    error: NavdataError


# Beyond these no AR.Drone flies: the demo option's angles are within a turn or two, its speeds
# within tens of m/s, its altitude within the int32 millimetres of the wire.
_FLY = int(ArdroneState.FLY)
_EMERGENCY = int(ArdroneState.EMERGENCY)
_NAVDATA_BOOTSTRAP = int(ArdroneState.NAVDATA_BOOTSTRAP)
_COMMAND = int(ArdroneState.COMMAND)
_COM_WATCHDOG = int(ArdroneState.COM_WATCHDOG)

_DEMO_MAX_ANGLE_RAD = 4.0 * math.pi
_DEMO_MAX_SPEED_MPS = 100.0
_DEMO_MAX_ALTITUDE_M = 10_000.0


def implausible_demo(nav: Navdata) -> str | None:
    """Why the demo option of ``nav`` cannot be a measurement (non-finite or absurd), or None."""
    demo = nav.demo
    if demo is None:
        return None
    isfinite, a, s, h = math.isfinite, _DEMO_MAX_ANGLE_RAD, _DEMO_MAX_SPEED_MPS, _DEMO_MAX_ALTITUDE_M
    # The per-packet case (every value plausible) in one expression; the loop names the culprit.
    if (
        isfinite(demo.theta_rad) and abs(demo.theta_rad) <= a
        and isfinite(demo.phi_rad) and abs(demo.phi_rad) <= a
        and isfinite(demo.psi_rad) and abs(demo.psi_rad) <= a
        and isfinite(demo.vx_mps) and abs(demo.vx_mps) <= s
        and isfinite(demo.vy_mps) and abs(demo.vy_mps) <= s
        and isfinite(demo.vz_mps) and abs(demo.vz_mps) <= s
        and isfinite(demo.altitude_m) and abs(demo.altitude_m) <= h
    ):  # fmt: skip
        return None
    for name, value, limit in (
        ("theta", demo.theta_rad, _DEMO_MAX_ANGLE_RAD),
        ("phi", demo.phi_rad, _DEMO_MAX_ANGLE_RAD),
        ("psi", demo.psi_rad, _DEMO_MAX_ANGLE_RAD),
        ("vx", demo.vx_mps, _DEMO_MAX_SPEED_MPS),
        ("vy", demo.vy_mps, _DEMO_MAX_SPEED_MPS),
        ("vz", demo.vz_mps, _DEMO_MAX_SPEED_MPS),
        ("altitude", demo.altitude_m, _DEMO_MAX_ALTITUDE_M),
    ):
        if not (math.isfinite(value) and abs(value) <= limit):
            return f"implausible demo {name}: {value!r}"
    return None


@dataclass(frozen=True)
class DroppedNavdata(LinkEvent):
    reason: str


@dataclass(frozen=True)
class ConfigAcked(LinkEvent):
    key: str


@dataclass(frozen=True)
class ConfigFailed(LinkEvent):
    key: str
    reason: str


@dataclass(frozen=True)
class Connected(LinkEvent):
    """Navdata flows (first packet, or first after a :class:`LinkLost`)."""


@dataclass(frozen=True)
class LinkLost(LinkEvent):
    """No navdata for ``link_lost_after_s``."""


@dataclass(frozen=True)
class Ready(LinkEvent):
    """Navdata flows and the configuration queue is drained."""


@dataclass(frozen=True)
class TookOff(LinkEvent):
    """Navdata FLY bit went from 0 to 1."""


@dataclass(frozen=True)
class Landed(LinkEvent):
    """Navdata FLY bit went from 1 to 0."""


@dataclass(frozen=True)
class EmergencyChanged(LinkEvent):
    on: bool


@dataclass(frozen=True)
class CommandTimeout(LinkEvent):
    """A goal not confirmed by navdata in time: "takeoff", "land", "emergency_stop",
    "clear_emergency"."""

    what: str


@dataclass(frozen=True)
class LinkCounters:
    navdata_received: int = 0
    navdata_dropped_out_of_order: int = 0
    navdata_dropped_foreign: int = 0
    navdata_bad: int = 0
    navdata_triggers_sent: int = 0
    at_datagrams_sent: int = 0
    at_commands_sent: int = 0
    config_retries: int = 0
    configs_acked: int = 0
    configs_failed: int = 0


@dataclass(frozen=True)
class _ConfigItem:
    key: str
    value: str
    ids: ConfigIds | None  # sent just before the CONFIG, in the same datagram
    startup: bool


_ConfigPhase = Literal["clear", "send", "wait_ack"]
_FlightGoal = Literal["takeoff", "land"]


# --- the link -------------------------------------------------------------------------------------


class DroneLink:
    """Ground-station side of the AR.Drone 2.0 link, without I/O. See the module docstring."""

    def __init__(self, config: LinkConfig | None = None, *, encoder: AtEncoder | None = None) -> None:
        """``encoder``: an AtEncoder (subclass) of the caller's, starting at sequence 1."""
        self.config = config if config is not None else LinkConfig()
        self._encoder = encoder if encoder is not None else AtEncoder(first_seq=1)
        self._events: deque[LinkEvent] = deque()
        self._c: dict[str, int] = dict.fromkeys(LinkCounters.__dataclass_fields__, 0)

        # timers
        self._next_tick: float | None = None
        self._next_trigger: float | None = None

        # navdata
        self._last_rx: float | None = None
        self._last_seq: int | None = None
        self._last_nav: Navdata | None = None
        self._connected = False
        self._ever_connected = False
        self._state_known = False
        self._seq_reset_pending = False
        self._comwdg_pending = False
        self._flying: bool | None = None
        self._emergency: bool | None = None
        self._bootstrap: bool | None = None
        self._ready = False

        # commands
        self._pcmd: Pcmd | PcmdMag = Pcmd.hover()
        self._oneshots: list[AtCommand] = []
        self._takeoff_bit = False
        self._flight_goal: _FlightGoal | None = None
        self._takeoff_needs_edge = False  # take-off asked while still airborne after a land()
        self._flight_deadline: float | None = None
        self._emg_goal: bool | None = None  # the wanted value of navdata bit 31
        self._emg_deadline: float | None = None
        self._emg_timed_out = False
        self._emg_press_since: float | None = None
        self._emg_release_ticks = 0
        self._last_sent_bit8 = False

        # configuration
        self._cfg_queue: deque[_ConfigItem] = deque(self._startup_items())
        self._cfg_item: _ConfigItem | None = None
        self._cfg_phase: _ConfigPhase = "send"
        self._cfg_deadline: float | None = None
        self._cfg_attempt = 0
        self._cfg_bootstrap_at_send = False
        self._cfg_applied: dict[str, _ConfigItem] = {}

    # --- inputs ------------------------------------------------------------------------------

    def receive_navdata(self, data: bytes, source: tuple[str, int], now: float) -> list[LinkEvent]:
        """Feed one datagram received on the navdata socket; returns the events queued so far."""
        cfg = self.config
        if (source[0], source[1]) != (cfg.drone_ip, cfg.navdata_port):
            self._c["navdata_dropped_foreign"] += 1
            self._events.append(DroppedNavdata(f"foreign source {source[0]}:{source[1]}"))
            return self._drain()
        try:
            nav = decode_navdata(bytes(data))
        except NavdataError as exc:
            self._c["navdata_bad"] += 1
            self._events.append(BadNavdata(exc))
            return self._drain()
        implausible = implausible_demo(nav)
        if implausible is not None:
            # Checksummed but absurd (NaN angle, 1e30 m/s): bad input, never a measurement.
            self._c["navdata_bad"] += 1
            self._events.append(BadNavdata(NavdataError(implausible)))
            return self._drain()

        silent = self._last_rx is None or now - self._last_rx > cfg.navdata_seq_reset_after_s
        watchdog = bool(int(nav.state) & _COM_WATCHDOG)
        if self._last_seq is not None and not silent and not watchdog and nav.sequence <= self._last_seq:
            self._c["navdata_dropped_out_of_order"] += 1
            self._events.append(
                DroppedNavdata(f"out of order: sequence {nav.sequence} <= last {self._last_seq}")
            )
            return self._drain()
        self._accept(nav, now)
        return self._drain()

    receive_datagram = receive_navdata  # aioquic's name

    def _accept(self, nav: Navdata, now: float) -> None:
        cfg = self.config
        gap = None if self._last_rx is None else now - self._last_rx
        self._last_rx = now
        self._last_seq = nav.sequence
        self._next_trigger = now + cfg.navdata_retrigger_s
        self._c["navdata_received"] += 1
        # The state word's bits as ints: ``IntFlag & member`` builds a flag object per test.
        state = int(nav.state)
        flying = bool(state & _FLY)
        emergency = bool(state & _EMERGENCY)
        bootstrap = bool(state & _NAVDATA_BOOTSTRAP)
        ack = bool(state & _COMMAND)

        if not self._connected:
            self._connected = True
            if self._ever_connected and gap is not None and gap > cfg.at_seq_reset_after_s:
                self._seq_reset_pending = True
            self._ever_connected = True
            self._events.append(Connected())
        if not self._state_known:
            # Reconcile the take-off level with what the drone does before sending any REF.
            self._state_known = True
            if self._flight_goal != "land" and self._emg_goal is not True:
                self._takeoff_bit = flying and not emergency
        self._last_nav = nav
        self._events.append(NavdataReceived(nav))

        if bool(state & _COM_WATCHDOG) and not bootstrap:
            self._comwdg_pending = True

        # Emergency first: it overrides the flight goals.
        if emergency != self._emergency and (self._emergency is not None or emergency):
            self._events.append(EmergencyChanged(emergency))
        self._emergency = emergency
        if emergency:
            # The SDK clears START in emergency; the drone needs it seen at 0 anyway.
            self._takeoff_bit = False
            if self._flight_goal == "takeoff":
                self._flight_goal, self._flight_deadline = None, None
        if self._emg_goal is not None:
            if emergency == self._emg_goal:
                self._end_emergency_goal()
            elif (
                self._emg_press_since is not None
                and now - self._emg_press_since >= cfg.emergency_repress_s
                and self._emg_release_ticks == 0
            ):
                # Held long enough and the drone still shows no change: it missed the edge.
                self._emg_release_ticks = cfg.emergency_release_ticks
                self._emg_press_since = None

        edge = self._flying is False and flying
        if self._flying is not None and flying != self._flying:
            self._events.append(TookOff() if flying else Landed())
            if not flying and self._flight_goal != "takeoff":
                self._takeoff_bit = False  # landed on its own (battery...): never re-take off
        self._flying = flying
        if self._flight_goal == "takeoff" and (edge or (flying and not self._takeoff_needs_edge)):
            self._flight_goal, self._flight_deadline = None, None  # confirmed by navdata
        elif self._flight_goal == "land" and not flying:
            self._flight_goal, self._flight_deadline = None, None

        if bootstrap and self._bootstrap is False:
            self._requeue_after_reboot()
        self._bootstrap = bootstrap
        self._config_on_navdata(ack, bootstrap)
        self._update_ready()

    # --- commands ----------------------------------------------------------------------------

    def set_pcmd(self, pcmd: Pcmd | PcmdMag) -> None:
        """The movement command repeated every tick with REF (``Pcmd.hover()`` by default)."""
        if not isinstance(pcmd, Pcmd | PcmdMag):
            raise LinkError(f"set_pcmd takes a Pcmd or PcmdMag, got {pcmd!r}")
        self._pcmd = pcmd

    def takeoff(self) -> None:
        """Hold REF bit 9 until navdata shows FLY (timeout -> ``CommandTimeout("takeoff")``).

        Raises :class:`LinkError` while the state is unknown, in emergency, or while an emergency
        stop is under way.
        """
        nav = self._last_nav
        if not self._state_known or nav is None:
            raise LinkError("takeoff refused: the drone's state is unknown (no fresh navdata)")
        if self._emg_goal is True or nav.state & ArdroneState.EMERGENCY:
            raise LinkError("takeoff refused: the drone is in emergency (clear_emergency first)")
        landing = not self._takeoff_bit  # a land() may still be under way
        self._takeoff_bit = True
        if nav.state & ArdroneState.FLY and not landing:
            self._flight_goal, self._flight_deadline = None, None  # already flying, and staying
            return
        if self._flight_goal != "takeoff":
            self._flight_goal, self._flight_deadline = "takeoff", None
            # Airborne but told to land: FLY now proves nothing, only a new 0 -> 1 edge does.
            self._takeoff_needs_edge = bool(nav.state & ArdroneState.FLY)

    def land(self) -> None:
        """Hold REF bit 9 at 0 until navdata shows FLY cleared (timeout -> ``CommandTimeout``)."""
        self._takeoff_bit = False
        nav = self._last_nav
        if nav is not None and self._state_known and not nav.state & ArdroneState.FLY:
            self._flight_goal, self._flight_deadline = None, None
            return
        if self._flight_goal != "land":
            self._flight_goal, self._flight_deadline = "land", None

    def emergency_stop(self) -> None:
        """Cut the motors: REF bit 8 held only while navdata bit 31 is clear, until it is set.

        Unlike the other goals this one keeps trying after its ``CommandTimeout`` event (an
        abandoned emergency stop is worse than a loud one); a new press needs navdata showing the
        drone still out of emergency, so it never toggles the emergency back off.
        """
        was_takeoff = self._takeoff_bit or self._flight_goal == "takeoff"
        self._takeoff_bit = False
        self._flight_goal, self._flight_deadline = None, None
        nav = self._last_nav
        if nav is not None:
            if nav.state & ArdroneState.EMERGENCY:
                self._end_emergency_goal()
                return
            if not nav.state & ArdroneState.FLY and not was_takeoff:
                self._end_emergency_goal()  # landed, motors off, nothing asked: nothing to cut
                return
        if self._emg_goal is not True:
            self._start_emergency_goal(True)

    def clear_emergency(self) -> None:
        """Leave the emergency state: bit 8 held only while bit 31 is set, until it clears.

        Refused (:class:`LinkError`) while navdata shows FLY or when no navdata has been seen.
        """
        nav = self._last_nav
        if nav is None:
            raise LinkError("clear_emergency refused: no navdata, the emergency state is unknown")
        if nav.state & ArdroneState.FLY:
            raise LinkError("clear_emergency refused while flying")
        if not nav.state & ArdroneState.EMERGENCY:
            if self._emg_goal is False:
                self._end_emergency_goal()
            return
        if self._emg_goal is not False:
            self._start_emergency_goal(False)

    def ftrim(self) -> None:
        """Queue AT*FTRIM for the next tick; only when navdata shows the drone landed."""
        nav = self._last_nav
        if nav is None or not self._state_known:
            raise LinkError("ftrim refused: the drone's state is unknown")
        if nav.state & ArdroneState.FLY or self._takeoff_bit:
            raise LinkError("ftrim refused: flat trim is for a landed drone")
        self._oneshots.append(Ftrim())

    def calibrate(self, device: int = 0) -> None:
        """Queue AT*CALIB (0 = magnetometer) for the next tick; only when navdata shows flying."""
        nav = self._last_nav
        if nav is None or not self._state_known or not nav.state & ArdroneState.FLY:
            raise LinkError("calibrate refused: magnetometer calibration is done in flight")
        self._oneshots.append(Calib(device))

    def configure(self, key: str, value: str | bool | int | float) -> None:
        """Queue ``AT*CONFIG`` of ``key``; sent in order, one outstanding, acknowledged (bit 6)."""
        text = value if isinstance(value, str) else format_value(key, value)
        check_config(key, text)  # validates now: a bad key is the caller's mistake, raised here
        ids = self._current_ids() if self.config.multiconfig and _needs_ids(key) else None
        self._cfg_queue.append(_ConfigItem(key, text, ids, startup=False))
        self._update_ready()

    # --- outputs -----------------------------------------------------------------------------

    def datagrams_to_send(self, now: float) -> list[tuple[Channel, bytes]]:
        """What to send now: the navdata trigger when due, the tick datagram(s) when due."""
        self._process_timeouts(now)
        out: list[tuple[Channel, bytes]] = []
        if self._next_trigger is None or now >= self._next_trigger:
            out.append(("navdata", NAVDATA_TRIGGER_UNICAST))
            self._c["navdata_triggers_sent"] += 1
            self._next_trigger = now + self.config.navdata_retrigger_s
        if self._next_tick is None or now >= self._next_tick:
            out.extend(("at", d) for d in self._tick(now))
            period = self.config.tick_period_s
            nxt = now + period if self._next_tick is None else self._next_tick + period
            # Fell behind by more than a period: resume from now rather than send a burst.
            self._next_tick = nxt if nxt > now else now + period
        return out

    def get_timer(self) -> float:
        """The next time :meth:`handle_timer` / :meth:`datagrams_to_send` has something to do
        (``-inf`` before the first call: now)."""
        best = self._next_tick
        trigger = self._next_trigger
        if best is None or trigger is None:
            return -math.inf
        # min() of the candidate times in the same order, without a list (the runner asks every
        # tick): min keeps the first of equal values and replaces it only by a smaller one.
        if trigger < best:
            best = trigger
        if self._connected and self._last_rx is not None:
            lost = self._last_rx + self.config.link_lost_after_s
            if lost < best:
                best = lost
        flight = self._flight_deadline
        if flight is not None and flight < best:
            best = flight
        emg = self._emg_deadline
        if emg is not None and emg < best:
            best = emg
        cfg_deadline = self._cfg_deadline
        if self._connected and cfg_deadline is not None and cfg_deadline < best:
            best = cfg_deadline
        return best

    def handle_timer(self, now: float) -> list[LinkEvent]:
        """Process the timeouts due at ``now``; returns the events queued so far. Sending is
        :meth:`datagrams_to_send`'s job (call it next)."""
        self._process_timeouts(now)
        return self._drain()

    def next_event(self) -> LinkEvent | None:
        """Pop the oldest queued event, or None."""
        return self._events.popleft() if self._events else None

    # --- state -------------------------------------------------------------------------------

    @property
    def counters(self) -> LinkCounters:
        return LinkCounters(**self._c)

    @property
    def connected(self) -> bool:
        return self._connected

    @property
    def ready(self) -> bool:
        """Navdata flows and every queued CONFIG has been acknowledged or given up."""
        return self._ready

    @property
    def navdata(self) -> Navdata | None:
        """The last accepted navdata (kept across a link loss)."""
        return self._last_nav

    @property
    def last_navdata_time(self) -> float | None:
        return self._last_rx

    @property
    def takeoff_requested(self) -> bool:
        """The REF bit 9 level currently sent."""
        return self._takeoff_bit

    @property
    def pending_configs(self) -> int:
        return len(self._cfg_queue) + (self._cfg_item is not None)

    @property
    def next_seq(self) -> int:
        """The AT sequence number the next command will carry."""
        return 1 if self._seq_reset_pending else self._encoder.next_seq

    # --- internals: tick ---------------------------------------------------------------------

    def _tick(self, now: float) -> list[bytes]:
        cfg = self.config
        if self._flight_goal is not None and self._flight_deadline is None:
            timeout = cfg.takeoff_timeout_s if self._flight_goal == "takeoff" else cfg.land_timeout_s
            self._flight_deadline = now + timeout
        cmds: list[AtCommand] = []
        bit8 = self._emergency_bit(now)
        if self._state_known or bit8 or self._flight_goal == "land":
            cmds.append(Ref(takeoff=self._takeoff_bit, emergency=bit8))
            self._last_sent_bit8 = bit8
        cmds.append(self._pcmd)
        if self._comwdg_pending:
            cmds.append(Comwdg())
            self._comwdg_pending = False
        send = self._config_tick(now, cmds)
        cmds.extend(self._oneshots)
        self._oneshots.clear()
        if self._seq_reset_pending:
            self._encoder.reset(1)
            self._seq_reset_pending = False
        datagrams = self._encoder.encode(cmds)
        n_config = 0
        if send is not None:
            # A CONFIG goes alone (after its CONFIG_IDS), encoded from its key and value.
            datagrams.extend(self._encoder.encode_config(send.key, send.value, send.ids))
            n_config = 1 if send.ids is None else 2
        self._c["at_datagrams_sent"] += len(datagrams)
        self._c["at_commands_sent"] += len(cmds) + n_config
        return datagrams

    def _emergency_bit(self, now: float) -> bool:
        goal = self._emg_goal
        if goal is None:
            return False
        if self._emg_deadline is None and not self._emg_timed_out:
            self._emg_deadline = now + self.config.emergency_timeout_s
        nav = self._last_nav
        if nav is None:
            return False  # state never seen: wait, never toggle blindly
        if bool(nav.state & ArdroneState.EMERGENCY) == goal:
            return False
        if self._emg_release_ticks > 0:
            self._emg_release_ticks -= 1
            return False
        if self._emg_press_since is None:
            self._emg_press_since = now
        return True

    def _start_emergency_goal(self, want: bool) -> None:
        self._emg_goal = want
        self._emg_deadline = None
        self._emg_timed_out = False
        self._emg_press_since = None
        # The drone toggles on a 0 -> 1 edge: after a held bit, show it a 0 first.
        self._emg_release_ticks = 1 if self._last_sent_bit8 else 0

    def _end_emergency_goal(self) -> None:
        self._emg_goal = None
        self._emg_deadline = None
        self._emg_timed_out = False
        self._emg_press_since = None
        self._emg_release_ticks = 0

    # --- internals: timeouts -----------------------------------------------------------------

    def _process_timeouts(self, now: float) -> None:
        cfg = self.config
        if self._connected and self._last_rx is not None and now >= self._last_rx + cfg.link_lost_after_s:
            self._connected = False
            self._state_known = False
            self._events.append(LinkLost())
            if self._flight_goal == "takeoff":
                self._flight_goal, self._flight_deadline = None, None
                self._events.append(CommandTimeout("takeoff"))
            if self._cfg_item is not None:
                # Frozen until navdata resumes; an unanswered CONFIG is sent again, at no cost.
                self._cfg_phase = "send" if self._cfg_phase == "wait_ack" else self._cfg_phase
                self._cfg_deadline = None
            self._update_ready()
        if self._flight_deadline is not None and now >= self._flight_deadline:
            what = self._flight_goal or "takeoff"
            self._flight_goal, self._flight_deadline = None, None
            nav = self._last_nav
            # A take-off asked during a landing that never happened: flying, as asked.
            airborne = what == "takeoff" and nav is not None and bool(nav.state & ArdroneState.FLY)
            if not airborne:
                if what == "takeoff":
                    self._takeoff_bit = False  # an unconfirmed take-off must not fire later
                self._events.append(CommandTimeout(what))
        if self._emg_deadline is not None and now >= self._emg_deadline and not self._emg_timed_out:
            if self._emg_goal is False:
                self._end_emergency_goal()
                self._events.append(CommandTimeout("clear_emergency"))
            else:
                self._emg_timed_out = True  # keep trying; report once
                self._emg_deadline = None
                self._events.append(CommandTimeout("emergency_stop"))
        if self._connected and self._cfg_deadline is not None and now >= self._cfg_deadline:
            self._config_timeout(now)

    # --- internals: configuration ------------------------------------------------------------

    def _current_ids(self) -> ConfigIds:
        c = self.config
        return ConfigIds(c.session_id, c.profile_id, c.application_id)

    def _startup_items(self) -> list[_ConfigItem]:
        c = self.config
        demo = "TRUE" if c.navdata_mode == "demo" else "FALSE"
        items = [_ConfigItem("general:navdata_demo", demo, None, startup=True)]
        if c.multiconfig:
            ids = self._current_ids()
            for key, value in zip(_ID_KEYS, (c.session_id, c.profile_id, c.application_id), strict=True):
                # Each switch is preceded by CONFIG_IDS carrying the new ids (SDK, cvdrone).
                items.append(_ConfigItem(key, value, ids, startup=True))
        opts_ids = self._current_ids() if c.multiconfig else None
        items.append(
            _ConfigItem("general:navdata_options", str(c.effective_navdata_options), opts_ids, startup=True)
        )
        return items

    def _requeue_after_reboot(self) -> None:
        # Back in bootstrap after having left it: the drone rebooted and forgot everything.
        replay = self._startup_items() + list(self._cfg_applied.values())
        if self._cfg_item is not None:
            replay.append(self._cfg_item)
        replay.extend(self._cfg_queue)
        self._cfg_queue = deque(replay)
        self._cfg_item = None
        self._cfg_deadline = None
        self._cfg_attempt = 0

    def _config_on_navdata(self, ack: bool, bootstrap: bool) -> None:
        item = self._cfg_item
        if item is None:
            return
        if self._cfg_phase == "clear" and not ack:
            self._cfg_phase, self._cfg_deadline = "send", None
        elif self._cfg_phase == "wait_ack":
            left_bootstrap = (
                item.key == "general:navdata_demo" and self._cfg_bootstrap_at_send and not bootstrap
            )
            if ack or left_bootstrap:
                # Applied; clearing bit 6 (CTRL 5 every tick) is the next item's "clear" phase
                # or, with an empty queue, the tick's own rule.
                self._c["configs_acked"] += 1
                self._events.append(ConfigAcked(item.key))
                if not item.startup:
                    self._cfg_applied.pop(item.key, None)
                    self._cfg_applied[item.key] = item
                self._cfg_item, self._cfg_deadline = None, None

    def _config_tick(self, now: float, tick_cmds: list[AtCommand]) -> _ConfigItem | None:
        """Advance the handshake at a tick: CTRL 5 into ``tick_cmds``; returns the CONFIG to send."""
        ack = self._last_nav is not None and bool(int(self._last_nav.state) & _COMMAND)
        if not self._connected:
            return None
        if self._cfg_item is None and self._cfg_queue:
            self._cfg_item = self._cfg_queue.popleft()
            self._cfg_attempt = 0
            self._cfg_phase, self._cfg_deadline = ("clear" if ack else "send"), None
        item = self._cfg_item
        if item is not None and self._cfg_phase == "send" and ack:
            self._cfg_phase, self._cfg_deadline = "clear", None  # someone set bit 6 meanwhile
        if ack and (item is None or self._cfg_phase == "clear"):
            tick_cmds.append(Ctrl(int(CtrlMode.ACK), 0))
        if item is None:
            return None
        if self._cfg_phase == "clear":
            if self._cfg_deadline is None:
                self._cfg_deadline = now + self.config.config_ack_timeout_s
            return None
        if self._cfg_phase == "send":
            self._cfg_phase = "wait_ack"
            self._cfg_deadline = now + self.config.config_ack_timeout_s
            self._cfg_bootstrap_at_send = bool(self._bootstrap)
            return item
        return None

    def _config_timeout(self, now: float) -> None:
        item = self._cfg_item
        if item is None:
            self._cfg_deadline = None
            return
        self._cfg_attempt += 1
        if self._cfg_attempt > self.config.config_retries:
            reason = (
                "ack bit 6 stayed set (CTRL 5 unanswered)"
                if self._cfg_phase == "clear"
                else f"no acknowledgement (bit 6) after {self._cfg_attempt} attempts"
            )
            self._c["configs_failed"] += 1
            self._events.append(ConfigFailed(item.key, reason))
            self._cfg_item, self._cfg_deadline = None, None
            self._update_ready()
            return
        self._c["config_retries"] += 1
        if self._cfg_phase == "wait_ack":
            self._cfg_phase = "send"
            self._cfg_deadline = None
        else:
            self._cfg_deadline = now + self.config.config_ack_timeout_s

    # --- internals: misc ---------------------------------------------------------------------

    def _update_ready(self) -> None:
        ready = self._connected and self._cfg_item is None and not self._cfg_queue
        if ready and not self._ready:
            self._events.append(Ready())
        self._ready = ready

    def _drain(self) -> list[LinkEvent]:
        events = list(self._events)
        self._events.clear()
        return events
