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
its measurements), :mod:`esdrl.envs.track3d` (eq. goalPP). This module is the registry
(MuJoCo Playground style) and re-exports every public name of the three.

This module is not the place for shifts that apply to every task (block mass, actuation
gains): those are wrappers in :mod:`esdrl.envs.wrappers`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import gymnasium as gym

from esdrl.envs.friction_patches import (
    MU_RANGE,
    PATCH_RGBA,
    FetchPushFrictionPatchesEnv,
    FrictionPatchesConfig,
    add_friction_patches,
    circle_goal,
    patch_solimp,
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
    "register_scenarios",
    "resolve_scenario",
    "scenario_config",
]

ScenarioConfig = FrictionPatchesConfig | Track3DConfig


# -- registry (MuJoCo Playground style) -----------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One registered scenario: its name, Gymnasium id, entry point, defaults and horizon."""

    name: str
    env_id: str
    entry_point: str
    config: type[ScenarioConfig]
    max_episode_steps: int
    gripper_start_xy: tuple[float, float]
    kwargs: Mapping[str, Any] = field(default_factory=dict)


_MODULE = "esdrl.envs.scenarios"
#: name -> scenario. Horizons: fixed goal 400 steps (16 s, several times the ~50 a trained
#: push needs, so a slowed or adapting controller can finish), circle 600 (3 periods),
#: track 2000 (T_z / 2: the goal rises and returns to z0).
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("push-friction-patches", "esdrl/FetchPushFrictionPatches-v0",
                 f"{_MODULE}:FetchPushFrictionPatchesEnv", FrictionPatchesConfig, 400,
                 GRIPPER_START_PUSH),
        Scenario("push-friction-patches-circle", "esdrl/FetchPushFrictionPatchesCircle-v0",
                 f"{_MODULE}:FetchPushFrictionPatchesEnv", FrictionPatchesConfig, 600,
                 GRIPPER_START_PUSH, {"goal": "circle"}),
        Scenario("pick-and-place-track3d", "esdrl/FetchPickAndPlaceTrack3D-v0",
                 f"{_MODULE}:FetchPickAndPlaceTrack3DEnv", Track3DConfig, 2000,
                 GRIPPER_START_PICK_AND_PLACE),
    )
}


def register_scenarios() -> None:
    """Register every scenario with Gymnasium (idempotent)."""
    for s in SCENARIOS.values():
        if s.env_id not in gym.registry:
            gym.register(id=s.env_id, entry_point=s.entry_point,
                         max_episode_steps=s.max_episode_steps, kwargs=dict(s.kwargs))


def resolve_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (a :data:`SCENARIOS` name or its env id)."""
    for s in SCENARIOS.values():
        if name in (s.name, s.env_id):
            return s
    known = ", ".join(f"{s.name} ({s.env_id})" for s in SCENARIOS.values())
    raise ValueError(f"unknown scenario {name!r}; known scenarios: {known}")


def make_scenario(name: str, **overrides: Any) -> gym.Env[Any, Any]:
    """``gym.make`` of a scenario by name or id; ``overrides`` are scenario parameters or
    ``gym.make`` arguments (``max_episode_steps``, ``render_mode``, ...).

    >>> env = make_scenario("push-friction-patches", mu=(0.5, 1.0, 2.0))
    >>> env.unwrapped.scenario.mu
    (0.5, 1.0, 2.0)
    """
    register_scenarios()
    return gym.make(resolve_scenario(name).env_id, **overrides)


def scenario_config(name: str, **overrides: Any) -> ScenarioConfig:
    """A scenario's validated parameters without building the simulation."""
    s = resolve_scenario(name)
    valid = {f.name for f in fields(s.config)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown} for scenario {s.name!r}; valid: {sorted(valid)}"
        )
    return s.config(**{**s.kwargs, **overrides})


def describe_scenario(name: str, max_episode_steps: int | None = None, **overrides: Any) -> str:
    """A scenario's key numbers: patches, goal, block start and horizon, one per line."""
    s = resolve_scenario(name)
    cfg = scenario_config(name, **overrides)
    steps = s.max_episode_steps if max_episode_steps is None else max_episode_steps
    lines = [f"{s.name} ({s.env_id})", *cfg.describe()]
    lines.append(f"robot start: stock reset (gripper at {_fmt(s.gripper_start_xy)} in xy)")
    lines.append(f"horizon: {steps} steps ({steps * 0.04:g} s)")
    return "\n".join(lines)
