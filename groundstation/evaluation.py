"""The evaluation set (issue 11): conditions and plants no controller profile was tuned on.

The benchmark's Table 2 rows (:func:`groundstation.benchmark.table2_cases`) are the **tuning set**:
the profiles' gains were searched on exactly those flights (the mission's design model as plant,
2 mm mocap noise, 30 + [0, 10] ms on the link). This module's cases are the **evaluation set**,
never used to tune: held-out plants (the physical model, the paper's Fig. 6 model, ``cea2013_alt``
identified on the first half of the organisers' record only, seeded ±10 % draws of every LTI
parameter and map knot), motion capture at 10-20 ms latency and 30 Hz, navdata speed noise at the
real data's level (0.13-0.27 m/s), steady wind up to 1 m/s from eight directions and gusts, Wi-Fi
delay up to 150 ms with jitter, 10-30 % loss. Every case is flown with both speed profiles.
The fresh held-out plants (:data:`FRESH_KIND`, :func:`fresh_cases`) were added after the online gain
identification had been designed on some of the cases above; nobody had flown them before.

Each case reports d_mean, d_max, v_mean and GPP on the **true** path; the verdict "stable" needs
completion, every checkpoint and ``d_max <= 0.5 m``; the issue's target (``d_max <= 0.25 m``) is
checked beside it. ``quick`` keeps one case per kind (CI).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from groundstation.benchmark import (
    DEFAULT_MISSION,
    EpisodeSpec,
    Job,
    _group,
    design_model_path,
    episode_seeds,
    repo_path,
    resolve_profile,
    run_dask,
    run_local,
    spread,
    with_backend,
)
from groundstation.mission import load_mission
from sim_backend.models.physical_variants import PhysicalVariant
from sim_backend.models.variants import PlantVariant

STABLE_D_MAX_M = 0.5
TARGET_D_MAX_M = 0.25
PROFILES: tuple[str, ...] = ("high_speed", "high_precision")
MOCAP_30HZ = 1.0 / 0.035
"""~30 Hz: the emulator's frame period must be a whole number of 5 ms physics steps (35 ms)."""


FRESH_KIND = "fresh held-out plant (added after the adaptation was designed; never tuned on)"
"""The description of every fresh case. The online gain identification (control/adaptation.py) was
designed while looking at the physical, Fig. 6 and combined cases above, so those are no longer
strictly held out; these plants were fixed (and written in the commit that added them) before any
of them was flown, and nothing was changed after flying them."""
FRESH_CEA_SPREAD = 0.2
FRESH_CEA_DRAW_SEEDS: tuple[int, ...] = (2101, 2102, 2103, 2104)
FRESH_FIG6_SPREAD = 0.1
FRESH_FIG6_DRAW_SEEDS: tuple[int, ...] = (2201, 2202)
FRESH_PHYSICAL: tuple[tuple[str, PhysicalVariant], ...] = (
    ("heavy", PhysicalVariant(mass_scale=1.15, drag_scale=1.25, attitude_bandwidth_scale=0.75)),
    ("light", PhysicalVariant(mass_scale=0.9, drag_scale=0.8, attitude_bandwidth_scale=1.2)),
)
FRESH_WIND_HEADING_DEG = 200.0  # none of the eight headings of the wind cases

UNSEEN_KIND = "unseen held-out case (fixed in session 4 before it was flown; flown only for the report)"
"""The description of every unseen case. The session-3 fresh cases were looked at while the
session-4 controller changes (lag identification, checkpoint rule) were made, so they are no longer
strictly held out either. These cases were written in the commit that added them, before any
controller change of that session, and are flown only by the full evaluation run that the README
reports (never in ``quick``, so neither CI nor a development run flies them)."""
UNSEEN_CEA_SPREAD = 0.15
UNSEEN_CEA_DRAW_SEEDS: tuple[int, ...] = (4101, 4102, 4103)
UNSEEN_FIG6_DRAW_SEEDS: tuple[int, ...] = (4201, 4202)
UNSEEN_ALT_DRAW_SEEDS: tuple[int, ...] = (4301,)
UNSEEN_PHYSICAL: tuple[tuple[str, PhysicalVariant], ...] = (
    ("heavy, draggy", PhysicalVariant(mass_scale=1.1, drag_scale=1.35, attitude_bandwidth_scale=0.85)),
    ("light, draggy", PhysicalVariant(mass_scale=0.92, drag_scale=1.3, attitude_bandwidth_scale=1.1)),
    ("slow attitude", PhysicalVariant(mass_scale=1.0, drag_scale=0.9, attitude_bandwidth_scale=0.7)),
)


