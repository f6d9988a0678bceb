"""The benchmark: the paper's Table 2 through the whole protocol stack, the robustness study of its
section 4.2 (and what a real drone adds), and the physical limit of the route time.

Every flight is an *episode*: ``run_episode(case, seed) -> dict``, a pure function of an
:class:`EpisodeSpec` and a seed (lockstep backend: simulated clock, datagrams in memory, no socket,
no global state), so a sweep runs on a process pool or a Dask cluster and gives the same numbers.

Indices (``shared/reference/cea-benchmark.md`` 1.3) are computed on the measured (mocap) position at
the mocap rate, with the true point-to-line distance; the kit's signed distance on vertical segments
(``x - x1``) is computed beside it (``indices_quirk``) and can be made the headline with
``quirk=True``. The route time is compared with the minimum route time of a double integrator with
the mission's box limits (:func:`groundstation.bounds.minimum_route_time`, reference 4.2).

Rows (:data:`TABLE2_ROWS`): the paper's two simplified-model profiles on the mission's design model
(``configs/models/cea2013.yaml``, identified from the organisers' flight data; the plant of a
simplified case is its design model unless the case names a ``model_file``), the same two on the
paper's own Fig. 6 model (profiles ``*_fig6`` that name it as their ``design_model``), and the
high-speed profile on the physical model. Robustness plants are variants of the profile's design model.

Stable (for the robustness study) means: the mission completed, every waypoint was reached, no
failsafe fired and ``d_max`` stayed within :data:`D_MAX_BOUND_M` (0.5 m, issue 11).
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import json
import math
import os
import statistics
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from groundstation import executors
from groundstation.backends import Backend, LockstepBackend, ModelName, SimOptions
from groundstation.backends_model import ModelBackend
from groundstation.bounds import (
    AxisLimits,
    RouteBound,
    minimum_route_time,
    physical_plant_limits,
    plant_limits,
)
from groundstation.control.controller import ControllerProfile
from groundstation.errors import UserError
from groundstation.filememo import load_memoised
from groundstation.flightlog import FlightLogWriter, read_flight_log
from groundstation.metrics import RouteIndexAccumulator, controller_preferences, gpp_detail
from groundstation.mission import Mission, load_mission, resolve_controller_path
from groundstation.runner import FlightRunner, RunnerOptions
from sim_backend.configfile import ConfigFileError, load_config
from sim_backend.faults import FaultConfig
from sim_backend.models.physical_variants import PhysicalVariant
from sim_backend.models.simplified import load_simplified_params
from sim_backend.models.variants import FastPoles, PlantVariant, sample_sign_combinations
from sim_backend.shipped import resolve_config, shipped_dir

DEFAULT_MISSION = "cea2012"

D_MAX_BOUND_M = 0.5
"""``d_max`` above this is unstable (issue 11: the kit's "undesirable" edge; 1 m, its last edge,
let runs at GPP in the thousands pass)."""

# Sensor noise and link timing of the Table 2 rows (and the base of every robustness case).
MOCAP_NOISE_STD_M = 0.002
"""2 mm: a motion-capture system's position noise (ground-station-practice: sub-millimetre to mm)."""
LINK_DELAY_S = 0.03
"""30 ms one way on AT and on navdata (60 ms round trip): the low end of the AR.Drone's Wi-Fi
delays (cea-benchmark.md 4.1: 60-260 ms round trip with video; no video here)."""
LINK_JITTER_S = 0.01
"""Up to 10 ms more, uniform, per datagram (so navdata can arrive out of order and be dropped)."""

# What the paper did not test and a real drone has.
WIFI_DELAY_S = 0.08
WIFI_JITTER_S = 0.02  # 80 + [0, 20] ms one way: delays up to 100 ms
WIND_MPS = (0.4, -0.3)  # a constant 0.5 m/s draught, oblique to both axes
NAVDATA_LOSS = 0.10

PAPER_TABLE2: Mapping[str, tuple[float, float, float]] = {
    "high_speed": (0.037, 0.226, 1.80),
    "high_precision": (0.016, 0.187, 1.33),
    "physical": (0.165, 0.701, 1.60),
}
"""seed-paper.md Table 2: d_mean (m), d_max (m), v_mean (m/s)."""
COMPETITION_RESULT: tuple[float, float, float] = (0.10, 0.62, 1.96)
"""The CEA 2012 competition result of the same controller (paper section 6)."""

TARGETS: Mapping[str, Mapping[str, float]] = {
    "simplified": {"d_mean_m": 0.03, "d_max_m": 0.10, "v_mean_mps": 1.5},
    # Issue 11: one profile per speed mode serves both plants, so the physical row is a tuned row
    # with the same targets (the looser 0.06 / 0.20 of a plant-specific profile no longer apply).
    "physical": {"d_mean_m": 0.03, "d_max_m": 0.10, "v_mean_mps": 1.5},
}
ROUTE_TIME_TARGET_RATIO = 1.3
"""Route time within 30 % of the lower bound with the plant's own identified limits (issue 11)."""

FIG6_MODEL = "paper_fig6"
"""The paper's own Fig. 6 model: the plant and design model of the Table 2 reproduction rows."""

TABLE2_ROWS: tuple[tuple[str, str, ModelName, str], ...] = (
    # The mission's design model (the shipped cea2013, identified from the organisers'
    # flight data) as design model and plant: the rows the issue-6 targets are checked on.
    ("high_speed", "high_speed", "simplified", "high_speed"),
    ("high_precision", "high_precision", "simplified", "high_precision"),
    # The paper's Table 2 on the paper's Fig. 6 model (profiles that name it as their design model).
    ("high_speed (Fig. 6 model)", "high_speed_fig6", "simplified", "high_speed"),
    ("high_precision (Fig. 6 model)", "high_precision_fig6", "simplified", "high_precision"),
    # The physical model flown with the speed mode's profile (issue 11: one profile per speed mode
    # serves both plants; the online identification finds the physical plant's gain and lag).
    ("physical", "high_speed", "physical", "physical"),
)
"""(row, controller profile, vehicle model, the :data:`PAPER_TABLE2` row it compares with)."""

Group = Literal["table2", "robustness"]


