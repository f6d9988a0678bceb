"""``groundstation fly`` through the whole protocol stack: lockstep (simulated clock) and real sockets.

Every flight here goes through the real AT encoder, the emulator's firmware and tolerant decoder, the
navdata encoder and decoder, the fake Motive's NatNet frames and the ground station's receiver.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.backends import LockstepBackend, SimOptions
from groundstation.cli import main
from groundstation.commands.fly import load_design_model, load_profile
from groundstation.flightlog import read_flight_log, read_flight_log_info
from groundstation.mission import load_mission
from groundstation.runner import FlightRunner
from sim_backend.shipped import shipped_dir

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = shipped_dir("missions")


def _fly_lockstep(mission_name: str, model: str, seed: int = 0) -> dict[str, object]:
    mission = load_mission(MISSIONS / f"{mission_name}.yaml")
    profile = load_profile("physical" if model == "physical" else mission.controller_path())
    plant = mission.design_model_path() if model == "simplified" else None  # nominal: plant = design model
    backend = LockstepBackend(SimOptions(model=model, model_file=plant, seed=seed))  # type: ignore[arg-type]
    return FlightRunner(mission, profile, load_design_model(mission), backend).run()


def test_lockstep_line_mission_completes_and_lands() -> None:
    report = _fly_lockstep("line_short", "simplified")
    assert report["completed"] is True
    assert report["waypoints_reached"] == report["waypoints_total"] == 2
    assert report["failsafe"] is None
    kinds = [(e["source"], e["kind"]) for e in report["events"]]  # type: ignore[index, union-attr]
    order = [k for k in kinds if k[0] == "phase"]
    assert order == [("phase", p) for p in ("preflight", "takeoff", "mission", "landing", "done")]
    link = report["link"]
    assert link["navdata_received"] > 100 and link["at_datagrams_sent"] > 100  # type: ignore[index]
    assert link["navdata_bad"] == 0 and link["config_failed"] == []  # type: ignore[index]


def test_lockstep_is_deterministic() -> None:
    first = _fly_lockstep("line_short", "simplified", seed=3)
    second = _fly_lockstep("line_short", "simplified", seed=3)
    for key in ("route_time_s", "d_mean_m", "d_max_m", "control_ticks"):
        assert first[key] == second[key]


def test_fly_cli_writes_report_and_a_complete_log(tmp_path: Path) -> None:
    report_path, log_path = tmp_path / "r.json", tmp_path / "f.mcap"
    code = main(
        [
            "fly",
            str(MISSIONS / "line_short.yaml"),
            "--backend",
            "lockstep",
            "--quiet",
            "--report",
            str(report_path),
            "--log",
            str(log_path),
        ]
    )
    assert code == 0
    report = json.loads(report_path.read_text())
    for key in (
        "completed",
        "waypoints_reached",
        "waypoints_total",
        "route_time_s",
        "path_length_m",
        "v_mean_mps",
        "d_mean_m",
        "d_max_m",
        "gpp",
        "failsafe",
        "link",
    ):
        assert key in report
    info = read_flight_log_info(log_path)
    assert info.complete
    assert info.mission_yaml is not None and "line_short" in info.mission_yaml
    channels = {channel for channel, _, _ in read_flight_log(log_path)}
    assert {
        "/navdata",
        "/mocap",
        "/estimate",
        "/references",
        "/commands",
        "/fsm",
        "/events",
        "/link",
    } <= channels
    estimate = next(p for c, _, p in read_flight_log(log_path) if c == "/estimate")
    assert {"x_m", "y_m", "wind_x"} <= set(estimate) and len(estimate["filter"]["P_upper"]) == 36  # 8 states
    commands = [p for c, _, p in read_flight_log(log_path) if c == "/commands"]
    raw = [p["raw"] for p in commands if "raw" in p]
    setpoints = [p for p in commands if "pitch" in p]
    assert setpoints and all({"flag", "pitch", "roll", "gaz", "yaw"} <= set(p) for p in setpoints)
    assert any("AT*REF=" in r and "AT*PCMD=" in r for r in raw)  # REF + PCMD in one datagram


@pytest.mark.timeout(300)
def test_fly_cli_log_compression_is_the_users_choice(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mcap.reader import make_reader

    fly = ["fly", str(MISSIONS / "line_short.yaml"), "--backend", "lockstep", "--quiet", "--no-keys"]
    log_path = tmp_path / "z.mcap"
    assert main([*fly, "--log", str(log_path), "--log-compression", "zstd"]) == 0
    with log_path.open("rb") as stream:
        assert {c.compression for c in make_reader(stream).get_summary().chunk_indexes} == {"zstd"}
    assert read_flight_log_info(log_path).complete
    capsys.readouterr()
    assert main([*fly, "--log", str(tmp_path / "g.mcap"), "--log-compression", "gzip"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--log-compression" in err[0] and "zstd" in err[0]
    assert not (tmp_path / "g.mcap").exists()


def test_fly_cli_rejects_an_unknown_backend(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["fly", str(MISSIONS / "line_short.yaml"), "--backend", "moon"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "moon" in err[0] and "lockstep" in err[0]


def test_every_flight_is_logged_by_default(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["fly", str(MISSIONS / "line_short.yaml"), "--backend", "lockstep", "--quiet"]) == 0
    logs = list((tmp_path / "out" / "flights").glob("line_short-*.mcap"))
    assert len(logs) == 1 and read_flight_log_info(logs[0]).complete


@pytest.mark.slow
def test_sim_backend_flies_over_real_loopback_sockets(tmp_path: Path) -> None:
    report_path = tmp_path / "r.json"
    code = main(
        [
            "fly",
            str(MISSIONS / "line_short.yaml"),
            "--backend",
            "sim",
            "--quiet",
            "--report",
            str(report_path),
            "--no-log",
        ]
    )
    report = json.loads(report_path.read_text())
    assert code == 0, report["failsafe"]
    assert report["completed"] is True and report["backend"] == "sim"
    assert report["mocap"]["poses"] > 100
    assert report["d_max_m"] < 0.6  # real-time on a shared machine: lockstep flies it within 0.4 m


# Bounds measured with the shipped profiles (cea2012, lockstep, nominal plant = design model), with a
# margin for seeds: high_precision on cea2013 0.009 / 0.098 m at 1.54 m/s, physical 0.024 / 0.092 m
# at 1.58 m/s (README "Results"). The competition's "highly desirable" zone is d_mean <= 0.05,
# d_max <= 0.10 and v_mean >= 1.5 m/s.
@pytest.mark.parametrize(
    ("model", "d_mean_max", "d_max_max", "v_mean_min"),
    [("simplified", 0.02, 0.12, 1.5), ("physical", 0.04, 0.15, 1.5)],
)
def test_cea2012_through_the_whole_stack(
    model: str, d_mean_max: float, d_max_max: float, v_mean_min: float
) -> None:
    report = _fly_lockstep("cea2012", model, seed=5)
    assert report["completed"] is True and report["failsafe"] is None
    assert report["waypoints_reached"] == report["waypoints_total"] == 6
    assert report["d_mean_m"] <= d_mean_max  # type: ignore[operator]
    assert report["d_max_m"] <= d_max_max  # type: ignore[operator]
    assert report["v_mean_mps"] >= v_mean_min  # type: ignore[operator]
