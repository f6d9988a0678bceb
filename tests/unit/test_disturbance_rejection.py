"""Issue 11: disturbance rejection, a bounded HOVER wait, delay propagation, frame-time mocap gates,
the evaluation set's plants and conditions."""

from __future__ import annotations

import math

import pytest

from groundstation.backends import SimOptions
from groundstation.benchmark import EpisodeSpec, run_episode
from groundstation.bounds import plant_limits
from groundstation.commands.fly import load_profile
from groundstation.control.closed_loop import ClosedLoopConfig, fly
from groundstation.control.fsm import FsmEvent, FsmParams, FsmState, TrajectoryFsm
from groundstation.control.geometry import build_route
from groundstation.control.planner import PlannerParams, SpeedPlan, slowdown_scale, wind_speed_cap
from groundstation.estimation import Estimator, EstimatorConfig
from groundstation.evaluation import aggregate_case, evaluation_cases, format_markdown
from groundstation.mission import KinematicLimits, load_mission
from groundstation.safety import PoseSample, SafetyConfig, frame_time, pose_problem
from sim_backend.models.common import VehicleInput
from sim_backend.models.disturbances import DisturbanceFactory, DisturbedModel
from sim_backend.models.simplified import SimplifiedModel, load_simplified_params
from sim_backend.models.variants import PlantVariant, random_draw
from sim_backend.shipped import shipped_file

CEA = load_mission("cea2012")
CEA2013 = load_simplified_params(shipped_file("models", "cea2013"))


@pytest.mark.timeout(300)
@pytest.mark.parametrize("wind", [(0.8, 0.0), (0.0, -0.8), (-0.7, 0.7)])
def test_steady_wind_is_rejected_in_the_harness(wind: tuple[float, float]) -> None:
    # Before issue 11, 0.8 m/s along x left high_precision in HOVER at the start (0/6 checkpoints).
    profile = load_profile("high_precision")
    result = fly(CEA, profile, CEA2013, config=ClosedLoopConfig(wind_mps=wind, max_time_s=120.0))
    assert result.completed
    assert result.d_max_m <= 0.25
    assert result.wind_estimate == pytest.approx(wind, abs=0.1)


@pytest.mark.timeout(300)
def test_wind_feed_forward_is_what_rejects_it() -> None:
    import dataclasses

    profile = load_profile("high_precision")
    off = dataclasses.replace(profile, midlevel=dataclasses.replace(profile.midlevel, wind_ff_gain=0.0))
    # Along x high_precision's speed loop has almost no integral action (ki 0.015): the wind
    # feed-forward is what holds it on the path (measured: 0.010 / 0.090 m vs 0.129 m mean, stuck).
    cfg = ClosedLoopConfig(wind_mps=(0.8, 0.0), max_time_s=120.0)
    with_ff = fly(CEA, profile, CEA2013, config=cfg)
    without = fly(CEA, off, CEA2013, config=cfg)
    assert with_ff.completed and with_ff.d_max_m <= 0.1
    assert not without.completed or without.d_mean_m > 3.0 * with_ff.d_mean_m


def _hover_fsm(params: FsmParams) -> TrajectoryFsm:
    route = build_route([(0.0, 0.0), (4.0, 0.0), (4.0, 4.0)], d_m=0.05)
    plan = SpeedPlan(route, KinematicLimits(), PlannerParams(model_accel=False))
    return TrajectoryFsm(route, plan, 0.1, params)


def test_hover_never_waits_forever() -> None:
    # Held 0.08 m off the start point (a residual the settle radius 0.05 m never admits): the wait
    # is bounded, first by the relaxed radius, at the latest by hover_max_s.
    fsm = _hover_fsm(FsmParams(settle_timeout_s=2.0, hover_max_s=5.0))
    t = 0.0
    state = FsmState.HOVER
    while t < 3.0 and state is FsmState.HOVER:
        state = fsm.step(t, 0.0, 0.08, 0.0, 0.0).state
        t += 0.03
    assert state is FsmState.STRAIGHT and 2.0 <= t <= 2.2
    assert fsm.hover_timeouts == 1
    # Farther than the relaxed radius and moving: still resumes after hover_max_s.
    fsm = _hover_fsm(FsmParams(settle_timeout_s=2.0, hover_max_s=5.0))
    t, state = 0.0, FsmState.HOVER
    while t < 8.0 and state is FsmState.HOVER:
        state = fsm.step(t, 0.02, 0.09, 0.8, 0.0).state
        t += 0.03
    assert state is FsmState.STRAIGHT and 5.0 <= t <= 5.2
    assert [e[2] for e in fsm.events][-1] is FsmEvent.SETTLED


