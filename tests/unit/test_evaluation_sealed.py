"""Issue 11: the evaluation set's sealed held-out cases (session 5; fixed before being flown, never in quick).

Fast tests only: the cases and their plants are checked without flying them."""

from __future__ import annotations

import pickle
from collections import Counter

import pytest

from groundstation.benchmark import EpisodeSpec
from groundstation.evaluation import (
    PROFILES,
    SEALED_ALT_DRAW_SEEDS,
    SEALED_CEA_DRAW_SEEDS,
    SEALED_FIG6_DRAW_SEEDS,
    SEALED_KIND,
    SEALED_PHYSICAL,
    UNSEEN_KIND,
    evaluation_cases,
)
from sim_backend.models.physical_variants import PhysicalVariant
from sim_backend.models.variants import PlantVariant

PER_PROFILE = len(SEALED_CEA_DRAW_SEEDS) + len(SEALED_FIG6_DRAW_SEEDS) + len(SEALED_ALT_DRAW_SEEDS)
PER_PROFILE += len(SEALED_PHYSICAL) + 3  # and the three combined cases


def test_sealed_cases_exist_for_both_profiles_and_never_in_quick() -> None:
    full = evaluation_cases()
    sealed = [c for c in full if c.description == SEALED_KIND]
    assert Counter(c.controller for c in sealed) == {p: PER_PROFILE for p in PROFILES}
    assert all(": sealed: " in c.case for c in sealed)
    assert not [c for c in evaluation_cases(quick=True) if c.description == SEALED_KIND]
    names = [c.case for c in full]
    assert len(names) == len(set(names))


def test_sealed_draws_and_plants_are_new() -> None:
    full = evaluation_cases()
    seen = [c for c in full if c.description != SEALED_KIND]
    sealed = [c for c in full if c.description == SEALED_KIND]

    def draw_seeds(cases: list[EpisodeSpec]) -> set[int]:
        return {c.plant.draw_seed for c in cases if isinstance(c.plant, PlantVariant) and c.plant.draw_seed}

    assert draw_seeds(sealed) and not draw_seeds(sealed) & draw_seeds(seen)
    old_physical = {c.plant for c in seen if isinstance(c.plant, PhysicalVariant)}
    new_physical = {c.plant for c in sealed if isinstance(c.plant, PhysicalVariant)}
    assert len(new_physical) == len(SEALED_PHYSICAL) and not old_physical & new_physical
    assert any(c.description == UNSEEN_KIND for c in seen)


def test_sealed_conditions_stay_inside_the_issues_envelope() -> None:
    # The issue's target covers wind <= 1 m/s and delay <= 150 ms: the sealed cases stay inside it.
    # The wind's components are rounded to 0.1 mm/s, so its norm may exceed 1 m/s by that much.
    for c in (c for c in evaluation_cases() if c.description == SEALED_KIND):
        assert (c.wind_mps[0] ** 2 + c.wind_mps[1] ** 2) ** 0.5 <= 1.0 + 1e-4
        assert c.link_delay_s + c.link_jitter_s <= 0.15 + 1e-9
        assert c.navdata_loss <= 0.3 and c.at_loss <= 0.3


def test_sealed_cases_are_deterministic_and_picklable() -> None:
    a = [c for c in evaluation_cases() if c.description == SEALED_KIND]
    assert a == [c for c in evaluation_cases() if c.description == SEALED_KIND]
    for c in a:
        if c.plant is not None:
            assert c.plant.params() == c.plant.params()
    assert pickle.loads(pickle.dumps(a)) == a


@pytest.mark.parametrize(("name", "variant"), SEALED_PHYSICAL)
def test_sealed_physical_plants_can_fly(name: str, variant: PhysicalVariant) -> None:
    params = variant.params()  # raises for an unliftable drone
    assert params.mass.body_kg > 0 and name
