"""A sweep's studies: its config, the journal they live in, their samplers.

All studies of a sweep live in one Optuna JournalStorage file, ``OUT/optuna.journal``
(:data:`JOURNAL_FILE`), locked per write, so rerunning the same command resumes and several
workers (processes, or machines sharing ``OUT``) run trials of the same studies.

* **Sampler**: TPE (independent, seeded per trial from ``seed``, the study's name and the
  number of finished trials, so one worker with a fixed seed repeats its suggestions), or
  ``grid``: Optuna's GridSampler over the documented old grids
  (:data:`esdrl.experiments.sweep.spaces.OLD_GRIDS`).
* **Start**: with TPE, each new study's first trial is the committed setting, so the new
  choice and the old one are compared on the same seeds; for an adaptation law without a
  committed entry in ``ADAPT_SETTINGS``, its defaults (what the composed controllers run
  until then; ``committed`` = ``"defaults"`` in the results).
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from esdrl.experiments.recipe import RecipeConfig, refuse_duplicates
from esdrl.experiments.specs import EVAL_SEED0, SWEEP_SEED0
from esdrl.experiments.sweep.spaces import (
    ADAPT_KINDS,
    DEFAULT_RUNGS,
    DEFAULT_TRIALS,
    KINDS,
    OBJECTIVE,
    OLD_GRIDS,
    TASK_KEYS,
    committed_params,
    grid_size,
    studies,
    study_keys,
    study_name,
)
from esdrl.rl.seeding import check_seed

__all__ = ["JOURNAL_FILE", "OptunaSweepConfig", "create_studies", "finished_trials", "make_sampler",
           "open_journal"]

JOURNAL_FILE = "optuna.journal"
#: What every study minimises (:func:`esdrl.experiments.sweep.spaces.objective_value`).
OBJECTIVE_NAME = "tuning-cells-delta-vs-rl"


@dataclass(frozen=True)
class OptunaSweepConfig(RecipeConfig):
    """What ``esdrl sweep`` runs (validated at construction). Its ``run`` options: ``jobs``
    worker processes share the studies, each running its trials' episodes on ``backend``.
    It runs no evaluation seeds (the sweep seeds come from ``rungs``): ``seeds`` stays None
    and ``first_seed`` the default."""

    keys: tuple[str, ...] = tuple(OBJECTIVE)
    kinds: tuple[str, ...] = tuple(k for k in KINDS if k not in ADAPT_KINDS)
    """Default: every ES kind; the adaptation kinds (``adapt-id``, ``adapt-es-frame``) run
    when named, as the composed controllers are planned by the atlas only when named."""
    sampler: str = "tpe"
    """``"tpe"`` or ``"grid"`` (the documented old grid, every point)."""
    seed: int = 0
    """Seed of the samplers (not of the episodes: those use the sweep seeds)."""
    trials: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_TRIALS))
    """Trial budget per study, by scenario, or by task key for the adaptation kinds
    (:data:`~esdrl.experiments.sweep.spaces.TASK_KEYS`; TPE; the grid sampler runs its
    grid)."""
    families: tuple[str, ...] | None = None
    """Tuning families to judge settings on (default: every tuning family of each key); a
    held-out family is refused: nothing is ever chosen on one."""
    rungs: tuple[int, ...] = DEFAULT_RUNGS
    """Cumulative sweep seeds per rung (each rung runs every cell of the study's key)."""
    reduction_factor: int = 3
    n_startup_trials: int = 10
    """TPE's random trials before it models the objective."""
    max_minutes: float | None = None
    """Stop cleanly after this much wall-clock (the sweep resumes from the journal)."""
    policy_push: str | None = None
    policy_pnp: str | None = None
    start_from_committed: bool = True
    """TPE: the committed setting (:data:`esdrl.experiments.settings.ES_SETTINGS`, the other
    reading's from ``ALT_READING_SETTINGS``) is each new study's first trial, so the new
    choice and the old one are compared on the same seeds (``vs_committed`` in the results;
    the first trial is never pruned)."""

    def __post_init__(self) -> None:
        refuse_duplicates(self, ("keys", "kinds", "rungs"), "a study would run twice")
        bad = [k for k in self.keys if k not in OBJECTIVE]
        if bad or not self.keys:
            raise ValueError(f"scenarios {list(bad) or '(none)'} unknown; known: "
                             f"{','.join(OBJECTIVE)}")
        bad = [k for k in self.kinds if k not in KINDS]
        if bad or not self.kinds:
            raise ValueError(f"kinds {list(bad) or '(none)'} unknown; known: {','.join(KINDS)}")
        if self.families is not None:
            from esdrl.experiments.families import FAMILIES, SPLIT

            bad = [f for f in self.families if f not in FAMILIES]
            if bad or not self.families:
                raise ValueError(f"families {list(bad) or '(none)'} unknown; known tuning "
                                 f"families: {[f for f in FAMILIES if SPLIT[f] == 'tuning']}")
            held = [f for f in self.families if SPLIT[f] != "tuning"]
            if held:
                raise ValueError(f"families {held} are held out: settings are never chosen "
                                 "on a held-out family (esdrl.experiments.families.SPLIT)")
        if self.sampler not in ("tpe", "grid"):
            raise ValueError(f"sampler must be 'tpe' or 'grid', got {self.sampler!r}")
        if self.sampler == "grid" and (nogrid := [k for k in self.kinds if k not in OLD_GRIDS]):
            raise ValueError(f"sampler 'grid' runs the old grids; kinds {nogrid} never had one")
        check_seed("seed", self.seed)
        for key, n in self.trials.items():
            if key not in DEFAULT_TRIALS or not isinstance(n, int) or n < 1:
                raise ValueError(f"trials[{key!r}] = {n!r}: need a known scenario and N >= 1")
        if self.reduction_factor < 2:
            raise ValueError(f"reduction_factor must be >= 2, got {self.reduction_factor!r}")
        r = self.rungs
        if not r or any(b <= a for a, b in itertools.pairwise(r)) or r[0] < 1:
            raise ValueError(f"rungs must be increasing seed counts >= 1, got {r!r}")
        for i, n in enumerate(r):  # SuccessiveHalvingPruner decides rung i at r0 * eta^i
            if n < r[0] * self.reduction_factor ** i:
                raise ValueError(
                    f"rungs {r!r}: rung {i} has {n} seeds, fewer than rungs[0] * "
                    f"reduction_factor^{i} = {r[0] * self.reduction_factor ** i}")
        if self.n_startup_trials < 0:
            raise ValueError(f"n_startup_trials must be >= 0, got {self.n_startup_trials!r}")
        m = self.max_minutes
        if m is not None and not (math.isfinite(m) and m > 0):
            raise ValueError(f"max_minutes must be a finite number > 0, got {m!r}")
        if self.seeds is not None:
            raise ValueError(f"seeds come from rungs in a sweep; seeds must be None, got "
                             f"{self.seeds!r}")
        if self.first_seed != EVAL_SEED0:
            raise ValueError(f"a sweep runs the sweep seeds from {SWEEP_SEED0}; first_seed "
                             f"is for evaluation seeds, got {self.first_seed!r}")
        super().__post_init__()

    def studies(self) -> list[tuple[str, str]]:
        """(study key, kind) of every study (:func:`esdrl.experiments.sweep.spaces.studies`:
        an adaptation kind once per task, under its task key)."""
        return studies(self.keys, self.kinds)

    def study_keys(self) -> list[str]:
        """The keys of :meth:`studies`, each once: settings keys and task keys."""
        return study_keys(self.keys, self.kinds)

    def budget(self, key: str, kind: str) -> int:
        if self.sampler == "grid":
            return grid_size(kind)
        return self.trials.get(key, DEFAULT_TRIALS[key])


def make_sampler(cfg: OptunaSweepConfig, name: str, kind: str, n_done: int,
                 worker: int = 0) -> Any:
    """TPE seeded by (seed, study, finished trials): the same history gives the same
    suggestion, also after a resume. The grid sampler's seed only orders its grid."""
    import numpy as np
    import optuna

    # With several workers, the worker's index too: two workers asking at the same moment
    # must not get the same suggestion (and share an episode folder).
    seed = int(np.random.SeedSequence(
        [cfg.seed, zlib.crc32(name.encode()), n_done, *([worker] if worker else [])]
    ).generate_state(1)[0])
    if cfg.sampler == "grid":  # one seed for all: it fixes the grid's shuffled order
        return optuna.samplers.GridSampler(
            {a: list(v) for a, v in OLD_GRIDS[kind].items()}, seed=cfg.seed)
    return optuna.samplers.TPESampler(
        seed=seed, n_startup_trials=cfg.n_startup_trials, multivariate=False,
        constant_liar=cfg.run.jobs > 1)


def open_journal(out: Path) -> Any:
    """The sweep's journal in ``out``."""
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return JournalStorage(JournalFileBackend(str(out / JOURNAL_FILE)))


def create_studies(journal: Any, cfg: OptunaSweepConfig) -> list[tuple[str, str, str]]:
    """Create (or load) every (scenario, kind) study; returns (name, scenario, kind)s."""
    import optuna

    from esdrl.experiments.settings import ADAPT_SETTINGS, ES_SETTINGS_VERSION

    out = []
    for key, kind in cfg.studies():
        name = study_name(key, kind)
        study = optuna.create_study(study_name=name, storage=journal, direction="minimize",
                                    load_if_exists=True)
        attrs = {"scenario": key, "kind": kind, "sampler": cfg.sampler,
                 "objective": OBJECTIVE_NAME}
        have = study.user_attrs
        for a, val in attrs.items():
            if a in have and have[a] != val:
                raise ValueError(
                    f"study {name!r} in the journal was made with {a}={have[a]!r}, not "
                    f"{val!r}; use another --out")
            study.set_user_attr(a, val)
        committed = committed_params(key, kind)
        if (cfg.sampler == "tpe" and cfg.start_from_committed and committed is not None
                and not study.get_trials(deepcopy=False)):
            # An adaptation law's reference: the committed entry, or its defaults.
            version = ES_SETTINGS_VERSION if key not in TASK_KEYS or any(
                KINDS[kind].law in per for per in ADAPT_SETTINGS.values()) else "defaults"
            study.enqueue_trial(committed, user_attrs={
                "committed": True, "settings_version": version})
        out.append((name, key, kind))
    return out


def finished_trials(trials: Sequence[Any]) -> int:
    """Trials that are done: complete, pruned, or failed on their own (not cut short by
    the sweep's stop, which queues them again)."""
    return sum(t.state.name in ("COMPLETE", "PRUNED") or (
        t.state.name == "FAIL" and not t.user_attrs.get("interrupted")) for t in trials)