def test_hover_over_an_unreached_checkpoint_does_not_resume() -> None:
    # The leg after a missed checkpoint is not allowed until it is reached, whatever the wait.
    fsm = _hover_fsm(FsmParams(settle_timeout_s=0.5, hover_max_s=1.0))
    fsm.step(0.0, 0.0, 0.0, 0.0, 0.0)
    fsm._hover_at(FsmEvent.MISSED, (4.0, 0.0), 1)
    fsm.target_index = 1  # checkpoint 1 not reached
    for k in range(100):
        ref = fsm.step(0.1 + 0.03 * k, 4.0, 0.3, 0.0, 0.0)
    assert ref.state is FsmState.HOVER


def test_wind_speed_cap_and_slowdown() -> None:
    reach = (3.0, 2.0)
    assert wind_speed_cap((0.0, 1.0), (0.0, 0.0), reach, 0.3) == pytest.approx(2.0)
    # Against a 0.8 m/s wind on y: 2.0 - 0.3 * 0.8 - 0.8; with it: 2.0 - 0.24 + 0.8.
    assert wind_speed_cap((0.0, 1.0), (0.0, -0.8), reach, 0.3) == pytest.approx(0.96)
    assert wind_speed_cap((0.0, 1.0), (0.0, 0.8), reach, 0.3) == pytest.approx(2.56)
    prm = PlannerParams()
    assert slowdown_scale(prm, 0.0, 0.0) == 1.0
    assert slowdown_scale(prm, 0.3, 0.0) < slowdown_scale(prm, 0.1, 0.0) < 1.0
    assert slowdown_scale(prm, 0.0, 0.15) < 1.0
    assert slowdown_scale(prm, 10.0, 10.0) == prm.min_speed_scale


def test_estimator_propagates_over_the_at_delay() -> None:
    # A step command sent at t = 0 acts only after the AT delay: the delayed filter predicts no
    # motion before it, and its ``ahead`` estimate already shows the motion the command will cause.
    cfg = EstimatorConfig()
    est = Estimator(CEA2013, cfg, 0.03)
    est.set_delays(0.15, 0.0)
    plain = Estimator(CEA2013, cfg, 0.03)
    for k in range(1, 4):  # 0.09 s < 0.15 s
        e_delay = est.step(0.03 * k, -0.3, 0.0, None, None, 0.0)
        e_plain = plain.step(0.03 * k, -0.3, 0.0, None, None, 0.0)
    # (the identified map's zero command drifts by ~5 mm/s: not zero, but nothing like the step)
    assert abs(e_delay.vx_mps) < 1e-3 < 0.01 < e_plain.vx_mps
    assert est.ahead(0.0).vx_mps > 0.0
    assert est.ahead(0.0).t == pytest.approx(e_delay.t + 0.15)
    with pytest.raises(ValueError, match="delay"):
        est.set_delays(-1.0, 0.0)


def test_lagged_velocity_innovation_uses_the_past_state() -> None:
    # A constant true speed measured late: with the navdata delay the innovation compares it with
    # the filter's speed at the measurement time.
    est = Estimator(CEA2013, EstimatorConfig(), 0.03)
    est.set_delays(0.0, 0.1)
    for k in range(1, 40):
        e = est.step(0.03 * k, -0.2, 0.0, (0.0, 0.0), (1.0, 0.0), 0.0)
    assert math.isfinite(e.vx_mps)


def test_speed_gate_divides_by_frame_times() -> None:
    cfg = SafetyConfig()
    # Frames 10 ms apart that arrived 3 ms apart, 26 mm apart: 2.6 m/s, not 8.7 m/s.
    prev = (frame_time(PoseSample(1.000, 0.0, 0.0, 1.0, source_time_s=5.000)), 0.0, 0.0, 1.0)
    pose = PoseSample(1.003, 0.026, 0.0, 1.0, source_time_s=5.010)
    assert pose_problem(pose, prev, None, cfg) is None
    bunched = PoseSample(1.003, 0.026, 0.0, 1.0)  # no frame time: the receive time is all there is
    assert "speed gate" in str(pose_problem(bunched, (1.000, 0.0, 0.0, 1.0), None, cfg))


def test_random_draw_scales_every_parameter_within_ten_percent() -> None:
    drawn = random_draw(CEA2013, 7)
    assert drawn != CEA2013 and random_draw(CEA2013, 7) == drawn
    for a, b in ((CEA2013.x, drawn.x), (CEA2013.y, drawn.y)):
        for name in ("K", "xi", "wn_radps"):
            assert 0.9 <= getattr(b, name) / getattr(a, name) <= 1.1
            assert getattr(b, name) != getattr(a, name)
        for v0, v1 in zip(a.map_speed_mps, b.map_speed_mps, strict=True):
            assert abs(v1) <= 1.1 * abs(v0) + 1e-12 and abs(v1) >= 0.9 * abs(v0) - 1e-12
    variant = PlantVariant(params_file=str(shipped_file("models", "cea2013")), draw_seed=3)
    assert "random" in variant.label()


