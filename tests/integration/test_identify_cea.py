"""Identification on the real CEA 2013 data, end to end through the CLI (skipped without ../shared).

The numbers checked are those recorded in sim_backend/configs/models/cea2013.yaml's header (whole record, the
shipped model), with a small margin: they must beat the paper's Table 1 set1 (GPP 4.87).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from groundstation.cli import main
from groundstation.metrics import identification_gpp
from sim_backend.models.common import VehicleInput
from sim_backend.models.simplified import SimplifiedModel, load_simplified_params
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
RECORDED = {"dx_mean_m": 0.473, "dy_mean_m": 0.352, "dx_max_m": 1.279, "dy_max_m": 1.362}
MARGIN = 1.05


def test_identify_cli_on_cea_data(cea_data: Path, tmp_path: Path) -> None:
    data = cea_data / "exp_ini_fase1_b.txt"
    out, report, plot = tmp_path / "m.yaml", tmp_path / "r.json", tmp_path / "p.png"
    # One BLAS thread: the fit makes thousands of tiny matrix exponentials, which thread contention
    # on a shared machine slows down a hundredfold.
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "groundstation",
        "identify",
        str(data),
        "--format",
        "cea",
        "--out",
        str(out),
        "--report",
        str(report),
        "--plot",
        str(plot),
    ]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert out.is_file() and plot.stat().st_size > 10_000
    params = load_simplified_params(out)
    model = SimplifiedModel(params)
    model.step(0.03, VehicleInput(0.0, 0.0, 0.5, 0.0, False, True))
    for _ in range(100):
        model.step(0.03, VehicleInput(0.0, -0.2, 0.0, 0.0, False, True))
    assert model.truth().vx_mps > 1.0  # nose down flies forward
    rep = json.loads(report.read_text())
    shipped = rep["indices_whole_record"][rep["shipped"]]
    for key, value in RECORDED.items():
        assert shipped[key] <= value * MARGIN, (key, shipped[key], value)
    set1 = identification_gpp(0.41, 0.40, 1.61, 1.73).total
    assert shipped["gpp"] < set1
    # The paper's Fig. 6 parameters are scored side by side, on the same record, and do worse.
    fig6 = rep["indices_whole_record"]["paper_fig6"]
    assert fig6["gpp"] > shipped["gpp"]
    for axis in ("x", "y"):
        a = rep["axes"][axis]
        assert a["decoupling"]["decoupled"]
        assert len(a["steady_state_pairs"]) >= 20
    assert 3.0 < rep["axes"]["x"]["saturation"]["positive_command_measured_mps"] < 3.6
    assert 2.0 < rep["axes"]["y"]["saturation"]["positive_command_measured_mps"] < 2.3


def test_shipped_cea2013_model_loads_and_says_how_to_regenerate() -> None:
    path = shipped_file("models", "cea2013")
    text = path.read_text()
    assert "groundstation identify ../shared/data/cea2013/exp_ini_fase1_b.txt" in text
    load_simplified_params(path)


def test_identify_rejects_a_non_data_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "notes.txt"
    bad.write_text("this is not\nflight data\n")
    assert main(["identify", str(bad), "--out", str(tmp_path / "m.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "line 1" in err and "expected 7" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "m.yaml").exists()
    binary = tmp_path / "blob.bin"
    binary.write_bytes(bytes(range(256)))
    assert main(["identify", str(binary), "--out", str(tmp_path / "m.yaml")]) == 2
