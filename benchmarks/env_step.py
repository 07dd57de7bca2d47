"""Env step throughput: stock Gymnasium-Robotics Fetch vs esdrl's cached-address tasks.

Prints, from one run, steps/s side by side of

* the stock task;
* esdrl reading contact once, at the end of the step (one ``mj_step(nstep=20)`` call: what
  esdrl did before ``info["contact"]`` covered every substep);
* esdrl as shipped: 20 ``mj_step`` calls with a contact-list scan after each;

their ratios to stock, and the physics bound (the ``mj_step(nstep=20)`` call alone): no
observation code can make a step cheaper than that.

    python benchmarks/env_step.py [--steps 5000] [--repeats 5]

Both envs come from ``gym.make`` (same wrappers), take the same pre-drawn random actions and
reset every 50 steps (the time limit), so resets are counted as in training.
"""

from __future__ import annotations

import argparse
import time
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


def _end_of_step_only(u: Any) -> tuple[bool, bool, bool]:
    """The step's physics as one ``mj_step(nstep=20)``, contact read only after it."""
    mujoco.mj_step(u.model, u.data, nstep=u.n_substeps)
    return False, False, False


def steps_per_second(env_id: str, actions: np.ndarray, end_only: bool = False) -> float:
    env = gym.make(env_id)
    if end_only:
        u = env.unwrapped
        u._simulate = lambda: _end_of_step_only(u)  # type: ignore[attr-defined]
    env.reset(seed=0)
    env.step(actions[0])  # first step runs the passive env checker: keep it out of timing
    env.reset(seed=0)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return len(actions) / dt


def physics_seconds_per_step(env_id: str, actions: np.ndarray) -> float:
    """Time of the ``mj_step(nstep=n_substeps)`` call alone, over the same action sequence."""
    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    m, d, n_sub = u.model, u.data, u.n_substeps  # type: ignore[attr-defined]
    spent = 0.0
    for i, a in enumerate(actions):
        if i % 50 == 0:
            env.reset()
        u._set_action(a)  # type: ignore[attr-defined]
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=n_sub)
        spent += time.perf_counter() - t0
        u._step_callback()  # type: ignore[attr-defined]
    return spent / len(actions)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--repeats", type=int, default=5, help="best-of repeats, interleaved")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(args.steps, 4))
    print(f"{'task (steps/s)':<22}{'stock':>8}{'end-only':>10}{'ratio':>7}{'substeps':>10}"
          f"{'ratio':>7}{'bound':>8}")
    for stock_id, ours_id in PAIRS:
        stock = end = every = bound = 0.0
        for _ in range(args.repeats):  # interleave so load drifts hit all alike
            stock = max(stock, steps_per_second(stock_id, actions))
            end = max(end, steps_per_second(ours_id, actions, end_only=True))
            every = max(every, steps_per_second(ours_id, actions))
            bound = max(bound, 1.0 / physics_seconds_per_step(ours_id, actions))
        print(f"{stock_id:<22}{stock:>8.0f}{end:>10.0f}{end / stock:>6.2f}x{every:>10.0f}"
              f"{every / stock:>6.2f}x{bound:>8.0f}")
    print("end-only: esdrl with contact read once after mj_step(nstep=20) (the old signal);")
    print("substeps: esdrl as shipped (contact scanned at each of the 20 substeps);")
    print("bound = 1 / (time of mj_step(nstep=20) alone): physics, no observation or Python.")


if __name__ == "__main__":
    main()
