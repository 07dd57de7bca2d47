"""esdrl's fastest preset vs Stable-Baselines3 DDPG+HER on FetchPush, same wall-clock.

Both learners train on the same task (``esdrl/FetchPush-v0``: the paper's dense reward,
relabelled through the env's ``compute_reward``), one after the other in this process,
each for ``--minutes`` of wall-clock. Every ``--eval-every`` seconds the clock is paused
and the deterministic policy runs ``--eval-episodes`` test episodes on seeds disjoint from
training. Printed side by side: env steps/s, updates/s, ms per update against the FLOP
floor of the paper's networks (measured matmul rate of this machine), success rate at
equal wall-clock, and the ratio of wall-clock to 90% success.

SB3 settings: DDPG + ``HerReplayBuffer`` (future, n_sampled_goal=4) as in SB3's HER docs,
with the rl-baselines3-zoo Fetch values lr 1e-3, gamma 0.98, tau 0.005, batch 512,
buffer 1e6, N(0, 0.1) action noise, one gradient step per env step, and the paper's
hidden widths [256, 256] (SB3's MLP has no LayerNorm). ``copy_info_dict=True`` is needed
because the paper's reward reads d1 from the step's info when a goal is relabelled.

    pip install -e '.[bench]'
    python benchmarks/train_vs_sb3.py --minutes 15
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import esdrl  # noqa: F401
from esdrl.rl import preset
from esdrl.rl.ddpg import ddpg_update
from esdrl.rl.train import STREAM_EVAL, Trainer, episode_seed

ENV_ID = "esdrl/FetchPush-v0"


def matmul_gflops(threads: int) -> float:
    torch.set_num_threads(threads)
    a, b = torch.randn(256, 256), torch.randn(256, 256)
    for _ in range(50):
        a @ b
    n, t0 = 2000, time.perf_counter()
    for _ in range(n):
        a @ b
    return 2 * 256**3 * n / (time.perf_counter() - t0) / 1e9


def ddpg_update_flops(batch: int, n_s: int = 28, n_a: int = 4, h: int = 256) -> float:
    """FLOPs of one DDPG update with the paper's 2x256 networks (matmuls only).

    critic: fwd, target fwd, bwd (2x) = 4; target actor fwd = 1; actor step: actor fwd,
    critic fwd, critic input-bwd, actor bwd (2x) -> actor 3, critic 2.
    """
    critic = batch * ((n_s + n_a) * h + h * h + h)
    actor = batch * (n_s * h + h * h + h * n_a)
    return 2.0 * (6 * critic + 4 * actor)


def evaluate(act: Callable[[dict[str, Any]], np.ndarray], episodes: int, key: int) -> float:
    env = gym.make(ENV_ID)
    ok = 0
    for k in range(episodes):
        obs, _ = env.reset(seed=episode_seed(12345, STREAM_EVAL, key, k))
        done, info = False, {}
        while not done:
            obs, _, term, trunc, info = env.step(act(obs))
            done = term or trunc
        ok += int(info["is_success"])
    return ok / episodes


class Clock:
    """Wall-clock that excludes evaluation pauses."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.paused = 0.0

    def now(self) -> float:
        return time.perf_counter() - self.start - self.paused


def run_esdrl(minutes: float, eval_every: float, eval_episodes: int, seed: int) -> dict[str, Any]:
    import tempfile

    cfg = preset("fast", "push", seed=seed, n_epochs=10_000)
    trainer = Trainer(cfg, tempfile.mkdtemp(prefix="bench-esdrl-"))
    clock, curve, next_eval = Clock(), [], eval_every
    while clock.now() < 60 * minutes:
        trainer.cycle()
        if clock.now() >= next_eval:
            t0 = time.perf_counter()
            policy = trainer.policy()
            curve.append((clock.now(), trainer.env_steps,
                          evaluate(policy, eval_episodes, len(curve))))
            clock.paused += time.perf_counter() - t0
            next_eval += eval_every
    wall = clock.now()
    # learner alone: gradient steps on replayed batches of 256, sampling included
    t0, n = time.perf_counter(), 200
    for _ in range(n):
        ddpg_update(trainer.agent, trainer._batch(), gamma=cfg.gamma, tau=cfg.tau,
                    action_l2=cfg.action_l2, target_clip=trainer.target_clip)
    learner_ms = (time.perf_counter() - t0) / n * 1e3
    return {"name": "esdrl fast", "wall": wall, "steps": trainer.env_steps,
            "updates": trainer.updates, "curve": curve, "batch": cfg.batch_size,
            "learner_ms": learner_ms}


