"""Pure pieces of the benchmark: cases, perturbations, the fast-pole plant, stability, tables."""

from __future__ import annotations

import dataclasses
import math
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.signal

from groundstation.benchmark import (
    COMPETITION_RESULT,
    D_MAX_BOUND_M,
    DEFAULT_MISSION,
    FIG6_MODEL,
    PAPER_TABLE2,
    TABLE2_ROWS,
    EpisodeSpec,
    _RecordingIndices,
    aggregate,
    classify_stability,
    design_model_path,
    episode_seeds,
    format_robustness_markdown,
    format_table2_markdown,
    fsm_spans,
    plant_path,
    resolve_profile,
    robustness_cases,
    spread,
    table2_cases,
)
from groundstation.control.controller import ControllerProfile
from groundstation.errors import UserError
from groundstation.metrics import RouteIndexAccumulator, route_indices
from groundstation.mission import load_mission
from sim_backend.emulator import EmulatorConfig
from sim_backend.models.common import VehicleInput, VehicleLimits
from sim_backend.models.simplified import SimplifiedModel, SimplifiedParams, load_simplified_params
from sim_backend.models.variants import (
    AxisPerturbation,
    FastPoleModel,
    FastPoles,
    LtiPerturbation,
    PlantVariant,
    perturb_params,
    sample_sign_combinations,
    sign_combinations,
)
from sim_backend.shipped import shipped_file

ROOT = Path(__file__).resolve().parents[2]
PARAMS_FILE = shipped_file("models", "paper_fig6")


@pytest.fixture(scope="module")
def params() -> SimplifiedParams:
    p = load_simplified_params(PARAMS_FILE)
    # Noise-free so the step responses can be compared with the transfer function exactly.
    return dataclasses.replace(p, noise=dataclasses.replace(p.noise, speed_std_mps=0.0))


# --- perturbations ------------------------------------------------------------------------------


def test_sign_combinations_cover_every_present_parameter(params: SimplifiedParams) -> None:
    combos = sign_combinations(params, 0.05)
    # x has no zero (Fig. 6 "-"): 3 parameters on x, 4 on y.
    assert len(combos) == 2**7
    assert len(set(combos)) == len(combos)
    for c in combos:
        assert c.x.wz_radps == 0.0
        for axis, names in ((c.x, ("K", "xi", "wn_radps")), (c.y, ("K", "xi", "wn_radps", "wz_radps"))):
            assert all(abs(getattr(axis, n)) == pytest.approx(0.05) for n in names)
    assert all(getattr(combos[0].y, n) < 0 for n in ("K", "xi", "wn_radps", "wz_radps"))
    assert all(getattr(combos[-1].x, n) > 0 for n in ("K", "xi", "wn_radps"))


def test_sample_is_seeded_distinct_and_keeps_the_extremes(params: SimplifiedParams) -> None:
    every = sign_combinations(params)
    a = sample_sign_combinations(params, 10, seed=7)
    assert a == sample_sign_combinations(params, 10, seed=7)
    assert a != sample_sign_combinations(params, 10, seed=8)
    assert len(set(a)) == 10
    assert a[0] == every[0] and a[1] == every[-1]
    assert sample_sign_combinations(params, 500, seed=1) == every
    with pytest.raises(ValueError, match="count"):
        sample_sign_combinations(params, 0, seed=1)


def test_perturb_params_scales_and_keeps_an_absent_zero(params: SimplifiedParams) -> None:
    change = LtiPerturbation(
        x=AxisPerturbation(K=0.05, xi=-0.05, wn_radps=0.05, wz_radps=0.05),
        y=AxisPerturbation(K=-0.05, wz_radps=0.05),
    )
    p = perturb_params(params, change)
    gain_x, gain_y = p.x.K, p.y.K
    assert gain_x == pytest.approx(params.x.K * 1.05)
    assert p.x.xi == pytest.approx(params.x.xi * 0.95)
    assert p.x.wn_radps == pytest.approx(params.x.wn_radps * 1.05)
    assert p.x.wz_radps is None
    assert gain_y == pytest.approx(params.y.K * 0.95)
    assert params.y.wz_radps is not None
    assert p.y.wz_radps == pytest.approx(params.y.wz_radps * 1.05)
    assert p.y.xi == params.y.xi
    assert p.x.map_speed_mps == params.x.map_speed_mps  # the static map is not part of the LTI block
    assert perturb_params(params, LtiPerturbation()) is params
    with pytest.raises(ValueError, match="K"):
        AxisPerturbation(K=-1.0)