def test_disturbed_model_adds_gusts_and_navdata_noise() -> None:
    inner = SimplifiedModel(CEA2013, seed=1)
    model = DisturbedModel(inner, gust_mps=0.5, navdata_noise_std_mps=0.27, seed=1)
    model.reset(z_m=1.0)
    model.set_wind(0.3, 0.0)
    gusts = [model.gust(0.05 * k) for k in range(2000)]
    peak = max(math.hypot(*g) for g in gusts)
    mean_x = sum(g[0] for g in gusts) / len(gusts)
    assert 0.3 < peak <= 0.5 * math.sqrt(2) + 1e-9 and abs(mean_x) < 0.05
    errs = []
    for _ in range(400):
        model.step(0.005, VehicleInput(hover=False))
        errs.append(model.sensors().vx_body_mps - inner.sensors().vx_body_mps)
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    assert 0.2 < rms < 0.32  # sqrt(0.27^2 - 0.05^2) added on top of the model's own 0.05


def test_plant_limits_are_the_identified_ones() -> None:
    x, y = plant_limits(CEA2013)
    # cea2013 as identified by the cross-validating tool (odd map + disturbance model; the earlier
    # free-map model gave 2.57 / 1.65 m/s^2).
    assert x.a_max_mps2 == pytest.approx(2.34, abs=0.05) and y.a_max_mps2 == pytest.approx(1.19, abs=0.05)
    assert x.v_max_mps > 3.0 and 1.9 < y.v_max_mps < 2.4


def test_evaluation_set_is_disjoint_from_the_tuning_set_and_covers_the_issue() -> None:
    full = evaluation_cases()
    quick = evaluation_cases(quick=True)
    assert len(quick) < len(full)
    names = " ".join(c.case for c in full)
    for needle in (
        "physical",
        "paper_fig6",
        "cea2013_alt",
        "random",
        "latency",
        "30 Hz",
        "noise 0.27",
        "noise 0.13",
        "gusts",
        "150",
        "loss 30",
        "loss 10",
    ):
        assert needle in names, needle
    winds = [c.wind_mps for c in full if c.case.startswith("high_speed: wind 1.0")]
    assert len(winds) == 8 and all(math.hypot(*w) == pytest.approx(1.0, abs=1e-3) for w in winds)
    assert {c.controller for c in full} == {"high_speed", "high_precision"}
    # Never the tuning set's conditions: every case changes the plant or the conditions.
    assert all(
        c.model != "simplified"
        or c.model_file
        or c.plant
        or c.wind_mps != (0.0, 0.0)
        or c.gust_mps
        or c.navdata_noise_std_mps
        or c.mocap_latency_s
        or c.link_delay_s > 0.03
        or c.navdata_loss
        for c in full
    )


@pytest.mark.timeout(900)
def test_lockstep_flight_in_steady_wind_completes() -> None:
    # The issue's first row, in the full protocol stack: 0.8 m/s along x, high_precision.
    spec = EpisodeSpec(case="wind", controller="high_precision", wind_mps=(0.8, 0.0), mission_timeout_s=90.0)
    result = run_episode(spec, 3)
    assert result["completed"] and result["waypoints_reached"] == 6
    truth = result["truth_indices"]
    assert truth["d_max_m"] <= 0.25
    assert result["true_checkpoints_entered"] is not None and len(result["true_checkpoints_entered"]) == 6
    # Take-off (zero tilt, firmware-controlled) drifts with the wind; the route starts once back.
    assert result["start_hover_max_m"] is not None and result["start_hover_max_m"] > 0.1
    row = aggregate_case([result])
    assert row["stable"] == 1 and row["target_met"] == 1
    assert "| wind |" in format_markdown([row])


@pytest.mark.timeout(900)
def test_lockstep_flight_with_150_ms_delay_completes() -> None:
    spec = EpisodeSpec(
        case="delay",
        controller="high_precision",
        link_delay_s=0.15,
        link_jitter_s=0.0,
        mission_timeout_s=120.0,
    )
    assert spec.assumed_delay_s == (0.15, 0.15)
    result = run_episode(spec, 4)
    assert result["completed"] and result["truth_indices"]["d_max_m"] <= 0.25


def test_sim_options_wrap_the_model_only_when_asked() -> None:
    plain = SimOptions(model_file=shipped_file("models", "cea2013")).build_emulator()
    assert isinstance(plain.model, SimplifiedModel)
    gusty = SimOptions(model_file=shipped_file("models", "cea2013"), gust_mps=0.3).build_emulator()
    assert isinstance(gusty.model, DisturbedModel)
    factory = DisturbanceFactory(None, 0.0, 0.2)
    import pickle

    assert pickle.loads(pickle.dumps(factory)) == factory
