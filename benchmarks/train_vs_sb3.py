"""esdrl's trainer, in-process and overlapped, vs Stable-Baselines3 DDPG+HER on FetchPush.

The learners (default: ``--preset fast``, ``--preset fast-overlap`` (the same with one
collector process beside the learner, :mod:`esdrl.rl.collector`) and SB3) train on the
same task (``esdrl/FetchPush-v0``: the paper's dense reward, relabelled through the env's
``compute_reward``), one after the other in this process, each for up to its wall-clock
cap. Every ``--eval-every`` seconds the clock is paused and the deterministic policy runs
``--eval-episodes`` test episodes on seeds disjoint from training (the same seeds for every
learner); ``--stop-at 0.9`` ends a learner at its first evaluation with >= 90%. Printed side
by side: env steps/s, updates/s, ms per update against the FLOP floor of the paper's
networks (measured matmul rate of this machine), wall-clock, env steps and updates to 90%,
success at equal wall-clock, and each learner's wall-clock-to-90% ratio to the first one.
An overlapped learner's collector keeps simulating through the evaluation pauses (at most
the cycle it has in flight, ~0.1-0.3 s a pause); its start (a fresh interpreter) counts.

A learner is ``NAME[,KEY=VALUE...][@MINUTES]``: a preset with TrainConfig overrides, as
``esdrl train --set`` takes them, or ``sb3``; e.g. ``--learner fast-overlap,n_envs=4@6``.

SB3 settings: DDPG + ``HerReplayBuffer`` (future, n_sampled_goal=4) as in SB3's HER docs,
with the rl-baselines3-zoo Fetch values lr 1e-3, gamma 0.98, tau 0.005, batch 512,
buffer 1e6, N(0, 0.1) action noise, one gradient step per env step, and the paper's
hidden widths [256, 256] (SB3's MLP has no LayerNorm). ``copy_info_dict=True`` is needed
because the paper's reward reads d1 from the step's info when a goal is relabelled.

    pip install -e '.[bench]'
    python benchmarks/train_vs_sb3.py --minutes 15
    python benchmarks/train_vs_sb3.py --stop-at 0.9 --eval-every 30 \\
        --learner fast@11 --learner fast-overlap@8 --learner sb3@3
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
from esdrl.rl.seeding import STREAM_EVAL, episode_seed
from esdrl.rl.train import Trainer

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
        done, info = False, dict[str, Any]()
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


def run_esdrl(spec: str, overrides: dict[str, Any], minutes: float, eval_every: float,
              eval_episodes: int, seed: int, stop_at: float) -> dict[str, Any]:
    import tempfile

    name = spec.split(",")[0]
    cfg = preset(name, "push", **{"seed": seed, "n_epochs": 10_000, **overrides})
    run_dir = tempfile.TemporaryDirectory(prefix="bench-esdrl-")  # its checkpoints: not kept
    with run_dir, Trainer(cfg, run_dir.name) as trainer:
        clock, next_eval = Clock(), eval_every
        curve: list[tuple[float, int, float, int]] = []
        first_cycle_s = math.nan
        while clock.now() < 60 * minutes:
            trainer.cycle()
            if math.isnan(first_cycle_s):  # with collectors: includes starting them
                first_cycle_s = clock.now()
            if clock.now() >= next_eval:
                t0 = time.perf_counter()
                policy = trainer.policy()
                curve.append((clock.now(), trainer.env_steps,
                              evaluate(policy, eval_episodes, len(curve)), trainer.updates))
                clock.paused += time.perf_counter() - t0
                next_eval += eval_every
                if curve[-1][2] >= stop_at:
                    break
        wall = clock.now()
    # learner alone: gradient steps on replayed batches of 256, sampling included
    t0, n = time.perf_counter(), 200
    for _ in range(n):
        ddpg_update(trainer.agent, trainer._batch(), gamma=cfg.gamma, tau=cfg.tau,
                    action_l2=cfg.action_l2, target_clip=trainer.target_clip)
    learner_ms = (time.perf_counter() - t0) / n * 1e3
    return {"name": f"esdrl {spec}", "wall": wall, "steps": trainer.env_steps,
            "updates": trainer.updates, "curve": curve, "batch": cfg.batch_size,
            "learner_ms": learner_ms, "first_cycle_s": first_cycle_s, "minutes": minutes}


def run_sb3(minutes: float, eval_every: float, eval_episodes: int, seed: int,
            stop_at: float) -> dict[str, Any]:
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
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
    model.set_logger(Logger(None, []))  # SB3's default makes an empty /tmp/SB3-<date> folder
    clock = Clock()
    curve: list[tuple[float, int, float, int]] = []

    class Budget(BaseCallback):
        next_eval = eval_every

        def _on_step(self) -> bool:
            if clock.now() >= self.next_eval:
                t0 = time.perf_counter()
                score = evaluate(lambda o: model.predict(o, deterministic=True)[0],
                                 eval_episodes, len(curve))
                curve.append((clock.now(), self.num_timesteps, score,
                              max(0, self.num_timesteps - 1000)))
                clock.paused += time.perf_counter() - t0
                self.next_eval += eval_every
                if score >= stop_at:
                    return False
            return clock.now() < 60 * minutes

    model.learn(total_timesteps=10**9, callback=Budget())
    steps = model.num_timesteps
    updates = max(0, steps - 1000)
    wall = clock.now()
    t0, n = time.perf_counter(), 200  # learner alone, same batch size as ours (256)
    model.train(gradient_steps=n, batch_size=256)
    learner_ms = (time.perf_counter() - t0) / n * 1e3
    return {"name": "SB3 DDPG+HER", "wall": wall, "steps": steps, "updates": updates,
            "curve": curve, "batch": batch, "learner_ms": learner_ms,
            "first_cycle_s": math.nan, "minutes": minutes}


def first_at(curve: list[tuple[float, int, float, int]], level: float
             ) -> tuple[float, int, int] | None:
    """(wall-clock s, env steps, updates) of the first evaluation at or above ``level``."""
    for wall, steps, sr, updates in curve:
        if sr >= level:
            return wall, steps, updates
    return None


def parse_learner(spec: str, default_minutes: float) -> tuple[str, dict[str, Any], float]:
    """``NAME[,KEY=VALUE...][@MINUTES]``: an esdrl preset with TrainConfig overrides (typed
    as ``esdrl train --set`` types them) or ``sb3``, and its wall-clock cap."""
    from esdrl.cli.app import _parse_overrides
    from esdrl.rl import PRESETS

    body, _, cap = spec.partition("@")
    try:
        minutes = float(cap) if cap else default_minutes
    except ValueError:
        raise SystemExit(f"--learner {spec!r}: {cap!r} is not a number of minutes") from None
    if not (math.isfinite(minutes) and minutes > 0):
        raise SystemExit(f"--learner {spec!r}: minutes must be > 0")
    name, *sets = body.split(",")
    if name == "sb3" and not sets:
        return body, {}, minutes
    if name not in PRESETS:
        raise SystemExit(f"--learner {spec!r}: {name!r} is neither sb3 nor a preset "
                         f"{sorted(PRESETS)}")
    try:
        return body, _parse_overrides(sets), minutes
    except ValueError as err:
        raise SystemExit(f"--learner {spec!r}: {err}") from None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=15.0,
                   help="wall-clock cap per learner (a learner's own @MINUTES overrides it)")
    p.add_argument("--learner", action="append", default=None, metavar="SPEC",
                   help="NAME[,KEY=VALUE...][@MINUTES]: an esdrl preset with overrides, or "
                   "sb3; repeatable (default: fast, fast-overlap, sb3)")
    p.add_argument("--stop-at", type=float, default=math.inf,
                   help="stop a learner at its first evaluation with at least this success")
    p.add_argument("--eval-every", type=float, default=60.0, help="seconds between evals")
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    specs = [parse_learner(s, args.minutes)
             for s in (args.learner or ["fast", "fast-overlap", "sb3"])]

    gflops = matmul_gflops(1)
    runs = []
    for body, overrides, minutes in specs:
        if body == "sb3":
            r = run_sb3(minutes, args.eval_every, args.eval_episodes, args.seed, args.stop_at)
        else:
            r = run_esdrl(body, overrides, minutes, args.eval_every, args.eval_episodes,
                          args.seed, args.stop_at)
        runs.append(r)
        print(f"{r['name']}: {r['wall']:.0f} s, {r['steps']} steps, {r['updates']} updates, "
              f"best eval {max((c[2] for c in r['curve']), default=math.nan):.2f}", flush=True)
    print(f"\nFetchPush, seed {args.seed}; matmul rate {gflops:.1f} GFLOP/s (1 thread)")
    floor = ddpg_update_flops(256) / (gflops * 1e9) * 1e3
    print(f"FLOP floor of one paper-network DDPG update at batch 256: "
          f"{ddpg_update_flops(256) / 1e6:.0f} MFLOP = {floor:.2f} ms on 1 thread")
    w = max(len(r["name"]) for r in runs) + 2
    print(f"{'learner':<{w}}{'cap min':>8}{'steps/s':>9}{'updates/s':>11}{'ms/upd@256':>11}"
          f"{'x floor':>8}{'t(90%) s':>10}{'steps@90%':>10}{'upd@90%':>9}{'best SR':>8}")
    for r in runs:
        hit = first_at(r["curve"], 0.9)
        best = max((c[2] for c in r["curve"]), default=math.nan)
        t90, s90, u90 = (f"{hit[0]:.0f}", str(hit[1]), str(hit[2])) if hit else ("-",) * 3
        print(f"{r['name']:<{w}}{r['minutes']:>8g}{r['steps'] / r['wall']:>9.1f}"
              f"{r['updates'] / r['wall']:>11.1f}{r['learner_ms']:>11.2f}"
              f"{r['learner_ms'] / floor:>8.2f}{t90:>10}{s90:>10}{u90:>9}{best:>8.2f}")
    print("(steps/s, updates/s: over the learner's whole run, evaluation pauses excluded; "
          "ms/upd@256: the learner alone, replay sampling included, batch 256, 1 thread; "
          "'-': 90% not reached within the cap)")
    for r in runs:
        if math.isfinite(r["first_cycle_s"]):
            print(f"  {r['name']}: first cycle {r['first_cycle_s']:.1f} s (with collectors: "
                  "includes starting them; counted in its wall-clock)")

    print(f"\nsuccess at equal wall-clock (eval every {args.eval_every:g} s, "
          f"{args.eval_episodes} episodes; env steps in brackets):")
    longest = max(len(r["curve"]) for r in runs)
    for i in range(longest):
        cells = []
        for r in runs:
            c = r["curve"][i] if i < len(r["curve"]) else None
            cells.append(f"{c[2]:.2f} ({c[1]:>6})" if c else " " * 13)
        t = next(r["curve"][i][0] for r in runs if i < len(r["curve"]))
        print(f"  t={t:6.0f}s  " + "   ".join(cells))
    print("  columns: " + ", ".join(r["name"] for r in runs))

    base = runs[0]
    base_hit = first_at(base["curve"], 0.9)
    print(f"\nwall-clock to 90%, against {base['name']}:")
    for r in runs[1:]:
        hit = first_at(r["curve"], 0.9)
        if hit and base_hit:
            print(f"  {r['name']}: {hit[0]:.0f} s vs {base_hit[0]:.0f} s, "
                  f"ratio {base_hit[0] / hit[0]:.2f}x faster")
        elif base_hit:
            best = max((c[2] for c in r["curve"]), default=math.nan)
            bound = (f"ratio > {60 * r['minutes'] / base_hit[0]:.1f}x slower"
                     if 60 * r["minutes"] > base_hit[0] else "its cap is shorter, so no bound")
            print(f"  {r['name']}: not reached within {r['minutes']:g} min (best {best:.2f}); "
                  f"{base['name']} reached it in {base_hit[0]:.0f} s: {bound}")
        elif hit:
            print(f"  {r['name']}: {hit[0]:.0f} s; {base['name']} not within "
                  f"{base['minutes']:g} min")
        else:
            print(f"  {r['name']}: neither reached 90% within its cap")


if __name__ == "__main__":
    main()
