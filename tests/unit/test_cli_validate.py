"""``groundstation validate FILE``: ok for every shipped file, one clear line and exit 2 otherwise."""

from __future__ import annotations

from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.commands.validate import detect_kind
from sim_backend.configfile import ConfigFileError
from sim_backend.shipped import shipped_dir

SHIPPED = sorted(
    p
    for sub in ("missions", "controllers", "models", "drones")
    for p in shipped_dir(sub).glob("*.yaml")
)

MISSION = """\
version: 1
name: t
checkpoints: [[0, 0], [2, 0], [2, 2]]
checkpoint_radius_m: 0.1
safety:
  geofence: {x_min_m: -1, x_max_m: 3, y_min_m: -1, y_max_m: 3}
"""


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_shipped_files_validate(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(path)]) == 0
    assert capsys.readouterr().out == f"{path}: ok\n"


def test_the_four_kinds_ship() -> None:
    assert {p.parent.name for p in SHIPPED} == {"missions", "controllers", "models", "drones"}


@pytest.mark.parametrize(
    ("text", "key", "expected"),
    [
        ("version: 1\nname: [unclosed\n", "", "not valid YAML"),
        (MISSION + "colour: red\n", "colour", "unknown key"),
        (MISSION.replace("name: t", "name: t\naltitude_m: high"), "altitude_m", "expected a number"),
        (MISSION.replace("radius_m: 0.1", "radius_m: .nan"), "checkpoint_radius_m", "finite"),
        (MISSION.replace("radius_m: 0.1", "radius_m: -0.1"), "checkpoint_radius_m", "positive"),
        (MISSION.replace("[2, 2]]", "[2, 9]]"), "checkpoints", "outside the geofence"),
        (MISSION.replace("version: 1\n", ""), "version", "missing"),
        ("version: 1\nkind: mission\nname: t\n", "checkpoints", "missing"),
        ("version: 1\nkind: rocket\n", "kind", "expected one of"),
        ("version: 1\nwhatever: 3\n", "", "cannot tell the kind"),
        ("version: 1\nname: p\nplanner: {speed_fraction: 2}\n", "planner.speed_fraction", "fraction"),
        ("version: 1\nname: p\nmidlevel: {speed_y: {kp: -1}}\n", "midlevel.speed_y.kp", ">= 0"),
        ("version: 1\nx: {}\ny: {}\nsource: s\n", "x.map_command", "missing"),
    ],
)
def test_malformed_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, key: str, expected: str
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    assert main(["validate", str(path)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err  # one line, no traceback
    line = lines[0]
    assert "Traceback" not in line
    assert str(path) in line
    assert f"{path}: {key}: " in line if key else f"{path}: " in line
    assert expected in line


def test_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["validate", str(tmp_path / "nope.yaml")]) == 2
    assert "cannot read file" in capsys.readouterr().err


def test_kind_detection() -> None:
    assert detect_kind({"checkpoints": []}, "f") == "mission"
    assert detect_kind({"planner": {}}, "f") == "controller"
    assert detect_kind({"x": {}, "y": {}}, "f") == "model"
    assert detect_kind({"mass": {}}, "f") == "drone"
    assert detect_kind({"steps": []}, "f") == "step_experiment"
    assert detect_kind({"kind": "drone", "checkpoints": []}, "f") == "drone"  # kind: wins
    with pytest.raises(ConfigFileError):
        detect_kind([1, 2], "f")
