"""The statistics esdrl reports, on SciPy: t-intervals, paired tests, Wilson, Holm.

One implementation of each, used by ``rl/`` (evaluation) and ``experiments/`` (report,
sweep, figures). It sits at the bottom of the package (NumPy and SciPy only), so any layer
can import it without a cycle.

- :func:`mean_ci`: mean and Student-t interval half-width ``t_{(1+level)/2, n-1} s / sqrt(n)``
  (:func:`mean_band` column by column, for a curve over seeds).
- :func:`paired_test`: the same interval for the paired differences ``a_i - b_i`` (the same
  seed gives every controller the same initial state) and the paired t-test's two-sided
  p-value (``scipy.stats.ttest_rel``).
- :func:`paired_tests`: :func:`paired_test` of many pairs at once, bit for bit the same
  numbers: the pairs of equal length (after the non-finite ones are dropped) go to one
  ``ttest_rel(A, B, axis=1)`` call on their stacked rows (the same per-row arithmetic as the
  1-D call: reductions along the contiguous last axis), and ``t_{(1+level)/2, n-1}`` is
  computed once per n (:func:`t_quantile` keeps them). An atlas's write-up asks for ~10^4
  paired tests; each 1-D ``ttest_rel`` costs ~1 ms of wrapper overhead.
- :func:`mcnemar_exact`: McNemar's exact test of paired binary outcomes (success of the same
  seed under two controllers). Of the n pairs, ``n10`` have a succeed and b fail, ``n01`` the
  reverse; under H0 (no difference) each discordant pair is either kind with probability
  1/2, so with ``m = n10 + n01`` and ``k = min(n10, n01)`` the two-sided p-value is
  ``p = min(1, 2 sum_{i=0}^{k} C(m, i) 2^{-m})`` (``scipy.stats.binomtest(n10, m, 0.5)``;
  1 when m = 0). The concordant pairs carry no information on the difference.
- :func:`wilson_interval`: Wilson's score interval of a binomial proportion
  (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``), sensible at 0 and n.
- :func:`holm`: Holm's step-down adjustment of a family of p-values (family-wise error
  rate; SciPy has only Benjamini-Hochberg, which controls the false discovery rate).
- :func:`clip_interval`: an interval cut to the range its metric can take (a fraction to
  [0, 1], a distance to >= 0, a time to [0, horizon]).

Not for per-episode metrics (:mod:`esdrl.experiments.metrics`) or formatting.

``scipy.stats`` is imported on first use (:func:`_scipy_stats`), not with this module: the
atlas and reproduce workers import this module through the per-episode metrics but never
compute a statistic. ``python -X importtime -c "import esdrl.experiments.jobs"`` (what a
worker imports) took 2.65-2.69 s with it and 0.72-0.76 s without, on the project machine.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "McNemarTest",
    "PairedTest",
    "clip_interval",
    "holm",
    "mcnemar_exact",
    "mean_band",
    "mean_ci",
    "paired_test",
    "paired_tests",
    "student_t_975",
    "t_quantile",
    "wilson_interval",
]


def _scipy_stats() -> Any:
    """``scipy.stats``, imported on first call (see the module docstring)."""
    from scipy import stats

    return stats


@functools.lru_cache(maxsize=4096)
def t_quantile(p: float, df: float) -> float:
    """The p-quantile of Student's t with ``df`` degrees of freedom (kept per (p, df): a
    report asks for the same few thousands of times).

    >>> round(t_quantile(0.975, 29), 4)
    2.0452
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must be in (0, 1), got {p!r}")
    if not df > 0:
        raise ValueError(f"df must be > 0, got {df!r}")
    return float(_scipy_stats().t.ppf(p, df))


def student_t_975(df: int) -> float:
    """t_{0.975, df}, the two-sided 95% quantile (kept for callers of the old table).

    >>> round(student_t_975(19), 3), round(student_t_975(120), 3)
    (2.093, 1.98)
    """
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df!r}")
    return t_quantile(0.975, df)


def _finite(values: Iterable[float]) -> np.ndarray:  # type: ignore[type-arg]
    x = np.asarray([float(v) for v in values], dtype=np.float64)
    return x[np.isfinite(x)]


