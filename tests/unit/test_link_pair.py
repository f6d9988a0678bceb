"""DroneLink against a tiny scripted fake drone, datagrams passed in memory (aioquic's client/server
pair style) through a seeded lossy, jittery network. The fake drone uses the real AT decoder and
navdata encoder, so both directions of the codecs are exercised. Pure: simulated time only."""

from __future__ import annotations

import heapq
import random
from dataclasses import dataclass, field

import pytest

from ardrone_proto.at import Comwdg, Config, ConfigIds, Ctrl, Ref, decode_datagram
from ardrone_proto.config import CONFIG_KEYS
from ardrone_proto.constants import AT_PORT, NAVDATA_PORT, ArdroneState, CtrlState
from ardrone_proto.link import (
    ConfigAcked,
    ConfigFailed,
    Connected,
    DroneLink,
    EmergencyChanged,
    LinkConfig,
    LinkEvent,
    LinkLost,
    NavdataReceived,
    Ready,
    TookOff,
)
from ardrone_proto.navdata import Demo, encode_bootstrap, encode_demo_packet
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.faults import FaultConfig

pytestmark = pytest.mark.timeout(30)

S = ArdroneState
DRONE_NAVDATA = ("192.168.1.1", 5554)
IDLE = S.ALTITUDE | S.CAMERA | S.PIC_VERSION | S.ATCODEC_THREAD_ON | S.NAVDATA_THREAD_ON
IDLE |= S.VIDEO_THREAD_ON | S.ACQ_THREAD_ON
DEFAULT_IDS = ("00000000", "00000000", "00000000")
MISSION_CONFIG = [
    ("control:outdoor", False),
    ("control:euler_angle_max", 0.25),
    ("control:control_vz_max", 1000),
    ("control:control_yaw", 3.0),
    ("control:altitude_max", 3000),
    ("control:flight_without_shell", False),
]


class FakeDrone:
    """The few drone behaviours the link relies on (reference sections 2.2, 2.4, 3.1, 8)."""

    navdata_period_s = 13 / 200  # demo mode, ~15 Hz

    def __init__(self) -> None:
        self.bootstrap = True
        self.ack = False
        self.flying = False
        self.emergency = False
        self.landing_at: float | None = None
        self.select_prev = False
        self.last_seq: int | None = None
        self.last_at: float | None = None
        self.streaming = False
        self.nav_seq = 0
        self.next_nav = 0.0
        self.ids = DEFAULT_IDS
        self.ids_pending = False
        self.store: dict[str, str] = {}
        self.emergency_toggles = 0
        self.executed = 0
        self.rejected_seq = 0

    def trigger(self, now: float) -> None:
        if not self.streaming:
            self.next_nav = now
        self.streaming = True

    def receive_at(self, data: bytes, now: float) -> None:
        self.last_at = now
        dg = decode_datagram(data)
        assert not dg.errors and not dg.unknown, dg
        for sc in dg.commands:
            if self.last_seq is not None and sc.seq > 1 and sc.seq <= self.last_seq:
                self.rejected_seq += 1
                continue
            self.last_seq = sc.seq
            self.executed += 1
            cmd = sc.command
            if not isinstance(cmd, Config | ConfigIds):
                self.ids_pending = False
            if isinstance(cmd, Ref):
                self._ref(cmd, now)
            elif isinstance(cmd, Config):
                self._config(cmd)
            elif isinstance(cmd, ConfigIds):
                self.ids_pending = (cmd.session, cmd.profile, cmd.application) == self.ids
            elif isinstance(cmd, Ctrl) and cmd.mode == 5:
                self.ack = False

    def _ref(self, ref: Ref, now: float) -> None:
        if ref.emergency and not self.select_prev:  # the toggle is on the 0 -> 1 edge
            self.emergency = not self.emergency
            self.emergency_toggles += 1
            if self.emergency:
                self.flying, self.landing_at = False, None
        self.select_prev = ref.emergency
        if self.emergency:
            return
        if ref.takeoff and not self.flying:
            self.flying = True
        elif not ref.takeoff and self.flying and self.landing_at is None:
            self.landing_at = now + 1.0

    def _config(self, cmd: Config) -> None:
        self.ack = True
        ids_ok, self.ids_pending = self.ids_pending, False
        if cmd.key == "general:navdata_demo":
            self.bootstrap = False
        session, profile, app = self.ids
        if cmd.key == "custom:session_id":
            session = cmd.value
        elif cmd.key == "custom:profile_id":
            profile = cmd.value
        elif cmd.key == "custom:application_id":
            app = cmd.value
        self.ids = (session, profile, app)
        spec = CONFIG_KEYS.get(cmd.key)
        if spec is not None and spec.category != "common" and self.ids != DEFAULT_IDS and not ids_ok:
            return  # multiconfig: ignored without the current ids just before
        self.store[cmd.key] = cmd.value

    def state(self, now: float) -> int:
        s = IDLE | S.NAVDATA_DEMO
        if self.bootstrap:
            s |= S.NAVDATA_BOOTSTRAP
        if self.ack:
            s |= S.COMMAND
        if self.flying:
            s |= S.FLY
        if self.emergency:
            s |= S.EMERGENCY
        if self.last_at is None or now - self.last_at > 0.25:
            s |= S.COM_WATCHDOG
        return int(s)

    def advance(self, now: float) -> list[bytes]:
        if self.landing_at is not None and now >= self.landing_at:
            self.flying, self.landing_at = False, None
        if self.last_at is not None and now - self.last_at > 2.0:
            self.last_seq = None  # "client disconnected": counter reset, stream stopped
            self.streaming = False
        out: list[bytes] = []
        while self.streaming and self.next_nav <= now:
            self.nav_seq += 1
            state = self.state(now)
            if self.bootstrap:
                out.append(encode_bootstrap(state, self.nav_seq))
            else:
                major = CtrlState.HOVERING if self.flying else CtrlState.LANDED
                out.append(encode_demo_packet(state, self.nav_seq, Demo(flight_state=int(major))))
            self.next_nav += self.navdata_period_s
        return out


