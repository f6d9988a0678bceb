"""Flight log: MCAP written through foxglove-sdk and read back, exact schemas, Unix-ns times,
Foxglove well-known messages, robust endings."""

from __future__ import annotations

import base64
import json
import math
import shutil
import time
from pathlib import Path

import jsonschema
import pytest
from foxglove import messages as fm
from mcap.reader import make_reader

from groundstation.flightlog import (
    CHANNEL_SCHEMAS,
    CHANNELS,
    FlightLogError,
    FlightLogWriter,
    decode_compressed_video,
    encode_payload,
    from_upper_triangle,
    read_flight_log,
    read_flight_log_info,
    read_raw_messages,
    upper_triangle,
)
from groundstation.mission import load_mission
from sim_backend.shipped import shipped_file

MISSION = "version: 1\nname: square\nsafety:\n  navdata_stale_s: 0.25\n"
START_NS = 1_700_000_000_123_456_789
RAW_B64 = base64.b64encode(b"\x88\x77\x66\x55").decode()


def _nav(i: int) -> dict[str, object]:
    return {
        "t_s": 0.5 + i * 0.03, "sequence": i, "state": 1, "flight_state": 4, "battery_percent": 80.0 - i,
        "theta_rad": 0.01, "phi_rad": -0.02, "psi_rad": 0.3, "altitude_m": 1.0 + i / 100,
        "vx_mps": 0.1, "vy_mps": 0.0, "vz_mps": 0.0, "raw_b64": RAW_B64,
    }  # fmt: skip


def _pose(now: float, x: float, valid: bool = True) -> dict[str, object]:
    return {
        "t_s": now, "t_rx": now, "x_m": x if valid else None, "y_m": -0.5 if valid else None,
        "z_m": 1.0 if valid else None, "qx": 0.0 if valid else None, "qy": 0.0 if valid else None,
        "qz": 0.0 if valid else None, "qw": 1.0 if valid else None, "valid": valid, "source_time_s": None,
    }  # fmt: skip


def write_sample_log(path: Path) -> list[tuple[str, float, dict[str, object]]]:
    """A short flight on several channels; returns what the reader should give back."""
    expected: list[tuple[str, float, dict[str, object]]] = []
    with FlightLogWriter(path, MISSION, metadata={"backend": "lockstep"}, start_unix_ns=START_NS) as log:
        for i in range(20):
            now = 0.5 + i * 0.03
            log.log("/navdata", now, _nav(i))
            expected.append(("/navdata", now, _nav(i)))
            log.log("/mocap", now, _pose(now, i * 0.1, valid=i != 7))
            expected.append(("/mocap", now, _pose(now, i * 0.1, valid=i != 7)))
        pcmd = {"flag": 1, "pitch": -0.2, "roll": 0.1, "gaz": 0.0, "yaw": 0.0}
        log.log("/commands", 1.2, pcmd)
        expected.append(("/commands", 1.2, pcmd))
        log.log("/commands", 1.2, {"raw": "AT*PCMD=5,1,0,0,0,0\r"})
        expected.append(("/commands", 1.2, {"raw": "AT*PCMD=5,1,0,0,0,0\r"}))
        log.log("/mocap/drone2", 1.3, _pose(1.3, 3.0))
        expected.append(("/mocap/drone2", 1.3, _pose(1.3, 3.0)))
    return expected


