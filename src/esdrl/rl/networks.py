"""Actor and critic of the paper (section "Actor-Critic Network Architecture").

Both are MLPs with two hidden layers of 256 units, each followed by LayerNorm and ReLU.
The actor ends in tanh (bounded actions in [-1, 1]); the critic takes ``[s; a]`` and ends
in a linear scalar. :class:`NumpyActor` is the actor's forward pass in numpy, what the
episodes act with (at a few states per call it is cheaper than torch's); it lives in
:mod:`esdrl.rl.numpy_actor`, which does not import torch, so a collector process does not
pay torch's import.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from esdrl.rl.numpy_actor import NumpyActor

__all__ = ["Actor", "Critic", "NumpyActor", "mlp"]


def mlp(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    """Linear -> LayerNorm -> ReLU per hidden layer, then a linear output layer."""
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(n_in, width), nn.LayerNorm(width), nn.ReLU()]
        n_in = width
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class Actor(nn.Module):
    """Deterministic policy a = mu(s; theta^mu) in [-1, 1]^n_a."""

    def __init__(self, n_state: int, n_action: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.net = mlp(n_state, hidden, n_action)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(s))


class Critic(nn.Module):
    """Action value Q(s, a; theta^Q) from the concatenated input [s; a]."""

    def __init__(self, n_state: int, n_action: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.net = mlp(n_state + n_action, hidden, 1)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        q: torch.Tensor = self.net(torch.cat([s, a], dim=-1))
        return q.squeeze(-1)
