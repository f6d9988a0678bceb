"""Flight log: MCAP written and read back, robust endings, CSV export through the CLI."""

from __future__ import annotations

import csv
import enum
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.reader import make_reader

from groundstation.cli import main
from groundstation.flightlog import (
    CHANNELS,
    FlightLogError,
    FlightLogWriter,
    channel_file_name,
    export_csv,
    flatten,
    read_flight_log,
    read_flight_log_info,
)

MISSION = "version: 1\nname: square\nsafety:\n  navdata_stale_s: 0.25\n"


class Mode(enum.IntEnum):
    HOVER = 0
    STRAIGHT = 1


@dataclass(frozen=True)
class Ref:
    x_m: float
    y_m: float


def write_sample_log(path: Path) -> list[tuple[str, float, dict[str, object]]]:
    """A short flight on every channel; returns what the reader should give back."""
    expected: list[tuple[str, float, dict[str, object]]] = []
    with FlightLogWriter(path, MISSION, metadata={"backend": "lockstep"}) as log:
        for i in range(20):
            now = 0.5 + i * 0.03
            nav = {
                "sequence": i,
                "state": 1,
                "battery_percent": 80.0 - i,
                "demo": {"altitude_m": 1.0 + i / 100},
            }
            log.log("/navdata", now, nav)
            expected.append(("/navdata", now, nav))
            pose = {"t_rx": now, "x_m": i * 0.1, "y_m": -0.5, "z_m": 1.0, "valid": i != 7}
            log.log("/mocap", now, pose)
            expected.append(("/mocap", now, pose))
        log.log("/commands", 1.2, {"roll": 0.1, "pitch": -0.2, "flag": 1, "at": b"AT*PCMD=5,1,0,0,0,0\r"})
        expected.append(
            ("/commands", 1.2, {"roll": 0.1, "pitch": -0.2, "flag": 1, "at": "AT*PCMD=5,1,0,0,0,0\r"})
        )
        log.log("/fsm", 1.25, {"from": Mode.HOVER, "to": Mode.STRAIGHT, "ref": Ref(1.0, 2.0)})
        expected.append(("/fsm", 1.25, {"from": "HOVER", "to": "STRAIGHT", "ref": {"x_m": 1.0, "y_m": 2.0}}))
        log.log("/estimate", 1.3, {"x_m": math.nan, "P": [[1.0, 0.0], [0.0, 2.0]]})
        expected.append(("/estimate", 1.3, {"x_m": None, "P": [[1.0, 0.0], [0.0, 2.0]]}))
        log.log("/link", 1.3, {"counters": {"sent": 10, "lost": 0}})
        expected.append(("/link", 1.3, {"counters": {"sent": 10, "lost": 0}}))
        log.log("/mocap/drone2", 1.3, {"x_m": 3.0})
        expected.append(("/mocap/drone2", 1.3, {"x_m": 3.0}))
    return expected


def test_write_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    expected = write_sample_log(path)
    got = list(read_flight_log(path))
    assert [(c, p) for c, _, p in got] == [(c, p) for c, _, p in expected]
    for (_, t_got, _), (_, t_exp, _) in zip(got, expected, strict=True):
        assert t_got == pytest.approx(t_exp, abs=1e-9)
    info = read_flight_log_info(path)
    assert info.complete
    assert info.mission_yaml == MISSION
    assert info.metadata["backend"] == "lockstep"
    assert set(info.channels) == {
        "/navdata",
        "/mocap",
        "/commands",
        "/fsm",
        "/estimate",
        "/link",
        "/mocap/drone2",
    }
    assert info.schemas["/mocap/drone2"] == info.schemas["/mocap"] == "groundstation.Pose"


def test_foxglove_compatible_channels(tmp_path: Path) -> None:
    # Foxglove reads JSON messages on channels whose schema encoding is "jsonschema".
    path = tmp_path / "flight.mcap"
    write_sample_log(path)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=False)]
        attachments = [a.name for a in make_reader(path.open("rb")).iter_attachments()]
    assert times == sorted(times)
    assert times[0] == 500_000_000
    assert attachments == ["mission.yaml"]


