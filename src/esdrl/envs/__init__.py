"""Fetch tasks in the paper's form, registered with Gymnasium on ``import esdrl``.

=================================  ==================================================
id                                 what it is
=================================  ==================================================
``esdrl/FetchPush-v0``             ``FetchPush-v4`` + eq. (reward), contact sensing
``esdrl/FetchPickAndPlace-v0``     ``FetchPickAndPlace-v4`` + eq. (reward), grasp sensing
=================================  ==================================================
"""

from __future__ import annotations

import gymnasium as gym

from esdrl.envs.fetch import (
    SUCCESS_DISTANCE,
    FastFetchMixin,
    FetchPickAndPlaceEnv,
    FetchPushEnv,
    paper_reward,
)

__all__ = [
    "SUCCESS_DISTANCE",
    "TASKS",
    "FastFetchMixin",
    "FetchPickAndPlaceEnv",
    "FetchPushEnv",
    "paper_reward",
    "register_envs",
]

#: CLI task name -> registered env id.
TASKS = {
    "push": "esdrl/FetchPush-v0",
    "pick-and-place": "esdrl/FetchPickAndPlace-v0",
}

#: Stock episode length of the Fetch tasks (steps of 0.04 s).
EPISODE_STEPS = 50


def register_envs() -> None:
    """Register the esdrl environments with Gymnasium (idempotent)."""
    specs = {
        "esdrl/FetchPush-v0": "esdrl.envs.fetch:FetchPushEnv",
        "esdrl/FetchPickAndPlace-v0": "esdrl.envs.fetch:FetchPickAndPlaceEnv",
    }
    for env_id, entry_point in specs.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=EPISODE_STEPS)


register_envs()
