"""What every recipe's config shares: :class:`RecipeConfig`, how its episodes run and its size.

``ReproduceConfig``, ``AtlasConfig`` and ``OptunaSweepConfig`` are each a
:class:`RecipeConfig` with fields of its own: the run options handed to the runner
(``run``), and the run's size (seeds per cell, the first of them, a horizon cap), checked
here once.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

from esdrl.experiments.runner import RunOptions
from esdrl.experiments.specs import EVAL_SEED0, eval_seeds

__all__ = ["RecipeConfig", "refuse_duplicates"]


def refuse_duplicates(config: object, fields: Iterable[str], counted: str) -> None:
    """Refuse a config whose listed ``fields`` name something twice: one line naming the
    field and the repeated values, and what would go wrong (``counted``, e.g. "a cell would
    count twice"). Every recipe's config calls it first in ``__post_init__``."""
    for name in fields:
        vals = list(getattr(config, name) or ())
        dup = sorted({v for v in vals if vals.count(v) > 1})
        if dup:
            raise ValueError(f"{name} {dup} given more than once ({counted})")


@dataclass(frozen=True, kw_only=True)
class RecipeConfig:
    """The fields every recipe's config has, keywords only; ``run.json`` records them after
    the recipe's own, the run options flat and without the Ray address."""

    run: RunOptions = field(default_factory=RunOptions)
    """How the episodes run (jobs, backend, progress), handed to the runner."""
    seeds: int | None = None
    """Evaluation seeds per cell; None: the recipe's default (:meth:`default_seeds`)."""
    first_seed: int = EVAL_SEED0
    """The first evaluation seed: a cell runs seeds first_seed .. first_seed + seeds - 1."""
    max_horizon: int | None = None
    """Cut every horizon to this (tests, quick checks)."""

    def __post_init__(self) -> None:
        if self.max_horizon is not None and self.max_horizon < 1:
            raise ValueError(f"max_horizon must be >= 1, got {self.max_horizon!r}")
        if self.default_seeds():
            self.eval_seeds()  # a bad count or first seed, a range into the sweep's: refused

    def default_seeds(self) -> int:
        """Seeds per cell when ``seeds`` is None (full or quick); 0: the recipe runs no
        evaluation seeds (the sweep, whose seeds come from its rungs)."""
        return 0

    @property
    def n_seeds(self) -> int:
        """Seeds per cell: ``seeds`` if given, else the recipe's default."""
        return self.seeds if self.seeds is not None else self.default_seeds()

    def eval_seeds(self) -> list[int]:
        """The evaluation seeds every cell runs (:func:`esdrl.experiments.specs.eval_seeds`:
        a range overlapping the sweep's seeds is refused)."""
        return eval_seeds(self.n_seeds, self.first_seed)

    def to_dict(self) -> dict[str, Any]:
        """The config as ``run.json`` records it: the recipe's own fields, then the run
        options (without the Ray address) and the size fields."""
        d = asdict(self)
        del d["run"]
        size = {k: d.pop(k) for k in ("seeds", "first_seed", "max_horizon")}
        return {**d, **self.run.to_dict(), **size}
