"""The flight log's CDR channels (issue 17): bytes that rosbags' own CDR code reads and writes back
identically from the ros2msg definitions stored in the file, decoded into exactly the dicts the JSON
channels carried (so replay, export and identification read both), and old all-JSON logs still read."""

from __future__ import annotations

import base64
import math
import struct
import tempfile
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from groundstation import flightlog_cdr as cdr
from groundstation.backends import LockstepBackend, SimOptions
from groundstation.commands.fly import load_design_model, load_profile
from groundstation.flightlog import (
    CHANNEL_SCHEMAS,
    FlightLogWriter,
    encode_payload,
    read_flight_log,
    read_flight_log_info,
    read_raw_messages,
)
from groundstation.mission import load_mission, resolve_mission_path
from groundstation.mocap import Pose
from groundstation.runner import FlightRunner

START_NS = 1_700_000_000_000_000_000


def _store() -> Any:
    store = get_typestore(Stores.EMPTY)
    for kind in cdr.KINDS.values():
        store.register(get_types_from_msg(kind.definition, kind.schema_name))
    return store


STORE = _store()


def _rosbags_round_trip(record: cdr.CdrRecord) -> Any:
    """rosbags' reading of the bytes, after checking that its writer gives the same bytes back."""
    msg = STORE.deserialize_cdr(record.data, record.kind.schema_name)
    assert bytes(STORE.serialize_cdr(msg, record.kind.schema_name)) == record.data
    return msg


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
maybe = st.one_of(st.none(), finite)
u32 = st.integers(0, 2**32 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
names = st.text(st.characters(min_codepoint=32, max_codepoint=0x2FFF, exclude_characters="\x00"), max_size=12)

DEMO = ("theta_rad", "phi_rad", "psi_rad", "altitude_m", "vx_mps", "vy_mps", "vz_mps")
NAVDATA_DICTS = st.one_of(
    st.fixed_dictionaries(
        {
            "t_s": finite, "sequence": u32, "state": u32, "flight_state": i32,
            "battery_percent": st.integers(0, 100),
            **{n: maybe for n in DEMO},
            "raw_b64": st.binary(max_size=64).map(lambda b: base64.b64encode(b).decode()),
        }
    ),
    st.fixed_dictionaries(
        {
            "t_s": finite, "sequence": u32, "state": u32, "flight_state": st.none(),
            "battery_percent": st.none(), **{n: st.none() for n in DEMO},
            "raw_b64": st.binary(max_size=64).map(lambda b: base64.b64encode(b).decode()),
        }
    ),
)  # fmt: skip
MOCAP_DICTS = st.fixed_dictionaries(
    {
        "t_s": finite, "t_rx": finite, **{n: maybe for n in ("x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")},
        "valid": st.booleans(), "source_time_s": maybe,
    }
)  # fmt: skip
ESTIMATE_DICTS = st.integers(1, 9).flatmap(
    lambda n: st.fixed_dictionaries(
        {
            **{name: finite for name in cdr._ESTIMATE_NAMES},
            "mocap_used": st.booleans(),
            "filter": st.fixed_dictionaries(
                {
                    "t": finite,
                    "x": st.lists(finite, min_size=n, max_size=n),
                    "P_upper": st.lists(finite, min_size=n * (n + 1) // 2, max_size=n * (n + 1) // 2),
                    "innovation_pos": st.one_of(st.none(), st.lists(finite, min_size=2, max_size=2)),
                    "nis_pos": maybe,
                    "innovation_vel": st.one_of(st.none(), st.lists(finite, min_size=2, max_size=2)),
                    "nis_vel": maybe,
                    "rejected_pos": i32, "rejected_vel": i32, "mocap_dropouts": i32, "reacquisitions": i32,
                }
            ),
        }
    )
)  # fmt: skip
REFERENCE_DICTS = st.fixed_dictionaries(
    {
        "pitch": finite, "roll": finite, "fsm_state": names, "dx_ref": finite, "dy_ref": finite,
        "vx_ref": finite, "vy_ref": finite, "target_index": i32, "done": st.booleans(), "vx_plan": finite,
        "vy_plan": finite, "segment_index": i32, "hover": st.booleans(),
    }
)  # fmt: skip
TRUTH_DICTS = st.fixed_dictionaries({name: finite for name in cdr.TRUTH_FIELDS})
TICK_DICTS = st.fixed_dictionaries({"t_s": finite, "phase": names})


@pytest.mark.timeout(300)
@settings(max_examples=40, deadline=None)
@given(
    st.one_of(
        st.tuples(st.just("/navdata"), NAVDATA_DICTS),
        st.tuples(st.just("/mocap"), MOCAP_DICTS),
        st.tuples(st.just("/estimate"), ESTIMATE_DICTS),
        st.tuples(st.just("/references"), REFERENCE_DICTS),
        st.tuples(st.just("/truth"), TRUTH_DICTS),
        st.tuples(st.just("/tick"), TICK_DICTS),
    )
)
def test_every_kind_decodes_to_its_json_dict_and_is_cdr_as_rosbags_writes_it(case: tuple[str, Any]) -> None:
    channel, payload = case
    kind = cdr.KINDS[channel]
    jsonschema.validate(payload, CHANNEL_SCHEMAS[channel])
    record = kind.from_dict(payload)
    assert record.data[:4] == cdr.CDR_LE
    assert record.as_dict() == payload
    assert cdr.decode(kind.schema_name, record.data) == payload
    msg = _rosbags_round_trip(record)
    if channel == "/navdata":
        assert bytes(msg.raw) == base64.b64decode(payload["raw_b64"])
        assert msg.demo == (payload["flight_state"] is not None)
    elif channel == "/estimate":
        assert list(msg.filter.p_upper) == payload["filter"]["P_upper"]
        assert len(msg.filter.innovation_pos) == (0 if payload["filter"]["innovation_pos"] is None else 2)
    elif channel in ("/references", "/tick"):
        text = payload["fsm_state"] if channel == "/references" else payload["phase"]
        assert (msg.fsm_state if channel == "/references" else msg.phase) == text


def test_records_are_read_only_mappings_and_non_finite_values_read_as_none() -> None:
    pose = Pose(0.25, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, False, None)
    record = cdr.pose_record(0.5, pose)
    assert record == {
        "t_s": 0.5, "t_rx": 0.25, "x_m": None, "y_m": None, "z_m": None, "qx": None, "qy": None, "qz": None,
        "qw": None, "valid": False, "source_time_s": None,
    }  # fmt: skip
    assert record["t_rx"] == 0.25 and len(record) == 11 and "valid" in record
    assert dict(record)["valid"] is False
    with pytest.raises(TypeError):
        record["x_m"] = 1.0  # type: ignore[index]
    assert encode_payload(record) == b'{"t_s":0.5,"t_rx":0.25,"x_m":null,"y_m":null,"z_m":null,"qx":null,' + (
        b'"qy":null,"qz":null,"qw":null,"valid":false,"source_time_s":null}'
    )
    msg = _rosbags_round_trip(record)
    assert math.isnan(msg.x_m) and math.isnan(msg.source_time_s) and msg.valid is False
    with pytest.raises(ValueError, match="malformed"):
        cdr.decode(cdr.MOCAP.schema_name, record.data[:-3])
    with pytest.raises(ValueError, match="little-endian"):
        cdr.decode(cdr.MOCAP.schema_name, b"\x00\x00\x00\x00" + record.data[4:])
    assert cdr.decode("other_msgs/msg/Thing", record.data) is None


def _fly(log: FlightLogWriter | None) -> dict[str, Any]:
    path = resolve_mission_path("line_short")
    mission = load_mission(path)
    backend = LockstepBackend(SimOptions(model_file=mission.design_model_path(), seed=0))
    design = load_design_model(mission)
    return FlightRunner(mission, load_profile(mission.controller_path()), design, backend, log=log).run()


@pytest.mark.timeout(600)
def test_a_flight_reads_back_the_same_from_cdr_and_from_an_all_json_log() -> None:
    """The same lockstep flight logged in format 3 (CDR) and as format 2 did (every channel JSON:
    ``binary=False``, the old logs real users have) reads back message for message the same, and
    the Foxglove messages derived from the records are byte for byte the same."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = {binary: Path(tmp) / f"{binary}.mcap" for binary in (True, False)}
        for binary, path in paths.items():
            with FlightLogWriter(path, "x", start_unix_ns=START_NS, binary=binary) as log:
                assert _fly(log)["completed"]
        cdr_log, json_log = (list(read_flight_log(paths[b])) for b in (True, False))
        assert len(cdr_log) > 2000 and cdr_log == json_log
        # the JSON channels' key order too (the CSV's columns follow it)
        assert [list(p) for _, _, p in cdr_log] == [list(p) for _, _, p in json_log]
        info = read_flight_log_info(paths[True])
        assert set(info.ros2msg_schemas) == set(cdr.KINDS)
        assert set(info.json_schemas) == {"/commands", "/events", "/fsm", "/link"}
        assert read_flight_log_info(paths[False]).ros2msg_schemas == {}
        raw = {b: list(read_raw_messages(p)) for b, p in paths.items()}
        for m in raw[True]:
            if m.encoding == "cdr":
                kind = cdr.BY_SCHEMA[m.schema]
                assert info.ros2msg_schemas[m.topic] == kind.definition
                _rosbags_round_trip(cdr.CdrRecord(kind, m.data, ()))
        derived = {}
        for b, messages in raw.items():
            derived[b] = [(m.topic, m.log_time_ns, m.data) for m in messages if m.encoding == "protobuf"]
        assert len(derived[True]) > 1000 and derived[True] == derived[False]


def test_a_channel_keeps_the_encoding_of_its_first_record(tmp_path: Path) -> None:
    """Mappings first: a JSON channel (CDR records on it written as their dicts); CDR first: mappings
    on it are encoded as CDR, and one that does not fit is left out with a TypeError."""
    truth = {name: 0.5 * i for i, name in enumerate(cdr.TRUTH_FIELDS)}
    path = tmp_path / "mixed.mcap"
    log = FlightLogWriter(path, start_unix_ns=START_NS, batch_size=1)
    log.log("/truth", 0.1, truth)
    log.log("/truth", 0.2, cdr.TRUTH.from_dict(truth))
    log.log("/tick", 0.3, cdr.tick_record(0.3, "mission"))
    log.log("/tick", 0.4, {"t_s": 0.4, "phase": "landing"})
    with pytest.raises(TypeError, match="/tick: cannot encode"):
        log.log("/tick", 0.5, {"t_s": "soon", "phase": "landing"})
    log.log("/tick", 0.6, cdr.tick_record(0.6, "done"))
    log.close()
    encodings = {(m.topic, m.encoding) for m in read_raw_messages(path) if m.topic in ("/truth", "/tick")}
    assert encodings == {("/truth", "json"), ("/tick", "cdr")}
    got = [(c, t, p) for c, t, p in read_flight_log(path)]
    assert got == [
        ("/truth", pytest.approx(0.1), truth),
        ("/truth", pytest.approx(0.2), truth),
        ("/tick", pytest.approx(0.3), {"t_s": 0.3, "phase": "mission"}),
        ("/tick", pytest.approx(0.4), {"t_s": 0.4, "phase": "landing"}),
        ("/tick", pytest.approx(0.6), {"t_s": 0.6, "phase": "done"}),
    ]


def test_the_struct_layouts_follow_cdr_alignment() -> None:
    # float64 after a bool at offset 88 starts at 96; a uint32 after bools at 72..73 at 76.
    assert cdr.cdr_format("d" * 11 + "Bd") == ("d" * 11 + "B" + "x" * 7 + "d", 104)
    assert cdr.cdr_format("ddddddddiiBBI") == ("ddddddddiiBB" + "xx" + "I", 80)
    assert struct.calcsize("<" + cdr.cdr_format("BdBI")[0]) == cdr.cdr_format("BdBI")[1] == 24
