"""The one way the experiments compare two arms: paired over seeds, Holm-corrected, one vocabulary.

An *arm* is the episodes of one controller (with one policy) in one *cell* (an experiment
cell of ``reproduce``, a (family, severity, rung) cell of the atlas). Two arms are compared
on two co-primary *endpoints*, both paired over the seeds both have (the same seed gives
every controller the same initial state):

* ``"metric"``: the paired difference ``metric(a) - metric(b)`` of the cell's distance
  (lower is better): its mean and 95% Student-t interval and the paired t-test's two-sided
  p-value (:func:`esdrl.stats.paired_test`, so p < 0.05 exactly when the interval excludes 0);
* ``"success"``: the paired successes, by McNemar's exact test
  (:func:`esdrl.stats.mcnemar_exact`): of the seeds where exactly one arm succeeds, ``n10``
  where it is a and ``n01`` where it is b, ``p = min(1, 2 sum_{i<=min(n10,n01)} C(m,i) 2^-m)``
  with ``m = n10 + n01``. A t-test on final d2 misses a bimodal cell (9/20 against 20/20
  successes can have a Holm p near 0.5 on d2); this test does not.

A list of comparisons is one *family* of tests: the p-values of both endpoints of every
comparison in it are adjusted together by Holm's step-down method (:func:`holm_adjust`, on
:func:`esdrl.stats.holm`; 2m tests for m comparisons), which keeps the family-wise error
rate at :data:`ALPHA` under any dependence between the tests. Each endpoint's outcome is
one of :data:`OUTCOMES`:

* ``"win"``: arm a is significantly better (adjusted p < ALPHA; a negative difference of the
  metric, or more seeds where only a succeeds than where only b does);
* ``"loss"``: arm b is significantly better;
* ``"none"``: the difference is not significant after Holm's correction.

The comparison's :attr:`Comparison.outcome` joins them: ``"loss"`` when either endpoint
says loss (a is worse when either says so), else ``"win"`` when either says win, else
``"none"``. A comparison made without the success endpoint (``paired(..., success=False)``,
e.g. where the goal moves and success is not the cell's question) has the metric alone,
and only its one p-value enters the family.

:func:`paired_all` makes many comparisons at once, the same as :func:`paired` one by one,
with their paired t-tests in a few SciPy calls (:func:`esdrl.stats.paired_tests`); an
atlas's write-up makes ~10^4.

The report, the atlas's heatmap, its envelope and its domain-randomisation questions all
use these. Not for formatting (:mod:`esdrl.experiments.palette`) or for deciding what to
compare (the recipes' ``claims`` modules).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from esdrl.stats import McNemarTest, PairedTest, holm, mcnemar_exact, paired_test, paired_tests

__all__ = ["ALPHA", "ENDPOINTS", "OUTCOMES", "Comparison", "Endpoint", "Outcome", "PairSpec",
           "holm_adjust", "paired", "paired_all", "paired_records"]

#: Family-wise error rate of every list of tests (Holm's correction within the list).
ALPHA = 0.05

Outcome = Literal["win", "loss", "none"]
OUTCOMES: tuple[Outcome, ...] = ("win", "loss", "none")
Endpoint = Literal["metric", "success"]
#: The co-primary endpoints of a comparison (the module docstring).
ENDPOINTS: tuple[Endpoint, ...] = ("metric", "success")


def _value(r: Mapping[str, Any], metric: str) -> float:
    v = r.get(metric)
    return math.nan if v is None else float(v)


def _pair_values(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], metric: str
                 ) -> tuple[list[float], list[float], tuple[int, int], McNemarTest]:
    """The metric's values of a and b over their common seeds (sorted), the successes of
    each there, and McNemar's test of them."""
    va = {r["seed"]: _value(r, metric) for r in a}
    vb = {r["seed"]: _value(r, metric) for r in b}
    sa = {r["seed"]: bool(r.get("success")) for r in a}
    sb = {r["seed"]: bool(r.get("success")) for r in b}
    common = sorted(set(va) & set(vb))
    wins = (sum(sa[s] for s in common), sum(sb[s] for s in common))
    return ([va[s] for s in common], [vb[s] for s in common], wins,
            mcnemar_exact([sa[s] for s in common], [sb[s] for s in common]))


