"""``esdrl sweep``: the ES settings of every controller, chosen by Optuna on sweep seeds.

One Optuna study per (scenario, kind), where the scenarios are
:data:`esdrl.experiments.settings.SETTINGS_KEYS` and the kinds are :data:`KINDS`: ES-DRL
under each reading of eq. es_update (``direct``, the default, and ``increment``, the
alternative reading), ES-only (``es``, direct reading) and the policy-in-the-loop variants
``es-goal`` and ``es-residual``.

* **Sampler**: TPE (independent, seeded per trial from ``seed``, the study's name and the
  number of finished trials, so one worker with a fixed seed repeats its suggestions), or
  ``grid``: Optuna's GridSampler over the documented old grids (:data:`OLD_GRIDS`, the ones
  of :mod:`esdrl.experiments.sweep` and :mod:`esdrl.experiments.variant_sweep`).
* **Search spaces** (:data:`SPACES`) cover and extend the old grids: alpha, k and the bound
  on log scales, dt one of five values (2.5 to 40 samples per period of the fastest
  dither), the start t0 or t_c. Legal limits are kept: the direct reading needs
  dt*sqrt(alpha*max(omega)) <= 1 (alpha's upper end shrinks with dt), Delta <= 1,
  dt*max(omega) < pi.
* **Value of a trial**: the mean objective over its sweep seeds (final d2 for fixed goals,
  mean d2 over the episode for moving goals: :data:`esdrl.experiments.sweep.OBJECTIVE`).
  Seeds come in rungs (default 3 then 10, x2 for the 50-step scenarios): after each rung
  but the last the mean is reported and Optuna's SuccessiveHalvingPruner (reduction factor
  3) stops the trial unless it is in the best third of the trials at that rung; survivors
  get the next rung's seeds. The choice of a study is its best trial among those evaluated
  on the most seeds.
* **Storage**: one Optuna JournalStorage file, ``OUT/optuna.journal``. Rerunning the same
  command resumes: finished trials are kept, a trial cut short (``--max-minutes``, Ctrl-C,
  a killed process on this host) is queued again with the same parameters and its finished
  episodes (``OUT/episodes/<study>/<params>/episodes.jsonl``) are reused.
* **Workers**: ``jobs`` worker processes each run trials against the shared journal (a
  study's trials spread over all workers; each worker picks the study furthest from its
  trial budget). Several machines can share a sweep by running the same command on the
  same ``--out`` on a shared file system (the journal file is locked per write). A trial's
  episodes go through :func:`esdrl.experiments.runner.execute`, so its backend (``local``
  or, where the runner has one, ``ray`` with ``address``) runs them.

The results (:func:`export`) are one JSON file with every trial (params, state, value,
seeds, per-seed objectives, 95% t-interval), a CSV with one row per trial and one figure
per scenario of the objective against each parameter, written to ``results`` (default
``OUT/optuna_sweep``). A results file that esdrl did not write is never overwritten.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import multiprocessing as mp
import os
import socket
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from esdrl.control import OffsetESParams, controller_spec
from esdrl.control.es_action import ESParams
from esdrl.experiments.metrics import mean_ci
from esdrl.experiments.reproduce import ReproduceConfig, portable_path, resolve_policies
from esdrl.experiments.runner import EpisodeJob, PolicyRef, execute
from esdrl.experiments.specs import Variant, sweep_seeds
from esdrl.experiments.sweep import GRID, OBJECTIVE, TRACK3D_SWEEP_HORIZON, sweep_variants
from esdrl.experiments.variant_sweep import VARIANT_GRID, seed_multiplier
from esdrl.outdir import claim_output_dir

if TYPE_CHECKING:
    import optuna

__all__ = [
    "DEFAULT_TRIALS",
    "DTS",
    "FORMAT",
    "JOURNAL_FILE",
    "KINDS",
    "OLD_GRIDS",
    "SPACES",
    "OptunaSweepConfig",
    "choose",
    "committed_params",
    "export",
    "grid_size",
    "parse_trials",
    "read_results",
    "run_optuna_sweep",
    "study_name",
]

FORMAT = "esdrl-optuna-sweep/1"
JOURNAL_FILE = "optuna.journal"
_REF_DT = 2.0 * math.pi / (10.0 * 1.75)  # 10 samples per period of the fastest dither
_OMEGA_MAX = 1.75
#: dt values: 40, 20, 10, 5 and 2.5 samples per period of the fastest dither (omega 1.75);
#: the largest keeps dt*max(omega) = 2.51 < pi (BoundedES's limit).
DTS: tuple[float, ...] = (_REF_DT / 4, _REF_DT / 2, _REF_DT, 2 * _REF_DT, 4 * _REF_DT)


@dataclass(frozen=True)
class Kind:
    """A study's controller: the registry name, the reading (ESParams kinds) and the key of
    its entry in a scenario's ES settings."""

    controller: str
    reading: str | None
    settings_kind: str


