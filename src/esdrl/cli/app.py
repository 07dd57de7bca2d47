"""The ``esdrl`` command line: train, eval, rollout videos, scenario maps, reproduce, sweep.

    esdrl --version
    esdrl train {push,pick-and-place} --preset NAME --out DIR [--seed S] [--resume | --init RUN]
                [--max-minutes M] [--epochs N] [--tensorboard DIR]
                [--randomize friction=LO:HI,mass=LO:HI,gain=LO:HI]
                [--FIELD VALUE ...] [--set FIELD=VALUE ...]   (every TrainConfig field)
    esdrl eval POLICY [--task T] [--episodes N] [--seed S] [--json] [--randomize SPEC]
                      [--env ID] [--env-kwargs JSON]
    esdrl rollout SCENARIO|ID --controller rl,es-drl [--policy P] [--seed S] --video OUT.gif
                  [--env-kwargs JSON] [--task T] | esdrl rollout --list
    esdrl check-env ID [--task T] [--env-kwargs JSON]
    esdrl scenarios [--out DIR]
    esdrl reproduce [--quick] [--out DIR] [--jobs N] [--policy-push P] [--policy-pnp P]
                    [--settings FILE] [--backend {local,ray}] [--address HOST:PORT]
    esdrl sweep [--out DIR] [--results PREFIX] [--sampler tpe|grid] [--jobs N] [--max-minutes M]
                [--backend {local,ray}] [--address HOST:PORT]
    esdrl atlas [--quick] [--out DIR] [--jobs N] [--backend {local,ray}] [--address HOST:PORT]

A policy P, wherever a command takes one, is a folder written by ``esdrl train``, a shipped
name (``push``, ``pick-and-place``, a rung such as ``push-30`` or ``push-dr``, a folder such
as ``dr/push``), a Stable-Baselines3 ``.zip`` (see :mod:`esdrl.rl.sb3`), a
``module:function`` callable obs -> action (the current folder importable), or what a
registered loader takes: all through the one registry, :mod:`esdrl.rl.loaders`. Every
command takes ``--plugin MODULE`` (:mod:`esdrl.plugins`).

Building the parser imports nothing heavier than Gymnasium (``esdrl --help`` and every
``esdrl CMD --help`` answer at once); each command imports what it needs when it runs, after
the plugins are loaded.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from esdrl.cli import checks as cli_checks

__all__ = ["build_parser", "main"]

Command = Callable[[argparse.Namespace], int]

# TrainConfig fields that have their own option (or argument): --set would shadow it.
_OWN_OPTION = {"seed": "--seed", "task": "the TASK argument", "preset": "--preset"}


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


#: TrainConfig fields without a generated flag: their own options set them.
_NO_FLAG = {"task", "preset", "seed", "randomize"}
_FLAG_PREFIX = "cfg_"


def _field_flags(args: argparse.Namespace, from_set: set[str]) -> dict[str, Any]:
    """The TrainConfig fields given as flags (``--batch-size 512``); a field given both as a
    flag and with ``--set`` is an error."""
    out = {k[len(_FLAG_PREFIX):]: v for k, v in vars(args).items()
           if k.startswith(_FLAG_PREFIX) and v is not None}
    if getattr(args, "epochs", None) is not None:
        out["n_epochs"] = args.epochs
    twice = sorted(set(out) & from_set)
    if twice:
        raise ValueError(f"--set {twice[0]}=...: also given as --{twice[0].replace('_', '-')}; "
                         "give it once")
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    from esdrl.rl.checkpoint import CheckpointError
    from esdrl.rl.config import check_max_minutes, preset

    try:  # each value checked once, where it goes: TrainConfig checks its fields, train() the rest
        overrides = _parse_overrides(args.set)
        overrides.update(_field_flags(args, set(overrides)), seed=args.seed)
        if args.randomize is not None:
            overrides["randomize"] = args.randomize
        cfg = preset(args.preset, args.task, **overrides)
        check_max_minutes(args.max_minutes)
        from esdrl.rl.train import train  # torch: only once the options are good (7 s less)

        result = train(cfg, args.out, resume=args.resume, max_minutes=args.max_minutes,
                       progress=not args.no_progress, snapshot_every=args.snapshot_every,
                       tensorboard=args.tensorboard, init=args.init)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl train: error: {err}", file=sys.stderr)
        return 2
    if result.interrupted:
        print(f"esdrl train: interrupted; checkpoint written at epoch {result.epochs} "
              f"({result.env_steps} env steps) in {args.out}; continue with --resume",
              file=sys.stderr)
        return 130
    if not result.metrics:  # the budget ended before the first epoch did
        print(f"stopped by --max-minutes {args.max_minutes:g} before the first "
              f"epoch ended ({result.env_steps} env steps in {result.wall_s / 60:.1f} min); "
              f"no policy yet: continue with --resume, or give --max-minutes more "
              f"(an epoch is {cfg.episodes_per_epoch} episodes)")
        return 0
    last = result.metrics[-1]
    state = "finished" if result.finished else "stopped (resume with --resume)"
    print(
        f"{state}: {result.epochs} epochs, {result.env_steps} env steps, {result.updates} "
        f"updates, {result.wall_s / 60:.1f} min; last epoch success "
        f"{last.get('success_rate', float('nan')):.2f}, eval "
        f"{last.get('eval_success_rate', float('nan')):.2f}; policy in {args.out}"
    )
    return 0


def _check_env_id(env_id: str) -> None:
    """A registered Gymnasium id; an unknown one lists the esdrl ids (and says where the
    rest are)."""
    from esdrl.envs.registry import check_env_id

    check_env_id(env_id, "--env", "all: python -c 'import gymnasium; gymnasium.pprint_registry()'")


def _cmd_eval(args: argparse.Namespace) -> int:
    from esdrl.envs import TASKS
    from esdrl.envs.registry import check_env_kwargs
    from esdrl.rl import CheckpointError
    from esdrl.rl.evaluate import evaluate_policy
    from esdrl.rl.loaders import load_policy_arg

    try:
        cli_checks.seed("--seed", args.seed)
        kwargs = cli_checks.env_kwargs(args.env_kwargs)
        if args.env is not None:
            _check_env_id(args.env)
        policy = load_policy_arg(args.policy, task=args.task)
        env_id = args.env or getattr(policy, "env_id", None) or (
            TASKS[args.task] if args.task else None)
        if env_id is None:
            raise ValueError(f"{args.policy}: the policy records no task; pass --task "
                             f"{{{','.join(sorted(TASKS))}}} or --env ID")
        check_env_kwargs(env_id, kwargs, f"--env-kwargs {args.env_kwargs}")
        res = evaluate_policy(policy, episodes=args.episodes, seed=args.seed, env_id=env_id,
                              progress=not args.json, randomize=args.randomize,
                              env_kwargs=kwargs)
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


def _cmd_calibrate_m0(args: argparse.Namespace) -> int:
    from esdrl.experiments.calibrate import calibrate_m0, write_m0

    try:
        rec = calibrate_m0(args.task, policy=args.policy, episodes=args.episodes,
                           first_seed=args.first_seed)
        path = write_m0(rec, args.out)
    except ValueError as err:
        print(f"esdrl calibrate-m0: error: {err}", file=sys.stderr)
        return 2
    m0 = rec["m0"]
    prov = rec["provenance"]
    print(f"M0 of {args.task} from {prov['episodes']} episodes ({prov['samples']} samples, "
          f"rms residual {prov['rms_residual']:.3f}): "
          + "; ".join(" ".join(f"{v:+.3f}" for v in row) for row in m0) + f" -> {path}")
    return 0


def _cmd_check_env(args: argparse.Namespace) -> int:
    from esdrl.experiments.envcheck import check_goal_env

    try:
        kwargs = cli_checks.env_kwargs(args.env_kwargs)
        _check_env_id(args.env)
        report = check_goal_env(args.env, kwargs, task=args.task)
    except ValueError as err:
        print(f"esdrl check-env: error: {err}", file=sys.stderr)
        return 2
    print("\n".join(report.lines()))
    return 0 if report.ok else 1


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from esdrl.envs.maps import plot_scenario_map
    from esdrl.envs.scenarios import SCENARIOS, describe_scenario
    from esdrl.storage.outdir import claim_output_dir, release_output_dir

    try:
        out = claim_output_dir(args.out, "scenarios")
    except ValueError as err:
        print(f"esdrl scenarios: error: {err}", file=sys.stderr)
        return 2
    try:
        for name in SCENARIOS:
            path = plot_scenario_map(name, out / f"{name}.png")
            print(describe_scenario(name))
            print(f"map: {path}\n")
    finally:
        release_output_dir(out)
    return 0


def _cmd_ladder(args: argparse.Namespace) -> int:
    from esdrl.rl import CheckpointError
    from esdrl.rl.ladder import make_ladder

    try:
        targets = list(cli_checks.ladder(args))
        make_ladder(args.run_dir, args.out, targets=targets, select_episodes=args.select_episodes,
                    select_seed=args.select_seed, episodes=args.episodes,
                    eval_seed=args.seed, train_command=args.train_command)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl ladder: error: {err}", file=sys.stderr)
        return 2
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    from esdrl.experiments.rollout import rollout
    from esdrl.rl import CheckpointError

    if args.list:
        from esdrl.experiments.rollout import describe_targets

        print(describe_targets())
        return 0
    try:
        if args.scenario is None or args.video is None:
            raise ValueError("give SCENARIO and --video OUT (esdrl rollout --list names "
                             "the scenarios)")
        settings = None
        if args.settings:
            from esdrl.experiments.user_settings import load_settings_file

            settings, _ = load_settings_file(args.settings)
        ctrls = list(cli_checks.rollout_options(args))
        res = rollout(args.scenario, ctrls, args.video, seed=args.seed, policy=args.policy,
                      settings=settings, quick=args.quick, steps=args.steps, every=args.every,
                      fps=args.fps, width=args.width, height=args.height, force=args.force,
                      env_kwargs=cli_checks.env_kwargs(args.env_kwargs), task=args.task)
    except (ValueError, CheckpointError) as err:
        print(f"esdrl rollout: error: {err}", file=sys.stderr)
        return 2
    for c, s in res.summary.items():
        handoff = "never" if s["first_es_step"] is None else f"step {s['first_es_step']}"
        print(f"{c}: final d2 {s['final_d2']:.3f} m, off table {'yes' if s['off_table'] else 'no'}"
              f", ES from {handoff}")
    print(f"{res.frames} frames ({res.summary[ctrls[0]]['steps']} steps) -> {args.video}")
    return 0


def _cmd_migrate(args: argparse.Namespace) -> int:
    from esdrl.cli.migrate import migrate

    try:
        for line in migrate(args.folder):
            print(line)
    except ValueError as err:
        print(f"esdrl migrate: error: {err}", file=sys.stderr)
        return 2
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("esdrl")
    except PackageNotFoundError:  # run from a source tree that was never installed
        from esdrl import __version__

        return __version__


def _available_cores() -> int:
    """The cores this process may run on (its CPU affinity), else ``os.cpu_count()``."""
    import os

    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _plugin_parent() -> argparse.ArgumentParser:
    """``--plugin MODULE``, taken by every command."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="load a plugin first: a module name or a .py path (repeatable; "
                   "installed esdrl.plugins entry points load by themselves)")
    return p