SEALED_KIND = "sealed held-out case (fixed in session 5 before it was flown; flown only for the report)"
"""The description of every sealed case. The session-4 unseen cases were flown and read for the
README before the session-5 controller changes (lag-scaled filter model, deeper checkpoint
approach), so they no longer judge those changes. These cases were written in the commit that added
them, before any session-5 controller change, and are flown only by the full evaluation run the
README reports (never in ``quick``)."""
SEALED_CEA_SPREAD = 0.12
SEALED_CEA_DRAW_SEEDS: tuple[int, ...] = (5101, 5102, 5103)
SEALED_FIG6_DRAW_SEEDS: tuple[int, ...] = (5201, 5202)
SEALED_ALT_DRAW_SEEDS: tuple[int, ...] = (5301, 5302)
SEALED_PHYSICAL: tuple[tuple[str, PhysicalVariant], ...] = (
    ("heavy, brisk", PhysicalVariant(mass_scale=1.12, drag_scale=1.1, attitude_bandwidth_scale=1.15)),
    ("light, slow attitude", PhysicalVariant(mass_scale=0.88, drag_scale=1.0, attitude_bandwidth_scale=0.8)),
    ("draggy", PhysicalVariant(mass_scale=1.0, drag_scale=1.4, attitude_bandwidth_scale=1.0)),
)


VAULT_KIND = "vault held-out case (fixed in session 6 before it was flown; flown only for the report)"
"""The description of every vault case. The session-5 sealed cases were flown and read for the
README (and their one miss diagnosed), so they no longer judge later changes. These cases were
written in the commit that added them, before any session-6 controller or estimator change, and
are flown only by the full evaluation run the README reports (never in ``quick``)."""
VAULT_CEA_SPREAD = 0.15
VAULT_CEA_DRAW_SEEDS: tuple[int, ...] = (6101, 6102, 6103)
VAULT_FIG6_DRAW_SEEDS: tuple[int, ...] = (6201, 6202)
VAULT_ALT_DRAW_SEEDS: tuple[int, ...] = (6301, 6302)
VAULT_PHYSICAL: tuple[tuple[str, PhysicalVariant], ...] = (
    ("heavy, slow attitude", PhysicalVariant(mass_scale=1.08, drag_scale=1.2, attitude_bandwidth_scale=0.8)),
    ("light, brisk", PhysicalVariant(mass_scale=0.9, drag_scale=0.9, attitude_bandwidth_scale=1.25)),
    ("draggy, brisk", PhysicalVariant(mass_scale=1.05, drag_scale=1.3, attitude_bandwidth_scale=1.1)),
)

LOCKER_KIND = "locker held-out case (fixed in session 6 after the vault was flown; flown only for the report)"
"""The description of every locker case. The vault was flown once (session 6) and read; a change
made after that (to the latched stiff loop of a slow plant) is judged here. These cases were
written in the commit that added them, before that change, and are flown only by the full
evaluation run the README reports (never in ``quick``)."""
LOCKER_CEA_SPREAD = 0.15
LOCKER_CEA_DRAW_SEEDS: tuple[int, ...] = (7101, 7102)
LOCKER_FIG6_DRAW_SEEDS: tuple[int, ...] = (7201,)
LOCKER_ALT_DRAW_SEEDS: tuple[int, ...] = (7301,)
LOCKER_PHYSICAL: tuple[tuple[str, PhysicalVariant], ...] = (
    ("slow, draggy", PhysicalVariant(mass_scale=1.0, drag_scale=1.15, attitude_bandwidth_scale=0.75)),
    ("heavy", PhysicalVariant(mass_scale=1.12, drag_scale=1.0, attitude_bandwidth_scale=0.95)),
)

