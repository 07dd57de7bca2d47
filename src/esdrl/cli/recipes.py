"""The ``reproduce``, ``sweep`` and ``atlas`` subcommands of ``esdrl`` (added by :mod:`esdrl.cli`).

    esdrl reproduce [--quick] [--out DIR] [--jobs N] [--seeds N] [--first-seed S]
                    [--policy-push P] [--policy-pnp P] [--settings FILE] [--sweep-file FILE]
                    [--experiments E0,E1,...] [--controllers C,...]
                    [--no-figures] [--backend {local,ray}] [--address HOST:PORT]
    esdrl sweep [--out DIR] [--results PREFIX] [--scenarios KEY,...] [--kinds K,...]
                [--sampler tpe|grid] [--seed S] [--trials N|KEY=N,...] [--rungs 3,10]
                [--jobs N] [--max-minutes M] [--max-horizon N] [--backend local|ray]
                [--address A] [--export-only] [--policy-push P] [--policy-pnp P]
    esdrl atlas [--quick] [--out DIR] [--jobs N] [--seeds N] [--first-seed S]
                [--families F,...] [--controllers C,...] [--ladder DIR] [--rungs R,...]
                [--env ID [--env-kwargs JSON] [--task T]] [--reuse CSV] [--plan]
                [--no-figures] [--backend {local,ray}] [--address HOST:PORT]

``--backend ray`` runs each episode as a Ray task (``pip install 'esdrl[ray]'``): on a
local Ray instance with ``--jobs`` CPUs, or on the cluster whose head is ``--address``.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from esdrl.cli.checks import POLICY_HELP, env_kwargs, ints, names

if TYPE_CHECKING:
    from esdrl.experiments.runner import RunOptions

__all__ = ["add_subcommands"]


#: Fields an error names, and the options that set them (each checked once, by the config).
_FLAGS = {"jobs": "--jobs", "address": "--address", "number of seeds": "--seeds",
          "first_seed": "--first-seed", "max_horizon": "--max-horizon",
          "sweep_file": "--sweep-file"}


def _flagged(err: ValueError) -> ValueError:
    """``err`` in the command line's words: each field it names as the option that sets it
    (``backend 'ray'`` as ``--backend ray``)."""
    msg = re.sub(r"\bbackend '(\w+)'", r"--backend \1", str(err))
    for name, flag in _FLAGS.items():
        msg = re.sub(rf"(?<![\w-]){name}\b", flag, msg)
    return ValueError(msg)


@contextmanager
def _in_flags(say: Callable[[ValueError], ValueError] = _flagged) -> Iterator[None]:
    """A ValueError raised in the block, in the command line's words (``say``)."""
    try:
        yield
    except ValueError as err:
        raise say(err) from None


def _run_options(args: argparse.Namespace) -> RunOptions:
    """``--jobs``, ``--backend``, ``--address``, ``--no-share-prefix`` and ``--no-progress``
    as one
    :class:`~esdrl.experiments.runner.RunOptions`; with ``--backend ray``, Ray installed."""
    from esdrl.experiments.runner import RunOptions

    with _in_flags():
        run = RunOptions(jobs=args.jobs, backend=args.backend, address=args.address,
                         progress=not args.no_progress,
                         share_prefix=not args.no_share_prefix)
    if run.backend == "ray":
        from esdrl.experiments.ray_backend import require_ray

        require_ray()  # the missing extra, before any work
    return run


def _size(args: argparse.Namespace) -> dict[str, Any]:
    """``--seeds``, ``--first-seed`` and ``--max-horizon`` as given (else the config's)."""
    given = {k: getattr(args, k) for k in ("seeds", "first_seed", "max_horizon")}
    return {k: v for k, v in given.items() if v is not None}


def _listed(args: argparse.Namespace, **flags: str) -> dict[str, Any]:
    """The comma-separated options given (``field="--option"``), as the config's fields."""
    raw = {field: getattr(args, flag[2:].replace("-", "_")) for field, flag in flags.items()}
    return {field: names(flags[field], r) for field, r in raw.items() if r is not None}


