"""Prefix sharing: the controllers of one (env, seed, policy) fork from the policy's episode.

Most controllers act exactly as the policy alone (RL-only) until some step: es-rescue until
its trigger fires (in many episodes it never does), ES-DRL and re-acquire until the first
contact or grasp, es-goal and es-residual until they start. Run from reset, each of them
recomputes that prefix: the env steps and the policy's forward pass. Here the episode of the
policy alone (the *trunk*, :class:`~esdrl.control.rl.RLController`) runs once, and every
other controller of the same env, seed and policy (a *branch*) follows it:

* At each step t the trunk computes its action a^RL_t and every branch still attached
  computes its own a^c_t from the same observation and info, which it has seen, like every
  one before, exactly as it would have from reset.
* While a^c_t equals a^RL_t bit for bit, the env's next state is the trunk's: the branch
  stays attached and shares it.
* At the first step where they differ, the branch *departs*: the env's state before step
  t, as the trunk has left it, is taken (:class:`esdrl.envs.snapshot.EnvState`: MuJoCo's
  data by ``mj_copyData``, with qpos, qvel, act, warm start, time and the contact sensors'
  history; the model arrays a shift may change; every wrapper's, the goal's and the task's
  Python state, every random stream), and once the trunk has ended the state is put back
  and the branch runs from a^c_t on, alone, to the end of its episode.
* A branch that never departs ends with the trunk, with the trunk's trace and its own beta.

Nothing is assumed about when a controller departs: the runner detects it by comparing
actions, so a branch's record is the one its episode from reset gives, field for field and
bit for bit (``tests/test_prefix.py`` checks that on every controller and every atlas
family), as long as the controller is a deterministic function of what it has seen (every
controller of the package is; a plugin's says so with ``ControllerSpec.forks``) and the
env a deterministic function of its state and the action. The policy's forward pass is
computed once per step for the trunk and every attached branch (:class:`SharedForward`):
the same observation gives the same action, bit for bit, for a policy that is a pure
function of it (esdrl's and Stable-Baselines3's; a loader's policy is called each time).

What a step costs is charged to who needs it: the trunk's env steps and forward passes to
the trunk, a branch's own ``act`` calls, its copy of the env and its steps after departing
to the branch (each record's ``wall_s``).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from esdrl.control.base import Controller, Obs, PolicyFn
from esdrl.envs.snapshot import EnvState
from esdrl.experiments.episode import EpisodeTrace, Recorder, require_info

__all__ = ["Branch", "SharedForward", "run_shared"]


def _same_bits(a: NDArray[Any], b: NDArray[Any]) -> bool:
    """Equal bit for bit: dtype, shape and bytes (-0.0 is not 0.0, NaN equals its bits)."""
    return bool(a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes())


class SharedForward:
    """A pure policy whose output for the last observation is kept: the trunk and every
    attached branch ask it for the same observation in one step, and it computes once.

    The observation is compared by content (every entry's dtype, shape and bytes), so a
    controller that asks for another observation (es-goal's shifted goal) gets its own
    forward pass. Each caller gets its own copy of the output."""

    def __init__(self, policy: PolicyFn) -> None:
        self.policy = policy
        self.meta = getattr(policy, "meta", None)
        self._obs: dict[str, NDArray[Any]] | None = None
        self._out: NDArray[Any] | None = None

    def _same(self, obs: Obs) -> bool:
        seen = self._obs
        if seen is None or seen.keys() != obs.keys():
            return False
        return all(_same_bits(np.asarray(v), seen[k]) for k, v in obs.items())

    def __call__(self, obs: Obs) -> NDArray[Any]:
        if not self._same(obs):
            out = np.asarray(self.policy(obs))
            self._obs = {k: np.array(v, copy=True) for k, v in obs.items()}
            self._out = out.copy()
            return out
        assert self._out is not None
        return self._out.copy()


@dataclass
class Branch:
    """A controller that follows the trunk until it departs; after :func:`run_shared`,
    its ``trace``, the step it departed at (``departed``, None: never) and its ``wall_s``."""

    controller: Controller
    has_switch: bool
    needs: tuple[str, ...] = ()
    trace: EpisodeTrace | None = None
    departed: int | None = None
    wall_s: float = 0.0
    _beta: list[int] = field(default_factory=list)


@dataclass
class _Fork:
    """Branches that departed together: at step ``t`` they all chose ``action`` (the same
    bits), from the env ``state`` the run they followed had reached; ``rec`` holds the
    records up to there."""

    members: list[Branch]
    t: int
    action: NDArray[np.float64]
    state: EnvState
    rec: Recorder


def _follow(env: gym.Env[Any, Any], leader: Controller, followers: list[Branch],
            rec: Recorder, obs: Any, info: Any, t: int, horizon: int, forks: list[_Fork],
            *, stop_alone: bool, lead_beta: list[int]) -> tuple[list[Branch], float]:
    """From the observation of step ``t - 1``: the leader acts and steps the env; every
    follower computes its action beside it; a follower whose action differs departs
    (with every follower choosing the same action at the same step, as one fork). Return
    the followers still attached at the end and the leader's seconds."""
    lead_s = 0.0
    while t <= horizon:
        if stop_alone and not followers:
            break
        t1 = time.perf_counter()
        a_lead = leader.act(obs, info)
        lead_beta.append(leader.beta)
        lead_s += time.perf_counter() - t1
        still: list[Branch] = []
        departing: dict[bytes, _Fork] = {}
        for b in followers:
            t1 = time.perf_counter()
            a = b.controller.act(obs, info)
            b._beta.append(b.controller.beta)
            if _same_bits(a, a_lead):
                still.append(b)
            else:  # departs: the env as the leader left it before step t
                b.departed = t if b.departed is None else b.departed
                key = a.dtype.str.encode() + a.tobytes()
                if key in departing:
                    departing[key].members.append(b)
                else:
                    departing[key] = _Fork([b], t, a, EnvState(env),
                                           rec.prefix(len(rec.d2), []))
            b.wall_s += time.perf_counter() - t1
        forks.extend(departing.values())
        followers = still
        t1 = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(a_lead)
        rec.record(obs, info)
        lead_s += time.perf_counter() - t1
        t += 1
        if terminated or truncated:
            break
    return followers, lead_s


def run_shared(
    env: gym.Env[Any, Any],
    trunk: Controller,
    branches: Sequence[Branch],
    *,
    seed: int,
    horizon: int,
    signal_key: str,
    keep_paths: bool = False,
    trunk_needed: bool = True,
    trunk_has_switch: bool = False,
) -> tuple[EpisodeTrace | None, float]:
    """Run the trunk's episode from ``env.reset(seed=seed)`` and every branch beside it
    (module docstring); return the trunk's trace (None when not ``trunk_needed``: the
    trunk then stops as soon as every branch has departed) and its ``wall_s``.

    Branches that depart at the same step with the same action go on together, the first
    of them leading the others, which depart from it in turn where their actions differ
    (ES-DRL and its re-acquiring variant share their ES phase until the variant returns
    to the policy). Each branch's ``trace``, ``departed`` (from the trunk) and ``wall_s``
    are filled in. An info key a controller needs and the env lacks is the error
    :func:`~esdrl.experiments.episode.run_episode` gives, before the first step."""
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed)
    require_info(env, ("d2",), f"controller {trunk.name!r}", info)
    for b in branches:
        require_info(env, ("d2", *b.needs), f"controller {b.controller.name!r}", info)
    trunk.reset(obs, info)
    rec = Recorder(signal_key, keep_paths)
    rec.record(obs, info)
    trunk_s = time.perf_counter() - t0
    for b in branches:
        t1 = time.perf_counter()
        b.controller.reset(obs, info)
        b.wall_s += time.perf_counter() - t1
    forks: list[_Fork] = []
    attached, lead_s = _follow(env, trunk, list(branches), rec, obs, info, 1, horizon, forks,
                               stop_alone=not trunk_needed, lead_beta=rec.beta)
    trunk_s += lead_s
    for b in attached:  # never departed: the trunk's episode, with its own beta
        b.trace = rec.prefix(len(rec.d2), b._beta).trace(horizon, b.has_switch)
    while forks:
        _finish(env, forks.pop(), horizon, forks)
    return (rec.trace(horizon, trunk_has_switch) if trunk_needed else None), trunk_s


def _finish(env: gym.Env[Any, Any], f: _Fork, horizon: int, forks: list[_Fork]) -> None:
    """Run a fork from its members' first own action, on the env put back in the state
    they departed from: the first member leads, the others follow it (and may fork
    again, onto ``forks``)."""
    t1 = time.perf_counter()
    leader, *others = f.members
    rec = f.rec
    f.state.restore(env)
    obs, _, terminated, truncated, info = env.step(f.action)
    rec.record(obs, info)
    leader.wall_s += time.perf_counter() - t1
    attached = others
    if not (terminated or truncated):
        attached, lead_s = _follow(env, leader.controller, others, rec, obs, info, f.t + 1,
                                   horizon, forks, stop_alone=False,
                                   lead_beta=leader._beta)
        leader.wall_s += lead_s
    for b in [leader, *attached]:
        b.trace = rec.prefix(len(rec.d2), b._beta).trace(horizon, b.has_switch)
