"""The sample-efficiency levers of issue 13: n-step returns and learning-rate schedules.

Oracles: the n-step return recomputed step by step through the task's own
``compute_reward`` (its definition, not the buffer's vectorised form), the one-step sampler
for n = 1, the TD target written out by hand, and the schedules' closed forms.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
import torch
from test_rl import _fill_replay, tiny  # pytest puts tests/ on sys.path (no __init__.py)

from esdrl.rl import TrainConfig, Trainer, load_policy, train
from esdrl.rl.ddpg import Batch, DDPGAgent, ddpg_update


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


def test_per_sample_discount_enters_the_td_target() -> None:
    torch.manual_seed(0)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), critic_lr=1e-3)
    disc = 0.9 ** torch.randint(1, 4, (64,)).float()
    b = Batch(torch.randn(64, 6), torch.rand(64, 2) * 2 - 1, torch.randn(64), torch.randn(64, 6),
              torch.zeros(64), discount=disc)
    with torch.no_grad():  # y_i = R_i + gamma^{m_i} Q'(s_{t+m_i}, mu'(s_{t+m_i}))
        y = b.r + disc * agent.critic_target(b.s2, agent.actor_target(b.s2))
        expected = ((agent.critic(b.s, b.a) - y) ** 2).mean().item()
    # the scalar gamma is ignored where the batch carries its own discounts
    assert ddpg_update(agent, b, gamma=0.5, tau=0.01).critic_loss == pytest.approx(
        expected, rel=1e-6)


@pytest.mark.parametrize(("schedule", "factor"), [
    ("constant", 1.0),
    ("linear", 0.1 + 0.9 * 0.75),
    ("cosine", 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi / 4))),
])
def test_learning_rate_follows_its_schedule(
    tmp_path: pathlib.Path, schedule: str, factor: float
) -> None:
    # 4 epochs of 2 episodes; one cycle of 2 envs is a quarter of the run's env steps
    tr = Trainer(tiny(n_epochs=4, lr_schedule=schedule), tmp_path / schedule)
    tr.run(progress=False, stop_after_cycles=1)
    for opt, lr in ((tr.agent.actor_opt, 1e-3), (tr.agent.critic_opt, 1e-3)):
        assert opt.param_groups[0]["lr"] == pytest.approx(lr * factor, rel=1e-12)
    tr.close()
    # resumed from that checkpoint, the schedule goes on to its end
    tr2 = Trainer(tiny(n_epochs=4, lr_schedule=schedule), tmp_path / schedule)
    tr2.load()
    assert tr2.run(progress=False).finished
    final = 1.0 if schedule == "constant" else 0.1  # the last cycle's updates run at lr_final
    for opt in (tr2.agent.actor_opt, tr2.agent.critic_opt):
        assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 * final, rel=1e-12)


def test_resume_is_exact_with_n_step_and_a_schedule(tmp_path: pathlib.Path) -> None:
    cfg = tiny(n_epochs=3, n_envs=1, n_step=3, lr_schedule="cosine")
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    first = Trainer(cfg, tmp_path / "killed")
    first.run(progress=False, stop_after_cycles=2)
    assert train(cfg, tmp_path / "killed", resume=True, progress=False).finished
    a, b = load_policy(tmp_path / "straight"), load_policy(tmp_path / "killed")
    for k, v in a.actor.state_dict().items():
        torch.testing.assert_close(b.actor.state_dict()[k], v, rtol=0, atol=0)
    # and the levers change training: the same seed with n_step = 1 differs
    plain = Trainer(tiny(n_epochs=3, n_envs=1), tmp_path / "plain")
    plain.run(progress=False)
    assert any(not torch.equal(v, plain.agent.actor.state_dict()[k])
               for k, v in a.actor.state_dict().items())


def test_lever_validation_names_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"n_step=0"):
        TrainConfig(n_step=0)
    with pytest.raises(ValueError, match=r"lr_schedule='step'"):
        TrainConfig(lr_schedule="step")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"lr_final=1\.5"):
        TrainConfig(lr_final=1.5)
