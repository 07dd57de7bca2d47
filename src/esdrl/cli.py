"""The ``esdrl`` command line: train, eval (and, where built, reproduce and scenario maps).

    esdrl train {push,pick-and-place} --preset NAME --out DIR [--seed S] [--resume]
                [--max-minutes M] [--epochs N] [--randomize friction=LO:HI,mass=LO:HI,gain=LO:HI]
    esdrl eval POLICY_DIR [--episodes N] [--seed S] [--json] [--randomize SPEC]
    esdrl scenarios [--out DIR]
    esdrl reproduce [--quick] [--out DIR] [--jobs N] [--policy-push DIR] [--policy-pnp DIR]
    esdrl sweep [--out DIR] [--results PATH] [--seeds N] [--jobs N] [--scenarios KEY,...]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["main"]

Command = Callable[[argparse.Namespace], int]


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs typed by the TrainConfig field they name."""
    import dataclasses

    from esdrl.rl import TrainConfig

    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    defaults = TrainConfig()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or key not in fields:
            raise ValueError(f"--set {item!r}: expected KEY=VALUE with KEY one of {sorted(fields)}")
        default = getattr(defaults, key)
        try:
            if isinstance(default, bool):
                if raw.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(raw)
                out[key] = raw.lower() in ("true", "1")
            elif isinstance(default, tuple):
                out[key] = tuple(int(v) for v in raw.split(","))
            else:
                out[key] = type(default)(raw)
        except ValueError:
            raise ValueError(f"--set {item!r}: {raw!r} is not a valid {key}") from None
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    from esdrl.rl import CheckpointError, preset, train

    try:
        overrides = _parse_overrides(args.set)
        overrides["seed"] = args.seed
        if args.epochs is not None:
            overrides["n_epochs"] = args.epochs
        if args.randomize is not None:
            overrides["randomize"] = args.randomize
        cfg = preset(args.preset, args.task, **overrides)
        result = train(cfg, args.out, resume=args.resume, max_minutes=args.max_minutes,
                       progress=not args.no_progress, snapshot_every=args.snapshot_every)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl train: error: {err}", file=sys.stderr)
        return 2
    last = result.metrics[-1] if result.metrics else {}
    state = "finished" if result.finished else "stopped (resume with --resume)"
    print(
        f"{state}: {result.epochs} epochs, {result.env_steps} env steps, {result.updates} "
        f"updates, {result.wall_s / 60:.1f} min; last epoch success "
        f"{last.get('success_rate', float('nan')):.2f}, eval "
        f"{last.get('eval_success_rate', float('nan')):.2f}; policy in {args.out}"
    )
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from esdrl.rl import CheckpointError, load_policy
    from esdrl.rl.evaluate import evaluate_policy

    try:
        policy = load_policy(args.policy_dir)
        res = evaluate_policy(policy, episodes=args.episodes, seed=args.seed,
                              progress=not args.json, randomize=args.randomize)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl eval: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        lo, hi = res.success_ci95
        where = res.env_id + ("" if res.randomize is None else f" randomised {res.randomize}")
        print(f"{where}: success {res.success_rate:.1%} (95% CI {lo:.1%}-{hi:.1%}) over "
              f"{res.episodes} episodes; final d2 mean {res.mean_final_d2:.4f} m, median "
              f"{res.median_final_d2:.4f} m")
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from esdrl.envs.maps import plot_scenario_map
    from esdrl.envs.scenarios import SCENARIOS, describe_scenario

    for name in SCENARIOS:
        path = plot_scenario_map(name, f"{args.out}/{name}.png")
        print(describe_scenario(name))
        print(f"map: {path}\n")
    return 0


def _cmd_ladder(args: argparse.Namespace) -> int:
    from esdrl.rl import CheckpointError
    from esdrl.rl.ladder import make_ladder

    try:
        targets = [float(v) for v in args.targets.split(",")]
        make_ladder(args.run_dir, args.out, targets=targets, select_episodes=args.select_episodes,
                    select_seed=args.select_seed, episodes=args.episodes,
                    eval_seed=args.seed, train_command=args.train_command)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl ladder: error: {err}", file=sys.stderr)
        return 2
    return 0


def build_parser() -> argparse.ArgumentParser:
    from esdrl.envs import TASKS
    from esdrl.rl.config import PRESETS

    p = argparse.ArgumentParser(prog="esdrl", description="DRL + bounded extremum seeking.")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train a DDPG policy on a Fetch task")
    t.add_argument("task", choices=sorted(TASKS))
    t.add_argument("--preset", default="fast", choices=sorted(PRESETS))
    t.add_argument("--out", required=True, help="run directory (checkpoints, policy, CSV)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--epochs", type=int, default=None, help="override the preset's epochs")
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument("--max-minutes", type=float, default=None,
                   help="stop cleanly at a checkpoint after this much wall-clock")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--snapshot-every", type=int, default=None, metavar="N",
                   help="also keep the policy of every N-th epoch in OUT/snapshots/epoch-NNNN/")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one TrainConfig field, e.g. --set batch_size=512")
    t.add_argument("--randomize", default=None, metavar="friction=LO:HI,mass=LO:HI,gain=LO:HI",
                   help="domain randomisation: per-episode block friction, block mass scale and "
                   "actuation gain, each optional, drawn log-uniformly; evaluation during "
                   "training stays on the nominal task")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="success rate of a trained policy in distribution")
    e.add_argument("policy_dir")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--randomize", default=None, metavar="friction=LO:HI,mass=LO:HI,gain=LO:HI",
                   help="evaluate under per-episode randomised dynamics (as esdrl train "
                   "--randomize) instead of the nominal task")
    e.set_defaults(func=_cmd_eval)

    s = sub.add_parser("scenarios", help="write a top-down map (PNG) of each distribution-shift "
                       "scenario and print its key numbers")
    s.add_argument("--out", default="scenario_maps", help="directory for the PNGs")
    s.set_defaults(func=_cmd_scenarios)

    ld = sub.add_parser("ladder", help="policy ladder: snapshots of a run at target successes")
    ld.add_argument("run_dir", help="a run trained with --snapshot-every")
    ld.add_argument("--out", required=True, help="folder for the rungs (<task>-<NN>/)")
    ld.add_argument("--targets", default="0.3,0.5,0.7,0.9", help="comma-separated successes")
    ld.add_argument("--select-episodes", type=int, default=100)
    ld.add_argument("--select-seed", type=int, default=1, help="eval seed used to choose")
    ld.add_argument("--episodes", type=int, default=200, help="held-out episodes per rung")
    ld.add_argument("--seed", type=int, default=0, help="eval seed of the held-out episodes")
    ld.add_argument("--train-command", default="", help="recorded in each rung's README")
    ld.set_defaults(func=_cmd_ladder)

    from esdrl.experiments.commands import add_subcommands

    add_subcommands(sub)  # reproduce, sweep
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    # Every command here runs batch-1 (or small-batch) networks, where torch's intra-op
    # threads only contend (measured: 0.26 ms vs 15 ms a policy call with 2 threads under
    # load). Training sets its own count from TrainConfig.torch_threads.
    torch.set_num_threads(1)
    func: Command = args.func
    return func(args)


if __name__ == "__main__":
    raise SystemExit(main())
