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
    assert [c.p_holm for c in out] == pytest.approx(_holm([c.p for c in out]), rel=1e-12)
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