CELLAR_KIND = "cellar held-out case (fixed in session 7 before its changes; flown only for the report)"
"""The description of every cellar case. The vault and the locker were flown and read in session 6,
so they no longer judge later changes. These cases were written in the commit that added them,
before any session-7 controller, estimator or planner change, and are flown only by the full
evaluation run the README reports (never in ``quick``)."""
CELLAR_CEA_SPREAD = 0.15
CELLAR_CEA_DRAW_SEEDS: tuple[int, ...] = (8101, 8102)
CELLAR_FIG6_DRAW_SEEDS: tuple[int, ...] = (8201,)
CELLAR_ALT_DRAW_SEEDS: tuple[int, ...] = (8301,)
CELLAR_PHYSICAL: tuple[tuple[str, PhysicalVariant], ...] = (
    ("light, draggy", PhysicalVariant(mass_scale=0.92, drag_scale=1.2, attitude_bandwidth_scale=1.0)),
    ("heavy, slow attitude", PhysicalVariant(mass_scale=1.1, drag_scale=1.05, attitude_bandwidth_scale=0.85)),
    ("brisk", PhysicalVariant(mass_scale=1.0, drag_scale=0.85, attitude_bandwidth_scale=1.2)),
)

def _wind(speed: float, heading_deg: float) -> tuple[float, float]:
    a = math.radians(heading_deg)
    return (round(speed * math.cos(a), 4), round(speed * math.sin(a), 4))


def evaluation_cases(
    mission: str = DEFAULT_MISSION, *, profiles: Sequence[str] = PROFILES, quick: bool = False, draws: int = 4
) -> list[EpisodeSpec]:
    """The evaluation set for every profile (module docstring); ``quick``: one case per kind."""
    loaded = load_mission(mission)
    cases: list[EpisodeSpec] = []
    headings = (0, 90, 180, 270) if quick else (0, 45, 90, 135, 180, 225, 270, 315)
    for profile in profiles:
        design = design_model_path(EpisodeSpec(case=profile), resolve_profile(profile)[0], loaded)

        def case(name: str, kind: str, profile: str = profile, **kw: Any) -> EpisodeSpec:
            return EpisodeSpec(
                case=f"{profile}: {name}",
                group="robustness",
                mission=mission,
                controller=profile,
                description=kind,
                **kw,
            )

        plants = [
            case("plant physical", "held-out plant", model="physical"),
            case("plant paper_fig6", "held-out plant", model_file="paper_fig6"),
            case("plant cea2013_alt", "held-out plant", model_file="cea2013_alt"),
        ]
        for i in range(1 if quick else draws):
            variant = PlantVariant(params_file=str(design), draw_seed=1000 + i)
            plants.append(case(f"plant random ±10 % #{i}", "held-out plant", plant=variant))
        cases += plants[1:3] + plants[3:4] if quick else plants
        if quick:
            cases.append(plants[0])
        cases.append(case("mocap 20 ms latency", "sensors", mocap_latency_s=0.02))
        cases.append(
            case("mocap ~30 Hz, 10 ms latency", "sensors", mocap_rate_hz=MOCAP_30HZ, mocap_latency_s=0.01)
        )
        cases.append(case("navdata noise 0.27 m/s", "sensors", navdata_noise_std_mps=0.27))
        if not quick:
            cases.append(case("navdata noise 0.13 m/s", "sensors", navdata_noise_std_mps=0.13))
        for h in headings if not quick else headings[1::2]:
            w = _wind(1.0, h)
            cases.append(case(f"wind 1.0 m/s from {h} deg", "wind", wind_mps=w))
        cases.append(case("wind 0.5 m/s + gusts 0.5 m/s", "wind", wind_mps=_wind(0.5, 225), gust_mps=0.5))
        cases.append(case("Wi-Fi 150 + [0, 20] ms", "link", link_delay_s=0.15, link_jitter_s=0.02))
        if not quick:
            cases.append(case("Wi-Fi 80 + [0, 40] ms", "link", link_delay_s=0.08, link_jitter_s=0.04))
            cases.append(case("loss 10 % both ways", "link", navdata_loss=0.1, at_loss=0.1))
        cases.append(case("loss 30 % both ways", "link", navdata_loss=0.3, at_loss=0.3))
        cases.append(
            case(
                "all: 0.6 m/s wind + gusts, 100 ms, 20 % loss, 20 ms / ~30 Hz mocap, 0.2 m/s navdata",
                "combined",
                model_file="cea2013_alt",
                wind_mps=_wind(0.6, 135),
                gust_mps=0.3,
                link_delay_s=0.1,
                link_jitter_s=0.02,
                navdata_loss=0.2,
                at_loss=0.2,
                mocap_latency_s=0.02,
                mocap_rate_hz=MOCAP_30HZ,
                navdata_noise_std_mps=0.2,
            )
        )
        cases += fresh_cases(design, case, quick=quick)
        if not quick:
            cases += unseen_cases(design, case)
            cases += sealed_cases(design, case)
            cases += vault_cases(design, case)
            cases += locker_cases(design, case)
            cases += cellar_cases(design, case)
    return cases