def test_fast_poles_validate() -> None:
    with pytest.raises(ValueError, match="ratio"):
        FastPoles(ratio=1.0)
    with pytest.raises(ValueError, match="zeta"):
        FastPoles(zeta=1.0)


# --- the fast-pole plant ------------------------------------------------------------------------


def _step(model: SimplifiedModel, pitch: float, roll: float, seconds: float, dt: float = 0.005) -> np.ndarray:
    model.reset(z_m=1.0)  # airborne, at rest
    vin = VehicleInput(pitch=pitch, roll=roll, gaz=0.0)
    out = []
    for _ in range(round(seconds / dt)):
        model.step(dt, vin)
        s = model.truth()
        out.append((s.t, s.vx_mps, s.vy_mps, s.x_m, s.y_m))
    return np.array(out)


def _fast_pole_tf(k: float, xi: float, wn: float, wz: float | None, ratio: float, zeta: float) -> Any:
    num = np.array([k * wn * wn / wz, k * wn * wn]) if wz else np.array([k * wn * wn])
    den = np.array([1.0, 2 * xi * wn, wn * wn])
    wf = ratio * wn
    return scipy.signal.lti(np.polymul(num, [wf * wf]), np.polymul(den, [1.0, 2 * zeta * wf, wf * wf]))


@pytest.mark.parametrize("poles", [FastPoles(5.0, 0.3), FastPoles(10.0, 0.5)])
def test_fast_pole_plant_matches_its_transfer_function(params: SimplifiedParams, poles: FastPoles) -> None:
    pitch, roll = -0.2, 0.3
    resp = _step(FastPoleModel(params, seed=1, poles=poles), pitch, roll, 12.0)
    t = resp[:, 0]
    for col, axis, cmd in ((1, params.x, pitch), (2, params.y, roll)):
        sys = _fast_pole_tf(axis.K, axis.xi, axis.wn_radps, axis.wz_radps, poles.ratio, poles.zeta)
        u = np.full(t.size + 1, axis.static_speed(cmd))
        _, y, _ = scipy.signal.lsim(sys, u, np.concatenate(([0.0], t)))
        assert np.max(np.abs(resp[:, col] - y[1:])) < 2e-3


def test_fast_pole_plant_keeps_the_dc_gain_and_adds_lag(params: SimplifiedParams) -> None:
    nominal = _step(SimplifiedModel(params, seed=1), -0.2, 0.3, 20.0)
    fast = _step(FastPoleModel(params, seed=1, poles=FastPoles(5.0, 0.3)), -0.2, 0.3, 20.0)
    steady_x = params.x.K * params.x.static_speed(-0.2)
    steady_y = params.y.K * params.y.static_speed(0.3)
    assert fast[-1, 1] == pytest.approx(steady_x, rel=1e-3)
    assert fast[-1, 2] == pytest.approx(steady_y, rel=2e-3)
    assert nominal[-1, 1] == pytest.approx(fast[-1, 1], rel=1e-3)
    # An extra low-pass block: the speed rises later at first.
    early = np.searchsorted(fast[:, 0], 0.3)
    assert 0 < fast[early, 1] < nominal[early, 1]
    # Position is the integral of the speed, whichever block produced it.
    dt = 0.005
    assert fast[-1, 3] == pytest.approx(np.sum(fast[:, 1]) * dt, rel=5e-3)


def test_fast_pole_model_lands_and_resets(params: SimplifiedParams) -> None:
    model = FastPoleModel(params, seed=3)
    _step(model, -0.3, 0.0, 3.0)
    assert model.truth().vx_mps > 0.5
    model.reset()
    s = model.truth()
    assert (s.vx_mps, s.vy_mps, s.x_m) == (0.0, 0.0, 0.0)
    assert model.landed