#: kind -> controller. ``direct`` and ``increment`` are ES-DRL under the two readings of
#: eq. es_update; ``es`` is ES-only (direct reading, as the old sweep chose).
KINDS: Mapping[str, Kind] = {
    "direct": Kind("es-drl", "direct", "es-drl"),
    "increment": Kind("es-drl", "increment", "es-drl"),
    "es": Kind("es", "direct", "es"),
    "es-goal": Kind("es-goal", None, "es-goal"),
    "es-residual": Kind("es-residual", None, "es-residual"),
}

#: kind -> param -> ("log", lo, hi) | ("choice", values). Each range contains the old grid
#: (:data:`OLD_GRIDS`) and extends it, most where the old choice sat on an edge.
SPACES: Mapping[str, Mapping[str, tuple[Any, ...]]] = {
    # direct: alpha sets the dither of the gripper position (old grid 0.1-3).
    "direct": {"alpha": ("log", 0.03, 10.0), "k": ("log", 1.0, 1000.0), "dt": ("choice", DTS)},
    # increment: alpha sets the dither of the action, sqrt(alpha/omega) action units
    # (old grid 0.003-0.1, every choice on the top edge).
    "increment": {"alpha": ("log", 1e-3, 1.0), "k": ("log", 1.0, 1000.0),
                  "dt": ("choice", DTS)},
    # ES-only (old grid alpha 0.1-3, dt 10 samples per period; alpha = 3 chosen 4 times).
    "es": {"alpha": ("log", 0.03, 30.0), "k": ("log", 1.0, 1000.0), "dt": ("choice", DTS)},
    # es-goal: goal dither sqrt(alpha/omega) (old grid 1e-4-1e-3: 0.8-3.2 cm), rho in m.
    "es-goal": {"alpha": ("log", 3e-5, 3e-3), "k": ("log", 1.0, 1000.0), "dt": ("choice", DTS),
                "bound": ("log", 0.005, 0.15), "start": ("choice", ("t0", "t_c"))},
    # es-residual: Delta in action units, legal up to 1 (the residual may then override the
    # whole Cartesian command).
    "es-residual": {"alpha": ("log", 3e-4, 0.1), "k": ("log", 1.0, 1000.0),
                    "dt": ("choice", DTS), "bound": ("log", 0.015, 1.0),
                    "start": ("choice", ("t0", "t_c"))},
}

#: The documented old grids (``--sampler grid``): ES-DRL per reading from
#: :data:`esdrl.experiments.sweep.GRID`, ES-only with the direct alphas and ks at one dt,
#: es-goal and es-residual from :data:`esdrl.experiments.variant_sweep.VARIANT_GRID`.
OLD_GRIDS: Mapping[str, Mapping[str, tuple[Any, ...]]] = {
    "direct": dict(zip(("alpha", "k", "dt"), GRID["direct"], strict=True)),
    "increment": dict(zip(("alpha", "k", "dt"), GRID["increment"], strict=True)),
    "es": {"alpha": GRID["direct"][0], "k": GRID["direct"][1], "dt": (_REF_DT,)},
    "es-goal": {a: tuple(v) for a, v in VARIANT_GRID["es-goal"].items()},
    "es-residual": {a: tuple(v) for a, v in VARIANT_GRID["es-residual"].items()},
}

