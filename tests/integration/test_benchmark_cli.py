"""``groundstation benchmark`` end to end (quick mode), episodes' determinism, the Dask path, and
the executors' lifecycle: a killed benchmark takes its pool workers with it; no Dask process
survives a run.

Lockstep flights only: no sleep, no network traffic (Dask's LocalCluster talks over loopback);
bounded by the simulated mission timeout of each episode and pytest-timeout. The quick benchmark
takes about 70 s of wall time for 10 flights at a load of 8 on 2 cores; its limits leave a wide
margin over that.
"""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest

from groundstation.benchmark import (
    PAPER_TABLE2,
    TABLE2_ROWS,
    EpisodeSpec,
    aggregate,
    episode_seeds,
    run_dask,
    run_episode,
    run_local,
)
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
SHORT = str(shipped_file("missions", "square_short"))  # 16 m: a fast episode
HAVE_DASK = (
    importlib.util.find_spec("dask") is not None and importlib.util.find_spec("distributed") is not None
)


def _cli(
    *args: str, timeout: float = 700.0, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "groundstation", "benchmark", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        env=env,
    )


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], str]:
    out = tmp_path_factory.mktemp("bench")
    proc = _cli("--quick", "--runs", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "benchmark.json").read_text(encoding="utf-8"))
    return out, summary, proc.stdout


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_quick_benchmark_writes_the_tables_and_plots(quick_run: tuple[Path, dict[str, Any], str]) -> None:
    out, summary, stdout = quick_run
    assert summary["mission"] == "cea2012"
    assert summary["path_length_m"] == pytest.approx(56.92, abs=0.01)
    # The physical limit (reference 4.2: ~31.2 s for the paper's box limits).
    assert 30.5 <= summary["bound"]["time_s"] <= 32.5
    rows = {row["case"]: row for row in summary["table2"]}
    assert list(rows) == [r[0] for r in TABLE2_ROWS]
    for row in rows.values():
        assert row["runs"] == 1
        assert row["paper"]["d_mean_m"] == PAPER_TABLE2[row["paper_row"]][0]
        assert row["d_mean_m"] is not None and row["d_mean_m"]["n"] == 1
    assert rows["high_speed"]["plant"] == "simplified (cea2013)"
    assert rows["high_speed (Fig. 6 model)"]["plant"] == "simplified (paper_fig6)"
    for row in summary["table2"][:4]:  # the simplified-model rows complete with any sane profile
        assert row["completed"] == 1
        assert 0.0 < row["d_mean_m"]["mean"] < row["d_max_m"]["mean"] < 1.0
        assert row["route_time_ratio"]["mean"] > 1.0  # nothing beats the physical limit
        # T / T_min is stated against the row's own plant's limits; the planner-limit ratio is kept beside it.
        own = summary["bound_plants"][row["bound_plant"]["plant"]]
        assert row["bound_plant"]["time_s"] == own["time_s"]
        assert row["route_time_ratio"]["mean"] == pytest.approx(row["route_time_s"]["mean"] / own["time_s"])
        assert row["route_time_ratio_planner_limits"]["mean"] == pytest.approx(
            row["route_time_s"]["mean"] / summary["bound"]["time_s"]
        )
    # The design model's rows share the mission's plant bound; the Fig. 6 plant (slow y axis) is slower.
    assert rows["high_speed"]["bound_plant"]["time_s"] == summary["bound_plant"]["time_s"]
    assert rows["high_speed (Fig. 6 model)"]["bound_plant"]["time_s"] > summary["bound_plant"]["time_s"]
    assert rows["physical"]["bound_plant"]["plant"] == "physical"
    assert summary["robustness"], "quick mode still flies robustness cases"
    for row in summary["robustness"]:
        assert row["group"] == "robustness" and row["runs"] == 1
        assert (row["stable"] == 1) == (not row["reasons"])
    assert summary["all_stable"] == all(r["stable"] == r["runs"] for r in summary["robustness"])
    episodes = summary["episodes"]
    assert len(episodes) == len(summary["table2"]) + len(summary["robustness"])
    for ep in episodes:
        assert ep["link"]["at_datagrams_sent"] > 0 and ep["mocap"]["poses"] > 0
        if ep["completed"]:
            # The runner's own report and the benchmark's recording accumulator saw the same samples.
            assert ep["indices"]["route_time_s"] == pytest.approx(ep["route_time_s"], abs=0.02)
            assert ep["indices_quirk"]["d_max_m"] >= 0.0

    md = (out / "benchmark.md").read_text(encoding="utf-8")
    assert "## Table 2" in md and "## Robustness" in md
    assert "0.016 / 0.187 / 1.33" in md and "competition result" in md
    assert md in stdout
    assert len(summary["plots"]) == 3 * len(TABLE2_ROWS)
    for name in summary["plots"]:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        assert f"![{name}]({name})" in md


