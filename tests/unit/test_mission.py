"""Mission files: the shipped missions load, and every malformed field is a ConfigFileError."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from groundstation.mission import Mission, load_mission, resolve_controller_path
from sim_backend.configfile import ConfigFileError
from sim_backend.shipped import shipped_dir, shipped_file

MISSIONS = shipped_dir("missions")

VALID = """\
version: 1
name: t
checkpoints: [[0, 0], [2, 0], [2, 2]]
checkpoint_radius_m: 0.1
altitude_m: 1.0
safety:
  geofence: {x_min_m: -1, x_max_m: 3, y_min_m: -1, y_max_m: 3, z_min_m: 0, z_max_m: 2.5, margin_m: 0.3}
"""


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "m.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_cea2012_is_the_benchmark_route() -> None:
    mission = load_mission(MISSIONS / "cea2012.yaml")
    assert mission.checkpoints == ((0, 0), (12, 0), (12, 5), (7, -5), (-1, 4), (-6, -5), (-2, 0))
    assert mission.checkpoint_radius_m == 0.1
    assert math.isclose(mission.path_length_m, 56.92, abs_tol=0.01)
    assert (mission.limits.vx_max_mps, mission.limits.vy_max_mps) == (3.3, 2.2)
    assert (mission.limits.ax_max_mps2, mission.limits.ay_max_mps2) == (2.0, 0.9)
    fence = mission.geofence
    for x, y in mission.checkpoints:
        # Contained with room to spare for overshoot.
        assert fence.x_min_m + 1 <= x <= fence.x_max_m - 1 and fence.y_min_m + 1 <= y <= fence.y_max_m - 1
    assert mission.controller_path() == shipped_file("controllers", "high_precision")
    assert mission.design_model_path() == shipped_file("models", "cea2013")


def test_square_short_is_a_4m_square() -> None:
    mission = load_mission(MISSIONS / "square_short.yaml")
    assert math.isclose(mission.path_length_m, 16.0)
    assert mission.start == (0.0, 0.0)


def test_valid_minimal_file_gets_defaults(tmp_path: Path) -> None:
    mission = load_mission(_write(tmp_path, VALID))
    assert isinstance(mission, Mission)
    assert mission.controller == "high_precision"
    assert mission.source == (tmp_path / "m.yaml").resolve()


@pytest.mark.parametrize(
    ("old", "new", "key", "fragment"),
    [
        ("checkpoint_radius_m: 0.1", "checkpoint_radius_m: -0.1", "checkpoint_radius_m", "positive"),
        ("checkpoint_radius_m: 0.1", "checkpoint_radius_m: 0", "checkpoint_radius_m", "positive"),
        ("checkpoint_radius_m: 0.1", "checkpoint_radius_m: .nan", "checkpoint_radius_m", "finite"),
        ("[[0, 0], [2, 0], [2, 2]]", "[[0, 0]]", "checkpoints", "at least 2"),
        ("[[0, 0], [2, 0], [2, 2]]", "[[0, 0], [2, 0], [2, 0]]", "checkpoints", "differ"),
        ("[[0, 0], [2, 0], [2, 2]]", "[[0, 0], [2, 0], [9, 2]]", "checkpoints", "outside the geofence"),
        ("[[0, 0], [2, 0], [2, 2]]", "[[0, 0], [2, 0, 1]]", "checkpoints[1]", "exactly 2"),
        ("altitude_m: 1.0", "altitude_m: 2.9", "altitude_m", "geofence"),
        ("altitude_m: 1.0", "altitude_m: 1.0\ncolour: red", "colour", "unknown key"),
        ("altitude_m: 1.0", "altitude_m: 1.0\nlimits: {vx_max_mps: -1}", "limits.vx_max_mps", "positive"),
        (
            "altitude_m: 1.0",
            "altitude_m: 1.0\ndrone: {euler_angle_max_rad: 0.9}",
            "drone.euler_angle_max_rad",
            "0.52",
        ),
        ("version: 1", "version: 7", "version", "expected one of"),
        ("z_max_m: 2.5", "z_max_m: -1", "safety.geofence.z_max_m", "greater"),
    ],
)
def test_malformed_missions(tmp_path: Path, old: str, new: str, key: str, fragment: str) -> None:
    assert old in VALID
    path = _write(tmp_path, VALID.replace(old, new))
    with pytest.raises(ConfigFileError) as info:
        load_mission(path)
    assert info.value.key_path == key
    assert fragment in info.value.detail
    assert str(path) in str(info.value)


def test_controller_names_and_paths(tmp_path: Path) -> None:
    assert resolve_controller_path("high_speed") == shipped_file("controllers", "high_speed")
    own = tmp_path / "mine.yaml"
    own.write_text("", encoding="utf-8")
    assert resolve_controller_path(str(own)) == own
    assert resolve_controller_path("mine.yaml", base=tmp_path) == own