#: Trials per study by scenario (every kind), sized for about 20 min on 2 cores with the
#: default rungs (a trial runs ~6.5 episodes on average, 13 on the 50-step scenarios): a
#: 50-step trial costs ~0.8 CPU-s, an E1 / E2 trial ~3 s, an E3 trial (1000 steps) ~5.5 s.
DEFAULT_TRIALS: Mapping[str, int] = {
    "push": 80, "pick-and-place": 80, "push-friction-patches": 30,
    "push-friction-patches-circle": 30, "pick-and-place-track3d": 24,
}
DEFAULT_RUNGS = (3, 10)


def study_name(key: str, kind: str) -> str:
    return f"{key}/{kind}"


def grid_size(kind: str) -> int:
    return math.prod(len(v) for v in OLD_GRIDS[kind].values())


def parse_trials(spec: str) -> dict[str, int]:
    """``"40"`` (every scenario) or ``"push=100,pick-and-place-track3d=20"`` (the rest keep
    :data:`DEFAULT_TRIALS`), or both, comma-separated."""
    out = dict(DEFAULT_TRIALS)
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if not items:
        raise ValueError(f"--trials {spec!r}: expected N or KEY=N,...")
    for item in items:
        key, sep, raw = item.rpartition("=")
        try:
            n = int(raw)
        except ValueError:
            raise ValueError(f"--trials {spec!r}: {raw!r} is not an integer") from None
        if n < 1:
            raise ValueError(f"--trials {spec!r}: {n} must be >= 1")
        if not sep:
            out = dict.fromkeys(out, n)
        elif key not in OBJECTIVE:
            raise ValueError(f"--trials {spec!r}: unknown scenario {key!r}; known: "
                             f"{','.join(OBJECTIVE)}")
        else:
            out[key] = n
    return out


@dataclass(frozen=True)
class OptunaSweepConfig:
    """What ``esdrl sweep`` runs (validated at construction)."""

    keys: tuple[str, ...] = tuple(OBJECTIVE)
    kinds: tuple[str, ...] = tuple(KINDS)
    sampler: str = "tpe"
    """``"tpe"`` or ``"grid"`` (the documented old grid, every point)."""
    seed: int = 0
    """Seed of the samplers (not of the episodes: those use the sweep seeds)."""
    trials: Mapping[str, int] = field(default_factory=lambda: dict(DEFAULT_TRIALS))
    """Trial budget per study, by scenario (TPE; the grid sampler runs its grid)."""
    rungs: tuple[int, ...] = DEFAULT_RUNGS
    """Cumulative seeds per rung, x :func:`seed_multiplier` for short horizons."""
    reduction_factor: int = 3
    n_startup_trials: int = 10
    """TPE's random trials before it models the objective."""
    jobs: int = 1
    """Worker processes running trials against the shared journal."""
    max_minutes: float | None = None
    """Stop cleanly after this much wall-clock (the sweep resumes from the journal)."""
    backend: str = "local"
    address: str | None = None
    policy_push: str | None = None
    policy_pnp: str | None = None
    progress: bool = True
    max_horizon: int | None = None
    baseline: bool = True
    """Also run RL-only on each scenario's last-rung seeds (a reference, not a choice)."""
    start_from_committed: bool = True
    """TPE: the committed setting (:data:`esdrl.experiments.settings.ES_SETTINGS`, the other
    reading's from ``ALT_READING_SETTINGS``) is each new study's first trial, so the new
    choice and the old one are compared on the same seeds (``vs_committed`` in the results;
    the first trial is never pruned)."""

    def __post_init__(self) -> None:
        bad = [k for k in self.keys if k not in OBJECTIVE]
        if bad or not self.keys:
            raise ValueError(f"scenarios {list(bad) or '(none)'} unknown; known: "
                             f"{','.join(OBJECTIVE)}")
        bad = [k for k in self.kinds if k not in KINDS]
        if bad or not self.kinds:
            raise ValueError(f"kinds {list(bad) or '(none)'} unknown; known: {','.join(KINDS)}")
        if self.sampler not in ("tpe", "grid"):
            raise ValueError(f"sampler must be 'tpe' or 'grid', got {self.sampler!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        for key, n in self.trials.items():
            if key not in OBJECTIVE or not isinstance(n, int) or n < 1:
                raise ValueError(f"trials[{key!r}] = {n!r}: need a known scenario and N >= 1")
        if self.reduction_factor < 2:
            raise ValueError(f"reduction_factor must be >= 2, got {self.reduction_factor!r}")
        r = self.rungs
        if not r or any(b <= a for a, b in itertools.pairwise(r)) or r[0] < 1:
            raise ValueError(f"rungs must be increasing seed counts >= 1, got {r!r}")
        for i, n in enumerate(r):  # SuccessiveHalvingPruner decides rung i at r0 * eta^i
            if n < r[0] * self.reduction_factor ** i:
                raise ValueError(
                    f"rungs {r!r}: rung {i} has {n} seeds, fewer than rungs[0] * "
                    f"reduction_factor^{i} = {r[0] * self.reduction_factor ** i}")
        if self.n_startup_trials < 0:
            raise ValueError(f"n_startup_trials must be >= 0, got {self.n_startup_trials!r}")
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs!r}")
        m = self.max_minutes
        if m is not None and not (math.isfinite(m) and m > 0):
            raise ValueError(f"max_minutes must be a finite number > 0, got {m!r}")
        from esdrl.experiments.runner import check_backend

        check_backend(self.backend, self.address)

    def budget(self, key: str, kind: str) -> int:
        if self.sampler == "grid":
            return grid_size(kind)
        return self.trials.get(key, DEFAULT_TRIALS[key])

    def rungs_for(self, horizon: int) -> tuple[int, ...]:
        m = seed_multiplier(horizon)
        return tuple(n * m for n in self.rungs)


