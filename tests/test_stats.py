"""esdrl.stats against SciPy's own functions and analytic cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as st

from esdrl.stats import (
    clip_interval,
    holm,
    mean_ci,
    paired_test,
    paired_tests,
    student_t_975,
    t_quantile,
    wilson_interval,
)


@pytest.mark.parametrize(("df", "table"), [(1, 12.7062), (4, 2.7764), (29, 2.0452),
                                           (60, 2.0003), (120, 1.9799)])
def test_t_quantile_matches_the_printed_table(df: int, table: float) -> None:
    assert student_t_975(df) == pytest.approx(table, abs=1e-4)
    assert t_quantile(0.025, df) == pytest.approx(-table, abs=1e-4)


def test_t_quantile_tends_to_the_normal_quantile() -> None:
    assert t_quantile(0.975, 1e7) == pytest.approx(float(st.norm.ppf(0.975)), abs=1e-6)


def test_mean_ci_equals_scipys_t_interval_and_ignores_nan() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(1.0, 2.0, size=17)
    m, h, n = mean_ci([*x, math.nan])
    lo, hi = st.t.interval(0.95, df=16, loc=x.mean(), scale=st.sem(x))
    assert (m, n) == (pytest.approx(x.mean()), 17)
    assert (m - h, m + h) == (pytest.approx(lo), pytest.approx(hi))
    _m90, h90, _ = mean_ci(x, level=0.9)
    assert h90 < h


def test_mean_ci_degenerate_inputs() -> None:
    assert mean_ci([]) == (pytest.approx(math.nan, nan_ok=True), pytest.approx(math.nan,
                           nan_ok=True), 0)
    m, h, n = mean_ci([4.0])
    assert (m, n) == (4.0, 1) and math.isnan(h)
    assert mean_ci([2.0, 2.0, 2.0]) == (2.0, 0.0, 3)


def test_paired_test_matches_ttest_rel_p_value_and_interval() -> None:
    rng = np.random.default_rng(7)
    a = rng.normal(0.1, 0.05, size=30)
    b = a + rng.normal(0.02, 0.03, size=30)
    t = paired_test(list(a), list(b))
    ref = st.ttest_rel(a, b)
    ci = ref.confidence_interval(0.95)
    assert t.p == pytest.approx(ref.pvalue, rel=1e-10)
    assert (t.low, t.high) == (pytest.approx(ci.low), pytest.approx(ci.high))
    assert t.n == 30 and t.mean == pytest.approx(float(np.mean(a - b)))


def test_paired_test_drops_a_pair_with_a_missing_side() -> None:
    t = paired_test([1.0, math.nan, 3.0, 5.0], [0.0, 1.0, math.nan, 4.0])
    assert t.n == 2 and t.mean == pytest.approx(1.0)


def test_paired_test_zero_variance_is_certain() -> None:
    assert paired_test([1.0, 2.0], [1.0, 2.0]).p == 1.0
    assert paired_test([1.0, 2.0, 3.0], [0.5, 1.5, 2.5]).p == 0.0
    assert math.isnan(paired_test([1.0], [0.0]).p)
    with pytest.raises(ValueError, match="lengths 2 and 1"):
        paired_test([1.0, 2.0], [1.0])


@pytest.mark.parametrize(("k", "n"), [(0, 30), (1, 30), (17, 30), (29, 30), (30, 30),
                                      (3, 7)])
def test_wilson_matches_binomtest_and_the_closed_form(k: int, n: int) -> None:
    lo, hi = wilson_interval(k, n)
    ci = st.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert (lo, hi) == (pytest.approx(ci.low, abs=1e-5), pytest.approx(ci.high, abs=1e-5))
    # Wilson (1927): (p + z^2/2n +- z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n).
    z, p = 1.96, k / n
    c = (p + z * z / (2 * n)) / (1 + z * z / n)
    w = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert (lo, hi) == (pytest.approx(max(0, c - w), abs=1e-5),
                        pytest.approx(min(1, c + w), abs=1e-5))


def test_wilson_at_zero_successes_has_the_analytic_upper_bound() -> None:
    n, z = 20, 1.96
    lo, hi = wilson_interval(0, n)
    assert lo == 0.0 and hi == pytest.approx(z * z / (n + z * z), abs=1e-5)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes=5, n=3"):
        wilson_interval(5, 3)


def test_holm_matches_a_hand_computed_example() -> None:
    # Sorted: 0.005 x4 = 0.02; 0.01 x3 = 0.03; 0.03 x2 = 0.06; 0.04 x1 = 0.04 -> max 0.06.
    adj = holm([0.01, 0.04, 0.03, 0.005])
    assert adj == [pytest.approx(v) for v in (0.03, 0.06, 0.06, 0.02)]


def test_holm_keeps_nan_out_of_the_family_and_caps_at_one() -> None:
    adj = holm([0.2, math.nan, 0.6])
    assert adj[0] == pytest.approx(0.4) and math.isnan(adj[1]) and adj[2] == pytest.approx(0.6)
    assert holm([0.5, 0.9]) == [1.0, 1.0]
    assert holm([]) == []


def test_holm_is_never_below_the_raw_p_and_never_above_bonferroni() -> None:
    rng = np.random.default_rng(0)
    p = rng.uniform(0, 0.2, size=12)
    adj = np.asarray(holm(list(p)))
    assert np.all(adj >= p - 1e-15) and np.all(adj <= np.minimum(1, 12 * p) + 1e-15)
    # Monotone in the raw p-values, as a step-down procedure must be.
    order = np.argsort(p)
    assert np.all(np.diff(adj[order]) >= -1e-15)


def _holm_rejections(p: list[float], alpha: float) -> set[int]:
    """Holm (1979) as first stated: test sorted p_(i) against alpha / (m - i + 1), stop at
    the first that fails."""
    order = sorted(range(len(p)), key=lambda i: p[i])
    out: set[int] = set()
    for rank, i in enumerate(order):
        if p[i] > alpha / (len(p) - rank):
            break
        out.add(i)
    return out


@pytest.mark.parametrize("seed", range(20))
def test_holm_adjusted_p_rejects_exactly_what_the_sequential_procedure_rejects(
    seed: int,
) -> None:
    rng = np.random.default_rng(seed)
    p = list(np.concatenate([rng.uniform(0, 0.02, 4), rng.uniform(0, 1, 8)]))
    adj = holm(p)
    for alpha in (0.01, 0.05, 0.1):
        assert {i for i, a in enumerate(adj) if a <= alpha} == _holm_rejections(p, alpha)
    assert all(a >= q for a, q in zip(adj, p, strict=True))


def test_holm_matches_rs_p_adjust_example_and_skips_nan() -> None:
    # R: p.adjust(c(0.01, 0.02, 0.03, 0.04, 0.05), "holm") = 0.05 0.08 0.09 0.09 0.09
    assert holm([0.01, 0.02, 0.03, 0.04, 0.05]) == pytest.approx([0.05, 0.08, 0.09, 0.09, 0.09])
    out = holm([0.01, math.nan, 0.04])
    assert out[0] == pytest.approx(0.02) and math.isnan(out[1]) and out[2] == pytest.approx(0.04)


def test_clip_interval_cuts_to_the_metric_range() -> None:
    assert clip_interval(-0.5, 0.3, 0.0) == (0.0, 0.3)
    assert clip_interval(-427.3, 500.3, 0.0, 100.0) == (0.0, 100.0)
    assert clip_interval(0.1, 0.2, 0.0, 1.0) == (0.1, 0.2)
    with pytest.raises(ValueError, match="lo <= hi"):
        clip_interval(0, 1, 2.0, 1.0)


def test_mean_band_is_mean_ci_column_by_column() -> None:
    from esdrl.stats import mean_band

    x = np.random.default_rng(5).normal(size=(9, 4))
    m, h = mean_band(x)
    for j in range(4):
        mj, hj, _ = mean_ci(x[:, j])
        assert (m[j], h[j]) == (pytest.approx(mj), pytest.approx(hj))
    assert np.isnan(mean_band(x[:1])[1]).all()


def test_mcnemar_exact_equals_the_binomial_sum_written_out() -> None:
    from math import comb

    from esdrl.stats import mcnemar_exact

    # 9/20 against 20/20 on the same seeds: 11 discordant pairs, all one way:
    # p = 2 * C(11, 0) / 2^11 = 2 / 2048
    t = mcnemar_exact([True] * 9 + [False] * 11, [True] * 20)
    assert (t.n10, t.n01, t.n) == (0, 11, 20)
    assert t.p == pytest.approx(2 / 2048, rel=1e-12)
    assert t.difference == pytest.approx(-11 / 20)
    # 2 against 9 discordant pairs, 5 concordant: p = 2 (C(11,0) + C(11,1) + C(11,2)) / 2^11
    a = [True] * 2 + [False] * 9 + [True] * 3 + [False] * 2
    b = [False] * 2 + [True] * 9 + [True] * 3 + [False] * 2
    t = mcnemar_exact(a, b)
    assert (t.n10, t.n01) == (2, 9)
    want = 2 * sum(comb(11, i) for i in range(3)) / 2 ** 11
    assert want == pytest.approx(134 / 2048)
    assert t.p == pytest.approx(want, rel=1e-12)
    assert mcnemar_exact(b, a).p == pytest.approx(want, rel=1e-12)  # symmetric
    # the concordant pairs carry no information
    assert mcnemar_exact(a[:11], b[:11]).p == pytest.approx(want, rel=1e-12)


def test_mcnemar_exact_degenerate_inputs() -> None:
    from esdrl.stats import mcnemar_exact

    assert mcnemar_exact([True, False], [True, False]).p == 1.0  # no discordant pair
    assert mcnemar_exact([True, True, True], [False, False, False]).p == pytest.approx(0.25)
    t = mcnemar_exact([], [])
    assert t.n == 0 and math.isnan(t.p) and math.isnan(t.difference)
    with pytest.raises(ValueError, match="lengths 2 and 1"):
        mcnemar_exact([True, False], [True])


def _same(x: float, y: float) -> bool:
    """Bit for bit: == for numbers, and NaN only where both are NaN."""
    return x == y or (math.isnan(x) and math.isnan(y))


# b = a - 0.25 leaves differences equal up to rounding: SciPy warns of its precision there
@pytest.mark.filterwarnings("ignore:Precision loss occurred in moment calculation")
def test_paired_tests_equal_paired_test_bit_for_bit() -> None:
    """The batched tests are each pair's :func:`paired_test`, every field ==, on random pairs
    of many lengths (so several ttest_rel batches, and batches of one), with NaN and inf on
    either side (dropped, changing a pair's length), zero-variance pairs (equal and
    constant differences), fewer than two pairs, and empty pairs."""
    rng = np.random.default_rng(7)
    pairs: list[tuple[list[float], list[float]]] = []
    for _ in range(400):
        n = int(rng.integers(0, 40))
        a = rng.normal(size=n) * float(rng.choice([1e-3, 1.0, 1e3]))
        b = a + rng.normal(loc=float(rng.normal()), size=n)
        kind = rng.integers(0, 6)
        if kind == 1 and n:  # missing values on either side
            a[rng.random(n) < 0.2] = math.nan
            b[rng.random(n) < 0.2] = rng.choice([math.nan, math.inf, -math.inf])
        elif kind == 2:
            b = a.copy()  # every difference 0
        elif kind == 3:
            b = a - 0.25  # constant non-zero difference
        pairs.append((a.tolist(), b.tolist()))
    pairs.append(([1.0], [2.0]))
    pairs.append(([], []))
    got = paired_tests(pairs)
    assert len(got) == len(pairs)
    for (a, b), t in zip(pairs, got, strict=True):
        ref = paired_test(a, b)
        assert t.n == ref.n
        for f in ("mean", "half", "p"):
            assert _same(getattr(t, f), getattr(ref, f)), (f, a, b, t, ref)
    assert {t.n for t in got} >= {0, 1, 2, 3}  # the edge lengths were exercised
    assert any(t.p == 1.0 for t in got) and any(t.p == 0.0 for t in got)
    assert sum(1 for t in got if 0.0 < t.p < 1.0) > 200  # most went through ttest_rel


def test_paired_tests_rejects_pairs_that_do_not_pair_up() -> None:
    with pytest.raises(ValueError, match="lengths 2 and 1"):
        paired_tests([([1.0, 2.0], [1.0])])
