"""The one way the experiments compare two arms: paired over seeds, Holm-corrected, one vocabulary.

An *arm* is the episodes of one controller (with one policy) in one *cell* (an experiment
cell of ``reproduce``, a (family, severity, rung) cell of the atlas). Two arms are compared
on one metric by the paired difference ``metric(a) - metric(b)`` over the seeds both have
(the same seed gives every controller the same initial state): its mean and 95%
Student-t interval and the paired t-test's two-sided p-value (:func:`esdrl.stats.paired_test`,
so p < 0.05 exactly when the interval excludes 0). Lower is better: every metric compared
is a distance.

A list of comparisons is one *family* of tests: their p-values are adjusted together by
Holm's step-down method (:func:`holm_adjust`, on :func:`esdrl.stats.holm`), which keeps the
family-wise error rate at :data:`ALPHA` under any dependence between the tests. The
outcome of a comparison is one of :data:`OUTCOMES`:

* ``"win"``: arm a is significantly better (adjusted p < ALPHA, negative difference);
* ``"loss"``: arm b is significantly better (adjusted p < ALPHA, positive difference);
* ``"none"``: the difference is not significant after Holm's correction.

The report, the atlas's heatmap and its domain-randomisation questions all use these.
Not for formatting (:mod:`esdrl.experiments.palette`) or for deciding what to compare
(the recipes' ``claims`` modules).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from esdrl.stats import PairedTest, holm, paired_test

__all__ = ["ALPHA", "OUTCOMES", "Comparison", "Outcome", "holm_adjust", "paired",
           "paired_records"]

#: Family-wise error rate of every list of tests (Holm's correction within the list).
ALPHA = 0.05

Outcome = Literal["win", "loss", "none"]
OUTCOMES: tuple[Outcome, ...] = ("win", "loss", "none")


def _value(r: Mapping[str, Any], metric: str) -> float:
    v = r.get(metric)
    return math.nan if v is None else float(v)


def _pair(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], metric: str
          ) -> tuple[PairedTest, tuple[int, int]]:
    va = {r["seed"]: _value(r, metric) for r in a}
    vb = {r["seed"]: _value(r, metric) for r in b}
    common = sorted(set(va) & set(vb))
    seeds = set(common)
    wins = (sum(1 for r in a if r["seed"] in seeds and r.get("success")),
            sum(1 for r in b if r["seed"] in seeds and r.get("success")))
    return paired_test([va[s] for s in common], [vb[s] for s in common]), wins


def paired_records(
    records: Sequence[Mapping[str, Any]], a: str, b: str, metric: str
) -> PairedTest:
    """:func:`esdrl.stats.paired_test` of controller ``a`` against ``b`` on ``metric``,
    pairing episode records by seed (seeds only one of them has are left out)."""
    return _pair([r for r in records if r["controller"] == a],
                 [r for r in records if r["controller"] == b], metric)[0]


@dataclass(frozen=True)
class Comparison:
    """``metric(a) - metric(b)`` paired over seeds in one cell (metres: lower is better).

    ``where`` names the cell (e.g. experiment and variant, or family, severity and policy);
    ``a`` and ``b`` the arms (controller names, or arm labels); ``successes`` counts the
    successes of a and of b over the paired seeds. ``p_holm`` is NaN until the comparison
    is adjusted within its family (:func:`holm_adjust`).
    """

    where: Mapping[str, Any]
    a: str
    b: str
    metric: str
    test: PairedTest
    successes: tuple[int, int] = (0, 0)
    p_holm: float = field(default=math.nan)

    @property
    def mean(self) -> float:
        return self.test.mean

    @property
    def half(self) -> float:
        return self.test.half

    @property
    def n(self) -> int:
        return self.test.n

    @property
    def p(self) -> float:
        return self.test.p

    @property
    def significant(self) -> bool:
        return math.isfinite(self.p_holm) and self.p_holm < ALPHA

    @property
    def outcome(self) -> Outcome:
        """``"win"`` (a better), ``"loss"`` (b better) or ``"none"`` (not significant)."""
        if not self.significant:
            return "none"
        return "win" if self.test.mean < 0 else "loss"

    def numbers(self) -> dict[str, Any]:
        """The test as JSON fields (a non-finite number is null)."""
        return {"metric": self.metric, "mean_difference": _f(self.mean),
                "half_width": _f(self.half), "n": self.n, "p": _f(self.p),
                "p_holm": _f(self.p_holm), "outcome": self.outcome}


def _f(x: float) -> float | None:
    return x if math.isfinite(x) else None


def paired(where: Mapping[str, Any], a: str, b: str, metric: str,
           a_records: Sequence[Mapping[str, Any]], b_records: Sequence[Mapping[str, Any]],
           ) -> Comparison:
    """Arm ``a``'s records against arm ``b``'s on ``metric``, paired by seed (not yet
    adjusted: see :func:`holm_adjust`)."""
    test, wins = _pair(a_records, b_records, metric)
    return Comparison(where=where, a=a, b=b, metric=metric, test=test, successes=wins)


def holm_adjust(family: Sequence[Comparison]) -> list[Comparison]:
    """The comparisons of one family with their Holm-adjusted p-values, in the same order."""
    adjusted = holm([c.test.p for c in family])
    return [replace(c, p_holm=p) for c, p in zip(family, adjusted, strict=True)]