# -- search space ---------------------------------------------------------------------------
def _alpha_max_direct(dt: float) -> float:
    """Largest alpha of the direct reading at ``dt``: dt*sqrt(alpha*max(omega)) <= 1."""
    return 0.999 / (dt * dt * _OMEGA_MAX)


def suggest(trial: optuna.Trial, kind: str) -> ESParams | OffsetESParams:
    """The trial's ES parameters for ``kind`` (:data:`SPACES`)."""
    space = SPACES[kind]
    vals: dict[str, Any] = {}
    for name in ("dt", "start", "alpha", "k", "bound"):  # dt before alpha: alpha's range
        if name not in space:
            continue
        spec = space[name]
        if spec[0] == "choice":
            vals[name] = trial.suggest_categorical(name, spec[1])
            continue
        lo, hi = spec[1], spec[2]
        if name == "alpha" and KINDS[kind].reading == "direct":
            hi = min(hi, _alpha_max_direct(vals["dt"]))
        vals[name] = trial.suggest_float(name, lo, hi, log=True)
    reading = KINDS[kind].reading
    if reading is not None:
        return ESParams.from_dict({"alpha": vals["alpha"], "k": vals["k"], "dt": vals["dt"],
                                   "reading": reading})
    return OffsetESParams(alpha=vals["alpha"], k=vals["k"], dt=vals["dt"],
                          bound=vals["bound"], start=vals["start"])