def _held_out_group(
    tag: str,
    kind: str,
    design: Path,
    case: Callable[..., EpisodeSpec],
    *,
    cea: tuple[float, Sequence[int]],
    fig6_seeds: Sequence[int],
    alt_seeds: Sequence[int],
    physical: Sequence[tuple[str, PhysicalVariant]],
) -> list[EpisodeSpec]:
    """A held-out group's plants: draws of the design model (``cea``: spread, seeds), ±10 % draws of
    the Fig. 6 model and ``cea2013_alt``, and perturbed physical plants, named ``<tag>: ...``."""
    out: list[EpisodeSpec] = []
    spread_fraction, seeds = cea
    pct = f"{spread_fraction * 100:g}"
    for i, seed in enumerate(seeds):
        variant = PlantVariant(params_file=str(design), draw_seed=seed, draw_fraction=spread_fraction)
        out.append(case(f"{tag}: {design.stem} ±{pct} % #{i}", kind, plant=variant))
    for stem, stem_seeds in (("paper_fig6", fig6_seeds), ("cea2013_alt", alt_seeds)):
        for i, seed in enumerate(stem_seeds):
            variant = PlantVariant(params_file=str(repo_path(stem)), draw_seed=seed, draw_fraction=0.1)
            out.append(case(f"{tag}: {stem} ±10 % #{i}", kind, plant=variant))
    for name, plant in physical:
        out.append(case(f"{tag}: physical {name} ({plant.label()})", kind, model="physical", plant=plant))
    return out


def sealed_cases(design: Path, case: Callable[..., EpisodeSpec]) -> list[EpisodeSpec]:
    """The sealed held-out cases (:data:`SEALED_KIND`) for one profile: new draws of the design
    model, the Fig. 6 model and ``cea2013_alt``, three more perturbed physical plants, and
    combinations at the edge of the issue's envelope (1 m/s wind, 150 ms, 30 % loss)."""
    out = _held_out_group(
        "sealed",
        SEALED_KIND,
        design,
        case,
        cea=(SEALED_CEA_SPREAD, SEALED_CEA_DRAW_SEEDS),
        fig6_seeds=SEALED_FIG6_DRAW_SEEDS,
        alt_seeds=SEALED_ALT_DRAW_SEEDS,
        physical=SEALED_PHYSICAL,
    )
    out.append(
        case(
            "sealed: physical, 130 + [0, 20] ms, wind 1.0 m/s from 110 deg",
            SEALED_KIND,
            model="physical",
            link_delay_s=0.13,
            link_jitter_s=0.02,
            wind_mps=_wind(1.0, 110.0),
        )
    )
    out.append(
        case(
            "sealed: cea2013_alt draw, 30 % loss, ~30 Hz / 20 ms mocap, navdata 0.25 m/s, gusts 0.4 m/s",
            SEALED_KIND,
            plant=PlantVariant(params_file=str(repo_path("cea2013_alt")), draw_seed=5401, draw_fraction=0.1),
            navdata_loss=0.3,
            at_loss=0.3,
            mocap_rate_hz=MOCAP_30HZ,
            mocap_latency_s=0.02,
            navdata_noise_std_mps=0.25,
            wind_mps=_wind(0.4, 250.0),
            gust_mps=0.4,
        )
    )
    out.append(
        case(
            "sealed: paper_fig6 draw, 90 + [0, 40] ms, wind 0.8 m/s from 340 deg",
            SEALED_KIND,
            plant=PlantVariant(params_file=str(repo_path("paper_fig6")), draw_seed=5501, draw_fraction=0.1),
            link_delay_s=0.09,
            link_jitter_s=0.04,
            wind_mps=_wind(0.8, 340.0),
        )
    )
    return out