def mean_ci(values: Iterable[float], level: float = 0.95) -> tuple[float, float, int]:
    """Mean, Student-t interval half-width and count of the finite values (NaN-safe).

    The half-width is NaN for a single value and 0 for identical values.

    >>> m, h, n = mean_ci([1.0, 2.0, 3.0, float("nan")])
    >>> m, round(h, 4), n
    (2.0, 2.4841, 3)
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level!r}")
    x = _finite(values)
    if x.size == 0:
        return math.nan, math.nan, 0
    if x.size == 1:
        return float(x[0]), math.nan, 1
    return float(x.mean()), float(_half_width(x, level)), int(x.size)


def _half_width(x: np.ndarray, level: float) -> np.ndarray:  # type: ignore[type-arg]
    """t_{(1+level)/2, n-1} s / sqrt(n) along the first axis (n = x.shape[0] >= 2)."""
    n = x.shape[0]
    half: np.ndarray = (  # type: ignore[type-arg]
        t_quantile((1 + level) / 2, n - 1) * x.std(axis=0, ddof=1) / math.sqrt(n))
    return half


def mean_band(
    x: np.ndarray, level: float = 0.95  # type: ignore[type-arg]
) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    """Column-wise :func:`mean_ci` of a (samples, points) array, e.g. d2(t) over seeds:
    (mean, half-width); the half-width is NaN with one sample.

    >>> m, h = mean_band(np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]))
    >>> m.tolist(), np.round(h, 4).tolist()
    ([2.0, 0.0], [2.4841, 0.0])
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"x must be a (samples, points) array, got shape {x.shape}")
    if x.shape[0] == 1:
        return x[0].copy(), np.full(x.shape[1], math.nan)
    return x.mean(axis=0), _half_width(x, level)


@dataclass(frozen=True)
class PairedTest:
    """``a - b`` over the pairs both have: mean, t-interval half-width, count, p-value.

    ``p`` is the two-sided paired t-test's (H0: mean difference 0); NaN with fewer than two
    pairs; 1 when every difference is 0 and 0 when they are all the same non-zero value.
    """

    mean: float
    half: float
    n: int
    p: float

    @property
    def low(self) -> float:
        return self.mean - self.half

    @property
    def high(self) -> float:
        return self.mean + self.half


def paired_test(a: Sequence[float], b: Sequence[float], level: float = 0.95) -> PairedTest:
    """Paired difference ``a_i - b_i``: mean, t-interval and the paired t-test's p-value.

    Pairs where either value is not finite are dropped (both sides, so pairing holds).

    >>> t = paired_test([1.0, 2.0, 3.0], [0.5, 1.0, 2.0])
    >>> round(t.mean, 3), round(t.half, 3), t.n, round(t.p, 3)
    (0.833, 0.717, 3, 0.038)
    """
    xa, xb = _finite_pair(a, b)
    mean, half, n = mean_ci(xa - xb, level)
    if n < 2:
        p = math.nan
    elif np.all(xa - xb == (xa - xb)[0]):
        # Zero variance: ttest_rel returns NaN; the answer is certain either way.
        p = 1.0 if (xa - xb)[0] == 0 else 0.0
    else:
        p = float(_scipy_stats().ttest_rel(xa, xb).pvalue)
    return PairedTest(mean=mean, half=half, n=n, p=p)


def _finite_pair(a: Sequence[float], b: Sequence[float]
                 ) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[type-arg]
    """The pairs where both values are finite (both sides dropped, so pairing holds)."""
    if len(a) != len(b):
        raise ValueError(f"a and b must pair up, got lengths {len(a)} and {len(b)}")
    xa = np.asarray(a, dtype=np.float64)
    xb = np.asarray(b, dtype=np.float64)
    keep = np.isfinite(xa) & np.isfinite(xb)
    return xa[keep], xb[keep]


def paired_tests(pairs: Iterable[tuple[Sequence[float], Sequence[float]]],
                 level: float = 0.95) -> list[PairedTest]:
    """:func:`paired_test` of every ``(a, b)`` in ``pairs``, in their order, with one SciPy
    ``ttest_rel`` call per length of the finite pairs (the module docstring): the same
    numbers bit for bit (tests/test_stats.py checks it on random data).

    >>> paired_tests([([1.0, 2.0, 3.0], [0.5, 1.0, 2.0])]) == [
    ...     paired_test([1.0, 2.0, 3.0], [0.5, 1.0, 2.0])]
    True
    """
    finite = [_finite_pair(a, b) for a, b in pairs]
    out: list[PairedTest | None] = [None] * len(finite)
    by_n: dict[int, list[int]] = {}  # length -> the pairs whose p needs ttest_rel
    for i, (xa, xb) in enumerate(finite):
        d = xa - xb
        mean, half, n = mean_ci(d, level)
        if n < 2:
            out[i] = PairedTest(mean=mean, half=half, n=n, p=math.nan)
        elif np.all(d == d[0]):
            out[i] = PairedTest(mean=mean, half=half, n=n, p=1.0 if d[0] == 0 else 0.0)
        else:
            out[i] = PairedTest(mean=mean, half=half, n=n, p=math.nan)
            by_n.setdefault(n, []).append(i)
    for idx in by_n.values():
        a2 = np.stack([finite[i][0] for i in idx])
        b2 = np.stack([finite[i][1] for i in idx])
        p = _scipy_stats().ttest_rel(a2, b2, axis=1).pvalue
        for i, pi in zip(idx, np.asarray(p, dtype=np.float64).tolist(), strict=True):
            t = out[i]
            assert t is not None
            out[i] = PairedTest(mean=t.mean, half=t.half, n=t.n, p=float(pi))
    return [t for t in out if t is not None]


