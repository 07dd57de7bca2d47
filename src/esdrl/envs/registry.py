"""The registries of :mod:`esdrl.envs`: Gymnasium ids, scenarios and wrappers, by name.

This module imports Gymnasium and nothing heavier, so ``import esdrl`` registers every id
(``esdrl/FetchPush-v0``, the scenarios, and those a plugin adds) without loading MuJoCo:
an entry names its classes as ``"module:attribute"`` strings, imported when first used,
the way Gymnasium's own ``entry_point`` does.

* :func:`register_scenario` -- a scenario: a registered Gymnasium id with a config class
  (its validated parameters) and a horizon; :func:`make_scenario` builds it by name or id.
* :func:`register_wrapper` -- a wrapper an :class:`~esdrl.experiments.episode.EnvSpec` may
  name (``("MassScale", {"scale": 3.0})``); :func:`wrapper_class` resolves the name.
* :func:`env_task` -- the task of a Gymnasium id, the one map from ids to tasks.
* :func:`check_env_kwargs` -- ``gym.make`` keywords an id's constructor takes, checked
  before any work (an unknown keyword, ``render_mode="human"`` without a display).

The package's own entries go through the same two functions as a plugin's
(:mod:`esdrl.plugins`). An unknown name is an error that lists the known ones.

This module is not the place for the environments themselves (:mod:`esdrl.envs.fetch`,
:mod:`esdrl.envs.scenarios`, :mod:`esdrl.envs.wrappers`).
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, fields, is_dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import gymnasium as gym

if TYPE_CHECKING:
    from esdrl.control.base import Task

__all__ = [
    "EPISODE_STEPS",
    "SCENARIOS",
    "STOCK_TASKS",
    "TASKS",
    "WRAPPERS",
    "Scenario",
    "check_env_id",
    "check_env_kwargs",
    "code_revisions",
    "env_task",
    "esdrl_ids",
    "is_registered",
    "load_attr",
    "make_scenario",
    "register_envs",
    "register_scenario",
    "register_wrapper",
    "resolve_scenario",
    "scenario_config",
    "wrapper_class",
]

#: CLI task name -> registered env id.
TASKS: Mapping[str, str] = MappingProxyType({
    "push": "esdrl/FetchPush-v0",
    "pick-and-place": "esdrl/FetchPickAndPlace-v0",
})

#: Stock episode length of the Fetch tasks (steps of 0.04 s).
EPISODE_STEPS = 50

_TASK_ENTRY = {"esdrl/FetchPush-v0": "esdrl.envs.fetch:FetchPushEnv",
               "esdrl/FetchPickAndPlace-v0": "esdrl.envs.fetch:FetchPickAndPlaceEnv"}


def load_attr(ref: str | Any, what: str) -> Any:
    """``"module:attribute"`` imported (any other object is returned as it is).

    ``what`` names the thing in the error: ``"scenario 'x' config"``.
    """
    if not isinstance(ref, str):
        return ref
    module, sep, attr = ref.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"{what} {ref!r}: expected 'module:attribute'")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"{what} {ref!r}: module {module!r} has no {attr!r}") from None
    return obj


# -- scenarios (MuJoCo Playground style) ----------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One registered scenario: its name, Gymnasium id, entry point, config, horizon.

    ``entry_point`` and ``config`` are classes or ``"module:Class"`` strings (imported when
    first used). ``config`` is the dataclass of the scenario's parameters: it takes them
    as keyword arguments, validates them at construction and may have a ``describe()``
    returning lines for ``esdrl scenarios``. ``kwargs`` are the defaults ``gym.make``
    passes (``{"goal": "circle"}``); ``gripper_start_xy`` is where the stock reset puts the
    gripper (for the maps); ``task`` (``push`` or ``pick-and-place``) is the task whose
    policy and ES setting the commands use on it.
    """

    name: str
    env_id: str
    entry_point: str | Any
    config: str | Any
    max_episode_steps: int
    gripper_start_xy: tuple[float, float]
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    task: str | None = None
    revision: int | str | None = None
    """A plugin's scenario: the version of its code, in the key of its episodes (None: a
    digest of the file that defines its entry point and config; :mod:`esdrl.plugins`)."""

    def __post_init__(self) -> None:
        if self.task is not None and self.task not in TASKS:
            raise ValueError(f"Scenario.task must be one of {sorted(TASKS)} or None, got "
                             f"{self.task!r}")
        for attr in ("name", "env_id"):
            v = getattr(self, attr)
            if not isinstance(v, str) or not v:
                raise ValueError(f"Scenario.{attr} must be a non-empty string, got {v!r}")
        if "/" in self.name or self.name.startswith("E"):
            raise ValueError(f"Scenario.name {self.name!r}: must not contain '/' or start "
                             "with 'E' (those name Gymnasium ids and experiment cells)")
        steps = self.max_episode_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ValueError(f"Scenario.max_episode_steps must be an integer >= 1, got "
                             f"{steps!r}")

    def config_type(self) -> Any:
        """The config class (imported now if given as a string)."""
        cls = load_attr(self.config, f"scenario {self.name!r} config")
        if not (isinstance(cls, type) and is_dataclass(cls)):
            raise ValueError(f"scenario {self.name!r}: config {self.config!r} is not a "
                             "dataclass")
        return cls


