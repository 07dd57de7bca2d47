"""The experiments' definitions (esdrl.experiments.specs): every experiment's variants, and
seeds: evaluation seeds, a run's first seed, and the sweep's seeds kept apart."""

from __future__ import annotations

import pytest

from esdrl.control import ESParams
from esdrl.experiments import ReproduceConfig
from esdrl.experiments.settings import ES_SETTINGS
from esdrl.experiments.specs import (
    EXPERIMENTS,
    SWEEP_SEED0,
    SWEEP_SEED_END,
    eval_seeds,
    experiment_variants,
    sweep_seeds,
)


def test_sweep_seeds_are_disjoint_from_evaluation_seeds() -> None:
    assert not set(eval_seeds(1000)) & set(sweep_seeds(100))
    with pytest.raises(ValueError, match="overlap"):
        eval_seeds(3, sweep_seeds(1)[0] - 1)


def test_first_seed_gives_that_seed_range_and_a_range_into_the_sweeps_is_refused() -> None:
    assert eval_seeds(3, 5_000_000) == [5_000_000, 5_000_001, 5_000_002]
    assert eval_seeds(2) == [0, 1]
    assert eval_seeds(5, SWEEP_SEED0 - 5)[-1] == SWEEP_SEED0 - 1  # up to the sweep's, not in
    assert eval_seeds(1, SWEEP_SEED_END) == [SWEEP_SEED_END]
    for first, n in ((SWEEP_SEED0 - 4, 5), (SWEEP_SEED0 + 17, 3), (SWEEP_SEED_END - 1, 2),
                     (0, SWEEP_SEED0 + 1)):
        with pytest.raises(ValueError, match=rf"first_seed {first} with {n} seeds .* overlap "
                                             rf"the sweep's seeds {SWEEP_SEED0}\.\."):
            eval_seeds(n, first)
    with pytest.raises(ValueError, match="first_seed must be >= 0"):
        eval_seeds(3, -1)
    with pytest.raises(ValueError, match="overlap the sweep's seeds"):
        ReproduceConfig(seeds=5, first_seed=SWEEP_SEED0 - 2).eval_seeds()


def test_every_experiment_has_variants_with_a_committed_es_setting() -> None:
    variants = experiment_variants(EXPERIMENTS)
    assert {v.experiment for v in variants} == set(EXPERIMENTS)
    for v in variants:
        assert v.settings_key in ES_SETTINGS
        for kind in ("es-drl", "es"):
            ESParams.from_dict(ES_SETTINGS[v.settings_key][kind])
