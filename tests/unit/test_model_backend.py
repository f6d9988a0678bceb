"""The ``model`` backend against the full protocol stack (issue 17: one implementation, two plumbings).

The model backend's plant is the lockstep emulator with the motion-capture frames handed over as
objects. The claim tested here: the same case and seed give the same flight on both backends, so
the indices agree within a stated tolerance — ``INDEX_TOL`` (1e-9 m, 1e-9 m/s; the plumbing changes
no arithmetic, so they agree to the last bit in practice) and exactly the same completion,
checkpoints and tick counts. Then the frames: the fake Motive's frame objects equal, bit for bit,
what a NatNet receiver decodes from the wire frames of the same seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
from pathlib import Path
from typing import Any

import pytest

from ardrone_proto.at import (
    AtCommand,
    AtEncoder,
    Comwdg,
    Config,
    ConfigIds,
    Ctrl,
    Ftrim,
    Pcmd,
    PcmdMag,
    Ref,
    decode_datagram,
)
from groundstation.backends import BACKENDS, LockstepBackend, SimOptions, create_backend
from groundstation.backends_model import ModelBackend
from groundstation.benchmark import EpisodeSpec, run_episode, with_backend
from groundstation.cli import main
from groundstation.commands.fly import load_design_model, load_profile
from groundstation.mission import load_mission
from groundstation.mocap import MocapConfig, NatNetReceiver, Pose
from groundstation.runner import FlightRunner
from sim_backend.emulator import EmulatorConfig
from sim_backend.faults import FaultConfig
from sim_backend.firmware import Firmware
from sim_backend.modelplant import Carrier, FrameMotive, ModelPlant, TappedFirmware, TappingEncoder
from sim_backend.motive import FakeMotive, MotiveConfig, TruthPose
from sim_backend.shipped import shipped_dir

INDEX_TOL = 1e-9  # metres and metres per second: the stated tolerance of the equivalence
SOURCE = ("127.0.0.1", 1511)
RECEIVER = MocapConfig(
    source="natnet", transport="unicast", rigid_body_id=1, axis_convention="y_up", natnet_version="3.0"
)


def _truths(n: int) -> list[TruthPose]:
    return [
        TruthPose.from_euler(
            k * 0.01, math.sin(k * 0.01), 0.5 * math.cos(k * 0.02), 1.0 + 0.001 * k, 0.05, -0.03, 0.2
        )
        for k in range(n)
    ]


def _wire_poses(motive: FakeMotive, truths: list[TruthPose]) -> list[Pose]:
    rx = NatNetReceiver(RECEIVER)
    out: list[Pose] = []
    for truth in truths:
        for data in motive.step(truth.t, truth):
            pose = rx.receive(data, SOURCE, truth.t)
            if pose is not None:
                out.append(pose)
    return out


def _object_poses(motive: FrameMotive, truths: list[TruthPose]) -> list[Pose]:
    rx = NatNetReceiver(RECEIVER)
    out: list[Pose] = []
    for truth in truths:
        for data in motive.step(truth.t, truth):
            assert isinstance(data, Carrier)
            pose = rx.receive_frame(data.payload, truth.t)
            if pose is not None:
                out.append(pose)
    return out


def _same_pose(a: Pose, b: Pose) -> bool:
    fields = [f.name for f in dataclasses.fields(Pose)]
    for name in fields:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x) and isinstance(y, float) and math.isnan(y):
            continue
        if x != y:
            return False
    return True


@pytest.mark.parametrize(
    "config",
    [
        MotiveConfig(seed=3),
        MotiveConfig(seed=4, position_noise_std_m=0.002, latency_s=0.02),
        MotiveConfig(
            seed=5, position_noise_std_m=0.01, dropout_probability=0.2, invalid_windows=((0.3, 0.5),)
        ),
    ],
    ids=["clean", "noise+latency", "noise+dropout+invalid"],
)
def test_frame_objects_equal_the_decoded_wire_frames(config: MotiveConfig) -> None:
    truths = _truths(200)
    wire = _wire_poses(FakeMotive(config), truths)
    objects = _object_poses(FrameMotive(config), truths)
    assert len(wire) == len(objects) > 100
    assert all(_same_pose(a, b) for a, b in zip(wire, objects, strict=True))
    if config.invalid_windows:
        assert any(not p.valid for p in objects) and any(p.valid for p in objects)


def test_the_carrier_has_the_wire_length_and_a_corrupted_one_is_dropped() -> None:
    plain = FakeMotive(MotiveConfig(seed=1))
    carried = FrameMotive(MotiveConfig(seed=1))
    truth = _truths(1)[0]
    (wire,) = plain.step(0.0, truth)
    (stand_in,) = carried.step(0.0, truth)
    assert isinstance(stand_in, Carrier) and len(stand_in) == len(wire)
    # Every frame corrupted on the way: none reaches the ground station, each is counted.
    plant = ModelPlant(
        EmulatorConfig(model="simplified", mocap="natnet", mocap_faults=FaultConfig(corrupt=1.0), seed=2)
    )
    plant.start(0.0)
    _navdata, frames = plant.take_outputs(0.5)
    assert frames == [] and plant.frames_corrupted >= 40


@pytest.mark.timeout(600)
def test_a_runner_flight_on_the_model_backend_uses_both_shortcuts() -> None:
    mission = load_mission(shipped_dir("missions") / "line_short.yaml")
    profile = load_profile(mission.controller_path())
    design = load_design_model(mission)
    options = SimOptions(model_file=mission.design_model_path(), seed=6, mocap_noise_std_m=0.002)
    model = ModelBackend(options)
    a = FlightRunner(mission, profile, design, model).run()
    b = FlightRunner(mission, profile, design, LockstepBackend(options)).run()
    assert a["completed"] is True and a["backend"] == "model"
    for key in ("route_time_s", "d_mean_m", "d_max_m", "waypoints_reached", "control_ticks", "mocap", "link"):
        assert a[key] == b[key], key
    # Every tick's AT datagram came through the tap (none decoded); no frame was lost on the way.
    assert model.stats["at_datagrams_tapped"] == a["link"]["at_datagrams_sent"] > 100
    assert model.stats["mocap_frames_corrupted"] == 0


def test_model_is_in_the_registry() -> None:
    assert "model" in BACKENDS
    backend = create_backend("model", sim=SimOptions(seed=4))
    assert isinstance(backend, ModelBackend) and backend.name == "model"


# --- whole flights: the same seeds give the same indices on both backends --------------------------

CASES = [
    (EpisodeSpec(case="nominal", controller="high_speed"), 11),
    (EpisodeSpec(case="wind + gusts", controller="high_precision", wind_mps=(0.5, -0.4), gust_mps=0.3), 12),
    (
        EpisodeSpec(
            case="Wi-Fi delay and loss",
            controller="high_speed",
            link_delay_s=0.1,
            link_jitter_s=0.03,
            navdata_loss=0.1,
            at_loss=0.1,
        ),
        13,
    ),
    (
        EpisodeSpec(
            case="mocap 30 Hz + latency, navdata noise, held-out plant",
            controller="high_speed",
            model_file="cea2013_alt",
            mocap_latency_s=0.02,
            mocap_rate_hz=1.0 / 0.035,
            navdata_noise_std_mps=0.2,
            mocap_noise_std_m=0.003,
        ),
        14,
    ),
]


def _indices(result: dict[str, Any]) -> dict[str, Any]:
    measured = result["indices"] or {}
    truth = result["truth_indices"] or {}
    return {
        "d_mean_m": measured.get("d_mean_m"),
        "d_max_m": measured.get("d_max_m"),
        "v_mean_mps": measured.get("v_mean_mps"),
        "true_d_mean_m": truth.get("d_mean_m"),
        "true_d_max_m": truth.get("d_max_m"),
        "route_time_s": result["route_time_s"],
    }


@pytest.mark.timeout(900)
@pytest.mark.parametrize(("case", "seed"), CASES, ids=[c.case for c, _s in CASES])
def test_same_seed_same_indices_on_lockstep_and_model(case: EpisodeSpec, seed: int) -> None:
    ((full_case, s),) = with_backend([(case, seed)], "lockstep")
    ((model_case, s2),) = with_backend([(case, seed)], "model")
    assert model_case.backend == "model" and s == s2 == seed
    full = run_episode(full_case, seed)
    model = run_episode(model_case, seed)
    assert full["completed"] is True  # a case worth comparing: the flight got round
    for key in (
        "completed",
        "waypoints_reached",
        "waypoints_total",
        "true_checkpoints_entered",
        "control_ticks",
    ):
        assert model[key] == full[key], key
    assert model["mocap"] == full["mocap"]
    assert model["link"]["navdata_received"] == full["link"]["navdata_received"]
    a, b = _indices(full), _indices(model)
    for key, value in a.items():
        assert value is not None and b[key] is not None, key
        assert b[key] == pytest.approx(value, abs=INDEX_TOL), key


@pytest.mark.timeout(600)
def test_seeds_still_matter_on_the_model_backend() -> None:
    # The equivalence is not two copies of one fixed flight: another seed flies differently.
    case = dataclasses.replace(CASES[2][0], backend="model")
    a, b = run_episode(case, 21), run_episode(case, 22)
    assert _indices(a) != _indices(b)


@pytest.mark.timeout(600)
def test_fly_cli_on_the_model_backend(tmp_path: Path) -> None:
    report_path = tmp_path / "r.json"
    mission = shipped_dir("missions") / "line_short.yaml"
    code = main(
        ["fly", str(mission), "--backend", "model", "--quiet", "--report", str(report_path), "--no-log"]
    )
    assert code == 0
    report = json.loads(report_path.read_text(encoding="utf-8"))
    assert report["backend"] == "model" and report["completed"] is True
    # The same flight in lockstep: the same route time.
    lock = main(
        [
            "fly",
            str(mission),
            "--backend",
            "lockstep",
            "--quiet",
            "--report",
            str(tmp_path / "l.json"),
            "--no-log",
        ]
    )
    assert lock == 0
    other = json.loads((tmp_path / "l.json").read_text(encoding="utf-8"))
    assert report["route_time_s"] == pytest.approx(other["route_time_s"], abs=INDEX_TOL)
    assert report["d_max_m"] == pytest.approx(other["d_max_m"], abs=INDEX_TOL)


def _batches(rng: random.Random, n: int) -> list[list[AtCommand]]:
    """What a link sends: REF + PCMD ticks (random sticks), CONFIG handshakes, CTRL, one-shots."""
    out: list[list[AtCommand]] = [
        [Config("general:navdata_demo", "TRUE")],
        [ConfigIds("1a2b3c4d", "5e6f7a8b", "9c0d1e2f"), Config("control:altitude_max", "3000")],
    ]
    for k in range(n):
        sticks = [rng.uniform(-1.0, 1.0) for _ in range(4)]
        tick: list[AtCommand] = [Ref(takeoff=k % 7 != 0), Pcmd(k % 2, *sticks)]
        if k % 5 == 0:
            tick.append(Ctrl(5, 0))
        if k % 11 == 0:
            tick.append(Comwdg())
        if k % 13 == 0:
            tick.append(PcmdMag(1, *sticks, rng.uniform(-1.0, 1.0), 0.5))
        out.append(tick)
    out.append([Ftrim()])
    return out


def test_tapped_commands_equal_the_decoded_datagrams() -> None:
    encoder = TappingEncoder(first_seq=1)
    plain = AtEncoder(first_seq=1)
    tapped_fw, wire_fw = TappedFirmware(), Firmware()
    tapped_fw.tap = encoder.tap
    for t, batch in enumerate(_batches(random.Random(5), 300)):
        datagrams = encoder.encode(batch)
        assert datagrams == plain.encode(list(batch))  # the link's bytes do not change
        for data in datagrams:
            found = encoder.tap.get(data)
            assert found is not None and found == decode_datagram(data).commands
            tapped_fw.receive_at(data, t * 0.03)
            wire_fw.receive_at(data, t * 0.03)
    assert tapped_fw.state_word == wire_fw.state_word
    assert tapped_fw.counters == wire_fw.counters
    assert tapped_fw.store.items() == wire_fw.store.items()
    # A datagram the tap never saw (a corrupted one, another client's) is decoded as on the wire.
    assert (
        TappedFirmware().receive_at(b"AT*REF=1,290718208\r", 0.0).commands
        == decode_datagram(b"AT*REF=1,290718208\r").commands
    )


class _Captured(Exception):
    pass


def test_benchmark_and_evaluation_fly_their_jobs_on_the_named_backend(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import groundstation.benchmark as benchmark
    import groundstation.evaluation as evaluation

    seen: list[list[Any]] = []

    def capture(jobs: list[Any], *args: Any, **kwargs: Any) -> list[Any]:
        seen.append(jobs)
        raise _Captured

    monkeypatch.setattr(evaluation, "run_local", capture)
    monkeypatch.setattr(benchmark, "run_local", capture)
    for argv in (
        ["benchmark", "--evaluation", "--quick", "--backend", "model", "--out", str(tmp_path / "e")],
        ["benchmark", "--quick", "--no-plots", "--backend", "model", "--out", str(tmp_path / "b")],
    ):
        with pytest.raises(_Captured):
            main(argv)
    assert len(seen) == 2 and all(len(jobs) > 10 for jobs in seen)
    assert {spec.backend for jobs in seen for spec, _seed in jobs} == {"model"}
    # The default stays the full stack.
    with pytest.raises(_Captured):
        main(["benchmark", "--evaluation", "--quick", "--out", str(tmp_path / "d")])
    assert {spec.backend for spec, _seed in seen[-1]} == {"lockstep"}


def test_benchmark_rejects_an_unknown_backend(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["benchmark", "--backend", "moon"]) == 2
    err = capsys.readouterr().err
    assert "--backend" in err and "model" in err and "Traceback" not in err
