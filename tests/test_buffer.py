"""The episode replay (esdrl.rl.buffer): hindsight relabelling to future achieved goals with
rewards recomputed by the task, and n-step returns against the discounted sum of the task's
own ``compute_reward`` (and the one-step sampler for n = 1)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import esdrl  # noqa: F401
from esdrl.rl.buffer import EpisodeReplay


def _fill_replay(env_id: str, n_episodes: int = 4) -> tuple[EpisodeReplay, gym.Env]:  # type: ignore[type-arg]
    env = gym.make(env_id)
    rb = EpisodeReplay(capacity_episodes=10, horizon=50, obs_dim=25, goal_dim=3, act_dim=4)
    rng = np.random.default_rng(0)
    for k in range(n_episodes):
        obs, _ = env.reset(seed=k)
        ep = {"o": np.zeros((1, 51, 25)), "ag": np.zeros((1, 51, 3)), "g": np.zeros((1, 50, 3)),
              "a": np.zeros((1, 50, 4)), "d1": np.zeros((1, 50))}
        for t in range(50):
            ep["o"][0, t], ep["ag"][0, t], ep["g"][0, t] = (
                obs["observation"], obs["achieved_goal"], obs["desired_goal"])
            a = rng.uniform(-1, 1, 4)
            ep["a"][0, t] = a
            obs, _, _, _, info = env.step(a)
            ep["d1"][0, t] = info["d1"]
        ep["o"][0, 50], ep["ag"][0, 50] = obs["observation"], obs["achieved_goal"]
        rb.add(ep)
    return rb, env


# -- hindsight relabelling ------------------------------------------------------------------
def test_her_goals_are_future_achieved_goals_and_rewards_are_recomputed() -> None:
    rb, env = _fill_replay("esdrl/FetchPush-v0")
    rng = np.random.default_rng(1)
    b = rb.sample(2000, rng, env.unwrapped.compute_reward, her_ratio=0.8)  # type: ignore[attr-defined]
    ag_all = rb.ag[: rb.size]
    relabelled = 0
    for o, g, r, o2 in zip(b["o"], b["g"], b["r"], b["o2"], strict=True):
        ep = int(np.flatnonzero((rb.o[: rb.size] == o).all(axis=2).any(axis=1))[0])
        t = int(np.flatnonzero((rb.o[ep] == o).all(axis=1))[0])
        if not np.array_equal(g, rb.g[ep, t]):
            relabelled += 1
            # the new goal is achieved later in the same episode
            assert any(np.array_equal(g, ag_all[ep, tf]) for tf in range(t + 1, 51))
        np.testing.assert_array_equal(o2, rb.o[ep, t + 1])
        d2 = np.linalg.norm(rb.ag[ep, t + 1].astype(np.float64) - g)
        assert r == pytest.approx(-rb.d1[ep, t] - d2 + 2 * (d2 <= 0.05), abs=1e-5)
    assert 0.7 < relabelled / len(b["g"]) < 0.85


def test_without_her_the_stored_goal_is_kept() -> None:
    rb, env = _fill_replay("esdrl/FetchPush-v0", 2)
    b = rb.sample(500, np.random.default_rng(0), env.unwrapped.compute_reward, 0.0)  # type: ignore[attr-defined]
    stored = {tuple(g) for g in rb.g[: rb.size].reshape(-1, 3)}
    assert all(tuple(g) in stored for g in b["g"])


# -- n-step returns -------------------------------------------------------------------------
@pytest.mark.parametrize("n", [3, 10])
def test_n_step_return_is_the_discounted_sum_of_recomputed_rewards(n: int) -> None:
    rb, env = _fill_replay("esdrl/FetchPush-v0")
    reward = env.unwrapped.compute_reward  # type: ignore[attr-defined]
    gamma = 0.9
    b = rb.sample(600, np.random.default_rng(2), reward, her_ratio=0.8, n_step=n, gamma=gamma)
    truncated = 0
    for o, g, r, o2, disc in zip(b["o"], b["g"], b["r"], b["o2"], b["disc"], strict=True):
        ep = int(np.flatnonzero((rb.o[: rb.size] == o).all(axis=2).any(axis=1))[0])
        t = int(np.flatnonzero((rb.o[ep] == o).all(axis=1))[0])
        m = min(n, 50 - t)  # cut at the time limit T = 50
        truncated += m < n
        expected = sum(
            gamma**j * float(reward(rb.ag[ep, t + j + 1], g, {"d1": rb.d1[ep, t + j]}))
            for j in range(m)
        )
        assert r == pytest.approx(expected, abs=1e-4)
        np.testing.assert_array_equal(o2, rb.o[ep, t + m])
        assert disc == pytest.approx(gamma**m, rel=1e-6)
    assert truncated > 0  # the time-limit cut was exercised


def test_n_step_of_one_is_the_one_step_sample() -> None:
    rb, env = _fill_replay("esdrl/FetchPush-v0", 2)
    reward = env.unwrapped.compute_reward  # type: ignore[attr-defined]
    one = rb.sample(300, np.random.default_rng(5), reward, her_ratio=0.8)
    ep_t = np.random.default_rng(5)  # the same draws, through the n-step formula
    ep = ep_t.integers(0, rb.size, size=300)
    t = ep_t.integers(0, 50, size=300)
    g = rb.g[ep, t].copy()
    relabel = ep_t.random(300) < 0.8
    future = t + 1 + (ep_t.random(300) * (50 - t)).astype(np.int64)
    g[relabel] = rb.ag[ep[relabel], future[relabel]]
    general = rb._n_step(ep, t, g, reward, 1, 0.98)
    for k in ("o", "g", "a", "o2"):
        np.testing.assert_array_equal(general[k], one[k])
    np.testing.assert_allclose(general["r"], one["r"], atol=1e-6)
    np.testing.assert_allclose(general["disc"], 0.98, rtol=1e-6)
    with pytest.raises(ValueError, match="n_step must be >= 1"):
        rb.sample(4, np.random.default_rng(0), reward, n_step=0)
