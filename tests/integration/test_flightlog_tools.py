"""A real lockstep flight's log in the tools users open it with: every message against its declared
schema (jsonschema), replay (exact with the logged controller), the ROS 2 bag read back with rosbags'
AnyReader, the CSV export, and the live Foxglove WebSocket stream decoded by a websockets client."""

from __future__ import annotations

import asyncio
import base64
import csv
import json
import struct
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from groundstation.backends import LockstepBackend, SimOptions
from groundstation.cli import main
from groundstation.commands.fly import load_design_model, load_profile
from groundstation.flight_outputs import flight_sink
from groundstation.flightlog import (
    CHANNEL_SCHEMAS,
    WELL_KNOWN_TOPICS,
    FlightLogWriter,
    read_flight_log,
    read_flight_log_info,
    read_raw_messages,
)
from groundstation.foxglove_live import SUBPROTOCOLS, FoxgloveLive
from groundstation.logexport import export_csv, export_rosbag2
from groundstation.mission import load_mission
from groundstation.replay import replay
from groundstation.runner import FlightRunner
from sim_backend.shipped import shipped_file


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("flight") / "line_short.mcap"
    before = time.time_ns()
    assert (
        main(["fly", "line_short", "--backend", "lockstep", "--quiet", "--seed", "3", "--log", str(path)])
        == 0
    )
    info = read_flight_log_info(path)
    assert before <= info.start_unix_ns <= time.time_ns()
    return path


@pytest.mark.timeout(300)
def test_a_console_flight_logs_operator_records_matching_their_schema(tmp_path: Path) -> None:
    path = tmp_path / "console.mcap"
    argv = ["fly", "line_short", "--backend", "lockstep", "--quiet", "--no-keys", "--log", str(path)]
    assert main([*argv, "--console", "--console-port", "0"]) == 0
    info = read_flight_log_info(path)
    validator = jsonschema.Draft202012Validator(info.json_schemas["/operator"])
    operator = [payload for channel, _, payload in read_flight_log(path) if channel == "/operator"]
    assert len(operator) > 10
    for payload in operator:
        errors = [e.message for e in validator.iter_errors(payload)]
        assert not errors, (payload, errors)
    assert {p["phase"] for p in operator} >= {"mission"}


