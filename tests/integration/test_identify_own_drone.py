"""Identify your own drone: fly the shipped step-experiment mission, then identify the flight log.

The emulated drone is the paper's Fig. 6 model, so the identified model can be checked against the
parameters that really produced the data.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from groundstation.cli import main
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_step_experiment_flight_identifies_the_plant(tmp_path: Path) -> None:
    log, report = tmp_path / "steps.mcap", tmp_path / "steps.json"
    mission = shipped_file("missions", "identification_steps")
    plant = shipped_file("models", "paper_fig6")
    code = main(
        [
            "fly",
            str(mission),
            "--backend",
            "lockstep",
            "--quiet",
            "--no-keys",
            "--model-file",
            str(plant),
            "--log",
            str(log),
            "--report",
            str(report),
        ]
    )
    flight = json.loads(report.read_text())
    assert code == 0 and flight["completed"] is True and flight["failsafe"] is None
    model, ident = tmp_path / "mine.yaml", tmp_path / "mine.json"
    assert (
        main(
            [
                "identify",
                str(log),
                "--format",
                "flightlog",
                "--cv",
                "quick",
                "--quiet",
                "--out",
                str(model),
                "--report",
                str(ident),
            ]
        )
        == 0
    )
    rep = json.loads(ident.read_text())
    assert rep["shipped"] == rep["cross_validation"]["winner"]  # chosen on held-out folds
    # The true plant is scored as the reference: no fitted candidate may claim to beat it by much.
    cands = rep["cross_validation"]["candidates"]
    assert (
        cands["paper_fig6"]["geometric_mean_held_out_gpp"]
        <= cands[rep["shipped"]]["geometric_mean_held_out_gpp"] * 1.5
    )
    mine = load_simplified_params(model)
    truth = load_simplified_params(plant)
    # The x axis: gain and natural frequency of the LTI block as the plant's, and the steady-state
    # speeds of the levels flown (|pitch| <= 0.3) as the plant's map (within 15 %: 5 s steps with
    # the drone's own hover braking in some pauses; measured 0 to 11 % off).
    gain, wn = mine.x.K, mine.x.wn_radps
    assert gain == pytest.approx(truth.x.K, rel=0.05)
    # wn within 20 %: step 2 sees the drone's own hover braking in the "pause: hover" pauses (logged
    # as zero commands) as faster dynamics (measured 2.12 vs 1.79 rad/s, +19 %); the earlier free-map
    # refinement pulled it back on the positions, but it does not win on held-out data here.
    assert wn == pytest.approx(truth.x.wn_radps, rel=0.20)
    for u in (-0.3, -0.2, -0.1, 0.1, 0.2, 0.3):
        got = mine.x.K * mine.x.static_speed(u)
        want = truth.x.K * truth.x.static_speed(u)
        assert got == pytest.approx(want, rel=0.15, abs=0.05), u