@dataclass(order=True)
class _Packet:
    at: float
    n: int
    to_drone: bool = field(compare=False)
    channel: str = field(compare=False)
    data: bytes = field(compare=False)


class Pair:
    """Link + drone + a network losing ``loss`` of the datagrams each way, with 1-15 ms jitter."""

    def __init__(self, seed: int, loss: float, config: LinkConfig | None = None) -> None:
        self.link = DroneLink(config or LinkConfig())
        self.drone = FakeDrone()
        self.rng = random.Random(seed)
        self.loss = loss
        self.blackout_until = -1.0
        self.mute_at_until = -1.0
        self.t = 0.0
        self.queue: list[_Packet] = []
        self.n = 0
        self.lost = 0
        self.events: list[LinkEvent] = []

    def _send(self, to_drone: bool, channel: str, data: bytes) -> None:
        muted = to_drone and channel == "at" and self.t < self.mute_at_until
        if muted or self.t < self.blackout_until or self.rng.random() < self.loss:
            self.lost += 1
            return
        self.n += 1
        delay = self.rng.uniform(0.001, 0.015)  # enough to reorder navdata now and then
        heapq.heappush(self.queue, _Packet(self.t + delay, self.n, to_drone, channel, data))

    def run_until(self, end: float, stop: type[LinkEvent] | None = None) -> bool:
        steps = 0
        while self.t < end:
            steps += 1
            assert steps < 100_000, f"simulation stuck at t={self.t} (timer {self.link.get_timer()})"
            nxt = min(self.link.get_timer(), self.drone.next_nav if self.drone.streaming else end, end)
            if self.queue:
                nxt = min(nxt, self.queue[0].at)
            self.t = max(self.t, nxt)
            while self.queue and self.queue[0].at <= self.t:
                p = heapq.heappop(self.queue)
                if not p.to_drone:
                    self.events.extend(self.link.receive_navdata(p.data, DRONE_NAVDATA, self.t))
                elif p.channel == "navdata":
                    self.drone.trigger(self.t)
                else:
                    self.drone.receive_at(p.data, self.t)
            for data in self.drone.advance(self.t):
                self._send(False, "navdata", data)
            self.events.extend(self.link.handle_timer(self.t))
            for channel, data in self.link.datagrams_to_send(self.t):
                self._send(True, channel, data)
            if stop is not None and any(isinstance(e, stop) for e in self.events):
                return True
            if self.t >= end:
                break
        return False

    def of(self, kind: type[LinkEvent]) -> list[LinkEvent]:
        return [e for e in self.events if isinstance(e, kind)]


def _configured(seed: int, loss: float) -> Pair:
    pair = Pair(seed, loss)
    for key, value in MISSION_CONFIG:
        pair.link.configure(key, value)
    return pair