def _add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="where episodes run: local worker processes (default) or Ray tasks "
                   "(needs: pip install 'esdrl[ray]')")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="with --backend ray: the Ray cluster's head (default: start a local "
                   "Ray with --jobs CPUs)")
    p.add_argument("--no-share-prefix", action="store_true",
                   help="run every episode from reset (default: the controllers of one env, "
                   "seed and policy run together, each forking from the policy's episode "
                   "where it departs from it; the records are the same)")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from esdrl.experiments.reproduce import ReproduceConfig, reproduce
    from esdrl.rl import CheckpointError

    try:
        picked = _listed(args, experiments="--experiments", controllers="--controllers")
        settings: dict[str, Any] = {}
        if args.settings:
            from esdrl.experiments.user_settings import load_settings_file

            table, version = load_settings_file(args.settings)
            settings = {"es_settings": table, "settings_version": version}
        if args.sweep_file:
            settings["sweep_file"] = args.sweep_file  # read and checked by ReproduceConfig
        run = _run_options(args)
        with _in_flags():
            cfg = ReproduceConfig(
                run=run, quick=args.quick, policy_push=args.policy_push,
                policy_pnp=args.policy_pnp, figures=not args.no_figures, **_size(args),
                **picked, **settings)
        res = reproduce(args.out, cfg)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"esdrl reproduce: error: {err}", file=sys.stderr)
        return 2
    print(f"{len(res.records)} experiment episodes (+ the reading comparison; {res.new_episodes} "
          f"computed now) in {res.wall_s / 60:.1f} min; "
          f"report: {res.out / 'report.md'} and {res.out / 'report.html'}")
    return 0


def _f(x: float | None, digits: int = 4) -> str:
    return "nan" if x is None else f"{x:.{digits}f}"


#: OptunaSweepConfig's fields and the ``esdrl sweep`` options that set them.
_SWEEP_FLAGS = {"scenarios": "--scenarios", "kinds": "--kinds", "seed": "--seed",
                "trials": "--trials", "reduction_factor": "--reduction-factor",
                "rungs": "--rungs", "max_minutes": "--max-minutes", "families": "--families",
                "max_horizon": "--max-horizon"}


def _sweep_flagged(err: ValueError, args: argparse.Namespace) -> ValueError:
    """An OptunaSweepConfig error as the option that set the field it names, and its value."""
    field = str(err).split(" ", 1)[0].split("[", 1)[0]
    if (flag := _SWEEP_FLAGS.get(field)) is None:
        return ValueError(f"invalid sweep options: {err}")
    value = getattr(args, flag[2:].replace("-", "_"))
    return ValueError(f"{flag} {value!r}: {str(err).removeprefix(f'{field} {value!r}: ')}")


def _cmd_sweep(args: argparse.Namespace) -> int:

    from esdrl.experiments.sweep import OptunaSweepConfig, parse_trials, run_optuna_sweep
    from esdrl.rl import CheckpointError

    try:
        import optuna  # noqa: F401
    except ImportError:
        print("esdrl sweep: error: needs Optuna; pip install 'esdrl[sweep]'", file=sys.stderr)
        return 1

    try:
        # The values are checked once, by RunOptions and OptunaSweepConfig; an error names
        # its field, which is reported as the option that set it.
        picked = _listed(args, keys="--scenarios", kinds="--kinds", families="--families")
        rungs = ints("--rungs", args.rungs)
        run = _run_options(args)
        if args.trials is not None:
            picked["trials"] = parse_trials(args.trials)
        with _in_flags(lambda err: _sweep_flagged(err, args)):
            cfg = OptunaSweepConfig(
                sampler=args.sampler, seed=args.seed, rungs=rungs,
                reduction_factor=args.reduction_factor, max_minutes=args.max_minutes, run=run,
                max_horizon=args.max_horizon,
                policy_push=args.policy_push, policy_pnp=args.policy_pnp, **picked)
        summary = run_optuna_sweep(args.out, cfg, args.results, export_only=args.export_only)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"esdrl sweep: error: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # a worker failed; finished trials are in the journal
        print(f"esdrl sweep: error: {err}", file=sys.stderr)
        return 1
    for key, per in summary["best"].items():
        for name, b in per.items():
            if name == "chosen":
                continue
            p = ", ".join(f"{a}={v:.4g}" if isinstance(v, float) else f"{a}={v}"
                          for a, v in b["params"].items())
            mark = "" if b["is_chosen"] else " (not chosen)"
            vs = b.get("vs_committed")
            if vs and vs["same"]:
                mark += "; = the committed setting"
            elif vs and vs["diff"] is not None:
                mark += (f"; vs committed {_f(vs['diff'])} ± {_f(vs['diff_half'])} "
                         f"(paired, p={_f(vs['p'], 2)})")
            print(f"{key} [{name}]: {p}: value {_f(b['mean'])} m vs RL-only, worse in "
                  f"{b.get('worse_cells')} cells (n={b['n']} seeds, trial {b['number']}){mark}")
    unfinished = [n for n, st in summary["studies"].items() if not st["finished"]]
    if unfinished:
        print(f"{len(unfinished)} of {len(summary['studies'])} studies below their trial "
              "budget; run the same command again to continue", file=sys.stderr)
    res = args.results if args.results is not None else str(Path(args.out) / "optuna_sweep")
    print(f"results: {res}.json / .csv / _<scenario>.png ({summary['wall_s'] / 60:.1f} min "
          "this run)")
    return 0


