"""Identification on synthetic data with known parameters, the text parser, the flight-log reader
and the step-experiment mission schema."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.errors import UserError
from groundstation.flightlog import FlightLogWriter
from groundstation.identify import (
    FlightRecord,
    IdentificationOptions,
    identification_indices,
    identify,
    interpolant_knots,
    load_step_experiment,
    parse_cea_text,
    read_flight_log_record,
    steady_state_pairs,
)
from sim_backend.configfile import ConfigFileError
from sim_backend.models.simplified import (
    AxisParams,
    SimplifiedParams,
    load_simplified_params,
    simulate_open_loop,
)
from sim_backend.shipped import resolve_config, shipped_file

ROOT = Path(__file__).resolve().parents[2]
MISSION = shipped_file("missions", "identification_steps")

LEVELS = (0.1, 0.2, 0.3, 0.5, 0.8)
STEP_S = 8.0  # steps and pauses; long enough for the overdamped y axis to settle within 0.5 %
TRUE = SimplifiedParams(
    source="synthetic",
    # x: saturating map with vx ~ -f(pitch), no zero
    x=AxisParams(
        (-1.0, -0.5, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.5, 1.0),
        (3.2, 3.0, 2.4, 1.7, 0.8, 0.0, -0.8, -1.7, -2.4, -3.0, -3.2),
        K=0.98,
        xi=0.72,
        wn_radps=1.8,
        wz_radps=None,
    ),
    # y: vy ~ +g(roll), with a zero
    y=AxisParams(
        (-1.0, -0.5, -0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3, 0.5, 1.0),
        (-2.1, -1.9, -1.6, -1.2, -0.55, 0.0, 0.55, 1.2, 1.6, 1.9, 2.1),
        K=1.0,
        xi=0.85,
        wn_radps=1.5,
        wz_radps=2.5,
    ),
)


def _step_sequence(dt: float = 0.06) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """CEA-like: STEP_S steps, STEP_S pauses, each level + then -, pitch first then roll."""
    n_step = round(STEP_S / dt)
    pitch: list[float] = [0.0] * n_step
    roll: list[float] = [0.0] * n_step
    for axis in ("pitch", "roll"):
        for level in LEVELS:
            for sign in (1.0, -1.0):
                on = [sign * level] * n_step
                off = [0.0] * n_step
                if axis == "pitch":
                    pitch += on + off
                    roll += [0.0] * (2 * n_step)
                else:
                    roll += on + off
                    pitch += [0.0] * (2 * n_step)
    t = dt * np.arange(len(pitch))
    return t, np.array(pitch), np.array(roll)


def _synthetic_record(noise_std_mps: float = 0.01, seed: int = 1) -> FlightRecord:
    # 0.01 m/s white speed noise per 0.06 s sample: the CEA steady windows show 0.009-0.03 m/s.
    t, pitch, roll = _step_sequence()
    vx, vy, x, y = simulate_open_loop(TRUE, t, pitch, roll)
    rng = np.random.default_rng(seed)
    return FlightRecord(
        t_s=t,
        x_m=x + 0.01 * rng.standard_normal(t.size),
        vx_mps=vx + noise_std_mps * rng.standard_normal(t.size),
        y_m=y + 0.01 * rng.standard_normal(t.size),
        vy_mps=vy + noise_std_mps * rng.standard_normal(t.size),
        pitch=pitch,
        roll=roll,
        source="synthetic",
    )


@pytest.fixture(scope="module")
def synthetic_result():  # type: ignore[no-untyped-def]
    record = _synthetic_record()
    return record, identify(record, IdentificationOptions(refine=False))


def _close(a: float, b: float, rel: float = 0.05) -> bool:
    return abs(a - b) <= rel * abs(b)


def test_recovers_lti_parameters_within_5_percent(synthetic_result) -> None:  # type: ignore[no-untyped-def]
    _, result = synthetic_result
    for got, true in ((result.paper_method.x, TRUE.x), (result.paper_method.y, TRUE.y)):
        # K is only identifiable with the map's scale (the map holds the steady gain), so K -> ~1;
        # the true K are within 2 % of 1, and K * map (the steady speed) is checked below.
        assert _close(got.K, true.K), (got.K, true.K)
        assert _close(got.xi, true.xi), (got.xi, true.xi)
        assert _close(got.wn_radps, true.wn_radps), (got.wn_radps, true.wn_radps)
    assert result.paper_method.x.wz_radps is None  # no spurious zero where there is none
    assert result.paper_method.y.wz_radps is not None
    assert _close(result.paper_method.y.wz_radps, 2.5)


def test_recovers_map_knots_within_5_percent(synthetic_result) -> None:  # type: ignore[no-untyped-def]
    _, result = synthetic_result
    for got, true in ((result.paper_method.x, TRUE.x), (result.paper_method.y, TRUE.y)):
        levels = sorted({*LEVELS, *(-v for v in LEVELS)})
        assert set(levels) <= set(got.map_command)
        for u in levels:
            knot = got.map_speed_mps[got.map_command.index(u)]
            assert _close(knot, true.static_speed(u)), (u, knot, true.static_speed(u))
            # The steady speed (the identifiable product) within 3 %.
            assert _close(got.K * knot, true.K * true.static_speed(u), 0.03)


def test_synthetic_open_loop_indices_are_small(synthetic_result) -> None:  # type: ignore[no-untyped-def]
    record, result = synthetic_result
    ind = identification_indices(result.paper_method, record)
    true_ind = identification_indices(TRUE, record)
    assert true_ind.dx_mean_m < 0.02 and true_ind.dy_mean_m < 0.02  # only the position noise
    assert ind.dx_mean_m < 0.5 and ind.dy_mean_m < 0.5
    # The decoupling check sees no cross speed, the sine regressor saturates near the top speed.
    assert result.x.decoupling.decoupled and result.y.decoupling.decoupled
    assert abs(result.x.sine.amplitude_pos_mps) == pytest.approx(0.98 * 3.1, rel=0.1)
    assert result.x.sine.amplitude_pos_mps < 0.0 < result.y.sine.amplitude_pos_mps


def test_refinement_does_not_worsen_the_position_fit() -> None:
    record = _synthetic_record(seed=2)
    # Start the refinement from a deliberately biased model: it must pull the positions back.
    result = identify(record, IdentificationOptions(refine=True, refine_monotone=True, refine_max_nfev=8))
    assert result.train["refined_monotone"].gpp <= result.train["paper_method"].gpp + 1e-9
    assert result.shipped_name in {"paper_method", "refined_monotone"}


def test_steady_state_pairs_skip_short_and_coupled_runs() -> None:
    t = 0.06 * np.arange(300)
    pitch = np.where((t >= 4.5) & (t < 10.5), 0.2, 0.0)
    pitch = np.where((t >= 12.0) & (t < 14.0), -0.2, pitch)  # 2 s: too short
    roll = np.where(t >= 15.0, 0.1, 0.0)
    record = FlightRecord(t, t * 0, t * 0 + 0.5, t * 0, t * 0, pitch, roll)
    pairs = steady_state_pairs(record, "x")
    assert [p.command for p in pairs] == [0.0, 0.2]  # the leading hover and the 6 s step
    assert pairs[1].duration_s == pytest.approx(6.0)
    commands, speeds = interpolant_knots(
        [*pairs, dataclasses.replace(pairs[1], command=-0.2, speed_mps=-0.5)]
    )
    assert commands == (-0.2, 0.0, 0.2) and speeds[1] == 0.0  # zero at rest, not the hover bias


# --- the text parser ------------------------------------------------------------------------------

GOOD = "0.0 0 0 0 0 0 0\n0.06 0.1 0.2 0.3 0.4 0.5 -0.5\n\n0.12 0 0 0 0 0 0\n"


def test_parser_reads_good_text() -> None:
    record = parse_cea_text(GOOD, "good.txt")
    assert len(record) == 3
    assert record.roll[1] == -0.5 and record.vy_mps[1] == 0.4
    assert record.sample_time_s == pytest.approx(0.06)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("0 0 0 0 0 0 0\n0.06 0 0 0 0 0\n", "line 2: got 6 columns, expected 7"),
        ("0 0 0 0 0 0 0\n0.06 0 0 abc 0 0 0\n", "line 2: column 4 (y) is 'abc', expected a number"),
        ("0 0 0 0 0 0 0\n\n0.06 0 0 0 0 0 0\n0.06 0 0 0 0 0 0\n", "line 4: time 0.06 s is not after"),
        ("0 0 0 0 0 0 0\n0.06 0 0 0 0 1.5 0\n", "line 2: column 6 (RefPitch) is 1.5"),
        ("0 0 0 0 0 0 nan\n0.06 0 0 0 0 0 0\n", "line 1: column 7 (RefRoll) is nan"),
        ("0 0 0 0 0 0 0\n", "1 data lines, expected at least 2"),
    ],
)
def test_parser_errors_name_the_line(text: str, needle: str) -> None:
    with pytest.raises(UserError) as info:
        parse_cea_text(text, "bad.txt")
    message = str(info.value)
    assert message.startswith("bad.txt: ")
    assert needle in message
    assert "\n" not in message


# --- the flight-log reader ------------------------------------------------------------------------


def test_flight_log_reader_resamples_and_rotates(tmp_path: Path) -> None:
    path = tmp_path / "flight.mcap"
    yaw = 0.5  # the drone faces 0.5 rad in the mocap frame; positions come back in its frame
    qz, qw = np.sin(yaw / 2), np.cos(yaw / 2)
    with FlightLogWriter(path) as log:
        for k in range(400):
            now = 0.005 * k
            along = 1.0 * now  # 1 m/s along the nose
            log.log(
                "/mocap",
                now,
                {
                    "x_m": along * np.cos(yaw),
                    "y_m": along * np.sin(yaw),
                    "z_m": 1.0,
                    "qx": 0.0,
                    "qy": 0.0,
                    "qz": qz,
                    "qw": qw,
                    "valid": True,
                    "t_rx": now,
                },
            )
            if k % 5 == 0:
                log.log("/navdata", now, {"vx_mps": 1.0, "vy_mps": 0.0, "psi_rad": 0.0})
            if k % 6 == 0 and k < 300:
                log.log("/commands", now, {"pitch": -0.1, "roll": 0.0, "gaz": 0.0, "yaw": 0.0, "flag": 1})
            if k == 300:
                log.log("/commands", now, {"pitch": 0.3, "roll": 0.2, "gaz": 0.0, "yaw": 0.0, "flag": 0})
    record = read_flight_log_record(path, sample_time_s=0.06)
    assert record.sample_time_s == pytest.approx(0.06)
    assert np.allclose(np.diff(record.x_m), 0.06, atol=1e-9)  # along the nose
    assert np.allclose(record.y_m, 0.0, atol=1e-9)
    assert np.allclose(record.vx_mps, 1.0)
    hover_from = record.t_s >= 1.5 - record.t_s[0] - 1e-9
    assert np.all(record.pitch[~hover_from] == -0.1)
    assert np.all(record.pitch[hover_from] == 0.0)  # flag 0 (hover) counts as a zero command


def test_flight_log_reader_rejects_non_logs(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_text("not a log\n")
    with pytest.raises(UserError):
        read_flight_log_record(path)


# --- the step-experiment mission ------------------------------------------------------------------


def test_shipped_step_experiment_validates_and_fits_its_room() -> None:
    exp = load_step_experiment(MISSION)
    assert exp.kind == "step_experiment"
    t, pitch, roll, hover = exp.schedule()
    dt = exp.sample_period_s
    assert t.size == sum(round(s.duration_s / dt) + round(s.pause_s / dt) for s in exp.steps)
    assert set(np.unique(pitch)) >= {0.1, -0.1, 0.3}
    assert not np.any((pitch != 0.0) & (roll != 0.0))  # pure steps only
    assert hover.any() and not hover[pitch != 0.0].any()
    design = load_simplified_params(resolve_config("models", exp.design_model))
    exp.check_room(design)  # raises if the predicted path leaves the room
    p, r, h = exp.command_at(0.5)
    assert (p, r, h) == (exp.steps[0].pitch, exp.steps[0].roll, False)
    assert exp.command_at(-1.0) == (0.0, 0.0, True)
    assert exp.command_at(exp.duration_s) == (0.0, 0.0, True)
    # The schedule, flown on the design model, identifies a model (the whole chain works).
    vx, vy, x, y = simulate_open_loop(design, t, pitch, roll)
    record = FlightRecord(t, x, vx, y, vy, pitch, roll)
    result = identify(record, IdentificationOptions(refine=False))
    assert _close(result.paper_method.x.wn_radps, design.x.wn_radps, 0.1)


@pytest.mark.parametrize(
    ("patch", "key"),
    [
        ("steps: [{pitch: 1.2}]", "pitch"),
        ("steps: [{pitch: 0.8, roll: 0.8, duration_s: 5}]", "roll"),
        ("steps: [{pitch: 0.1, duration_s: 2}, {pitch: 0.2}, {roll: 0.1}, {roll: 0.2}]", "min_step_s"),
        ("steps: [{pitch: 0.1}, {pitch: 0.2}, {roll: 0.1}]", "distinct pure roll"),
        ("steps: [{pitch: 0.1, pause: brake}]", "pause"),
        ("bogus: 1", "unknown key"),
    ],
)
def test_step_experiment_errors(tmp_path: Path, patch: str, key: str) -> None:
    path = tmp_path / "exp.yaml"
    path.write_text(f"version: 1\nkind: step_experiment\nname: t\n{patch}\n")
    if "steps" not in patch:
        path.write_text(path.read_text() + "steps: [{pitch: 0.1}, {pitch: 0.2}, {roll: 0.1}, {roll: 0.2}]\n")
    with pytest.raises(ConfigFileError) as info:
        load_step_experiment(path)
    assert key in str(info.value)


def test_room_check_catches_a_too_small_room(tmp_path: Path) -> None:
    exp = load_step_experiment(MISSION)
    small = dataclasses.replace(exp, room=dataclasses.replace(exp.room, x_min_m=-2.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="room"):
        small.check_room(load_simplified_params(resolve_config("models", exp.design_model)))


# --- cross-validation (groundstation.identify_cv) --------------------------------------------------


def test_blocked_folds_are_contiguous_disjoint_and_cover_the_record() -> None:
    from groundstation.identify_cv import blocked_folds

    n = 1003
    folds = blocked_folds(n, 5)
    names = [f.name for f in folds]
    assert names[:3] == ["first_70->last_30", "first_half->second_half", "second_half->first_half"]
    assert len(folds) == 8 and len(blocked_folds(n, 5, quick=True)) == 3
    for fold in folds:
        covered = np.zeros(n, dtype=int)
        for a, b in (*fold.fit, *fold.test):
            assert 0 <= a < b <= n
            covered[a:b] += 1
        assert np.all(covered == 1), fold.name  # every sample fitted or held out, never both
        assert len(fold.test) == 1  # one contiguous held-out part
    assert folds[0].fit == ((0, 702),) and folds[0].test == ((702, n),)
    with pytest.raises(UserError):
        blocked_folds(50)


def test_segment_indices_match_the_kit_scoring_from_the_start() -> None:
    from groundstation.identify_cv import segment_indices

    record = _synthetic_record(seed=3)
    full = identification_indices(TRUE, record)
    ours = segment_indices(TRUE, record, 0, len(record))
    assert ours.dx_mean_m == pytest.approx(full.dx_mean_m, rel=1e-12)
    assert ours.gpp == pytest.approx(full.gpp, rel=1e-12)
    # Mid-record: the same as the kit's held-out scoring (measured position and speed there).
    mid = len(record) // 3
    assert segment_indices(TRUE, record, mid, len(record)).dy_max_m == pytest.approx(
        identification_indices(TRUE, record, mid, len(record)).dy_max_m, rel=1e-12
    )


def test_linear_design_reproduces_the_simulator() -> None:
    """The map fit's linear model (position = affine + matrix @ knot speeds) is the simulator."""
    from groundstation.identify_cv import _design

    record = _synthetic_record(seed=4)
    a, b = 700, 1500  # starts mid-record, at the measured speed
    for axis, ax in (("x", TRUE.x), ("y", TRUE.y)):
        d = _design(record, axis, ax, ax.map_command, ((a, b),), 0)
        pos = d.pos @ np.array(ax.map_speed_mps)
        _, _, x, y = simulate_open_loop(
            TRUE,
            record.t_s[a:b],
            record.pitch[a:b],
            record.roll[a:b],
            vx0_mps=float(record.vx_mps[a]),
            vy0_mps=float(record.vy_mps[a]),
        )
        sim = x if axis == "x" else y
        meas = record.position(axis)[a:b] - record.position(axis)[a]
        # b_pos = measured - affine part, so measured - b_pos + pos is the simulated position.
        np.testing.assert_allclose(meas - d.b_pos + pos, sim, atol=1e-9)


