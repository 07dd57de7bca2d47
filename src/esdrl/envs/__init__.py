"""Fetch tasks in the paper's form, registered with Gymnasium on ``import esdrl``.

=================================  ==================================================
id                                 what it is
=================================  ==================================================
``esdrl/FetchPush-v0``             ``FetchPush-v4`` + eq. (reward), contact sensing
``esdrl/FetchPickAndPlace-v0``     ``FetchPickAndPlace-v4`` + eq. (reward), grasp sensing
=================================  ==================================================

The tasks are :mod:`esdrl.envs.fetch`; their reward, contact sensing and observation are
:mod:`esdrl.envs.reward`, :mod:`esdrl.envs.contact` and :mod:`esdrl.envs.observation`.
The paper's distribution-shift scenarios (friction patches, moving goals) are registered
too, see :mod:`esdrl.envs.scenarios` and :func:`make_scenario`; task-independent shifts are
wrappers in :mod:`esdrl.envs.wrappers`, and per-episode domain randomisation over them is
:class:`esdrl.envs.randomize.DomainRandomization`. Your own scenario or wrapper:
:func:`register_scenario`, :func:`register_wrapper` (:mod:`esdrl.envs.registry`).

Registering imports only Gymnasium: MuJoCo and Gymnasium-Robotics load with the first
environment built, or the first of the names below that needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from esdrl import _lazy
from esdrl.envs.registry import (
    EPISODE_STEPS,
    SCENARIOS,
    TASKS,
    make_scenario,
    register_envs,
    register_scenario,
    register_wrapper,
)

if TYPE_CHECKING:
    from esdrl.envs.fetch import FastFetchMixin, FetchPickAndPlaceEnv, FetchPushEnv
    from esdrl.envs.friction_patches import FetchPushFrictionPatchesEnv
    from esdrl.envs.randomize import DomainRandomization
    from esdrl.envs.reward import SUCCESS_DISTANCE, paper_reward
    from esdrl.envs.track3d import FetchPickAndPlaceTrack3DEnv
    from esdrl.envs.wrappers import ActuationGain, BlockFriction, MassScale

__all__ = [
    "EPISODE_STEPS",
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
    "register_scenario",
    "register_wrapper",
]

__getattr__, __dir__ = _lazy.attributes(__name__, {
    "SUCCESS_DISTANCE": "esdrl.envs.reward",
    "paper_reward": "esdrl.envs.reward",
    "FastFetchMixin": "esdrl.envs.fetch",
    "FetchPickAndPlaceEnv": "esdrl.envs.fetch",
    "FetchPushEnv": "esdrl.envs.fetch",
    "FetchPushFrictionPatchesEnv": "esdrl.envs.friction_patches",
    "DomainRandomization": "esdrl.envs.randomize",
    "FetchPickAndPlaceTrack3DEnv": "esdrl.envs.track3d",
    "ActuationGain": "esdrl.envs.wrappers",
    "BlockFriction": "esdrl.envs.wrappers",
    "MassScale": "esdrl.envs.wrappers",
})
