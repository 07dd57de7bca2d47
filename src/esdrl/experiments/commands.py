"""The ``reproduce`` and ``sweep`` subcommands of ``esdrl`` (added by :mod:`esdrl.cli`).

    esdrl reproduce [--quick] [--out DIR] [--jobs N] [--seeds N] [--policy-push P]
                    [--policy-pnp P] [--settings FILE] [--sweep-file FILE]
                    [--experiments E0,E1,...]
                    [--no-figures] [--backend {local,ray}] [--address HOST:PORT]
    esdrl sweep [--out DIR] [--results PATH] [--seeds N] [--jobs N] [--variants]
                [--scenarios KEY,...] [--policy-push DIR] [--policy-pnp DIR]
                [--backend {local,ray}] [--address HOST:PORT]
    esdrl atlas [--quick] [--out DIR] [--jobs N] [--seeds N] [--families F,...]
                [--controllers C,...] [--ladder DIR] [--plan] [--no-figures]
                [--backend {local,ray}] [--address HOST:PORT]

``--backend ray`` runs each episode as a Ray task (``pip install 'esdrl[ray]'``): on a
local Ray instance with ``--jobs`` CPUs, or on the cluster whose head is ``--address``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_subcommands"]


def _csv(s: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in s.split(",") if x.strip())


def _backend(args: argparse.Namespace) -> dict[str, Any]:
    """``--backend`` and ``--address`` as config fields; an address needs ``--backend ray``."""
    if args.address is not None and args.backend != "ray":
        raise ValueError(f"--address {args.address!r} joins a Ray cluster: it needs "
                         f"--backend ray (got --backend {args.backend})")
    from esdrl.experiments.runner import check_backend

    try:
        check_backend(args.backend, args.address)
    except ValueError as err:
        raise ValueError(f"--{err}") from None  # "--address must be HOST:PORT ..."
    if args.backend == "ray":
        from esdrl.experiments.ray_backend import require_ray

        require_ray()  # the missing extra, before any work
    return {"backend": args.backend, "address": args.address}


def _add_backend(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", default="local", choices=("local", "ray"),
                   help="where episodes run: local worker processes (default) or Ray tasks "
                   "(needs: pip install 'esdrl[ray]')")
    p.add_argument("--address", default=None, metavar="HOST:PORT",
                   help="with --backend ray: the Ray cluster's head (default: start a local "
                   "Ray with --jobs CPUs)")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from esdrl.experiments.reproduce import ReproduceConfig, reproduce
    from esdrl.rl import CheckpointError

    try:
        base = ReproduceConfig()
        if args.experiments is not None and not _csv(args.experiments):
            raise ValueError(f"--experiments {args.experiments!r}: names no experiment; known: "
                             f"{','.join(base.experiments)}")
        settings: dict[str, Any] = {}
        if args.settings:
            from esdrl.experiments.user_settings import load_settings_file

            table, version = load_settings_file(args.settings)
            settings = {"es_settings": table, "settings_version": version}
        if args.sweep_file:
            from pathlib import Path

            if not Path(args.sweep_file).is_file():
                raise ValueError(f"--sweep-file {args.sweep_file!r}: file not found")
            settings["sweep_file"] = args.sweep_file
        cfg = ReproduceConfig(
            **_backend(args),
            quick=args.quick, seeds=args.seeds, jobs=args.jobs, policy_push=args.policy_push,
            policy_pnp=args.policy_pnp, figures=not args.no_figures,
            progress=not args.no_progress,
            experiments=_csv(args.experiments) if args.experiments is not None
            else base.experiments,
            **settings,
        )
        res = reproduce(args.out, cfg)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"esdrl reproduce: error: {err}", file=sys.stderr)
        return 2
    print(f"{len(res.records)} experiment episodes (+ the reading comparison; {res.new_episodes} "
          f"computed now) in {res.wall_s / 60:.1f} min; "
          f"report: {res.out / 'report.md'} and {res.out / 'report.html'}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from pathlib import Path

    from esdrl.experiments.sweep import OBJECTIVE, SweepConfig, run_sweep
    from esdrl.rl import CheckpointError

    if args.results is None:  # under --out: the committed evidence is only written on request
        args.results = str(Path(args.out) / ("variants_sweep" if args.variants else "es_sweep"))
    try:
        keys = _csv(args.scenarios) if args.scenarios else tuple(OBJECTIVE)
        bad = [k for k in keys if k not in OBJECTIVE]
        if bad:
            raise ValueError(f"unknown scenario(s) {bad}; known: {sorted(OBJECTIVE)}")
        if args.variants:
            from esdrl.experiments.variant_sweep import VariantSweepConfig, run_variant_sweep

            vcfg = VariantSweepConfig(**_backend(args), keys=keys, jobs=args.jobs,
                                      policy_push=args.policy_push,
                                      policy_pnp=args.policy_pnp,
                                      progress=not args.no_progress)
            vsum = run_variant_sweep(args.out, vcfg, args.results)
        else:
            cfg = SweepConfig(**_backend(args), keys=keys, seeds=args.seeds, jobs=args.jobs,
                              policy_push=args.policy_push, policy_pnp=args.policy_pnp,
                              progress=not args.no_progress)
            summary = run_sweep(args.out, cfg, args.results)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"esdrl sweep: error: {err}", file=sys.stderr)
        return 2
    if args.variants:
        for key, per in vsum["chosen"].items():
            for name, c in per.items():
                p = c["params"]
                edge = f"  EDGE {','.join(c['edge'])}" if c["edge"] else ""
                print(f"{key} [{name}]: alpha={p['alpha']:.4g} k={p['k']:.4g} "
                      f"dt={p['dt']:.4f} bound={p['bound']:.4g} start={p['start']}: "
                      f"{c['objective']} {c['mean']:.4f} ± {c['half']:.4f} (n={c['n']}){edge}")
        print(f"results: {args.results}.json / .csv")
        return 0
    print(f"default reading: {summary['default_reading']}")
    for key, kinds in summary["settings"].items():
        for kind, p in kinds.items():
            print(f"{key} [{kind}]: reading={p['reading']} alpha={p['alpha']} k={p['k']} "
                  f"dt={p['dt']:.4f}")
    print(f"results: {args.results}.json / .csv")
    return 0


def _cmd_atlas(args: argparse.Namespace) -> int:
    from esdrl.experiments.atlas.run import AtlasConfig, describe_plan, plan_atlas, run_atlas
    from esdrl.rl import CheckpointError

    try:
        base = AtlasConfig()
        cfg = AtlasConfig(
            **_backend(args),
            quick=args.quick, seeds=args.seeds, jobs=args.jobs, ladder=args.ladder,
            families=_csv(args.families) if args.families else None,
            controllers=_csv(args.controllers) if args.controllers else base.controllers,
            figures=not args.no_figures, progress=not args.no_progress,
        )
        if args.plan:  # writes nothing: the policy snapshots go to a temporary folder
            import tempfile

            with tempfile.TemporaryDirectory() as tmp:
                print(describe_plan(plan_atlas(cfg, Path(tmp)), cfg))
            return 0
        res = run_atlas(args.out, cfg)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"esdrl atlas: error: {err}", file=sys.stderr)
        return 2
    print(f"{len(res.records)} atlas records ({res.new_episodes} episodes computed now) in "
          f"{res.wall_s / 60:.1f} min; answer: {res.out / 'atlas.md'}")
    return 0


def add_subcommands(sub: Any) -> None:
    """Register ``reproduce``, ``sweep`` and ``atlas`` on an argparse subparsers object."""
    r = sub.add_parser("reproduce", help="run E0-E4 for every controller; write the report")
    r.add_argument("--quick", action="store_true", help="fewer seeds, shorter horizons (~3 min)")
    r.add_argument("--out", default="results", help="output folder (resumable)")
    r.add_argument("--jobs", type=int, default=1,
                   help="episodes at once (worker processes, or Ray tasks)")
    r.add_argument("--seeds", type=int, default=None, help="seeds per cell (30 full, 8 quick)")
    r.add_argument("--experiments", default=None, help="comma-separated subset, e.g. E0,E1")
    r.add_argument("--policy-push", default=None, metavar="P",
                   help="push policy: folder, shipped name or SB3 .zip (default: shipped)")
    r.add_argument("--policy-pnp", default=None, metavar="P",
                   help="pick-and-place policy: folder, shipped name or SB3 .zip")
    r.add_argument("--settings", default=None, metavar="FILE",
                   help="your ES settings (JSON shaped like esdrl.experiments.settings."
                   "ES_SETTINGS; entries left out keep the shipped ones)")
    r.add_argument("--sweep-file", default=None, metavar="FILE",
                   help="sweep results (.json written by esdrl sweep) to summarise in the "
                   "report (default: the shipped sweeps/es_sweep.json)")
    r.add_argument("--no-figures", action="store_true")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend(r)
    r.set_defaults(func=_cmd_reproduce)

    s = sub.add_parser("sweep", help="sweep ES parameters on sweep seeds; write the results")
    s.add_argument("--out", default="runs/sweep", help="work folder (resumable)")
    s.add_argument("--results", default=None,
                   help="results path without suffix (.json and .csv are written); default "
                        "OUT/es_sweep or OUT/variants_sweep. Pass sweeps/... explicitly to "
                        "replace the committed evidence")
    s.add_argument("--variants", action="store_true",
                   help="sweep es-goal and es-residual (successive halving; --seeds unused)")
    s.add_argument("--seeds", type=int, default=5)
    s.add_argument("--jobs", type=int, default=1,
                   help="episodes at once (worker processes, or Ray tasks)")
    s.add_argument("--scenarios", default=None, help="comma-separated settings keys")
    s.add_argument("--policy-push", default=None, metavar="DIR")
    s.add_argument("--policy-pnp", default=None, metavar="DIR")
    s.add_argument("--no-progress", action="store_true")
    _add_backend(s)
    s.set_defaults(func=_cmd_sweep)

    a = sub.add_parser("atlas", help="every controller x policy rung x shift x severity; "
                       "where ES-DRL beats RL")
    a.add_argument("--quick", action="store_true",
                   help="3 seeds, 3 rungs per task, shorter horizons (< 5 min on 2 cores)")
    a.add_argument("--out", default="atlas", help="output folder (resumable)")
    a.add_argument("--jobs", type=int, default=1,
                   help="episodes at once (worker processes, or Ray tasks)")
    a.add_argument("--seeds", type=int, default=None, help="seeds per cell (20 full, 3 quick)")
    a.add_argument("--families", default=None, help="comma-separated subset of the families")
    a.add_argument("--controllers", default=None,
                   help="comma-separated subset of the registered controllers (needs rl)")
    a.add_argument("--ladder", default=None, metavar="DIR",
                   help="folder searched for rung.json (default: the shipped policies)")
    a.add_argument("--plan", action="store_true",
                   help="print the plan's size and estimated cost, run nothing")
    a.add_argument("--no-figures", action="store_true")
    a.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_backend(a)
    a.set_defaults(func=_cmd_atlas)
