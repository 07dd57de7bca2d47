"""The ``esdrl`` command line: train, eval (and, where built, reproduce and scenario maps).

    esdrl train {push,pick-and-place} --preset NAME --out DIR [--seed S] [--resume]
                [--max-minutes M] [--epochs N]
    esdrl eval POLICY_DIR [--episodes N] [--seed S] [--json]
    esdrl scenarios [--out DIR]
    esdrl reproduce [--quick] [--out DIR] [--jobs N] [--policy-push DIR] [--policy-pnp DIR]
    esdrl sweep [--out DIR] [--results PATH] [--seeds N] [--jobs N] [--scenarios KEY,...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["main"]

Command = Callable[[argparse.Namespace], int]

SEED_MAX = 2**32 - 1
# TrainConfig fields that have their own option (or argument): --set would shadow it.
_OWN_OPTION = {"seed": "--seed", "task": "the TASK argument", "preset": "--preset"}


def _check_seed(seed: int) -> None:
    if not 0 <= seed <= SEED_MAX:
        raise ValueError(f"--seed {seed}: must be an integer in [0, {SEED_MAX}]")


def _check_minutes(minutes: float | None) -> None:
    if minutes is not None and not (math.isfinite(minutes) and minutes > 0):
        raise ValueError(f"--max-minutes {minutes}: must be a finite number > 0")


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs typed by the TrainConfig field they name."""
    import dataclasses

    from esdrl.rl import TrainConfig

    fields = {f.name: f for f in dataclasses.fields(TrainConfig)}
    defaults = TrainConfig()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if key in _OWN_OPTION:
            raise ValueError(f"--set {item!r}: {key} is not set with --set; use "
                             f"{_OWN_OPTION[key]}")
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
        _check_seed(args.seed)
        _check_minutes(args.max_minutes)
        overrides = _parse_overrides(args.set)
        overrides["seed"] = args.seed
        if args.epochs is not None:
            overrides["n_epochs"] = args.epochs
        cfg = preset(args.preset, args.task, **overrides)
        result = train(cfg, args.out, resume=args.resume, max_minutes=args.max_minutes,
                       progress=not args.no_progress, snapshot_every=args.snapshot_every)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl train: error: {err}", file=sys.stderr)
        return 2
    if result.interrupted:
        print(f"esdrl train: interrupted; checkpoint written at epoch {result.epochs} "
              f"({result.env_steps} env steps) in {args.out}; continue with --resume",
              file=sys.stderr)
        return 130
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
        _check_seed(args.seed)
        policy = load_policy(args.policy_dir)
        res = evaluate_policy(policy, episodes=args.episodes, seed=args.seed,
                              progress=not args.json)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl eval: error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        lo, hi = res.success_ci95
        print(f"{res.env_id}: success {res.success_rate:.1%} (95% CI {lo:.1%}-{hi:.1%}) over "
              f"{res.episodes} episodes; final d2 mean {res.mean_final_d2:.4f} m, median "
              f"{res.median_final_d2:.4f} m")
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from esdrl.envs.maps import plot_scenario_map
    from esdrl.envs.scenarios import SCENARIOS, describe_scenario
    from esdrl.outdir import claim_output_dir

    try:
        out = claim_output_dir(args.out, "scenarios")
    except ValueError as err:
        print(f"esdrl scenarios: error: {err}", file=sys.stderr)
        return 2
    for name in SCENARIOS:
        path = plot_scenario_map(name, out / f"{name}.png")
        print(describe_scenario(name))
        print(f"map: {path}\n")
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
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="success rate of a trained policy in distribution")
    e.add_argument("policy_dir")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_cmd_eval)

    s = sub.add_parser("scenarios", help="write a top-down map (PNG) of each distribution-shift "
                       "scenario and print its key numbers")
    s.add_argument("--out", default="scenario_maps", help="directory for the PNGs")
    s.set_defaults(func=_cmd_scenarios)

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
    # Last resort, so that no fault ends in a traceback: each command handles its own
    # bad values; what reaches here is an interrupt or the operating system refusing.
    try:
        return func(args)
    except KeyboardInterrupt:
        print(f"esdrl {args.command}: interrupted; finished work is kept (run the same "
              "command again to continue)", file=sys.stderr)
        return 130
    except OSError as err:  # full disk, permissions, ...
        print(f"esdrl {args.command}: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
