"""Issue 11: the evaluation set's unseen held-out cases (fixed before being flown; never in quick).

Fast tests only: the cases and their plants are checked without flying them."""

from __future__ import annotations

import pickle
from collections import Counter

import pytest

from groundstation.benchmark import EpisodeSpec
from groundstation.evaluation import (
    FRESH_KIND,
    PROFILES,
    UNSEEN_ALT_DRAW_SEEDS,
    UNSEEN_CEA_DRAW_SEEDS,
    UNSEEN_FIG6_DRAW_SEEDS,
    UNSEEN_KIND,
    UNSEEN_PHYSICAL,
    evaluation_cases,
)
from sim_backend.models.physical_variants import PhysicalVariant
from sim_backend.models.variants import PlantVariant

PER_PROFILE = len(UNSEEN_CEA_DRAW_SEEDS) + len(UNSEEN_FIG6_DRAW_SEEDS) + len(UNSEEN_ALT_DRAW_SEEDS)
PER_PROFILE += len(UNSEEN_PHYSICAL) + 3  # and the three combined cases


def test_unseen_cases_exist_for_both_profiles_and_never_in_quick() -> None:
    full = evaluation_cases()
    unseen = [c for c in full if c.description == UNSEEN_KIND]
    assert Counter(c.controller for c in unseen) == {p: PER_PROFILE for p in PROFILES}
    assert all(": unseen: " in c.case for c in unseen)
    assert not [c for c in evaluation_cases(quick=True) if c.description == UNSEEN_KIND]
    names = [c.case for c in full]
    assert len(names) == len(set(names))


def test_unseen_draws_and_plants_are_new() -> None:
    full = evaluation_cases()
    seen = [c for c in full if c.description != UNSEEN_KIND]
    unseen = [c for c in full if c.description == UNSEEN_KIND]

    def draw_seeds(cases: list[EpisodeSpec]) -> set[int]:
        return {c.plant.draw_seed for c in cases if isinstance(c.plant, PlantVariant) and c.plant.draw_seed}

    assert draw_seeds(unseen) and not draw_seeds(unseen) & draw_seeds(seen)
    old_physical = {c.plant for c in seen if isinstance(c.plant, PhysicalVariant)}
    new_physical = {c.plant for c in unseen if isinstance(c.plant, PhysicalVariant)}
    assert len(new_physical) == len(UNSEEN_PHYSICAL) and not old_physical & new_physical
    assert any(c.description == FRESH_KIND for c in seen)


def test_unseen_conditions_stay_inside_the_issues_envelope() -> None:
    # The issue's target covers wind <= 1 m/s and delay <= 150 ms: the unseen cases stay inside it.
    for c in (c for c in evaluation_cases() if c.description == UNSEEN_KIND):
        assert (c.wind_mps[0] ** 2 + c.wind_mps[1] ** 2) ** 0.5 <= 1.0 + 1e-9
        assert c.link_delay_s + c.link_jitter_s <= 0.15 + 1e-9
        assert c.navdata_loss <= 0.3 and c.at_loss <= 0.3


def test_unseen_cases_are_deterministic_and_picklable() -> None:
    a = [c for c in evaluation_cases() if c.description == UNSEEN_KIND]
    b = [c for c in evaluation_cases() if c.description == UNSEEN_KIND]
    assert a == b
    for c in a:
        if c.plant is not None:
            assert c.plant.params() == c.plant.params()
    assert pickle.loads(pickle.dumps(a)) == a


@pytest.mark.parametrize(("name", "variant"), UNSEEN_PHYSICAL)
def test_unseen_physical_plants_can_fly(name: str, variant: PhysicalVariant) -> None:
    params = variant.params()  # raises for an unliftable drone
    assert params.mass.body_kg > 0 and name