def _train_field_options(t: argparse.ArgumentParser) -> None:
    """One flag per TrainConfig field, its docstring as help (``--set`` stays)."""
    import dataclasses
    import typing

    from esdrl.rl.config import PRESETS, TrainConfig

    docs = TrainConfig.field_docs()
    hints = typing.get_type_hints(TrainConfig)
    g = t.add_argument_group(
        "TrainConfig fields", "each overrides the preset's value (as --set FIELD=VALUE does); "
        "[default, and the presets that change it]")
    for f in dataclasses.fields(TrainConfig):
        if f.name in _NO_FLAG:
            continue
        default = f.default
        changed = ", ".join(f"{n}: {v[f.name]}" for n, v in PRESETS.items() if f.name in v)
        help_ = (f"{docs.get(f.name, '')} [{default}" + (f"; {changed}" if changed else "")
                 + "]").replace("%", "%%")
        flags = [f"--{f.name.replace('_', '-')}"]
        kw: dict[str, Any] = {"default": None, "help": help_}
        if f.name == "n_epochs":
            flags.append("--epochs")
            kw["dest"] = "epochs"
        else:
            kw["dest"] = _FLAG_PREFIX + f.name
        choices = typing.get_args(hints[f.name])
        if isinstance(default, bool):
            kw["action"] = argparse.BooleanOptionalAction
        elif isinstance(default, tuple):
            kw.update(type=lambda raw: tuple(int(v) for v in raw.split(",")), metavar="N,N")
        elif typing.get_origin(hints[f.name]) is typing.Literal:
            kw["choices"] = choices
        else:
            kw.update(type=type(default), metavar=type(default).__name__.upper())
        g.add_argument(*flags, **kw)


