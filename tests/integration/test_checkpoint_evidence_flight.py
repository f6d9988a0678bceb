"""The delay + wind flight the FSM used to lose (issue 11): cea2013_alt, 150 + [0, 20] ms of link
delay, 1 m/s of wind from 200 deg. The delay-predicted state passed ~2 cm inside checkpoint 1's
circle while the measured position never entered it; the FSM counted it on the prediction and flew
on, the competition's counter stayed on it until the mission timeout (1/6 and 0/6 checkpoints). Now
the FSM counts on the competition's own samples and flies back to a checkpoint passed outside."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from groundstation.benchmark import EpisodeSpec, episode_seeds, run_episode
from groundstation.control.fsm import TrajectoryFsm
from groundstation.evaluation import EvaluationConfig, evaluation_cases
from sim_backend.shipped import shipped_file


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
    # The true path came back for every circle: it entered each one or, where the measurement
    # counted a pass at the rim (2 mm mocap noise), came within a centimetre of it, never the
    # 0.12-0.13 m pass the FSM used to fly on from.
    closest = result["true_checkpoints_closest_m"]
    assert len(closest) == 6 and max(closest) <= 0.1 + 0.01, closest
    assert sum(result["true_checkpoints_entered"]) >= 5, closest
    assert result["truth_indices"]["d_max_m"] < 0.5  # stable by the evaluation's verdict


@pytest.mark.timeout(900)
def test_a_checkpoint_never_confirmed_ends_in_a_landing_with_the_reason(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The evidence never reaches the FSM (a feed that delivers nothing): it flies on from the first
    turn on the prediction, goes back at the next, spends its attempts, and the runner aborts and
    lands with the reason, long before the mission timeout."""
    profile = yaml.safe_load(shipped_file("controllers", "high_speed").read_text(encoding="utf-8"))
    profile["name"] = "high_speed_short_waits"
    profile["fsm"] |= {"hover_max_s": 3.0, "checkpoint_attempts": 2}
    path = tmp_path / "profile.yaml"
    path.write_text(yaml.safe_dump(profile), encoding="utf-8")
    monkeypatch.setattr(TrajectoryFsm, "observe_measured", lambda self, x_m, y_m: None)
    result = run_episode(EpisodeSpec(case="no evidence", controller=str(path)), 1)
    assert not result["completed"]
    failsafe = result["failsafe"]
    assert failsafe is not None and failsafe["action"] == "ABORT"
    (reason,) = failsafe["reasons"]
    assert "checkpoint 1 not reached after 2 attempts" in reason
    assert failsafe["time_s"] < 0.5 * 120.0  # not the mission timeout