def vault_cases(design: Path, case: Callable[..., EpisodeSpec]) -> list[EpisodeSpec]:
    """The vault held-out cases (:data:`VAULT_KIND`) for one profile: new draws of the design
    model, the Fig. 6 model and ``cea2013_alt``, three more perturbed physical plants, and three
    combinations inside the issue's envelope that no other group has."""
    out = _held_out_group(
        "vault",
        VAULT_KIND,
        design,
        case,
        cea=(VAULT_CEA_SPREAD, VAULT_CEA_DRAW_SEEDS),
        fig6_seeds=VAULT_FIG6_DRAW_SEEDS,
        alt_seeds=VAULT_ALT_DRAW_SEEDS,
        physical=VAULT_PHYSICAL,
    )
    out.append(
        case(
            "vault: physical, 100 + [0, 30] ms, wind 0.7 m/s from 20 deg + gusts 0.3 m/s",
            VAULT_KIND,
            model="physical",
            link_delay_s=0.1,
            link_jitter_s=0.03,
            wind_mps=_wind(0.7, 20.0),
            gust_mps=0.3,
        )
    )
    out.append(
        case(
            "vault: cea2013 draw, 20 % loss, ~30 Hz / 10 ms mocap, navdata 0.2 m/s, wind 1.0 m/s",
            VAULT_KIND,
            plant=PlantVariant(params_file=str(design), draw_seed=6401, draw_fraction=VAULT_CEA_SPREAD),
            navdata_loss=0.2,
            at_loss=0.2,
            mocap_rate_hz=MOCAP_30HZ,
            mocap_latency_s=0.01,
            navdata_noise_std_mps=0.2,
            wind_mps=_wind(1.0, 300.0),
        )
    )
    out.append(
        case(
            "vault: paper_fig6 draw, 140 + [0, 10] ms, wind 0.6 m/s from 160 deg + gusts 0.3 m/s",
            VAULT_KIND,
            plant=PlantVariant(params_file=str(repo_path("paper_fig6")), draw_seed=6501, draw_fraction=0.1),
            link_delay_s=0.14,
            link_jitter_s=0.01,
            wind_mps=_wind(0.6, 160.0),
            gust_mps=0.3,
        )
    )
    return out

def locker_cases(design: Path, case: Callable[..., EpisodeSpec]) -> list[EpisodeSpec]:
    """The locker held-out cases (:data:`LOCKER_KIND`) for one profile: new draws, two more
    perturbed physical plants, and three combinations of a slow plant with link delay and wind
    (where the vault's run showed the latched stiff loop at its weakest, on other cases)."""
    out = _held_out_group(
        "locker",
        LOCKER_KIND,
        design,
        case,
        cea=(LOCKER_CEA_SPREAD, LOCKER_CEA_DRAW_SEEDS),
        fig6_seeds=LOCKER_FIG6_DRAW_SEEDS,
        alt_seeds=LOCKER_ALT_DRAW_SEEDS,
        physical=LOCKER_PHYSICAL,
    )
    out.append(
        case(
            "locker: physical slow attitude (-25 %), 120 + [0, 20] ms, wind 0.8 m/s from 60 deg",
            LOCKER_KIND,
            model="physical",
            plant=PhysicalVariant(mass_scale=1.0, drag_scale=0.95, attitude_bandwidth_scale=0.75),
            link_delay_s=0.12,
            link_jitter_s=0.02,
            wind_mps=_wind(0.8, 60.0),
        )
    )
    out.append(
        case(
            "locker: physical, 140 + [0, 10] ms, wind 0.9 m/s from 250 deg + gusts 0.2 m/s",
            LOCKER_KIND,
            model="physical",
            link_delay_s=0.14,
            link_jitter_s=0.01,
            wind_mps=_wind(0.9, 250.0),
            gust_mps=0.2,
        )
    )
    out.append(
        case(
            "locker: cea2013 draw, 110 + [0, 30] ms, wind 1.0 m/s from 320 deg + gusts 0.3 m/s",
            LOCKER_KIND,
            plant=PlantVariant(params_file=str(design), draw_seed=7401, draw_fraction=LOCKER_CEA_SPREAD),
            link_delay_s=0.11,
            link_jitter_s=0.03,
            wind_mps=_wind(1.0, 320.0),
            gust_mps=0.3,
        )
    )
    return out

