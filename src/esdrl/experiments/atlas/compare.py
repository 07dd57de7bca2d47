"""Paired comparisons of a controller with RL in every atlas cell, Holm-corrected together.

A cell is (family, severity, policy rung). In each, a controller that uses both the policy
and ES (an *ES-DRL variant*) is compared with RL-only on the same seeds (the same seed gives
every controller the same initial state) by the report's paired difference
(:func:`esdrl.experiments.report.paired_difference`: mean and 95% Student-t half-width of
metric(variant) - metric(RL)). Its two-sided p-value is that t-interval's: t = mean / se with
se = half-width / t_{0.975, n-1}, so p < 0.05 exactly when the interval excludes 0.

Many cells are tested at once, so the p-values of every cell of the heatmap (every variant,
family, severity and rung together) are adjusted by Holm's step-down method, which keeps
the family-wise error rate at 5% under any dependence between the cells. A cell is a
*significant win* when its adjusted p < 0.05 and the mean difference is negative (lower d2
is better), a *significant loss* when positive.

Not for single-cell reporting of E0-E4 (:mod:`esdrl.experiments.report`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from esdrl.experiments.metrics import student_t_975
from esdrl.experiments.report import paired_difference

__all__ = ["ALPHA", "Comparison", "compare_cells", "holm", "paired_p_value"]

#: Family-wise error rate of the atlas's significance marks.
ALPHA = 0.05


def paired_p_value(mean: float, half: float, n: int) -> float:
    """Two-sided p of a paired t-test, from the mean difference and its 95% half-width.

    A zero-variance difference is p = 1 if it is 0 and p = 0 otherwise; fewer than two
    pairs give NaN.

    >>> round(paired_p_value(1.0, student_t_975(9), 10), 6)  # t = 1 on 9 df
    0.343436
    """
    if n < 2 or not (math.isfinite(mean) and math.isfinite(half)):
        return math.nan
    if half == 0.0:
        return 1.0 if mean == 0.0 else 0.0
    from scipy import stats

    se = half / student_t_975(n - 1)
    return float(2.0 * stats.t.sf(abs(mean) / se, n - 1))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (NaN stays NaN and is not counted as a test).

    With the m finite p-values sorted, p_(1) <= ... <= p_(m), the adjusted value of p_(i)
    is max_{j <= i} min(1, (m - j + 1) p_(j)) (Holm 1979); rejecting adjusted p < alpha
    keeps the family-wise error rate at alpha.

    >>> holm([0.01, 0.04, 0.03, 0.005])
    [0.03, 0.06, 0.06, 0.02]
    """
    idx = sorted((i for i, p in enumerate(pvalues) if math.isfinite(p)),
                 key=lambda i: pvalues[i])
    m = len(idx)
    out = [math.nan] * len(pvalues)
    running = 0.0
    for rank, i in enumerate(idx):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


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
            d, h, n = paired_difference(pair, c, "rl", metric)
            seeds = ({r["seed"] for r in pair if r["controller"] == c}
                     & {r["seed"] for r in pair if r["controller"] == "rl"})
            wins = sum(1 for r in pair if r["controller"] == c and r["seed"] in seeds
                       and r["success"])
            rl_wins = sum(1 for r in pair if r["controller"] == "rl" and r["seed"] in seeds
                          and r["success"])
            raw.append((c, key, d, h, n, paired_p_value(d, h, n), wins, rl_wins))
    adjusted = holm([x[5] for x in raw])
    return [
        Comparison(family=key[0], severity=key[1], policy=key[2], controller=c,
                   metric=metric_of[key[0]], mean=d, half=h, n=n, p=p, p_holm=ph,
                   successes=w, rl_successes=rw)
        for (c, key, d, h, n, p, w, rw), ph in zip(raw, adjusted, strict=True)
    ]
