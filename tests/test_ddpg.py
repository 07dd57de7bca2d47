"""The DDPG learner (esdrl.rl.ddpg, esdrl.rl.networks): the networks' architecture, the
critic's and the actor's steps against the paper's equations and autograd, a cycle against
its updates in order, Polyak averaging, the n-step discount in the TD target, and the numpy
copy of the actor the collectors run."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from esdrl.rl.ddpg import Batch, DDPGAgent, ddpg_update, polyak
from esdrl.rl.networks import Actor, Critic, NumpyActor


# -- networks and the update ----------------------------------------------------------------
def test_networks_have_the_papers_architecture() -> None:
    actor, critic = Actor(28, 4), Critic(28, 4)
    kinds = [type(m).__name__ for m in actor.net]
    assert kinds == ["Linear", "LayerNorm", "ReLU", "Linear", "LayerNorm", "ReLU", "Linear"]
    assert [m.out_features for m in actor.net if isinstance(m, torch.nn.Linear)] == [256, 256, 4]
    assert critic.net[0].in_features == 32  # [s; a]
    out = actor(torch.randn(100, 28) * 100)
    assert out.abs().max() <= 1.0  # tanh output
    assert critic(torch.randn(5, 28), torch.randn(5, 4)).shape == (5,)


def test_critic_step_follows_the_td_target_of_the_paper() -> None:
    torch.manual_seed(0)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), critic_lr=1e-3)
    b = Batch(torch.randn(64, 6), torch.rand(64, 2) * 2 - 1, torch.randn(64), torch.randn(64, 6),
              (torch.rand(64) < 0.3).float())
    gamma = 0.9
    with torch.no_grad():  # y_i = r_i + gamma (1 - d_i) Q'(s'_i, mu'(s'_i))
        y = b.r + gamma * (1 - b.d) * agent.critic_target(b.s2, agent.actor_target(b.s2))
        expected_loss = ((agent.critic(b.s, b.a) - y) ** 2).mean().item()
    stats = ddpg_update(agent, b, gamma=gamma, tau=0.01)
    assert stats.critic_loss == pytest.approx(expected_loss, rel=1e-6)
    # repeated steps on one batch drive the critic's loss down
    losses = [ddpg_update(agent, b, gamma=gamma, tau=0.01).critic_loss for _ in range(200)]
    assert losses[-1] < 0.2 * losses[0]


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


def test_actor_step_ascends_q_and_leaves_the_critic_alone() -> None:
    torch.manual_seed(1)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), actor_lr=1e-2, critic_lr=1e-12)
    s = torch.randn(128, 6)
    b = Batch(s, torch.zeros(128, 2), torch.zeros(128), s, torch.ones(128))
    q0 = agent.critic(s, agent.actor(s)).mean().item()
    for _ in range(50):
        ddpg_update(agent, b, gamma=0.0, tau=0.0 + 1e-9)
    assert agent.critic(s, agent.actor(s)).mean().item() > q0
    assert all(p.requires_grad for p in agent.critic.parameters())


def test_the_actor_step_backpropagates_into_the_actor_alone() -> None:
    """Oracle: on a copy of the agent, the critic step done by hand, then the actor loss's
    gradient with respect to the actor's parameters only (torch.autograd.grad)."""
    torch.manual_seed(2)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), actor_lr=1e-3, critic_lr=1e-3)
    b = Batch(torch.randn(64, 6), torch.rand(64, 2) * 2 - 1, torch.randn(64),
              torch.randn(64, 6), torch.zeros(64))
    ref = copy.deepcopy(agent)
    with torch.no_grad():
        y = b.r + 0.9 * ref.critic_target(b.s2, ref.actor_target(b.s2))
    ref.critic_opt.zero_grad()
    ((ref.critic(b.s, b.a) - y) ** 2).mean().backward()
    ref.critic_opt.step()
    critic_grad = [p.grad.clone() for p in ref.critic.parameters()]  # type: ignore[union-attr]
    pi = ref.actor(b.s)
    actor_loss = -ref.critic(b.s, pi).mean() + 0.5 * (pi**2).mean()
    actor_grad = torch.autograd.grad(actor_loss, list(ref.actor.parameters()))

    ddpg_update(agent, b, gamma=0.9, tau=0.1, action_l2=0.5, update_targets=False)
    for p, g in zip(agent.actor.parameters(), actor_grad, strict=True):
        torch.testing.assert_close(p.grad, g, rtol=0, atol=0)
    for p, g in zip(agent.critic.parameters(), critic_grad, strict=True):  # nothing added
        torch.testing.assert_close(p.grad, g, rtol=0, atol=0)
    assert all(p.requires_grad for p in agent.critic.parameters())


def test_numpy_actor_equals_the_torch_actor_to_float32_rounding() -> None:
    torch.manual_seed(3)
    actor = Actor(28, 4, (64, 32))
    with torch.no_grad():  # LayerNorm gains and shifts away from 1 and 0
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    s = (torch.randn(500, 28) * 2).clamp(-5, 5)
    with torch.no_grad():
        ref = actor(s).numpy()
    mu = NumpyActor.of(actor)
    np.testing.assert_allclose(mu(s.numpy()), ref, rtol=0, atol=2e-6)
    np.testing.assert_allclose(mu(s[0].numpy()), ref[0], rtol=0, atol=2e-6)  # one state
    # from the flat vector the collectors receive (parameters() order)
    flat = NumpyActor(28, 4, (64, 32))
    flat.load(torch.nn.utils.parameters_to_vector(actor.parameters()).detach().numpy())
    np.testing.assert_array_equal(flat(s.numpy()), mu(s.numpy()))
    with torch.no_grad():  # a copy: later changes to the torch actor do not reach it
        actor.net[0].weight.mul_(-1.0)
    np.testing.assert_allclose(mu(s.numpy()), ref, rtol=0, atol=2e-6)
    assert np.abs(NumpyActor.of(actor)(s.numpy()) - ref).max() > 0.1
    with pytest.raises(ValueError, match=r"shape \(3,\), expected \(4260,\)"):
        flat.load(np.zeros(3, np.float32))


@pytest.mark.parametrize("target_every", ["update", "cycle"])
def test_a_cycle_is_its_updates_in_order_then_the_polyak_step(target_every: str) -> None:
    """Oracle: ddpg_update on each minibatch in turn and polyak, the Polyak step after
    each (``update``) or once at the end (``cycle``)."""
    from esdrl.rl.ddpg import ddpg_cycle

    torch.manual_seed(4)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), actor_lr=1e-3, critic_lr=1e-3)
    batches = [Batch(torch.randn(32, 6), torch.rand(32, 2) * 2 - 1, torch.randn(32),
                     torch.randn(32, 6), torch.zeros(32), torch.rand(32))  # m-step discounts
               for _ in range(5)]
    ref = copy.deepcopy(agent)
    kw = dict(gamma=0.9, tau=0.1, action_l2=0.5, target_clip=(-3.0, 3.0))
    expected = [ddpg_update(ref, b, **kw, update_targets=target_every == "update")  # type: ignore[arg-type]
                for b in batches]
    if target_every == "cycle":
        polyak(ref.actor_target, ref.actor, 0.1)
        polyak(ref.critic_target, ref.critic, 0.1)
    got = ddpg_cycle(agent, batches, **kw, target_every=target_every)  # type: ignore[arg-type]
    assert got == expected
    for name, module in ref.modules().items():
        for p, q in zip(module.parameters(), agent.modules()[name].parameters(), strict=True):
            torch.testing.assert_close(q, p, rtol=0, atol=0)
    assert ddpg_cycle(agent, [], **kw) == []  # type: ignore[arg-type]


def test_polyak_is_the_convex_combination() -> None:
    a, b = torch.nn.Linear(3, 3), torch.nn.Linear(3, 3)
    wa, wb = a.weight.detach().clone(), b.weight.detach().clone()
    polyak(a, b, 0.25)
    torch.testing.assert_close(a.weight.detach(), 0.25 * wb + 0.75 * wa)
