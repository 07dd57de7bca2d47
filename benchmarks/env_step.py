"""Env step throughput: stock Gymnasium-Robotics Fetch vs esdrl's cached-address tasks.

Prints, from one run, steps/s side by side of

* the stock task;
* esdrl reading contact once, at the end of the step (one ``mj_step(nstep=20)`` call: what
  esdrl did before ``info["contact"]`` covered every substep);
* esdrl as shipped: 20 ``mj_step`` calls with a contact-list scan after each;

their ratios to stock, and the physics bound (the ``mj_step(nstep=20)`` call alone): no
observation code can make a step cheaper than that.

    python benchmarks/env_step.py [--episodes 60]

All envs come from ``gym.make`` (same wrappers) and run the same pre-drawn random actions,
one 50-step episode (the time limit, reset included) at a time, taking turns episode by
episode so that load from other processes hits all of them alike. Steps/s is from the
median episode time (robust to a loaded machine); the ratios use the same medians.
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


def _end_of_step_only(u: Any) -> tuple[bool, bool, bool]:
    """The step's physics as one ``mj_step(nstep=20)``, contact read only after it."""
    mujoco.mj_step(u.model, u.data, nstep=u.n_substeps)
    return False, False, False


def _make(env_id: str, end_only: bool = False) -> gym.Env[Any, Any]:
    env = gym.make(env_id)
    if end_only:
        u = env.unwrapped
        u._simulate = lambda: _end_of_step_only(u)  # type: ignore[attr-defined]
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
        u._set_action(a)  # type: ignore[attr-defined]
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
    print(f"{'task (steps/s)':<22}{'stock':>8}{'end-only':>10}{'ratio':>7}{'substeps':>10}"
          f"{'ratio':>7}{'bound':>8}")
    for stock_id, ours_id in PAIRS:
        runs: dict[str, tuple[gym.Env[Any, Any], Callable[..., float]]] = {
            "stock": (_make(stock_id), _episode),
            "end": (_make(ours_id, end_only=True), _episode),
            "every": (_make(ours_id), _episode),
            "bound": (_make(ours_id), _physics_episode),
        }
        times: dict[str, list[float]] = {k: [] for k in runs}
        for i in range(args.episodes):  # take turns, episode by episode
            for key, (env, run) in runs.items():
                times[key].append(run(env, i, actions[i]))
        rate = {k: STEPS / statistics.median(v) for k, v in times.items()}
        print(f"{stock_id:<22}{rate['stock']:>8.0f}{rate['end']:>10.0f}"
              f"{rate['end'] / rate['stock']:>6.2f}x{rate['every']:>10.0f}"
              f"{rate['every'] / rate['stock']:>6.2f}x{rate['bound']:>8.0f}")
        for env, _ in runs.values():
            env.close()
    print("end-only: esdrl with contact read once after mj_step(nstep=20) (the old signal);")
    print("substeps: esdrl as shipped (contact scanned at each of the 20 substeps);")
    print("bound = 1 / (time of mj_step(nstep=20) alone): physics, no observation or Python.")


if __name__ == "__main__":
    main()
