"""Running ``esdrl sweep``: worker processes that run Optuna trials against the shared journal.

* **Value of a trial**: :func:`esdrl.experiments.sweep.spaces.objective_value` of its
  cells' mean paired differences to RL-only, over every cell of the study key's tuning
  families (:func:`~esdrl.experiments.sweep.spaces.sweep_cells`: a settings key's, or for
  an adaptation law a task key's, every tuning family of the task) on its sweep seeds; RL-only
  runs once per cell and seed (``OUT/baseline``) before any trial. Seeds come in rungs
  (default 3 then 10): after each rung but the last the value is reported and Optuna's
  SuccessiveHalvingPruner (reduction factor 3) stops the trial unless it is in the best
  third of the trials at that rung; survivors get the next rung's seeds.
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
from esdrl.experiments.specs import sweep_seeds
from esdrl.experiments.store import read_store
from esdrl.experiments.sweep.export import FORMAT, check_run_json, export
from esdrl.experiments.sweep.spaces import (
    KINDS,
    SPACES,
    TuningCell,
    objective_value,
    params_hash,
    suggest,
    sweep_cells,
)
from esdrl.experiments.sweep.study import (
    JOURNAL_FILE,
    OptunaSweepConfig,
    create_studies,
    finished_trials,
    make_sampler,
    open_journal,
)
from esdrl.storage.lifetime import die_with_parent
from esdrl.storage.outdir import note_append, note_dir, output_dir

__all__ = ["run_optuna_sweep"]


# -- running --------------------------------------------------------------------------------
class _Stop(Exception):
    """The sweep's time budget ran out, or the user interrupted it."""


@dataclass(frozen=True)
class _Context:
    out: Path
    cfg: OptunaSweepConfig
    cells: Mapping[str, Sequence[TuningCell]]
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


def _cell_jobs(ctx: _Context, key: str, controller: str, params: Any,
               seeds: Sequence[int]) -> list[EpisodeJob]:
    """One job per (cell of ``key``, seed); the variant is the cell's name."""
    spec = controller_spec(controller)
    return [EpisodeJob(
        experiment="sweep-optuna", variant=c.name, task=c.task, env=c.env,
        controller=controller, seed=s, params=params, reacquire_after=None,
        policy=ctx.policies[c.task] if spec.needs_policy else None, settings_version="sweep")
        for c in ctx.cells[key] for s in seeds]


def _metric(r: Mapping[str, Any], metric: str) -> float:
    v = r.get(metric)
    return math.nan if v is None else float(v)


def _objective(ctx: _Context, key: str, kind: str,
               rl: Mapping[tuple[str, int], float]) -> Callable[[Any], float]:
    import optuna

    k = KINDS[kind]
    metric = {c.name: c.metric for c in ctx.cells[key]}
    rungs = ctx.cfg.rungs

    def objective(trial: optuna.Trial) -> float:
        p = suggest(trial, kind)
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", os.getpid())
        store = ctx.out / "episodes" / f"{key}__{kind}" / params_hash(p)
        committed = bool(trial.user_attrs.get("committed"))
        value = math.nan
        try:
            for i, n in enumerate(rungs):
                seeds = sweep_seeds(n)
                recs = _execute(ctx, _cell_jobs(ctx, key, k.controller, p, seeds), store)
                # Paired with RL-only on the same cell and seed: what the kind adds.
                pairs = [[r["variant"], r["seed"],
                          _metric(r, metric[r["variant"]]) - rl[(r["variant"], r["seed"])]]
                         for r in recs]
                deltas = {c: sum(d for cc, _, d in pairs if cc == c) / n for c in metric}
                value = objective_value(list(deltas.values()))
                trial.set_user_attr("seeds", seeds)
                trial.set_user_attr("pairs", pairs)
                trial.set_user_attr("deltas", deltas)
                trial.set_user_attr("worse_cells", sum(d > 0 for d in deltas.values()))
                trial.set_user_attr("success", sum(bool(r["success"]) for r in recs) / len(recs))
                trial.set_user_attr("off_table",
                                    sum(bool(r["off_table"]) for r in recs) / len(recs))
                trial.set_user_attr("handoff_rate",
                                    sum(r["t_c"] is not None for r in recs) / len(recs))
                if i + 1 < len(rungs):
                    trial.report(value, step=n)
                    # The pruner records every trial's rung value; the committed setting
                    # runs on every seed regardless (the old choice's reference).
                    if trial.should_prune() and not committed:
                        raise optuna.TrialPruned
        except (_Stop, KeyboardInterrupt):
            trial.set_user_attr("interrupted", True)  # queued again by the worker loop
            raise
        return value

    return objective


