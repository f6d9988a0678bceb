"""Identification on the real CEA 2013 data, end to end through the CLI (skipped without ../shared).

What is checked is what the cross-validation is for: the model the tool picks wins on data it was
not fitted on (the first 70 % -> last 30 % split and both half splits) against the paper's two-step
method and the paper's Fig. 6 parameters, and regenerating the shipped files with the command in
their headers reproduces them.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from groundstation.cli import main
from sim_backend.models.common import VehicleInput
from sim_backend.models.simplified import SimplifiedModel, load_simplified_params
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
# One BLAS thread: the fits make many small matrix products, which thread contention on a shared
# machine slows down a hundredfold (and one thread keeps the floating-point order fixed).
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
SPLITS = ("first_70->last_30", "first_half->second_half", "second_half->first_half")
BASELINES = ("paper_method", "paper_fig6")


def _identify(args: list[str], timeout_s: float) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "groundstation", "identify", *args]
    return subprocess.run(
        cmd, cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=timeout_s, check=False
    )


@pytest.mark.slow
@pytest.mark.regen  # ~2.5 min: in .ci/run's regeneration tier, so the everyday suite keeps its budget
@pytest.mark.timeout(1200)
def test_quick_cv_on_cea_data_picks_a_model_that_wins_held_out(cea_data: Path, tmp_path: Path) -> None:
    data = cea_data / "exp_ini_fase1_b.txt"
    out, report, plot = tmp_path / "m.yaml", tmp_path / "r.json", tmp_path / "p.png"
    args = [str(data), "--format", "cea", "--cv", "quick", "--out", str(out), "--report", str(report)]
    proc = _identify([*args, "--plot", str(plot)], 1100)
    assert proc.returncode == 0, proc.stderr
    assert out.is_file() and plot.stat().st_size > 10_000
    params = load_simplified_params(out)
    model = SimplifiedModel(params)
    model.step(0.03, VehicleInput(0.0, 0.0, 0.5, 0.0, False, True))
    for _ in range(100):
        model.step(0.03, VehicleInput(0.0, -0.2, 0.0, 0.0, False, True))
    assert model.truth().vx_mps > 1.0  # nose down flies forward
    rep = json.loads(report.read_text())
    cv = rep["cross_validation"]
    assert [f["name"] for f in cv["folds"]] == list(SPLITS)
    winner = cv["candidates"][cv["winner"]]
    assert rep["shipped"] == cv["winner"]
    for name, cand in cv["candidates"].items():
        for fold in SPLITS:  # every candidate scored on its fitted part and on the held-out part
            assert set(cand["folds"][fold]) == {"fitted_part", "held_out_part"}, name
    # The target: held-out GPP on the last 30 % <= 100, and the winner beats the paper's two-step
    # method and the Fig. 6 parameters on that split and on both half splits.
    assert winner["folds"][SPLITS[0]]["held_out_part"]["gpp"] <= 100.0
    for fold in SPLITS:
        mine = winner["folds"][fold]["held_out_part"]["gpp"]
        for base in BASELINES:
            assert mine < cv["candidates"][base]["folds"][fold]["held_out_part"]["gpp"], (fold, base)
    # The drift characterised in the report: a ~0.9 m, ~78 s sinusoid in x - integral(vx).
    drift_x = cv["drift"][0]
    assert drift_x["axis"] == "x"
    assert 75.0 < drift_x["period_s"] < 82.0 and 0.8 < drift_x["amplitude_m"] < 1.0
    assert drift_x["explained"] > 0.9
    for axis in ("x", "y"):
        a = rep["axes"][axis]
        assert a["decoupling"]["decoupled"]
        assert len(a["steady_state_pairs"]) >= 20
    assert 3.0 < rep["axes"]["x"]["saturation"]["positive_command_measured_mps"] < 3.6
    assert 2.0 < rep["axes"]["y"]["saturation"]["positive_command_measured_mps"] < 2.3


def _split_header(text: str) -> tuple[list[str], object]:
    """Header lines (the command line, which names the output path, dropped) and the parsed body."""
    header = [ln for ln in text.splitlines() if ln.startswith("#") and "groundstation identify" not in ln]
    return header, yaml.safe_load(text)


def _close(a: object, b: object, rel: float) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= rel * max(abs(a), abs(b), 1e-9)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, rel) for x, y in zip(a, b, strict=True))
    return a == b


def _regenerate_argv(cea_data: Path, tmp_path: Path, name: str) -> tuple[str, list[str]]:
    """The shipped file's text and the command in its header, pointed at tmp_path."""
    text = shipped_file("models", name).read_text()
    match = re.search(r"^#   (groundstation identify .*)$", text, flags=re.MULTILINE)
    assert match is not None, "the header must say how to regenerate the file"
    argv = match.group(1).split()[2:]
    assert argv[0] == "../shared/data/cea2013/exp_ini_fase1_b.txt"
    argv[0] = str(cea_data / "exp_ini_fase1_b.txt")
    out_at = argv.index("--out") + 1
    assert argv[out_at] == f"sim_backend/configs/models/{name}.yaml"
    argv[out_at] = str(tmp_path / f"{name}.yaml")
    return text, [sys.executable, "-m", "groundstation", "identify", *argv, "--quiet"]