def run_sb3(minutes: float, eval_every: float, eval_episodes: int, seed: int) -> dict[str, Any]:
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    env = gym.make(ENV_ID)
    batch = 512
    model = DDPG(
        "MultiInputPolicy", env, learning_rate=1e-3, buffer_size=1_000_000,
        learning_starts=1000, batch_size=batch, tau=0.005, gamma=0.98,
        train_freq=1, gradient_steps=1,
        action_noise=NormalActionNoise(np.zeros(4), 0.1 * np.ones(4)),
        replay_buffer_class=HerReplayBuffer,
        # copy_info_dict: the paper's reward needs info["d1"] when relabelling
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future",
                                  copy_info_dict=True),
        policy_kwargs=dict(net_arch=[256, 256]), seed=seed, verbose=0,
    )
    clock, curve = Clock(), []

    class Budget(BaseCallback):
        next_eval = eval_every

        def _on_step(self) -> bool:
            if clock.now() >= self.next_eval:
                t0 = time.perf_counter()
                score = evaluate(lambda o: model.predict(o, deterministic=True)[0],
                                 eval_episodes, len(curve))
                curve.append((clock.now(), self.num_timesteps, score))
                clock.paused += time.perf_counter() - t0
                self.next_eval += eval_every
            return clock.now() < 60 * minutes

    model.learn(total_timesteps=10**9, callback=Budget())
    steps = model.num_timesteps
    updates = max(0, steps - 1000)
    wall = clock.now()
    t0, n = time.perf_counter(), 200  # learner alone, same batch size as ours (256)
    model.train(gradient_steps=n, batch_size=256)
    learner_ms = (time.perf_counter() - t0) / n * 1e3
    return {"name": "SB3 DDPG+HER", "wall": wall, "steps": steps, "updates": updates,
            "curve": curve, "batch": batch, "learner_ms": learner_ms}


def time_to(curve: list[tuple[float, int, float]], level: float) -> float:
    for wall, _, sr in curve:
        if sr >= level:
            return wall
    return math.nan


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=15.0, help="wall-clock per learner")
    p.add_argument("--eval-every", type=float, default=60.0, help="seconds between evals")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    gflops = matmul_gflops(1)
    runs = [run_esdrl(args.minutes, args.eval_every, args.eval_episodes, args.seed),
            run_sb3(args.minutes, args.eval_every, args.eval_episodes, args.seed)]
    print(f"\nFetchPush, {args.minutes:g} min each; matmul rate {gflops:.1f} GFLOP/s (1 thread)")
    floor = ddpg_update_flops(256) / (gflops * 1e9) * 1e3
    print(f"FLOP floor of one paper-network DDPG update at batch 256: "
          f"{ddpg_update_flops(256) / 1e6:.0f} MFLOP = {floor:.2f} ms on 1 thread")
    print(f"{'learner':<16}{'steps/s':>9}{'updates/s':>11}{'ms/upd@256':>11}{'x floor':>8}"
          f"{'final SR':>9}{'t(90%) s':>10}{'best SR':>8}")
    for r in runs:
        ups = r["updates"] / r["wall"]
        final = r["curve"][-1][2] if r["curve"] else math.nan
        best = max((c[2] for c in r["curve"]), default=math.nan)
        print(f"{r['name']:<16}{r['steps'] / r['wall']:>9.1f}{ups:>11.1f}"
              f"{r['learner_ms']:>11.2f}{r['learner_ms'] / floor:>8.2f}{final:>9.2f}"
              f"{time_to(r['curve'], 0.9):>10.0f}{best:>8.2f}")
    print("(ms/upd@256: the learner alone, replay sampling included, batch 256, 1 thread)")
    print("\nsuccess at equal wall-clock (eval every "
          f"{args.eval_every:g} s, {args.eval_episodes} episodes):")
    ours, sb3 = runs
    for (w1, s1, sr1), (_, s2, sr2) in zip(ours["curve"], sb3["curve"], strict=False):
        print(f"  t={w1:6.0f}s  esdrl {sr1:.2f} ({s1} steps)   SB3 {sr2:.2f} ({s2} steps)")
    t_ours, t_sb3 = time_to(ours["curve"], 0.9), time_to(sb3["curve"], 0.9)
    if math.isfinite(t_ours) and math.isfinite(t_sb3):
        print(f"\nwall-clock to 90%: esdrl {t_ours:.0f} s, SB3 {t_sb3:.0f} s, "
              f"ratio SB3/esdrl = {t_sb3 / t_ours:.1f}x")
    elif math.isfinite(t_ours):
        print(f"\nwall-clock to 90%: esdrl {t_ours:.0f} s; SB3 never reached 90% in "
              f"{args.minutes:g} min (best {max(c[2] for c in sb3['curve']):.2f}): ratio > "
              f"{60 * args.minutes / t_ours:.1f}x")
    else:
        print("\nneither reached 90% within the budget: see the success columns")


if __name__ == "__main__":
    main()
