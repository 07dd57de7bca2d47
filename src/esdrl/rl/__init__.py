"""DDPG training of Fetch policies, and loading of trained ones.

* :func:`train` / :class:`Trainer` -- the one trainer; presets in :mod:`esdrl.rl.config`.
* :func:`ddpg_update` -- the gradient step, next to the paper's equations.
* :func:`load_policy` -- a shipped or trained policy as a callable obs dict -> action.
* :func:`policy_from_sb3` -- a Stable-Baselines3 DDPG/TD3/SAC model as such a callable.
* :func:`load_policy_arg` -- any policy argument (a folder, a shipped name such as
  ``push-30``, an SB3 zip, ``module:function``, a plugin loader's) as such a callable: the
  one door every command's policy options go through (:mod:`esdrl.rl.loaders`).
* :func:`register_policy_loader` -- your own kind of policy argument (``--policy``).

The names load on first use (torch with them), so ``from esdrl.rl.config import
TrainConfig`` and ``esdrl train --help`` do not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from esdrl import _lazy

if TYPE_CHECKING:
    from esdrl.rl.checkpoint import CheckpointError
    from esdrl.rl.config import PRESETS, TrainConfig, preset
    from esdrl.rl.ddpg import Batch, DDPGAgent, ddpg_update
    from esdrl.rl.loaders import load_policy_arg, register_policy_loader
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
    "load_policy_arg",
    "policy_from_sb3",
    "preset",
    "pretrained_policy",
    "register_policy_loader",
    "train",
]

__getattr__, __dir__ = _lazy.attributes(__name__, {
    "CheckpointError": "esdrl.rl.checkpoint",
    "PRESETS": "esdrl.rl.config",
    "TrainConfig": "esdrl.rl.config",
    "preset": "esdrl.rl.config",
    "Batch": "esdrl.rl.ddpg",
    "DDPGAgent": "esdrl.rl.ddpg",
    "ddpg_update": "esdrl.rl.ddpg",
    "load_policy_arg": "esdrl.rl.loaders",
    "register_policy_loader": "esdrl.rl.loaders",
    "Policy": "esdrl.rl.policy",
    "load_policy": "esdrl.rl.policy",
    "pretrained_policy": "esdrl.rl.pretrained",
    "SB3Policy": "esdrl.rl.sb3",
    "policy_from_sb3": "esdrl.rl.sb3",
    "Trainer": "esdrl.rl.train",
    "TrainResult": "esdrl.rl.train",
    "train": "esdrl.rl.train",
})