def _params_hash(p: ESParams | OffsetESParams) -> str:
    blob = json.dumps(p.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _make_sampler(cfg: OptunaSweepConfig, name: str, kind: str, n_done: int,
                  worker: int = 0) -> Any:
    """TPE seeded by (seed, study, finished trials): the same history gives the same
    suggestion, also after a resume. The grid sampler's seed only orders its grid."""
    import numpy as np
    import optuna

    # With several workers, the worker's index too: two workers asking at the same moment
    # must not get the same suggestion (and share an episode folder).
    seed = int(np.random.SeedSequence(
        [cfg.seed, zlib.crc32(name.encode()), n_done, *([worker] if worker else [])]
    ).generate_state(1)[0])
    if cfg.sampler == "grid":  # one seed for all: it fixes the grid's shuffled order
        return optuna.samplers.GridSampler(
            {a: list(v) for a, v in OLD_GRIDS[kind].items()}, seed=cfg.seed)
    return optuna.samplers.TPESampler(
        seed=seed, n_startup_trials=cfg.n_startup_trials, multivariate=False,
        constant_liar=cfg.jobs > 1)


def _storage(out: Path) -> Any:
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return JournalStorage(JournalFileBackend(str(out / JOURNAL_FILE)))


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

    kw: dict[str, Any] = {}
    n_jobs = 1  # local: the trial runs in its worker process
    if ctx.cfg.backend != "local":
        kw = {"backend": ctx.cfg.backend, "address": ctx.cfg.address}
        n_jobs = max(1, len(jobs))  # every seed of a rung at once
    recs, _ = execute(jobs, out, n_jobs=n_jobs, progress=False, on_record=check, **kw)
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
        store = ctx.out / "episodes" / f"{key}__{kind}" / _params_hash(p)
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


def _finished(trials: Sequence[Any]) -> int:
    return sum(t.state.name in ("COMPLETE", "PRUNED") or (
        t.state.name == "FAIL" and not t.user_attrs.get("interrupted")) for t in trials)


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


def committed_params(key: str, kind: str) -> dict[str, Any]:
    """The committed setting of ``kind`` in scenario ``key``, as the study's params."""
    from esdrl.experiments.settings import ALT_READING_SETTINGS, ES_SETTINGS

    k = KINDS[kind]
    d = ES_SETTINGS[key][k.settings_kind]
    if k.reading is not None and d.get("reading") != k.reading:
        d = ALT_READING_SETTINGS[key]
    if k.reading is not None and d.get("reading") != k.reading:
        raise ValueError(f"no committed {k.reading!r} setting for {key!r}")
    return {p: d[p] for p in SPACES[kind]}


def _create_studies(storage: Any, cfg: OptunaSweepConfig) -> list[tuple[str, str, str]]:
    import optuna

    from esdrl.experiments.settings import ES_SETTINGS_VERSION

    out = []
    for key in cfg.keys:
        for kind in cfg.kinds:
            name = study_name(key, kind)
            study = optuna.create_study(study_name=name, storage=storage, direction="minimize",
                                        load_if_exists=True)
            attrs = {"scenario": key, "kind": kind, "sampler": cfg.sampler,
                     "objective": OBJECTIVE[key]}
            have = study.user_attrs
            for a, val in attrs.items():
                if a in have and have[a] != val:
                    raise ValueError(
                        f"study {name!r} in the journal was made with {a}={have[a]!r}, not "
                        f"{val!r}; use another --out")
                study.set_user_attr(a, val)
            if (cfg.sampler == "tpe" and cfg.start_from_committed
                    and not study.get_trials(deepcopy=False)):
                study.enqueue_trial(committed_params(key, kind), user_attrs={
                    "committed": True, "settings_version": ES_SETTINGS_VERSION})
            out.append((name, key, kind))
    return out


def _worker_loop(ctx: _Context, studies: Sequence[tuple[str, str, str]],
                 on_trial: Callable[[], None] | None = None) -> str:
    """Run trials until every study has its budget or the sweep stops; returns why."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = _storage(ctx.out)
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
            todo.append((done / budget, i, name, key, kind, _finished(trials)))
        if not todo:
            return "done"
        _, _, name, key, kind, n_fin = min(todo)
        sampler = _make_sampler(ctx.cfg, name, kind, n_fin, ctx.worker)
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


def _count_finished(storage: Any, studies: Sequence[tuple[str, str, str]]) -> int:
    return sum(_finished(storage.get_all_trials(storage.get_study_id_from_name(n),
                                                deepcopy=False)) for n, _, _ in studies)


def _run_workers(ctx: _Context, studies: Sequence[tuple[str, str, str]], total: int) -> None:
    from tqdm import tqdm

    storage = _storage(ctx.out)
    bar = tqdm(total=total, unit="trial", desc="sweep", disable=not ctx.cfg.progress,
               initial=_count_finished(storage, studies))

    def tick() -> None:
        if ctx.cfg.progress:
            bar.n = min(total, _count_finished(storage, studies))
            bar.refresh()

    try:
        if ctx.cfg.jobs == 1:
            _worker_loop(ctx, studies, on_trial=tick)
            return
        mpc = mp.get_context("spawn")
        stop = mpc.Event()
        procs = [mpc.Process(target=_worker_main, daemon=False, args=(_Context(
            ctx.out, ctx.cfg, ctx.variants, ctx.policies, ctx.deadline, stop, i + 1), studies))
            for i in range(ctx.cfg.jobs)]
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
        return
    others = [results.with_suffix(".csv"), *results.parent.glob(f"{results.name}_*.png")]
    have = [p.name for p in others if p.exists()]
    if have:
        raise ValueError(f"--results {str(results)!r}: {', '.join(have)} exist(s) without "
                         f"{js.name}, not written by esdrl sweep; choose another PREFIX")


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
    variants = {v.settings_key: v for v in sweep_variants(cfg.keys, cfg.max_horizon)}
    policies = resolve_policies(sorted({v.task for v in variants.values()}),
                                ReproduceConfig(policy_push=cfg.policy_push,
                                                policy_pnp=cfg.policy_pnp), out)
    storage = _storage(out)
    studies = _create_studies(storage, cfg)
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
                       "jobs": cfg.jobs, "max_minutes": cfg.max_minutes,
                       "wall_s": round(time.time() - t0, 1)})


def _baseline(ctx: _Context, compute: bool = True) -> dict[str, Any]:
    """RL-only on each scenario's last-rung seeds (OUT/baseline/episodes.jsonl)."""
    from esdrl.experiments.runner import EPISODES_FILE, read_jsonl

    jobs = [EpisodeJob(experiment="sweep-optuna", variant=key, task=v.task, env=v.env,
                       controller="rl", seed=s, params=None, reacquire_after=None,
                       policy=ctx.policies[v.task], settings_version="sweep")
            for key, v in ctx.variants.items()
            for s in sweep_seeds(ctx.cfg.rungs_for(v.env.horizon)[-1])]
    if compute:
        recs, _ = execute(jobs, ctx.out / "baseline", n_jobs=ctx.cfg.jobs,
                          progress=ctx.cfg.progress, desc="rl baseline")
    else:
        have = {r["key"]: r for r in read_jsonl(ctx.out / "baseline" / EPISODES_FILE)}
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


# -- results --------------------------------------------------------------------------------
_PARAMS = ("alpha", "k", "dt", "bound", "start")


def _trial_row(key: str, kind: str, t: Any) -> dict[str, Any]:
    ua = t.user_attrs
    values = ua.get("values") or []
    return {
        "scenario": key, "kind": kind, "controller": KINDS[kind].controller,
        "reading": KINDS[kind].reading or "-", "number": t.number, "state": t.state.name,
        **{p: t.params.get(p) for p in _PARAMS},
        "objective": OBJECTIVE[key],
        "value": _none_if_nan(t.value if t.value is not None else (
            t.intermediate_values[t.last_step] if t.last_step is not None else None)),
        "mean": _none_if_nan(mean_ci(values)[0]) if values else None,
        "half": _none_if_nan(ua.get("half")), "n": len(values),
        "success": ua.get("success"), "off_table": ua.get("off_table"),
        "handoff_rate": ua.get("handoff_rate"),
        "seeds": ua.get("seeds") or [], "values": [_none_if_nan(x) for x in values],
        "retry_of": ua.get("retry_of"),
        "interrupted": bool(ua.get("interrupted", False)),
        "committed": ua.get("settings_version") if ua.get("committed") else None,
    }


def _none_if_nan(x: Any) -> Any:
    return x if x is None or (isinstance(x, int | float) and math.isfinite(x)) else None


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def _params_of(kind: str, row: Mapping[str, Any]) -> dict[str, Any]:
    k = KINDS[kind]
    if k.reading is not None:
        return {"alpha": row["alpha"], "k": row["k"], "dt": row["dt"], "reading": k.reading}
    return {p: row[p] for p in _PARAMS}


def choose(rows: Sequence[Mapping[str, Any]], keys: Sequence[str],
           kinds: Sequence[str]) -> dict[str, Any]:
    """The choice per study (best mean among the complete trials with the most seeds), the
    default ES-DRL reading (the one whose choice wins on more scenarios; ties: the lower
    sum of means), the settings table and the other reading's choices."""
    chosen: dict[str, dict[str, Mapping[str, Any]]] = {}
    for key in keys:
        for kind in kinds:
            cand = [r for r in rows if r["scenario"] == key and r["kind"] == kind
                    and r["state"] == "COMPLETE" and _finite(r["mean"])]
            if not cand:
                continue
            top = max(r["n"] for r in cand)
            chosen.setdefault(key, {})[kind] = min(
                (r for r in cand if r["n"] == top), key=lambda r: (r["mean"], r["number"]))
    readings = [k for k in ("direct", "increment") if k in kinds]
    wins = dict.fromkeys(readings, 0)
    total = dict.fromkeys(readings, 0.0)
    for key in keys:
        b = {rd: chosen.get(key, {}).get(rd) for rd in readings}
        if readings and all(x is not None for x in b.values()):
            winner = min(readings, key=lambda rd: b[rd]["mean"])  # type: ignore[index]
            wins[winner] += 1
            for rd in readings:
                total[rd] += b[rd]["mean"]  # type: ignore[index]
    default = max(readings, key=lambda rd: (wins[rd], -total[rd], rd == "direct")) \
        if readings else None
    other = next((rd for rd in readings if rd != default), None)
    settings: dict[str, dict[str, Any]] = {}
    alt: dict[str, Any] = {}
    best: dict[str, dict[str, Any]] = {}
    for key, per in chosen.items():
        for kind, row in per.items():
            k = KINDS[kind]
            is_default = k.controller != "es-drl" or kind == default
            if is_default:
                settings.setdefault(key, {})[k.settings_kind] = _params_of(kind, row)
            elif kind == other:
                alt[key] = _params_of(kind, row)
            label = kind if kind != "es" else "es-only direct"
            best.setdefault(key, {})[label] = {
                "controller": k.controller, "reading": k.reading or "-", "kind": kind,
                "objective": row["objective"], "mean": row["mean"], "half": row["half"],
                "n": row["n"], "number": row["number"], "params": _params_of(kind, row),
                "is_chosen": is_default,
            }
        best[key]["chosen"] = {"es-drl": default, "es": "direct"}
    return {"default_reading": {"es-drl": default, "es": "direct"}, "settings": settings,
            "alt_reading": alt, "best": best}


def export(
    out: Path, cfg: OptunaSweepConfig, results: Path, *, variants: Mapping[str, Variant],
    policies: Mapping[str, PolicyRef], baseline: Mapping[str, Any],
    run: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``results``.json (every trial, the choices), .csv (one row per trial) and
    ``results``_<scenario>.png (objective against each parameter, one row per kind)."""
    import optuna

    storage = _storage(out)
    rows: list[dict[str, Any]] = []
    studies: dict[str, Any] = {}
    for key in cfg.keys:
        for kind in cfg.kinds:
            name = study_name(key, kind)
            study = optuna.load_study(study_name=name, storage=storage)
            trials = study.get_trials(deepcopy=False)
            rs = [_trial_row(key, kind, t) for t in trials]
            rows += rs
            states = [t.state.name for t in trials]
            budget = cfg.budget(key, kind)
            studies[name] = {
                "scenario": key, "kind": kind, "budget": budget,
                "rungs": list(cfg.rungs_for(variants[key].env.horizon)),
                **{s.lower(): states.count(s) for s in ("COMPLETE", "PRUNED", "FAIL",
                                                        "RUNNING", "WAITING")},
                "finished": _finished(trials) >= budget,
            }
    summary = choose(rows, cfg.keys, cfg.kinds)
    for st in studies.values():
        c = summary["best"].get(st["scenario"], {}).get(
            st["kind"] if st["kind"] != "es" else "es-only direct")
        st["choice"] = c["number"] if c else None
        if c:
            c["vs_committed"] = _vs_committed(
                [r for r in rows if (r["scenario"], r["kind"]) == (st["scenario"], st["kind"])],
                c["number"])
    top = max((r for s in studies.values() for r in s["rungs"]), default=1)
    summary = {
        "format": FORMAT,
        **summary,
        "sampler": cfg.sampler, "seed": cfg.seed,
        "trials_budget": {k: cfg.budget(k, "direct") for k in cfg.keys}
        if cfg.sampler == "tpe" else {kind: grid_size(kind) for kind in cfg.kinds},
        "reduction_factor": cfg.reduction_factor, "n_startup_trials": cfg.n_startup_trials,
        "spaces": {k: {p: list(s) if s[0] == "log" else ["choice", list(s[1])]
                       for p, s in SPACES[k].items()} for k in cfg.kinds},
        "old_grids": {k: {p: list(v) for p, v in OLD_GRIDS[k].items()} for k in cfg.kinds},
        "objective": {k: OBJECTIVE[k] for k in cfg.keys},
        "horizons": {k: v.env.horizon for k, v in variants.items()},
        "track3d_horizon": TRACK3D_SWEEP_HORIZON,
        "seeds": sweep_seeds(top),
        "policies": {t: {**p.to_dict(),
                         "source": portable_path(p.source, results.parent) if p.source else ""}
                     for t, p in policies.items()},
        "rl_baseline": dict(baseline),
        "run": dict(run or {}),
        "wall_s": (run or {}).get("wall_s"),
        "studies": studies,
        "trials": rows,
    }
    results.parent.mkdir(parents=True, exist_ok=True)
    tmp = results.parent / f".{results.name}.json.tmp{os.getpid()}"
    tmp.write_text(json.dumps(summary, indent=1))
    os.replace(tmp, results.with_suffix(".json"))
    fields = [f for f in rows[0] if f not in ("seeds", "values")] if rows else []
    with results.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["scenario"], r["kind"], r["number"])))
    from esdrl.experiments.figures import plot_optuna_sweep

    for key in cfg.keys:
        plot_optuna_sweep([r for r in rows if r["scenario"] == key], summary["best"].get(key, {}),
                          key, results.parent / f"{results.name}_{key}.png")
    return summary


def _vs_committed(rows: Sequence[Mapping[str, Any]], choice: int) -> dict[str, Any] | None:
    """The choice against the committed setting (the study's first trial, if it was run
    on all seeds): paired difference choice - committed over their common seeds, its 95%
    t-interval and the paired t-test's p-value (one study, no multiplicity correction)."""
    from esdrl.stats import paired_test

    old = next((r for r in rows if r["committed"] and r["state"] == "COMPLETE"), None)
    new = next(r for r in rows if r["number"] == choice)
    if old is None:
        return None
    common = sorted(set(old["seeds"]) & set(new["seeds"]))
    a = dict(zip(new["seeds"], new["values"], strict=True))
    b = dict(zip(old["seeds"], old["values"], strict=True))
    t = paired_test([math.nan if a[s] is None else a[s] for s in common],
                    [math.nan if b[s] is None else b[s] for s in common])
    return {"trial": old["number"], "settings_version": old["committed"],
            "params": {p: old[p] for p in _PARAMS if old[p] is not None},
            "mean": old["mean"], "half": old["half"], "n": old["n"],
            "diff": _none_if_nan(t.mean), "diff_half": _none_if_nan(t.half),
            "p": _none_if_nan(t.p), "same": old["number"] == choice}


def read_results(path: str | Path) -> dict[str, Any]:
    """A results file written by :func:`export` (checked by its format tag)."""
    p = Path(path)
    data = json.loads(p.read_text())
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{p}: not an esdrl sweep results file (format {FORMAT!r})")
    return data
