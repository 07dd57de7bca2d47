"""DDPG training of Fetch policies, and loading of trained ones.

* :func:`train` / :class:`Trainer` -- the one trainer; presets in :mod:`esdrl.rl.config`.
* :func:`ddpg_update` -- the gradient step, next to the paper's equations.
* :func:`load_policy` -- a shipped or trained policy as a callable obs dict -> action.
* :func:`policy_from_sb3` -- a Stable-Baselines3 DDPG/TD3/SAC model as such a callable.
"""

from __future__ import annotations

from esdrl.rl.checkpoint import CheckpointError
from esdrl.rl.config import PRESETS, TrainConfig, preset
from esdrl.rl.ddpg import Batch, DDPGAgent, ddpg_update
from esdrl.rl.policy import Policy, load_policy
from esdrl.rl.pretrained import pretrained_policy
from esdrl.rl.sb3 import SB3Policy, policy_from_sb3
from esdrl.rl.train import Trainer, TrainResult, train

__all__ = [
    "PRESETS",
    "Batch",
    "CheckpointError",
    "DDPGAgent",
    "Policy",
    "SB3Policy",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "ddpg_update",
    "load_policy",
    "policy_from_sb3",
    "preset",
    "pretrained_policy",
    "train",
]
