"""The one comparison of the experiments (esdrl.experiments.compare): SciPy's paired t-test
over the seeds both arms have, and its outcome after Holm's correction written out."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats


def test_a_comparison_is_scipys_paired_t_test_and_its_outcome_follows_holm() -> None:
    from esdrl.experiments.compare import ALPHA, OUTCOMES, holm_adjust, paired

    rng = np.random.default_rng(3)
    b = rng.uniform(0.15, 0.25, 12)
    arms = {"better": b - 0.1 + rng.normal(0, 0.01, 12), "worse": b + 0.1 + rng.normal(0, 0.01, 12),
            "same": b + rng.normal(0, 0.02, 12)}

    def recs(v: np.ndarray, offset: int = 0) -> list[dict[str, object]]:
        return [{"seed": i + offset, "final_d2": float(x), "success": bool(x <= 0.05)}
                for i, x in enumerate(v)]

    raw = [paired({"arm": k}, k, "base", "final_d2", recs(v), recs(b)) for k, v in arms.items()]
    # a seed only one arm has is left out of the pairing
    raw.append(paired({"arm": "shifted"}, "shifted", "base", "final_d2",
                      recs(arms["better"], 6), recs(b)))
    out = holm_adjust(raw)
    for c, v in zip(out[:3], arms.values(), strict=True):
        assert c.p == pytest.approx(stats.ttest_rel(v, b).pvalue, rel=1e-12)
        assert c.mean == pytest.approx(float(np.mean(v - b)), rel=1e-12) and c.n == 12
    assert out[3].n == 6
    # Holm over both endpoints of every comparison: 2 x 4 tests
    both = _holm([c.p for c in out] + [c.p_success for c in out])
    assert [c.p_holm for c in out] == pytest.approx(both[:4], rel=1e-12)
    assert [c.p_holm_success for c in out] == pytest.approx(both[4:], rel=1e-12)
    assert [c.outcome for c in out[:3]] == ["win", "loss", "none"]
    assert all(c.outcome in OUTCOMES for c in out)
    assert all(c.significant == (c.p_holm < ALPHA) for c in out)
    assert out[0].successes == (int(np.sum(arms["better"] <= 0.05)), int(np.sum(b <= 0.05)))


def _holm(p: list[float]) -> list[float]:
    """Holm (1979) written out: sort, multiply the i-th smallest by m - i, running max."""
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    out, run = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        run = max(run, min(1.0, (m - rank) * p[i]))
        out[i] = run
    return out


def _bimodal() -> tuple[np.ndarray, np.ndarray]:
    """9/20 against 20/20 successes on the same seeds: 11 failures just past the 5 cm bar
    and one far off, so the mean d2 difference is large but noisy."""
    rng = np.random.default_rng(5)
    b = rng.uniform(0.01, 0.045, 20)
    a = b.copy()
    a[:9] = b[:9] - 0.008
    a[9:] = [0.052, 0.055, 0.06, 0.058, 0.051, 0.07, 0.053, 0.056, 0.9, 0.054, 0.057]
    return a, b


def test_a_bimodal_cell_the_t_test_misses_is_a_loss_on_success() -> None:
    from esdrl.experiments.compare import holm_adjust, paired

    a, b = _bimodal()

    def recs(v: np.ndarray) -> list[dict[str, object]]:
        return [{"seed": i, "final_d2": float(x), "success": bool(x <= 0.05)}
                for i, x in enumerate(v)]

    (c,) = holm_adjust([paired({}, "a", "b", "final_d2", recs(a), recs(b))])
    assert c.successes == (9, 20)
    assert c.p == pytest.approx(stats.ttest_rel(a, b).pvalue, rel=1e-12) and c.p > 0.2
    # McNemar: 11 discordant pairs, all for b: p = 2 / 2^11; Holm over the 2 endpoints
    assert c.success_test is not None and (c.success_test.n10, c.success_test.n01) == (0, 11)
    assert c.p_success == pytest.approx(2 / 2 ** 11, rel=1e-12)
    assert c.p_holm_success == pytest.approx(2 * 2 / 2 ** 11, rel=1e-12)
    assert c.p_holm == pytest.approx(c.p, rel=1e-12)  # the larger p: max(2 p_(1), p_(2))
    assert (c.metric_outcome, c.success_outcome, c.outcome) == ("none", "loss", "loss")
    num = c.numbers()
    assert num["only_a_succeeds"] == 0 and num["only_b_succeeds"] == 11
    assert num["metric_outcome"] == "none" and num["success_outcome"] == "loss"
    assert num["outcome"] == "loss"
    # the same pair seen from the other side is a win; without the success endpoint the
    # t-test alone says nothing
    (r,) = holm_adjust([paired({}, "b", "a", "final_d2", recs(b), recs(a))])
    assert r.outcome == "win" and r.success_outcome == "win"
    (m,) = holm_adjust([paired({}, "a", "b", "final_d2", recs(a), recs(b), success=False)])
    assert m.success_test is None and m.outcome == "none"
    assert m.p_holm == pytest.approx(m.p, rel=1e-12) and "p_success" not in m.numbers()


def test_either_endpoint_saying_worse_makes_a_loss_even_against_a_metric_win() -> None:
    from esdrl.experiments.compare import Comparison
    from esdrl.stats import McNemarTest, PairedTest

    c = Comparison({}, "a", "b", "final_d2", PairedTest(-0.1, 0.01, 20, 1e-6), p_holm=1e-5,
                   success_test=McNemarTest(0, 12, 20, 2 / 2 ** 12), p_holm_success=1e-3)
    assert (c.metric_outcome, c.success_outcome, c.outcome) == ("win", "loss", "loss")
    assert c.significant