def test_plant_variant_is_a_picklable_model_factory() -> None:
    variant = PlantVariant(
        perturbation=LtiPerturbation(x=AxisPerturbation(K=0.05)), fast_poles=FastPoles(6.0, 0.4)
    )
    clone = pickle.loads(pickle.dumps(variant))
    assert clone == variant
    model = clone(EmulatorConfig(model="simplified", seed=4, initial_battery_percent=50.0), VehicleLimits())
    assert isinstance(model, FastPoleModel)
    gain = model.params.x.K
    assert gain == pytest.approx(0.979 * 1.05)
    assert model.battery_percent == 50.0
    plain = PlantVariant()(EmulatorConfig(model="simplified"), VehicleLimits())
    assert type(plain) is SimplifiedModel
    assert "K+" in variant.label() and "wf=6wn" in variant.label()


# --- cases and seeds ----------------------------------------------------------------------------


def test_table2_cases_are_the_paper_rows() -> None:
    cases = table2_cases()
    assert [c.case for c in cases] == [row[0] for row in TABLE2_ROWS]
    # Every row compares with a row of the paper's Table 2, and every paper row is there.
    assert {c.paper_row for c in cases} == set(PAPER_TABLE2)
    assert [c.model for c in cases] == ["simplified"] * 4 + ["physical"]
    assert all(c.mocap_noise_std_m > 0 and c.link_delay_s > 0 for c in cases)
    spec = cases[0]
    assert pickle.loads(pickle.dumps(spec)) == spec
    opts = spec.sim_options(5)
    assert opts.seed == 5 and opts.at_faults.delay_s == spec.link_delay_s
    assert opts.navdata_faults.delay_s == spec.link_delay_s


def test_robustness_cases_cover_section_4_2_and_the_real_drone() -> None:
    full = robustness_cases(profiles=("high_speed", "high_precision"), combinations=4, seed=1)
    names = [c.case for c in full]
    assert len(set(names)) == len(names)
    per_profile = 4 + 2 + 1 + 3  # combinations, fast poles x2, physical, delay/wind/loss
    assert len(full) == 2 * per_profile
    kinds = {c.case.split(": ", 1)[1].split(" ")[0] for c in full}
    assert {"LTI", "fast", "physical", "Wi-Fi", "wind", "navdata"} <= kinds
    assert any(c.navdata_loss == pytest.approx(0.10) for c in full)
    assert max(c.link_delay_s + c.link_jitter_s for c in full) == pytest.approx(0.10)
    assert all(c.plant is None or c.model == "simplified" for c in full)
    quick = robustness_cases(profiles=("high_speed", "high_precision"), quick=True)
    assert {c.controller for c in quick} == {"high_speed"}
    assert len(quick) < per_profile


def test_episode_seeds_are_deterministic_and_distinct() -> None:
    a = episode_seeds(2012, 5)
    assert a == episode_seeds(2012, 5)
    assert len(set(a)) == 5
    assert a[:3] == episode_seeds(2012, 3)
    assert a != episode_seeds(2013, 5)
    with pytest.raises(ValueError):
        episode_seeds(1, 0)


def test_episode_spec_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="navdata_loss"):
        EpisodeSpec(case="x", navdata_loss=1.0)
    with pytest.raises(ValueError, match="link_delay_s"):
        EpisodeSpec(case="x", link_delay_s=-0.01)


def test_resolve_profile_refuses_an_unknown_name() -> None:
    with pytest.raises(UserError, match="shipped"):
        resolve_profile("no_such_profile_h11")
    profile, source = resolve_profile("high_speed")
    assert source == "high_speed" and profile.name == "high_speed"
    with pytest.raises(UserError, match="no such file"):
        resolve_profile("/nonexistent/profile.yaml")


# --- indices, stability, statistics ---------------------------------------------------------------