def test_cross_validated_candidate_recovers_a_known_model_within_5_percent() -> None:
    """Parameter recovery through the CV pipeline: the odd constrained map on an emulated step
    experiment of a known (odd) plant gives back its steady speeds and dynamics within 5 %."""
    from groundstation.identify_cv import CvOptions, fit_on, spec_by_name

    record = _synthetic_record(seed=5)
    n = len(record)
    for name in ("odd[lam=3]", "odd_disturbance[lam=1]", "paper_method"):
        fitted, _ = fit_on(
            record, ((0, n),), spec_by_name(name), TRUE, TRUE, cv=CvOptions(max_delay_samples=0)
        )
        for got, true in ((fitted.params.x, TRUE.x), (fitted.params.y, TRUE.y)):
            assert _close(got.xi, true.xi) and _close(got.wn_radps, true.wn_radps), (name, got)
            for u in sorted({*LEVELS, *(-v for v in LEVELS)}):
                assert _close(got.K * got.static_speed(u), true.K * true.static_speed(u)), (name, u)


def test_step_two_identifies_an_input_delay() -> None:
    from groundstation.identify_cv import two_step_segments

    t, pitch, roll = _step_sequence()
    late = 3  # the plant sees every command 3 samples (0.18 s) late
    dp = np.concatenate((np.zeros(late), pitch[:-late]))
    dr = np.concatenate((np.zeros(late), roll[:-late]))
    vx, vy, x, y = simulate_open_loop(TRUE, t, dp, dr)
    rng = np.random.default_rng(6)
    record = FlightRecord(
        t, x, vx + 0.01 * rng.standard_normal(t.size), y, vy + 0.01 * rng.standard_normal(t.size), pitch, roll
    )
    ts = two_step_segments(record, ((0, len(record)),), IdentificationOptions(), max_delay=4)
    assert ts.delay_samples == late
    undelayed = _synthetic_record(seed=6)
    assert (
        two_step_segments(
            undelayed, ((0, len(undelayed)),), IdentificationOptions(), max_delay=4
        ).delay_samples
        == 0
    )


