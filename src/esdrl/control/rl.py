"""RL-only control: the frozen DDPG actor, a_t = mu_theta(s_t), with no exploration noise."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from esdrl.control.base import FloatArray, Obs, PolicyFn, as_action, check_obs

__all__ = ["RLController"]


class RLController:
    """Acts with the frozen policy at every step (beta_t = 1 throughout)."""

    name = "rl"

    def __init__(self, policy: PolicyFn) -> None:
        self.policy = policy

    @property
    def beta(self) -> int:
        return 1

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        pass

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        check_obs(obs)
        return as_action(self.policy(obs))
