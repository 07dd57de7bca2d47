"""Cost of one policy forward pass: the fixed-order float64 forward every loaded policy now
runs (compiled by Numba, and its numpy version: the same bits), against torch's float32
actor and the float32 numpy/BLAS forward esdrl used before.

    python benchmarks/policy_forward.py [--calls 2000] [--rounds 7] [--batch 32]

All variants act on the same states (push and pick-and-place rollouts of the shipped
policies), one state per call as the controllers call them, torch on one thread as in the
experiment workers. The rounds interleave the variants and the median round is printed,
so a load that changes during the run hits all of them alike; an env step is timed in the
same rounds for scale. ``--batch N`` also times calls on N states at once.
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

import esdrl  # noqa: F401  (registers the envs)
from esdrl.envs import TASKS
from esdrl.rl import Policy, pretrained_policy
from esdrl.rl.policy import FixedOrderMLP


def float32_blas_forward(pi: Policy) -> Callable[[NDArray[np.float32]], NDArray[np.float32]]:
    """The forward esdrl ran at batch 1 before FixedOrderMLP: float32 numpy, matmuls by
    numpy's BLAS (whose kernel, and so whose summation order, depends on the CPU)."""
    layers = [(k, w.astype(np.float32), b.astype(np.float32)) for k, w, b in pi.mlp.layers]
    eps = pi.mlp.ln_eps

    def forward(s: NDArray[np.float32]) -> NDArray[np.float32]:
        h = s
        for kind, w, b in layers:
            if kind == "linear":
                h = h @ w + b
            elif kind == "layernorm":
                mu = h.mean(axis=-1, keepdims=True)
                var = ((h - mu) ** 2).mean(axis=-1, keepdims=True)
                h = (h - mu) / np.sqrt(var + eps) * w + b
            else:
                h = np.maximum(h, 0.0)
        out: NDArray[np.float32] = np.tanh(h).astype(np.float32)
        return out

    return forward


def torch_forward(pi: Policy) -> Callable[[NDArray[np.float32]], NDArray[np.float32]]:
    def forward(s: NDArray[np.float32]) -> NDArray[np.float32]:
        with torch.inference_mode():
            out: NDArray[np.float32] = pi.actor(torch.from_numpy(s)).numpy()
        return out

    return forward


def states(task: str, n: int) -> tuple[list[dict[str, Any]], Any]:
    pi = pretrained_policy(task)
    env = gym.make(TASKS[task], max_episode_steps=10**9)
    obs, _ = env.reset(seed=0)
    seen = []
    for t in range(n):
        seen.append(obs)
        obs, *_ = env.step(pi(obs))
        if t % 50 == 49:
            obs, _ = env.reset(seed=t)
    return seen, env


def per_call_us(fn: Callable[[Any], Any], args: list[Any], calls: int) -> float:
    t0 = time.perf_counter()
    for i in range(calls):
        fn(args[i % len(args)])
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--batch", type=int, default=32)
    args = ap.parse_args()
    torch.set_num_threads(1)
    for task in ("push", "pick-and-place"):
        pi = pretrained_policy(task)
        obs, env = states(task, 200)
        s = [pi.state(o) for o in obs]
        batch = np.stack(s[: args.batch])
        actions = [np.zeros(4)] * 8
        numpy_mlp = FixedOrderMLP(pi.mlp.layers, ln_eps=pi.mlp.ln_eps, compiled=False)
        same = numpy_mlp(np.stack(s)).tobytes() == pi.mlp(np.stack(s)).tobytes()
        variants: dict[str, tuple[Callable[[Any], Any], list[Any]]] = {
            "env step (for scale)": (env.step, actions),
            "torch float32 actor": (torch_forward(pi), s),
            "float32 numpy/BLAS (before)": (float32_blas_forward(pi), s),
            "FixedOrderMLP, numpy": (numpy_mlp, s),
            "FixedOrderMLP, compiled (now)": (pi.mlp, s),
            "Policy.__call__ (now, with state())": (pi, obs),
            f"torch float32, batch {args.batch}": (torch_forward(pi), [batch]),
            f"FixedOrderMLP numpy, batch {args.batch}": (numpy_mlp, [batch]),
            f"FixedOrderMLP compiled, batch {args.batch}": (pi.mlp, [batch]),
        }
        times: dict[str, list[float]] = {k: [] for k in variants}
        for fn, xs in variants.values():  # warm-up
            per_call_us(fn, xs, 50)
        for _ in range(args.rounds):
            for name, (fn, xs) in variants.items():
                # An env step or a batch costs 10-30 single forwards: fewer calls of those.
                calls = args.calls if "step" not in name and "batch" not in name \
                    else max(1, args.calls // 20)
                times[name].append(per_call_us(fn, xs, calls))
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"\n{task} ({sum(w.size for _, w, _ in pi.mlp.layers)} weights; "
              f"median of {args.rounds} interleaved rounds; compiled and numpy actions on "
              f"{len(s)} states {'the same bits' if same else 'DIFFER'})")
        print(f"  {'variant':38s} {'us/call':>9s}  {'/ float32 BLAS':>14s}  {'/ torch':>8s}"
              f"  {'/ env step':>10s}")
        ref_np, ref_t = med["float32 numpy/BLAS (before)"], med["torch float32 actor"]
        ref_env = med["env step (for scale)"]
        for name, us in med.items():
            print(f"  {name:38s} {us:9.1f}  {us / ref_np:14.2f}  {us / ref_t:8.2f}"
                  f"  {us / ref_env:10.2f}")


if __name__ == "__main__":
    main()
