"""What the probes share: a policy (folder or shipped name, as ``esdrl eval`` takes it) run
on ``esdrl eval``'s held-out episodes of a seed under ``--randomize SPEC``."""
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import numpy as np

import esdrl  # noqa: F401  (registers the esdrl/ envs)
from esdrl.envs.randomize import DomainRandomization
from esdrl.rl.pretrained import load_policy_source
from esdrl.rl.seeding import STREAM_EVAL, episode_seed


def episodes(policy: str, spec: str, n: int, seed: int,
             act: Callable[[Any, np.ndarray, dict], np.ndarray] | None = None,
             ) -> Iterator[tuple[dict, list[dict], list[dict]]]:
    """Per episode: the reset info, every observation from the reset on, every step's info.

    ``act(pol, obs, reset_info)`` replaces ``pol(obs)`` as the action (the oracle probe)."""
    pol = load_policy_source(policy)
    env = DomainRandomization(gym.make(pol.env_id), spec)
    for k in range(n):
        obs, info0 = env.reset(seed=episode_seed(seed, STREAM_EVAL, k))
        trajectory, infos, done = [obs], [], False
        while not done:
            a = pol(obs) if act is None else act(pol, obs, info0)
            obs, _, te, tr, info = env.step(a)
            trajectory.append(obs)
            infos.append(info)
            done = te or tr
        yield info0, trajectory, infos