@dataclass(frozen=True)
class EpisodeSpec:
    """One flight to make: mission, controller profile, plant, sensor noise and link faults."""

    case: str
    group: Group = "table2"
    mission: str = str(DEFAULT_MISSION)
    controller: str = "high_precision"  # a profile name (configs/controllers/<name>.yaml) or a path
    model: ModelName = "simplified"
    plant: PlantVariant | PhysicalVariant | None = None  # replaces ``model`` with a perturbed plant
    # Model files (repo-relative or absolute). design_model None: the profile's, else the mission's.
    # model_file None: a simplified plant is the design model (as ``groundstation fly`` does), a
    # physical one the emulator's default drone.
    design_model: str | None = None
    model_file: str | None = None
    paper_row: str | None = None  # the PAPER_TABLE2 row this case compares with
    mocap_noise_std_m: float = MOCAP_NOISE_STD_M
    link_delay_s: float = LINK_DELAY_S
    link_jitter_s: float = LINK_JITTER_S
    navdata_loss: float = 0.0
    wind_mps: tuple[float, float] = (0.0, 0.0)
    # The evaluation set's real-room conditions (groundstation/evaluation.py).
    at_loss: float = 0.0
    gust_mps: float = 0.0
    navdata_noise_std_mps: float = 0.0
    mocap_latency_s: float = 0.0
    mocap_rate_hz: float = 100.0
    record_trace: bool = False
    description: str = ""
    # ~4x the bound: a run still flying then is stuck (and lands in the "undesirable" time zone).
    mission_timeout_s: float = 120.0
    # How the flight is simulated, not what is flown: the full protocol stack (lockstep) or the
    # same plant with the mocap wire skipped (model, docs/model_backend.md).
    backend: Literal["lockstep", "model"] = "lockstep"

    def __post_init__(self) -> None:
        if not self.case:
            raise ValueError("case: expected a non-empty name")
        for name in ("mocap_noise_std_m", "link_delay_s", "link_jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: got {value!r}, expected a number >= 0")
        if not 0.0 <= self.navdata_loss < 1.0:
            raise ValueError(f"navdata_loss: got {self.navdata_loss!r}, expected 0 <= loss < 1")

    @property
    def plant_label(self) -> str:
        if isinstance(self.plant, PhysicalVariant):
            return f"physical, {self.plant.label()}"
        if self.plant is not None:
            return f"simplified, {self.plant.label()}"
        return self.model

    def sim_options(self, seed: int, model_file: Path | None = None) -> SimOptions:
        at = FaultConfig(delay_s=self.link_delay_s, jitter_s=self.link_jitter_s, loss=self.at_loss)
        nav = FaultConfig(delay_s=self.link_delay_s, jitter_s=self.link_jitter_s, loss=self.navdata_loss)
        return SimOptions(
            model=self.model,
            model_file=model_file,
            seed=seed,
            mocap_noise_std_m=self.mocap_noise_std_m,
            at_faults=at,
            navdata_faults=nav,
            wind_mps=self.wind_mps,
            model_factory=self.plant,
            gust_mps=self.gust_mps,
            navdata_noise_std_mps=self.navdata_noise_std_mps,
            mocap_latency_s=self.mocap_latency_s,
            mocap_rate_hz=self.mocap_rate_hz,
        )

    @property
    def assumed_delay_s(self) -> tuple[float, float]:
        """(AT, navdata) delays the estimate is propagated over: the link's mean one-way delay."""
        d = self.link_delay_s + 0.5 * self.link_jitter_s
        return d, d


# --- profiles --------------------------------------------------------------------------------------


def resolve_profile(controller: str) -> tuple[ControllerProfile, str]:
    """The profile and where it came from: a shipped profile's name or a path; an unknown name is an
    error listing the shipped ones (never a silent fall-back to defaults)."""
    try:
        path = resolve_controller_path(controller)
    except ConfigFileError as exc:
        raise UserError(f"controller profile {controller!r}: {exc.detail}") from None
    if not path.exists():
        raise UserError(f"controller profile {controller!r}: no such file")
    profile = load_memoised(path, "controller", lambda: load_config(path, ControllerProfile))
    return profile, _rel(path)


def repo_path(name: str) -> Path:
    """A model file named in a profile or case: a shipped model's name, or a path."""
    return resolve_config("models", name)


def design_model_path(case: EpisodeSpec, profile: ControllerProfile, mission: Mission) -> Path:
    """The case's design model, else the profile's, else the mission's."""
    name = case.design_model or profile.design_model
    return repo_path(name) if name else mission.design_model_path()


def plant_path(case: EpisodeSpec, design: Path) -> Path | None:
    """The plant's parameter file: the case's, else (simplified) the design model itself."""
    if case.model_file:
        return repo_path(case.model_file)
    return design if case.model == "simplified" else None


# --- one episode ------------------------------------------------------------------------------------


class _RecordingIndices(RouteIndexAccumulator):
    """The runner's index accumulator, also computing the kit's quirk and keeping the samples."""

    def __init__(
        self,
        route: Sequence[tuple[float, float]],
        start: tuple[float, float],
        keep: bool,
        with_quirk: bool = True,
    ) -> None:
        super().__init__(route, start=start)
        self.quirk = RouteIndexAccumulator(route, quirk=True, start=start)
        self.with_quirk = with_quirk  # fed only where it is reported (issue 17: a quarter of the work)
        self.keep = keep
        self.rows: list[tuple[float, float, float, float, int]] = []

    def add(self, t: float, x: float, y: float, target_index: int) -> float:
        d = super().add(t, x, y, target_index)
        if self.with_quirk:
            # The quirk's distance on the line this sample was checked against: the signed x offset
            # on a vertical line, else the same distance (one pass instead of a second add).
            line = self.line()
            assert line is not None
            self.quirk.add_distance(t, x, y, x - line[0] if line[2] == 0.0 else d)
        if self.keep:
            self.rows.append((t, x, y, d, target_index))
        return d


def _indices_dict(acc: RouteIndexAccumulator, completed: bool) -> dict[str, Any] | None:
    if acc.samples == 0:
        return None
    d_mean, d_max, time_s = acc.d_mean_m, acc.d_max_m, acc.route_time_s
    out: dict[str, Any] = {"d_mean_m": d_mean, "d_max_m": d_max, "samples": acc.samples}
    if completed and time_s > 0.0:
        score = gpp_detail((d_mean, d_max, time_s), controller_preferences(acc.path_length_m))
        out.update(
            route_time_s=time_s,
            v_mean_mps=acc.path_length_m / time_s,
            gpp=score.total,
            zones=list(score.zones),
        )
    return out


