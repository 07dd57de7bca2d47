"""A plugin from outside the package (what a user writes): a controller, a wrapper, a
shift family and a plain-callable policy, registered through esdrl's public doors.

Load it with ``esdrl --plugin tests/plugins/myplugin.py CMD ...`` (a path) or
``esdrl CMD --plugin myplugin ...`` with this folder on ``PYTHONPATH`` (a module name).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from esdrl.control import ControllerSpec, ESDRLController, ESParams, register
from esdrl.envs import register_wrapper
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.families import Family, Severity, register_family


class ActionNoise(gym.ActionWrapper[Any, Any, Any]):
    """Adds N(0, std^2) to the three Cartesian commands (from the episode's generator)."""

    def __init__(self, env: gym.Env[Any, Any], std: float) -> None:
        super().__init__(env)
        if not std >= 0:
            raise ValueError(f"ActionNoise: std must be >= 0, got {std!r}")
        self.std = float(std)

    def action(self, action: Any) -> Any:
        a = np.array(action, dtype=np.float64)
        a[:3] += self.np_random.normal(0.0, self.std, 3)
        return np.clip(a, -1.0, 1.0)


def _half_alpha(pol: Any, p: Any, task: str, ra: int) -> ESDRLController:
    assert pol is not None and isinstance(p, ESParams)
    return ESDRLController(pol, dataclasses.replace(p, alpha=p.alpha / 2), task=task)


register(ControllerSpec(
    "es-drl-half", _half_alpha, "es-drl", ESParams, has_switch=True,
    label="ES-DRL (alpha / 2)", color="#000000"))

register_wrapper("ActionNoise", ActionNoise)

_PUSH = "esdrl/FetchPush-v0"
register_family(Family(
    "push-action-noise", "push", "push, Gaussian noise on the Cartesian commands",
    "command noise std", "push", "final_d2",
    (Severity("0", 0.0, EnvSpec(_PUSH)),
     *(Severity(f"{s:g}", s, EnvSpec(_PUSH, wrappers=(("ActionNoise", {"std": s}),)))
       for s in (0.1, 0.3, 0.6))),
    horizons=(100, 60), split="held-out"))


def push_towards_block(obs: dict[str, Any]) -> np.ndarray:
    """A plain callable policy: move the gripper to the block, then push it to the goal."""
    grip, block, goal = obs["observation"][:3], obs["achieved_goal"], obs["desired_goal"]
    behind = block - 0.06 * (goal - block) / (np.linalg.norm(goal - block) + 1e-9)
    target = behind if np.linalg.norm(grip[:2] - behind[:2]) > 0.02 else goal
    a = np.zeros(4)
    a[:3] = np.clip(10.0 * (target - grip), -1.0, 1.0)
    return a
