"""Inputs that cannot break the ground station: mocap datagrams, garbage in flight, bad files.

What the unit tests already cover is not repeated here (navdata, AT, NatNet, PaVE, config-text
decoders have hypothesis invariants in ``tests/unit``). Added:

* the JSON-over-UDP mocap receiver and the NatNet receiver fuzzed: any datagram is decoded or
  counted (bad / ignored), never an exception;
* a lockstep flight fed garbage on the navdata and mocap inputs, from the drone's address and from
  foreign ones, plus well-formed but spoofed datagrams from foreign addresses: the flight completes,
  the counters count, nothing raises, the spoofed data changes nothing;
* a table of malformed mission / controller / model / drone files through BOTH
  ``groundstation validate FILE`` and ``groundstation fly ... --backend lockstep``: exit code 2 and
  one stderr line naming the file, the key path and what was expected; never a traceback.
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ardrone_proto import natnet
from ardrone_proto.constants import NAVDATA_PORT, ArdroneState
from ardrone_proto.natnet import FrameOfData, RigidBody
from ardrone_proto.navdata import Demo, encode_demo_packet
from groundstation import cli
from groundstation.backends import LockstepBackend, Received, SimOptions
from groundstation.control.controller import ControllerProfile
from groundstation.mission import load_mission
from groundstation.mocap import JsonUdpReceiver, MocapConfig, NatNetReceiver, Pose
from groundstation.runner import FlightRunner
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

REPO = Path(__file__).resolve().parents[2]
MISSION_FILE = shipped_file("missions", "square_short")
MODEL_FILE = shipped_file("models", "paper_fig6")
DRONE_FILE = shipped_file("drones", "ardrone2_indoor")
SERVER = ("127.0.0.1", 1511)
FOREIGN = ("192.168.1.66", 1511)

# --- mocap receivers fuzzed ----------------------------------------------------------------------


def _json_receiver() -> JsonUdpReceiver:
    return JsonUdpReceiver(MocapConfig(source="json_udp", server_ip="127.0.0.1", rigid_body_name="ardrone"))


def _outcomes(receiver: JsonUdpReceiver | NatNetReceiver) -> int:
    c = receiver.counters
    return c.bad + c.ignored + c.poses


def _check_pose(pose: Pose | None) -> None:
    if pose is not None and pose.valid:
        assert all(
            math.isfinite(v) for v in (pose.x_m, pose.y_m, pose.z_m, pose.qx, pose.qy, pose.qz, pose.qw)
        )
    if pose is not None and not pose.valid:
        assert math.isnan(pose.x_m)  # "no measurement" is never a zero pose


# Floats and ints a float can hold: the overflow cases are separate, known findings below.
_NUMBERS = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(min_value=-(2**1000), max_value=2**1000),
)
_JSON = st.recursive(
    st.one_of(st.none(), st.booleans(), _NUMBERS, st.text(max_size=8)),
    lambda children: st.one_of(
        st.lists(children, max_size=5), st.dictionaries(st.text(max_size=8), children, max_size=5)
    ),
    max_leaves=25,
)
_KEYS = st.sampled_from(["t", "bodies", "ardrone", "p", "q", "valid", "other"])


@st.composite
def _mutated_doc(draw: st.DrawFn) -> Any:
    """A well-formed pose document with random parts replaced by random JSON values."""
    body: dict[str, Any] = {"p": [1.0, 2.0, 0.5], "q": [0.0, 0.0, 0.0, 1.0], "valid": True}
    doc: dict[str, Any] = {"t": 12.5, "bodies": {"ardrone": body}}
    for _ in range(draw(st.integers(1, 4))):
        where = draw(st.sampled_from(["doc", "body", "bodies", "p", "q"]))
        value = draw(_JSON)
        key = draw(_KEYS)
        if where == "doc":
            doc[key] = value
        elif where == "body":
            body[key] = value
        elif where == "bodies":
            doc["bodies"] = value if draw(st.booleans()) else {key: value}
        else:
            target = body.get(where)
            if isinstance(target, list) and target:
                target[draw(st.integers(0, len(target) - 1))] = value
            else:
                body[where] = value
    return doc


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_json_receiver_random_bytes(data: bytes) -> None:
    rx = _json_receiver()
    _check_pose(rx.receive(data, SERVER, 1.0))
    assert _outcomes(rx) == 1


@settings(max_examples=300, deadline=None)
@given(st.one_of(_JSON, _mutated_doc()))
def test_json_receiver_random_and_mutated_documents(doc: Any) -> None:
    rx = _json_receiver()
    data = json.dumps(doc).encode("utf-8")  # NaN never generated: the strict JSON of a bridge
    pose = rx.receive(data, SERVER, 1.0)
    _check_pose(pose)
    assert _outcomes(rx) == 1  # exactly one of: a pose, counted bad, counted ignored


@settings(max_examples=100, deadline=None)
@given(_mutated_doc(), st.integers(0, 200), st.integers(0, 255))
def test_json_receiver_byte_flips_of_a_document(doc: Any, index: int, byte: int) -> None:
    data = bytearray(json.dumps(doc).encode("utf-8"))
    data[index % len(data)] = byte
    rx = _json_receiver()
    _check_pose(rx.receive(bytes(data), SERVER, 1.0))
    assert _outcomes(rx) == 1


def test_json_receiver_ignores_a_foreign_sender() -> None:
    rx = _json_receiver()
    good = json.dumps({"t": 1.0, "bodies": {"ardrone": {"p": [1, 2, 3], "q": [0, 0, 0, 1]}}}).encode()
    assert rx.receive(good, FOREIGN, 1.0) is None
    assert rx.counters.ignored == 1 and rx.counters.poses == 0
    assert rx.receive(good, SERVER, 1.0) is not None


_OVERFLOW = {
    "t_huge_int": b'{"t": 1' + b"0" * 400 + b', "bodies": {}}',
    "p_huge_int": b'{"bodies": {"ardrone": {"p": [1' + b"0" * 400 + b', 0, 0], "q": [0, 0, 0, 1]}}}',
    "int_over_4300_digits": b'{"t": 1' + b"0" * 5000 + b', "bodies": {}}',
}


@pytest.mark.parametrize("name", sorted(_OVERFLOW))
def test_json_receiver_numbers_beyond_float_range_are_bad_not_a_crash(name: str) -> None:
    rx = _json_receiver()
    assert rx.receive(_OVERFLOW[name], SERVER, 1.0) is None
    assert rx.counters.bad == 1


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400), st.sampled_from(["3.0", "4.1"]))
def test_natnet_receiver_random_bytes(data: bytes, version: str) -> None:
    rx = NatNetReceiver(MocapConfig(source="natnet", rigid_body_id=1, natnet_version=version))
    _check_pose(rx.receive(data, SERVER, 1.0))
    c = rx.counters
    assert c.bad + c.received == 1  # rejected as bad, or decoded (then a pose, ignored or metadata)
    assert c.poses <= c.received


# --- a lockstep flight fed garbage ---------------------------------------------------------------


def _spoofed_navdata() -> bytes:
    """Well-formed navdata claiming EMERGENCY and an empty battery (what an attacker would send)."""
    demo = Demo(flight_state=0, battery_percent=0)
    state = ArdroneState.EMERGENCY | ArdroneState.VBAT_LOW | ArdroneState.NAVDATA_DEMO
    return encode_demo_packet(state, 10**6, demo)


def _spoofed_frame(frame_number: int) -> bytes:
    """A well-formed NatNet frame putting the drone 3 m away (y-up Motive axes)."""
    body = RigidBody(
        id=1, x=3.0, y=1.0, z=-3.0, qx=0.0, qy=0.0, qz=0.0, qw=1.0, mean_error=0.0, tracking_valid=True
    )
    return natnet.encode_frame(FrameOfData(frame_number=frame_number, rigid_bodies=(body,)))


class GarbageBackend(LockstepBackend):
    """Lockstep, with random and spoofed datagrams mixed into what the runner receives."""

    def __init__(self, options: SimOptions, seed: int = 7) -> None:
        super().__init__(options)
        self.rng = random.Random(seed)
        self.injected = {"nav_garbage": 0, "nav_foreign": 0, "mocap_garbage": 0, "mocap_foreign": 0}
        self.spoof_nav = _spoofed_navdata()
        self.mocap_counters: Any = None
        self._frame = 10**6

    def wait(self, until: float) -> Received:
        received = super().wait(until)
        rng, now = self.rng, self.clock.now()
        if rng.random() < 0.2:
            size = rng.choice([0, 1, 16, 24, 100, 500, 1400])
            received.navdata.append((rng.randbytes(size), ("127.0.0.1", NAVDATA_PORT)))
            self.injected["nav_garbage"] += 1
        if rng.random() < 0.1:
            source = rng.choice(
                [("127.0.0.2", NAVDATA_PORT), ("127.0.0.1", 5555), ("10.0.0.9", NAVDATA_PORT)]
            )
            received.navdata.append((self.spoof_nav, source))
            self.injected["nav_foreign"] += 1
        assert self._mocap is not None
        if rng.random() < 0.2:
            size = rng.choice([0, 1, 4, 40, 200])
            pose = self._mocap.receive(rng.randbytes(size), ("127.0.0.1", 1511), now)
            if pose is not None:
                received.poses.append(pose)
            self.injected["mocap_garbage"] += 1
        if rng.random() < 0.1:
            self._frame += 1
            pose = self._mocap.receive(_spoofed_frame(self._frame), FOREIGN, now)
            assert pose is None
            self.injected["mocap_foreign"] += 1
        return received

    def close(self) -> None:
        if self._mocap is not None:
            self.mocap_counters = self._mocap.counters
        super().close()


def test_flight_completes_with_garbage_and_spoofed_datagrams_mixed_in() -> None:
    mission = load_mission(MISSION_FILE)
    backend = GarbageBackend(SimOptions())
    runner = FlightRunner(
        mission,
        ControllerProfile(name="robustness-tests"),
        load_simplified_params(mission.design_model_path()),
        backend,
    )
    report = runner.run()
    assert report["completed"], report["failsafe"]
    assert report["failsafe"] is None  # the spoofed EMERGENCY / empty battery changed nothing
    injected = backend.injected
    assert all(n > 20 for n in injected.values()), injected
    link = report["link"]
    assert link["navdata_bad"] == injected["nav_garbage"]  # every random datagram from the drone's address
    assert link["navdata_dropped"] == injected["nav_foreign"]  # every spoofed one, as foreign
    counters = backend.mocap_counters
    assert counters.ignored >= injected["mocap_foreign"]
    assert counters.bad + counters.ignored >= injected["mocap_garbage"] + injected["mocap_foreign"]
    assert {e["kind"] for e in report["events"] if e["source"] == "safety"} <= {"HOLD", "CONTINUE"}


# --- malformed files through validate and fly ------------------------------------------------------


def _yaml(path: Path) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    assert isinstance(data, dict)
    return data


Mutation = Callable[[dict[str, Any]], None]


def _set(*keys: str, value: Any) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        target = data
        for key in keys[:-1]:
            target = target.setdefault(key, {})
        target[keys[-1]] = value

    return mutate


def _drop(key: str) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        del data[key]

    return mutate


def _first_of(key: str, inner: str, value: Any) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        data[key][inner] = value

    return mutate


# (kind, case) -> (mutation or raw text, key path expected in the message, words of what was expected)
def _alias_bomb() -> str:
    """~1 kB that expands to 9^9 list items: 9 levels of ``&a [*a x9]`` (issue 18)."""
    lines = ["version: 1", "l0: &l0 [1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * 9)}]" for i in range(1, 10)]
    return "\n".join(lines) + "\n"


_LATIN1 = "version: 1\nname: caf\u00e9\n".encode("latin-1")
_UTF16 = "version: 1\nname: x\n".encode("utf-16")
_BINARY = random.Random(18).randbytes(4096)

CASES: dict[str, tuple[str, Mutation | str | bytes, str, str]] = {
    # Issue 18: hostile files, each a one-line exit 2 in bounded time and memory.
    "mission-alias-bomb": ("mission", _alias_bomb(), "", "alias"),
    "mission-deep-nesting": ("mission", "version: 1\nname: " + "[" * 100_000 + "\n", "", "nested"),
    "mission-5000-digit-integer": ("mission", "version: 1\naltitude_m: " + "9" * 5000 + "\n", "", "digits"),
    "mission-nul-in-name": ("mission", _set("name", value="a\0b"), "name", "control characters"),
    "mission-duplicate-section": ("mission", "version: 1\nsafety: {}\nsafety: {}\n", "", "duplicate key"),
    "mission-latin-1": ("mission", _LATIN1, "", "UTF-8"),
    "mission-utf-16": ("mission", _UTF16, "", "UTF-16"),
    "mission-binary": ("mission", _BINARY, "", "UTF-8"),
    "mission-over-4-mb": ("mission", "version: 1\n#" + "x" * (5 << 20) + "\n", "", "4 MB limit"),
    "model-5000-digit-integer": ("model", "version: 1\nx: " + "1" * 5000 + "\n", "", "digits"),
    "model-alias-bomb": ("model", _alias_bomb(), "", "alias"),
    "mission-bad-yaml": ("mission", "version: 1\nname: [unclosed\n", "", "YAML"),
    "mission-empty": ("mission", "", "", "mapping"),
    "mission-top-level-list": ("mission", "- 1\n- 2\n", "", "mapping"),
    "mission-unknown-key": ("mission", _set("speed_mps", value=3.0), "speed_mps", "unknown"),
    "mission-wrong-type": ("mission", _set("altitude_m", value="high"), "altitude_m", "number"),
    "mission-nan": ("mission", _set("altitude_m", value=float("nan")), "altitude_m", "finite"),
    "mission-negative-radius": (
        "mission",
        _set("checkpoint_radius_m", value=-0.1),
        "checkpoint_radius_m",
        "positive",
    ),
    "mission-waypoint-outside-fence": (
        "mission",
        lambda d: d["checkpoints"].insert(2, [20.0, 0.0]),
        "checkpoints",
        "fence",
    ),
    "mission-missing-version": ("mission", _drop("version"), "version", "expected one of"),
    "mission-bad-version": ("mission", _set("version", value=7), "version", "expected one of"),
    "mission-negative-fence-margin": (
        "mission",
        _set("safety", "geofence", "margin_m", value=-1.0),
        "safety.geofence.margin_m",
        ">= 0",
    ),
    "mission-nan-threshold": (
        "mission",
        _set("safety", "navdata_stale_s", value=float("nan")),
        "safety.navdata_stale_s",
        "finite",
    ),
    "controller-unknown-key": ("controller", _set("gain", value=1.0), "gain", "unknown"),
    "controller-wrong-type": (
        "controller",
        _set("control_period_s", value="fast"),
        "control_period_s",
        "number",
    ),
    "controller-nan": (
        "controller",
        _set("control_period_s", value=float("nan")),
        "control_period_s",
        "expected",
    ),
    "controller-out-of-range": ("controller", _set("control_period_s", value=5.0), "control_period_s", "0.2"),
    "controller-missing-version": ("controller", _drop("version"), "version", "expected one of"),
    "model-unknown-key": ("model", _set("x", "extra", value=1.0), "x.extra", "unknown"),
    "model-nan": ("model", _first_of("x", "map_command", [math.nan]), "x.map_command", "finite"),
    "model-missing-version": ("model", _drop("version"), "version", "expected one of"),
    "drone-unknown-key": ("drone", _set("mass", "extra_kg", value=1.0), "mass.extra_kg", "unknown"),
    "drone-missing-version": ("drone", _drop("version"), "version", "expected one of"),
}

_GOOD = {"mission": MISSION_FILE, "model": MODEL_FILE, "drone": DRONE_FILE}


def _write_case(tmp_path: Path, name: str) -> Path:
    kind, mutation, _, _ = CASES[name]
    path = tmp_path / f"{name}.yaml"
    if isinstance(mutation, bytes):
        path.write_bytes(mutation)
        return path
    if isinstance(mutation, str):
        path.write_text(mutation, encoding="utf-8")
        return path
    if kind == "controller":
        data: dict[str, Any] = {"version": 1, "kind": "controller", "name": "x", "control_period_s": 0.03}
    else:
        data = _yaml(_GOOD[kind])
    mutation(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def _good_controller(tmp_path: Path) -> Path:
    path = tmp_path / "good_controller.yaml"
    path.write_text("version: 1\nname: x\n", encoding="utf-8")
    return path


def _fly_argv(tmp_path: Path, kind: str, bad: Path) -> list[str]:
    base = ["fly", "--backend", "lockstep", "--quiet", "--no-keys"]
    controller = ["--controller", str(_good_controller(tmp_path))]
    if kind == "mission":
        return [*base, str(bad), *controller]
    if kind == "controller":
        return [*base, str(MISSION_FILE), "--controller", str(bad)]
    if kind == "model":
        return [*base, str(MISSION_FILE), *controller, "--model-file", str(bad)]
    return [*base, str(MISSION_FILE), *controller, "--model", "physical", "--model-file", str(bad)]


def _one_line_error(capsys: pytest.CaptureFixture[str], code: int, bad: Path, key: str, words: str) -> str:
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert str(bad) in line
    assert key in line
    assert words.lower() in line.lower(), line
    return line


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_file_through_validate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    _kind, _, key, words = CASES[name]
    bad = _write_case(tmp_path, name)
    line = _one_line_error(capsys, cli.main(["validate", str(bad)]), bad, key, words)
    assert line.startswith("groundstation validate: error: ")


@pytest.mark.parametrize("name", sorted(CASES))
def test_malformed_file_through_fly(tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    kind, _, key, words = CASES[name]
    bad = _write_case(tmp_path, name)
    line = _one_line_error(capsys, cli.main(_fly_argv(tmp_path, kind, bad)), bad, key, words)
    assert line.startswith("groundstation fly: error: ")


def test_missing_file_through_validate_and_fly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.yaml"
    for argv in (["validate", str(missing)], ["fly", str(missing), "--backend", "lockstep", "--quiet"]):
        code = cli.main(argv)
        _out, err = capsys.readouterr()
        assert code == 2
        assert "Traceback" not in err
        assert len(err.strip().splitlines()) == 1 and str(missing) in err


def test_design_model_named_by_a_mission_is_checked_by_fly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad_model = tmp_path / "bad_model.yaml"
    data = _yaml(MODEL_FILE)
    data["x"]["extra"] = 1
    bad_model.write_text(yaml.safe_dump(data), encoding="utf-8")
    mission = _yaml(MISSION_FILE)
    mission["design_model"] = str(bad_model)
    mission_path = tmp_path / "mission.yaml"
    mission_path.write_text(yaml.safe_dump(mission), encoding="utf-8")
    code = cli.main(_fly_argv(tmp_path, "mission", mission_path))
    _one_line_error(capsys, code, bad_model, "x.extra", "unknown")


def test_fly_rejects_bad_fault_options_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for option, value in (("--loss", "1.5"), ("--loss", "-0.1"), ("--delay-ms", "nan")):
        argv = [*_fly_argv(tmp_path, "controller", _good_controller(tmp_path)), option, value]
        code = cli.main(argv)
        _out, err = capsys.readouterr()
        assert code == 2, err
        assert "Traceback" not in err
        assert len(err.strip().splitlines()) == 1 and option in err


# --- hostile inputs in a subprocess: bounded time and memory --------------------------------------

_RLIMIT_AS_BYTES = 3 << 30  # the interpreter with numpy and scipy maps ~1 GB; an alias bomb grows past


def _run_limited(argv: list[str], timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``python -m groundstation.cli ARGV`` with an address-space limit and a timeout (killed on it)."""
    code = (
        "import resource, sys\n"
        f"resource.setrlimit(resource.RLIMIT_AS, ({_RLIMIT_AS_BYTES}, {_RLIMIT_AS_BYTES}))\n"
        "from groundstation import cli\n"
        "sys.exit(cli.main(sys.argv[1:]))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *argv],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout_s,  # subprocess.run kills the child when this expires
        stdin=subprocess.DEVNULL,
    )