def _read_trace(path: Path, t0: float | None, t1: float | None) -> dict[str, list[Any]]:
    """Speed references, FSM state and the estimate from a flight log, mission phase only."""
    refs: dict[str, list[Any]] = {
        "t": [],
        "fsm": [],
        "vx_ref": [],
        "vy_ref": [],
        "vx_plan": [],
        "vy_plan": [],
    }
    est: dict[str, list[Any]] = {"t": [], "vx": [], "vy": []}
    for channel, t, payload in read_flight_log(path):
        if (t0 is not None and t < t0) or (t1 is not None and t > t1):
            continue
        if channel == "/references":
            refs["t"].append(t)
            refs["fsm"].append(str(payload.get("fsm_state")))
            for key in ("vx_ref", "vy_ref", "vx_plan", "vy_plan"):
                value = payload.get(key)
                refs[key].append(float(value) if value is not None else math.nan)
        elif channel == "/estimate":
            est["t"].append(t)
            est["vx"].append(float(payload.get("vx_mps") or 0.0))
            est["vy"].append(float(payload.get("vy_mps") or 0.0))
    return {**{f"ref_{k}": v for k, v in refs.items()}, **{f"est_{k}": v for k, v in est.items()}}


def run_episode(case: EpisodeSpec, seed: int) -> dict[str, Any]:
    """Fly ``case`` once in lockstep with ``seed``; a JSON-able result (report, indices, trace)."""
    mission = load_mission(case.mission)
    profile, profile_source = resolve_profile(case.controller)
    design_path = design_model_path(case, profile, mission)
    design_model = load_simplified_params(design_path)
    plant_file = plant_path(case, design_path)
    options = case.sim_options(seed, plant_file)
    backend: Backend = LockstepBackend(options) if case.backend == "lockstep" else ModelBackend(options)
    targets = list(mission.checkpoints[1:])
    measured = _RecordingIndices(targets, mission.start, case.record_trace)
    truth = _RecordingIndices(targets, mission.start, case.record_trace, with_quirk=False)
    truth_speed: list[tuple[float, float, float]] = []
    ticks = [0]

    def on_tick(runner: FlightRunner, now: float) -> None:
        # Truth speed once per control tick of the mission (the Fig. 13 speed plot).
        if runner.stats.control_ticks != ticks[0]:
            ticks[0] = runner.stats.control_ticks
            state = runner.backend.truth()
            if state is not None and runner.mission_start_s is not None and runner.mission_end_s is None:
                truth_speed.append((now, state.vx_mps, state.vy_mps))

    with tempfile.TemporaryDirectory(prefix="gs-bench-") as tmp:
        log_path = Path(tmp) / "flight.mcap"
        log = FlightLogWriter(log_path) if case.record_trace else None
        try:
            runner = FlightRunner(
                mission,
                profile,
                design_model,
                backend,
                log=log,
                options=RunnerOptions(
                    mission_timeout_s=case.mission_timeout_s, link_delay_s=case.assumed_delay_s
                ),
                on_tick=on_tick if case.record_trace else None,
            )
            # The runner feeds these exactly as its own accumulators (same samples, same order).
            runner.indices = measured
            runner.truth_indices = truth
            report = runner.run()
        finally:
            if log is not None:
                log.close()
        trace = (
            _read_trace(log_path, runner.mission_start_s, runner.mission_end_s) if case.record_trace else None
        )

    completed = bool(report["completed"])
    result: dict[str, Any] = {
        "case": case.case,
        "group": case.group,
        "seed": seed,
        "backend": case.backend,
        "controller": profile.name,
        "profile_source": profile_source,
        "plant": _plant_label(case, plant_file),
        "design_model": _rel(design_path),
        "paper_row": case.paper_row,
        "completed": completed,
        "waypoints_reached": report["waypoints_reached"],
        "waypoints_total": report["waypoints_total"],
        "failsafe": report["failsafe"],
        "route_time_s": report["route_time_s"],
        "path_length_m": report["path_length_m"],
        "indices": _indices_dict(measured, completed),
        "indices_quirk": _indices_dict(measured.quirk, completed),
        "truth_indices": _indices_dict(truth, completed),
        "true_checkpoints_entered": report.get("truth", {}).get("checkpoints_entered"),
        "true_checkpoints_closest_m": report.get("truth", {}).get("checkpoints_closest_m"),
        "start_hover_max_m": report.get("truth", {}).get("start_hover_max_m"),
        "hover_timeouts": getattr(getattr(runner.controller, "fsm", None), "hover_timeouts", 0),
        "link": report["link"],
        "mocap": report["mocap"],
        "control_ticks": report["control_ticks"],
        "hold_ticks": report["hold_ticks"],
        "simulated_s": report["duration_s"],
    }
    result["stability"] = dataclasses.asdict(classify_stability(result))
    if trace is not None:
        trace["truth_speed"] = [list(r) for r in truth_speed]
        trace["measured"] = [list(r) for r in measured.rows]
        trace["truth"] = [list(r) for r in truth.rows]
        result["trace"] = trace
    return result


def _rel(path: Path) -> str:
    """A shipped file by its name, a user's by its path."""
    for kind in ("models", "drones", "missions", "controllers"):
        if path.resolve().parent == shipped_dir(kind).resolve():
            return path.stem
    return str(path)


def _plant_label(case: EpisodeSpec, plant_file: Path | None) -> str:
    """``simplified (cea2013)``, ``simplified (paper_fig6), <variant>``, ``physical``."""
    if isinstance(case.plant, PhysicalVariant):
        return f"physical ({case.plant.stem}), {case.plant.label()}"
    if case.plant is not None:
        stem = Path(case.plant.params_file).stem if case.plant.params_file else "paper_fig6"
        return f"simplified ({stem}), {case.plant.label()}"
    if plant_file is not None and case.model == "simplified":
        return f"simplified ({plant_file.stem})"
    return case.plant_label


