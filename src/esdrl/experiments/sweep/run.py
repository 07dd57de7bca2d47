"""Running ``esdrl sweep``: worker processes that run Optuna trials against the shared journal.

* **Value of a trial**: the mean objective over its sweep seeds
  (:data:`esdrl.experiments.sweep.spaces.OBJECTIVE`). Seeds come in rungs (default 3 then
  10, x2 for the 50-step scenarios): after each rung but the last the mean is reported
  and Optuna's SuccessiveHalvingPruner (reduction factor 3) stops the trial unless it is
  in the best third of the trials at that rung; survivors get the next rung's seeds.
* **Resume**: finished trials are kept in the journal; a trial cut short (``--max-minutes``,
  Ctrl-C, a killed process on this host) is queued again with the same parameters and its
  finished episodes (``OUT/episodes/<study>/<params>/episodes.jsonl``) are reused.
* **Workers**: ``run.jobs`` worker processes each run trials against the shared journal (a
  study's trials spread over all workers; each worker picks the study furthest from its
  trial budget). Several machines can share a sweep by running the same command on the
  same ``--out`` on a shared file system. A trial's episodes go through
  :func:`esdrl.experiments.runner.execute`, so its backend (``local`` or ``ray`` with
  ``address``) runs them.

The results are written by :func:`esdrl.experiments.sweep.export.export`.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import socket
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from esdrl.control import BASELINE, controller_spec
from esdrl.experiments.jobs import EpisodeJob, PolicyRef
from esdrl.experiments.metrics import mean_ci
from esdrl.experiments.policies import resolve_policies
from esdrl.experiments.runner import execute
from esdrl.experiments.specs import Variant, sweep_seeds
from esdrl.experiments.store import read_store
from esdrl.experiments.sweep.export import FORMAT, check_run_json, export
from esdrl.experiments.sweep.spaces import KINDS, OBJECTIVE, params_hash, suggest, sweep_variants
from esdrl.experiments.sweep.study import (
    OptunaSweepConfig,
    create_studies,
    finished_trials,
    make_sampler,
    open_journal,
)
from esdrl.outdir import claim_output_dir

__all__ = ["run_optuna_sweep"]


# -- running --------------------------------------------------------------------------------
class _Stop(Exception):
    """The sweep's time budget ran out, or the user interrupted it."""


@dataclass(frozen=True)
class _Context:
    out: Path
    cfg: OptunaSweepConfig
    variants: Mapping[str, Variant]
    policies: Mapping[str, PolicyRef]
    deadline: float | None
    stop: Any = None  # an Event (worker processes) or None
    worker: int = 0


def _stopping(ctx: _Context) -> bool:
    if ctx.deadline is not None and time.time() >= ctx.deadline:
        return True
    return ctx.stop is not None and ctx.stop.is_set()


def _execute(ctx: _Context, jobs: list[EpisodeJob], out: Path) -> list[dict[str, Any]]:
    def check(_: dict[str, Any]) -> None:
        if _stopping(ctx):
            raise _Stop

    # local: the trial runs in its worker process; elsewhere every seed of a rung at once.
    n_jobs = 1 if ctx.cfg.run.backend == "local" else max(1, len(jobs))
    recs, _ = execute(jobs, out, replace(ctx.cfg.run, jobs=n_jobs, progress=False),
                      on_record=check)
    return recs


def _objective(ctx: _Context, key: str, kind: str) -> Callable[[Any], float]:
    import optuna

    v = ctx.variants[key]
    metric = OBJECTIVE[key]
    k = KINDS[kind]
    policy = ctx.policies[v.task] if controller_spec(k.controller).needs_policy else None
    rungs = ctx.cfg.rungs_for(v.env.horizon)

    def objective(trial: optuna.Trial) -> float:
        p = suggest(trial, kind)
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        store = ctx.out / "episodes" / f"{key}__{kind}" / params_hash(p)
        committed = bool(trial.user_attrs.get("committed"))
        mean = math.nan
        try:
            for i, n in enumerate(rungs):
                seeds = sweep_seeds(n)
                jobs = [EpisodeJob(
                    experiment="sweep-optuna", variant=key, task=v.task, env=v.env,
                    controller=k.controller, seed=s, params=p, reacquire_after=None,
                    policy=policy, settings_version="sweep") for s in seeds]
                recs = _execute(ctx, jobs, store)
                xs = [math.nan if r[metric] is None else float(r[metric]) for r in recs]
                mean, half, _ = mean_ci(xs)
                trial.set_user_attr("seeds", seeds)
                trial.set_user_attr("values", xs)
                trial.set_user_attr("half", half)
                trial.set_user_attr("success", sum(bool(r["success"]) for r in recs) / n)
                trial.set_user_attr("off_table", sum(bool(r["off_table"]) for r in recs) / n)
                trial.set_user_attr("handoff_rate",
                                    sum(r["t_c"] is not None for r in recs) / n)
                if i + 1 < len(rungs):
                    trial.report(mean, step=n)
                    # The pruner records every trial's rung value; the committed setting
                    # runs on every seed regardless (the old choice's reference).
                    if trial.should_prune() and not committed:
                        raise optuna.TrialPruned
        except (_Stop, KeyboardInterrupt):
            trial.set_user_attr("interrupted", True)  # queued again by the worker loop
            raise
        return mean

    return objective


_COUNTED = ("COMPLETE", "PRUNED", "RUNNING")
_MAX_FAILURES = 5  # trials failing in a row (an error, not a stop) end a worker


def _n_done(trials: Sequence[Any]) -> int:
    """Trials that count toward the budget: finished, running, or failed on their own
    (not cut short by the sweep's stop, which queues them again)."""
    return sum(t.state.name in _COUNTED or (t.state.name == "FAIL"
                                              and not t.user_attrs.get("interrupted"))
               for t in trials)


def _requeue(study: Any, trial: Any) -> None:
    keep = {a: trial.user_attrs[a] for a in ("committed", "settings_version")
            if a in trial.user_attrs}
    study.enqueue_trial(dict(trial.params), user_attrs={**keep, "retry_of": trial.number})


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _recover_stale(storage: Any, names: Sequence[str]) -> int:
    """Trials left RUNNING by a process of this host that no longer exists (killed): mark
    them failed (interrupted) and queue their parameters again. Trials of other hosts are
    left alone (their workers may be alive)."""
    import optuna
    from optuna.trial import TrialState

    host, n = socket.gethostname(), 0
    for name in names:
        study = optuna.load_study(study_name=name, storage=storage)
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            pid = t.user_attrs.get("pid")
            if t.user_attrs.get("host") != host or not isinstance(pid, int) or _pid_alive(pid):
                continue
            storage.set_trial_user_attr(t._trial_id, "interrupted", True)
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            if t.params:
                _requeue(study, t)
            n += 1
    return n



def _worker_loop(ctx: _Context, studies: Sequence[tuple[str, str, str]],
                 on_trial: Callable[[], None] | None = None) -> str:
    """Run trials until every study has its budget or the sweep stops; returns why."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_journal(ctx.out)
    pruner_by_key = {}
    for _, key, _kind in studies:
        r0 = ctx.cfg.rungs_for(ctx.variants[key].env.horizon)[0]
        pruner_by_key[key] = optuna.pruners.SuccessiveHalvingPruner(
            min_resource=r0, reduction_factor=ctx.cfg.reduction_factor)
    full: set[str] = set()
    failures = 0
    while True:
        if _stopping(ctx):
            return "stopped"
        # The study furthest from its budget (ties: listed order).
        todo = []
        for i, (name, key, kind) in enumerate(studies):
            if name in full:
                continue
            trials = storage.get_all_trials(storage.get_study_id_from_name(name),
                                            deepcopy=False)
            budget = ctx.cfg.budget(key, kind)
            done = _n_done(trials)
            if done >= budget:
                full.add(name)
                continue
            todo.append((done / budget, i, name, key, kind, finished_trials(trials)))
        if not todo:
            return "done"
        _, _, name, key, kind, n_fin = min(todo)
        sampler = make_sampler(ctx.cfg, name, kind, n_fin, ctx.worker)
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler,
                                  pruner=pruner_by_key[key])
        try:
            # One trial per call: the loop re-picks the study and re-seeds the sampler.
            study.optimize(_objective(ctx, key, kind), n_trials=1, gc_after_trial=False)
        except (_Stop, KeyboardInterrupt) as err:
            last = study.get_trials(deepcopy=False)
            retried = {u.user_attrs.get("retry_of") for u in last}
            for t in last:
                if (t.user_attrs.get("interrupted") and t.user_attrs.get("pid") == os.getpid()
                        and t.number not in retried):
                    _requeue(study, t)
            if isinstance(err, KeyboardInterrupt):
                raise
            return "stopped"
        except Exception as err:  # the trial is FAIL in the journal (counted); go on
            print(f"esdrl sweep: a trial of {name} failed: {err!r}", file=sys.stderr)
            failures += 1
            if failures >= _MAX_FAILURES:
                raise RuntimeError(f"{failures} trials in a row failed, the last in {name}: "
                                   f"{err!r}") from err
            continue
        failures = 0
        if on_trial is not None:
            on_trial()


def _worker_main(ctx: _Context, studies: Sequence[tuple[str, str, str]]) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver sets ctx.stop on Ctrl-C
    import torch

    torch.set_num_threads(1)
    _worker_loop(ctx, studies)


def _countfinished_trials(storage: Any, studies: Sequence[tuple[str, str, str]]) -> int:
    return sum(finished_trials(storage.get_all_trials(storage.get_study_id_from_name(n),
                                                deepcopy=False)) for n, _, _ in studies)


def _run_workers(ctx: _Context, studies: Sequence[tuple[str, str, str]], total: int) -> None:
    from tqdm import tqdm

    storage = open_journal(ctx.out)
    bar = tqdm(total=total, unit="trial", desc="sweep", disable=not ctx.cfg.run.progress,
               initial=_countfinished_trials(storage, studies))

    def tick() -> None:
        if ctx.cfg.run.progress:
            bar.n = min(total, _countfinished_trials(storage, studies))
            bar.refresh()

    try:
        if ctx.cfg.run.jobs == 1:
            _worker_loop(ctx, studies, on_trial=tick)
            return
        mpc = mp.get_context("spawn")
        stop = mpc.Event()
        procs = [mpc.Process(target=_worker_main, daemon=False, args=(_Context(
            ctx.out, ctx.cfg, ctx.variants, ctx.policies, ctx.deadline, stop, i + 1), studies))
            for i in range(ctx.cfg.run.jobs)]
        for p in procs:
            p.start()
        try:
            while any(p.is_alive() for p in procs):
                for p in procs:
                    p.join(timeout=5.0 / len(procs))
                tick()
        except KeyboardInterrupt:
            stop.set()
            for p in procs:
                p.join()
            raise
        bad = [p.exitcode for p in procs if p.exitcode]
        if bad:
            raise RuntimeError(f"sweep worker(s) failed with exit codes {bad}; rerun the "
                               "same command to resume")
    finally:
        tick()
        bar.close()


def _check_results(results: Path) -> None:
    """Refuse a results prefix whose files esdrl's sweep did not write."""
    js = results.with_suffix(".json")
    if js.exists():
        try:
            ok = json.loads(js.read_text()).get("format") == FORMAT
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            ok = False
        if not ok:
            raise ValueError(f"--results {str(results)!r}: {js.name} exists and was not "
                             "written by esdrl sweep; choose another PREFIX")
        check_run_json(results)
        return
    others = [results.with_suffix(".csv"), *results.parent.glob(f"{results.name}_*.png")]
    have = [p.name for p in others if p.exists()]
    if have:
        raise ValueError(f"--results {str(results)!r}: {', '.join(have)} exist(s) without "
                         f"{js.name}, not written by esdrl sweep; choose another PREFIX")
    check_run_json(results)


def run_optuna_sweep(
    out: str | Path, cfg: OptunaSweepConfig, results: str | Path | None = None,
    *, export_only: bool = False,
) -> dict[str, Any]:
    """Run (or resume) the sweep in ``out``; write its results to ``results`` (default
    ``out/optuna_sweep``: .json, .csv, ``_<scenario>.png``); return the summary.

    ``export_only``: run nothing, only write the results from the journal."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    t0 = time.time()
    results = Path(results) if results is not None else Path(out) / "optuna_sweep"
    _check_results(results)  # before any work
    out = claim_output_dir(out, "sweep")
    variants = {v.settings_key: v for v in sweep_variants(cfg.keys, cfg.run.max_horizon)}
    policies = resolve_policies(sorted({v.task for v in variants.values()}), out,
                                policy_push=cfg.policy_push, policy_pnp=cfg.policy_pnp)
    storage = open_journal(out)
    studies = create_studies(storage, cfg)
    deadline = None if cfg.max_minutes is None else t0 + 60.0 * cfg.max_minutes
    ctx = _Context(out, cfg, variants, policies, deadline)
    baseline: dict[str, Any] = {}
    stopped = False
    if not export_only:
        _recover_stale(storage, [n for n, _, _ in studies])
        if cfg.baseline:
            baseline = _baseline(ctx)
        total = sum(cfg.budget(key, kind) for _, key, kind in studies)
        try:
            _run_workers(ctx, studies, total)
        except KeyboardInterrupt:  # finished trials are in the journal: export them, stop
            export(out, cfg, results, variants=variants, policies=policies,
                   baseline=baseline, run={"interrupted": True,
                                           "wall_s": round(time.time() - t0, 1)})
            raise
        stopped = _stopping(ctx)
    elif cfg.baseline:
        baseline = _baseline(ctx, compute=False)
    return export(out, cfg, results, variants=variants, policies=policies, baseline=baseline,
                  run={"stopped_by_budget": stopped, "export_only": export_only,
                       "jobs": cfg.run.jobs, "max_minutes": cfg.max_minutes,
                       "wall_s": round(time.time() - t0, 1)})


def _baseline(ctx: _Context, compute: bool = True) -> dict[str, Any]:
    """RL-only on each scenario's last-rung seeds (OUT/baseline/episodes.jsonl)."""
    jobs = [EpisodeJob(experiment="sweep-optuna", variant=key, task=v.task, env=v.env,
                       controller=BASELINE, seed=s, params=None, reacquire_after=None,
                       policy=ctx.policies[v.task], settings_version="sweep")
            for key, v in ctx.variants.items()
            for s in sweep_seeds(ctx.cfg.rungs_for(v.env.horizon)[-1])]
    if compute:
        # On the local backend whatever the sweep's (as the sweep always ran it).
        recs, _ = execute(jobs, ctx.out / "baseline",
                          replace(ctx.cfg.run, backend="local", address=None),
                          desc="rl baseline")
    else:
        have = read_store(ctx.out / "baseline")
        recs = [have[j.key()] for j in jobs if j.key() in have]
    out: dict[str, Any] = {}
    for key in ctx.variants:
        rs = [r for r in recs if r["variant"] == key]
        if not rs:
            continue
        metric = OBJECTIVE[key]
        m, h, n = mean_ci(math.nan if r[metric] is None else r[metric] for r in rs)
        out[key] = {"objective": metric, "mean": m, "half": h, "n": n,
                    "success": sum(bool(r["success"]) for r in rs) / len(rs)}
    return out


