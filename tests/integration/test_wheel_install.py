"""The package as a user gets it: build the wheel, install it into a fresh venv outside the checkout,
and fly ``cea2012`` in lockstep from another folder.

No download: the wheel is installed with ``--no-deps`` and the new venv sees the running
interpreter's site-packages through a ``.pth`` line (a plain path line: the ``.pth`` files there,
such as an editable install of a checkout, are *not* processed, so the checkout cannot leak in).
The build itself uses pip's ordinary isolated build (setuptools and wheel from the configured index).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("ardrone_proto", "sim_backend", "groundstation")


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _run(cmd: list[str], cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=_clean_env(), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv outside the checkout holding only the built wheel; returns its bin directory."""
    base = tmp_path_factory.mktemp("wheel")
    # Build from a copy of what a clone holds, so the build leaves nothing behind in the checkout.
    src = base / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    dist = base / "dist"
    built = _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(dist), str(src)], base, 600
    )
    if built.returncode != 0 and "No matching distribution found for setuptools" in built.stderr:
        pytest.skip("pip cannot fetch the build backend (setuptools, wheel): no index reachable here")
    assert built.returncode == 0, built.stdout + built.stderr
    wheels = sorted(dist.glob("ardrone_groundstation-*.whl"))
    assert len(wheels) == 1, wheels
    env_dir = base / "venv"
    venv.EnvBuilder(with_pip=False, symlinks=True).create(env_dir)
    bindir = env_dir / "bin"
    python = bindir / "python"
    purelib = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], base, 60
        ).stdout.strip()
    )
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (purelib / "zz_running_interpreter_deps.pth").write_text("\n".join(sorted(deps)) + "\n", encoding="utf-8")
    installed = _run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--no-deps",
            "--no-index",
            "--quiet",
            str(wheels[0]),
        ],
        base,
        300,
    )
    assert installed.returncode == 0, installed.stdout + installed.stderr
    return bindir


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_installed_wheel_flies_cea2012_from_another_folder(installed: Path, tmp_path: Path) -> None:
    where = _run(
        [str(installed / "python"), "-c", "import groundstation, sim_backend; print(groundstation.__file__)"],
        tmp_path,
        60,
    )
    assert where.returncode == 0, where.stderr
    location = Path(where.stdout.strip()).resolve()
    assert ROOT not in location.parents, f"imported from the checkout: {location}"
    assert installed.parent in location.parents, location

    fly = _run(
        [
            str(installed / "groundstation"),
            "fly",
            "cea2012",
            "--backend",
            "lockstep",
            "--no-log",
            "--no-keys",
            "--quiet",
            "--report",
            "r.json",
        ],
        tmp_path,
        600,
    )
    assert fly.returncode == 0, fly.stderr
    report = json.loads((tmp_path / "r.json").read_text(encoding="utf-8"))
    assert report["completed"] is True and report["failsafe"] is None
    assert report["waypoints_reached"] == report["waypoints_total"] > 0
    assert report["backend"] == "lockstep"
    summary = json.loads(fly.stdout.strip().splitlines()[-1])
    assert summary["completed"] is True


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_installed_wheel_lists_its_shipped_configs(installed: Path, tmp_path: Path) -> None:
    listing = _run([str(installed / "groundstation"), "configs", "--json"], tmp_path, 120)
    assert listing.returncode == 0, listing.stderr
    shipped = json.loads(listing.stdout)
    assert "cea2012" in shipped["missions"]["names"]
    assert {"high_speed", "high_precision"} <= set(shipped["controllers"]["names"])
    assert "cea2013" in shipped["models"]["names"]
    for kind in ("missions", "controllers", "models", "drones"):
        assert installed.parent in Path(shipped[kind]["dir"]).resolve().parents, shipped[kind]["dir"]
    version = _run([str(installed / "groundstation"), "--version"], tmp_path, 120)
    assert version.returncode == 0 and version.stdout.startswith("groundstation "), version


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_installed_wheel_emulates_with_a_shipped_model(installed: Path, tmp_path: Path) -> None:
    # Any free ports (0): the test never depends on the standard ones being free.
    ports = ["--navdata-port", "0", "--at-port", "0", "--control-port", "0", "--no-video", "--no-ftp"]
    emulate = _run(
        [
            str(installed / "groundstation"),
            "emulate",
            "--model",
            "simplified",
            "--model-file",
            "cea2013",
            *ports,
            "--duration",
            "0.5",
        ],
        tmp_path,
        300,
    )
    assert emulate.returncode == 0, emulate.stderr
    assert "emulating AR.Drone 2.0 on 127.0.0.1" in emulate.stderr
