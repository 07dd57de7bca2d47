"""Paired comparisons of a controller with RL in every atlas cell, Holm-corrected together.

A cell is (family, severity, policy rung). In each, a controller that uses both the policy
and ES (an *ES-DRL variant*) is compared with RL-only on the same seeds (the same seed gives
every controller the same initial state) by the report's paired difference
(:func:`esdrl.experiments.metrics.paired_records`: mean and 95% Student-t half-width of
metric(variant) - metric(RL), and the paired t-test's two-sided p-value, so p < 0.05
exactly when the interval excludes 0).

Many cells are tested at once, so the p-values of every cell of the heatmap (every variant,
family, severity and rung together) are adjusted by Holm's step-down method, which keeps
the family-wise error rate at 5% under any dependence between the cells
(:func:`esdrl.stats.holm`, the one implementation the report uses too). A cell is a
*significant win* when its adjusted p < 0.05 and the mean difference is negative (lower d2
is better), a *significant loss* when positive.

Not for single-cell reporting of E0-E4 (:mod:`esdrl.experiments.report`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from esdrl.experiments.metrics import paired_records
from esdrl.stats import holm

__all__ = ["ALPHA", "Comparison", "compare_cells", "holm"]

#: Family-wise error rate of the atlas's significance marks.
ALPHA = 0.05


@dataclass(frozen=True)
class Comparison:
    """One cell's paired comparison of ``controller`` with RL on ``metric`` (metres)."""

    family: str
    severity: str
    policy: str
    controller: str
    metric: str
    mean: float
    half: float
    n: int
    p: float
    p_holm: float
    successes: int
    rl_successes: int

    @property
    def significant(self) -> bool:
        return math.isfinite(self.p_holm) and self.p_holm < ALPHA

    @property
    def outcome(self) -> str:
        """``"win"``, ``"loss"`` or ``"none"`` (not significant after Holm)."""
        if not self.significant:
            return "none"
        return "win" if self.mean < 0 else "loss"

    def to_dict(self) -> dict[str, Any]:
        return {
            "family": self.family, "severity": self.severity, "policy": self.policy,
            "controller": self.controller, "metric": self.metric,
            "mean_difference": _f(self.mean), "half_width": _f(self.half), "n": self.n,
            "p": _f(self.p), "p_holm": _f(self.p_holm), "outcome": self.outcome,
            "successes": self.successes, "rl_successes": self.rl_successes,
        }


def _f(x: float) -> float | None:
    return x if math.isfinite(x) else None


def compare_cells(
    rows: Sequence[Mapping[str, Any]], variants: Sequence[str],
    metric_of: Mapping[str, str],
) -> list[Comparison]:
    """Every (variant, family, severity, policy) cell against RL, Holm-adjusted together.

    ``rows`` are atlas records (keys family, severity, policy, controller, seed, success
    and the metric); ``metric_of`` maps family -> metric.
    """
    cells: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        if r["controller"] == "es":
            continue  # ES-only uses no policy: it has no rung to pair with
        cells.setdefault((r["family"], r["severity"], r["policy"]), []).append(r)
    raw: list[tuple[str, tuple[str, str, str], float, float, int, float, int, int]] = []
    for c in variants:
        for key, rs in cells.items():
            pair = [r for r in rs if r["controller"] in (c, "rl")]
            if not any(r["controller"] == c for r in pair):
                continue
            metric = metric_of[key[0]]
            t = paired_records(pair, c, "rl", metric)
            d, h, n = t.mean, t.half, t.n
            seeds = ({r["seed"] for r in pair if r["controller"] == c}
                     & {r["seed"] for r in pair if r["controller"] == "rl"})
            wins = sum(1 for r in pair if r["controller"] == c and r["seed"] in seeds
                       and r["success"])
            rl_wins = sum(1 for r in pair if r["controller"] == "rl" and r["seed"] in seeds
                          and r["success"])
            raw.append((c, key, d, h, n, t.p, wins, rl_wins))
    adjusted = holm([x[5] for x in raw])
    return [
        Comparison(family=key[0], severity=key[1], policy=key[2], controller=c,
                   metric=metric_of[key[0]], mean=d, half=h, n=n, p=p, p_holm=ph,
                   successes=w, rl_successes=rw)
        for (c, key, d, h, n, p, w, rw), ph in zip(raw, adjusted, strict=True)
    ]
