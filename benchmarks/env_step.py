"""Env step throughput: stock Gymnasium-Robotics Fetch, esdrl before and now, and the floor.

Prints, from one run and per task (push, pick-and-place), steps/s side by side of

* ``stock``: the stock task (``FetchPush-v4``, ``FetchPickAndPlace-v4``);
* ``before``: esdrl with ``contact_sensing="scan"``, the reference path: 20 ``mj_step``
  calls with a Python contact-list scan after each, stock's full ``mj_forward`` after
  pinning the fingers (what esdrl shipped before the contact sensors);
* ``now``: esdrl as shipped (contact sensors with a history buffer, one
  ``mj_step(nstep=20)``);
* ``floor``: the ``mj_step(nstep=20)`` call alone, timed inside the same episodes
  (action setting and finger pinning run untimed): no step can be cheaper than its physics;

each one's ratio to stock (> 1: faster than stock) and the fraction of the floor it
reaches (floor time / its time: 1 would be a step that costs only its physics).

    python benchmarks/env_step.py [--episodes 60]

All envs come from ``gym.make`` (same wrappers, the passive env checker's first step kept
out) and run the same pre-drawn random actions, one 50-step episode (the time limit, reset
included) at a time, taking turns episode by episode so that load from other processes
hits all of them alike. Steps/s is from the median episode time (robust to a loaded
machine); the ratios use the same medians. On an esdrl without ``contact_sensing``
(before the sensors) ``before`` is the default env, the same as ``now``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np

import esdrl  # noqa: F401  (registers esdrl/* ids)

gym.register_envs(gymnasium_robotics)

PAIRS = [
    ("FetchPush-v4", "esdrl/FetchPush-v0"),
    ("FetchPickAndPlace-v4", "esdrl/FetchPickAndPlace-v0"),
]
STEPS = 50  # the Fetch time limit
COLUMNS = ("stock", "before", "now", "floor")


def _make(env_id: str, **kwargs: Any) -> gym.Env[Any, Any]:
    try:
        env = gym.make(env_id, **kwargs)
    except TypeError:  # an esdrl from before contact_sensing: its only path
        env = gym.make(env_id)
    env.reset(seed=0)
    env.step(env.action_space.sample())  # the passive env checker runs once: keep it out
    return env


def _episode(env: gym.Env[Any, Any], seed: int, actions: np.ndarray) -> float:
    t0 = time.perf_counter()
    env.reset(seed=seed)
    for a in actions:
        env.step(a)
    return time.perf_counter() - t0


def _physics_episode(env: gym.Env[Any, Any], seed: int, actions: np.ndarray) -> float:
    """Time of the ``mj_step(nstep=n_substeps)`` calls alone over one episode."""
    env.reset(seed=seed)
    u = env.unwrapped
    m, d, n_sub = u.model, u.data, u.n_substeps  # type: ignore[attr-defined]
    spent = 0.0
    for a in actions:
        u._set_action(np.clip(a, -1.0, 1.0))  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n_sub)
        spent += time.perf_counter() - t0
        u._step_callback()  # type: ignore[attr-defined]
    return spent


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=60, help="50-step episodes per variant")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(args.episodes, STEPS, 4))
    print(f"{'steps/s (median episode)':<28}" + "".join(f"{c:>8}" for c in COLUMNS))
    for stock_id, ours_id in PAIRS:
        runs: dict[str, tuple[gym.Env[Any, Any], Callable[..., float]]] = {
            "stock": (_make(stock_id), _episode),
            "before": (_make(ours_id, contact_sensing="scan"), _episode),
            "now": (_make(ours_id), _episode),
            "floor": (_make(ours_id), _physics_episode),
        }
        times: dict[str, list[float]] = {k: [] for k in runs}
        for i in range(args.episodes):  # take turns, episode by episode
            for key, (env, run) in runs.items():
                times[key].append(run(env, i, actions[i]))
        rate = {k: STEPS / statistics.median(v) for k, v in times.items()}
        print(f"{stock_id:<28}" + "".join(f"{rate[c]:>8.0f}" for c in COLUMNS))
        print(f"{'  x stock':<28}" + "".join(f"{rate[c] / rate['stock']:>8.2f}" for c in COLUMNS))
        print(f"{'  fraction of the floor':<28}"
              + "".join(f"{rate[c] / rate['floor']:>8.2f}" for c in COLUMNS))
        print(f"{'  now / before':<28}{rate['now'] / rate['before']:>8.2f}x")
        for env, _ in runs.values():
            env.close()
    print("before: contact_sensing='scan' (Python scan after each of 20 mj_step calls, full "
          "mj_forward after pinning);")
    print("now: contact sensors with a history buffer, one mj_step(nstep=20); floor: that "
          "call alone.")


if __name__ == "__main__":
    main()