def _check_store(pair: Pair) -> None:
    cfg = pair.link.config
    assert pair.drone.ids == (cfg.session_id, cfg.profile_id, cfg.application_id)
    store = pair.drone.store
    assert store["general:navdata_demo"] == "TRUE" and store["general:navdata_options"] == "65537"
    assert store["control:outdoor"] == "FALSE" and store["control:altitude_max"] == "3000"
    # The user-category limits reached the store, so CONFIG_IDS came right before them.
    assert float(store["control:euler_angle_max"]) == 0.25
    assert float(store["control:control_yaw"]) == 3.0
    assert not pair.drone.bootstrap and not pair.drone.ack


def test_handshake_completes_without_loss() -> None:
    pair = _configured(seed=0, loss=0.0)
    assert pair.run_until(10.0, stop=Ready)
    assert not pair.of(ConfigFailed) and pair.link.counters.config_retries == 0
    assert len(pair.of(ConfigAcked)) == 5 + len(MISSION_CONFIG)
    pair.run_until(pair.t + 0.2)  # the last CTRL 5
    _check_store(pair)
    assert pair.t < 2.0  # 11 CONFIGs, each ~2 navdata periods: well under 2 s of simulated time


@pytest.mark.parametrize("seed", range(6))
def test_handshake_completes_under_20_percent_loss(seed: int) -> None:
    pair = _configured(seed, loss=0.2)
    assert pair.run_until(30.0, stop=Ready), f"not ready after 30 s: {pair.events[-5:]}"
    assert pair.lost > 0
    assert not pair.of(ConfigFailed), pair.of(ConfigFailed)
    pair.run_until(pair.t + 1.0)
    _check_store(pair)
    assert pair.link.ready
    # Lost CTRL 5s did not stall anything (node-ar-drone's bug): bit 6 is clear at the end.
    assert not pair.link.navdata or not pair.link.navdata.has(S.COMMAND)


def test_loss_cost_is_retries_not_a_stall() -> None:
    """Across seeds, loss shows up as retries and time, never as a stuck queue."""
    retries = []
    for seed in range(6):
        pair = _configured(seed, loss=0.2)
        assert pair.run_until(30.0, stop=Ready)
        retries.append(pair.link.counters.config_retries)
    assert sum(retries) > 0


@pytest.mark.parametrize("seed", range(4))
def test_takeoff_and_state_aware_emergency_under_loss(seed: int) -> None:
    pair = _configured(seed, loss=0.2)
    assert pair.run_until(30.0, stop=Ready)
    pair.link.takeoff()
    assert pair.run_until(pair.t + 5.0, stop=TookOff)
    assert pair.drone.flying
    pair.events.clear()
    pair.link.emergency_stop()
    assert pair.run_until(pair.t + 5.0, stop=EmergencyChanged)
    pair.run_until(pair.t + 3.0)  # bit 8 must not be pressed again: no toggle back
    assert pair.drone.emergency and pair.drone.emergency_toggles == 1
    assert [e.on for e in pair.of(EmergencyChanged)] == [True]  # type: ignore[attr-defined]
    pair.events.clear()
    pair.link.clear_emergency()
    assert pair.run_until(pair.t + 5.0, stop=EmergencyChanged)
    pair.run_until(pair.t + 3.0)
    assert not pair.drone.emergency and pair.drone.emergency_toggles == 2
    assert not pair.drone.flying  # the take-off level was dropped in emergency


def test_blackout_over_2s_reconnects_with_seq_1_and_resumes_configuration() -> None:
    pair = _configured(seed=1, loss=0.0)
    assert pair.run_until(10.0, stop=Ready)
    before = pair.link.next_seq
    pair.events.clear()
    pair.blackout_until = pair.t + 3.0  # both directions dead for 3 s
    pair.link.configure("control:altitude_max", 2000)
    pair.run_until(pair.t + 2.9)
    assert pair.of(LinkLost) and not pair.link.connected
    assert pair.drone.last_seq is None  # the drone gave up on us and reset its counter
    assert pair.run_until(pair.t + 3.0, stop=Connected)
    assert pair.link.next_seq < before  # restarted from 1
    assert pair.run_until(pair.t + 3.0, stop=ConfigAcked)
    pair.run_until(pair.t + 0.5)
    assert pair.drone.store["control:altitude_max"] == "2000"
    assert not pair.of(ConfigFailed)


