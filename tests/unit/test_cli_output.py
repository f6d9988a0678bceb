"""What a user sees: progress bars only on a terminal, -v/-q logging, data on stdout, the fly
report's provenance and rounding, ``decode`` telling PaVE from navdata by itself."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import pytest

from groundstation import __version__, executors
from groundstation.cli import main
from groundstation.commands._args import progress_enabled
from groundstation.progress import StageBar


def _ns(**kw: object) -> argparse.Namespace:
    return argparse.Namespace(**{"quiet": False, "global_quiet": 0, **kw})


def test_progress_only_on_a_terminal_and_never_when_quiet(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False)
    assert progress_enabled(_ns()) is False
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert progress_enabled(_ns()) is True
    assert progress_enabled(_ns(quiet=True)) is False
    assert progress_enabled(_ns(global_quiet=1)) is False


def test_the_pool_counts_its_jobs_on_stderr_with_an_estimate(capsys: pytest.CaptureFixture[str]) -> None:
    assert executors.run_pool(abs, [-3, -1, -2], 2, progress=True, desc="flights") == [3, 1, 2]
    out, err = capsys.readouterr()
    assert out == ""
    assert "flights" in err and "3/3" in err and "100%" in err
    assert executors.run_pool(abs, [-3, -1], 1, progress=False) == [3, 1]
    assert capsys.readouterr().err == ""


def test_a_failing_job_stops_the_pool_and_reaches_the_caller() -> None:
    with pytest.raises(ValueError, match="math domain"):
        executors.run_pool(_sqrt, [4.0, -1.0, 9.0], 2)


def _sqrt(x: float) -> float:
    import math

    return math.sqrt(x)


def test_stage_bar(capsys: pytest.CaptureFixture[str]) -> None:
    with StageBar(("read", "fit"), True, "identify") as bar:
        with bar.stage("read"):
            pass
        with bar.stage("fit"):
            pass
    err = capsys.readouterr().err
    assert "identify" in err and "2/2" in err
    with StageBar(("read",), False, "identify") as bar, bar.stage("read"):
        pass
    assert capsys.readouterr().err == ""


def test_verbosity_flags_set_the_log_level(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, level in ((["configs"], logging.INFO), (["-v", "configs"], logging.DEBUG)):
        assert main(argv) == 0
        assert logging.getLogger("groundstation").level == level
    assert main(["-q", "configs"]) == 0
    assert logging.getLogger("groundstation").level == logging.WARNING
    out = capsys.readouterr().out
    assert "cea2012" in out  # the data still goes to stdout


@pytest.mark.timeout(300)
def test_fly_report_says_what_produced_it_and_rounds_its_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report_path = tmp_path / "r.json"
    argv = ["fly", "line_short", "--backend", "lockstep", "--no-log", "--no-keys", "--quiet"]
    code = main([*argv, "--seed", "3", "--delay-ms", "20", "--report", str(report_path)])
    out, _err = capsys.readouterr()
    assert code == 0
    report = json.loads(report_path.read_text(encoding="utf-8"))
    origin = report["provenance"]
    assert origin["version"] == __version__
    assert origin["backend"] == "lockstep" and origin["seed"] == 3
    assert origin["mission"]["name"] == "line_short"
    assert origin["controller"]["name"] and Path(origin["controller"]["file"]).is_file()
    assert Path(origin["design_model"]["file"]).is_file()
    assert origin["plant"]["model"] == "simplified" and Path(origin["plant"]["file"]).is_file()
    assert origin["options"]["delay_ms"] == 20.0 and origin["options"]["loss"] == 0.0
    for key, digits in (("d_mean_m", 3), ("d_max_m", 3), ("v_mean_mps", 2), ("route_time_s", 3)):
        value = report[key]
        assert isinstance(value, float) and round(value, digits) == value, (key, value)
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["d_max_m"] == report["d_max_m"]  # stdout: the JSON summary, the same figures


def test_decode_recognises_a_pave_file_by_itself(
    ardrone_vectors: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = str(ardrone_vectors / "pave_68byte_header.bin")
    assert main(["decode", path, "--kind", "pave"]) == 0
    told = capsys.readouterr().out
    assert main(["decode", path]) == 0
    guessed = capsys.readouterr().out
    assert guessed == told and json.loads(guessed.splitlines()[0])["header"]["signature"] == "PaVE"
