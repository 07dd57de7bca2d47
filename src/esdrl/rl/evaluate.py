"""Evaluate a frozen policy in distribution: success rate and final d2 over seeded episodes.

Seeds come from the evaluation stream of :func:`esdrl.rl.seeding.episode_seed`, disjoint
from every training episode's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from esdrl.control.base import PolicyFn
from esdrl.rl.seeding import STREAM_EVAL, check_seed, episode_seed
from esdrl.stats import wilson_interval

__all__ = ["EvalResult", "evaluate_policy"]


@dataclass
class EvalResult:
    env_id: str
    episodes: int
    seed: int
    success_rate: float
    success_ci95: tuple[float, float]
    mean_final_d2: float
    median_final_d2: float
    randomize: str | None = None
    """The randomisation spec the episodes were drawn under (None: the nominal task)."""
    env_kwargs: dict[str, Any] | None = None
    """Keyword arguments the env was made with (``gym.make(env_id, **env_kwargs)``)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def evaluate_policy(
    policy: PolicyFn, *, episodes: int = 100, seed: int = 0, env_id: str | None = None,
    progress: bool = False, randomize: str | None = None,
    env_kwargs: dict[str, Any] | None = None,
) -> EvalResult:
    """Run ``episodes`` deterministic episodes; success = d2 <= 0.05 m at the last step.
    ``randomize`` (a ``friction=LO:HI,...`` spec, :mod:`esdrl.envs.randomize`) draws each
    episode's dynamics from those ranges instead of the nominal task. ``env_id`` is any
    registered Gymnasium id (default: the one the policy records), made with
    ``env_kwargs``; ``policy`` is any callable obs -> action."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes={episodes!r}: must be an integer >= 1")
    check_seed("seed", seed)
    env_id = env_id or getattr(policy, "env_id", None)
    if env_id is None:
        raise ValueError("evaluate_policy: the policy records no env id; pass env_id")
    from esdrl.envs.goal import GoalInfo
    from esdrl.envs.registry import check_env_id

    check_env_id(env_id)
    env: gym.Env[Any, Any] = GoalInfo(gym.make(env_id, **(env_kwargs or {})))  # d2, is_success
    if randomize is not None:
        from esdrl.envs.randomize import DomainRandomization, parse_randomize

        env = DomainRandomization(env, randomize)
    final_d2 = np.zeros(episodes)
    success = np.zeros(episodes, dtype=bool)
    it: Any = range(episodes)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, unit="ep", desc=f"eval {env_id}")
    for k in it:
        obs, info = env.reset(seed=episode_seed(seed, STREAM_EVAL, k))
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(obs))
            done = terminated or truncated
        final_d2[k], success[k] = info["d2"], bool(info["is_success"])
    env.close()
    n_ok = int(success.sum())
    return EvalResult(
        env_id=env_id,
        episodes=episodes,
        seed=seed,
        success_rate=n_ok / episodes,
        success_ci95=wilson_interval(n_ok, episodes),
        mean_final_d2=float(final_d2.mean()),
        median_final_d2=float(np.median(final_d2)),
        randomize=None if randomize is None else parse_randomize(randomize).spec(),
        env_kwargs=dict(env_kwargs) if env_kwargs else None,
    )
