"""The filter predicts with the command in force on the wire, in every phase.

After the mission's end the runner sends a hover and the landing; the filter used to go on
predicting with the controller's last output (a full-tilt command at the end of a fast route), so
its estimate ran away from the motion capture during the landing, the jump gate held and, with a
late mocap clock, the supervisor landed a completed flight as a failsafe (CI of 8c70a6e)."""

from __future__ import annotations

from typing import Any

import pytest

from ardrone_proto.at import Pcmd
from groundstation.backends import LockstepBackend, SimOptions
from groundstation.benchmark import resolve_profile
from groundstation.estimation import Estimator
from groundstation.mission import load_mission
from groundstation.runner import FlightRunner, Phase
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file


@pytest.mark.timeout(300)
def test_the_filter_predicts_with_the_pcmd_in_force_in_every_phase(monkeypatch: pytest.MonkeyPatch) -> None:
    mission = load_mission(shipped_file("missions", "cea2012"))
    runner_box: list[FlightRunner] = []
    calls: list[tuple[Phase, float, float, tuple[float, float]]] = []
    sent: list[Pcmd] = []
    step = Estimator.step

    def recording_step(self: Estimator, now: float, pitch: float, roll: float, *args: Any) -> Any:
        runner = runner_box[0]
        last = sent[-1] if sent else Pcmd.hover()
        wire = (last.pitch, -last.roll) if last.flag & 1 else (0.0, 0.0)
        calls.append((runner.phase, pitch, roll, wire))
        return step(self, now, pitch, roll, *args)

    monkeypatch.setattr(Estimator, "step", recording_step)
    profile = resolve_profile("high_speed")[0]
    runner = FlightRunner(
        mission, profile, load_simplified_params(mission.design_model_path()), LockstepBackend(SimOptions())
    )
    runner_box.append(runner)
    set_pcmd = runner._set_pcmd

    def recording_set_pcmd(now: float, pcmd: Pcmd) -> None:
        sent.append(pcmd)
        set_pcmd(now, pcmd)

    monkeypatch.setattr(runner, "_set_pcmd", recording_set_pcmd)
    report = runner.run()
    assert report["completed"], report["failsafe"]
    # Every step predicts with the PCMD sent before it (the one in force), hover as zero tilt.
    assert calls
    for phase, pitch, roll, wire in calls:
        assert (pitch, roll) == pytest.approx(wire, abs=1e-6), phase  # float32 on the wire
    mission_calls = [c for c in calls if c[0] is Phase.MISSION]
    assert max(abs(c[1]) + abs(c[2]) for c in mission_calls) > 0.3  # the route was flown with tilt
    landing = [c for c in calls if c[0] is Phase.LANDING]
    assert landing and all(c[1] == 0.0 and c[2] == 0.0 for c in landing)
    # ... so the landing's fixes agree with the prediction: no jump-gate hold after the mission.
    end = report["route_start_s"] + report["route_time_s"]
    assert not [e for e in report["events"] if e["source"] == "safety" and e["time_s"] > end]