# --- stability and statistics ----------------------------------------------------------------------


@dataclass(frozen=True)
class Stability:
    stable: bool
    reasons: tuple[str, ...] = ()


def classify_stability(result: Mapping[str, Any], d_max_bound_m: float = D_MAX_BOUND_M) -> Stability:
    """Stable: completed, every waypoint reached, no failsafe, ``d_max`` finite and within bound."""
    reasons: list[str] = []
    if not result.get("completed"):
        reasons.append("mission not completed")
    reached, total = result.get("waypoints_reached"), result.get("waypoints_total")
    if reached != total:
        reasons.append(f"{reached} of {total} waypoints reached")
    failsafe = result.get("failsafe")
    if failsafe:
        if isinstance(failsafe, Mapping):
            why = failsafe.get("reasons") or []
            detail = f" ({str(why[0]).split(': ', 1)[-1]})" if why else ""
            reasons.append(f"failsafe {failsafe.get('action', '?')}{detail}")
        else:
            reasons.append(f"failsafe {failsafe}")
    indices = result.get("indices")
    d_max = indices.get("d_max_m") if isinstance(indices, Mapping) else None
    if d_max is None or not math.isfinite(float(d_max)):
        reasons.append("no d_max")
    elif float(d_max) > d_max_bound_m:
        reasons.append(f"d_max {float(d_max):.3f} m > {d_max_bound_m:g} m")
    return Stability(stable=not reasons, reasons=tuple(reasons))


@dataclass(frozen=True)
class Spread:
    mean: float
    min: float
    max: float
    n: int


def spread(values: Iterable[float | None]) -> Spread | None:
    """Mean, min and max of the finite values (None when there are none)."""
    vals = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not vals:
        return None
    return Spread(mean=statistics.fmean(vals), min=min(vals), max=max(vals), n=len(vals))


def episode_seeds(master_seed: int, runs: int) -> list[int]:
    """``runs`` independent seeds spawned from ``master_seed`` (numpy SeedSequence)."""
    if runs < 1:
        raise ValueError(f"runs: got {runs}, expected at least 1")
    children = np.random.SeedSequence(master_seed).spawn(runs)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


_METRICS = ("d_mean_m", "d_max_m", "v_mean_mps", "route_time_s", "gpp")


def aggregate(results: Sequence[Mapping[str, Any]], *, quirk: bool = False) -> dict[str, Any]:
    """One row of a table from the runs of one case: spreads of the indices, stability, zones."""
    if not results:
        raise ValueError("results: need at least one run")
    key = "indices_quirk" if quirk else "indices"
    row: dict[str, Any] = {
        "case": results[0]["case"],
        "group": results[0]["group"],
        "controller": results[0]["controller"],
        "profile_source": results[0]["profile_source"],
        "plant": results[0]["plant"],
        "design_model": results[0].get("design_model"),
        "paper_row": results[0].get("paper_row"),
        "runs": len(results),
        "seeds": [r["seed"] for r in results],
        "completed": sum(1 for r in results if r["completed"]),
        "stable": sum(1 for r in results if r["stability"]["stable"]),
        "reasons": sorted({reason for r in results for reason in r["stability"]["reasons"]}),
        "distance": "kit signed (quirk)" if quirk else "true",
    }
    for metric in _METRICS:
        s = spread((r.get(key) or {}).get(metric) for r in results)
        row[metric] = dataclasses.asdict(s) if s is not None else None
    zones = [tuple(r[key]["zones"]) for r in results if r.get(key) and r[key].get("zones")]
    # The most frequent zone triple (ties: the first seen).
    row["zones"] = list(collections.Counter(zones).most_common(1)[0][0]) if zones else None
    return row


# --- cases -------------------------------------------------------------------------------------------


def table2_cases(mission: str = str(DEFAULT_MISSION), *, trace: bool = True) -> list[EpisodeSpec]:
    """The rows of :data:`TABLE2_ROWS`, with sensor noise and the drone's link delay."""
    return [
        EpisodeSpec(
            case=row,
            group="table2",
            mission=mission,
            controller=profile,
            model=model,
            paper_row=paper,
            record_trace=trace,
            description=f"Table 2 '{paper}': profile {profile} on the {model} model",
        )
        for row, profile, model, paper in TABLE2_ROWS
    ]


def _robust_case(mission: str, profile: str, name: str, **kw: Any) -> EpisodeSpec:
    return EpisodeSpec(
        case=f"{profile}: {name}", group="robustness", mission=mission, controller=profile, **kw
    )


def robustness_cases(
    mission: str = str(DEFAULT_MISSION),
    *,
    profiles: Sequence[str] = ("high_speed", "high_precision"),
    combinations: int = 16,
    seed: int = 2012,
    quick: bool = False,
) -> list[EpisodeSpec]:
    """Section 4.2's tests, per profile, plus a real drone's Wi-Fi delay, wind and navdata loss.

    ``combinations`` sign combinations of the simultaneous ±5 % LTI changes (the two extremes and a
    seeded sample); fast poles at 5x (zeta 0.3, the harder end) and 10x (zeta 0.5); the physical
    model. ``quick``: one combination, one fast-pole case and the three real-drone cases, for the
    first profile only.
    """
    loaded = load_mission(mission)
    poles = [FastPoles(5.0, 0.3)] if quick else [FastPoles(5.0, 0.3), FastPoles(10.0, 0.5)]
    cases: list[EpisodeSpec] = []
    for profile in profiles[:1] if quick else profiles:
        # The perturbed plants are variants of the model the profile was designed on.
        design_file = design_model_path(EpisodeSpec(case=profile), resolve_profile(profile)[0], loaded)
        design = load_simplified_params(design_file)
        combos = sample_sign_combinations(design, 1 if quick else combinations, seed)
        params_file = str(design_file)
        case = functools.partial(_robust_case, mission, profile)
        for combo in combos:
            cases.append(
                case(
                    f"LTI ±5 % {combo.label()}",
                    plant=PlantVariant(params_file=params_file, perturbation=combo),
                    description="paper 4.2",
                )
            )
        for p in poles:
            cases.append(
                case(
                    f"fast poles {p.label()}",
                    plant=PlantVariant(params_file=params_file, fast_poles=p),
                    description="paper 4.2",
                )
            )
        if not quick:
            cases.append(case("physical model", model="physical", description="paper 4.2"))
        cases.append(
            case(
                "Wi-Fi delay 80-100 ms",
                link_delay_s=WIFI_DELAY_S,
                link_jitter_s=WIFI_JITTER_S,
                description="not in the paper",
            )
        )
        cases.append(
            case(
                f"wind {WIND_MPS[0]:g},{WIND_MPS[1]:g} m/s", wind_mps=WIND_MPS, description="not in the paper"
            )
        )
        cases.append(case("navdata loss 10 %", navdata_loss=NAVDATA_LOSS, description="not in the paper"))
    return cases