_COUNTED = ("COMPLETE", "PRUNED", "RUNNING")
_MAX_FAILURES = 5  # trials failing in a row (an error, not a stop) end a worker


def _n_done(trials: Sequence[Any]) -> int:
    """Trials that count toward the budget: finished, running, or failed on their own
    (not cut short by the sweep's stop, which queues them again)."""
    return sum(t.state.name in _COUNTED or (t.state.name == "FAIL"
                                              and not t.user_attrs.get("interrupted"))
               for t in trials)


def _cut(t: Any) -> bool:
    """A trial cut short (a kill, ``--max-minutes``, Ctrl-C): it does not count, and its
    parameters run again as a new trial (:func:`_requeue_cut`)."""
    return bool(t.state.name == "FAIL" and t.user_attrs.get("interrupted"))


def _own_params(t: Any, kind: str) -> dict[str, Any] | None:
    """A cut trial's parameters in full, or None when it was cut while they were being
    drawn (then the sampler, seeded by the trial's number and given the same history, draws
    the same ones again)."""
    fixed = t.system_attrs.get("fixed_params")
    if isinstance(fixed, dict) and set(SPACES[kind]) <= set(fixed):
        return dict(fixed)
    return dict(t.params) if set(SPACES[kind]) <= set(t.params) else None


def _requeue_cut(study: Any, kind: str, *, pid: int | None = None) -> int:
    """Queue every cut trial (of process ``pid``, or any) not yet queued again, with its own
    parameters and marks; returns how many. Idempotent: a kill while queueing loses nothing."""
    trials = study.get_trials(deepcopy=False)
    retried = {t.user_attrs.get("retry_of") for t in trials}
    n = 0
    for t in trials:
        if not _cut(t) or t.number in retried or (pid is not None
                                                   and t.user_attrs.get("pid") != pid):
            continue
        params = _own_params(t, kind)
        if params is None:
            continue
        keep = {a: t.user_attrs[a] for a in ("committed", "settings_version")
                if a in t.user_attrs}
        study.enqueue_trial(params, user_attrs={**keep, "retry_of": t.number})
        n += 1
    return n


def _recover_stale(storage: Any, studies: Sequence[tuple[str, str, str]]) -> int:
    """Trials a killed run left RUNNING: cut (failed, interrupted) and queued again with
    their own parameters. Every RUNNING trial is stale here: this process holds the
    folder's lock, so no other sweep is running trials in it."""
    import optuna
    from optuna.trial import TrialState

    n = 0
    for name, _, kind in studies:
        study = optuna.load_study(study_name=name, storage=storage)
        for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            storage.set_trial_user_attr(t._trial_id, "interrupted", True)
            storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
            n += 1
        _requeue_cut(study, kind)
    return n


class _CountedTrials:
    """A study as a pruner should see it: without the trials that were cut short. A cut
    trial runs again with its parameters, so its rung values would otherwise count twice,
    and a run killed N times would prune differently from one never killed."""

    def __init__(self, study: Any) -> None:
        self._study = study

    def get_trials(self, deepcopy: bool = True, states: Any = None) -> list[Any]:
        return [t for t in self._study.get_trials(deepcopy=deepcopy, states=states)
                if not _cut(t)]

    def __getattr__(self, name: str) -> Any:
        return getattr(self._study, name)


def _pruner(inner: Any) -> Any:
    """Optuna's pruner ``inner``, deciding over the trials that count (:class:`_CountedTrials`)."""
    import optuna

    class CountedPruner(optuna.pruners.BasePruner):
        def prune(self, study: Any, trial: Any) -> bool:
            return bool(inner.prune(_CountedTrials(study), trial))

    return CountedPruner()