_SCENARIOS: dict[str, Scenario] = {}
#: name -> scenario, read-only (:func:`register_scenario` adds to it).
SCENARIOS: Mapping[str, Scenario] = MappingProxyType(_SCENARIOS)


def _gym_register(env_id: str, entry_point: str | Any, max_episode_steps: int,
                  kwargs: Mapping[str, Any]) -> None:
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps,
                     kwargs=dict(kwargs))


def register_scenario(scenario: Scenario, *, replace: bool = False) -> Scenario:
    """Add a scenario to :data:`SCENARIOS` and register its id with Gymnasium.

    A name or id already taken is an error unless ``replace`` (then the Gymnasium entry is
    replaced as well).
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"register_scenario needs a Scenario, got {type(scenario).__name__}")
    clash = [s for s in _SCENARIOS.values() if s.name != scenario.name
             and s.env_id == scenario.env_id]
    if clash:
        raise ValueError(f"scenario {scenario.name!r}: id {scenario.env_id!r} is already "
                         f"scenario {clash[0].name!r}'s")
    if scenario.name in _SCENARIOS and not replace:
        raise ValueError(f"scenario {scenario.name!r} is already registered (pass "
                         "replace=True to replace it)")
    if replace and scenario.env_id in gym.registry:
        del gym.registry[scenario.env_id]
    _SCENARIOS[scenario.name] = scenario
    _gym_register(scenario.env_id, scenario.entry_point, scenario.max_episode_steps,
                  scenario.kwargs)
    return scenario


def resolve_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (a :data:`SCENARIOS` name or its env id)."""
    for s in _SCENARIOS.values():
        if name in (s.name, s.env_id):
            return s
    known = ", ".join(f"{s.name} ({s.env_id})" for s in _SCENARIOS.values())
    raise ValueError(f"unknown scenario {name!r}; known scenarios: {known}")


def make_scenario(name: str, **overrides: Any) -> gym.Env[Any, Any]:
    """``gym.make`` of a scenario by name or id; ``overrides`` are scenario parameters or
    ``gym.make`` arguments (``max_episode_steps``, ``render_mode``, ...).

    >>> env = make_scenario("push-friction-patches", mu=(0.5, 1.0, 2.0))
    >>> env.unwrapped.scenario.mu
    (0.5, 1.0, 2.0)
    """
    return gym.make(resolve_scenario(name).env_id, **overrides)


def scenario_config(name: str, **overrides: Any) -> Any:
    """A scenario's validated parameters without building the simulation."""
    s = resolve_scenario(name)
    cls = s.config_type()
    valid = {f.name for f in fields(cls)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown} for scenario {s.name!r}; valid: {sorted(valid)}"
        )
    return cls(**{**s.kwargs, **overrides})


# -- wrappers -------------------------------------------------------------------------------
_WRAPPERS: dict[str, str | Any] = {}
_WRAPPER_REVISIONS: dict[str, int | str | None] = {}
#: wrapper name -> class or ``"module:Class"``, read-only (:func:`register_wrapper`).
WRAPPERS: Mapping[str, str | Any] = MappingProxyType(_WRAPPERS)