def test_drift_characterisation_finds_a_speed_bias_sinusoid() -> None:
    from groundstation.identify_cv import characterise_drift

    record = _synthetic_record(seed=7)
    period, amp = 78.0, 0.9
    w = 2.0 * np.pi / period
    # The logged speed misses a slowly varying part of the motion: x - integral(vx) is a sinusoid.
    biased = dataclasses.replace(record, x_m=record.x_m + amp * np.sin(w * record.t_s + 0.4))
    drift = characterise_drift(biased, "x")
    assert drift.period_s == pytest.approx(period, abs=1.0)
    assert drift.amplitude_m == pytest.approx(amp, rel=0.05)
    assert drift.explained > 0.9
    assert drift.speed_bias_amplitude_mps == pytest.approx(amp * w, rel=0.05)
    assert characterise_drift(record, "x").amplitude_m < 0.05  # none without it


def test_disturbance_model_keeps_the_map_from_following_the_drift() -> None:
    """With a 0.9 m sinusoidal disturbance on x, the map fitted with the disturbance model is
    closer to the true one than the same fit without it."""
    from groundstation.identify_cv import CvOptions, fit_on, spec_by_name

    record = _synthetic_record(seed=8)
    w = 2.0 * np.pi / 78.0
    disturbed = dataclasses.replace(record, x_m=record.x_m + 0.9 * np.sin(w * record.t_s + 1.0))
    n = len(record)
    errors = {}
    for name in ("odd[lam=0.3]", "odd_disturbance[lam=0.3]"):
        fitted, _ = fit_on(
            disturbed, ((0, n),), spec_by_name(name), TRUE, TRUE, cv=CvOptions(max_delay_samples=0)
        )
        got = fitted.params.x
        errors[name] = max(
            abs(got.K * got.static_speed(u) - TRUE.x.K * TRUE.x.static_speed(u))
            for u in (-0.5, -0.2, 0.1, 0.3)
        )
    assert errors["odd_disturbance[lam=0.3]"] < errors["odd[lam=0.3]"]
    assert errors["odd_disturbance[lam=0.3]"] < 0.05