# --- executors ----------------------------------------------------------------------------------------

Job = tuple[EpisodeSpec, int]


def _run_job(job: Job) -> dict[str, Any]:
    return run_episode(job[0], job[1])


def run_local(
    jobs: Sequence[Job], workers: int, during: Callable[[], None] | None = None, progress: bool = False
) -> list[dict[str, Any]]:
    """Run the jobs on a process pool (in this process when ``workers`` is 1), in job order.

    ``during`` runs in this process while the workers fly (the route bound: otherwise idle time).
    The workers die with this process (:mod:`groundstation.executors`).
    """
    if workers < 1:
        raise UserError(f"--workers: got {workers}, expected at least 1")
    return executors.run_pool(_run_job, jobs, workers, during=during, progress=progress, desc="flights")


def dask_available() -> bool:
    try:
        executors.dask_module()
    except ImportError:
        return False
    return True


def run_dask(
    jobs: Sequence[Job],
    workers: int,
    scheduler: str | None = None,
    during: Callable[[], None] | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """The same sweep on Dask: a LocalCluster of ``workers`` processes on loopback, or a given scheduler."""
    if not dask_available():
        raise UserError("--executor dask needs the optional extra: pip install .[dask]")
    return executors.run_dask(
        _run_job, jobs, workers, scheduler=scheduler, during=during, progress=progress, desc="flights"
    )


# --- the physical limit -----------------------------------------------------------------------------------


def route_bound(mission: Mission, steps: int = 120, progress: bool = False) -> RouteBound:
    """Minimum route time of ``mission`` under its kinematic limits (free final speed).

    ``progress``: a tqdm bar on stderr over the search's refinement rounds (it takes seconds to
    minutes on a loaded machine)."""
    lim = mission.limits
    rounds = 6
    with executors.progress_bar(rounds + 1, progress, "route-time bound", unit="round") as tick:
        return minimum_route_time(
            list(mission.checkpoints),
            radius_m=mission.checkpoint_radius_m,
            x_limits=AxisLimits(lim.vx_max_mps, lim.ax_max_mps2),
            y_limits=AxisLimits(lim.vy_max_mps, lim.ay_max_mps2),
            steps=steps,
            search_rounds=rounds,
            on_round=lambda _i: tick(),
        )


def _mission_design(mission: Mission) -> Any:
    return load_simplified_params(mission.design_model_path())


def plant_route_bound(mission: Mission, steps: int = 120) -> RouteBound:
    """The bound with the mission's design model's own limits (:func:`plant_limits`)."""
    return limits_route_bound(mission, plant_limits(_mission_design(mission)), steps)


def limits_route_bound(
    mission: Mission, limits: tuple[AxisLimits, AxisLimits], steps: int = 120
) -> RouteBound:
    """The mission's bound with per-axis ``(x, y)`` limits."""
    x, y = limits
    return minimum_route_time(
        list(mission.checkpoints), radius_m=mission.checkpoint_radius_m, x_limits=x, y_limits=y, steps=steps
    )


def row_plant_limits(case: EpisodeSpec, mission: Mission) -> tuple[str, tuple[AxisLimits, AxisLimits]]:
    """The plant a case flies, named, with its own (x, y) limits: a simplified plant's from its
    model (:func:`plant_limits`), the physical model's measured on it (:func:`physical_plant_limits`,
    at the mission's tilt limit). T / T_min of a row is stated against the bound with these."""
    from sim_backend.emulator import DEFAULT_PHYSICAL_PARAMS
    from sim_backend.models.physical import load_physical_params

    profile, _ = resolve_profile(case.controller)
    design = design_model_path(case, profile, mission)
    plant_file = plant_path(case, design)
    if case.model == "physical":
        if isinstance(case.plant, PhysicalVariant):
            return case.plant_label, physical_plant_limits(case.plant.params(), mission.drone)
        params = load_physical_params(plant_file or DEFAULT_PHYSICAL_PARAMS)
        name = "physical" if plant_file is None else f"physical ({plant_file.stem})"
        return name, physical_plant_limits(params, mission.drone)
    if isinstance(case.plant, PlantVariant):
        return case.plant_label, plant_limits(case.plant.params())
    assert plant_file is not None  # a simplified case's plant is its model file or its design model
    return f"simplified ({plant_file.stem})", plant_limits(load_simplified_params(plant_file))


def _fmt_limits(limits: Sequence[Mapping[str, float]]) -> str:
    x, y = limits
    return (
        f"|vx| <= {x['v_max_mps']:.2f}, |vy| <= {y['v_max_mps']:.2f} m/s, |ax| <= {x['a_max_mps2']:.2f}, "
        f"|ay| <= {y['a_max_mps2']:.2f} m/s²"
    )


# --- tables ----------------------------------------------------------------------------------------------


def _fmt_spread(value: Mapping[str, Any] | None, digits: int) -> str:
    if not value:
        return "–"
    mean, lo, hi = value["mean"], value["min"], value["max"]
    if value.get("n", 1) == 1 or lo == hi:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def _target_check(row: Mapping[str, Any], model: str, bound_s: float | None) -> str:
    target = TARGETS.get(model)
    if target is None:
        return "–"
    misses = []
    for metric, limit in target.items():
        value = row.get(metric)
        if not value:
            misses.append(f"{metric} n/a")
            continue
        worst = value["min"] if metric == "v_mean_mps" else value["max"]
        ok = worst >= limit if metric == "v_mean_mps" else worst <= limit
        if not ok:
            misses.append(f"{metric.rsplit('_', 1)[0]} {worst:.3f} vs {limit:g}")
    t = row.get("route_time_s")
    if bound_s and t and t["max"] > ROUTE_TIME_TARGET_RATIO * bound_s:
        misses.append(f"T/Tmin {t['max'] / bound_s:.2f} vs {ROUTE_TIME_TARGET_RATIO:g}")
    return "met" if not misses else "missed: " + "; ".join(misses)


def format_table2_markdown(rows: Sequence[Mapping[str, Any]], bound_s: float | None) -> str:
    """Table 2 beside the paper's figures and the competition result, with the bound ratio."""
    lines = [
        "| row | plant | profile | runs | d_mean (m) | d_max (m) | v_mean (m/s) | route time (s) | "
        "T / T_min | GPP | zones | paper d_mean / d_max / v_mean | targets |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        paper = PAPER_TABLE2.get(str(row.get("paper_row") or row["case"]))
        paper_text = f"{paper[0]:.3f} / {paper[1]:.3f} / {paper[2]:.2f}" if paper else "–"
        t = row.get("route_time_s")
        own = row.get("bound_plant")
        row_bound = float(own["time_s"]) if own else bound_s
        ratio = f"{t['mean'] / row_bound:.2f}" if t and row_bound else "–"
        zones = ", ".join(row["zones"]) if row.get("zones") else "–"
        model = "physical" if str(row["plant"]).startswith("physical") else "simplified"
        runs = f"{row['runs']}" + (f" ({row['completed']} done)" if row["completed"] != row["runs"] else "")
        profile = str(row["controller"]) + (" (defaults)" if row.get("profile_source") == "defaults" else "")
        if row.get("design_model"):
            profile += f", design {Path(str(row['design_model'])).stem}"
        lines.append(
            f"| {row['case']} | {row['plant']} | {profile} | {runs} | {_fmt_spread(row['d_mean_m'], 3)} | "
            f"{_fmt_spread(row['d_max_m'], 3)} | {_fmt_spread(row['v_mean_mps'], 2)} | "
            f"{_fmt_spread(t, 1)} | {ratio} | {_fmt_spread(row['gpp'], 1)} | {zones} | {paper_text} | "
            f"{_target_check(row, model, row_bound)} |"
        )
    c = COMPETITION_RESULT
    lines.append(
        f"| competition result (real drone, 2012) | – | – | – | {c[0]:.3f} | {c[1]:.3f} | {c[2]:.2f} | "
        f"{56.92 / c[2]:.1f} | {'%.2f' % (56.92 / c[2] / bound_s) if bound_s else '–'} | – | – | – | – |"
    )
    return "\n".join(lines) + "\n"


def format_robustness_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    lines = [
        "| case | plant | stable | d_mean (m) | d_max (m) | v_mean (m/s) | route time (s) | GPP | why not |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        stable = f"{row['stable']}/{row['runs']}"
        lines.append(
            f"| {row['case']} | {row['plant']} | {'yes' if row['stable'] == row['runs'] else 'NO'} "
            f"({stable}) | {_fmt_spread(row['d_mean_m'], 3)} | {_fmt_spread(row['d_max_m'], 3)} | "
            f"{_fmt_spread(row['v_mean_mps'], 2)} | {_fmt_spread(row['route_time_s'], 1)} | "
            f"{_fmt_spread(row['gpp'], 1)} | {'; '.join(row['reasons']) or '–'} |"
        )
    return "\n".join(lines) + "\n"


# --- the whole benchmark -----------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchmarkConfig:
    out_dir: Path
    mission: str | Path = DEFAULT_MISSION
    runs: int = 5
    robust_runs: int = 1
    quick: bool = False
    executor: Literal["local", "dask"] = "local"
    workers: int = 2
    scheduler: str | None = None
    seed: int = 2012
    combinations: int = 16
    robust_profiles: tuple[str, ...] = ("high_speed", "high_precision")
    quirk: bool = False
    bound_steps: int = 120
    plots: bool = True
    extra: Mapping[str, Any] = field(default_factory=dict)
    progress_bars: bool = False  # tqdm bars on stderr (the CLI: when stderr is a terminal)
    backend: Literal["lockstep", "model"] = "lockstep"  # every flight's (EpisodeSpec.backend)


def with_backend(jobs: list[Job], backend: Literal["lockstep", "model"]) -> list[Job]:
    """``jobs`` flown on ``backend`` (the cases themselves unchanged)."""
    if backend == "lockstep":
        return jobs
    return [(dataclasses.replace(spec, backend=backend), seed) for spec, seed in jobs]


def _group(results: Iterable[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        out.setdefault(r["case"], []).append(r)
    return out


def run_benchmark(config: BenchmarkConfig, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fly every case, write ``benchmark.json``, ``benchmark.md`` and the PNGs; return the summary."""
    say = progress or (lambda _msg: None)
    mission_path = str(config.mission)
    mission = load_mission(mission_path)
    if config.executor == "dask" and not dask_available():
        raise UserError("--executor dask needs the optional extra: pip install .[dask]")
    table = table2_cases(mission_path, trace=config.plots)
    robust = robustness_cases(
        mission_path,
        profiles=config.robust_profiles,
        combinations=config.combinations,
        seed=config.seed,
        quick=config.quick,
    )
    table_seeds = episode_seeds(config.seed, config.runs)
    robust_seeds = episode_seeds(config.seed + 1, config.robust_runs)
    jobs: list[Job] = []
    for spec in table:
        for i, s in enumerate(table_seeds):
            # Only the first run of a row keeps its trace (the plots); the spread needs no samples.
            jobs.append((dataclasses.replace(spec, record_trace=spec.record_trace and i == 0), s))
    jobs.extend((spec, s) for spec in robust for s in robust_seeds)
    jobs = with_backend(jobs, config.backend)
    say(f"{len(jobs)} flights ({len(table)} Table 2 rows x {config.runs}, {len(robust)} robustness cases)")
    bounds: list[RouteBound] = []
    # Each row's T / T_min is against its own plant's bound (the Fig. 6 and physical rows fly other
    # plants than the mission's design model); one bound per distinct plant.
    row_plants = {spec.case: row_plant_limits(spec, mission) for spec in table}
    plant_bounds: dict[str, tuple[tuple[AxisLimits, AxisLimits], RouteBound]] = {}

    def compute_bound() -> None:
        say("computing the route-time lower bounds while the flights run")
        bounds.append(route_bound(mission, config.bound_steps, progress=config.progress_bars))
        # One LP search per distinct set of limits: the design model's rows share its bound.
        by_limits: dict[tuple[AxisLimits, AxisLimits], RouteBound] = {}

        def bound_of(limits: tuple[AxisLimits, AxisLimits]) -> RouteBound:
            if limits not in by_limits:
                by_limits[limits] = limits_route_bound(mission, limits, config.bound_steps)
            return by_limits[limits]

        bounds.append(bound_of(plant_limits(_mission_design(mission))))
        for name, limits in row_plants.values():
            if name not in plant_bounds:
                plant_bounds[name] = (limits, bound_of(limits))

    if config.executor == "dask":
        results = run_dask(
            jobs, config.workers, config.scheduler, during=compute_bound, progress=config.progress_bars
        )
    else:
        results = run_local(jobs, config.workers, during=compute_bound, progress=config.progress_bars)
    bound, bound_plant = bounds[0], bounds[1]

    by_case = _group(results)
    table_rows = [aggregate(by_case[spec.case], quirk=config.quirk) for spec in table]
    robust_rows = [aggregate(by_case[spec.case], quirk=config.quirk) for spec in robust]
    for spec, row in zip(table, table_rows, strict=True):
        t = row.get("route_time_s")
        plant_name = row_plants[spec.case][0]
        own = plant_bounds[plant_name][1]
        row["bound_plant"] = {"plant": plant_name, "time_s": own.time_s}
        row["route_time_ratio"] = (
            {k: t[k] / own.time_s for k in ("mean", "min", "max")} | {"n": t["n"]} if t else None
        )
        row["route_time_ratio_planner_limits"] = (
            {k: t[k] / bound.time_s for k in ("mean", "min", "max")} | {"n": t["n"]} if t else None
        )
        paper = PAPER_TABLE2.get(str(row.get("paper_row") or row["case"]))
        row["paper"] = dict(zip(("d_mean_m", "d_max_m", "v_mean_mps"), paper, strict=True)) if paper else None
    out = config.out_dir
    out.mkdir(parents=True, exist_ok=True)
    plots: list[str] = []
    if config.plots:
        for r in results:
            if "trace" in r:
                plots.extend(str(p) for p in plot_episode(r, mission, out))
    summary: dict[str, Any] = {
        "mission": mission.name,
        "path_length_m": mission.path_length_m,
        "config": {
            "runs": config.runs,
            "robust_runs": config.robust_runs,
            "quick": config.quick,
            "executor": config.executor,
            "workers": config.workers,
            "seed": config.seed,
            "distance": "kit signed (quirk)" if config.quirk else "true",
            "mocap_noise_std_m": MOCAP_NOISE_STD_M,
            "link_delay_s": LINK_DELAY_S,
            "link_jitter_s": LINK_JITTER_S,
            "d_max_bound_m": D_MAX_BOUND_M,
            **dict(config.extra),
        },
        "bound": {
            "time_s": bound.time_s,
            "v_mean_mps": bound.v_mean_mps,
            "visit_times_s": list(bound.visit_times_s),
            "steps": bound.steps,
            "limits": dataclasses.asdict(mission.limits),
        },
        # The same bound with the plant's own limits (the design model's top speed and its peak
        # acceleration from rest): T / T_min is stated against this one.
        "bound_plant": {
            "time_s": bound_plant.time_s,
            "v_mean_mps": bound_plant.v_mean_mps,
            "limits": [dataclasses.asdict(a) for a in plant_limits(_mission_design(mission))],
        },
        # The bound of every plant a Table 2 row flies, with that plant's own limits.
        "bound_plants": {
            name: {
                "time_s": b.time_s,
                "v_mean_mps": b.v_mean_mps,
                "limits": [dataclasses.asdict(a) for a in limits],
            }
            for name, (limits, b) in plant_bounds.items()
        },
        "paper": {
            "table2": {k: list(v) for k, v in PAPER_TABLE2.items()},
            "competition": list(COMPETITION_RESULT),
        },
        "targets": {k: dict(v) for k, v in TARGETS.items()} | {"route_time_ratio": ROUTE_TIME_TARGET_RATIO},
        "table2": table_rows,
        "robustness": robust_rows,
        "all_stable": all(row["stable"] == row["runs"] for row in robust_rows),
        "plots": [os.path.basename(p) for p in plots],
        "episodes": [{k: v for k, v in r.items() if k != "trace"} for r in results],
    }
    (out / "benchmark.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "benchmark.md").write_text(format_report_markdown(summary), encoding="utf-8")
    return summary


def format_report_markdown(summary: Mapping[str, Any]) -> str:
    cfg, bound = summary["config"], summary["bound"]
    lim = bound["limits"]
    parts = [
        f"# Benchmark: {summary['mission']} ({summary['path_length_m']:.2f} m), lockstep, "
        "full protocol stack",
        "",
        f"Sensor noise: mocap {cfg['mocap_noise_std_m'] * 1000:g} mm std plus the models' own navdata "
        f"noise; link: {cfg['link_delay_s'] * 1000:g} ms + [0, {cfg['link_jitter_s'] * 1000:g}] ms one way "
        f"on AT and navdata. Distance: {cfg['distance']}. Runs per row: {cfg['runs']} "
        f"(seeds from SeedSequence({cfg['seed']})); cells are mean [min, max].",
        "",
        f"Physical limit: minimum route time {bound['time_s']:.1f} s "
        f"(v_mean {bound['v_mean_mps']:.2f} m/s) for "
        f"|vx| <= {lim['vx_max_mps']:g}, |vy| <= {lim['vy_max_mps']:g} m/s, |ax| <= {lim['ax_max_mps2']:g}, "
        f"|ay| <= {lim['ay_max_mps2']:g} m/s² (double integrator, free final speed).",
        "",
        "## Table 2",
        "",
        f"With the design model's own limits ({_fmt_limits(summary['bound_plant']['limits'])}): "
        f"{summary['bound_plant']['time_s']:.1f} s. T / T_min below is against the bound of the plant "
        "each row flies, with that plant's own limits (the route-time target is 1.3 x it):",
        "",
        *(
            f"- {name}: {b['time_s']:.1f} s ({_fmt_limits(b['limits'])})"
            for name, b in summary.get("bound_plants", {}).items()
        ),
        "",
        format_table2_markdown(summary["table2"], summary["bound_plant"]["time_s"]),
        "## Robustness (paper 4.2 and a real drone's link)",
        "",
        f"Stable = completed, every waypoint, no failsafe, d_max <= {cfg['d_max_bound_m']:g} m. "
        f"All stable: {'yes' if summary['all_stable'] else 'NO'}.",
        "",
        format_robustness_markdown(summary["robustness"]),
    ]
    if summary.get("plots"):
        parts += ["## Plots", "", *(f"![{p}]({p})" for p in summary["plots"]), ""]
    return "\n".join(parts)


# --- plots ---------------------------------------------------------------------------------------------

_FSM_COLOURS = {"STRAIGHT": "#dbe9f6", "TURN": "#fde2c8", "HOVER": "#e5e5e5"}
_FSM_SHORT = {"STRAIGHT": "st", "TURN": "t", "HOVER": "h"}


def fsm_spans(times: Sequence[float], states: Sequence[str]) -> list[tuple[float, float, str]]:
    """Consecutive runs of one FSM state as ``(start, end, state)``."""
    spans: list[tuple[float, float, str]] = []
    for t, s in zip(times, states, strict=True):
        if spans and spans[-1][2] == s:
            spans[-1] = (spans[-1][0], t, s)
        else:
            if spans:
                spans[-1] = (spans[-1][0], t, spans[-1][2])
            spans.append((t, t, s))
    return spans


def _shade(ax: Any, spans: Sequence[tuple[float, float, str]], t0: float, labels: bool) -> None:
    for a, b, s in spans:
        ax.axvspan(a - t0, b - t0, color=_FSM_COLOURS.get(s, "#ffffff"), lw=0, zorder=0)
        if labels and b - a > 0.6:
            ax.text(
                (a + b) / 2 - t0,
                1.0,
                _FSM_SHORT.get(s, s.lower()),
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="bottom",
                fontsize=7,
            )


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_").lower()


def plot_episode(result: Mapping[str, Any], mission: Mission, out_dir: Path) -> list[Path]:
    """The route with the flown trajectory, the speed profile with FSM states (paper Fig. 13), and
    the distance to the reference line along the path: three PNGs named after the case."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    trace = result["trace"]
    stem = _slug(str(result["case"]))
    truth = np.asarray(trace["truth"], dtype=float).reshape(-1, 5)
    measured = np.asarray(trace["measured"], dtype=float).reshape(-1, 5)
    t0 = float(measured[0, 0]) if measured.size else 0.0
    idx = result.get("indices") or {}
    title = (
        f"{result['case']} ({result['plant']}, seed {result['seed']}): "
        f"d_mean {idx.get('d_mean_m', math.nan):.3f} m, "
        f"d_max {idx.get('d_max_m', math.nan):.3f} m, v_mean {idx.get('v_mean_mps', math.nan):.2f} m/s"
    )
    spans = fsm_spans(trace["ref_t"], trace["ref_fsm"])
    paths: list[Path] = []

    # 1. the route
    fig, ax = plt.subplots(figsize=(9, 6))
    cps = np.asarray(mission.checkpoints, dtype=float)
    ax.plot(cps[:, 0], cps[:, 1], "k--", lw=0.8, label="route")
    for i, (x, y) in enumerate(cps):
        ax.add_patch(Circle((x, y), mission.checkpoint_radius_m, fill=False, color="k", lw=0.8))
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(5, 5), fontsize=8)
    if truth.size:
        ax.plot(truth[:, 1], truth[:, 2], "-", color="tab:blue", lw=1.2, label="flown (truth)")
    if measured.size:
        ax.plot(measured[:, 1], measured[:, 2], "-", color="tab:orange", lw=0.5, alpha=0.8, label="mocap")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title, fontsize=9)
    path = out_dir / f"route_{stem}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    # 2. the speed profile with the FSM states (Fig. 13)
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ts = np.asarray(trace["truth_speed"], dtype=float).reshape(-1, 3)
    rt = np.asarray(trace["ref_t"], dtype=float) - t0
    et = np.asarray(trace["est_t"], dtype=float) - t0
    for ax, axis, col in ((axes[0], "x", 1), (axes[1], "y", 2)):
        _shade(ax, spans, t0, labels=axis == "x")
        ax.plot(rt, trace[f"ref_v{axis}_ref"], color="tab:red", lw=1.0, label=f"v{axis} command")
        ax.plot(rt, trace[f"ref_v{axis}_plan"], color="tab:green", lw=0.8, ls="--", label=f"v{axis} planned")
        ax.plot(et, trace[f"est_v{axis}"], color="tab:orange", lw=0.8, label=f"v{axis} estimate")
        if ts.size:
            ax.plot(ts[:, 0] - t0, ts[:, col], color="tab:blue", lw=1.0, label=f"v{axis} truth")
        ax.set_ylabel(f"v{axis} (m/s)")
        ax.grid(True, lw=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[1].set_xlabel("mission time (s); shading: FSM state (st straight, t turn, h hover)")
    axes[0].set_title(title, fontsize=9, pad=14)
    path = out_dir / f"speed_{stem}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)

    # 3. the distance to the reference line along the path
    fig, ax = plt.subplots(figsize=(10, 4))
    _shade(ax, spans, t0, labels=True)
    if measured.size:
        ax.plot(measured[:, 0] - t0, measured[:, 3] * 100, color="tab:orange", lw=0.7, label="mocap")
        changes = np.flatnonzero(np.diff(measured[:, 4]) != 0)
        for k in changes:
            ax.axvline(measured[k + 1, 0] - t0, color="k", lw=0.6, ls=":")
    if truth.size:
        ax.plot(truth[:, 0] - t0, truth[:, 3] * 100, color="tab:blue", lw=1.0, label="truth")
    ax.set_xlabel("mission time (s); dotted: checkpoint reached")
    ax.set_ylabel("distance to the segment line (cm)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=9, pad=14)
    path = out_dir / f"error_{stem}.png"
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths
