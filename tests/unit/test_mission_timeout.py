"""The mission timeout (issue 18): derived from the route, or set by the mission file."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from groundstation.mission import load_mission
from groundstation.runner import RunnerOptions
from sim_backend.configfile import ConfigFileError
from sim_backend.shipped import shipped_file

MISSION_FILE = shipped_file("missions", "square_short")


def _long_mission(n: int) -> dict[str, object]:
    data = yaml.safe_load(MISSION_FILE.read_text(encoding="utf-8"))
    # A zig-zag of n checkpoints 1 m apart inside the shipped fence.
    data["checkpoints"] = [[0.5 * (i % 2), 0.01 * i] for i in range(n)]
    data["safety"]["geofence"] = {"x_min_m": -5.0, "x_max_m": 5.0, "y_min_m": -5.0, "y_max_m": 10.0,
                                  "z_min_m": 0.0, "z_max_m": 2.5}  # fmt: skip
    return data


def test_a_500_checkpoint_mission_gets_time_for_its_route(tmp_path: Path) -> None:
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump(_long_mission(500)), encoding="utf-8")
    mission = load_mission(path)
    # 499 stops of 2 s alone are ~1000 s: far past the old fixed 240 s that aborted at 400/499.
    assert mission.mission_timeout_s > 3 * 2.0 * 499
    assert RunnerOptions().mission_timeout_s is None  # the runner takes the mission's


def test_a_short_mission_keeps_at_least_the_old_240_s() -> None:
    assert load_mission(MISSION_FILE).mission_timeout_s == 240.0


def test_the_mission_file_sets_the_timeout(tmp_path: Path) -> None:
    data = yaml.safe_load(MISSION_FILE.read_text(encoding="utf-8"))
    data["timeout_s"] = 90
    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    assert load_mission(path).mission_timeout_s == 90.0
    for bad in (0, -1, float("nan")):
        data["timeout_s"] = bad
        path.write_text(yaml.safe_dump(data), encoding="utf-8")
        with pytest.raises(ConfigFileError, match="timeout_s"):
            load_mission(path)


def test_the_timeout_grows_with_the_route() -> None:
    mission = load_mission(MISSION_FILE)
    a, b = mission.checkpoints[0], mission.checkpoints[1]
    longer = dataclasses.replace(mission, checkpoints=(a, b) * 60)  # 119 legs back and forth
    assert longer.mission_timeout_s > mission.mission_timeout_s
