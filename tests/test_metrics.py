"""Per-episode metrics and across-seed summaries (esdrl.experiments.metrics) on known
trajectories: switch time, time to goal, an episode cut short, and the intervals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from esdrl.experiments import Trajectory, episode_metrics
from esdrl.experiments.metrics import mean_ci, student_t_975, summarize, wilson_interval


def _traj(d2: list[float], signal: list[bool], beta: list[int], *, switch: bool,
          off: bool = False, horizon: int | None = None) -> Trajectory:
    return Trajectory(d2=np.array(d2), signal=np.array(signal),
                      beta=np.array(beta, dtype=np.int8), off_table=off,
                      horizon=horizon or len(beta), has_switch=switch)


def test_metrics_of_a_synthetic_switching_episode_have_the_known_values() -> None:
    d2 = [0.30, 0.25, 0.20, 0.10, 0.04, 0.06, 0.03, 0.02]
    sig = [False, False, True, True, False, True, False, True]
    beta = [1, 1, 0, 0, 0, 0, 0]
    m = episode_metrics(_traj(d2, sig, beta, switch=True))
    assert m["t_c"] == 2 and m["n_handoffs"] == 1 and m["first_contact"] == 2
    assert m["final_d2"] == 0.02 and m["min_d2"] == 0.02
    assert m["time_to_goal"] == 4
    assert m["tracking_error"] == pytest.approx(np.mean([0.10, 0.04, 0.06, 0.03, 0.02]))
    assert m["fraction_within_goal"] == pytest.approx(3 / 7)
    assert m["contact_losses"] == 2  # True->False at 3->4 and 5->6
    assert m["last_contact"] == 7 and m["d2_at_t_c"] == 0.20
    assert m["mean_d2"] == pytest.approx(np.mean(d2[1:]))
    assert m["success"] and not m["off_table"] and m["steps"] == 7


def test_metrics_without_a_switch_count_from_the_first_step_and_first_contact() -> None:
    d2 = [0.3, 0.2, 0.2, 0.2]
    m = episode_metrics(_traj(d2, [False, True, False, False], [1, 1, 1], switch=False))
    assert m["t_c"] is None and m["first_contact"] == 1
    assert math.isnan(m["time_to_goal"])
    assert m["tracking_error"] == pytest.approx(0.2) and m["contact_losses"] == 1
    assert not m["success"]


def test_an_episode_cut_short_counts_the_missing_steps_at_its_final_distance() -> None:
    m = episode_metrics(_traj([0.1, 0.04, 0.5], [False] * 3, [1, 1], switch=False,
                              off=True, horizon=10))
    assert m["fraction_within_goal"] == pytest.approx(0.1)
    assert m["mean_d2"] == pytest.approx((0.04 + 9 * 0.5) / 10)
    assert m["tracking_error"] == m["mean_d2"]
    assert m["off_table"] and not m["success"]


def test_student_t_quantiles_match_the_tables() -> None:
    # Standard tables: t_{0.975} for df = 1, 19, 40, 60, 120.
    for df, t in ((1, 12.706), (19, 2.093), (40, 2.021), (60, 2.000), (120, 1.980)):
        assert student_t_975(df) == pytest.approx(t, abs=1.5e-3)


def test_mean_ci_and_wilson_give_the_textbook_intervals() -> None:
    m, h, n = mean_ci([2.0, 4.0, 6.0, 8.0])
    assert (m, n) == (5.0, 4)
    # t_{0.975, 3} = 3.1824 in 4-digit tables (3.18245 exactly).
    assert h == pytest.approx(3.1824 * np.std([2, 4, 6, 8], ddof=1) / 2, rel=2e-5)
    lo, hi = wilson_interval(10, 20)  # p = 0.5, n = 20 -> [0.299, 0.701]
    assert (lo, hi) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert wilson_interval(20, 20)[1] == 1.0


def test_summary_averages_time_to_goal_over_episodes_that_reached_it() -> None:
    recs = [{"final_d2": 0.1, "min_d2": 0.0, "time_to_goal": t, "tracking_error": 0.1,
             "fraction_within_goal": 0.0, "contact_losses": 0, "mean_d2": 0.1,
             "success": t is not None, "off_table": False} for t in (10, None, 20)]
    s = summarize(recs)
    assert s.means["time_to_goal"][0] == 15.0 and s.rates["reached_goal"][3] == 2