def build_parser() -> argparse.ArgumentParser:
    """The ``esdrl`` parser; building it imports no torch, MuJoCo or matplotlib."""
    from esdrl.envs.registry import TASKS
    from esdrl.rl.config import PRESETS

    plug = _plugin_parent()
    p = argparse.ArgumentParser(prog="esdrl", description="DRL + bounded extremum seeking.")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE", dest="plugin_top",
                   help="load a plugin first (also accepted after the command)")
    p.add_argument("--version", action="version", version=f"esdrl {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train a DDPG policy on a Fetch task", parents=[plug])
    t.add_argument("task", choices=sorted(TASKS))
    t.add_argument("--preset", default="fast", choices=sorted(PRESETS))
    t.add_argument("--out", required=True, help="run directory (checkpoints, policy, CSV)")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument("--init", default=None, metavar="RUN",
                   help="start a new run from the networks, Adam moments and normaliser of run "
                   "folder RUN's last checkpoint (fine-tuning, e.g. with --randomize); replay "
                   "buffer, counters and random streams start afresh")
    t.add_argument("--max-minutes", type=float, default=None,
                   help="stop cleanly at a checkpoint after this much wall-clock")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--snapshot-every", type=int, default=None, metavar="N",
                   help="also keep the policy of every N-th epoch in OUT/snapshots/epoch-NNNN/")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override one TrainConfig field, e.g. --set batch_size=512")
    t.add_argument("--tensorboard", default=None, metavar="DIR",
                   help="also log each epoch's metrics to TensorBoard event files in DIR "
                   "(needs: pip install 'esdrl[tensorboard]')")
    t.add_argument("--randomize", default=None, metavar="friction=LO:HI,mass=LO:HI,gain=LO:HI",
                   help="domain randomisation: per-episode block friction, block mass scale and "
                   "actuation gain, each optional, drawn log-uniformly; evaluation during "
                   "training stays on the nominal task")
    _train_field_options(t)
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="success rate of a trained policy in distribution",
                       parents=[plug])
    e.add_argument("policy", metavar="POLICY",
                   help=cli_checks.POLICY_HELP)
    e.add_argument("--task", default=None, choices=sorted(TASKS),
                   help="task of the policy (needed for an SB3 .zip or a callable)")
    e.add_argument("--env", default=None, metavar="ID",
                   help="any registered Gymnasium id to evaluate on (default: the policy's "
                   "task), e.g. esdrl/FetchPushFrictionPatches-v0")
    e.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help="gym.make keywords as a JSON object, e.g. '{\"mu\": [0.5, 1, 2]}'")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.add_argument("--randomize", default=None, metavar="friction=LO:HI,mass=LO:HI,gain=LO:HI",
                   help="evaluate under per-episode randomised dynamics (as esdrl train "
                   "--randomize) instead of the nominal task")
    e.set_defaults(func=_cmd_eval)

    r = sub.add_parser(
        "rollout", help="render one seeded episode of an experiment cell to a GIF or MP4",
        parents=[plug],
        description="Render one episode per controller, side by side, with the mode (RL/ES) "
        "and d2 on each frame. SCENARIO is an experiment cell (E0/push, E1, E2, E3, "
        "E4/pnp-reversed-xy, ...), a scenario name (push-friction-patches, ...) or a "
        "registered Gymnasium id (esdrl/FetchPushFrictionPatches-v0, a plugin's, or any "
        "Fetch-like id with --task); esdrl rollout --list prints them.")
    r.add_argument("scenario", metavar="SCENARIO", nargs="?",
                   help="experiment cell, scenario name or Gymnasium id")
    r.add_argument("--list", action="store_true",
                   help="print the cells, scenarios and esdrl ids, then exit")
    r.add_argument("--controller", default="rl,es-drl",
                   help="comma-separated registered controllers, side by side (rl, es, "
                   "es-drl, es-drl-reacquire, es-goal, es-residual, and plugins')")
    r.add_argument("--video", default=None, metavar="OUT",
                   help="output file, .gif (Pillow) or .mp4 (pip install 'esdrl[video]')")
    r.add_argument("--policy", default=None, metavar="P",
                   help="policy for the cell's task (default: the shipped one): "
                   + cli_checks.POLICY_HELP)
    r.add_argument("--task", default=None, choices=sorted(TASKS),
                   help="the task of a Gymnasium id esdrl does not know (policy, ES setting)")
    r.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help="gym.make keywords as a JSON object (scenario parameters, ...)")
    r.add_argument("--seed", type=int, default=0, help="reset seed (evaluation seeds are 0..)")
    r.add_argument("--settings", default=None, metavar="FILE", help="ES settings JSON")
    r.add_argument("--quick", action="store_true", help="the quick horizons of reproduce")
    r.add_argument("--steps", type=int, default=None, help="cut the horizon to this many steps")
    r.add_argument("--every", type=int, default=1, metavar="N", help="keep every N-th frame")
    r.add_argument("--fps", type=float, default=None, help="default: real time (25 / N)")
    r.add_argument("--width", type=int, default=320, help="panel width (pixels)")
    r.add_argument("--height", type=int, default=240, help="panel height (pixels)")
    r.add_argument("--force", action="store_true", help="replace OUT if it exists")
    r.set_defaults(func=_cmd_rollout)

    ce = sub.add_parser(
        "check-env", help="which controllers and shift families an env supports, and why",
        parents=[plug],
        description="Build the env as the experiments do, reset it once and say what its "
        "info gives each key esdrl reads (reported, derived and how, or missing and why), "
        "which registered controllers can run on it and which shift families can shift it. "
        "Any goal env (observation dict with observation, achieved_goal, desired_goal) "
        "works; exit 0, or 1 if esdrl cannot run it.")
    ce.add_argument("env", metavar="ID", help="a registered Gymnasium id, e.g. FetchPush-v4")
    ce.add_argument("--task", default=None, choices=sorted(TASKS),
                    help="the task of an id esdrl does not know (its controllers' switch "
                    "signal, its families)")
    ce.add_argument("--env-kwargs", default=None, metavar="JSON",
                    help="gym.make keywords as a JSON object")
    ce.set_defaults(func=_cmd_check_env)

    cm = sub.add_parser(
        "calibrate-m0", help="the nominal actuation map M0 of a task, from nominal episodes",
        parents=[plug],
        description="Run the policy RL-only on the nominal task from the calibration seeds "
        "(7,000,000+ by default, disjoint from evaluation, confirmation and sweep seeds), fit "
        "d = M0 u on the samples the identification law counts, and write M0 with its "
        "provenance to esdrl/control/m0/TASK.json (esdrl.experiments.calibrate).")
    cm.add_argument("--task", required=True, choices=sorted(TASKS))
    cm.add_argument("--policy", default=None, help="policy argument (default: the shipped one)")
    cm.add_argument("--episodes", type=int, default=20)
    cm.add_argument("--first-seed", type=int, default=7_000_000)
    cm.add_argument("--out", default=None, help="where to write (default: the package's file)")
    cm.set_defaults(func=_cmd_calibrate_m0)

    s = sub.add_parser("scenarios", help="write a top-down map (PNG) of each distribution-shift "
                       "scenario and print its key numbers", parents=[plug])
    s.add_argument("--out", default="scenario_maps", help="directory for the PNGs")
    s.set_defaults(func=_cmd_scenarios)

    ld = sub.add_parser("ladder", help="policy ladder: snapshots of a run at target successes",
                        parents=[plug])
    ld.add_argument("run_dir", help="a run trained with --snapshot-every")
    ld.add_argument("--out", required=True, help="folder for the rungs (<task>-<NN>/)")
    ld.add_argument("--targets", default="0.3,0.5,0.7,0.9", help="comma-separated successes")
    ld.add_argument("--select-episodes", type=int, default=100)
    ld.add_argument("--select-seed", type=int, default=1, help="eval seed used to choose")
    ld.add_argument("--episodes", type=int, default=200, help="held-out episodes per rung")
    ld.add_argument("--seed", type=int, default=0, help="eval seed of the held-out episodes")
    ld.add_argument("--train-command", default="", help="recorded in each rung's README")
    ld.set_defaults(func=_cmd_ladder)

    mg = sub.add_parser(
        "migrate", help="add the checksums and the file listing that folders written by an "
        "older esdrl lack (then they resume)",
        description="Give a folder esdrl wrote before checksums and listing markers existed "
        "what the current esdrl requires: sha256 on every episode record, weights_sha256 in "
        "every policy.json, checksums in every checkpoint's state.json, and a marker that "
        "lists the files esdrl wrote; and give episode records whose key hashed the ES "
        "settings version the version-free key, so later runs reuse them. Prints what it "
        "did; refuses folders esdrl did not write.",
        parents=[plug])
    mg.add_argument("folder", metavar="DIR", help="an output folder or a policy folder")
    mg.set_defaults(func=_cmd_migrate)

    from esdrl.cli.recipes import add_subcommands

    add_subcommands(sub, parents=[plug], cores=_available_cores())  # reproduce, sweep, atlas
    return p


