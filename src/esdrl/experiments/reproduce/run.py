"""``esdrl reproduce``: E0-E4 for every controller, results files, report and figures.

>>> from esdrl.experiments import ReproduceConfig, RunOptions, reproduce    # doctest: +SKIP
>>> res = reproduce("results", ReproduceConfig(quick=True, run=RunOptions(jobs=2)))  # +SKIP

A recipe on the shared layer: it resolves the policies, hands the runner one
:class:`~esdrl.experiments.jobs.EpisodeJob` per (cell, controller, seed), finds what the
records say (:mod:`esdrl.experiments.reproduce.claims`) and writes it up
(:mod:`esdrl.experiments.reproduce.report`). It imports no other recipe.

Writes into ``out``: ``episodes.jsonl`` (every finished episode as it completes; a rerun
skips what it holds), ``results.json`` and ``results.csv`` (one record per episode with its
full config), ``readings.json`` (ES-DRL under the other reading of eq. es_update, E0-E3,
from ``readings/episodes.jsonl``), ``report.md``, ``report.html``, ``figures/*.png``,
``policies/`` (snapshots of the policies used) and ``run.json`` (the run's config,
policies, seeds and wall-clock, and its provenance: :mod:`esdrl.experiments.provenance`).

Workers are spawned processes: a script calling :func:`reproduce` with ``jobs > 1`` needs
the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import csv
import io
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.control import METHOD, controller_spec
from esdrl.control.es_action import ESParams
from esdrl.experiments.jobs import EpisodeJob, PolicyRef
from esdrl.experiments.policies import resolve_policies
from esdrl.experiments.provenance import (
    check_one_evidence_base,
    policy_record,
    portable_source,
    write_run_json,
)
from esdrl.experiments.reproduce.claims import report_findings
from esdrl.experiments.reproduce.config import ReproduceConfig
from esdrl.experiments.reproduce.report import write_report
from esdrl.experiments.runner import backend_session, execute
from esdrl.experiments.settings import ALT_READING_SETTINGS, es_params, settings_sha256
from esdrl.experiments.specs import Variant, experiment_variants
from esdrl.storage import atomic
from esdrl.storage.outdir import output_dir

__all__ = [
    "CSV_FIELDS",
    "ReproduceResult",
    "build_jobs",
    "build_reading_jobs",
    "reproduce",
]

#: Columns of results.csv (``config`` holds the episode's full config as JSON).
CSV_FIELDS = (
    "experiment", "variant", "task", "controller", "seed", "final_d2", "min_d2",
    "time_to_goal", "tracking_error", "fraction_within_goal", "off_table", "contact_losses",
    "mean_d2", "success", "t_c", "n_handoffs", "first_contact", "last_contact", "d2_at_t_c",
    "steps", "config_hash",
    "wall_s", "config",
)


@dataclass
class ReproduceResult:
    out: Path
    records: list[dict[str, Any]]
    new_episodes: int
    """Episodes computed in this run (not resumed), the other-reading ones included."""
    wall_s: float
    policies: dict[str, PolicyRef]
    variants: list[Variant]


def build_jobs(
    variants: Sequence[Variant], cfg: ReproduceConfig, policies: Mapping[str, PolicyRef],
    seeds: Sequence[int],
) -> list[EpisodeJob]:
    """One job per (variant, controller, seed); the first seed keeps paths for figures."""
    jobs = []
    for v in variants:
        for c in cfg.controllers:
            spec = controller_spec(c)
            params = es_params(v.settings_key, c, cfg.es_settings)
            for i, s in enumerate(seeds):
                jobs.append(EpisodeJob(
                    experiment=v.experiment, variant=v.variant, task=v.task, env=v.env,
                    controller=c, seed=s, params=params,
                    reacquire_after=cfg.reacquire_after if spec.reacquires else None,
                    policy=policies[v.task] if spec.needs_policy else None,
                    settings_version=cfg.settings_version, keep_paths=i == 0,
                    extra=cfg.extra,
                ))
    return jobs


def build_reading_jobs(
    variants: Sequence[Variant], cfg: ReproduceConfig, policies: Mapping[str, PolicyRef],
    seeds: Sequence[int],
) -> list[EpisodeJob]:
    """The paper's ES-DRL with the other reading's setting on E0-E3 (the reading comparison)."""
    return [
        EpisodeJob(
            experiment=v.experiment, variant=v.variant, task=v.task, env=v.env,
            controller=METHOD, seed=s,
            params=ESParams.from_dict(ALT_READING_SETTINGS[v.settings_key]),
            reacquire_after=None, policy=policies[v.task],
            settings_version=cfg.settings_version, extra=cfg.extra,
        )
        for v in variants if v.experiment != "E4" and v.settings_key in ALT_READING_SETTINGS
        for s in seeds
    ]


def _slim(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in ("d2_series", "paths")} for r in records]


def _write_results(out: Path, records: Sequence[dict[str, Any]]) -> None:
    slim = _slim(records)
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
    w.writeheader()
    for r in slim:
        row = dict(r)
        row["config"] = json.dumps(r["config"], sort_keys=True)
        w.writerow({k: "" if row.get(k) is None else row.get(k) for k in CSV_FIELDS})
    atomic.write_files({out / "results.json": json.dumps(slim, indent=1),
                        out / "results.csv": buf.getvalue()})


def reproduce(out: str | Path, cfg: ReproduceConfig | None = None) -> ReproduceResult:
    """Run (or resume) E0-E4 and write results, report and figures into ``out``."""
    cfg = cfg or ReproduceConfig()
    with output_dir(out, "reproduce") as d:  # before any work; refuses folders not ours
        return _reproduce(d, cfg)


def _reproduce(out: Path, cfg: ReproduceConfig) -> ReproduceResult:
    t0 = time.perf_counter()
    variants = experiment_variants(cfg.experiments, quick=cfg.quick,
                                   max_horizon=cfg.max_horizon)
    seeds = cfg.eval_seeds()
    needs_policy = ([v.task for v in variants]
                    if any(controller_spec(c).needs_policy for c in cfg.controllers) else [])
    policies = resolve_policies(needs_policy, out, policy_push=cfg.policy_push,
                                policy_pnp=cfg.policy_pnp)
    jobs = build_jobs(variants, cfg, policies, seeds)
    readings: list[dict[str, Any]] = []
    n_alt = 0
    with backend_session(cfg.run):  # on Ray: one start for both stores
        records, n_new = execute(jobs, out, cfg.run,
                                 desc="reproduce " + ("quick" if cfg.quick else "full"))
        _write_results(out, records)
        if cfg.compare_readings and METHOD in cfg.controllers:
            alt = build_reading_jobs(variants, cfg, policies, seeds)
            readings, n_alt = execute(alt, out / "readings", cfg.run, desc="other reading")
            atomic.write_json(out / "readings.json", _slim(readings))
    run_s = time.perf_counter() - t0
    check_one_evidence_base([*((r["task"], r["config"]) for r in records),
                             *((r["task"] + "/other-reading", r["config"]) for r in readings)])
    findings = report_findings(records, variants, cfg.controllers, readings)
    write_report(out, findings, records, variants=variants, cfg=cfg, policies=policies,
                 episodes_wall_s=run_s, new_episodes=n_new, readings=readings,
                 new_readings=n_alt)
    wall = time.perf_counter() - t0
    config = cfg.to_dict()
    for k in ("policy_push", "policy_pnp", "sweep_file"):
        if config.get(k):
            config[k] = portable_source(config[k], out)
    info = {
        "config": config,
        "policies": {k: policy_record(v, out) for k, v in policies.items()},
        "seeds": seeds,
        "episodes": len(records),
        "new_episodes": n_new,
        "reading_episodes": len(readings),
        "new_reading_episodes": n_alt,
        "episodes_wall_s": round(run_s, 2),
        "wall_s": round(wall, 2),
    }
    write_run_json(out, info, policies=policies, settings_version=cfg.settings_version,
                   settings_hash=settings_sha256(cfg.es_settings))
    return ReproduceResult(out=out, records=records, new_episodes=n_new + n_alt, wall_s=wall,
                           policies=policies, variants=variants)