def test_recording_indices_reproduce_the_kit_quirk_on_vertical_segments() -> None:
    route = [(2.0, 0.0), (2.0, 3.0)]
    samples = [
        (0.0, 0.5, 0.1, 0),
        (0.1, 1.5, -0.1, 0),
        (0.2, 1.9, 1.0, 1),
        (0.3, 2.2, 2.0, 1),
        (0.4, 1.8, 2.9, 1),
    ]
    acc = _RecordingIndices(route, (0.0, 0.0), keep=True)
    for t, x, y, k in samples:
        acc.add(t, x, y, k)
    cols = list(zip(*samples, strict=True))
    true = route_indices(*cols, route=route)  # type: ignore[arg-type]
    kit = route_indices(*cols, route=route, quirk=True)  # type: ignore[arg-type]
    assert acc.d_mean_m == pytest.approx(true.d_mean_m)
    assert acc.quirk.d_mean_m == pytest.approx(kit.d_mean_m)
    # On x = 2 the kit's distance is x - 2 (signed): -0.1, +0.2, -0.2 lower the mean.
    assert acc.quirk.d_mean_m < acc.d_mean_m
    assert [r[3] for r in acc.rows][2:] == pytest.approx([0.1, 0.2, 0.2])
    # The twin is fed in the same pass (issue 17): exactly what a quirk accumulator of its own gives.
    own = RouteIndexAccumulator(route, quirk=True)
    for t, x, y, k in samples:
        own.add(t, x, y, k)
    got, want = acc.quirk, own
    assert (got.d_mean_m, got.d_max_m, got.route_time_s, got.samples) == (
        want.d_mean_m,
        want.d_max_m,
        want.route_time_s,
        want.samples,
    )
    assert got.result() == want.result()