def register_wrapper(name: str, wrapper: str | Any, *, replace: bool = False,
                     revision: int | str | None = None) -> None:
    """Let env specs name ``wrapper`` (a ``gym.Wrapper`` class, or ``"module:Class"``) as
    ``name``; it is built as ``wrapper(env, **kwargs)``. A plugin's ``revision`` is the
    version of its code, in the key of its episodes (None: a digest of the file that
    defines it; :func:`esdrl.plugins.code_revision`)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"wrapper name must be a non-empty string, got {name!r}")
    if isinstance(wrapper, str):
        if ":" not in wrapper:
            raise ValueError(f"wrapper {name!r}: {wrapper!r} is not 'module:Class'")
    elif not callable(wrapper):
        raise TypeError(f"wrapper {name!r}: {wrapper!r} is neither a class nor 'module:Class'")
    if name in _WRAPPERS and not replace and _WRAPPERS[name] != wrapper:
        raise ValueError(f"wrapper {name!r} is already registered (pass replace=True to "
                         "replace it)")
    _WRAPPERS[name] = wrapper
    _WRAPPER_REVISIONS[name] = revision


def code_revisions(env: str, wrappers: Iterable[str] = ()) -> dict[str, str]:
    """The code revisions (:func:`esdrl.plugins.code_revision`) of an env and wrappers by
    name, each by ``"env NAME"``, ``"env NAME config"`` or ``"wrapper NAME"``: what an
    episode's key adds for the code that is not the package's (nothing for the package's
    own, so their episodes keep their keys). ``env`` is a Gymnasium id or a scenario name;
    an unknown one gives nothing here (building it fails with the error that lists ids)."""
    from esdrl.plugins import code_revision

    out: dict[str, str] = {}

    def add(label: str, obj: Any, revision: int | str | None = None) -> None:
        if (r := code_revision(obj, revision, what=label)) is not None:
            out[label] = r

    scenario = next((s for s in _SCENARIOS.values() if env in (s.name, s.env_id)), None)
    env_id = scenario.env_id if scenario is not None else env
    if scenario is not None:
        add(f"env {env_id}", scenario.entry_point, scenario.revision)
        if scenario.revision is None:
            add(f"env {env_id} config", scenario.config)
    elif env_id in gym.registry:
        entry = gym.registry[env_id].entry_point
        if entry is not None:
            add(f"env {env_id}", entry)
    for name in wrappers:
        if name in _WRAPPERS:
            add(f"wrapper {name}", _WRAPPERS[name], _WRAPPER_REVISIONS[name])
    return out


def wrapper_class(name: str) -> Any:
    """The wrapper registered as ``name``; an unknown name lists the known ones."""
    if name not in _WRAPPERS:
        raise ValueError(f"unknown wrapper {name!r}; known: {sorted(_WRAPPERS)}")
    return load_attr(_WRAPPERS[name], f"wrapper {name!r}")


# -- the package's own entries, through the same doors --------------------------------------
_M = "esdrl.envs"
# Where the stock reset puts the gripper (esdrl.envs.scenario_base.GRIPPER_START_PUSH and
# GRIPPER_START_PICK_AND_PLACE, written out here so that registering imports no MuJoCo;
# tests/test_plugins.py checks they agree).
_PUSH_XY, _PNP_XY = (1.363, 0.749), (1.342, 0.749)
for _scenario in (
    Scenario("push-friction-patches", "esdrl/FetchPushFrictionPatches-v0",
             f"{_M}.friction_patches:FetchPushFrictionPatchesEnv",
             f"{_M}.friction_patches:FrictionPatchesConfig", 400, _PUSH_XY, task="push"),
    Scenario("push-friction-patches-circle", "esdrl/FetchPushFrictionPatchesCircle-v0",
             f"{_M}.friction_patches:FetchPushFrictionPatchesEnv",
             f"{_M}.friction_patches:FrictionPatchesConfig", 600, _PUSH_XY,
             {"goal": "circle"}, task="push"),
    Scenario("pick-and-place-track3d", "esdrl/FetchPickAndPlaceTrack3D-v0",
             f"{_M}.track3d:FetchPickAndPlaceTrack3DEnv", f"{_M}.track3d:Track3DConfig", 2000,
             _PNP_XY, task="pick-and-place"),
):
    register_scenario(_scenario)
for _name in ("MassScale", "ActuationGain", "BlockFriction", "GainDrift", "ActionRotation",
              "GoalBias", "BlockBias", "WorkspaceGuard", "ActionLatency", "ActionDeadzone",
              "ActionBias", "GripperNoise"):
    register_wrapper(_name, f"{_M}.wrappers:{_name}")
register_wrapper("DomainRandomization", f"{_M}.randomize:DomainRandomization")


def esdrl_ids() -> list[str]:
    """esdrl's registered Gymnasium ids (``esdrl/...``), sorted: what an error about an
    unknown id lists."""
    return sorted(i for i in gym.registry if i.startswith("esdrl/"))


def is_registered(env_id: str) -> bool:
    """Whether ``env_id`` is a registered Gymnasium id, Gymnasium-Robotics' own included:
    an id not registered yet registers them first (``gym.register_envs``, once; only then is
    Gymnasium-Robotics imported), so ``FetchPush-v4`` is known wherever esdrl takes an id."""
    if env_id in gym.registry:
        return True
    _register_robotics()
    return env_id in gym.registry


def _register_robotics() -> None:
    import contextlib
    import io

    # Gymnasium-Robotics prints a notice about its Adroit tasks on import (esdrl.envs.fetch).
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)


def check_env_id(env_id: str, what: str = "env", hint: str = "a plugin may register more") -> None:
    """A ``ValueError`` unless ``env_id`` is a registered Gymnasium id
    (:func:`is_registered`): it names the id as ``what``, lists esdrl's ids and ends with
    ``hint`` (where to find the others)."""
    if not is_registered(env_id):
        raise ValueError(f"{what} {env_id!r}: not a registered Gymnasium id; esdrl's: "
                         f"{', '.join(esdrl_ids())} ({hint})")


#: Gymnasium-Robotics' ids of the two tasks esdrl's are built from (stock reward and info).
STOCK_TASKS: Mapping[str, str] = MappingProxyType({
    "FetchPush-v4": "push",
    "FetchPickAndPlace-v4": "pick-and-place",
})


#: ``gym.make``'s own keywords: they never reach the env's constructor.
_MAKE_KEYWORDS = frozenset(inspect.signature(gym.make).parameters) - {"id", "kwargs"}


def _constructor_keywords(creator: Any) -> set[str] | None:
    """The keywords ``creator`` (an env class or function) takes, following ``**kwargs`` up
    a class's MRO to the ``__init__`` that names its own, plus a scenario's parameters (the
    fields of its ``config_class``); None when one takes anything."""
    def named(fn: Any) -> tuple[set[str], bool]:
        params = inspect.signature(fn).parameters.values()
        return ({p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
                - {"self"}, any(p.kind is p.VAR_KEYWORD for p in params))

    if not isinstance(creator, type):
        names, anything = named(creator)
        return None if anything else names
    config = getattr(creator, "config_class", None)  # a scenario's parameters (ScenarioMixin)
    out: set[str] = {f.name for f in fields(config)} if is_dataclass(config) else set()
    for klass in creator.__mro__:
        init = klass.__dict__.get("__init__")
        if klass is object or init is None:
            continue
        names, anything = named(init)
        out |= names
        if not anything:
            return out
    return out  # every __init__ passes **kwargs on, to object's, which takes none


def check_env_kwargs(env_id: str, kwargs: Mapping[str, Any],
                     what: str = "env_kwargs") -> None:
    """A ``ValueError`` naming ``what`` unless ``gym.make(env_id, **kwargs)`` can take
    ``kwargs``: each keyword is ``gym.make``'s own or one the env's constructor takes (a
    ``TypeError`` in every worker otherwise), and ``render_mode="human"`` is refused without
    a display (GLFW aborts the process). Imports the env's module, not its simulation."""
    from gymnasium.envs.registration import load_env_creator

    check_env_id(env_id, what)
    spec = gym.spec(env_id)
    merged = {**spec.kwargs, **kwargs}
    if (merged.get("render_mode") == "human" and sys.platform.startswith("linux")
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
        raise ValueError(f"{what}: render_mode 'human' needs a display and DISPLAY is unset; "
                         "use 'rgb_array' (esdrl rollout writes a video)")
    creator = (load_env_creator(spec.entry_point) if isinstance(spec.entry_point, str)
               else spec.entry_point)
    takes = _constructor_keywords(creator) if creator is not None else None
    if takes is None:
        return
    unknown = sorted(set(kwargs) - takes - _MAKE_KEYWORDS)
    if unknown:
        raise ValueError(f"{what}: {env_id} takes no keyword {', '.join(map(repr, unknown))}; "
                         f"it takes {sorted(takes | _MAKE_KEYWORDS)}")


def env_task(env_id: str, task: str | None = None) -> Task:
    """The task of a registered Gymnasium id, the one map from ids to tasks: the two tasks'
    ids are theirs (:data:`TASKS`, and Gymnasium-Robotics' :data:`STOCK_TASKS`), a
    scenario's is its :attr:`Scenario.task`; another id
    needs ``task``, and a ``task`` given must agree. An unknown id lists esdrl's.

    >>> env_task("esdrl/FetchPushFrictionPatches-v0"), env_task("CartPole-v1", "push")
    ('push', 'push')
    """
    check_env_id(env_id)
    known: dict[str, str] = {i: t for t, i in TASKS.items()}
    known.update(STOCK_TASKS)
    known.update({s.env_id: s.task for s in _SCENARIOS.values() if s.task is not None})
    found = known.get(env_id)
    if task is not None and task not in TASKS:
        raise ValueError(f"task {task!r} unknown; known: {sorted(TASKS)}")
    if found is not None and task is not None and task != found:
        raise ValueError(f"task {task!r}: env {env_id!r} is a {found!r} env")
    if found is None and task is None:
        raise ValueError(f"env {env_id!r}: esdrl does not know its task; name it with "
                         f"task= or --task ({', '.join(sorted(TASKS))})")
    return "push" if (found or task) == "push" else "pick-and-place"


def register_envs() -> None:
    """Register the esdrl ids with Gymnasium (idempotent): the two tasks and every scenario."""
    for env_id, entry_point in _TASK_ENTRY.items():
        _gym_register(env_id, entry_point, EPISODE_STEPS, {})
    for s in _SCENARIOS.values():
        _gym_register(s.env_id, s.entry_point, s.max_episode_steps, s.kwargs)


register_envs()
