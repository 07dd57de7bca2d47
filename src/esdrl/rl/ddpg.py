"""The DDPG update (paper section "Deep Reinforcement Learning for Feedback Control").

One function, :func:`ddpg_update`, holds the whole gradient step so it can be read against
the paper's equations: the TD target (eq. after "Critic update"), the critic's mean squared
error, the deterministic policy gradient (eq. ``actor-grad``) and the Polyak step
(eq. after "target networks"). Everything else (replay, relabelling, normalisation) lives
elsewhere.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import torch
from torch import nn

from esdrl.rl.networks import Actor, Critic

__all__ = ["Batch", "DDPGAgent", "UpdateStats", "ddpg_cycle", "ddpg_update", "polyak"]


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
            # fused: one kernel for all of a step's tensors; foreach (esdrl's choice
            # before) runs per-tensor ops on CPU. 0.89-0.91x the update's time
            # (benchmarks/update_cost.py); it rounds differently from foreach.
            torch.optim.Adam(actor.parameters(), lr=actor_lr, fused=True),
            torch.optim.Adam(critic.parameters(), lr=critic_lr, fused=True),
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

    # Actor, eq. (actor-grad): ascend 1/N sum Q(s_i, mu(s_i)). Backpropagating into the
    # actor's parameters only, autograd skips the critic's weight-gradient matmuls.
    pi = actor(batch.s)
    actor_loss = -critic(batch.s, pi).mean()
    if action_l2 > 0.0:  # optional: penalty on action magnitude (not in the paper)
        actor_loss = actor_loss + action_l2 * pi.pow(2).mean()
    agent.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward(inputs=list(actor.parameters()))
    agent.actor_opt.step()

    # Targets: theta' <- tau theta + (1 - tau) theta'
    if update_targets:
        polyak(agent.actor_target, actor, tau)
        polyak(agent.critic_target, critic, tau)
    return UpdateStats(critic_loss.item(), actor_loss.item(), q.detach().mean().item())


def ddpg_cycle(
    agent: DDPGAgent,
    batches: Iterable[Batch],
    *,
    gamma: float,
    tau: float,
    action_l2: float = 0.0,
    target_clip: tuple[float, float] | None = None,
    target_every: Literal["update", "cycle"] = "update",
) -> list[UpdateStats]:
    """One gradient step per minibatch, in order (each drawn as it is needed); the Polyak
    step after every one (``target_every="update"``) or once after the last (``"cycle"``)."""
    per_update = target_every == "update"
    stats = [
        ddpg_update(agent, b, gamma=gamma, tau=tau, action_l2=action_l2,
                    target_clip=target_clip, update_targets=per_update)
        for b in batches
    ]
    if stats and not per_update:
        polyak(agent.actor_target, agent.actor, tau)
        polyak(agent.critic_target, agent.critic, tau)
    return stats
