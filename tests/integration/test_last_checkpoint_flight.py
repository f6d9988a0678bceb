"""The last checkpoint (issue 11): the quick evaluation's flights whose true path ended on the last
circle's rim (main: closest 0.1012 and 0.1015 m, counted through 2 mm of mocap noise) now enter it
with margin: the approach presses a threatening cross-track error and the mission ends only once
the measurement is ``finish_margin_m`` deep (control/fsm.py FinishGate)."""

from __future__ import annotations

import pytest

from groundstation.benchmark import episode_seeds, run_episode
from groundstation.evaluation import EvaluationConfig, evaluation_cases


@pytest.mark.timeout(900)
@pytest.mark.parametrize(
    ("profile", "name"),
    [
        ("high_precision", ": Wi-Fi 150 + [0, 20] ms"),
        ("high_speed", ": fresh: physical heavy"),
    ],
)
def test_the_true_path_enters_the_last_circle_with_margin(profile: str, name: str) -> None:
    (case,) = [c for c in evaluation_cases(profiles=(profile,), quick=True) if name in c.case]
    assert "sealed:" not in case.case
    seed = episode_seeds(EvaluationConfig.seed, 1)[0]  # the evaluation's own run of the case
    result = run_episode(case, seed)
    assert result["completed"] and result["waypoints_reached"] == result["waypoints_total"] == 6
    closest = result["true_checkpoints_closest_m"]
    assert all(result["true_checkpoints_entered"]), closest
    assert closest[-1] <= 0.1 - 0.005, closest  # inside by more than the mocap noise can fake
    assert result["truth_indices"]["d_max_m"] < 0.25
