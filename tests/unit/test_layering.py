"""The dependency rules of the architecture, enforced by parsing the source (h11's rule)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN_IN_PROTO = {"socket", "asyncio", "threading", "select", "time", "selectors", "multiprocessing"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def _sources(package: str) -> list[Path]:
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, f"no sources found under {package}"
    return files


@pytest.mark.parametrize("path", _sources("ardrone_proto"), ids=lambda p: p.name)
def test_ardrone_proto_does_no_io(path: Path) -> None:
    bad = _imports(path) & FORBIDDEN_IN_PROTO
    assert not bad, f"{path.relative_to(ROOT)} imports I/O modules {sorted(bad)}"


@pytest.mark.parametrize("path", _sources("ardrone_proto"), ids=lambda p: p.name)
def test_ardrone_proto_imports_nothing_of_the_project(path: Path) -> None:
    bad = _imports(path) & {"sim_backend", "groundstation"}
    assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


@pytest.mark.parametrize("path", _sources("sim_backend"), ids=lambda p: p.name)
def test_sim_backend_never_imports_groundstation(path: Path) -> None:
    assert "groundstation" not in _imports(path), f"{path.relative_to(ROOT)} imports groundstation"


def test_the_checker_sees_a_forbidden_import(tmp_path: Path) -> None:
    sample = tmp_path / "bad.py"
    sample.write_text("import socket\nfrom time import monotonic\n", encoding="utf-8")
    assert _imports(sample) >= {"socket", "time"}
