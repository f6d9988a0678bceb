from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import pytest

from sim_backend.configfile import ConfigFileError, load_config


@dataclasses.dataclass(frozen=True)
class Inner:
    radius_m: float
    name: str = "x"

    def __post_init__(self) -> None:
        if self.radius_m <= 0:
            raise ValueError(f"radius_m: got {self.radius_m}, expected a positive number")


@dataclasses.dataclass(frozen=True)
class Outer:
    inner: Inner
    points: tuple[tuple[float, float], ...]
    mode: Literal["a", "b"] = "a"
    count: int | None = None


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "c.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_loads_a_valid_file(tmp_path: Path) -> None:
    path = _write(tmp_path, "version: 1\ninner: {radius_m: 2}\npoints: [[0, 1], [2.5, 3]]\n")
    cfg = load_config(path, Outer)
    assert cfg == Outer(Inner(2.0), ((0.0, 1.0), (2.5, 3.0)))


@pytest.mark.parametrize(
    ("text", "key", "fragment"),
    [
        ("inner: {radius_m: 2}\npoints: []\n", "version", "missing"),
        ("version: 9\ninner: {radius_m: 2}\npoints: []\n", "version", "expected one of [1]"),
        ("version: 1\ninner: {radius_m: 2, colour: 3}\npoints: []\n", "inner.colour", "unknown key"),
        ("version: 1\ninner: {radius_m: .nan}\npoints: []\n", "inner.radius_m", "finite"),
        ("version: 1\ninner: {radius_m: -1}\npoints: []\n", "inner.radius_m", "positive"),
        ("version: 1\ninner: {radius_m: abc}\npoints: []\n", "inner.radius_m", "expected a number"),
        ("version: 1\ninner: {radius_m: 1}\npoints: [[1, 2, 3]]\n", "points[0]", "exactly 2"),
        ("version: 1\ninner: {radius_m: 1}\npoints: []\nmode: c\n", "mode", "one of"),
        ("version: 1\npoints: []\n", "inner", "missing"),
        ("version: 1\ninner: {radius_m: 1}\npoints: []\ncount: true\n", "count", "integer"),
    ],
)
def test_errors_name_the_key_path(tmp_path: Path, text: str, key: str, fragment: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(ConfigFileError) as info:
        load_config(path, Outer)
    assert info.value.key_path == key
    assert fragment in str(info.value)
    assert str(path) in str(info.value)


def test_bad_yaml_names_the_line(tmp_path: Path) -> None:
    path = _write(tmp_path, "version: 1\ninner: [unclosed\n")
    with pytest.raises(ConfigFileError, match="line"):
        load_config(path, Outer)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigFileError, match="cannot read"):
        load_config(tmp_path / "nope.yaml", Outer)