def cellar_cases(design: Path, case: Callable[..., EpisodeSpec]) -> list[EpisodeSpec]:
    """The cellar held-out cases (:data:`CELLAR_KIND`) for one profile: new draws, three more
    perturbed physical plants, and three combinations at the edge of the issue's envelope (a
    physical plant with delay, wind and gusts; a drawn plant with 30 Hz mocap, loss and navdata
    noise; the physical plant with delay and wind along the route's long legs)."""
    out = _held_out_group(
        "cellar",
        CELLAR_KIND,
        design,
        case,
        cea=(CELLAR_CEA_SPREAD, CELLAR_CEA_DRAW_SEEDS),
        fig6_seeds=CELLAR_FIG6_DRAW_SEEDS,
        alt_seeds=CELLAR_ALT_DRAW_SEEDS,
        physical=CELLAR_PHYSICAL,
    )
    out.append(
        case(
            "cellar: physical heavy (mass +6 %), 130 + [0, 20] ms, wind 0.9 m/s from 200 deg + gusts 0.3 m/s",
            CELLAR_KIND,
            model="physical",
            plant=PhysicalVariant(mass_scale=1.06, drag_scale=1.0, attitude_bandwidth_scale=1.0),
            link_delay_s=0.13,
            link_jitter_s=0.02,
            wind_mps=_wind(0.9, 200.0),
            gust_mps=0.3,
        )
    )
    out.append(
        case(
            "cellar: cea2013 draw, ~30 Hz / 15 ms mocap, 20 % loss, 0.25 m/s navdata, wind 0.7 m/s at 30 deg",
            CELLAR_KIND,
            plant=PlantVariant(params_file=str(design), draw_seed=8401, draw_fraction=CELLAR_CEA_SPREAD),
            mocap_rate_hz=MOCAP_30HZ,
            mocap_latency_s=0.015,
            navdata_loss=0.2,
            at_loss=0.2,
            navdata_noise_std_mps=0.25,
            wind_mps=_wind(0.7, 30.0),
        )
    )
    out.append(
        case(
            "cellar: physical, 150 ms without jitter, wind 1.0 m/s from 180 deg",
            CELLAR_KIND,
            model="physical",
            link_delay_s=0.15,
            link_jitter_s=0.0,
            wind_mps=_wind(1.0, 180.0),
        )
    )
    return out