_DEVICE_ARGV: dict[str, list[str]] = {
    "validate-dev-zero": ["validate", "/dev/zero"],
    "validate-dev-urandom": ["validate", "/dev/urandom"],
    "fly-mission-dev-zero": ["fly", "/dev/zero", "--backend", "lockstep", "--quiet", "--no-keys", "--no-log"],
    "fly-model-file-dev-zero": [
        "fly",
        str(MISSION_FILE),
        "--backend",
        "lockstep",
        "--quiet",
        "--no-keys",
        "--no-log",
        "--model-file",
        "/dev/zero",
    ],
    "emulate-model-file-dev-zero": ["emulate", "--model-file", "/dev/zero"],
    "decode-dev-zero": ["decode", "/dev/zero"],
    "decode-dev-urandom": ["decode", "/dev/urandom"],
}


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero and /dev/urandom")
@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", sorted(_DEVICE_ARGV))
def test_device_files_are_refused_in_one_line(name: str) -> None:
    result = _run_limited(_DEVICE_ARGV[name])
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "/dev/" in lines[0] and "regular file" in lines[0], lines[0]


@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    "name", ["mission-alias-bomb", "mission-deep-nesting", "mission-5000-digit-integer", "mission-over-4-mb"]
)
@pytest.mark.parametrize("command", ["validate", "fly"])
def test_hostile_files_in_a_memory_limited_subprocess(tmp_path: Path, name: str, command: str) -> None:
    bad = _write_case(tmp_path, name)
    argv = ["validate", str(bad)] if command == "validate" else _fly_argv(tmp_path, "mission", bad)
    result = _run_limited(argv)
    assert result.returncode == 2, (result.stdout, result.stderr[-2000:])
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr[-2000:]
    assert str(bad) in result.stderr


def test_yaml_1_2_exponent_floats_are_numbers(tmp_path: Path) -> None:
    data = _yaml(MISSION_FILE)
    data["checkpoint_radius_m"] = "RADIUS"
    text = yaml.safe_dump(data, sort_keys=False).replace("RADIUS", "1e-1")  # YAML 1.1 reads a string
    path = tmp_path / "exp.yaml"
    path.write_text(text, encoding="utf-8")
    assert load_mission(path).checkpoint_radius_m == pytest.approx(0.1)


def test_mission_name_cannot_move_the_default_flight_log() -> None:
    from groundstation.commands.fly import default_log_path

    mission = dataclasses.replace(load_mission(MISSION_FILE), name="../../../../tmp/x")
    path = default_log_path(mission)
    assert path.parent == Path("out") / "flights"
    assert ".." not in path.name and "/" not in path.name