def _sigterm_as_ctrl_c(signum: int, frame: Any) -> None:
    """SIGTERM (``kill``, a scheduler's stop, the end of a time slot) takes Ctrl-C's path:
    the SIGINT handler in force runs (training's asks for a stop at the next cycle and
    checkpoints), or, where SIGINT has none or is ignored (a job started in the background
    of a shell), KeyboardInterrupt is raised. Either way the command stops cleanly, says so
    in one line, and what it finished is kept, instead of dying mid-write with a traceback
    or multiprocessing's leaked-semaphore warnings."""
    handler = signal.getsignal(signal.SIGINT)
    if callable(handler):  # Python's default_int_handler raises KeyboardInterrupt itself
        handler(signal.SIGINT, frame)
        return
    raise KeyboardInterrupt  # SIG_IGN or SIG_DFL


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from esdrl import check_mujoco_gl
    from esdrl.plugins import WITHOUT_PLUGINS, PluginError, load_plugins

    try:  # before the plugins, which may import MuJoCo: a bad value is not theirs
        check_mujoco_gl()
    except ValueError as err:
        print(f"esdrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    try:  # entry points, ESDRL_PLUGINS, then --plugin (before or after the command)
        load_plugins([*args.plugin_top, *args.plugin])
    except PluginError as err:
        print(f"esdrl {args.command}: error: {err} ({WITHOUT_PLUGINS})", file=sys.stderr)
        return 2
    if "torch" in sys.modules:  # imported by a plugin: torch is not needed to get here
        # A plugin's batch-1 networks would only contend across torch's intra-op threads
        # (measured: 0.26 ms vs 15 ms a policy call with 2 threads under load). Policies
        # load and act in numpy (esdrl.rl.policy) and training sets its own count from
        # TrainConfig.torch_threads, so no command imports torch just for this.
        sys.modules["torch"].set_num_threads(1)
    func: Command = args.func
    on_main = threading.current_thread() is threading.main_thread()
    before = signal.signal(signal.SIGTERM, _sigterm_as_ctrl_c) if on_main else None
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
    finally:
        if on_main:  # main() called in-process (tests, notebooks) leaves no handler behind
            signal.signal(signal.SIGTERM, before)