def _result(**kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = {
        "case": "high_speed",
        "group": "table2",
        "seed": 1,
        "controller": "high_speed",
        "profile_source": "groundstation/configs/controllers/high_speed.yaml",
        "plant": "simplified",
        "completed": True,
        "waypoints_reached": 6,
        "waypoints_total": 6,
        "failsafe": None,
        "indices": {
            "d_mean_m": 0.02,
            "d_max_m": 0.09,
            "route_time_s": 34.0,
            "v_mean_mps": 56.92 / 34.0,
            "gpp": 0.8,
            "zones": ["HD", "HD", "HD"],
        },
    }
    base.update(kw)
    base["indices_quirk"] = base["indices"]
    base["stability"] = dataclasses.asdict(classify_stability(base))
    return base


def test_stability_classification() -> None:
    assert classify_stability(_result()).stable
    failsafe = classify_stability(_result(failsafe={"action": "LAND", "reasons": ["geofence"]}))
    assert not failsafe.stable and "failsafe LAND (geofence)" in failsafe.reasons
    stuck = classify_stability(_result(failsafe={"action": "ABORT", "reasons": ["mission: mission timeout"]}))
    assert "failsafe ABORT (mission timeout)" in stuck.reasons
    partial = classify_stability(_result(completed=False, waypoints_reached=3))
    assert not partial.stable and "3 of 6 waypoints reached" in partial.reasons
    wild = _result(indices={"d_mean_m": 0.3, "d_max_m": D_MAX_BOUND_M + 0.01})
    assert classify_stability(wild).reasons == (f"d_max {D_MAX_BOUND_M + 0.01:.3f} m > {D_MAX_BOUND_M:g} m",)
    assert not classify_stability(_result(indices=None)).stable
    assert not classify_stability(_result(indices={"d_max_m": math.nan})).stable


def test_spread_and_aggregate() -> None:
    assert spread([None, math.nan]) is None
    s = spread([1.0, 3.0, None, 2.0])
    assert s is not None and (s.mean, s.min, s.max, s.n) == (2.0, 1.0, 3.0, 3)
    runs = [
        _result(seed=1),
        _result(seed=2, indices={**_result()["indices"], "d_max_m": 0.12, "zones": ["HD", "D", "HD"]}),
        _result(seed=3, completed=False, waypoints_reached=5, indices={"d_mean_m": 0.5, "d_max_m": 2.0}),
    ]
    row = aggregate(runs)
    assert row["runs"] == 3 and row["completed"] == 2 and row["stable"] == 2
    assert row["seeds"] == [1, 2, 3]
    assert row["d_max_m"]["max"] == 2.0 and row["d_max_m"]["n"] == 3
    assert row["route_time_s"]["n"] == 2  # an unfinished run has no route time
    assert row["zones"] == ["HD", "HD", "HD"]
    assert "mission not completed" in row["reasons"]
    with pytest.raises(ValueError):
        aggregate([])


def test_table_formatting_puts_the_paper_beside_the_runs() -> None:
    rows = [aggregate([_result(seed=1), _result(seed=2)])]
    text = format_table2_markdown(rows, bound_s=31.3)
    lines = text.strip().splitlines()
    assert lines[0].startswith("| row |") and set(lines[1]) <= {"|", "-"}
    assert "0.037 / 0.226 / 1.80" in text  # the paper's high-speed row
    assert f"{COMPETITION_RESULT[0]:.3f}" in text and "competition result" in text
    assert f"{34.0 / 31.3:.2f}" in text  # route time over the bound
    assert "| met |" in text
    assert all(line.count("|") == lines[0].count("|") for line in lines)
    # A row that names its own plant's bound is stated against it, not against the table's.
    own = {**rows[0], "bound_plant": {"plant": "physical", "time_s": 25.0}}
    assert f"| {34.0 / 25.0:.2f} |" in format_table2_markdown([own], bound_s=31.3)
    assert "T/Tmin 1.36 vs 1.3" in format_table2_markdown([own], bound_s=31.3)
    # The physical row is judged on the tuned rows' targets (one profile serves both plants).
    wide = aggregate([_result(plant="physical", indices={**_result()["indices"], "d_max_m": 0.116})])
    assert "missed: d_max 0.116 vs 0.1" in format_table2_markdown([wide], 31.3)
    slow = aggregate([_result(indices={**_result()["indices"], "d_max_m": 0.2})])
    assert "missed: d_max 0.200 vs 0.1" in format_table2_markdown([slow], 31.3)
    robust = format_robustness_markdown(
        [
            aggregate([_result(case="p: wind")]),
            aggregate([_result(case="p: poles", failsafe={"action": "LAND"})]),
        ]
    )
    assert "| p: wind | simplified | yes (1/1)" in robust
    assert "| p: poles | simplified | NO (0/1)" in robust and "failsafe LAND" in robust


def test_fsm_spans() -> None:
    spans = fsm_spans([0.0, 1.0, 2.0, 3.0, 4.0], ["STRAIGHT", "STRAIGHT", "TURN", "TURN", "STRAIGHT"])
    assert spans == [(0.0, 2.0, "STRAIGHT"), (2.0, 4.0, "TURN"), (4.0, 4.0, "STRAIGHT")]
    assert fsm_spans([], []) == []


def test_design_model_comes_from_the_case_then_the_profile_then_the_mission() -> None:
    mission = load_mission(DEFAULT_MISSION)
    plain = ControllerProfile(name="p")
    named = ControllerProfile(name="q", design_model=FIG6_MODEL)
    assert design_model_path(EpisodeSpec(case="x"), plain, mission) == mission.design_model_path()
    assert design_model_path(EpisodeSpec(case="x"), named, mission) == shipped_file("models", FIG6_MODEL)
    case = EpisodeSpec(case="x", design_model="cea2013")
    assert design_model_path(case, named, mission).name == "cea2013.yaml"
    # The nominal simplified plant is the design model; a physical one the emulator's default.
    design = shipped_file("models", FIG6_MODEL)
    assert plant_path(EpisodeSpec(case="x"), design) == design
    assert plant_path(EpisodeSpec(case="x", model="physical"), design) is None
    other = EpisodeSpec(case="x", model_file="cea2013")
    assert plant_path(other, design) == shipped_file("models", "cea2013")
    assert EpisodeSpec(case="x").sim_options(1, design).model_file == design


def test_table2_profiles_exist_and_the_fig6_rows_name_their_model() -> None:
    mission = load_mission(DEFAULT_MISSION)
    assert mission.design_model_path().name == "cea2013.yaml"
    for row, profile_name, _model, _paper in TABLE2_ROWS:
        profile, source = resolve_profile(profile_name)
        assert source != "defaults", row
        if "Fig. 6" in row:
            assert profile.design_model == FIG6_MODEL


def test_robustness_plants_are_variants_of_the_profiles_design_model() -> None:
    cases = robustness_cases(profiles=("high_speed", "high_speed_fig6"), combinations=2, seed=1)
    files: dict[str, set[str]] = {}
    for c in cases:
        if c.plant is not None and c.plant.params_file is not None:
            files.setdefault(c.controller, set()).add(Path(c.plant.params_file).name)
    assert files["high_speed"] == {"cea2013.yaml"}
    assert files["high_speed_fig6"] == {"paper_fig6.yaml"}
