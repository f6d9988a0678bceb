"""The emulated firmware closer to the real one: AT datagrams over 1024 bytes rejected, combined yaw
only with ``control:control_level`` bit 1, full navdata with every tag of the real full-mode
capture, a magneto heading that follows psi, and the fw 2.4.8 config dump (over cvdrone's 4 KB)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ardrone_proto import config as cfgtext
from ardrone_proto import navdata as nav
from ardrone_proto.at import Config, Ctrl, Pcmd, Ref, encode_command
from ardrone_proto.constants import NAVDATA_OPTION_DEMO_MASK
from sim_backend.emulator import NavdataPacketBuilder, demo_of, encode_options
from sim_backend.firmware import AT_MAX_DATAGRAM_BYTES, Firmware, NavdataMode, VehicleFeedback
from sim_backend.models.common import SensorReadings, VehicleInput

CAPTURE = Path(__file__).resolve().parents[3] / "shared" / "vectors" / "ardrone" / "navdata_full_sdk20.bin"


def _config_datagram(seq: int, key: str, value: str, pad_to: int) -> bytes:
    data = encode_command(Config(key, value), seq)
    return data + b"\r" * max(0, pad_to - len(data))


def test_at_datagram_over_1024_bytes_is_rejected_whole() -> None:
    fw = Firmware()
    name = "x" * 980
    long_one = encode_command(Config("general:ardrone_name", name + "y" * 80), 1)
    assert len(long_one) > AT_MAX_DATAGRAM_BYTES
    fw.receive_at(long_one, 0.0)
    assert fw.store.get("general:ardrone_name") == "My ARDrone"
    assert fw.counters.oversize == 1 and not fw.ack
    exact = _config_datagram(2, "general:ardrone_name", name, AT_MAX_DATAGRAM_BYTES)
    assert len(exact) == AT_MAX_DATAGRAM_BYTES
    fw.receive_at(exact, 0.1)
    assert fw.store.get("general:ardrone_name") == name  # 1024 bytes is still within the limit


def _flying(fw: Firmware) -> None:
    fw.receive_commands([_sc(1, Ref(takeoff=True))], 0.0)
    fb = VehicleFeedback(altitude_m=0.0, landed=True, battery_percent=90.0)
    fw.step(0.01, fb)
    fw.step(0.02, VehicleFeedback(altitude_m=1.2, landed=False, battery_percent=90.0))


def _sc(seq: int, cmd: object) -> object:
    from ardrone_proto.at import SequencedCommand

    return SequencedCommand(seq, cmd)  # type: ignore[arg-type]


@pytest.mark.parametrize(("level", "expect_yaw"), [("0", 0.1), ("1", 0.1), ("2", 0.1 + 0.4), ("3", 0.5)])
def test_combined_yaw_needs_control_level_bit_1(level: str, expect_yaw: float) -> None:
    fw = Firmware()
    fw.receive_commands([_sc(1, Config("control:control_level", level))], 0.0)
    _flying(fw)
    fw.receive_commands([_sc(5, Pcmd(3, 0.4, 0.0, 0.0, 0.1))], 0.03)  # PS-Drone's move(): flag 3
    vi = fw.step(0.04, VehicleFeedback(altitude_m=1.0, landed=False, battery_percent=90.0))
    assert vi.yaw == pytest.approx(expect_yaw, abs=1e-6)
    assert (fw.minor == 4) == (expect_yaw != pytest.approx(0.1))  # FLYING minor COMBINED_YAW


def _capture_tags() -> list[int]:
    if not CAPTURE.exists():
        pytest.skip("../shared/vectors is absent: the real full-mode capture is needed")
    decoded = nav.decode_navdata(CAPTURE.read_bytes())
    assert decoded.unknown_options == {}
    data = CAPTURE.read_bytes()
    tags, pos = [], 16
    while pos + 4 <= len(data):
        tag, size = (
            int.from_bytes(data[pos : pos + 2], "little"),
            int.from_bytes(data[pos + 2 : pos + 4], "little"),
        )
        if tag == 0xFFFF:
            break
        tags.append(tag)
        pos += size
    return tags


def _tags(packet: bytes) -> list[int]:
    tags, pos = [], 16
    while pos + 4 <= len(packet):
        tag = int.from_bytes(packet[pos : pos + 2], "little")
        if tag == 0xFFFF:
            break
        tags.append(tag)
        pos += int.from_bytes(packet[pos + 2 : pos + 4], "little")
    return tags


def test_full_navdata_with_the_default_mask_carries_every_tag_of_the_capture() -> None:
    fw = Firmware()
    fw.receive_commands([_sc(1, Config("general:navdata_demo", "FALSE"))], 0.0)
    assert fw.navdata_mode is NavdataMode.FULL
    assert fw.navdata_options == NAVDATA_OPTION_DEMO_MASK  # the key itself keeps its default
    packet = NavdataPacketBuilder(fw.navdata_mask).build(
        0,
        1,
        SensorReadings(0, 0, 0, 0, 0, 0, 0, 50),
        flight_state=2,
        minor_state=0,
        time_s=1.0,
        vinput=VehicleInput(),
    )
    assert _tags(packet) == _capture_tags()  # tags 0..27 in order, as the real drone sends
    # A client that writes the mask itself is honoured (pyardrone / ardrone_autonomy do).
    fw.receive_commands([_sc(2, Config("general:navdata_options", str(NAVDATA_OPTION_DEMO_MASK)))], 0.1)
    assert fw.navdata_mask == NAVDATA_OPTION_DEMO_MASK


@pytest.mark.parametrize("psi_deg", [0.0, 37.5, -120.0])
def test_magneto_heading_follows_psi(psi_deg: float) -> None:
    mask = (1 << 0) | (1 << 22)
    sensors = SensorReadings(0, 0, 0, 1.0, 0, 0, math.radians(-psi_deg), 80)  # model yaw is CCW
    kwargs = dict(flight_state=4, minor_state=0, time_s=2.0, vinput=VehicleInput())
    packet = NavdataPacketBuilder(mask).build(0, 7, sensors, **kwargs)  # type: ignore[arg-type]
    reference = encode_options(
        0, 7, mask, demo=demo_of(sensors, 4, 0), sensors=sensors, time_s=2.0, vinput=VehicleInput()
    )
    assert packet == reference
    decoded = nav.decode_navdata(packet)
    magneto = decoded.options["magneto"]
    demo = decoded.options["demo"]
    assert isinstance(magneto, nav.Magneto) and isinstance(demo, nav.Demo)
    assert magneto.heading_fusion_unwrapped == pytest.approx(psi_deg, abs=1e-3)
    assert magneto.heading_unwrapped == pytest.approx(math.degrees(demo.psi_rad), abs=1e-3)
    assert magneto.magneto_calibration_ok == 1


def test_config_dump_is_the_fw_248_key_set_over_one_4096_byte_read() -> None:
    fw = Firmware()
    fw.receive_commands([_sc(1, Ctrl(4))], 0.0)
    (dump,) = fw.take_control_output()
    assert 4200 < len(dump) < 5000 and dump.endswith(b"\0")  # ~4.5 KB as on a real 2.0
    keys = cfgtext.parse_config_dump(dump)
    for key in (
        "general:gps_soft",
        "general:battery_type",
        "control:accs_gains",
        "control:flying_camera_mode",
        "video:exposure_mode",
        "syslog:output",
        "flightplan:com_lost_action_delay",
        "rescue:rescue",
        "custom:session_desc",
    ):
        assert key in keys
    assert len(keys) == len(cfgtext.CONFIG_KEYS)
    assert all("\n" not in v for v in keys.values())
    # Read-only calibration stays read-only.
    fw.receive_commands([_sc(2, Config("control:accs_gains", "{ 2 0 0 0 2 0 0 0 2 }"))], 0.1)
    assert fw.counters.configs_ignored == 1