def test_comwdg_answers_the_drones_watchdog_bit() -> None:
    pair = Pair(seed=2, loss=0.0)
    assert pair.run_until(10.0, stop=Ready)
    pair.run_until(pair.t + 1.0)
    sent: list[float] = []
    original = pair._send

    def spy(to_drone: bool, channel: str, data: bytes) -> None:
        if to_drone and channel == "at":
            sent.extend(pair.t for sc in decode_datagram(data).commands if isinstance(sc.command, Comwdg))
        original(to_drone, channel, data)

    pair._send = spy  # type: ignore[method-assign]
    pair.events.clear()
    pair.run_until(pair.t + 1.0)
    assert sent == []  # steady traffic: the drone never shows bit 30, no COMWDG
    mute_start = pair.t
    pair.mute_at_until = pair.t + 0.5  # AT lost for 0.5 s: the drone trips its watchdog (> 250 ms)
    pair.run_until(pair.t + 1.0)
    tripped = [
        e
        for e in pair.of(NavdataReceived)
        if e.navdata.has(S.COM_WATCHDOG)  # type: ignore[attr-defined]
    ]
    assert tripped and sent
    assert len(sent) == len(tripped)  # once per navdata packet showing bit 30, not every tick
    assert all(t >= mute_start + 0.25 for t in sent)


# --- the same link against the project's emulator (sim_backend), in lockstep ---------------------


def _lockstep(
    emu: Emulator,
    link: DroneLink,
    events: list[LinkEvent],
    t: float,
    end: float,
    stop: type[LinkEvent] | None = None,
) -> tuple[float, bool]:
    me = ("10.0.0.2", 40000)  # the ground station's address as the emulator sees it
    steps = 0
    while t < end:
        steps += 1
        assert steps < 200_000, f"lockstep stuck at t={t}"
        t = max(t, min(link.get_timer(), emu.get_timer(), end))
        for o in emu.datagrams_to_send(t):
            events.extend(link.receive_navdata(o.data, ("192.168.1.1", o.src_port), t))
        events.extend(link.handle_timer(t))
        for channel, data in link.datagrams_to_send(t):
            emu.receive(NAVDATA_PORT if channel == "navdata" else AT_PORT, data, me, t)
        if stop is not None and any(isinstance(e, stop) for e in events):
            return t, True
    return t, False


@pytest.mark.parametrize("seed", range(6))
def test_against_the_emulator_with_loss_duplicates_reordering_and_corruption(seed: int) -> None:
    # No corruption towards the drone: AT text has no checksum, so a flipped digit in a REF word can
    # set bit 8 and toggle the emergency whatever the client does (real links rely on the UDP/Wi-Fi
    # checksums for that). Corrupted navdata is the link's business and is included.
    at_faults = FaultConfig(loss=0.2, duplicate=0.05, reorder=0.1, jitter_s=0.005)
    nav_faults = FaultConfig(loss=0.2, duplicate=0.05, reorder=0.1, corrupt=0.02, jitter_s=0.005)
    emu = Emulator(
        EmulatorConfig(model="simplified", seed=seed, at_faults=at_faults, navdata_faults=nav_faults)
    )
    emu.start(0.0)
    # An attempt fails ~25 % of the time here (loss, plus reordered CONFIGs overtaken by the next
    # tick and so dropped by the drone's sequence rule): 6 retries make a give-up ~1e-4 per key.
    link = DroneLink(LinkConfig(config_retries=6))
    for key, value in MISSION_CONFIG:
        link.configure(key, value)
    events: list[LinkEvent] = []
    t, ok = _lockstep(emu, link, events, 0.0, 30.0, Ready)
    assert ok and not [e for e in events if isinstance(e, ConfigFailed)]
    t, _ = _lockstep(emu, link, events, t, t + 0.5)
    store = emu.firmware.store
    assert float(store.get("control:euler_angle_max")) == 0.25
    assert float(store.get("control:control_yaw")) == 3.0
    assert int(store.get("general:navdata_options"), 0) == 65537
    link.takeoff()
    t, ok = _lockstep(emu, link, events, t, t + 10.0, TookOff)
    assert ok
    t, _ = _lockstep(emu, link, events, t, t + 2.0)
    assert emu.truth().z_m > 0.5
    events.clear()
    link.emergency_stop()
    t, ok = _lockstep(emu, link, events, t, t + 5.0, EmergencyChanged)
    assert ok
    t, _ = _lockstep(emu, link, events, t, t + 3.0)
    assert emu.firmware.emergency  # held, never toggled back
    assert [e.on for e in events if isinstance(e, EmergencyChanged)] == [True]
    c = link.counters
    # The faults were real: the link saw reordered and corrupted navdata and carried on.
    assert c.navdata_dropped_out_of_order + c.navdata_bad > 0
