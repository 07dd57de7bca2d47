"""The paper's distribution-shift scenarios (Section "Results") as Gymnasium environments.

Each scenario is a registered env, usable by any policy or controller: the observation and
action spaces are exactly the stock ones, ``info`` keeps every key of the base task (d1, d2,
is_success, contact, grasp, contact_end, grasp_end, unstable) and adds ``off_table`` and
``t``.

============================================  =====================  ==================
id (:func:`make_scenario` name)               shift                  horizon (steps)
============================================  =====================  ==================
``esdrl/FetchPushFrictionPatches-v0``         3 friction patches,    400 (16 s)
(``push-friction-patches``)                   fixed far goal
``esdrl/FetchPushFrictionPatchesCircle-v0``   3 friction patches,    600 (3 periods)
(``push-friction-patches-circle``)            goal on a circle
``esdrl/FetchPickAndPlaceTrack3D-v0``         goal on eq. goalPP     2000 (= T_z / 2)
(``pick-and-place-track3d``)
============================================  =====================  ==================

Horizons are ``max_episode_steps`` at registration; ``gym.make(id, max_episode_steps=N)``
overrides them. One step is 0.04 s. Scenario parameters are keyword arguments of
``gym.make`` / :func:`make_scenario` (the fields of :class:`FrictionPatchesConfig` and
:class:`Track3DConfig`), validated once, at construction, with a ``ValueError`` that names
the parameter and the value.

Where each part lives: :mod:`esdrl.envs.scenario_base` (table geometry, reach box,
validators, the shared :class:`ScenarioMixin`, and the conventions: time index, off-table,
start), :mod:`esdrl.envs.friction_patches` (the patches, their validated friction range and
its measurements), :mod:`esdrl.envs.track3d` (eq. goalPP). The registry itself (MuJoCo
Playground style: :data:`SCENARIOS`, :func:`register_scenario`, :func:`make_scenario`) is
:mod:`esdrl.envs.registry`, which imports no MuJoCo; this module re-exports it and every
public name of the three.

This module is not the place for shifts that apply to every task (block mass, actuation
gains): those are wrappers in :mod:`esdrl.envs.wrappers`.
"""

from __future__ import annotations

from typing import Any

from esdrl.envs.friction_patches import (
    MU_RANGE,
    PATCH_RGBA,
    FetchPushFrictionPatchesEnv,
    FrictionPatchesConfig,
    add_friction_patches,
    circle_goal,
    patch_solimp,
)
from esdrl.envs.registry import (
    SCENARIOS,
    Scenario,
    make_scenario,
    register_scenario,
    resolve_scenario,
    scenario_config,
)
from esdrl.envs.scenario_base import (
    BLOCK_HALF_SIZE,
    FLOAT_HEIGHT,
    GOAL_EDGE_MARGIN,
    GRIPPER_START_PICK_AND_PLACE,
    GRIPPER_START_PUSH,
    MIN_PERIOD_STEPS,
    REACH,
    TABLE_TOP_Z,
    TABLE_X,
    TABLE_Y,
    TRAINING_MU,
    ReachBox,
    ScenarioMixin,
    _fmt,
)
from esdrl.envs.track3d import FetchPickAndPlaceTrack3DEnv, Track3DConfig, goal_pp

__all__ = [
    "BLOCK_HALF_SIZE",
    "FLOAT_HEIGHT",
    "GOAL_EDGE_MARGIN",
    "GRIPPER_START_PICK_AND_PLACE",
    "GRIPPER_START_PUSH",
    "MIN_PERIOD_STEPS",
    "MU_RANGE",
    "PATCH_RGBA",
    "REACH",
    "SCENARIOS",
    "TABLE_TOP_Z",
    "TABLE_X",
    "TABLE_Y",
    "TRAINING_MU",
    "FetchPickAndPlaceTrack3DEnv",
    "FetchPushFrictionPatchesEnv",
    "FrictionPatchesConfig",
    "ReachBox",
    "Scenario",
    "ScenarioConfig",
    "ScenarioMixin",
    "Track3DConfig",
    "add_friction_patches",
    "circle_goal",
    "describe_scenario",
    "goal_pp",
    "make_scenario",
    "patch_solimp",
    "register_scenario",
    "resolve_scenario",
    "scenario_config",
]

ScenarioConfig = FrictionPatchesConfig | Track3DConfig


def describe_scenario(name: str, max_episode_steps: int | None = None, **overrides: Any) -> str:
    """A scenario's key numbers: patches, goal, block start and horizon, one per line."""
    s = resolve_scenario(name)
    cfg = scenario_config(name, **overrides)
    steps = s.max_episode_steps if max_episode_steps is None else max_episode_steps
    describe = getattr(cfg, "describe", None)
    lines = [f"{s.name} ({s.env_id})", *(describe() if callable(describe) else [repr(cfg)])]
    lines.append(f"robot start: stock reset (gripper at {_fmt(s.gripper_start_xy)} in xy)")
    lines.append(f"horizon: {steps} steps ({steps * 0.04:g} s)")
    return "\n".join(lines)