def _cmd_atlas(args: argparse.Namespace) -> int:
    from esdrl.experiments.atlas.plan import AtlasConfig, count_done, describe_plan, plan_atlas
    from esdrl.experiments.atlas.run import run_atlas
    from esdrl.rl import CheckpointError

    try:
        picked = _listed(args, families="--families", controllers="--controllers",
                         rungs="--rungs")
        run = _run_options(args)
        with _in_flags():
            cfg = AtlasConfig(
                run=run, quick=args.quick, ladder=args.ladder, figures=not args.no_figures,
                env=args.env, env_kwargs=env_kwargs(args.env_kwargs), env_task=args.task,
                **_size(args), **picked)
        if args.plan:  # writes nothing: the policy snapshots go to a temporary folder
            import tempfile

            with tempfile.TemporaryDirectory() as tmp:
                plan = plan_atlas(cfg, Path(tmp))
                print(describe_plan(plan, cfg.run.jobs, count_done(plan, Path(args.out)),
                                    shared=cfg.run.share_prefix))
                if args.reuse is not None:
                    from esdrl.experiments.atlas.reuse import count_reusable

                    n = count_reusable(args.reuse, plan.jobs, Path(args.out))
                    print(f"--reuse {args.reuse}: {n} of the episodes to run are in it "
                          "(taken, not run)")
            return 0
        res = run_atlas(args.out, cfg, reuse=args.reuse)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"esdrl atlas: error: {err}", file=sys.stderr)
        return 2
    print(f"{len(res.records)} atlas records ({res.new_episodes} episodes computed now) in "
          f"{res.wall_s / 60:.1f} min; answer: {res.out / 'atlas.md'}")
    return 0


def add_subcommands(sub: Any, *, parents: list[argparse.ArgumentParser] | None = None,
                    cores: int = 1) -> None:
    """Register ``reproduce``, ``sweep`` and ``atlas`` on an argparse subparsers object;
    ``parents`` add their options to each (``--plugin``), ``--jobs`` defaults to
    ``cores``."""
    parents = parents or []
    jobs_help = (f"episodes at once (worker processes, or Ray tasks); default: every "
                 f"available core ({cores} here)")
    r = sub.add_parser("reproduce", help="run E0-E4 for every controller; write the report",
                       parents=parents)
    r.add_argument("--quick", action="store_true", help="fewer seeds, shorter horizons")
    r.add_argument("--out", default="results", help="output folder (resumable)")
    r.add_argument("--jobs", type=int, default=cores, help=jobs_help)
    r.add_argument("--seeds", type=int, default=None, help="seeds per cell (30 full, 8 quick)")
    r.add_argument("--first-seed", type=int, default=None, metavar="S",
                   help="evaluation seeds S..S+n-1 (default 0); a range overlapping the "
                   "sweep's seeds (1000000-1999999) is refused")
    r.add_argument("--experiments", default=None, help="comma-separated subset, e.g. E0,E1")
    r.add_argument("--controllers", default=None,
                   help="comma-separated subset of the registered controllers, plugins' too "
                   "(default: all)")
    r.add_argument("--max-horizon", type=int, default=None, metavar="N",
                   help="cut every episode to at most N steps (quick checks; new episodes)")
    r.add_argument("--policy-push", default=None, metavar="P",
                   help="push policy (default: the shipped one): " + POLICY_HELP)
    r.add_argument("--policy-pnp", default=None, metavar="P",
                   help="pick-and-place policy (default: the shipped one): " + POLICY_HELP)
    r.add_argument("--settings", default=None, metavar="FILE",
                   help="your ES settings (JSON shaped like esdrl.experiments.settings."
                   "ES_SETTINGS; entries left out keep the shipped ones)")
    r.add_argument("--sweep-file", default=None, metavar="FILE",
                   help="sweep results (.json written by esdrl sweep) to summarise in the "
                   "report (default: the shipped sweeps that chose the settings)")
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend(r)
    r.set_defaults(func=_cmd_reproduce)

    s = sub.add_parser(
        "sweep", help="choose the ES settings with Optuna on sweep seeds; write the results",
        parents=parents,
        description="One Optuna study per (scenario, kind) in OUT/optuna.journal; rerun the "
        "same command to resume. Several workers (--jobs, or machines sharing OUT) run "
        "trials of the same studies.")
    s.add_argument("--out", default="runs/sweep", help="work folder (journal, episodes)")
    s.add_argument("--results", default=None, metavar="PREFIX",
                   help="results path without suffix (.json, .csv, _<scenario>.png); default "
                        "OUT/optuna_sweep. Pass sweeps/tuning/optuna_sweep to replace the "
                        "committed evidence")
    s.add_argument("--scenarios", default=None, help="comma-separated settings keys")
    s.add_argument("--kinds", default=None,
                   help="comma-separated from direct,increment,es,es-goal,es-residual,"
                   "rescue-action,rescue-goal,rescue-reach, and the adaptation laws adapt-id,"
                   "adapt-es-frame (one study per task of the scenarios: task-push, "
                   "task-pick-and-place, judged on every tuning family of the task)")
    s.add_argument("--families", default=None,
                   help="comma-separated tuning families to judge settings on (default: "
                   "every tuning family; held-out ones are refused)")
    s.add_argument("--sampler", default="tpe", choices=("tpe", "grid"),
                   help="tpe (default) or grid: the documented old grid, every point")
    s.add_argument("--seed", type=int, default=0, help="sampler seed")
    s.add_argument("--trials", default=None, metavar="N|KEY=N,...",
                   help="trial budget per study (default: 30 for push and pick-and-place, "
                   "16 for the friction, circle and track scenarios, 30 for each task key "
                   "of the adaptation kinds: task-push=N, task-pick-and-place=N)")
    s.add_argument("--rungs", default="3,10",
                   help="cumulative sweep seeds per rung, each on every tuning cell of the "
                   "key; a trial not in the best 1/reduction-factor after a rung is pruned")
    s.add_argument("--reduction-factor", type=int, default=3)
    s.add_argument("--max-horizon", type=int, default=None, metavar="N",
                   help="cut every episode to at most N steps (smoke runs only: a setting "
                   "chosen on cut episodes is not chosen on the tasks)")
    s.add_argument("--jobs", type=int, default=cores,
                   help=f"worker processes sharing the studies; default: every available core "
                   f"({cores} here)")
    s.add_argument("--max-minutes", type=float, default=None,
                   help="stop cleanly after this much wall-clock (resume: same command)")
    s.add_argument("--export-only", action="store_true",
                   help="run nothing; write the results from the journal in OUT")
    s.add_argument("--policy-push", default=None, metavar="P",
                   help="push policy (default: the shipped one): " + POLICY_HELP)
    s.add_argument("--policy-pnp", default=None, metavar="P",
                   help="pick-and-place policy (default: the shipped one): " + POLICY_HELP)
    s.add_argument("--no-progress", action="store_true")
    _add_backend(s)
    s.set_defaults(func=_cmd_sweep)

    from esdrl.experiments.atlas.cost import plan_minutes

    a = sub.add_parser("atlas", help="every controller x policy rung x shift x severity; "
                       "where ES-DRL beats RL", parents=parents)
    a.add_argument("--quick", action="store_true",
                   help="3 seeds, 3 rungs per task, shorter horizons: "
                   f"{plan_minutes('quick', 2)} (the full atlas: {plan_minutes('full', 2)}; "
                   "by the measured cost model, benchmarks/atlas_cost.py; --plan: the "
                   "estimate of your options)")
    a.add_argument("--out", default="atlas", help="output folder (resumable)")
    a.add_argument("--jobs", type=int, default=cores, help=jobs_help)
    a.add_argument("--seeds", type=int, default=None, help="seeds per cell (20 full, 3 quick)")
    a.add_argument("--max-horizon", type=int, default=None, metavar="N",
                   help="cut every episode to at most N steps (quick checks; new episodes)")
    a.add_argument("--first-seed", type=int, default=None, metavar="S",
                   help="evaluation seeds S..S+n-1 (default 0); a range overlapping the "
                   "sweep's seeds (1000000-1999999) is refused")
    a.add_argument("--families", default=None,
                   help="comma-separated subset of the registered families (plugins' too)")
    a.add_argument("--controllers", default=None,
                   help="comma-separated subset of the registered controllers, plugins' too "
                   "(needs rl)")
    a.add_argument("--ladder", default=None, metavar="DIR",
                   help="folder searched for rung.json (default: the shipped policies)")
    a.add_argument("--rungs", default=None,
                   help="comma-separated subset of the rungs, e.g. push-top,push-dr "
                   "(default: every rung found)")
    a.add_argument("--env", default=None, metavar="ID",
                   help="a registered Gymnasium id (yours, by --plugin): run the wrapper "
                   "shifts (mass, gain, reversal, rotation, biases, drift) on it in place of "
                   "the task's nominal env")
    a.add_argument("--env-kwargs", default=None, metavar="JSON",
                   help="gym.make keywords of --env, a JSON object")
    a.add_argument("--task", default=None, choices=("push", "pick-and-place"),
                   help="the task of an --env id esdrl does not know")
    a.add_argument("--reuse", default=None, metavar="CSV",
                   help="a published atlas.csv (e.g. docs/atlas/atlas.csv): its episodes whose "
                   "definition is the plan's (same config hash) are taken, not run, so a rerun "
                   "after a policy change computes only that rung's episodes")
    a.add_argument("--plan", action="store_true",
                   help="print the plan's size and estimated cost, run nothing")
    a.add_argument("--no-figures", action="store_true")
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend(a)
    a.set_defaults(func=_cmd_atlas)
