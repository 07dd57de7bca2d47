"""Fetch tasks in the paper's form, registered with Gymnasium on ``import esdrl``.

=================================  ==================================================
id                                 what it is
=================================  ==================================================
``esdrl/FetchPush-v0``             ``FetchPush-v4`` + eq. (reward), contact sensing
``esdrl/FetchPickAndPlace-v0``     ``FetchPickAndPlace-v4`` + eq. (reward), grasp sensing
=================================  ==================================================

The paper's distribution-shift scenarios (friction patches, moving goals) are registered
too, see :mod:`esdrl.envs.scenarios` and :func:`make_scenario`; task-independent shifts are
wrappers in :mod:`esdrl.envs.wrappers`, and per-episode domain randomisation over them is
:class:`esdrl.envs.randomize.DomainRandomization`.
"""

from __future__ import annotations

import contextlib
import io

import gymnasium as gym

# gymnasium_robotics prints a notice about its Adroit hand tasks to stderr on import; esdrl
# uses none of them, so keep it off every esdrl command's output.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401

from esdrl.envs.fetch import (
    SUCCESS_DISTANCE,
    FastFetchMixin,
    FetchPickAndPlaceEnv,
    FetchPushEnv,
    paper_reward,
)
from esdrl.envs.randomize import DomainRandomization
from esdrl.envs.scenarios import (
    SCENARIOS,
    FetchPickAndPlaceTrack3DEnv,
    FetchPushFrictionPatchesEnv,
    make_scenario,
    register_scenarios,
)
from esdrl.envs.wrappers import ActuationGain, BlockFriction, MassScale

__all__ = [
    "SCENARIOS",
    "SUCCESS_DISTANCE",
    "TASKS",
    "ActuationGain",
    "BlockFriction",
    "DomainRandomization",
    "FastFetchMixin",
    "FetchPickAndPlaceEnv",
    "FetchPickAndPlaceTrack3DEnv",
    "FetchPushEnv",
    "FetchPushFrictionPatchesEnv",
    "MassScale",
    "make_scenario",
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
    register_scenarios()


register_envs()
