"""The delay + wind flight the FSM used to lose (issue 11): cea2013_alt, 150 + [0, 20] ms of link
delay, 1 m/s of wind from 200 deg. The delay-predicted state passed ~2 cm inside checkpoint 1's
circle while the measured position never entered it; the FSM counted it on the prediction and flew
on, the competition's counter stayed on it until the mission timeout (1/6 and 0/6 checkpoints). Now
the FSM counts on the competition's own samples and flies back to a checkpoint passed outside."""

from __future__ import annotations

import pytest

from groundstation.benchmark import episode_seeds, run_episode
from groundstation.evaluation import EvaluationConfig, evaluation_cases


@pytest.mark.timeout(900)
@pytest.mark.parametrize("profile", ["high_speed", "high_precision"])
def test_the_delay_and_wind_case_completes(profile: str) -> None:
    (case,) = [
        c
        for c in evaluation_cases(profiles=(profile,), quick=True)
        if ": fresh: cea2013_alt, 150 " in c.case
    ]
    seed = episode_seeds(EvaluationConfig.seed, 1)[0]  # the evaluation's own run of the case
    result = run_episode(case, seed)
    assert result["failsafe"] is None, result["failsafe"]
    assert result["completed"] and result["waypoints_reached"] == result["waypoints_total"] == 6
    assert all(result["true_checkpoints_entered"])  # the true path entered every circle too
    assert result["truth_indices"]["d_max_m"] < 0.5  # stable by the evaluation's verdict