@pytest.mark.timeout(600)
def test_quick_cross_validation_scores_every_candidate_on_every_fold() -> None:
    from groundstation.identify_cv import CvOptions, candidate_specs, cross_validate

    # A longer synthetic record (the step sequence twice) so that every fold has every level.
    t, pitch, roll = _step_sequence()
    pitch, roll = np.concatenate((pitch, pitch)), np.concatenate((roll, roll))
    t = 0.06 * np.arange(pitch.size)
    vx, vy, x, y = simulate_open_loop(TRUE, t, pitch, roll)
    rng = np.random.default_rng(9)
    record = FlightRecord(
        t, x, vx + 0.01 * rng.standard_normal(t.size), y, vy + 0.01 * rng.standard_normal(t.size), pitch, roll
    )
    result = cross_validate(record, TRUE, TRUE, cv=CvOptions(quick=True, max_delay_samples=1))
    assert [f.name for f in result.folds] == [
        "first_70->last_30",
        "first_half->second_half",
        "second_half->first_half",
    ]
    assert [s.spec.name for s in result.scores] == [s.name for s in candidate_specs(quick=True)]
    for sc in result.scores:
        assert len(sc.folds) == 3
        for f in sc.folds:
            assert math.isfinite(f.fit.gpp) and math.isfinite(f.test.gpp)
    assert result.winner.kind != "reference"
    winner = next(s for s in result.scores if s.spec.name == result.winner.name)
    # The reference here is the true plant: nothing fitted can beat it by much, and the winner is close.
    reference = next(s for s in result.scores if s.spec.name == "paper_fig6")
    assert winner.geo_mean_test_gpp < 10.0 * max(reference.geo_mean_test_gpp, 0.1)
