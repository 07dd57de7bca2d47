"""One episode: build the env an experiment names, run a controller in it, keep the trace.

The env is described by an :class:`EnvSpec` (plain data, so it can be hashed and written
beside the results). A spec names either a registered gym id or a scenario known to
:func:`esdrl.envs.make_scenario`, plus the registered wrappers to apply
(:func:`esdrl.envs.register_wrapper`: those of :mod:`esdrl.envs.wrappers` and any a plugin
adds; one distribution shift each) and the horizon. Every experiment env runs under the
workspace guard (:class:`esdrl.envs.wrappers.WorkspaceGuard`), directly around the task and
inside the shifts, so that no controller can command the gripper out of the arm's
workspace, whatever a shift does to its commands.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from esdrl.control.base import Controller
from esdrl.experiments.metrics import Trajectory

__all__ = [
    "TABLE_TOP_Z",
    "EnvSpec",
    "EpisodeTrace",
    "Recorder",
    "make_env",
    "off_table",
    "require_info",
    "run_episode",
]

#: Table top height (m); a block centre below TABLE_TOP_Z - 0.05 has fallen off the table.
TABLE_TOP_Z = 0.40


@dataclass(frozen=True)
class EnvSpec:
    """An env to build: gym id or scenario name, its kwargs, wrappers and horizon.

    ``wrappers`` is a tuple of ``(registered wrapper name, kwargs)``, applied in order;
    ``guard`` puts :class:`~esdrl.envs.wrappers.WorkspaceGuard` around the task, inside them.
    """

    name: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    wrappers: tuple[tuple[str, Mapping[str, Any]], ...] = ()
    horizon: int = 50
    guard: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ValueError(f"EnvSpec.horizon must be an integer >= 1, got {self.horizon!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kwargs": dict(self.kwargs),
            "wrappers": [[w, dict(kw)] for w, kw in self.wrappers],
            "horizon": self.horizon,
            "guard": self.guard,
        }


def make_env(spec: EnvSpec) -> gym.Env[Any, Any]:
    """Build the env of ``spec``; the time limit is the spec's horizon. Any goal env runs
    under :class:`~esdrl.envs.goal.GoalInfo` (innermost), which adds to its info what the
    episode loop and the controllers read and the env does not report (nothing on esdrl's
    own tasks, which report it all); the guard applies to envs in the Fetch workspace
    (:attr:`~esdrl.envs.goal.GoalInfo.fetch_layout`) only."""
    from esdrl.envs.goal import GoalInfo
    from esdrl.envs.registry import is_registered, make_scenario, wrapper_class
    from esdrl.envs.wrappers import WorkspaceGuard

    if is_registered(spec.name):
        env: gym.Env[Any, Any] = gym.make(
            spec.name, max_episode_steps=spec.horizon, **dict(spec.kwargs)
        )
    else:
        env = make_scenario(spec.name, max_episode_steps=spec.horizon, **dict(spec.kwargs))
    env = goal = GoalInfo(env)
    if spec.guard and goal.fetch_layout:
        env = WorkspaceGuard(env)
    for wname, kw in spec.wrappers:
        env = wrapper_class(wname)(env, **dict(kw))
    return env


def require_info(env: gym.Env[Any, Any], keys: tuple[str, ...], who: str,
             info: Mapping[str, Any]) -> None:
    from esdrl.envs.goal import GoalInfo

    e: Any = env
    while isinstance(e, gym.Wrapper) and not isinstance(e, GoalInfo):
        e = e.env
    if isinstance(e, GoalInfo):
        e.require(keys, who)
    lacking = [k for k in keys if k not in info]
    if lacking:
        raise ValueError(f"{who} needs info[{lacking[0]!r}], which the env does not report")


@dataclass
class EpisodeTrace:
    """The trajectory plus, when asked for, the paths for figures (every ``stride`` steps).

    ``unstable`` is true when any step's info said the simulation went unstable
    (``info["unstable"]``; envs that do not report it count as stable).
    """

    trajectory: Trajectory
    block: NDArray[np.float64] | None = None
    goal: NDArray[np.float64] | None = None
    gripper: NDArray[np.float64] | None = None
    beta: NDArray[np.int8] | None = None
    unstable: bool = False


def off_table(obs: Mapping[str, Any], info: Mapping[str, Any]) -> bool:
    """Whether the block has left the table: the env's ``info["off_table"]`` if it says,
    else the block centre below :data:`TABLE_TOP_Z` - 0.05 m."""
    if "off_table" in info:
        return bool(info["off_table"])
    return bool(float(np.asarray(obs["achieved_goal"])[2]) < TABLE_TOP_Z - 0.05)


class Recorder:
    """What an episode loop keeps of each step: d2, the switch signal, off-table and
    unstable flags, beta, and (``keep_paths``) block, goal and gripper positions.

    One class for :func:`run_episode` and for episodes that fork from another's prefix
    (:mod:`esdrl.experiments.prefix`), so both keep exactly the same trace."""

    def __init__(self, signal_key: str, keep_paths: bool) -> None:
        self.signal_key, self.keep_paths = signal_key, keep_paths
        self.d2: list[float] = []
        self.sig: list[bool] = []
        self.off: list[bool] = []
        self.unstable: list[bool] = []
        self.paths: list[NDArray[np.float64]] = []
        self.beta: list[int] = []

    def record(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        """Keep what the reset (the first call) or a step returned."""
        self.d2.append(float(info["d2"]))
        self.sig.append(bool(info.get(self.signal_key, False)))
        self.off.append(off_table(obs, info))
        self.unstable.append(bool(info.get("unstable", False)))
        if self.keep_paths:
            self.paths.append(np.concatenate([obs["achieved_goal"], obs["desired_goal"],
                                              obs["observation"][:3]]))

    def prefix(self, n: int, beta: list[int]) -> Recorder:
        """A recorder holding this one's first ``n`` observations (the reset and steps
        1..n-1) and ``beta`` (another controller's, one per action so far)."""
        out = Recorder(self.signal_key, self.keep_paths)
        out.d2, out.sig, out.off = self.d2[:n], self.sig[:n], self.off[:n]
        out.unstable, out.paths, out.beta = self.unstable[:n], self.paths[:n], list(beta)
        return out

    def trace(self, horizon: int, has_switch: bool) -> EpisodeTrace:
        traj = Trajectory(
            d2=np.asarray(self.d2), signal=np.asarray(self.sig),
            beta=np.asarray(self.beta, dtype=np.int8), off_table=any(self.off),
            horizon=horizon, has_switch=has_switch,
        )
        if not self.keep_paths:
            return EpisodeTrace(traj, unstable=any(self.unstable))
        p = np.asarray(self.paths)
        return EpisodeTrace(traj, block=p[:, 0:3], goal=p[:, 3:6], gripper=p[:, 6:9],
                            beta=traj.beta, unstable=any(self.unstable))


def run_episode(
    env: gym.Env[Any, Any],
    controller: Controller,
    *,
    seed: int,
    horizon: int,
    signal_key: str,
    has_switch: bool,
    keep_paths: bool = False,
    on_step: Callable[[int, Mapping[str, Any], Mapping[str, Any]], None] | None = None,
    needs: tuple[str, ...] = (),
) -> EpisodeTrace:
    """Run one episode of at most ``horizon`` steps from ``env.reset(seed=seed)``.

    ``needs`` are the info keys the controller reads besides ``d2`` (its
    :func:`~esdrl.control.info_needs`): one the env neither reports nor lets esdrl derive is
    a ``ValueError`` naming it, the env and why, before the first step. The switch signal
    is recorded as False on an env that has none (then no controller needs it).
    ``on_step(t, obs, info)`` is called after the reset (t = 0) and each step t (the
    rollout's renderer); it must leave the env's state as it found it."""
    rec = Recorder(signal_key, keep_paths)
    obs, info = env.reset(seed=seed)
    require_info(env, ("d2", *needs), f"controller {controller.name!r}", info)
    controller.reset(obs, info)
    rec.record(obs, info)
    if on_step is not None:
        on_step(0, obs, info)
    for t in range(1, horizon + 1):
        action = controller.act(obs, info)
        rec.beta.append(controller.beta)
        obs, _, terminated, truncated, info = env.step(action)
        rec.record(obs, info)
        if on_step is not None:
            on_step(t, obs, info)
        if terminated or truncated:
            break
    return rec.trace(horizon, has_switch)
