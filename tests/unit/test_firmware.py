"""Each firmware rule, through the wire: AT bytes in, navdata bytes out, in lockstep (no sockets).

AT input is written as literal bytes (what real clients send), not with our encoder, so these
tests pin the wire behaviour; navdata is read back with the project's decoder.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ardrone_proto.config import parse_config_dump
from ardrone_proto.constants import ArdroneState as S
from ardrone_proto.constants import CtrlState
from ardrone_proto.navdata import Navdata, decode_navdata
from sim_backend.emulator import Emulator, EmulatorConfig
from sim_backend.firmware import FirmwareConfig, HoveringMinor

CLIENT = ("127.0.0.1", 40001)
TAKEOFF = 290718208
LAND = 290717696
EMERGENCY = 290717952
DT = 0.005


class Drone:
    """A lockstep harness: a simulated clock, AT datagrams in, decoded navdata out."""

    def __init__(self, **kwargs: object) -> None:
        cfg = EmulatorConfig(model="simplified", **kwargs)  # type: ignore[arg-type]
        self.emu = Emulator(cfg)
        self.t = 0.0
        self.tick = 0
        self.seq = 0
        self.emu.start(0.0)

    def trigger(self) -> None:
        self.emu.receive(5554, b"\x01\x00\x00\x00", CLIENT, self.t)

    def at(self, text: str) -> None:
        self.emu.receive(5556, text.encode("ascii"), CLIENT, self.t)

    def cmd(self, name: str, args: str = "") -> None:
        self.seq += 1
        self.at(f"AT*{name}={self.seq}{args}\r")

    def run(self, seconds: float) -> list[bytes]:
        out: list[bytes] = []
        end = self.tick + round(seconds / DT)
        while self.tick < end:
            self.tick += 1
            self.t = self.tick * DT
            out.extend(o.data for o in self.emu.datagrams_to_send(self.t) if o.src_port == 5554)
        return out

    def nav(self, seconds: float) -> list[Navdata]:
        return [decode_navdata(d) for d in self.run(seconds)]

    def last(self, seconds: float = 0.1) -> Navdata:
        packets = self.nav(seconds)
        assert packets, "no navdata"
        return packets[-1]

    def demo_mode(self) -> None:
        self.trigger()
        self.cmd("CONFIG", ',"general:navdata_demo","TRUE"')
        self.cmd("CTRL", ",5,0")

    def hold(self, seconds: float, name: str, args: str = "") -> list[Navdata]:
        """Repeat a command every 30 ms like node-ar-drone, collecting navdata."""
        out: list[Navdata] = []
        for _ in range(round(seconds / 0.03)):
            self.cmd(name, args)
            out.extend(self.nav(0.03))
        return out

    def take_off(self) -> None:
        packets = self.hold(6.0, "REF", f",{TAKEOFF}")
        assert packets[-1].demo is not None
        assert packets[-1].demo.flight_state == CtrlState.HOVERING


def states(packets: list[Navdata]) -> list[int]:
    seen: list[int] = []
    for p in packets:
        assert p.demo is not None
        if not seen or seen[-1] != p.demo.flight_state:
            seen.append(p.demo.flight_state)
    return seen


def test_bootstrap_matches_the_real_drone_until_navdata_demo_is_written(ardrone_vectors: Path) -> None:
    real = decode_navdata((ardrone_vectors / "navdata_bootstrap.bin").read_bytes())
    d = Drone()
    d.trigger()
    packets = d.run(1.0)
    assert packets and all(len(p) == 24 for p in packets)
    first = decode_navdata(packets[0])
    assert int(first.state) == int(real.state) == 0x4F800C10
    assert first.sequence == 1
    assert [decode_navdata(p).sequence for p in packets] == list(range(1, len(packets) + 1))
    d.cmd("CONFIG", ',"general:navdata_demo","TRUE"')
    later = d.nav(1.0)[1:]
    assert all(len(p.options) >= 1 and p.demo is not None for p in later)
    assert all(p.has(S.NAVDATA_DEMO) and not p.has(S.NAVDATA_BOOTSTRAP) for p in later)


def test_demo_is_15_hz_and_500_bytes_full_is_200_hz() -> None:
    d = Drone()
    d.demo_mode()
    d.run(0.5)
    packets = d.run(1.3)  # 1.3 s = 260 ticks = 20 demo periods exactly
    assert len(packets) == 20 and {len(p) for p in packets} == {500}
    d.cmd("CONFIG", ',"general:navdata_demo","FALSE"')
    d.run(0.1)
    full = d.nav(0.5)
    assert len(full) == 100
    assert not any(p.has(S.NAVDATA_DEMO) for p in full)


def test_navdata_demo_with_any_value_leaves_bootstrap() -> None:
    d = Drone()
    d.trigger()
    d.cmd("CONFIG", ',"general:navdata_demo","yes please"')
    p = d.last(0.2)
    assert not p.has(S.NAVDATA_BOOTSTRAP) and not p.has(S.NAVDATA_DEMO)  # not TRUE: full mode


def test_sequence_rule_drops_old_commands_and_seq_1_resets() -> None:
    d = Drone()
    d.demo_mode()
    d.at(f"AT*REF=50,{TAKEOFF}\r")
    d.run(0.1)
    d.at(f"AT*REF=49,{LAND}\r")  # older: dropped, the drone keeps taking off
    p = d.last(0.2)
    assert p.demo is not None and p.demo.flight_state == CtrlState.TRANS_TAKEOFF
    assert d.emu.firmware.counters.dropped_seq == 1
    d.at(f"AT*REF=50,{LAND}\r")  # equal: dropped too
    assert d.emu.firmware.counters.dropped_seq == 2
    d.at(f"AT*REF=1,{LAND}\r")  # seq 1 always resets the counter
    p = d.last(0.2)
    assert p.demo is not None and p.demo.flight_state in (CtrlState.TRANS_LANDING, CtrlState.LANDED)


def test_node_style_input_seq_0_no_base_bits_lf_and_sloppy_args_accepted() -> None:
    d = Drone()
    d.trigger()
    d.at("AT*CTRL=0,5,0\r")
    d.at('AT*CONFIG=1,"general:navdata_demo","TRUE"\n')
    d.at("AT*REF=2,512\rAT*PCMD=3,0,0,0,0,0\r\x00")
    d.at("AT*FTRIM=4,\r")
    p = d.last(0.3)
    assert p.demo is not None and p.demo.flight_state == CtrlState.TRANS_TAKEOFF
    assert p.has(S.USER_FEEDBACK_START)


def test_ref_bit8_toggles_emergency_on_edges_only() -> None:
    d = Drone()
    d.demo_mode()
    d.take_off()
    p = d.last()
    assert p.has(S.FLY) and not p.has(S.EMERGENCY)
    d.cmd("REF", f",{EMERGENCY | TAKEOFF}")  # 0 -> 1 edge: motors cut
    p = d.last()
    assert p.has(S.EMERGENCY) and not p.has(S.FLY)
    assert p.demo is not None and p.demo.flight_state == CtrlState.LANDED
    d.hold(0.3, "REF", f",{EMERGENCY | TAKEOFF}")  # held: no second toggle
    assert d.last().has(S.EMERGENCY)
    d.cmd("REF", f",{TAKEOFF}")  # released (bit 9 still 1: ignored in emergency)
    d.cmd("REF", f",{EMERGENCY | TAKEOFF}")  # new edge: reset
    p = d.last()
    assert not p.has(S.EMERGENCY)
    # Bit 9 was never seen at 0 since the emergency: it must not take off again.
    packets = d.hold(0.5, "REF", f",{TAKEOFF}")
    assert all(q.demo is not None and q.demo.flight_state == CtrlState.LANDED for q in packets)
    d.cmd("REF", f",{LAND}")
    packets = d.hold(0.3, "REF", f",{TAKEOFF}")
    assert packets[-1].demo is not None and packets[-1].demo.flight_state == CtrlState.TRANS_TAKEOFF


def test_first_ref_with_bit8_counts_as_an_edge_and_takeoff_is_refused_in_emergency() -> None:
    d = Drone()
    d.demo_mode()
    d.cmd("REF", f",{EMERGENCY}")
    assert d.last().has(S.EMERGENCY)
    packets = d.hold(0.5, "REF", f",{TAKEOFF}")
    assert all(p.has(S.EMERGENCY) and not p.has(S.FLY) for p in packets)
    assert all(p.demo is not None and p.demo.flight_state == CtrlState.LANDED for p in packets)


def test_takeoff_refused_on_low_battery() -> None:
    d = Drone(initial_battery_percent=15.0)
    d.demo_mode()
    packets = d.hold(1.0, "REF", f",{TAKEOFF}")
    assert all(p.has(S.VBAT_LOW) for p in packets)
    assert all(p.demo is not None and p.demo.flight_state == CtrlState.LANDED for p in packets)
    assert d.emu.firmware.counters.takeoffs_refused == 1


def test_critical_battery_lands_by_itself() -> None:
    fw = FirmwareConfig(vbat_low_percent=10.2, vbat_critical_percent=10.0)
    d = Drone(initial_battery_percent=10.6, firmware=fw)
    d.demo_mode()
    packets = d.nav(0.2) + d.hold(10.0, "REF", f",{TAKEOFF}")
    seen = states(packets)
    assert seen[:3] == [CtrlState.LANDED, CtrlState.TRANS_TAKEOFF, CtrlState.HOVERING]
    assert CtrlState.TRANS_LANDING in seen and seen[-1] == CtrlState.LANDED
    assert packets[-1].has(S.VBAT_LOW)


def test_flight_cycle_states_bits_and_motion() -> None:
    d = Drone()
    d.demo_mode()
    packets = d.nav(0.2) + d.hold(6.0, "REF", f",{TAKEOFF}")
    assert states(packets) == [CtrlState.LANDED, CtrlState.TRANS_TAKEOFF, CtrlState.HOVERING]
    assert packets[-1].has(S.FLY) and packets[-1].has(S.USER_FEEDBACK_START)
    assert packets[-1].demo is not None and packets[-1].demo.altitude_m > 0.8
    forward = -1056964608  # pitch -0.5 (nose down), as a float-as-int
    fwd = []
    for _ in range(70):
        d.cmd("REF", f",{TAKEOFF}")
        d.cmd("PCMD", f",1,0,{forward},0,0")
        fwd.extend(d.nav(0.03))
    assert fwd[-1].demo is not None and fwd[-1].demo.flight_state == CtrlState.FLYING
    assert fwd[-1].demo.vx_mps > 0.5
    assert d.emu.truth().x_m > 1.0
    hover = d.hold(0.2, "PCMD", ",0,0,0,0,0")
    assert hover[-1].demo is not None and hover[-1].demo.flight_state == CtrlState.HOVERING
    landing = d.hold(6.0, "REF", f",{LAND}")
    assert states(landing)[-2:] == [CtrlState.TRANS_LANDING, CtrlState.LANDED]
    assert not landing[-1].has(S.FLY) and not landing[-1].has(S.USER_FEEDBACK_START)


def test_pcmd_roll_right_moves_right_as_on_the_real_drone() -> None:
    d = Drone()
    d.demo_mode()
    d.take_off()
    right = 1056964608  # roll +0.5 = tilt right
    for _ in range(60):
        d.cmd("REF", f",{TAKEOFF}")
        d.cmd("PCMD", f",1,{right},0,0,0")
        p = d.nav(0.03)
    assert p[-1].demo is not None and p[-1].demo.vy_mps > 0.2  # navdata vy > 0 = to the right
    assert d.emu.truth().y_m < -0.3  # world y points left


def test_com_watchdog_bit_30_after_250_ms_and_cleared_by_comwdg() -> None:
    d = Drone()
    d.demo_mode()
    d.cmd("COMWDG")
    d.run(0.2)
    assert not d.emu.firmware.state & S.COM_WATCHDOG
    d.run(0.1)
    assert d.emu.firmware.state & S.COM_WATCHDOG
    p = d.last(0.1)
    assert p.has(S.COM_WATCHDOG)
    d.cmd("COMWDG")
    p = d.last(0.07)
    assert not p.has(S.COM_WATCHDOG)


def test_watchdog_turns_flying_into_hovering() -> None:
    d = Drone()
    d.demo_mode()
    d.take_off()
    for _ in range(10):
        d.cmd("REF", f",{TAKEOFF}")
        d.cmd("PCMD", ",1,0,-1090519040,0,0")
        d.run(0.03)
    assert d.emu.firmware.major == CtrlState.FLYING
    p = d.last(0.4)  # silence: watchdog
    assert p.has(S.COM_WATCHDOG)
    assert p.demo is not None and p.demo.flight_state == CtrlState.HOVERING


def test_link_loss_after_2s_stops_navdata_until_retriggered() -> None:
    d = Drone()
    d.demo_mode()
    d.take_off()
    before = d.nav(1.9)  # silence from here on
    assert before and not any(p.has(S.COM_LOST) for p in before)
    last_seq = before[-1].sequence
    after = d.nav(2.0)
    assert len(after) <= 2  # at most the packets of the last 0.1 s before the loss
    assert d.emu.firmware.link_lost
    assert d.emu.firmware.major == CtrlState.HOVERING
    assert d.emu.firmware.minor == HoveringMinor.LOST_COM
    d.trigger()  # re-trigger: the stream resumes, its sequence continues
    resumed = d.nav(0.5)
    assert resumed and resumed[0].sequence > last_seq
    assert all(p.has(S.COM_LOST) for p in resumed)
    assert resumed[-1].demo is not None and resumed[-1].demo.minor_state == HoveringMinor.LOST_COM
    assert resumed[-1].demo.altitude_m > 0.5  # still hovering
    d.at(f"AT*REF=1,{TAKEOFF}\r")  # the AT counter was reset: seq 1 is accepted after any
    p = d.last(0.1)
    assert not p.has(S.COM_LOST) and p.demo is not None and p.demo.minor_state == 0


def test_config_ack_bit_6_set_by_config_and_cleared_by_ctrl_5() -> None:
    d = Drone()
    d.trigger()
    d.cmd("CONFIG", ',"general:navdata_demo","TRUE"')
    assert d.last(0.2).has(S.COMMAND)
    d.cmd("CTRL", ",5,0")
    assert not d.last(0.2).has(S.COMMAND)
    d.cmd("CONFIG", ',"general:ardrone_name","emu"')
    assert d.last(0.2).has(S.COMMAND)
    d.cmd("CTRL", ",5,0")
    d.cmd("CTRL", ",6,0")
    assert d.last(0.2).has(S.COMMAND)
    d.cmd("CTRL", ",5,0")
    assert not d.last(0.2).has(S.COMMAND)


def test_ctrl_4_dumps_the_config_on_tcp_5559_and_sets_the_ack() -> None:
    d = Drone()
    d.demo_mode()
    d.cmd("CONFIG", ',"control:altitude_max","2500"')
    d.cmd("CONFIG", ',"general:vbat_min","1"')  # read-only: ignored
    d.cmd("CONFIG", ',"video:video_codec","131"')  # custom-only key without a session: ignored
    d.cmd("CTRL", ",5,0")
    d.emu.take_control_output()
    d.cmd("CTRL", ",4,0")
    blobs = d.emu.take_control_output()
    assert len(blobs) == 1 and blobs[0].endswith(b"\x00")
    dump = parse_config_dump(blobs[0])
    assert dump["general:navdata_demo"] == "TRUE"
    assert dump["control:altitude_max"] == "2500"
    assert dump["general:vbat_min"] == "9000"
    assert dump["video:video_codec"] == "129"
    assert dump["control:euler_angle_max"] == "2.0940000e-01"
    assert b" = " in blobs[0] and blobs[0].count(b"\n") == len(dump)
    assert d.last(0.2).has(S.COMMAND)


def test_control_limits_reach_the_vehicle_model() -> None:
    d = Drone()
    d.demo_mode()
    d.cmd("CONFIG", ',"control:euler_angle_max","0.1"')
    d.cmd("CONFIG", ',"control:control_vz_max","1500"')
    d.run(0.01)
    limits = d.emu.model.limits  # type: ignore[attr-defined]
    assert limits.euler_angle_max_rad == pytest.approx(0.1, rel=1e-6)
    assert limits.control_vz_max_mps == pytest.approx(1.5)
    assert d.emu.firmware.store.get("control:indoor_euler_angle_max") == "1.0000000e-01"


def test_navdata_options_select_what_a_packet_carries() -> None:
    d = Drone()
    d.demo_mode()
    d.cmd("CONFIG", ',"general:navdata_options","4194305"')  # DEMO + MAGNETO (pyardrone #9)
    p = d.last(0.2)
    assert set(p.options) == {"demo", "magneto"}
    d.cmd("CONFIG", ',"general:navdata_demo","FALSE"')
    d.cmd("CONFIG", ',"general:navdata_options","268435455"')  # all 28 SDK 2.0 tags
    full = d.last(0.05)
    assert len(full.options) == 28 and not full.unknown_options
    assert full.checksum_ok
    d.cmd("CONFIG", ',"general:navdata_options","65537"')
    assert len(d.run(0.05)[-1]) == 500
