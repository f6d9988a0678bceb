"""Shared fixtures: where the golden inputs from ``../shared`` are, skipping when they are absent."""

from __future__ import annotations

import os

# Small matrices everywhere: BLAS threads only contend on the 2 cores (see groundstation/cli.py).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_DIR = REPO_ROOT.parent / "shared"


REGEN_ENV = "GROUNDSTATION_REGEN"
CLUSTER_ENV = "GROUNDSTATION_CLUSTER"
# marker -> (environment variable that runs it, why it is not in the everyday suite)
TIERS = {
    "regen": (REGEN_ENV, "model regeneration and the quick CV on the organisers' data (~18 CPU-min)"),
    "cluster": (CLUSTER_ENV, "a separately started Dask scheduler + 2 workers (~2.5 min)"),
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The second tier (``regen``: regenerating the shipped models, ~15 CPU-minutes; ``cluster``: a
    real Dask cluster) runs only when its variable is 1, which ``.ci/run`` sets for its second step;
    the everyday suite stays within its time budget."""
    for marker, (env, why) in TIERS.items():
        if os.environ.get(env) == "1":
            continue
        skip = pytest.mark.skip(reason=f"{why}: set {env}=1 (.ci/run does)")
        for item in items:
            if marker in item.keywords:
                item.add_marker(skip)


def _require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"{path} is absent: this test reads real captures/data from ../shared")
    return path


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return _require(SHARED_DIR)


@pytest.fixture(scope="session")
def ardrone_vectors() -> Path:
    return _require(SHARED_DIR / "vectors" / "ardrone")


@pytest.fixture(scope="session")
def natnet_vectors() -> Path:
    return _require(SHARED_DIR / "vectors" / "natnet")


@pytest.fixture(scope="session")
def cea_data() -> Path:
    return _require(SHARED_DIR / "data" / "cea2013")


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT
