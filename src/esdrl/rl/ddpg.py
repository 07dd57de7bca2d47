"""The DDPG update (paper section "Deep Reinforcement Learning for Feedback Control").

One function, :func:`ddpg_update`, holds the whole gradient step so it can be read against
the paper's equations: the TD target (eq. after "Critic update"), the critic's mean squared
error, the deterministic policy gradient (eq. ``actor-grad``) and the Polyak step
(eq. after "target networks"). Everything else (replay, relabelling, normalisation) lives
elsewhere.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from esdrl.rl.networks import Actor, Critic

__all__ = ["Batch", "DDPGAgent", "UpdateStats", "ddpg_update", "polyak"]


class Batch(NamedTuple):
    """A minibatch {(s_i, a_i, r_i, s'_i, d_i)}, states already normalised; ``discount``
    holds per-sample bootstrap discounts gamma^m_i (m-step returns), None: the scalar gamma."""

    s: torch.Tensor
    a: torch.Tensor
    r: torch.Tensor
    s2: torch.Tensor
    d: torch.Tensor
    discount: torch.Tensor | None = None


class UpdateStats(NamedTuple):
    critic_loss: float
    actor_loss: float
    q_mean: float


@dataclass
class DDPGAgent:
    """Actor, critic, their target networks and optimisers."""

    actor: Actor
    critic: Critic
    actor_target: Actor
    critic_target: Critic
    actor_opt: torch.optim.Optimizer
    critic_opt: torch.optim.Optimizer

    @classmethod
    def create(
        cls,
        n_state: int,
        n_action: int,
        *,
        hidden: tuple[int, ...] = (256, 256),
        actor_lr: float = 1e-4,
        critic_lr: float = 1e-4,
    ) -> DDPGAgent:
        actor, critic = Actor(n_state, n_action, hidden), Critic(n_state, n_action, hidden)
        actor_target, critic_target = copy.deepcopy(actor), copy.deepcopy(critic)
        for p in (*actor_target.parameters(), *critic_target.parameters()):
            p.requires_grad_(False)
        return cls(
            actor,
            critic,
            actor_target,
            critic_target,
            torch.optim.Adam(actor.parameters(), lr=actor_lr, foreach=True),
            torch.optim.Adam(critic.parameters(), lr=critic_lr, foreach=True),
        )

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor_opt": self.actor_opt, "critic_opt": self.critic_opt}

    def modules(self) -> dict[str, nn.Module]:
        return {
            "actor": self.actor,
            "critic": self.critic,
            "actor_target": self.actor_target,
            "critic_target": self.critic_target,
        }


def polyak(target: nn.Module, source: nn.Module, tau: float) -> None:
    """theta' <- tau * theta + (1 - tau) * theta'  (one fused op over all tensors)."""
    with torch.no_grad():
        t: list[torch.Tensor] = list(target.parameters())
        s: list[torch.Tensor] = list(source.parameters())
        torch._foreach_lerp_(t, s, tau)


def ddpg_update(
    agent: DDPGAgent,
    batch: Batch,
    *,
    gamma: float,
    tau: float,
    action_l2: float = 0.0,
    target_clip: tuple[float, float] | None = None,
    update_targets: bool = True,
) -> UpdateStats:
    """One DDPG gradient step on a minibatch; returns the losses and mean Q."""
    actor, critic = agent.actor, agent.critic
    # Critic: y_i = r_i + gamma (1 - d_i) Q'(s'_i, mu'(s'_i));  L = 1/N sum (Q(s_i,a_i) - y_i)^2
    with torch.no_grad():
        disc = gamma if batch.discount is None else batch.discount  # gamma^m for m steps
        y = batch.r + disc * (1.0 - batch.d) * agent.critic_target(
            batch.s2, agent.actor_target(batch.s2)
        )
        if target_clip is not None:  # optional: the returns' known range (not in the paper)
            y = y.clamp(*target_clip)
    q = critic(batch.s, batch.a)
    critic_loss = (q - y).pow(2).mean()
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    agent.critic_opt.step()

    # Actor, eq. (actor-grad): ascend 1/N sum Q(s_i, mu(s_i)). The critic's weights get no
    # gradient here (only its input does), which skips their weight-gradient matmuls.
    for p in critic.parameters():
        p.requires_grad_(False)
    pi = actor(batch.s)
    actor_loss = -critic(batch.s, pi).mean()
    if action_l2 > 0.0:  # optional: penalty on action magnitude (not in the paper)
        actor_loss = actor_loss + action_l2 * pi.pow(2).mean()
    agent.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward()
    agent.actor_opt.step()
    for p in critic.parameters():
        p.requires_grad_(True)

    # Targets: theta' <- tau theta + (1 - tau) theta'
    if update_targets:
        polyak(agent.actor_target, actor, tau)
        polyak(agent.critic_target, critic, tau)
    return UpdateStats(critic_loss.item(), actor_loss.item(), q.detach().mean().item())
