"""``benchmark --executor dask`` on a separately started cluster (``dask scheduler`` + two
``dask worker`` processes, loopback only) and on a LocalCluster gives the local executor's table,
and no process the command started survives it.

One small sweep (square_short, --quick, one robustness profile and combination: 10 flights) is
flown three times through the CLI: local pool, LocalCluster, external scheduler. The tables are
compared field by field (floats with a tolerance; the flights are deterministic per seed, so they
agree to the bit in practice). The scheduler and workers are this test's own subprocesses,
killed in ``finally`` with everything under them, and psutil checks that nothing is left.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import psutil
import pytest

ROOT = Path(__file__).resolve().parents[2]
HAVE_DASK = (
    importlib.util.find_spec("dask") is not None and importlib.util.find_spec("distributed") is not None
)
pytestmark = pytest.mark.skipif(
    not HAVE_DASK, reason="dask[distributed] is not installed (test extra: pip install .[test])"
)
SWEEP = [
    *("--quick", "--runs", "1", "--no-plots", "--quiet", "--mission", "square_short"),
    *("--robust-profiles", "high_precision", "--combinations", "1", "--workers", "2"),
]
# Run bookkeeping, not results: left out of the comparison (floats elsewhere get a tolerance).
IGNORED = {"executor", "workers"}


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env() -> dict[str, str]:
    # The workers unpickle groundstation's functions by name: they must import this checkout.
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _tree(proc: subprocess.Popen[Any]) -> list[psutil.Process]:
    try:
        p = psutil.Process(proc.pid)
        return [p, *p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    return [p for p in procs if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


def _kill_all(procs: list[subprocess.Popen[Any]]) -> None:
    tree = [p for proc in procs for p in _tree(proc)]
    for p in tree:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.kill()
    for proc in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=30)
    psutil.wait_procs(tree, timeout=30)


@pytest.fixture
def cluster() -> Iterator[str]:
    """``dask scheduler`` on a free loopback port and two single-threaded ``dask worker`` s."""
    dask = str(Path(sys.executable).with_name("dask"))
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = ["--no-dashboard"]
    procs: list[subprocess.Popen[bytes]] = []
    try:
        procs.append(
            subprocess.Popen(
                [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), *common],
                cwd=ROOT,
                env=_env(),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [
                        dask,
                        "worker",
                        address,
                        "--nworkers",
                        "1",
                        "--nthreads",
                        "1",
                        "--host",
                        "127.0.0.1",
                        *common,
                        "--death-timeout",
                        "120",
                    ],
                    cwd=ROOT,
                    env=_env(),
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
        from distributed import Client

        with Client(address, timeout=120) as client:
            client.wait_for_workers(2, timeout=240)
            assert all(w.startswith("tcp://127.0.0.1:") for w in client.scheduler_info()["workers"])
        yield address
    finally:
        tree = [p for proc in procs for p in _tree(proc)]
        _kill_all(procs)
        assert _alive(tree) == [], f"the cluster's processes survived: {_alive(tree)}"


def _sweep(out: Path, *extra: str) -> dict[str, Any]:
    """The sweep through the CLI; asserts that no process it started outlives it."""
    before = set(psutil.pids())
    proc = subprocess.Popen(
        [sys.executable, "-m", "groundstation", "benchmark", *SWEEP, "--out", str(out), *extra],
        cwd=ROOT,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    seen: set[psutil.Process] = set()
    try:
        deadline = time.monotonic() + 900.0
        while proc.poll() is None and time.monotonic() < deadline:
            seen.update(_tree(proc)[1:])  # its children as they come (pool or LocalCluster workers)
            time.sleep(0.5)
        _stdout, stderr = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            _kill_all([proc])
    assert proc.returncode == 0, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    _gone, alive = psutil.wait_procs(list(seen), timeout=30)
    assert _alive(alive) == [], f"processes outlived the benchmark ({extra}): {alive}"
    # Nor anything new that was not a child when sampled (e.g. a grandchild reparented to init).
    strays = []
    for pid in set(psutil.pids()) - before:
        try:
            p = psutil.Process(pid)
            if str(out) in " ".join(p.cmdline()) or p.ppid() == proc.pid:
                strays.append(p)
        except psutil.NoSuchProcess:
            pass
    assert _alive(strays) == [], strays
    summary: dict[str, Any] = json.loads((out / "benchmark.json").read_text(encoding="utf-8"))
    return summary


def _same(a: Any, b: Any, where: str = "") -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = (set(a) | set(b)) - IGNORED
        assert set(a) - IGNORED == set(b) - IGNORED, where
        for k in sorted(keys):
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), where
    else:
        assert a == b, where


@pytest.mark.cluster
@pytest.mark.timeout(2400)
def test_external_scheduler_and_local_cluster_give_the_local_table(cluster: str, tmp_path: Path) -> None:
    local = _sweep(tmp_path / "local")
    on_local_cluster = _sweep(tmp_path / "localcluster", "--executor", "dask")
    on_scheduler = _sweep(tmp_path / "scheduler", "--executor", "dask", "--scheduler", cluster)
    assert [r["case"] for r in local["table2"]] and local["robustness"]
    for name, other in (("LocalCluster", on_local_cluster), ("dask scheduler", on_scheduler)):
        assert other["config"]["executor"] == "dask"
        for part in ("table2", "robustness", "bound", "bound_plant", "all_stable"):
            _same(other[part], local[part], f"{name}: {part}")
        md_local = (tmp_path / "local" / "benchmark.md").read_text(encoding="utf-8")
        md_other = tmp_path / ("localcluster" if other is on_local_cluster else "scheduler") / "benchmark.md"
        assert md_other.read_text(encoding="utf-8") == md_local  # the printed table, character for character


@pytest.mark.timeout(120)
@pytest.mark.parametrize("address", ["foo", "tcp://127.0.0.1:notaport", "http://127.0.0.1:8786", "tcp://:8786"])
def test_a_malformed_scheduler_address_is_exit_2_before_any_work(address: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "benchmark", "--executor", "dask", "--scheduler", address,
         "--out", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=100, check=False,
    )  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "argument --scheduler" in lines[0] and "tcp://127.0.0.1:8786" in lines[0]
    assert not out.exists()


@pytest.mark.cluster
@pytest.mark.timeout(300)
def test_an_unreachable_scheduler_is_exit_2_with_one_line(tmp_path: Path) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "benchmark", *SWEEP, "--executor", "dask",
         "--scheduler", address, "--out", str(tmp_path / "out")],
        cwd=ROOT, capture_output=True, text=True, timeout=250, check=False,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    last = proc.stderr.strip().splitlines()[-1]
    assert "--scheduler: cannot reach a Dask scheduler" in last and address in last