def test_write_read_roundtrip(tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    expected = write_sample_log(path)
    got = list(read_flight_log(path))
    assert [(c, p) for c, _, p in got] == [(c, p) for c, _, p in expected]
    assert [t for _, t, _ in got] == pytest.approx([t for _, t, _ in expected], abs=1e-9)
    info = read_flight_log_info(path)
    assert info.complete and info.mission_yaml == MISSION
    assert info.start_unix_ns == START_NS
    assert info.metadata["backend"] == "lockstep"
    assert info.metadata["start_utc"] == "2023-11-14T22:13:20.123456Z"
    assert info.metadata["project_version"]
    assert info.schemas["/mocap/drone2"] == info.schemas["/mocap"] == "groundstation.Pose"
    # Foxglove's well-known messages beside the project's channels, derived from the same records.
    assert info.schemas["/tf"] == "foxglove.FrameTransforms"
    assert info.schemas["/pose/mocap"] == "foxglove.PoseInFrame"


def test_log_times_are_unix_nanoseconds_from_the_start(tmp_path: Path) -> None:
    path = tmp_path / "t.mcap"
    before = time.time_ns()
    with FlightLogWriter(path) as log:
        event = {"time_s": 2.0, "source": "phase", "kind": "takeoff", "detail": "x"}
        log.log("/events", 2.0, event)
        log.log("/events", 1.5, event)  # an older now: logged at the previous time (monotonic)
        log.log("/events", 2.5, event)
        start = log.start_unix_ns
    assert before <= start <= time.time_ns()
    with path.open("rb") as f:
        msgs = [m for _, c, m in make_reader(f).iter_messages(log_time_order=False) if c.topic == "/events"]
    assert [m.log_time - start for m in msgs] == [2_000_000_000, 2_000_000_000, 2_500_000_000]
    assert [t for c, t, _ in read_flight_log(path) if c == "/events"] == pytest.approx([2.0, 2.0, 2.5])


def test_every_channel_declares_an_exact_schema(tmp_path: Path) -> None:
    path = tmp_path / "s.mcap"
    expected = write_sample_log(path)
    info = read_flight_log_info(path)
    for channel, _, payload in expected:
        schema = info.json_schemas[channel]
        jsonschema.validate(payload, schema)
    # Closed: an extra or a missing field is a schema violation.
    nav_schema = info.json_schemas["/navdata"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**_nav(0), "extra": 1}, nav_schema)
    missing = dict(_nav(0))
    del missing["sequence"]
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(missing, nav_schema)
    for name, schema in CHANNEL_SCHEMAS.items():
        variants = schema.get("oneOf", [schema])
        for variant in variants:
            assert variant["additionalProperties"] is False, name
            assert set(variant["required"]) == set(variant["properties"]), name
    # /commands carries exactly one of its two kinds.
    jsonschema.validate({"raw": "AT*REF=1,0\r"}, info.json_schemas["/commands"])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"raw": "x", "flag": 1}, info.json_schemas["/commands"])


def test_well_known_messages_match_the_sdk_encoding(tmp_path: Path) -> None:
    path = tmp_path / "w.mcap"
    mission = load_mission(shipped_file("missions", "line_short"))
    with FlightLogWriter(path, start_unix_ns=START_NS, mission=mission) as log:
        log.log("/mocap", 0.5, _pose(0.5, 1.25))
        log.log("/events", 0.6, {"time_s": 0.6, "source": "safety", "kind": "HOLD", "detail": "mocap stale"})
    raws = {r.topic: r for r in read_raw_messages(path)}
    assert raws["/scene/mission"].schema == "foxglove.SceneUpdate"
    ns = START_NS + 500_000_000
    stamp = fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)
    translation = fm.Vector3(x=1.25, y=-0.5, z=1.0)
    rotation = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    tf = fm.FrameTransforms(
        transforms=[
            fm.FrameTransform(
                timestamp=stamp, parent_frame_id="world", child_frame_id="drone_mocap",
                translation=translation, rotation=rotation,
            )
        ]
    )  # fmt: skip
    # The transform carries its pose's time; the /tf message goes out with the next frame of poses
    # (here: at the end), at the log's latest time (file order stays log-time order).
    assert raws["/tf"].data == tf.encode() and raws["/tf"].log_time_ns == START_NS + 600_000_000
    pose = fm.PoseInFrame(
        timestamp=stamp, frame_id="world", pose=fm.Pose(position=translation, orientation=rotation)
    )
    assert raws["/pose/mocap"].data == pose.encode()
    log_ns = START_NS + 600_000_000
    expected_log = fm.Log(
        timestamp=fm.Timestamp(log_ns // 1_000_000_000, log_ns % 1_000_000_000),
        level=fm.LogLevel.Warning,
        message="HOLD - mocap stale",
        name="safety",
    )
    assert raws["/log"].data == expected_log.encode()


def test_video_records_become_compressed_video(tmp_path: Path) -> None:
    path = tmp_path / "v.mcap"
    frame = b"\x00\x00\x00\x01\x67\x42\x00\x1e" + bytes(range(40))
    record = {
        "timestamp_ns": START_NS + 7,
        "frame_id": "front_camera",
        "format": "h264",
        "data_b64": base64.b64encode(frame).decode("ascii"),
        "keyframe": True,
    }
    with FlightLogWriter(path, start_unix_ns=START_NS) as log:
        log.log("/video", 0.1, record)
    raws = [r for r in read_raw_messages(path) if r.topic == "/video"]
    assert len(raws) == 1 and raws[0].schema == "foxglove.CompressedVideo"
    assert decode_compressed_video(raws[0].data) == (START_NS + 7, "front_camera", frame, "h264")
    assert list(read_flight_log(path)) == []  # the frames are not duplicated as JSON


def test_encode_payload_and_compact_covariance() -> None:
    assert json.loads(encode_payload({"a": math.nan, "b": (1.0, 2), "c": b"AT\r"})) == {
        "a": None,
        "b": [1.0, 2],
        "c": "AT\r",
    }
    matrix = [[1.0, 0.5, 0.1], [0.5, 2.0, 0.2], [0.1, 0.2, 3.0]]
    packed = upper_triangle(matrix)
    assert packed == [1.0, 0.5, 0.1, 2.0, 0.2, 3.0]
    assert from_upper_triangle(packed) == matrix
    with pytest.raises(ValueError, match="triangle"):
        from_upper_triangle([1.0, 2.0])


def test_reader_rejects_what_is_not_a_flight_log(tmp_path: Path) -> None:
    with pytest.raises(FlightLogError, match="cannot read"):
        read_flight_log(tmp_path / "missing.mcap")
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    with pytest.raises(FlightLogError, match="not an MCAP file"):
        read_flight_log_info(text)


def test_log_rejects_misuse(tmp_path: Path) -> None:
    log = FlightLogWriter(tmp_path / "x.mcap")
    with pytest.raises(ValueError, match="channel"):
        log.log("/nonsense", 0.0, {})
    with pytest.raises(ValueError, match="now"):
        log.log("/events", math.inf, {})
    with pytest.raises(TypeError, match="payload"):
        log.log("/events", 0.0, [("x", 1)])  # type: ignore[arg-type]
    # A payload JSON cannot hold is found when its batch is encoded: the records beside it are kept.
    log.log("/events", 0.0, {"time_s": 0.0, "source": "a", "kind": "k", "detail": ""})
    log.log("/events", 0.1, {"x": object()})
    log.log("/events", 0.2, {"time_s": 0.2, "source": "b", "kind": "k", "detail": ""})
    with pytest.raises(TypeError, match="payload"):
        log.flush()
    log.close()
    log.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        log.log("/events", 0.0, {})
    assert [p["source"] for _, _, p in read_flight_log(tmp_path / "x.mcap")] == ["a", "b"]
    assert {
        "/navdata",
        "/mocap",
        "/estimate",
        "/references",
        "/commands",
        "/fsm",
        "/events",
        "/link",
        "/operator",
    } <= set(CHANNELS)


def test_flight_ending_with_an_exception_leaves_a_complete_log(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"

    class Failsafe(RuntimeError):
        pass

    with pytest.raises(Failsafe), FlightLogWriter(path, MISSION) as log:
        for i in range(50):
            log.log("/navdata", i * 0.01, _nav(i))
        log.log("/events", 0.5, {"time_s": 0.5, "source": "safety", "kind": "LAND", "detail": "battery"})
        raise Failsafe("mocap lost")
    got = list(read_flight_log(path))
    assert len(got) == 52
    assert got[-2][2]["kind"] == "LAND"
    channel, t, last = got[-1]
    assert channel == "/events" and t == pytest.approx(0.5)
    assert last == {"time_s": 0.5, "source": "flightlog", "kind": "abort", "detail": "Failsafe: mocap lost"}
    jsonschema.validate(last, CHANNEL_SCHEMAS["/events"])
    assert read_flight_log_info(path).complete


def test_killed_process_keeps_every_flushed_message(tmp_path: Path) -> None:
    path = tmp_path / "live.mcap"
    log = FlightLogWriter(path, MISSION, flush_interval_s=1.0)
    for i in range(300):
        log.log("/mocap", i * 0.01, _pose(i * 0.01, i * 0.01))
    # A copy of the file as it is on disk now is what a killed process would leave behind.
    shutil.copy(path, tmp_path / "killed.mcap")
    log.close()
    killed = list(read_flight_log(tmp_path / "killed.mcap"))
    # Chunks were flushed when log time reached 1.0 s and 2.0 s: messages 0..200 are on disk.
    assert len(killed) == 201
    assert killed[-1][2]["x_m"] == 2.0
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
    log.log("/events", 0.0, {"time_s": 0.0, "source": "phase", "kind": "takeoff", "detail": ""})
    log.flush()
    shutil.copy(path, tmp_path / "copy.mcap")
    log.close()
    assert len(list(read_flight_log(tmp_path / "copy.mcap"))) == 1


def test_a_malformed_video_record_loses_its_view_not_the_log(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    with FlightLogWriter(path) as log:
        log.log("/video", 0.1, {"timestamp_ns": 1, "frame_id": "camera", "format": "h264"})  # no data_b64
        log.log("/events", 0.2, {"time_s": 0.2, "source": "phase", "kind": "k", "detail": "d"})
        log.flush()  # the batch is mapped
        assert log.channels.mapping_errors == 1
    assert [c for c, _, _ in read_flight_log(path)] == ["/events"]


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_every_chunk_compression_reads_back(tmp_path: Path, compression: str) -> None:
    path = tmp_path / f"{compression}.mcap"
    mission = load_mission(shipped_file("missions", "line_short"))
    options = {"start_unix_ns": START_NS, "mission": mission, "compression": compression}
    with FlightLogWriter(path, MISSION, **options) as log:
        for i in range(50):
            log.log("/mocap", 0.5 + i * 0.01, _pose(0.5 + i * 0.01, i * 0.1))
    assert [p for _, _, p in read_flight_log(path)] == [_pose(0.5 + i * 0.01, i * 0.1) for i in range(50)]
    with path.open("rb") as stream:  # the mcap library's own reader (what rosbags and others use)
        reader = make_reader(stream)
        assert {c.compression for c in reader.get_summary().chunk_indexes} == {
            "" if compression == "none" else compression
        }
        assert sum(1 for _ in reader.iter_messages(topics=["/mocap"])) == 50
    with pytest.raises(ValueError, match="compression"):
        FlightLogWriter(tmp_path / "bad.mcap", compression="gzip")


def test_records_are_encoded_in_batches(tmp_path: Path) -> None:
    from groundstation.flightlog import BATCH_SIZE

    log = FlightLogWriter(tmp_path / "b.mcap", start_unix_ns=START_NS, foxglove=False)
    for i in range(BATCH_SIZE - 1):
        log.log("/mocap", i * 0.001, _pose(i * 0.001, float(i)))
    assert log.message_count == 0  # held, not yet encoded
    log.log("/mocap", 0.5, _pose(0.5, 0.5))
    assert log.message_count == BATCH_SIZE
    log.log("/mocap", 0.6, _pose(0.6, 0.6))
    log.close()
    assert [p["x_m"] for _, _, p in read_flight_log(tmp_path / "b.mcap")] == [
        *(float(i) for i in range(BATCH_SIZE - 1)),
        0.5,
        0.6,
    ]


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_the_log_reads_back_complete_and_as_a_killed_process_leaves_it(
    tmp_path: Path, compression: str
) -> None:
    mission = load_mission(shipped_file("missions", "line_short"))
    path = tmp_path / "log.mcap"
    log = FlightLogWriter(path, MISSION, start_unix_ns=START_NS, mission=mission, compression=compression)
    for i in range(150):
        log.log("/mocap", 0.5 + i * 0.01, _pose(0.5 + i * 0.01, i * 0.1))
        log.log("/navdata", 0.5 + i * 0.01, _nav(i))
    shutil.copy(path, tmp_path / "killed.mcap")  # as a killed process leaves it
    log.close()
    info = read_flight_log_info(path)
    assert info.complete and info.mission_yaml == MISSION
    raws = [(m.topic, m.schema, m.log_time_ns, m.data) for m in read_raw_messages(path)]
    killed = list(read_flight_log(tmp_path / "killed.mcap"))
    with path.open("rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == len(raws)
    assert len(killed) == 51 + 50  # flushed when the log time reached 1.0 s (the 51st pose)