def _worker_loop(ctx: _Context, studies: Sequence[tuple[str, str, str]],
                 on_trial: Callable[[], None] | None = None) -> str:
    """Run trials until every study has its budget or the sweep stops; returns why."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = open_journal(ctx.out)
    pruner = _pruner(optuna.pruners.SuccessiveHalvingPruner(
        min_resource=ctx.cfg.rungs[0], reduction_factor=ctx.cfg.reduction_factor))
    rl = _baseline_values(ctx)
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
                                  pruner=pruner)
        try:
            # One trial per call: the loop re-picks the study and re-seeds the sampler.
            study.optimize(_objective(ctx, key, kind, rl), n_trials=1, gc_after_trial=False)
        except (_Stop, KeyboardInterrupt) as err:
            _requeue_cut(study, kind, pid=os.getpid())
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


def _worker_main(ctx: _Context, studies: Sequence[tuple[str, str, str]], driver: int) -> None:
    import signal

    die_with_parent(driver)  # a killed driver leaves no worker running trials
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver sets ctx.stop on Ctrl-C
    # Torch's thread count: the trials' episodes run through esdrl.experiments.jobs.run_job,
    # whose init_worker sets it (without importing torch, which the episodes do not use).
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
            ctx.out, ctx.cfg, ctx.cells, ctx.policies, ctx.deadline, stop, i + 1), studies,
            os.getpid())) for i in range(ctx.cfg.run.jobs)]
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
    with output_dir(out, "sweep") as d:  # one sweep per folder at a time
        # Listed before any worker process writes there: the journal Optuna appends to and
        # the trials' episode stores.
        # Each is created as soon as it is listed: the marker drops entries of what is gone.
        note_append(d / JOURNAL_FILE)
        (d / JOURNAL_FILE).touch()
        note_dir(d / "episodes")
        (d / "episodes").mkdir(exist_ok=True)
        return _run(d, cfg, results, t0, export_only=export_only)


def _run(out: Path, cfg: OptunaSweepConfig, results: Path, t0: float, *,
         export_only: bool) -> dict[str, Any]:
    cells = sweep_cells(cfg.study_keys(), cfg.max_horizon, cfg.families)
    policies = resolve_policies(sorted({c.task for cs in cells.values() for c in cs}), out,
                                policy_push=cfg.policy_push, policy_pnp=cfg.policy_pnp)
    storage = open_journal(out)
    studies = create_studies(storage, cfg)
    deadline = None if cfg.max_minutes is None else t0 + 60.0 * cfg.max_minutes
    ctx = _Context(out, cfg, cells, policies, deadline)
    stopped = False
    if not export_only:
        _recover_stale(storage, studies)
        baseline = _baseline(ctx)
        total = sum(cfg.budget(key, kind) for _, key, kind in studies)
        try:
            _run_workers(ctx, studies, total)
        except KeyboardInterrupt:  # finished trials are in the journal: export them, stop
            export(out, cfg, results, cells=cells, policies=policies,
                   baseline=baseline, run={"interrupted": True,
                                           "wall_s": round(time.time() - t0, 1)})
            raise
        stopped = _stopping(ctx)
    else:
        baseline = _baseline(ctx, compute=False)
    return export(out, cfg, results, cells=cells, policies=policies, baseline=baseline,
                  run={"stopped_by_budget": stopped, "export_only": export_only,
                       "jobs": cfg.run.jobs, "max_minutes": cfg.max_minutes,
                       "wall_s": round(time.time() - t0, 1)})


def _baseline_jobs(ctx: _Context) -> list[EpisodeJob]:
    seeds = sweep_seeds(ctx.cfg.rungs[-1])
    # A task key's cells are its settings keys' too: each episode once.
    jobs = {j.key(): j for key in ctx.cells for j in _cell_jobs(ctx, key, BASELINE, None, seeds)}
    return list(jobs.values())


def _baseline(ctx: _Context, compute: bool = True) -> dict[str, Any]:
    """RL-only on every cell and sweep seed (``OUT/baseline``): what every trial is paired
    with. Returns its summary per settings key and cell."""
    jobs = _baseline_jobs(ctx)
    if compute:
        # On the local backend whatever the sweep's (as the sweep always ran it).
        recs, _ = execute(jobs, ctx.out / "baseline",
                          replace(ctx.cfg.run, backend="local", address=None),
                          desc="rl baseline")
    else:
        have = read_store(ctx.out / "baseline")
        recs = [have[j.key()] for j in jobs if j.key() in have]
    out: dict[str, Any] = {}
    for key, cells in ctx.cells.items():
        per: dict[str, Any] = {}
        for c in cells:
            rs = [r for r in recs if r["variant"] == c.name and r["task"] == c.task]
            if not rs:
                continue
            m, h, n = mean_ci(_metric(r, c.metric) for r in rs)
            per[c.name] = {"metric": c.metric, "mean": m, "half": h, "n": n,
                           "success": sum(bool(r["success"]) for r in rs) / len(rs)}
        if per:
            out[key] = per
    return out


def _baseline_values(ctx: _Context) -> dict[tuple[str, int], float]:
    """RL-only's metric per (cell, seed), read from ``OUT/baseline`` (run first)."""
    have = read_store(ctx.out / "baseline")
    metric = {c.name: c.metric for cs in ctx.cells.values() for c in cs}
    out = {}
    for j in _baseline_jobs(ctx):
        r = have.get(j.key())
        if r is None:
            raise RuntimeError(f"sweep: RL-only's episode {j.key()!r} is missing from "
                               f"{ctx.out / 'baseline'}; rerun the sweep")
        out[(j.variant, j.seed)] = _metric(r, metric[j.variant])
    return out
