"""How old the filter takes a mocap fix to be: from the frame's own time on the sender's clock,
offset by the fastest delivery seen; a sender whose clock goes back (Motive restarted) is re-based."""

from __future__ import annotations

import pytest

from groundstation.backends import LockstepBackend, SimOptions
from groundstation.control.controller import ControllerProfile
from groundstation.mission import load_mission
from groundstation.mocap import Pose
from groundstation.runner import MOCAP_CLOCK_JUMP_S, FlightRunner
from sim_backend.models.simplified import load_simplified_params
from sim_backend.shipped import shipped_file


def _runner() -> FlightRunner:
    mission = load_mission(shipped_file("missions", "square_short"))
    return FlightRunner(
        mission,
        ControllerProfile(name="age"),
        load_simplified_params(mission.design_model_path()),
        LockstepBackend(SimOptions()),
    )


def _pose(t_rx: float, frame_time: float) -> Pose:
    return Pose(t_rx, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, True, frame_time)


def test_the_age_is_the_latency_beyond_the_fastest_delivery_on_any_sender_clock() -> None:
    runner = _runner()
    uptime = 3600.0  # Motive's clock: its own start, an hour ago
    assert runner._mocap_age(_pose(10.000, uptime + 9.990), 10.005) == pytest.approx(0.005)
    # A frame delivered 15 ms slower than the first is 15 ms older (plus the time since it came).
    assert runner._mocap_age(_pose(10.025, uptime + 10.000), 10.030) == pytest.approx(0.020)
    # A faster delivery lowers the offset: later ages count from it.
    assert runner._mocap_age(_pose(10.032, uptime + 10.030), 10.032) == pytest.approx(0.0)
    assert not [e for e in runner.events if e["kind"] == "clock_jump"]


def test_a_sender_clock_that_goes_back_is_rebased_and_logged() -> None:
    runner = _runner()
    for k in range(5):
        t = 1.0 + 0.01 * k
        runner._mocap_age(_pose(t, 500.0 + t), t)
    # Motive restarted: its frame times start again near zero. Without the re-basing every later
    # fix would be ~500 s old to the filter.
    age = runner._mocap_age(_pose(2.000, 0.01), 2.002)
    assert age == pytest.approx(0.002)
    assert runner._mocap_age(_pose(2.010, 0.02), 2.010) == pytest.approx(0.0)
    jumps = [e for e in runner.events if e["kind"] == "clock_jump"]
    assert len(jumps) == 1 and jumps[0]["source"] == "mocap"
    # A late frame within the bound is an old frame, not a jump.
    late = MOCAP_CLOCK_JUMP_S * 0.8
    assert runner._mocap_age(_pose(2.020 + late, 0.03), 2.020 + late) == pytest.approx(late)
    assert len([e for e in runner.events if e["kind"] == "clock_jump"]) == 1