@pytest.mark.slow
@pytest.mark.regen
@pytest.mark.timeout(3600)
def test_regenerating_the_shipped_models_reproduces_them(cea_data: Path, tmp_path: Path) -> None:
    """Both shipped models from their header commands, the two full cross-validations side by side
    (one core each: about 10 + 5 CPU-minutes)."""
    names = ("cea2013", "cea2013_alt")
    jobs = {name: _regenerate_argv(cea_data, tmp_path, name) for name in names}
    procs = {
        name: subprocess.Popen(
            cmd, cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for name, (_, cmd) in jobs.items()
    }
    try:
        outputs = {name: proc.communicate(timeout=3500) for name, proc in procs.items()}
    finally:
        for proc in procs.values():  # nothing outlives the test, whatever happened
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    number = re.compile(r"-?\d+\.?\d*(?:e[-+]?\d+)?")
    for name, (text, _) in jobs.items():
        assert procs[name].returncode == 0, outputs[name][1]
        again = (tmp_path / f"{name}.yaml").read_text()
        h_shipped, body_shipped = _split_header(text)
        h_again, body_again = _split_header(again)
        # Values are written to 5 significant digits; allow one unit of the last digit.
        assert _close(body_again, body_shipped, 2e-4), f"regenerated {name} differs from the shipped one"
        assert len(h_again) == len(h_shipped)
        for a, b in zip(h_again, h_shipped, strict=True):
            assert number.sub("#", a) == number.sub("#", b)  # the same candidates, folds and words


def test_shipped_models_load_and_say_how_to_regenerate() -> None:
    for name, extra in (("cea2013", ""), ("cea2013_alt", " --fit-range 0:0.5")):
        path = shipped_file("models", name)
        text = path.read_text()
        assert (
            "groundstation identify ../shared/data/cea2013/exp_ini_fase1_b.txt --format cea "
            f"--out sim_backend/configs/models/{name}.yaml{extra}" in text
        )
        assert "Chosen by blocked cross-validation" in text
        load_simplified_params(path)
    main_model = load_simplified_params(shipped_file("models", "cea2013"))
    alt = load_simplified_params(shipped_file("models", "cea2013_alt"))
    assert main_model.x.map_speed_mps != alt.x.map_speed_mps  # fitted on different data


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


@pytest.mark.parametrize(
    ("option", "needle"),
    [
        (["--fit-range", "0.5:0.2"], "--fit-range"),
        (["--fit-range", "abc"], "--fit-range"),
        (["--folds", "1"], "--folds"),
        (["--cv", "none", "--candidate", "nope"], "--candidate"),
    ],
)
def test_identify_rejects_bad_options_before_any_work(
    cea_data: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], option: list[str], needle: str
) -> None:
    out = tmp_path / "m.yaml"
    assert main(["identify", str(cea_data / "exp_ini_fase1_b.txt"), "--out", str(out), *option]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()