@pytest.mark.timeout(300)
def test_every_message_matches_its_declared_schema(flight_log: Path) -> None:
    """JSON channels against the JSON schema stored in the file; CDR channels (format 3: the
    high-rate ones) decoded against their channel's JSON schema, and their bytes read and written
    back identically by rosbags from the ros2msg definition stored in the file."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    info = read_flight_log_info(flight_log)
    assert not set(info.json_schemas) & set(info.ros2msg_schemas)
    validators = {
        topic: jsonschema.Draft202012Validator(schema) for topic, schema in info.payload_schemas.items()
    }
    for schema in info.json_schemas.values():
        jsonschema.Draft202012Validator.check_schema(schema)
    counts: Counter[str] = Counter()
    for channel, _, payload in read_flight_log(flight_log):
        errors = [e.message for e in validators[channel].iter_errors(payload)]
        assert not errors, (channel, payload, errors)
        counts[channel] += 1
    # Every channel was exercised by the flight; /operator only exists with a console (next test).
    assert set(counts) == set(CHANNEL_SCHEMAS) - {"/operator"}
    assert set(info.ros2msg_schemas) == {"/navdata", "/mocap", "/estimate", "/references", "/tick", "/truth"}
    assert info.json_schemas == {c: CHANNEL_SCHEMAS[c] for c in counts if c not in info.ros2msg_schemas}
    store = get_typestore(Stores.EMPTY)
    names = {m.topic: m.schema for m in read_raw_messages(flight_log) if m.encoding == "cdr"}
    for topic, definition in info.ros2msg_schemas.items():
        store.register(get_types_from_msg(definition, names[topic]))
    cdr_messages = [m for m in read_raw_messages(flight_log) if m.encoding == "cdr"]
    assert len(cdr_messages) == sum(counts[t] for t in info.ros2msg_schemas)
    for m in cdr_messages:
        msg = store.deserialize_cdr(m.data, m.schema)
        assert bytes(store.serialize_cdr(msg, m.schema)) == m.data
    # The Foxglove well-known channels are there too, with their schemas.
    for topic, schema in WELL_KNOWN_TOPICS.items():
        if topic != "/video":
            assert info.schemas[topic] == schema
    meta = info.metadata
    for key in (
        "start_utc",
        "project_version",
        "mission",
        "profile",
        "design_model",
        "plant_model",
        "seed",
        "backend",
    ):
        assert meta[key], key
    assert (meta["mission"], meta["profile"], meta["seed"], meta["backend"]) == (
        "line_short",
        "high_precision",
        "3",
        "lockstep",
    )
    # Log times are Unix nanoseconds from the flight's start, monotonic.
    times = [r.log_time_ns for r in read_raw_messages(flight_log)]
    assert times == sorted(times) and times[0] >= info.start_unix_ns


@pytest.mark.timeout(300)
def test_replay_reproduces_the_logged_commands_exactly(flight_log: Path) -> None:
    result = replay(flight_log)
    assert result.exhausted is None and result.identical
    commands = next(d for d in result.diffs if d.channel == "/commands")
    assert commands.logged > 100 and commands.identical == commands.logged == commands.replayed


@pytest.mark.timeout(300)
def test_replay_with_another_controller_reports_where_it_differs(
    flight_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", str(flight_log), "--controller", "high_speed"]) == 1
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    by_channel = {r["channel"]: r for r in rows if "channel" in r}
    refs = by_channel["/references"]
    assert not refs["same"] and refs["first_difference"] is not None
    assert refs["max_abs_difference"]["vx_ref"] > 0.0
    assert rows[-1]["profile"] == "high_speed" and rows[-1]["identical"] is False


@pytest.mark.timeout(300)
def test_rosbag2_export_reads_back_with_anyreader(flight_log: Path, tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "bag"
    assert main(["export", str(flight_log), "--rosbag2", str(bag)]) == 0
    logged = Counter(c for c, _, p in read_flight_log(flight_log) if c != "/commands" or "pitch" in p)
    valid_poses = sum(1 for c, _, p in read_flight_log(flight_log) if c == "/mocap" and p["valid"])
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {
            "/ardrone/navdata": "ardrone_autonomy/msg/Navdata",
            "/cmd_vel": "geometry_msgs/msg/Twist",
            "/mocap/pose": "geometry_msgs/msg/PoseStamped",
        }
        counts: Counter[str] = Counter()
        last_pose: Any = None
        altitudes = []
        for conn, _stamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] += 1
            if conn.topic == "/mocap/pose":
                last_pose = msg
                assert msg.header.frame_id == "world"
            elif conn.topic == "/ardrone/navdata":
                altitudes.append(msg.altd)
    assert counts["/ardrone/navdata"] == logged["/navdata"]
    assert counts["/cmd_vel"] == logged["/commands"]
    assert counts["/mocap/pose"] == valid_poses
    last = [p for c, _, p in read_flight_log(flight_log) if c == "/mocap" and p["valid"]][-1]
    assert last_pose.pose.position.x == pytest.approx(last["x_m"])
    assert max(altitudes) > 500  # millimetres, as ardrone_autonomy publishes altd


@pytest.mark.timeout(300)
def test_rosbag2_export_carries_recorded_video(tmp_path: Path) -> None:
    import av
    import numpy as np
    from rosbags.highlevel import AnyReader

    # Real H.264 frames from libx264, as the video recorder publishes them.
    codec = av.CodecContext.create("libx264", "w")
    codec.width, codec.height, codec.pix_fmt = 64, 48, "yuv420p"
    codec.options = {"tune": "zerolatency"}
    codec.open()
    packets = []
    for i in range(3):
        frame = av.VideoFrame.from_ndarray(np.full((48, 64, 3), 40 * i, dtype=np.uint8), format="rgb24")
        packets += [bytes(p) for p in codec.encode(frame.reformat(format="yuv420p"))]
    packets += [bytes(p) for p in codec.encode(None)]
    assert packets
    log = tmp_path / "video.mcap"
    with FlightLogWriter(log, start_unix_ns=1_800_000_000_000_000_000) as writer:
        for i, data in enumerate(packets):
            writer.log(
                "/video",
                0.1 * i,
                {
                    "timestamp_ns": 1_800_000_000_000_000_000 + i,
                    "frame_id": "camera",
                    "format": "h264",
                    "data_b64": base64.b64encode(data).decode("ascii"),
                    "keyframe": i == 0,
                },
            )
    counts = export_rosbag2(log, tmp_path / "bag")
    assert counts == {"/ardrone/video": len(packets)}
    with AnyReader([tmp_path / "bag"]) as reader:
        got = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
    assert [bytes(m.data) for m in got] == packets
    assert got[0].format == "h264" and got[0].frame_id == "camera"


@pytest.mark.timeout(300)
def test_csv_export_units_state_bits_kinds(flight_log: Path, tmp_path: Path) -> None:
    files = {p.name: p for p in export_csv(flight_log, tmp_path / "csv")}
    assert {"commands_pcmd.csv", "commands_at.csv", "navdata.csv", "estimate.csv", "references.csv"} <= set(
        files
    )

    def table(name: str) -> tuple[list[str], list[list[str]]]:
        with files[name].open(newline="") as f:
            rows = list(csv.reader(f))
        return rows[0], rows[1:]

    for name in files:
        header, rows = table(name)
        assert header[0] == "time_s [s]"
        for i, column in enumerate(header):
            numeric = any(r[i] not in ("", "true", "false") and _is_number(r[i]) for r in rows)
            if numeric:
                assert column.endswith("]") and " [" in column, (name, column)
        # One message kind per file: no column empty in every row of a kind that has it.
        for i, column in enumerate(header):
            assert any(r[i] != "" for r in rows) or column.startswith(("nis", "innovation")), (name, column)
    header, rows = table("commands_pcmd.csv")
    assert "pitch [fraction of euler_angle_max]" in header and "gaz [fraction of control_vz_max]" in header
    header, rows = table("navdata.csv")
    fly = header.index("state.FLY [0/1]")
    assert {r[fly] for r in rows} == {"0", "1"}
    assert not any(h.startswith("raw_b64") for h in header)
    header, _ = table("estimate.csv")
    assert "wind_x [m/s]" in header and not any(h.startswith("filter.") for h in header)
    with_filter = {p.name: p for p in export_csv(flight_log, tmp_path / "csv2", filter_internals=True)}
    with with_filter["estimate.csv"].open(newline="") as f:
        header = next(csv.reader(f))
    assert sum(h.startswith("filter.P_upper.") for h in header) == 36  # 8 states: 8 * 9 / 2


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


@pytest.mark.timeout(300)
def test_live_foxglove_stream_of_a_lockstep_flight() -> None:
    import websockets

    mission_path = shipped_file("missions", "line_short")
    mission = load_mission(mission_path)
    live = FoxgloveLive(host="127.0.0.1", port=0, mission=mission)
    sink, hub = flight_sink(None, live)
    received: dict[str, list[bytes]] = {}
    done = threading.Event()

    async def client() -> None:
        async with websockets.connect(live.url, subprotocols=list(SUBPROTOCOLS)) as ws:
            assert ws.subprotocol in SUBPROTOCOLS
            channels: dict[int, str] = {}
            subscribed: dict[int, str] = {}
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                try:
                    message = await asyncio.wait_for(ws.recv(), 2.0)
                except TimeoutError:
                    if done.is_set():
                        return
                    continue
                except websockets.ConnectionClosed:
                    return  # the server stopped with the flight
                if isinstance(message, str):
                    op = json.loads(message)
                    if op["op"] == "advertise":
                        new = []
                        for channel in op["channels"]:
                            channels[channel["id"]] = channel["topic"]
                            sub_id = len(subscribed) + 1
                            subscribed[sub_id] = channel["topic"]
                            new.append({"id": sub_id, "channelId": channel["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    continue
                # Binary messageData: opcode 1, subscription id (u32), log time (u64), payload.
                opcode, sub_id, _log_time = struct.unpack_from("<BIQ", message)
                assert opcode == 1
                received.setdefault(subscribed[sub_id], []).append(message[13:])
                if {"/navdata", "/tf", "/events"} <= received.keys() and done.is_set():
                    return

    thread = threading.Thread(target=lambda: asyncio.run(client()), daemon=True)
    thread.start()
    try:
        time.sleep(1.0)  # the client connects before the flight starts
        backend = LockstepBackend(SimOptions(model_file=mission.design_model_path()))
        profile = load_profile(mission.controller_path())
        report = FlightRunner(mission, profile, load_design_model(mission), backend, log=sink).run()
        assert report["completed"]
        # A lockstep flight outruns the stream's queue on a loaded machine: its channels may be
        # advertised only as the queue drains. Keep the server up (bounded) until the client has
        # subscribed and received them, so the close below does not race the subscription.
        wait_until = time.monotonic() + 90
        while not {"/navdata", "/tf"} <= received.keys() and time.monotonic() < wait_until:
            time.sleep(0.1)
    finally:
        hub.close()  # drains the queue, then stops the server
        done.set()
        thread.join(60)
    assert not thread.is_alive()
    assert "/navdata" in received and "/tf" in received
    navdata = [json.loads(m) for m in received["/navdata"]]
    validator = jsonschema.Draft202012Validator(CHANNEL_SCHEMAS["/navdata"])
    assert all(not list(validator.iter_errors(p)) for p in navdata)
    assert any(p["altitude_m"] and p["altitude_m"] > 0.5 for p in navdata)
    assert all(len(m) > 20 for m in received["/tf"])  # protobuf FrameTransforms


def _free_port(kind: int) -> int:
    import socket

    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.mark.timeout(120)
def test_emulate_foxglove_streams_the_true_state() -> None:
    import os
    import socket
    import subprocess
    import sys

    import websockets

    ws_port = _free_port(socket.SOCK_STREAM)
    udp = [str(_free_port(socket.SOCK_DGRAM)) for _ in range(3)]
    root = Path(__file__).resolve().parents[2]
    cmd = [sys.executable, "-m", "groundstation", "emulate", "--no-video", "--no-ftp", "--duration", "30"]
    cmd += ["--navdata-port", udp[0], "--at-port", udp[1], "--control-port", udp[2]]
    cmd += ["--foxglove", "--foxglove-port", str(ws_port)]
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.Popen(cmd, cwd=root, env=env, stderr=subprocess.PIPE)
    truths: list[dict[str, Any]] = []

    async def client() -> None:
        url = f"ws://127.0.0.1:{ws_port}"
        for _ in range(200):  # the process starts up
            try:
                ws = await websockets.connect(url, subprotocols=list(SUBPROTOCOLS))
                break
            except OSError:
                await asyncio.sleep(0.1)
        else:
            raise AssertionError("no Foxglove server")
        async with ws:
            topics: dict[int, str] = {}
            deadline = time.monotonic() + 40
            while len(truths) < 3 and time.monotonic() < deadline:
                message = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(message, str):
                    op = json.loads(message)
                    if op["op"] == "advertise":
                        subs = []
                        for channel in op["channels"]:
                            sub_id = len(topics) + 1
                            topics[sub_id] = channel["topic"]
                            subs.append({"id": sub_id, "channelId": channel["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                    continue
                _, sub_id, _ = struct.unpack_from("<BIQ", message)
                if topics[sub_id] == "/truth":
                    truths.append(json.loads(message[13:]))

    try:
        asyncio.run(client())
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        assert proc.stderr is not None
        proc.stderr.close()
    assert len(truths) >= 3
    validator = jsonschema.Draft202012Validator(CHANNEL_SCHEMAS["/truth"])
    assert all(not list(validator.iter_errors(t)) for t in truths)
    assert truths[-1]["t"] >= truths[0]["t"]


def test_shipped_foxglove_layout_names_channels_the_log_has(flight_log: Path) -> None:
    from groundstation.flight_outputs import foxglove_layout_path

    layout = json.loads(foxglove_layout_path().read_text(encoding="utf-8"))
    configs = layout["configById"]
    topics: set[str] = set()
    for panel, config in configs.items():
        topics |= set(config.get("topics", {}))
        topics |= {p["value"].split(".", 1)[0] for p in config.get("paths", [])}
        for key in ("topicToRender", "topicPath"):
            if key in config:
                topics.add(config[key])
        if "imageTopic" in config.get("imageMode", {}):
            topics.add(config["imageMode"]["imageTopic"])
        assert panel.split("!", 1)[0] in {"3D", "Plot", "Log", "Image", "RawMessages"}
    channels = set(read_flight_log_info(flight_log).channels) | {"/video"}  # video: when recorded
    assert topics and topics <= channels

    def leaves(node: Any) -> set[str]:
        return {node} if isinstance(node, str) else leaves(node["first"]) | leaves(node["second"])

    assert leaves(layout["layout"]) == set(configs)


@pytest.mark.timeout(300)
def test_real_time_flight_logs_off_the_tick_and_streams(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The sim backend (real sockets, real clock): the log is written on its own thread behind a
    # queue, the live server runs beside it; the log is complete, valid and replayable.
    log = tmp_path / "sim.mcap"
    argv = ["fly", "line_short", "--backend", "sim", "--quiet", "--no-keys", "--log", str(log)]
    assert main([*argv, "--foxglove", "--foxglove-port", "0"]) == 0
    assert "foxglove: streaming on ws://127.0.0.1:" in capsys.readouterr().err
    info = read_flight_log_info(log)
    assert info.complete and info.metadata["backend"] == "sim"
    validators = {t: jsonschema.Draft202012Validator(s) for t, s in info.payload_schemas.items()}
    messages = list(read_flight_log(log))
    assert all(not list(validators[c].iter_errors(p)) for c, _, p in messages)
    ticks = [p["t_s"] for c, _, p in messages if c == "/tick"]
    assert len(ticks) > 100 and ticks == sorted(ticks)
    result = replay(log)
    tick_diff = next(d for d in result.diffs if d.channel == "/tick")
    assert tick_diff.replayed >= 0.9 * tick_diff.logged  # replayed at the recorded tick times
