"""Per-step cost of each controller's act() against one env step, from one run.

Prints, side by side, the env step time and each controller's act() time, split into its
parts (policy forward, bounded-ES step, supervisor), with the ratio to an env step; the
target is act() <= 10% of an env step for the parts this project adds (ES, supervisor).
es-goal and es-residual run the policy at every step (policy calls/step = 1, like RL-only),
so their act() is RL's plus the ES step; ES-DRL calls the policy only until t_c.

    python benchmarks/controller_overhead.py [--steps 3000] [--policy DIR]

All controllers act on the same push episodes (seeded resets every 50 steps); the env step
is timed in the same loop. The policy defaults to the shipped push policy. A composed
controller (``rl+id``: RL-only with the actuation-identification law) is printed beside its
inner one with the ratio of their act() costs, and of act() plus the env step.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import CONTROLLERS, REGISTRY, make_controller
from esdrl.experiments.settings import es_params
from esdrl.rl import load_policy, pretrained_policy


class Timed:
    """Wraps a callable and accumulates its wall-clock."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        self.fn, self.total, self.calls = fn, 0.0, 0

    def __call__(self, *a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        out = self.fn(*a, **kw)
        self.total += time.perf_counter() - t0
        self.calls += 1
        return out


def measure(name: str, policy: Any, steps: int) -> dict[str, float]:
    env = gym.make("esdrl/FetchPush-v0", max_episode_steps=10**9)
    pol = Timed(policy)
    ctrl = make_controller(name, task="push", policy=pol, params=es_params("push", name))
    es = getattr(ctrl, "_es", None)
    sup = getattr(ctrl, "supervisor", None)
    # ES-DRL / ES-only: ActionES.step; es-goal / es-residual: OffsetES.update (start + step).
    es_method = "step" if hasattr(es, "step") else "update"
    es_step = Timed(getattr(es, es_method)) if es is not None else None
    if es is not None and es_step is not None:
        setattr(es, es_method, es_step)
    sup_update = Timed(sup.update) if sup is not None else None
    if sup is not None and sup_update is not None:
        sup.update = sup_update  # type: ignore[method-assign]
    inner = getattr(ctrl, "inner", None)  # a composed controller's inner one, timed inside it
    inner_act = Timed(inner.act) if inner is not None else None
    if inner is not None and inner_act is not None:
        inner.act = inner_act
    act_t = env_t = 0.0
    obs, info = env.reset(seed=0)
    ctrl.reset(obs, info)
    env.step(env.action_space.sample())  # the passive env checker's first step: not timed
    obs, info = env.reset(seed=0)
    ctrl.reset(obs, info)
    for i in range(steps):
        if i and i % 50 == 0:
            obs, info = env.reset(seed=i)
            ctrl.reset(obs, info)
        t0 = time.perf_counter()
        a = ctrl.act(obs, info)
        t1 = time.perf_counter()
        obs, _, _, _, info = env.step(a)
        t2 = time.perf_counter()
        act_t += t1 - t0
        env_t += t2 - t1
    env.close()
    us = 1e6 / steps
    return {
        "env": env_t * us, "act": act_t * us, "policy": pol.total * us,
        "es": (es_step.total * us) if es_step else 0.0,
        "supervisor": (sup_update.total * us) if sup_update else 0.0,
        "policy_calls": pol.calls / steps,
        "inner_act": (inner_act.total * us) if inner_act else 0.0,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--policy", default=None, help="push policy folder (default: shipped)")
    ap.add_argument("--controllers", default=None,
                    help="comma-separated names (default: every registered controller)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.policy) if args.policy else pretrained_policy("push")
    # Warm-up: the first forward loads the compiled kernel (esdrl.rl.fixed_kernel), once
    # per process; it is not a step's cost.
    warm_env = gym.make("esdrl/FetchPush-v0")
    policy(warm_env.reset(seed=0)[0])
    warm_env.close()
    names = args.controllers.split(",") if args.controllers else list(CONTROLLERS)
    rows = {name: measure(name, policy, args.steps) for name in names}
    env_us = float(np.mean([r["env"] for r in rows.values()]))
    print(f"env step (esdrl/FetchPush-v0, mean over all runs): {env_us:8.1f} us")
    print(f"{'controller':18s} {'act()':>9s} {'policy':>9s} {'ES step':>9s} {'superv.':>9s} "
          f"{'own':>9s} {'act/env':>8s} {'own/env':>8s} {'policy calls/step':>18s}")
    for name, r in rows.items():
        own = r["act"] - r["policy"]  # everything but the network: ES, supervisor, glue
        print(f"{name:18s} {r['act']:7.1f}us {r['policy']:7.1f}us {r['es']:7.1f}us "
              f"{r['supervisor']:7.1f}us {own:7.1f}us {r['act'] / env_us:7.1%} "
              f"{own / env_us:7.1%} {r['policy_calls']:18.2f}")
    print("own = act() minus the policy forward (ES, supervisor and glue); target own/env <= 10%")
    # A composed controller (an adaptation law on an inner one, esdrl.control.compose) beside
    # its inner one, on the same nominal episodes: the target is <= 1.25x.
    # Two readings: against the inner controller's own run (another stretch of time, so a
    # busy machine moves it), and against the inner act() timed inside the composed one on
    # the very same steps (what the law adds, immune to drift between runs).
    for name, r in rows.items():
        inner = REGISTRY[name].inner
        if inner is None:
            continue
        law_us = r["act"] - r["inner_act"]
        print(f"{name}: act() {r['act']:.1f} us, its {inner} act() inside {r['inner_act']:.1f} "
              f"us, the law {law_us:.1f} us: x{r['act'] / r['inner_act']:.3f} on the same steps")
        if inner in rows:
            base = rows[inner]
            print(f"{name} vs {inner} run apart: act() {r['act']:.1f} us vs {base['act']:.1f} "
                  f"us (x{r['act'] / base['act']:.3f}); act()+env step "
                  f"x{(r['act'] + r['env']) / (base['act'] + base['env']):.3f}")


if __name__ == "__main__":
    main()
