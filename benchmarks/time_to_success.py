"""Wall-clock and env steps to a success level, read from a training run's snapshots.

``esdrl train ... --snapshot-every N`` keeps the policy of every N-th epoch, each recording
its env steps and the run's wall-clock at that epoch (``policy.json``). This measures each
snapshot (and the final policy) on held-out episodes, deterministic policy, seeds from the
evaluation stream (disjoint from training and from the in-training evaluation), and prints
the first one at or above ``--level``. The in-training ``eval_success_rate`` (10 episodes)
swings by 0.2-0.3 between epochs, so a first 9/10 there says little; 100 held-out
episodes give a 95% interval of about +-6 points at 90%.

Several runs can be given; each is one row of the summary, so two trainers (or two
settings of one) are compared side by side from runs made the same way::

    esdrl train pick-and-place --preset fast-overlap --set n_envs=4 --out runs/pnp \\
        --epochs 300 --max-minutes 45 --snapshot-every 10
    python benchmarks/time_to_success.py runs/pnp --level 0.9 --episodes 100 --seed 1

Evaluating 100 pick-and-place episodes takes about 15 s per snapshot on one core.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from esdrl.rl import load_policy
from esdrl.rl.evaluate import evaluate_policy


def snapshots(run: Path) -> list[Path]:
    snaps = sorted((run / "snapshots").glob("epoch-*")) if (run / "snapshots").is_dir() else []
    return [*snaps, run]  # the final export last


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="run folders written by esdrl train")
    p.add_argument("--level", type=float, default=0.9)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=1,
                   help="held-out seed (0 is the shipped policies' published evaluation)")
    p.add_argument("--from-epoch", type=int, default=0,
                   help="skip snapshots before this epoch (they are far from the level)")
    args = p.parse_args()
    if not 0 < args.level <= 1:
        raise SystemExit(f"--level {args.level}: must lie in (0, 1]")
    summary = []
    for run in args.runs:
        if not (run / "policy.json").is_file():
            raise SystemExit(f"{run}: no policy.json (not a run folder written by esdrl train)")
        print(f"\n{run.name}: held-out success, {args.episodes} episodes, seed {args.seed}")
        print(f"{'epoch':>6}{'env steps':>11}{'wall s':>9}{'success':>9}{'95% CI':>15}")
        first = None
        seen: set[int] = set()
        for snap in snapshots(run):
            pol = load_policy(snap)
            epoch = int(pol.meta["epochs"])
            if epoch < args.from_epoch or epoch in seen:
                continue
            seen.add(epoch)
            r = evaluate_policy(pol, episodes=args.episodes, seed=args.seed)
            lo, hi = r.success_ci95
            print(f"{epoch:>6}{pol.meta['env_steps']:>11}{pol.meta['wall_s']:>9.0f}"
                  f"{r.success_rate:>9.3f}{f'{lo:.3f}-{hi:.3f}':>15}", flush=True)
            if first is None and r.success_rate >= args.level:
                first = (epoch, pol.meta["env_steps"], pol.meta["wall_s"], r.success_rate)
        summary.append((run.name, first))
    print(f"\nfirst policy at >= {args.level:.0%} ({args.episodes} held-out episodes, "
          f"seed {args.seed}):")
    for name, first in summary:
        if first is None:
            print(f"  {name}: not reached")
        else:
            e, s, w, sr = first
            print(f"  {name}: epoch {e}, {s} env steps, {w:.0f} s = {w / 60:.1f} min "
                  f"(success {sr:.3f})")
    hits = [(n, f) for n, f in summary if f is not None]
    if len(hits) > 1 and math.isfinite(hits[0][1][2]):
        base_name, base = hits[0]
        for name, f in hits[1:]:
            print(f"  {name} / {base_name} wall-clock: {f[2] / base[2]:.2f}")


if __name__ == "__main__":
    main()
