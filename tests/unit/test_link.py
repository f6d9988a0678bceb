"""DroneLink, driven with an injected clock: bytes out decoded with the real AT codec, navdata in
built with the real navdata encoder. Pure: no sockets, no sleeps."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto.at import (
    AtCommand,
    Calib,
    Comwdg,
    Config,
    ConfigIds,
    Ctrl,
    Ftrim,
    Pcmd,
    Ref,
    SequencedCommand,
    decode_datagram,
)
from ardrone_proto.constants import NAVDATA_TRIGGER_UNICAST, ArdroneState, CtrlState
from ardrone_proto.errors import LinkError
from ardrone_proto.link import (
    DEFAULT_APPLICATION_ID,
    DEFAULT_PROFILE_ID,
    DEFAULT_SESSION_ID,
    BadNavdata,
    CommandTimeout,
    ConfigAcked,
    ConfigFailed,
    Connected,
    DroneLink,
    DroppedNavdata,
    EmergencyChanged,
    Landed,
    LinkConfig,
    LinkEvent,
    LinkLost,
    NavdataReceived,
    Ready,
    TookOff,
    make_id,
)
from ardrone_proto.navdata import Demo, encode_bootstrap, encode_demo_packet

DRONE = ("192.168.1.1", 5554)
S = ArdroneState
IDLE = S.ALTITUDE | S.CAMERA | S.PIC_VERSION | S.ATCODEC_THREAD_ON | S.NAVDATA_THREAD_ON
IDLE |= S.VIDEO_THREAD_ON | S.ACQ_THREAD_ON
BOOT = IDLE | S.NAVDATA_BOOTSTRAP | S.NAVDATA_DEMO
LANDED = IDLE | S.NAVDATA_DEMO
FLYING = LANDED | S.FLY | S.USER_FEEDBACK_START
STARTUP_KEYS = [
    "general:navdata_demo",
    "custom:session_id",
    "custom:profile_id",
    "custom:application_id",
    "general:navdata_options",
]


class Harness:
    """A link, a clock, and a navdata sequence counter."""

    def __init__(self, config: LinkConfig | None = None) -> None:
        self.link = DroneLink(config or LinkConfig())
        self.t = 100.0
        self.seq = 0
        self.events: list[LinkEvent] = []
        self.sent: list[tuple[float, str, bytes]] = []

    def nav(self, state: int, seq: int | None = None, source: tuple[str, int] = DRONE) -> list[LinkEvent]:
        if seq is None:
            self.seq += 1
            seq = self.seq
        if state & S.NAVDATA_BOOTSTRAP:
            data = encode_bootstrap(state, seq)
        else:
            major = CtrlState.FLYING if state & S.FLY else CtrlState.LANDED
            data = encode_demo_packet(state, seq, Demo(flight_state=int(major)))
        ev = self.link.receive_navdata(data, source, self.t)
        self.events.extend(ev)
        return ev

    def send(self) -> list[tuple[str, bytes]]:
        self.events.extend(self.link.handle_timer(self.t))
        out = self.link.datagrams_to_send(self.t)
        self.events.extend(self.link.handle_timer(self.t))
        self.sent.extend((self.t, ch, d) for ch, d in out)
        return [(str(ch), d) for ch, d in out]

    def tick(self, dt: float = 0.030) -> list[list[AtCommand]]:
        """Advance by dt, send; the AT datagrams as decoded command lists."""
        self.t += dt
        return [cmds_of(d) for ch, d in self.send() if ch == "at"]

    def take(self, kind: type[LinkEvent]) -> list[LinkEvent]:
        return [e for e in self.events if isinstance(e, kind)]


def seqcmds_of(data: bytes) -> list[SequencedCommand]:
    dg = decode_datagram(data)
    assert not dg.errors and not dg.unknown, dg
    return list(dg.commands)


def cmds_of(data: bytes) -> list[AtCommand]:
    return [sc.command for sc in seqcmds_of(data)]


def flat(datagrams: list[list[AtCommand]]) -> list[AtCommand]:
    return [c for d in datagrams for c in d]


def configs_in(datagrams: list[list[AtCommand]]) -> list[Config]:
    return [c for c in flat(datagrams) if isinstance(c, Config)]


def refs_in(datagrams: list[list[AtCommand]]) -> list[Ref]:
    return [c for c in flat(datagrams) if isinstance(c, Ref)]


def has_ctrl5(datagrams: list[list[AtCommand]]) -> bool:
    return Ctrl(5, 0) in flat(datagrams)


def run_handshake(h: Harness, state: int = LANDED, max_ticks: int = 400) -> list[Config]:
    """Play a perfect drone: ack bit 6 after each CONFIG, clear it on CTRL 5."""
    ack = False
    sent: list[Config] = []
    boot = bool(state & S.NAVDATA_BOOTSTRAP)
    for _ in range(max_ticks):
        dgs = h.tick()
        for c in flat(dgs):
            if isinstance(c, Config):
                sent.append(c)
                ack = True
                if c.key == "general:navdata_demo":
                    boot = False
            elif c == Ctrl(5, 0):
                ack = False
        base = (BOOT if boot else state) | (S.COMMAND if ack else 0)
        h.nav(base)
        if h.link.ready and not ack:
            return sent
    raise AssertionError("handshake did not finish")


def connected(config: LinkConfig | None = None, state: int = LANDED) -> Harness:
    """A link whose start-up configuration is done against ``state``."""
    h = Harness(config)
    h.send()
    run_handshake(h, state)
    h.events.clear()
    return h


# --- start-up -------------------------------------------------------------------------------------


def test_first_call_triggers_navdata_and_sends_no_ref_before_any_state() -> None:
    h = Harness()
    assert h.link.get_timer() == float("-inf")
    out = h.send()
    assert out[0] == ("navdata", NAVDATA_TRIGGER_UNICAST) == ("navdata", b"\x01\x00\x00\x00")
    at = [cmds_of(d) for ch, d in out if ch == "at"]
    assert at == [[Pcmd.hover()]]  # no REF, no CONFIG: the state is not known yet
    assert seqcmds_of(out[1][1])[0].seq == 1
    for _ in range(5):
        assert not refs_in(h.tick()) and not configs_in(h.tick())


def test_handshake_order_contents_and_config_ids_pairing() -> None:
    h = Harness()
    h.link.configure("control:outdoor", False)
    h.link.configure("control:euler_angle_max", 0.25)
    h.link.configure("control:control_vz_max", 1000)
    h.link.configure("control:control_yaw", "3.0")
    h.link.configure("control:altitude_max", 3000)
    h.link.configure("control:flight_without_shell", True)
    h.send()
    h.nav(BOOT)
    assert h.take(Connected) and not h.link.ready
    ack, boot = False, True
    config_datagrams: list[list[AtCommand]] = []
    for _ in range(400):
        dgs = h.tick()
        for d in dgs:
            if any(isinstance(c, Config) for c in d):
                config_datagrams.append(d)
                ack = True
                boot = boot and not any(isinstance(c, Config) and c.key == "general:navdata_demo" for c in d)
            if Ctrl(5, 0) in d:
                ack = False
        h.nav((BOOT if boot else LANDED) | (S.COMMAND if ack else 0))
        if h.link.ready and not ack:
            break
    keys = [next(c for c in d if isinstance(c, Config)).key for d in config_datagrams]
    assert keys == [
        *STARTUP_KEYS,
        "control:outdoor",
        "control:euler_angle_max",
        "control:control_vz_max",
        "control:control_yaw",
        "control:altitude_max",
        "control:flight_without_shell",
    ]
    ids = ConfigIds(DEFAULT_SESSION_ID, DEFAULT_PROFILE_ID, DEFAULT_APPLICATION_ID)
    by_key = {next(c for c in d if isinstance(c, Config)).key: d for d in config_datagrams}
    # Every CONFIG is alone in its datagram, after CONFIG_IDS exactly for the non-common keys.
    for key in (
        "general:navdata_demo",
        "control:outdoor",
        "control:altitude_max",
        "control:flight_without_shell",
    ):
        assert len(by_key[key]) == 1, by_key[key]
    for key in (
        "custom:session_id",
        "custom:profile_id",
        "custom:application_id",
        "general:navdata_options",
        "control:euler_angle_max",
        "control:control_vz_max",
        "control:control_yaw",
    ):
        assert len(by_key[key]) == 2 and by_key[key][0] == ids, by_key[key]
    assert by_key["general:navdata_demo"][0] == Config("general:navdata_demo", "TRUE")
    assert by_key["custom:session_id"][1] == Config("custom:session_id", DEFAULT_SESSION_ID)
    assert by_key["general:navdata_options"][1] == Config("general:navdata_options", "65537")
    assert by_key["control:outdoor"][0] == Config("control:outdoor", "FALSE")
    assert by_key["control:flight_without_shell"][0] == Config("control:flight_without_shell", "TRUE")
    assert float(by_key["control:euler_angle_max"][1].value) == 0.25  # config.format_value text
    assert by_key["control:control_yaw"][1].value == "3.0"
    acked = [e.key for e in h.take(ConfigAcked)]  # type: ignore[attr-defined]
    assert acked == keys
    assert len(h.take(Ready)) == 1 and not h.take(ConfigFailed)
    assert h.link.counters.config_retries == 0


def test_default_ids_are_8_hex_crc32_of_names() -> None:
    assert make_id("groundstation") == f"{0xFFFFFFFF & __import__('zlib').crc32(b'groundstation'):08x}"
    for i in (DEFAULT_SESSION_ID, DEFAULT_PROFILE_ID, DEFAULT_APPLICATION_ID):
        assert len(i) == 8 and int(i, 16) >= 0
    assert len({DEFAULT_SESSION_ID, DEFAULT_PROFILE_ID, DEFAULT_APPLICATION_ID}) == 3


def test_full_mode_and_no_multiconfig() -> None:
    h = Harness(LinkConfig(navdata_mode="full", multiconfig=False))
    h.send()
    h.nav(BOOT)
    sent = run_handshake(h)
    assert [(c.key, c.value) for c in sent] == [
        ("general:navdata_demo", "FALSE"),
        ("general:navdata_options", str((1 << 28) - 1)),
    ]
    assert not any(isinstance(c, ConfigIds) for _, ch, d in h.sent if ch == "at" for c in cmds_of(d))


def test_ack_wait_then_ctrl5_repeated_every_tick_until_bit6_clears() -> None:
    h = Harness(LinkConfig(multiconfig=False))
    h.send()
    h.nav(BOOT)
    dgs = h.tick()
    assert configs_in(dgs) == [Config("general:navdata_demo", "TRUE")]
    # Not acknowledged yet: nothing else is sent, no CTRL 5, no next CONFIG.
    for _ in range(5):
        h.nav(BOOT)
        dgs = h.tick(0.030)
        assert not configs_in(dgs) and not has_ctrl5(dgs)
    h.nav(LANDED | S.COMMAND)
    assert [e.key for e in h.take(ConfigAcked)] == ["general:navdata_demo"]  # type: ignore[attr-defined]
    # The drone keeps bit 6 (as if every CTRL 5 were lost): CTRL 5 every tick, never stalls on one.
    for _ in range(10):
        dgs = h.tick()
        assert has_ctrl5(dgs) and not configs_in(dgs)
        h.nav(LANDED | S.COMMAND)
    h.nav(LANDED)
    dgs = h.tick()
    assert not has_ctrl5(dgs)
    assert configs_in(dgs) == [Config("general:navdata_options", "65537")]


def test_bit6_already_set_means_ctrl5_before_the_config() -> None:
    h = Harness(LinkConfig(multiconfig=False))
    h.send()
    h.nav(LANDED | S.COMMAND)  # left set by someone else
    for _ in range(3):
        dgs = h.tick()
        assert has_ctrl5(dgs) and not configs_in(dgs)
        h.nav(LANDED | S.COMMAND)
    h.nav(LANDED)
    dgs = h.tick()
    assert configs_in(dgs) == [Config("general:navdata_demo", "TRUE")] and not has_ctrl5(dgs)


def test_ack_timeout_retries_then_gives_up_and_goes_on() -> None:
    cfg = LinkConfig(multiconfig=False, config_ack_timeout_s=0.5, config_retries=3)
    h = Harness(cfg)
    h.send()
    h.nav(BOOT)
    demo_sends: list[float] = []
    other: list[Config] = []
    for _ in range(120):  # 3.6 s, navdata every tick, never acknowledged
        dgs = h.tick()
        for c in configs_in(dgs):
            (demo_sends.append(h.t) if c.key == "general:navdata_demo" else other.append(c))
        h.nav(BOOT)
    assert len(demo_sends) == 4  # 1 + 3 retries
    gaps = [b - a for a, b in itertools.pairwise(demo_sends)]
    assert all(0.5 <= g < 0.5 + 0.031 for g in gaps), gaps
    failed = h.take(ConfigFailed)
    assert next((e.key, "no acknowledgement" in e.reason) for e in failed) == ("general:navdata_demo", True)  # type: ignore[attr-defined]
    assert h.link.counters.config_retries >= 3 and h.link.counters.configs_failed >= 1
    # No stall: the next key was sent after the give-up.
    assert other and other[0].key == "general:navdata_options"


def test_stuck_bit6_fails_the_config_without_stalling() -> None:
    h = Harness(LinkConfig(multiconfig=False, config_retries=1, config_ack_timeout_s=0.2))
    h.link.configure("control:outdoor", False)
    h.send()
    for _ in range(60):
        h.nav(LANDED | S.COMMAND)
        h.tick()
    failed = [(e.key, e.reason) for e in h.take(ConfigFailed)]  # type: ignore[attr-defined]
    assert [k for k, _ in failed] == ["general:navdata_demo", "general:navdata_options", "control:outdoor"]
    assert all("stayed set" in r for _, r in failed)
    assert h.link.ready and h.take(Ready)


def test_navdata_demo_acked_when_bootstrap_is_left_without_bit6() -> None:
    h = Harness(LinkConfig(multiconfig=False))
    h.send()
    h.nav(BOOT)
    assert configs_in(h.tick())[0].key == "general:navdata_demo"
    h.nav(LANDED)  # out of bootstrap, no bit 6 (a firmware that does not ack this one)
    assert [e.key for e in h.take(ConfigAcked)] == ["general:navdata_demo"]  # type: ignore[attr-defined]


def test_reboot_back_to_bootstrap_replays_the_configuration() -> None:
    h = Harness(LinkConfig(multiconfig=False))
    h.link.configure("control:altitude_max", 2500)
    h.send()
    h.nav(BOOT)
    run_handshake(h)
    h.nav(BOOT)  # rebooted
    assert not h.link.ready
    sent = run_handshake(h, BOOT)
    assert [c.key for c in sent] == [
        "general:navdata_demo",
        "general:navdata_options",
        "control:altitude_max",
    ]


def test_configure_validates_at_call_time() -> None:
    link = DroneLink()
    with pytest.raises(ValueError):
        link.configure('bad"key', "1")
    with pytest.raises(ValueError):
        link.configure("control:euler_angle_max", float("nan"))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"session_id": "xyz"},
        {"application_id": "1234567"},
        {"tick_period_s": 0.0},
        {"config_retries": -1},
        {"navdata_port": 0},
        {"navdata_mode": "fast"},
        {"link_lost_after_s": float("nan")},
        {"emergency_release_ticks": 0},
    ],
)
def test_link_config_rejects_bad_values(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        LinkConfig(**kwargs)  # type: ignore[arg-type]


# --- the tick -------------------------------------------------------------------------------------


def test_ref_and_pcmd_every_30ms_in_one_datagram() -> None:
    h = connected()
    h.link.set_pcmd(Pcmd.progressive(0.1, -0.2, 0.3, 0.0))
    start = h.t
    h.sent.clear()
    at_times: list[float] = []
    for _ in range(60):  # poll every 5 ms for 0.3 s
        h.t += 0.005
        out = h.send()
        for ch, d in out:
            if ch == "at":
                at_times.append(h.t)
                cmds = cmds_of(d)
                assert isinstance(cmds[0], Ref) and cmds[1] == Pcmd.progressive(0.1, -0.2, 0.3, 0.0)
                assert cmds[0].value == 0x11540000
        if h.t - start > 0.02 and int((h.t - start) / 0.005) % 13 == 0:
            h.nav(LANDED)  # navdata at ~15 Hz
    gaps = [round(b - a, 6) for a, b in itertools.pairwise(at_times)]
    assert len(at_times) >= 9 and all(g == pytest.approx(0.030, abs=0.0051) for g in gaps), gaps
    assert h.link.get_timer() <= h.t + 0.030


def test_tick_schedule_does_not_burst_after_a_stall() -> None:
    h = connected()
    h.t += 1.0  # the runner was late
    assert len([1 for ch, _ in h.send() if ch == "at"]) == 1
    h.t += 0.001
    assert not [1 for ch, _ in h.send() if ch == "at"]


def test_comwdg_once_per_navdata_with_bit30() -> None:
    h = connected()
    assert not any(isinstance(c, Comwdg) for c in flat(h.tick()))
    h.nav(LANDED | S.COM_WATCHDOG)
    assert Comwdg() in flat(h.tick())
    assert Comwdg() not in flat(h.tick())
    h.nav(BOOT | S.COM_WATCHDOG)  # the SDK skips it in bootstrap
    assert Comwdg() not in flat(h.tick())


def test_navdata_retriggered_after_100ms_of_silence_only() -> None:
    h = connected()
    h.nav(LANDED)
    t0 = h.t
    triggers: list[float] = []
    for i in range(1, 40):  # navdata every 60 ms for 0.6 s: no re-trigger
        h.t = t0 + i * 0.015
        triggers += [h.t for ch, _ in h.send() if ch == "navdata"]
        if i % 4 == 0:
            h.nav(LANDED)
    assert triggers == []
    t1 = h.t
    for i in range(1, 30):  # silence: every 100 ms
        h.t = t1 + i * 0.010
        triggers += [round(h.t - t1, 3) for ch, _ in h.send() if ch == "navdata"]
    last_nav = t0 + 36 * 0.015
    assert triggers and triggers[0] == pytest.approx(last_nav + 0.1 - t1, abs=0.011)
    assert all(b - a == pytest.approx(0.1, abs=0.011) for a, b in itertools.pairwise(triggers))


def test_at_sequence_numbers_monotonic_across_a_short_reconnect() -> None:
    h = connected()
    for _ in range(10):
        h.tick()
        h.nav(LANDED)
    for _ in range(50):  # 1.5 s of silence: link lost (> 1 s), but < 2 s
        h.tick()
    assert h.take(LinkLost)
    for _ in range(10):
        h.nav(LANDED)
        h.tick()
    assert h.take(Connected)
    seqs = [sc.seq for _, ch, d in h.sent if ch == "at" for sc in seqcmds_of(d)]
    assert seqs == list(range(1, len(seqs) + 1))


def test_at_sequence_restarts_at_1_after_more_than_2s_of_loss() -> None:
    h = connected()
    h.tick()
    h.nav(LANDED)
    for _ in range(80):  # 2.4 s of silence
        h.tick()
    before = h.link.next_seq
    assert before > 100
    h.sent.clear()
    h.nav(LANDED)
    assert h.link.next_seq == 1
    h.tick()
    h.tick()
    seqs = [sc.seq for _, ch, d in h.sent if ch == "at" for sc in seqcmds_of(d)]
    assert seqs[0] == 1 and seqs == list(range(1, len(seqs) + 1))


def test_ref_suppressed_while_lost_and_reconciled_on_reconnect() -> None:
    h = connected(state=FLYING)
    assert refs_in(h.tick()) == [Ref(takeoff=True)]  # connected to a flying drone: keep it flying
    for _ in range(40):
        h.tick()
    assert h.take(LinkLost)
    assert not refs_in(h.tick())  # unknown state: nothing that changes the flight state
    h.nav(LANDED)  # it landed on its own meanwhile
    assert refs_in(h.tick()) == [Ref(takeoff=False)]  # and must not take off again


# --- navdata acceptance -------------------------------------------------------------------------


def test_foreign_source_dropped_and_counted() -> None:
    h = Harness()
    for src in (("192.168.1.2", 5554), ("192.168.1.1", 5555), ("127.0.0.1", 5554)):
        ev = h.nav(LANDED, source=src)
        assert len(ev) == 1 and isinstance(ev[0], DroppedNavdata) and "foreign" in ev[0].reason
    assert h.link.counters.navdata_dropped_foreign == 3
    assert h.link.counters.navdata_received == 0 and h.link.navdata is None


def test_out_of_order_dropped_and_expectation_reset_by_bit30_or_silence() -> None:
    h = Harness()
    h.nav(LANDED, seq=10)
    ev = h.nav(LANDED, seq=10)
    assert isinstance(ev[0], DroppedNavdata) and "out of order" in ev[0].reason
    h.nav(LANDED, seq=5)
    assert h.link.counters.navdata_dropped_out_of_order == 2
    assert any(isinstance(e, NavdataReceived) for e in h.nav(LANDED, seq=11))
    # The watchdog bit resets the expectation (the drone's counter may have restarted).
    assert any(isinstance(e, NavdataReceived) for e in h.nav(LANDED | S.COM_WATCHDOG, seq=3))
    assert any(isinstance(e, NavdataReceived) for e in h.nav(LANDED, seq=4))
    # So does silence (a rebooted drone counts from 1 again).
    h.t += 1.5
    assert any(isinstance(e, NavdataReceived) for e in h.nav(LANDED, seq=1))
    assert h.link.counters.navdata_dropped_out_of_order == 2
    assert h.link.counters.navdata_received == 5


def test_bad_navdata_reported_never_raised() -> None:
    h = Harness()
    good = encode_demo_packet(LANDED, 7, Demo(flight_state=2))
    bad_cks = good[:-1] + bytes([good[-1] ^ 0xFF])
    for data in (b"", b"\x01\x02", b"\x00" * 24, bad_cks, good[:100]):
        ev = h.link.receive_navdata(data, DRONE, h.t)
        assert len(ev) == 1 and isinstance(ev[0], BadNavdata), (data[:8], ev)
    assert h.link.counters.navdata_bad == 5
    assert any(isinstance(e, NavdataReceived) for e in h.link.receive_navdata(good, DRONE, h.t))


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=600))
def test_any_bytes_are_navdata_or_an_event(data: bytes) -> None:
    link = DroneLink()
    events = link.receive_navdata(data, DRONE, 1.0)
    assert events and all(isinstance(e, LinkEvent) for e in events)
    c = link.counters
    assert c.navdata_bad + c.navdata_received == 1


# --- flight goals ---------------------------------------------------------------------------------


def test_takeoff_refused_without_state() -> None:
    with pytest.raises(LinkError):
        DroneLink().takeoff()


def test_takeoff_repeated_until_fly_bit_then_land_until_cleared() -> None:
    h = connected()
    h.link.takeoff()
    for _ in range(10):
        assert refs_in(h.tick()) == [Ref(takeoff=True)]
        h.nav(LANDED)
    h.nav(FLYING)
    assert h.take(TookOff) and not h.take(CommandTimeout)
    assert refs_in(h.tick()) == [Ref(takeoff=True)]  # stays flying
    h.link.land()
    for _ in range(10):
        assert refs_in(h.tick()) == [Ref(takeoff=False)]
        h.nav(FLYING)
    h.nav(LANDED)
    assert h.take(Landed)
    h.t += 20
    h.send()
    assert not h.take(CommandTimeout)


def test_takeoff_timeout_is_an_event_and_drops_the_takeoff_level() -> None:
    h = connected(LinkConfig(takeoff_timeout_s=1.0))
    h.link.takeoff()
    for _ in range(40):
        h.tick()
        h.nav(LANDED)
    assert [e.what for e in h.take(CommandTimeout)] == ["takeoff"]  # type: ignore[attr-defined]
    assert refs_in(h.tick()) == [Ref(takeoff=False)]


def test_land_timeout_is_an_event() -> None:
    h = connected(LinkConfig(land_timeout_s=0.5), state=FLYING)
    h.link.land()
    for _ in range(30):
        h.tick()
        h.nav(FLYING)
    assert [e.what for e in h.take(CommandTimeout)] == ["land"]  # type: ignore[attr-defined]


def test_unsolicited_landing_clears_the_takeoff_level() -> None:
    h = connected(state=FLYING)
    h.nav(LANDED)  # battery critical: it landed by itself
    assert h.take(Landed)
    assert refs_in(h.tick()) == [Ref(takeoff=False)]


def test_takeoff_asked_while_still_landing_is_kept() -> None:
    h = connected(state=FLYING)
    h.link.land()
    h.tick()
    h.nav(FLYING)
    h.link.takeoff()  # changed its mind before the landing finished
    h.nav(LANDED)
    assert h.take(Landed)
    assert refs_in(h.tick()) == [Ref(takeoff=True)]
    h.nav(FLYING)
    assert h.take(TookOff) and not h.take(CommandTimeout)
    assert refs_in(h.tick()) == [Ref(takeoff=True)]


def test_takeoff_during_a_landing_that_never_happens_is_not_a_failure() -> None:
    h = connected(LinkConfig(takeoff_timeout_s=0.5), state=FLYING)
    h.link.land()
    h.tick()
    h.link.takeoff()
    for _ in range(30):  # the drone never saw the land: it keeps flying
        h.tick()
        h.nav(FLYING)
    assert not h.take(CommandTimeout) and not h.take(Landed)
    assert refs_in(h.tick()) == [Ref(takeoff=True)]


def test_ftrim_only_landed_calibrate_only_flying() -> None:
    h = connected()
    with pytest.raises(LinkError):
        h.link.calibrate()
    h.link.ftrim()
    assert Ftrim() in flat(h.tick())
    assert Ftrim() not in flat(h.tick())
    h.nav(FLYING)
    with pytest.raises(LinkError):
        h.link.ftrim()
    h.link.calibrate(0)
    assert Calib(0) in flat(h.tick())


# --- emergency ------------------------------------------------------------------------------------


def test_emergency_stop_holds_bit8_only_until_navdata_shows_emergency() -> None:
    h = connected(state=FLYING)
    h.link.emergency_stop()
    for _ in range(3):
        assert refs_in(h.tick()) == [Ref(takeoff=False, emergency=True)]
        h.nav(FLYING)
    h.nav(LANDED | S.EMERGENCY)
    assert [e.on for e in h.take(EmergencyChanged)] == [True]  # type: ignore[attr-defined]
    for _ in range(20):
        assert refs_in(h.tick()) == [Ref(takeoff=False, emergency=False)]
        h.nav(LANDED | S.EMERGENCY)
    with pytest.raises(LinkError):
        h.link.takeoff()
    assert not h.take(CommandTimeout)


def test_emergency_stop_when_already_in_emergency_never_sends_bit8() -> None:
    h = connected(state=LANDED | S.EMERGENCY)
    h.link.emergency_stop()
    for _ in range(20):
        assert all(not r.emergency for r in refs_in(h.tick()))
        h.nav(LANDED | S.EMERGENCY)


def test_emergency_stop_on_a_landed_idle_drone_is_a_no_op() -> None:
    h = connected()
    h.link.emergency_stop()
    assert all(not r.emergency for r in refs_in(h.tick()))


def test_emergency_stop_repress_only_after_navdata_proves_no_change() -> None:
    h = connected(LinkConfig(emergency_repress_s=0.3, emergency_release_ticks=2), state=FLYING)
    h.link.emergency_stop()
    bits: list[bool] = []
    for _ in range(30):  # the drone ignores it (it missed the edge), navdata still flowing
        bits += [r.emergency for r in refs_in(h.tick())]
        h.nav(FLYING)
    # Held, then released for exactly 2 ticks (a new 0 -> 1 edge), then held again.
    first_release = bits.index(False)
    assert all(bits[:first_release]) and first_release * 0.03 >= 0.3 - 1e-9
    assert bits[first_release : first_release + 3] == [False, False, True]
    assert [e.what for e in h.take(CommandTimeout)] == []  # type: ignore[attr-defined]
    # Without navdata there is no proof: no release, no re-press.
    h2 = connected(LinkConfig(emergency_repress_s=0.3, link_lost_after_s=5.0), state=FLYING)
    h2.link.emergency_stop()
    assert all(r.emergency for _ in range(30) for r in refs_in(h2.tick()))


def test_emergency_stop_times_out_loudly_but_keeps_trying() -> None:
    h = connected(LinkConfig(emergency_timeout_s=1.0), state=FLYING)
    h.link.emergency_stop()
    for _ in range(100):
        h.tick()
        h.nav(FLYING)
    assert [e.what for e in h.take(CommandTimeout)] == ["emergency_stop"]  # type: ignore[attr-defined]
    assert any(r.emergency for r in refs_in(h.tick()))
    assert h.link.get_timer() > h.t  # no busy timer left behind


def test_emergency_stop_without_any_navdata_waits_for_the_state() -> None:
    h = Harness()
    h.link.emergency_stop()
    assert all(not r.emergency for _ in range(10) for r in refs_in(h.tick()))
    h.nav(FLYING)
    assert refs_in(h.tick()) == [Ref(takeoff=False, emergency=True)]


def test_clear_emergency_state_aware() -> None:
    h = connected(state=FLYING)
    with pytest.raises(LinkError):
        h.link.clear_emergency()  # refused while flying
    with pytest.raises(LinkError):
        DroneLink().clear_emergency()  # unknown state
    h.nav(LANDED)
    h.link.clear_emergency()  # not in emergency: nothing to do
    assert all(not r.emergency for r in refs_in(h.tick()))
    h.nav(LANDED | S.EMERGENCY)
    h.link.clear_emergency()
    for _ in range(3):
        assert refs_in(h.tick()) == [Ref(takeoff=False, emergency=True)]
        h.nav(LANDED | S.EMERGENCY)
    h.nav(LANDED)
    assert [e.on for e in h.take(EmergencyChanged)] == [True, False]  # type: ignore[attr-defined]
    for _ in range(10):
        assert refs_in(h.tick()) == [Ref(takeoff=False, emergency=False)]
        h.nav(LANDED)


def test_clear_after_stop_shows_a_zero_between_the_two_presses() -> None:
    h = connected(state=FLYING)
    h.link.emergency_stop()
    assert refs_in(h.tick())[0].emergency
    h.nav(LANDED | S.EMERGENCY)
    h.link.clear_emergency()  # before any REF without bit 8 was sent
    bits = [r.emergency for _ in range(3) for r in refs_in(h.tick())]
    assert bits == [False, True, True]


def test_clear_emergency_gives_up_after_its_timeout() -> None:
    h = connected(LinkConfig(emergency_timeout_s=0.6), state=LANDED | S.EMERGENCY)
    h.link.clear_emergency()
    for _ in range(40):
        h.tick()
        h.nav(LANDED | S.EMERGENCY)  # cause still present: the drone refuses
    assert [e.what for e in h.take(CommandTimeout)] == ["clear_emergency"]  # type: ignore[attr-defined]
    assert all(not r.emergency for _ in range(10) for r in refs_in(h.tick()))


def test_get_timer_is_the_next_deadline() -> None:
    h = connected()
    h.tick()
    timer = h.link.get_timer()
    assert h.t < timer <= h.t + 0.030 + 1e-9
    h.t = timer
    assert [ch for ch, _ in h.send()].count("at") == 1