def test_episode_is_a_pure_function_of_spec_and_seed() -> None:
    spec = EpisodeSpec(
        case="det", mission=SHORT, controller="high_precision", link_jitter_s=0.01, navdata_loss=0.05
    )
    a, b = run_episode(spec, 11), run_episode(spec, 11)
    assert a == b
    c = run_episode(spec, 12)
    assert c["indices"] != a["indices"]  # the seed drives noise, jitter and loss


def test_bad_usage_exits_2() -> None:
    proc = _cli("--runs", "0", "--out", "/tmp/unused", timeout=60)
    assert proc.returncode == 2 and "--runs" in proc.stderr


def test_dask_executor_without_dask_exits_2_with_the_install_hint(tmp_path: Path) -> None:
    # A shadowing ``dask`` package that fails to import: the message shows whether or not the real
    # one is installed.
    (tmp_path / "dask").mkdir()
    (tmp_path / "dask" / "__init__.py").write_text("raise ImportError('no dask here')\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)])}
    proc = _cli("--executor", "dask", "--quick", "--out", str(tmp_path / "out"), timeout=60, env=env)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install .[dask]" in lines[0]


def _descendants(pid: int) -> list[psutil.Process]:
    try:
        return psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []


def _alive(procs: list[psutil.Process]) -> list[psutil.Process]:
    out = []
    for proc in procs:
        try:
            if proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE:
                out.append(proc)
        except psutil.NoSuchProcess:
            pass
    return out


def _workers(procs: list[psutil.Process]) -> list[psutil.Process]:
    """Without multiprocessing's resource tracker: this process's own helper, started once by the
    first spawn-context pool and kept until this process exits (it reads EOF on its pipe then)."""
    out = []
    for proc in _alive(procs):
        try:
            if not any("resource_tracker" in part for part in proc.cmdline()):
                out.append(proc)
        except psutil.NoSuchProcess:
            pass
    return out


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    ("how", "executor"),
    [(signal.SIGKILL, "local"), (signal.SIGTERM, "local"), (signal.SIGKILL, "dask")],
    ids=["SIGKILL-local", "SIGTERM-local", "SIGKILL-dask"],
)
def test_a_killed_benchmark_takes_its_workers_with_it(
    tmp_path: Path, how: signal.Signals, executor: str
) -> None:
    if executor == "dask" and not HAVE_DASK:
        pytest.skip("dask[distributed] is not installed (test extra: pip install .[test])")
    proc = subprocess.Popen(
        [
            *(sys.executable, "-m", "groundstation", "benchmark", "--quick", "--runs", "2", "--no-plots"),
            *("--mission", SHORT, "--workers", "2", "--executor", executor, "--out", str(tmp_path / "out")),
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    workers: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 300.0
        while len(_workers(workers)) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
            workers = _descendants(proc.pid)
        time.sleep(1.0)  # Dask: the nannies' workers start a moment after the nannies
        workers = _descendants(proc.pid)
        assert len(workers) >= 2, "the pool never started"
        proc.send_signal(how)  # SIGKILL: no cleanup at all in the parent; the kernel tells the workers
        proc.wait(timeout=60)
        _gone, alive = psutil.wait_procs(workers, timeout=60)
        assert _alive(alive) == [], f"workers outlived the benchmark: {alive}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        for worker in _alive(workers):
            worker.kill()


@pytest.mark.skipif(
    not HAVE_DASK, reason="dask[distributed] is not installed (test extra: pip install .[test])"
)
@pytest.mark.timeout(600)
def test_dask_local_cluster_gives_the_table_of_the_local_executor_and_leaves_no_process() -> None:
    spec = EpisodeSpec(case="dask", mission=SHORT, controller="high_precision", link_jitter_s=0.01)
    jobs = [(spec, seed) for seed in episode_seeds(7, 2)]
    before = {p.pid for p in _descendants(os.getpid())}
    on_dask = run_dask(jobs, workers=2)
    after = _workers([p for p in _descendants(os.getpid()) if p.pid not in before])
    assert after == [], f"Dask processes survived the run: {after}"
    local = run_local(jobs, workers=2)
    assert _workers([p for p in _descendants(os.getpid()) if p.pid not in before]) == []
    assert on_dask == local  # episode by episode, bit for bit
    assert aggregate(on_dask) == aggregate(local)  # so the table's row is the same
    assert on_dask[0] != on_dask[1]  # two seeds, two flights


def test_the_dask_cluster_listens_on_loopback_only() -> None:
    import inspect

    from groundstation import executors

    source = inspect.getsource(executors.run_dask)
    assert 'host="127.0.0.1"' in source and "dashboard_address=None" in source