def unseen_cases(design: Path, case: Callable[..., EpisodeSpec]) -> list[EpisodeSpec]:
    """The unseen held-out cases (:data:`UNSEEN_KIND`) for one profile: new draws of the design
    model, the Fig. 6 model and ``cea2013_alt``, three more perturbed physical plants, and
    combinations of plant, wind, gusts, delay, loss and degraded sensors no other case has."""
    out = _held_out_group(
        "unseen",
        UNSEEN_KIND,
        design,
        case,
        cea=(UNSEEN_CEA_SPREAD, UNSEEN_CEA_DRAW_SEEDS),
        fig6_seeds=UNSEEN_FIG6_DRAW_SEEDS,
        alt_seeds=UNSEEN_ALT_DRAW_SEEDS,
        physical=UNSEEN_PHYSICAL,
    )
    out.append(
        case(
            "unseen: cea2013 draw, 120 + [0, 30] ms, wind 0.9 m/s from 290 deg + gusts 0.3 m/s",
            UNSEEN_KIND,
            plant=PlantVariant(params_file=str(design), draw_seed=4401, draw_fraction=0.1),
            link_delay_s=0.12,
            link_jitter_s=0.03,
            wind_mps=_wind(0.9, 290.0),
            gust_mps=0.3,
        )
    )
    out.append(
        case(
            "unseen: physical, 100 + [0, 20] ms, wind 0.7 m/s from 20 deg",
            UNSEEN_KIND,
            model="physical",
            link_delay_s=0.1,
            link_jitter_s=0.02,
            wind_mps=_wind(0.7, 20.0),
        )
    )
    out.append(
        case(
            "unseen: paper_fig6, ~30 Hz / 15 ms mocap, navdata 0.2 m/s, 15 % loss, wind 0.5 m/s from 160 deg",
            UNSEEN_KIND,
            model_file="paper_fig6",
            mocap_rate_hz=MOCAP_30HZ,
            mocap_latency_s=0.015,
            navdata_noise_std_mps=0.2,
            navdata_loss=0.15,
            at_loss=0.15,
            wind_mps=_wind(0.5, 160.0),
        )
    )
    return out


def fresh_cases(design: Path, case: Callable[..., EpisodeSpec], *, quick: bool = False) -> list[EpisodeSpec]:
    """The fresh held-out plants (:data:`FRESH_KIND`) for one profile; ``quick``: the first of each
    family. ``design`` is the profile's design model (cea2013), ``case`` names a case for the profile."""
    first = slice(0, 1) if quick else slice(None)
    out: list[EpisodeSpec] = []
    pct = f"{FRESH_CEA_SPREAD * 100:g}"
    for i, seed in enumerate(FRESH_CEA_DRAW_SEEDS[first]):
        variant = PlantVariant(params_file=str(design), draw_seed=seed, draw_fraction=FRESH_CEA_SPREAD)
        out.append(case(f"fresh: {design.stem} ±{pct} % #{i}", FRESH_KIND, plant=variant))
    fig6 = str(repo_path("paper_fig6"))
    pct = f"{FRESH_FIG6_SPREAD * 100:g}"
    for i, seed in enumerate(FRESH_FIG6_DRAW_SEEDS[first]):
        variant = PlantVariant(params_file=fig6, draw_seed=seed, draw_fraction=FRESH_FIG6_SPREAD)
        out.append(case(f"fresh: paper_fig6 ±{pct} % #{i}", FRESH_KIND, plant=variant))
    for name, physical in FRESH_PHYSICAL[first]:
        out.append(
            case(f"fresh: physical {name} ({physical.label()})", FRESH_KIND, model="physical", plant=physical)
        )
    out.append(
        case(
            f"fresh: cea2013_alt, 150 + [0, 20] ms, wind 1.0 m/s from {FRESH_WIND_HEADING_DEG:g} deg",
            FRESH_KIND,
            model_file="cea2013_alt",
            link_delay_s=0.15,
            link_jitter_s=0.02,
            wind_mps=_wind(1.0, FRESH_WIND_HEADING_DEG),
        )
    )
    return out


