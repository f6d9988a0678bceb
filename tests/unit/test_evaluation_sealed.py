"""Issue 11: the evaluation set's last held-out groups.

Sealed (session 5), vault and locker (session 6), cellar (session 7).

Each was fixed before it was flown and is never in quick. Fast tests only: the cases and their
plants are checked without flying them."""

from __future__ import annotations

import pickle
from collections import Counter
from dataclasses import dataclass

import pytest

from groundstation.benchmark import EpisodeSpec
from groundstation.evaluation import (
    CELLAR_ALT_DRAW_SEEDS,
    CELLAR_CEA_DRAW_SEEDS,
    CELLAR_FIG6_DRAW_SEEDS,
    CELLAR_KIND,
    CELLAR_PHYSICAL,
    LOCKER_ALT_DRAW_SEEDS,
    LOCKER_CEA_DRAW_SEEDS,
    LOCKER_FIG6_DRAW_SEEDS,
    LOCKER_KIND,
    LOCKER_PHYSICAL,
    PROFILES,
    SEALED_ALT_DRAW_SEEDS,
    SEALED_CEA_DRAW_SEEDS,
    SEALED_FIG6_DRAW_SEEDS,
    SEALED_KIND,
    SEALED_PHYSICAL,
    UNSEEN_KIND,
    VAULT_ALT_DRAW_SEEDS,
    VAULT_CEA_DRAW_SEEDS,
    VAULT_FIG6_DRAW_SEEDS,
    VAULT_KIND,
    VAULT_PHYSICAL,
    evaluation_cases,
)
from sim_backend.models.physical_variants import PhysicalVariant
from sim_backend.models.variants import PlantVariant


@dataclass(frozen=True)
class Group:
    tag: str
    kind: str
    draws: int
    physical: tuple[tuple[str, PhysicalVariant], ...]
    older: tuple[str, ...]  # the kinds written before it (its plants must be new to them)

    @property
    def per_profile(self) -> int:
        return self.draws + len(self.physical) + 3  # and the three combined cases


SEALED = Group(
    "sealed",
    SEALED_KIND,
    len(SEALED_CEA_DRAW_SEEDS) + len(SEALED_FIG6_DRAW_SEEDS) + len(SEALED_ALT_DRAW_SEEDS),
    SEALED_PHYSICAL,
    (UNSEEN_KIND,),
)
VAULT = Group(
    "vault",
    VAULT_KIND,
    len(VAULT_CEA_DRAW_SEEDS) + len(VAULT_FIG6_DRAW_SEEDS) + len(VAULT_ALT_DRAW_SEEDS),
    VAULT_PHYSICAL,
    (UNSEEN_KIND, SEALED_KIND),
)
LOCKER = Group(
    "locker",
    LOCKER_KIND,
    len(LOCKER_CEA_DRAW_SEEDS) + len(LOCKER_FIG6_DRAW_SEEDS) + len(LOCKER_ALT_DRAW_SEEDS),
    LOCKER_PHYSICAL,
    (UNSEEN_KIND, SEALED_KIND, VAULT_KIND),
)
CELLAR = Group(
    "cellar",
    CELLAR_KIND,
    len(CELLAR_CEA_DRAW_SEEDS) + len(CELLAR_FIG6_DRAW_SEEDS) + len(CELLAR_ALT_DRAW_SEEDS),
    CELLAR_PHYSICAL,
    (UNSEEN_KIND, SEALED_KIND, VAULT_KIND, LOCKER_KIND),
)
GROUPS = pytest.mark.parametrize("group", [SEALED, VAULT, LOCKER, CELLAR], ids=lambda g: g.tag)


@GROUPS
def test_held_out_cases_exist_for_both_profiles_and_never_in_quick(group: Group) -> None:
    full = evaluation_cases()
    held = [c for c in full if c.description == group.kind]
    assert Counter(c.controller for c in held) == {p: group.per_profile for p in PROFILES}
    assert all(f": {group.tag}: " in c.case for c in held)
    assert not [c for c in evaluation_cases(quick=True) if c.description == group.kind]
    names = [c.case for c in full]
    assert len(names) == len(set(names))


@GROUPS
def test_held_out_draws_and_plants_are_new(group: Group) -> None:
    full = evaluation_cases()
    seen = [c for c in full if c.description != group.kind]
    held = [c for c in full if c.description == group.kind]

    def draw_seeds(cases: list[EpisodeSpec]) -> set[int]:
        return {c.plant.draw_seed for c in cases if isinstance(c.plant, PlantVariant) and c.plant.draw_seed}

    assert draw_seeds(held) and not draw_seeds(held) & draw_seeds(seen)
    old_physical = {c.plant for c in seen if isinstance(c.plant, PhysicalVariant)}
    new_physical = {c.plant for c in held if isinstance(c.plant, PhysicalVariant)}
    assert {p for _, p in group.physical} <= new_physical and not old_physical & new_physical
    for kind in group.older:
        assert any(c.description == kind for c in seen)


@GROUPS
def test_held_out_conditions_stay_inside_the_issues_envelope(group: Group) -> None:
    # The issue's target covers wind <= 1 m/s and delay <= 150 ms: the held-out cases stay inside it.
    # The wind's components are rounded to 0.1 mm/s, so its norm may exceed 1 m/s by that much.
    for c in (c for c in evaluation_cases() if c.description == group.kind):
        assert (c.wind_mps[0] ** 2 + c.wind_mps[1] ** 2) ** 0.5 <= 1.0 + 1e-4
        assert c.link_delay_s + c.link_jitter_s <= 0.15 + 1e-9
        assert c.navdata_loss <= 0.3 and c.at_loss <= 0.3


@GROUPS
def test_held_out_cases_are_deterministic_and_picklable(group: Group) -> None:
    a = [c for c in evaluation_cases() if c.description == group.kind]
    assert a == [c for c in evaluation_cases() if c.description == group.kind]
    for c in a:
        if c.plant is not None:
            assert c.plant.params() == c.plant.params()
    assert pickle.loads(pickle.dumps(a)) == a


ALL_PHYSICAL = SEALED_PHYSICAL + VAULT_PHYSICAL + LOCKER_PHYSICAL + CELLAR_PHYSICAL


@pytest.mark.parametrize(("name", "variant"), ALL_PHYSICAL)
def test_held_out_physical_plants_can_fly(name: str, variant: PhysicalVariant) -> None:
    params = variant.params()  # raises for an unliftable drone
    assert params.mass.body_kg > 0 and name