def test_log_time_is_monotonic_and_keeps_the_given_time(tmp_path: Path) -> None:
    path = tmp_path / "m.mcap"
    with FlightLogWriter(path) as log:
        log.log("/events", 2.0, {"reason": "a"})
        log.log("/events", 1.5, {"reason": "late"})  # an older now: logged at the previous time
        log.log("/events", 2.5, {"reason": "b"})
    with path.open("rb") as f:
        msgs = [m for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert [m.log_time for m in msgs] == [2_000_000_000, 2_000_000_000, 2_500_000_000]
    assert [m.publish_time for m in msgs] == [2_000_000_000, 1_500_000_000, 2_500_000_000]
    assert [m.sequence for m in msgs] == [0, 1, 2]


def test_log_rejects_misuse(tmp_path: Path) -> None:
    log = FlightLogWriter(tmp_path / "x.mcap")
    with pytest.raises(ValueError, match="channel"):
        log.log("/nonsense", 0.0, {})
    with pytest.raises(ValueError, match="now"):
        log.log("/events", math.inf, {})
    with pytest.raises(TypeError, match="payload"):
        log.log("/events", 0.0, {"x": object()})
    log.close()
    log.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        log.log("/events", 0.0, {})
    assert set(CHANNELS) == {
        "/navdata",
        "/mocap",
        "/estimate",
        "/references",
        "/commands",
        "/fsm",
        "/events",
        "/link",
        "/operator",
    }


def test_flight_ending_with_an_exception_leaves_a_complete_log(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"

    class Failsafe(RuntimeError):
        pass

    with pytest.raises(Failsafe), FlightLogWriter(path, MISSION) as log:
        for i in range(50):
            log.log("/navdata", i * 0.01, {"sequence": i})
        log.log("/events", 0.5, {"level": "warning", "action": "LAND", "reason": "battery"})
        raise Failsafe("mocap lost")
    got = list(read_flight_log(path))
    assert len(got) == 52
    assert got[-2][2]["action"] == "LAND"
    channel, t, last = got[-1]
    assert channel == "/events" and t == pytest.approx(0.5)
    assert last == {"level": "error", "action": "abort", "reason": "Failsafe: mocap lost"}
    assert read_flight_log_info(path).complete


def test_killed_process_keeps_every_flushed_message(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    log = FlightLogWriter(path, MISSION, flush_interval_s=1.0)
    for i in range(300):
        log.log("/mocap", i * 0.01, {"x_m": i * 0.01})
    # A copy of the file as it is on disk now is what a killed process would leave behind.
    shutil.copy(path, tmp_path / "killed.mcap")
    log.close()
    killed = list(read_flight_log(tmp_path / "killed.mcap"))
    # Chunks were flushed when log time reached 1.0 s and 2.0 s: messages 0..200 are on disk.
    assert len(killed) == 201
    assert killed[-1][2] == {"x_m": 2.0}
    info = read_flight_log_info(tmp_path / "killed.mcap")
    assert not info.complete
    assert info.mission_yaml == MISSION
    # A tail cut in the middle of a record ends the reading quietly too.
    data = (tmp_path / "killed.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:-5])
    assert 0 < len(list(read_flight_log(tmp_path / "cut.mcap"))) <= 201
    assert len(list(read_flight_log(path))) == 300


def test_explicit_flush(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    log = FlightLogWriter(path, flush_interval_s=100.0)
    log.log("/events", 0.0, {"reason": "takeoff"})
    log.flush()
    assert [p for _, _, p in read_flight_log(path)] == [{"reason": "takeoff"}]
    log.close()


def test_not_an_mcap_file(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello, not a log\n")
    with pytest.raises(FlightLogError, match="not an MCAP file"):
        read_flight_log(bad)
    with pytest.raises(FlightLogError, match="cannot read"):
        read_flight_log(tmp_path / "missing.mcap")


def test_flatten() -> None:
    assert flatten({"a": {"b": 1, "c": {"d": None}}, "e": [2, 3], "f": [], "g": {}}) == {
        "a.b": 1,
        "a.c.d": None,
        "e.0": 2,
        "e.1": 3,
        "f": [],
        "g": {},
    }
    assert channel_file_name("/mocap/drone2") == "mocap_drone2.csv"


CSV_NAMES = [
    "navdata.csv",
    "mocap.csv",
    "commands.csv",
    "fsm.csv",
    "estimate.csv",
    "link.csv",
    "mocap_drone2.csv",
]


def _read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_export_csv_columns_and_values(tmp_path: Path) -> None:
    log = tmp_path / "flight.mcap"
    write_sample_log(log)
    files = export_csv(log, tmp_path / "out")
    names = sorted(p.name for p in files)
    assert names == sorted(
        [
            "navdata.csv",
            "mocap.csv",
            "commands.csv",
            "fsm.csv",
            "estimate.csv",
            "link.csv",
            "mocap_drone2.csv",
        ]
    )
    nav = _read_csv(tmp_path / "out" / "navdata.csv")
    assert list(nav[0]) == ["log_time_s", "sequence", "state", "battery_percent", "demo.altitude_m"]
    assert len(nav) == 20
    assert float(nav[3]["log_time_s"]) == pytest.approx(0.59)
    assert nav[3]["battery_percent"] == "77.0"
    assert float(nav[3]["demo.altitude_m"]) == pytest.approx(1.03)
    mocap = _read_csv(tmp_path / "out" / "mocap.csv")
    assert [r["valid"] for r in mocap[6:9]] == ["true", "false", "true"]
    est = _read_csv(tmp_path / "out" / "estimate.csv")
    assert est == [
        {"log_time_s": "1.3", "x_m": "", "P.0.0": "1.0", "P.0.1": "0.0", "P.1.0": "0.0", "P.1.1": "2.0"}
    ]
    link = _read_csv(tmp_path / "out" / "link.csv")
    assert link == [{"log_time_s": "1.3", "counters.sent": "10", "counters.lost": "0"}]
    cmd = _read_csv(tmp_path / "out" / "commands.csv")
    assert cmd[0]["at"] == "AT*PCMD=5,1,0,0,0,0\r"


def test_export_columns_are_the_union_over_messages(tmp_path: Path) -> None:
    log = tmp_path / "u.mcap"
    with FlightLogWriter(log) as w:
        w.log("/events", 0.0, {"reason": "a"})
        w.log("/events", 1.0, {"reason": "b", "action": "HOLD"})
    export_csv(log, tmp_path / "o")
    rows = _read_csv(tmp_path / "o" / "events.csv")
    assert rows == [
        {"log_time_s": "0.0", "reason": "a", "action": ""},
        {"log_time_s": "1.0", "reason": "b", "action": "HOLD"},
    ]


def test_cli_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "flight.mcap"
    write_sample_log(log)
    out = tmp_path / "csv"
    assert main(["export", str(log), "--csv", "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert sorted(Path(p).name for p in printed) == sorted([*CSV_NAMES, "mission.yaml"])
    assert all(Path(p).is_file() for p in printed)
    assert (out / "mission.yaml").read_text() == MISSION
    # Default output directory: LOG_csv next to the log.
    assert main(["export", str(log), "--csv"]) == 0
    assert (tmp_path / "flight_csv" / "navdata.csv").is_file()


def test_cli_export_of_a_non_mcap_file_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"PK\x03\x04 not an mcap")
    assert main(["export", str(bad), "--csv"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert "not an MCAP file" in err
    assert main(["export", str(tmp_path / "missing.mcap"), "--csv"]) == 2
    assert main(["export", str(bad)]) == 2  # no format chosen