def aggregate_case(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One evaluation row: true-path indices (spreads), verdicts, checkpoints entered by the truth."""
    first = results[0]
    row: dict[str, Any] = {
        "case": first["case"],
        "controller": first["controller"],
        "plant": first["plant"],
        "runs": len(results),
        "seeds": [r["seed"] for r in results],
        "completed": sum(1 for r in results if r["completed"]),
    }
    for metric in ("d_mean_m", "d_max_m", "v_mean_mps", "route_time_s", "gpp"):
        s = spread((r.get("truth_indices") or {}).get(metric) for r in results)
        row[metric] = dataclasses.asdict(s) if s is not None else None

    def d_max(r: Mapping[str, Any]) -> float:
        v = (r.get("truth_indices") or {}).get("d_max_m")
        return math.inf if v is None else float(v)

    done = [r for r in results if r["completed"] and r["waypoints_reached"] == r["waypoints_total"]]
    row["stable"] = sum(1 for r in done if d_max(r) <= STABLE_D_MAX_M)
    row["target_met"] = sum(1 for r in done if d_max(r) <= TARGET_D_MAX_M)
    entered = [r.get("true_checkpoints_entered") or [] for r in results]
    row["true_checkpoints_missed"] = sum(sum(1 for e in cps if not e) for cps in entered)
    row["hover_timeouts"] = sum(int(r.get("hover_timeouts") or 0) for r in results)
    row["failsafes"] = sorted(
        {str((r.get("failsafe") or {}).get("action")) for r in results if r.get("failsafe")}
    )
    return row


def _fmt(value: Mapping[str, Any] | None, digits: int) -> str:
    if not value:
        return "–"
    if value.get("n", 1) == 1 or value["min"] == value["max"]:
        return f"{value['mean']:.{digits}f}"
    return f"{value['mean']:.{digits}f} [{value['min']:.{digits}f}, {value['max']:.{digits}f}]"


def format_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    lines = [
        "| case | plant | done | stable (d_max <= 0.5) | d_max <= 0.25 | d_mean (m) | d_max (m) "
        "| v_mean (m/s) | GPP | true path missed a circle |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        n = r["runs"]
        lines.append(
            f"| {r['case']} | {r['plant']} | {r['completed']}/{n} | {r['stable']}/{n} | "
            f"{r['target_met']}/{n} | "
            f"{_fmt(r['d_mean_m'], 3)} | {_fmt(r['d_max_m'], 3)} | {_fmt(r['v_mean_mps'], 2)} | "
            f"{_fmt(r['gpp'], 1)} | {r['true_checkpoints_missed']} |"
        )
    stable = sum(1 for r in rows if r["stable"] == r["runs"])
    met = sum(1 for r in rows if r["target_met"] == r["runs"])
    lines += ["", f"Stable: {stable}/{len(rows)} cases; d_max <= 0.25 m: {met}/{len(rows)} cases.", ""]
    return "\n".join(lines)


@dataclass(frozen=True)
class EvaluationConfig:
    out_dir: Path
    mission: str = DEFAULT_MISSION
    runs: int = 1
    quick: bool = False
    executor: Literal["local", "dask"] = "local"
    workers: int = 2
    scheduler: str | None = None
    seed: int = 2013  # not the tuning set's 2012
    profiles: tuple[str, ...] = PROFILES
    backend: Literal["lockstep", "model"] = "lockstep"  # docs/model_backend.md


def run_evaluation(config: EvaluationConfig, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Fly the evaluation set; write ``evaluation.json`` and ``evaluation.md``; return the summary."""
    say = progress or (lambda _msg: None)
    cases = evaluation_cases(config.mission, profiles=config.profiles, quick=config.quick)
    seeds = episode_seeds(config.seed, config.runs)
    jobs: list[Job] = with_backend([(spec, s) for spec in cases for s in seeds], config.backend)
    say(f"evaluation set: {len(jobs)} flights ({len(cases)} cases x {config.runs})")
    if config.executor == "dask":
        results = run_dask(jobs, config.workers, config.scheduler)
    else:
        results = run_local(jobs, config.workers)
    by_case = _group(results)
    rows = [aggregate_case(by_case[spec.case]) for spec in cases]
    summary: dict[str, Any] = {
        "mission": config.mission,
        "quick": config.quick,
        "runs": config.runs,
        "seed": config.seed,
        "stable_d_max_m": STABLE_D_MAX_M,
        "target_d_max_m": TARGET_D_MAX_M,
        "rows": rows,
        "all_stable": all(r["stable"] == r["runs"] for r in rows),
        "episodes": [{k: v for k, v in r.items() if k != "trace"} for r in results],
    }
    out = config.out_dir
    out.mkdir(parents=True, exist_ok=True)
    (out / "evaluation.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    md = f"# Evaluation set ({'quick' if config.quick else 'full'}), true path\n\n" + format_markdown(rows)
    (out / "evaluation.md").write_text(md, encoding="utf-8")
    return summary