def _pair(a: Sequence[Mapping[str, Any]], b: Sequence[Mapping[str, Any]], metric: str
          ) -> tuple[PairedTest, tuple[int, int], McNemarTest]:
    xa, xb, wins, mcnemar = _pair_values(a, b, metric)
    return paired_test(xa, xb), wins, mcnemar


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
    successes of a and of b over the paired seeds; ``success_test`` is McNemar's exact test
    of them (None: the success endpoint is not compared). ``p_holm`` (the metric's) and
    ``p_holm_success`` are NaN until the comparison is adjusted within its family
    (:func:`holm_adjust`).
    """

    where: Mapping[str, Any]
    a: str
    b: str
    metric: str
    test: PairedTest
    successes: tuple[int, int] = (0, 0)
    p_holm: float = field(default=math.nan)
    success_test: McNemarTest | None = None
    p_holm_success: float = field(default=math.nan)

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
    def p_success(self) -> float:
        """McNemar's exact p-value on success (NaN without the success endpoint)."""
        return math.nan if self.success_test is None else self.success_test.p

    @property
    def metric_outcome(self) -> Outcome:
        """The metric's outcome: ``"win"`` (a lower), ``"loss"`` (b lower) or ``"none"``."""
        if not (math.isfinite(self.p_holm) and self.p_holm < ALPHA):
            return "none"
        return "win" if self.test.mean < 0 else "loss"

    @property
    def success_outcome(self) -> Outcome:
        """Success's outcome: ``"win"`` (a succeeds on more of the discordant seeds),
        ``"loss"`` (b does) or ``"none"`` (not significant, or not compared)."""
        t = self.success_test
        if t is None or not (math.isfinite(self.p_holm_success)
                             and self.p_holm_success < ALPHA):
            return "none"
        return "win" if t.n10 > t.n01 else "loss" if t.n01 > t.n10 else "none"

    def endpoint_outcome(self, endpoint: Endpoint) -> Outcome:
        """:attr:`metric_outcome` or :attr:`success_outcome`."""
        return self.metric_outcome if endpoint == "metric" else self.success_outcome

    @property
    def significant(self) -> bool:
        """Some endpoint is significant after Holm's correction."""
        return self.outcome != "none"

    @property
    def outcome(self) -> Outcome:
        """``"loss"`` when either endpoint says loss (a is worse), else ``"win"`` when
        either says win, else ``"none"``."""
        both = (self.metric_outcome, self.success_outcome)
        return "loss" if "loss" in both else "win" if "win" in both else "none"

    def numbers(self) -> dict[str, Any]:
        """The tests as JSON fields (a non-finite number is null)."""
        out: dict[str, Any] = {
            "metric": self.metric, "mean_difference": _f(self.mean),
            "half_width": _f(self.half), "n": self.n, "p": _f(self.p),
            "p_holm": _f(self.p_holm), "metric_outcome": self.metric_outcome}
        t = self.success_test
        if t is not None:
            out.update({"only_a_succeeds": t.n10, "only_b_succeeds": t.n01,
                        "p_success": _f(t.p), "p_holm_success": _f(self.p_holm_success),
                        "success_outcome": self.success_outcome})
        out["outcome"] = self.outcome
        return out


def _f(x: float) -> float | None:
    return x if math.isfinite(x) else None


def paired(where: Mapping[str, Any], a: str, b: str, metric: str,
           a_records: Sequence[Mapping[str, Any]], b_records: Sequence[Mapping[str, Any]],
           *, success: bool = True) -> Comparison:
    """Arm ``a``'s records against arm ``b``'s on ``metric`` and (``success``) on success,
    paired by seed (not yet adjusted: see :func:`holm_adjust`)."""
    test, wins, mcnemar = _pair(a_records, b_records, metric)
    return Comparison(where=where, a=a, b=b, metric=metric, test=test, successes=wins,
                      success_test=mcnemar if success else None)


PairSpec = tuple[Mapping[str, Any], str, str, str, Sequence[Mapping[str, Any]],
                 Sequence[Mapping[str, Any]]]
"""The arguments of :func:`paired`: (where, a, b, metric, a_records, b_records)."""


def paired_all(specs: Sequence[PairSpec], *, success: bool = True) -> list[Comparison]:
    """:func:`paired` of every spec, in their order, the same comparisons, with the paired
    t-tests computed together (:func:`esdrl.stats.paired_tests`: a few SciPy calls instead
    of one per pair)."""
    values = [_pair_values(ra, rb, metric) for (_, _, _, metric, ra, rb) in specs]
    tests = paired_tests([(xa, xb) for (xa, xb, _, _) in values])
    return [Comparison(where=where, a=a, b=b, metric=metric, test=test, successes=wins,
                       success_test=mcnemar if success else None)
            for (where, a, b, metric, _, _), test, (_, _, wins, mcnemar)
            in zip(specs, tests, values, strict=True)]


def holm_adjust(family: Sequence[Comparison]) -> list[Comparison]:
    """The comparisons of one family with their Holm-adjusted p-values, in the same order:
    the p-values of both endpoints of every comparison adjusted together."""
    succ = [i for i, c in enumerate(family) if c.success_test is not None]
    adjusted = holm([c.test.p for c in family] + [family[i].p_success for i in succ])
    p_succ = dict(zip(succ, adjusted[len(family):], strict=True))
    return [replace(c, p_holm=p, p_holm_success=p_succ.get(i, math.nan))
            for i, (c, p) in enumerate(zip(family, adjusted[:len(family)], strict=True))]
