"""The collectors' actor: torch (before issue 22) against numpy, as a share of an env step.

A collector's step is one policy call for its ``n`` lockstep envs, then ``n`` env steps.
Prints, from one run, per lockstep step and for n = 1, 2, 4:

* ``env``    -- n ``env.step`` calls of ``esdrl/FetchPush-v0`` (random actions);
* ``torch``  -- the acting of esdrl before issue 22: normalise [o; g], the torch
  :class:`~esdrl.rl.networks.Actor` under ``inference_mode``, exploration noise;
* ``numpy``  -- the same with :class:`~esdrl.rl.networks.NumpyActor` (what the collectors
  and the in-process trainer act with now);

as ms and as a share of the n env steps, with numpy's ratio to torch. Medians over
interleaved repeats (each repeat times all three back to back), so load from other
processes hits them alike. The actor has the shipped push policy's weights.

    python benchmarks/actor_cost.py [--repeats 30] [--steps 50]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from numpy.typing import NDArray

import esdrl  # noqa: F401  (registers esdrl/* ids)
from esdrl.rl.collector import explore
from esdrl.rl.networks import NumpyActor
from esdrl.rl.policy import Policy
from esdrl.rl.pretrained import pretrained_policy

ENV_ID = "esdrl/FetchPush-v0"


Act = Callable[[NDArray[Any], NDArray[Any]], NDArray[np.float32]]


def measure(n: int, acts: dict[str, Act], steps: int, repeats: int,
            rng: np.random.Generator) -> dict[str, list[float]]:
    """ms per lockstep step of n envs (``env``) and of each acting function, per repeat."""
    envs = [gym.make(ENV_ID) for _ in range(n)]
    obs = [env.reset(seed=i)[0] for i, env in enumerate(envs)]
    o = np.stack([x["observation"] for x in obs])
    g = np.stack([x["desired_goal"] for x in obs])
    actions = rng.uniform(-1, 1, (steps, n, 4)).astype(np.float32)

    def step_envs() -> None:
        for t in range(steps):
            for i, env in enumerate(envs):
                env.step(actions[t, i])

    def acting(act: Act) -> Callable[[], None]:
        def run() -> None:
            for _ in range(steps):
                act(o, g)
        return run

    blocks = {"env": step_envs, **{name: acting(act) for name, act in acts.items()}}
    times: dict[str, list[float]] = {k: [] for k in blocks}
    for rep in range(repeats + 1):
        for i, env in enumerate(envs):
            env.reset(seed=rep * n + i)
        for name, run in blocks.items():
            t0 = time.perf_counter()
            run()
            if rep:  # the first repeat warms up
                times[name].append((time.perf_counter() - t0) / steps * 1e3)
    for env in envs:
        env.close()
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--steps", type=int, default=50, help="lockstep steps per timed block")
    ap.add_argument("--envs", default="1,2,4")
    args = ap.parse_args()
    torch.set_num_threads(1)  # as in a collector
    pi = pretrained_policy("push")
    assert isinstance(pi, Policy)
    actor, o_norm, g_norm = pi.actor, pi.o_norm, pi.g_norm
    mu = NumpyActor.of(actor)
    rng = np.random.default_rng(0)

    def act_torch(o: NDArray[Any], g: NDArray[Any]) -> NDArray[np.float32]:
        s = torch.from_numpy(np.concatenate([o_norm(o), g_norm(g)], axis=-1))
        with torch.inference_mode():
            a = actor(s).numpy()
        return explore(a, 0.2, 0.3, rng)

    def act_numpy(o: NDArray[Any], g: NDArray[Any]) -> NDArray[np.float32]:
        return explore(mu(np.concatenate([o_norm(o), g_norm(g)], axis=-1)), 0.2, 0.3, rng)

    print(f"{ENV_ID}, shipped push policy, torch {torch.__version__} (1 thread), numpy "
          f"{np.__version__}; medians of {args.repeats} interleaved repeats x {args.steps} "
          "lockstep steps\n")
    print(f"{'n envs':>6s} {'env ms':>8s} {'torch ms':>9s} {'numpy ms':>9s} "
          f"{'torch/env':>10s} {'numpy/env':>10s} {'numpy/torch':>12s}")
    for n in (int(x) for x in args.envs.split(",")):
        times = measure(n, {"torch": act_torch, "numpy": act_numpy}, args.steps,
                        args.repeats, rng)
        env_ms, t_ms, n_ms = (statistics.median(times[k]) for k in ("env", "torch", "numpy"))
        ratio = statistics.median(a / b for a, b in zip(times["numpy"], times["torch"],
                                                         strict=True))
        print(f"{n:6d} {env_ms:8.3f} {t_ms:9.4f} {n_ms:9.4f} {t_ms / env_ms:10.3f} "
              f"{n_ms / env_ms:10.3f} {ratio:12.3f}")


if __name__ == "__main__":
    main()
