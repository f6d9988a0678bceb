"""``groundstation benchmark --evaluation --quick``: the evaluation set's CI subset (issue 11)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(2400)
def test_quick_evaluation_writes_the_table(tmp_path: Path) -> None:
    out = tmp_path / "eval"
    proc = subprocess.run(
        [sys.executable, "-m", "groundstation", "benchmark", "--evaluation", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=2300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads((out / "evaluation.json").read_text(encoding="utf-8"))
    rows = summary["rows"]
    assert {r["controller"] for r in rows} == {"high_speed", "high_precision"}
    assert all(r["runs"] == 1 for r in rows)
    # Every evaluation case completes with both profiles (the first target), the fresh
    # held-out cases too: the 150 ms + 1 m/s wind one did not while the FSM counted checkpoints on
    # the delay-predicted state instead of the measured one the competition counts on.
    fresh = [r for r in rows if ": fresh: " in r["case"]]
    assert len(fresh) >= 2 * 4  # one per fresh family, both profiles
    assert [r["case"] for r in rows if r["completed"] != 1] == []
    for r in rows:
        assert r["d_max_m"] is not None
        if r["completed"] == 1:  # an unfinished route has no mean speed or GPP
            assert r["v_mean_mps"] is not None and r["gpp"] is not None
        assert r["stable"] == (1 if r["completed"] == 1 and r["d_max_m"]["max"] <= 0.5 else 0)
    md = (out / "evaluation.md").read_text(encoding="utf-8")
    assert "| high_speed: wind 1.0 m/s from 90 deg |" in md and "Stable:" in md