@dataclass(frozen=True)
class McNemarTest:
    """Paired successes of a and b: ``n10`` pairs where only a succeeds, ``n01`` where only b
    does, ``n`` pairs in all, and McNemar's exact two-sided p-value (NaN without pairs).

    ``difference`` is the difference of the success rates, ``(n10 - n01) / n`` (positive: a
    succeeds more often).
    """

    n10: int
    n01: int
    n: int
    p: float

    @property
    def difference(self) -> float:
        return (self.n10 - self.n01) / self.n if self.n else math.nan


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool]) -> McNemarTest:
    """McNemar's exact test of paired successes ``a_i``, ``b_i`` (the same seed under two
    controllers): the binomial test of ``n10`` of the ``n10 + n01`` discordant pairs against
    1/2 (eq. in the module docstring).

    >>> t = mcnemar_exact([True] * 9 + [False] * 11, [True] * 20)
    >>> t.n10, t.n01, t.n, round(t.p, 6)
    (0, 11, 20, 0.000977)
    """
    if len(a) != len(b):
        raise ValueError(f"a and b must pair up, got lengths {len(a)} and {len(b)}")
    xa = [bool(v) for v in a]
    xb = [bool(v) for v in b]
    n10 = sum(1 for u, v in zip(xa, xb, strict=True) if u and not v)
    n01 = sum(1 for u, v in zip(xa, xb, strict=True) if v and not u)
    m = n10 + n01
    if not xa:
        p = math.nan
    elif m == 0:
        p = 1.0  # no discordant pair: no evidence of a difference
    else:
        p = _binom_p(n10, m)
    return McNemarTest(n10=n10, n01=n01, n=len(xa), p=p)


@functools.lru_cache(maxsize=4096)
def _binom_p(k: int, m: int) -> float:
    """Two-sided exact binomial p of k of m against 1/2 (SciPy's), kept per (k, m): an
    atlas asks for the same few hundred pairs thousands of times."""
    return min(1.0, float(_scipy_stats().binomtest(k, m, 0.5, alternative="two-sided").pvalue))


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of ``successes`` out of ``n`` (z = 1.96: 95%); NaN for n = 0.

    >>> [round(v, 3) for v in wilson_interval(0, 20)]
    [0.0, 0.161]
    """
    if n < 0 or not 0 <= successes <= max(n, 0):
        raise ValueError(f"need 0 <= successes <= n, got successes={successes!r}, n={n!r}")
    if n == 0:
        return (math.nan, math.nan)
    if not z > 0:
        raise ValueError(f"z must be > 0, got {z!r}")
    return _wilson(int(successes), int(n), float(z))


@functools.lru_cache(maxsize=4096)
def _wilson(successes: int, n: int, z: float) -> tuple[float, float]:
    """SciPy's Wilson interval, kept per (successes, n, z): a report asks for the same few."""
    level = 2.0 * float(_scipy_stats().norm.cdf(z)) - 1.0
    ci = _scipy_stats().binomtest(successes, n).proportion_ci(
        confidence_level=level, method="wilson")
    return (max(0.0, float(ci.low)), min(1.0, float(ci.high)))


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values, in the input order; NaN entries stay NaN and are not counted.

    With the m finite p-values sorted, p_(1) <= ... <= p_(m), the adjusted value of the
    i-th is ``max_{j <= i} min(1, (m - j + 1) p_(j))`` (Holm 1979). Rejecting where the
    adjusted value is below alpha keeps the family-wise error rate at alpha.

    >>> [round(q, 3) for q in holm([0.01, 0.04, 0.03, 0.005])]
    [0.03, 0.06, 0.06, 0.02]
    """
    p = np.asarray(pvalues, dtype=np.float64)
    if np.any(p[np.isfinite(p)] < 0) or np.any(p[np.isfinite(p)] > 1):
        raise ValueError(f"p-values must lie in [0, 1], got {list(pvalues)!r}")
    out = np.full(p.shape, math.nan)
    idx = np.flatnonzero(np.isfinite(p))
    m = idx.size
    order = idx[np.argsort(p[idx], kind="stable")]
    running = 0.0
    for j, i in enumerate(order):
        running = max(running, min(1.0, (m - j) * float(p[i])))
        out[i] = running
    return [float(v) for v in out]


def clip_interval(
    low: float, high: float, lo: float = -math.inf, hi: float = math.inf
) -> tuple[float, float]:
    """``[low, high]`` cut to ``[lo, hi]``, the range the metric can take.

    >>> clip_interval(-0.2, 0.5, 0.0, 1.0)
    (0.0, 0.5)
    """
    if lo > hi:
        raise ValueError(f"clip range must have lo <= hi, got [{lo!r}, {hi!r}]")
    return (min(max(low, lo), hi), max(min(high, hi), lo))
