"""``esdrl reproduce``: E0-E4 for every controller, results files, report and figures.

>>> from esdrl.experiments import ReproduceConfig, reproduce        # doctest: +SKIP
>>> res = reproduce("results", ReproduceConfig(quick=True, jobs=2)) # doctest: +SKIP

Writes into ``out``: ``episodes.jsonl`` (every finished episode as it completes; a rerun
skips what it holds), ``results.json`` and ``results.csv`` (one record per episode with its
full config), ``readings.json`` (ES-DRL under the other reading of eq. es_update, E0-E3,
from ``readings/episodes.jsonl``), ``report.md``, ``report.html``, ``figures/*.png``,
``policies/`` (snapshots of the policies used) and ``run.json`` (the run's config,
policies, settings and wall-clock).

Workers are spawned processes: a script calling :func:`reproduce` with ``jobs > 1`` needs
the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from esdrl.control import CONTROLLERS, DEFAULT_REACQUIRE_AFTER, controller_spec
from esdrl.control.es_action import ESParams
from esdrl.experiments.runner import (
    EpisodeJob,
    PolicyRef,
    backend_session,
    check_backend,
    check_run_size,
    execute,
    snapshot_policy,
)
from esdrl.experiments.settings import (
    ALT_READING_SETTINGS,
    ES_SETTINGS,
    ES_SETTINGS_VERSION,
    es_params,
)
from esdrl.experiments.specs import EXPERIMENTS, Variant, eval_seeds, experiment_variants
from esdrl.outdir import claim_output_dir

__all__ = [
    "CSV_FIELDS",
    "ReproduceConfig",
    "ReproduceResult",
    "build_jobs",
    "portable_path",
    "reproduce",
    "resolve_policies",
]

#: Columns of results.csv (``config`` holds the episode's full config as JSON).
CSV_FIELDS = (
    "experiment", "variant", "task", "controller", "seed", "final_d2", "min_d2",
    "time_to_goal", "tracking_error", "fraction_within_goal", "off_table", "contact_losses",
    "mean_d2", "success", "t_c", "n_handoffs", "first_contact", "last_contact", "d2_at_t_c",
    "steps", "config_hash",
    "wall_s", "config",
)

FULL_SEEDS, QUICK_SEEDS = 30, 8


@dataclass(frozen=True)
class ReproduceConfig:
    """Settings of one ``reproduce`` run (written to ``run.json``)."""

    quick: bool = False
    """Fewer seeds and shorter horizons (specs' quick column)."""
    seeds: int | None = None
    """Seeds per cell; default 30 (full) or 8 (quick)."""
    experiments: tuple[str, ...] = EXPERIMENTS
    controllers: tuple[str, ...] = CONTROLLERS
    policy_push: str | None = None
    """Policy folder for push; default the shipped one."""
    policy_pnp: str | None = None
    """Policy folder for pick-and-place; default the shipped one."""
    jobs: int = 1
    """Episodes at once (worker processes, or Ray tasks)."""
    backend: str = "local"
    """Where the episodes run: ``local`` (worker processes) or ``ray`` (Ray tasks)."""
    address: str | None = None
    """Ray cluster to join (``HOST:PORT``; backend ``ray`` only). Not written to ``run.json``."""
    max_horizon: int | None = None
    """Cut every horizon to this (tests)."""
    reacquire_after: int = DEFAULT_REACQUIRE_AFTER
    figures: bool = True
    progress: bool = True
    es_settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None
    """Override of :data:`esdrl.experiments.settings.ES_SETTINGS` (e.g. by the sweep)."""
    settings_version: str = ES_SETTINGS_VERSION
    compare_readings: bool = True
    """Also run ES-DRL with the other reading's best setting on E0-E3 (``readings.json``)."""
    sweep_file: str | None = None
    """Sweep results to summarise in the report (default ``sweeps/optuna_sweep.json``)."""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad:
            raise ValueError(f"controllers {bad} unknown; known: {list(CONTROLLERS)}")
        bad = [e for e in self.experiments if e not in EXPERIMENTS]
        if bad:
            raise ValueError(f"experiments {bad} unknown; known: {list(EXPERIMENTS)}")
        if not self.experiments or not self.controllers:
            raise ValueError(
                f"experiments={tuple(self.experiments)!r}, controllers="
                f"{tuple(self.controllers)!r}: name at least one of each"
            )
        check_run_size(self.jobs, self.seeds, self.max_horizon)
        check_backend(self.backend, self.address)

    @property
    def n_seeds(self) -> int:
        if self.seeds is not None:
            return self.seeds
        return QUICK_SEEDS if self.quick else FULL_SEEDS

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        del d["address"]  # a machine's, like an absolute path
        d["es_settings"] = _plain(self.es_settings if self.es_settings else ES_SETTINGS)
        return d


def _plain(m: Any) -> Any:
    if isinstance(m, Mapping):
        return {k: _plain(v) for k, v in m.items()}
    return m


@dataclass
class ReproduceResult:
    out: Path
    records: list[dict[str, Any]]
    new_episodes: int
    """Episodes computed in this run (not resumed), the other-reading ones included."""
    wall_s: float
    policies: dict[str, PolicyRef]
    variants: list[Variant]


def portable_path(path: str | Path, out: Path) -> str:
    """How outputs name a file: ``esdrl:<path in the package>`` for package data (the
    shipped policies, the sweep evidence), else the path relative to the output folder
    ``out``; never a machine's absolute path.

    >>> from esdrl.rl.pretrained import pretrained_dir
    >>> portable_path(pretrained_dir("push"), Path("/tmp/results"))
    'esdrl:policies/fetch-push'
    >>> portable_path("/tmp/results/policies/x", Path("/tmp/results"))
    'policies/x'
    """
    import esdrl

    p = Path(path).resolve()
    pkg = Path(esdrl.__file__).resolve().parent
    if p.is_relative_to(pkg):
        return "esdrl:" + p.relative_to(pkg).as_posix()
    return Path(os.path.relpath(p, Path(out).resolve())).as_posix()


def resolve_policies(
    tasks: Sequence[str], cfg: ReproduceConfig, out: Path
) -> dict[str, PolicyRef]:
    """Snapshot the policy of each task into ``out/policies`` (shipped ones by default)."""
    from esdrl.rl.pretrained import pretrained_dir, resolve_policy_source

    refs: dict[str, PolicyRef] = {}
    for task in sorted(set(tasks)):
        override = cfg.policy_push if task == "push" else cfg.policy_pnp
        if override:  # a folder, an SB3 .zip or a shipped name
            src, shipped = resolve_policy_source(override)
            if shipped is not None and shipped != task:
                raise ValueError(f"policy {override!r} is the shipped {shipped!r} policy, "
                                 f"not one for {task!r}")
            if src.is_file():
                from esdrl.rl.sb3 import policy_from_sb3

                policy_from_sb3(src, task=task)  # fail here, not in a worker
                refs[task] = snapshot_policy(task, src, out / "policies")
                continue
        else:
            src = pretrained_dir(task)
        if not (src / "policy.json").is_file():
            flag = "--policy-push" if task == "push" else "--policy-pnp"
            raise FileNotFoundError(
                f"no policy for {task!r} at {src}"
                + ("" if override else f" (shipped policy missing: pass {flag} DIR)")
            )
        ref = snapshot_policy(task, src, out / "policies")
        refs[task] = replace(ref, source=portable_path(src, out))
    return refs


def build_jobs(
    variants: Sequence[Variant], cfg: ReproduceConfig, policies: Mapping[str, PolicyRef],
    seeds: Sequence[int],
) -> list[EpisodeJob]:
    """One job per (variant, controller, seed); the first seed keeps paths for figures."""
    jobs = []
    for v in variants:
        for c in cfg.controllers:
            params = es_params(v.settings_key, c, cfg.es_settings)
            for i, s in enumerate(seeds):
                jobs.append(EpisodeJob(
                    experiment=v.experiment, variant=v.variant, task=v.task, env=v.env,
                    controller=c, seed=s, params=params,
                    reacquire_after=cfg.reacquire_after if c == "es-drl-reacquire" else None,
                    policy=policies[v.task] if controller_spec(c).needs_policy else None,
                    settings_version=cfg.settings_version, keep_paths=i == 0,
                    extra=cfg.extra,
                ))
    return jobs


def build_reading_jobs(
    variants: Sequence[Variant], cfg: ReproduceConfig, policies: Mapping[str, PolicyRef],
    seeds: Sequence[int],
) -> list[EpisodeJob]:
    """ES-DRL with the other reading's setting on E0-E3 (the reading comparison)."""
    return [
        EpisodeJob(
            experiment=v.experiment, variant=v.variant, task=v.task, env=v.env,
            controller="es-drl", seed=s,
            params=ESParams.from_dict(ALT_READING_SETTINGS[v.settings_key]),
            reacquire_after=None, policy=policies[v.task],
            settings_version=cfg.settings_version, extra=cfg.extra,
        )
        for v in variants if v.experiment != "E4" and v.settings_key in ALT_READING_SETTINGS
        for s in seeds
    ]


def _write_results(out: Path, records: Sequence[dict[str, Any]]) -> None:
    slim = [{k: v for k, v in r.items() if k not in ("d2_series", "paths")} for r in records]
    (out / "results.json").write_text(json.dumps(slim, indent=1))
    with (out / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
        w.writeheader()
        for r in slim:
            row = dict(r)
            row["config"] = json.dumps(r["config"], sort_keys=True)
            w.writerow({k: "" if row.get(k) is None else row.get(k) for k in CSV_FIELDS})


def reproduce(out: str | Path, cfg: ReproduceConfig | None = None) -> ReproduceResult:
    """Run (or resume) E0-E4 and write results, report and figures into ``out``."""
    cfg = cfg or ReproduceConfig()
    out = claim_output_dir(out, "reproduce")  # before any work; refuses folders not ours
    t0 = time.perf_counter()
    variants = experiment_variants(cfg.experiments, quick=cfg.quick, max_horizon=cfg.max_horizon)
    needs_policy = ([v.task for v in variants]
                    if any(controller_spec(c).needs_policy for c in cfg.controllers) else [])
    policies = resolve_policies(needs_policy, cfg, out)
    seeds = eval_seeds(cfg.n_seeds)
    jobs = build_jobs(variants, cfg, policies, seeds)
    readings: list[dict[str, Any]] = []
    n_alt = 0
    with backend_session(cfg.backend):  # on Ray: one start for both stores
        records, n_new = execute(jobs, out, n_jobs=cfg.jobs, progress=cfg.progress,
                                 desc="reproduce " + ("quick" if cfg.quick else "full"),
                                 backend=cfg.backend, address=cfg.address)
        _write_results(out, records)
        if cfg.compare_readings and "es-drl" in cfg.controllers:
            alt = build_reading_jobs(variants, cfg, policies, seeds)
            readings, n_alt = execute(alt, out / "readings", n_jobs=cfg.jobs,
                                      progress=cfg.progress, desc="other reading",
                                      backend=cfg.backend, address=cfg.address)
            slim = [{k: v for k, v in r.items() if k not in ("d2_series", "paths")}
                    for r in readings]
            (out / "readings.json").write_text(json.dumps(slim, indent=1))
    run_s = time.perf_counter() - t0
    from esdrl.experiments.report import write_report

    write_report(out, records, variants=variants, cfg=cfg, policies=policies,
                 episodes_wall_s=run_s, new_episodes=n_new, readings=readings,
                 new_readings=n_alt)
    wall = time.perf_counter() - t0
    config = cfg.to_dict()
    for k in ("policy_push", "policy_pnp", "sweep_file"):
        if config.get(k):
            config[k] = portable_path(config[k], out)
    run_info = {
        "config": config,
        "policies": {k: {**v.to_dict(), "source": v.source} for k, v in policies.items()},
        "seeds": seeds,
        "episodes": len(records),
        "new_episodes": n_new,
        "reading_episodes": len(readings),
        "new_reading_episodes": n_alt,
        "episodes_wall_s": round(run_s, 2),
        "wall_s": round(wall, 2),
    }
    (out / "run.json").write_text(json.dumps(run_info, indent=1))
    return ReproduceResult(out=out, records=records, new_episodes=n_new + n_alt, wall_s=wall,
                           policies=policies, variants=variants)
