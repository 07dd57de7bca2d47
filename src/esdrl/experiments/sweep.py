"""The old fixed-grid ES-parameter sweep (settings version 3-4; evidence kept as history in
``sweeps/es_sweep.json``). ``esdrl sweep`` now runs :mod:`esdrl.experiments.optuna_sweep`,
which reuses :data:`GRID`, :data:`OBJECTIVE` and :func:`sweep_variants` from here
(``--sampler grid`` runs this grid through Optuna's GridSampler).

For every scenario (settings key) and controller kind (``es-drl``, used by both ES-DRL
variants, and ``es``), a small grid over the reading of eq. es_update, alpha, k and dt is
run on the sweep seeds (:func:`esdrl.experiments.specs.sweep_seeds`, disjoint from the
evaluation seeds). The objective is the mean final d2 for fixed goals (``push``,
``pick-and-place``, ``push-friction-patches``) and the mean d2 over the episode for moving
goals; lower is better. The default reading is the one whose best settings win on more
scenarios (ties: lower mean objective over scenarios); each scenario then gets its best
setting *within that reading*, one setting for all seeds. The grids differ by reading
because alpha means different things: in ``increment`` it sets the dither on the action
(amplitude sqrt(alpha/omega) action units), in ``direct`` on the gripper position.

Results go to ``DIR/episodes.jsonl`` (resumable) and to ``es_sweep.json`` / ``es_sweep.csv``
(every grid point's mean and 95% t-interval, the best per reading, the choice).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.control import DEFAULT_REACQUIRE_AFTER
from esdrl.control.es_action import READINGS, ESParams
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.metrics import mean_ci
from esdrl.experiments.reproduce import ReproduceConfig, portable_path, resolve_policies
from esdrl.experiments.runner import EpisodeJob, check_backend, execute
from esdrl.experiments.specs import Variant, experiment_variants, sweep_seeds
from esdrl.outdir import claim_output_dir

__all__ = ["GRID", "OBJECTIVE", "SweepConfig", "run_sweep", "sweep_variants"]

_REF_DT = 2.0 * math.pi / (10.0 * 1.75)

_KS = (3.0, 10.0, 30.0, 100.0, 300.0)
#: reading -> (alphas, ks, dts).
GRID: Mapping[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "increment": ((0.003, 0.01, 0.03, 0.1), _KS, (_REF_DT, _REF_DT / 2)),
    "direct": ((0.1, 0.3, 1.0, 3.0), _KS, (_REF_DT, _REF_DT / 2)),
}
#: settings key -> the metric minimised.
OBJECTIVE = {
    "push": "final_d2", "pick-and-place": "final_d2", "push-friction-patches": "final_d2",
    "push-friction-patches-circle": "mean_d2", "pick-and-place-track3d": "mean_d2",
}
#: Horizon of the 3D-tracking sweep: two xy periods and the goal's rise to its top (the
#: full 2000 steps would make the sweep's cost dominated by one scenario).
TRACK3D_SWEEP_HORIZON = 1000


@dataclass(frozen=True)
class SweepConfig:
    keys: tuple[str, ...] = tuple(OBJECTIVE)
    kinds: tuple[str, ...] = ("es-drl", "es")
    baseline: bool = True
    """Also run RL-only on the sweep seeds (a reference row per scenario, not a choice)."""
    seeds: int = 5
    jobs: int = 1
    policy_push: str | None = None
    policy_pnp: str | None = None
    progress: bool = True
    max_horizon: int | None = None
    es_only_dts: tuple[float, ...] = (_REF_DT,)
    """The ES-only grid uses only these dts (it is the baseline, not the method)."""
    backend: str = "local"
    """Where the episodes run: ``local`` (worker processes) or ``ray`` (Ray tasks)."""
    address: str | None = None
    """Ray cluster to join (``HOST:PORT``; backend ``ray`` only)."""

    def __post_init__(self) -> None:
        check_backend(self.backend, self.address)


def sweep_variants(keys: Sequence[str], max_horizon: int | None = None) -> list[Variant]:
    """The variant each settings key is swept on (E0 push/pnp, E1, E2, E3 shortened)."""
    out = []
    for v in experiment_variants(("E0", "E1", "E2", "E3"), max_horizon=max_horizon):
        if v.settings_key not in keys:
            continue
        if v.settings_key == "pick-and-place-track3d":
            h = min(TRACK3D_SWEEP_HORIZON, v.env.horizon)
            v = Variant(v.experiment, v.variant, v.task,
                        EnvSpec(v.env.name, v.env.kwargs, v.env.wrappers, h),
                        v.settings_key, v.description)
        out.append(v)
    return out


def _grid(kind: str, cfg: SweepConfig) -> list[ESParams]:
    out = []
    for reading in READINGS:
        alphas, ks, dts = GRID[reading]
        if kind == "es":
            dts = cfg.es_only_dts
        for a, k, dt in itertools.product(alphas, ks, dts):
            out.append(ESParams(alpha=a, k=k, dt=dt, reading=reading))
    return out


def run_sweep(out: str | Path, cfg: SweepConfig, results: str | Path) -> dict[str, Any]:
    """Run (or resume) the sweep in ``out``; write the summary to ``results`` (.json/.csv)."""
    out, results = claim_output_dir(out, "sweep"), Path(results)  # before any work
    variants = sweep_variants(cfg.keys, cfg.max_horizon)
    rcfg = ReproduceConfig(policy_push=cfg.policy_push, policy_pnp=cfg.policy_pnp)
    policies = resolve_policies([v.task for v in variants], rcfg, out)
    seeds = sweep_seeds(cfg.seeds)
    jobs = []
    for v in variants:
        for kind in cfg.kinds:
            for p in _grid(kind, cfg):
                for s in seeds:
                    jobs.append(EpisodeJob(
                        experiment="sweep", variant=v.settings_key, task=v.task, env=v.env,
                        controller=kind, seed=s, params=p, reacquire_after=None,
                        policy=None if kind == "es" else policies[v.task],
                        settings_version="sweep",
                    ))
        if cfg.baseline:
            jobs += [EpisodeJob(
                experiment="sweep", variant=v.settings_key, task=v.task, env=v.env,
                controller="rl", seed=s, params=None, reacquire_after=None,
                policy=policies[v.task], settings_version="sweep") for s in seeds]
    records, _ = execute(jobs, out, n_jobs=cfg.jobs, progress=cfg.progress, desc="sweep",
                         backend=cfg.backend, address=cfg.address)
    rows: list[dict[str, Any]] = []
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        es = r["config"]["es"]
        gid = json.dumps(es, sort_keys=True)
        groups.setdefault((r["variant"], r["controller"], gid), []).append(r)
    for (key, kind, gid), rs in groups.items():
        metric = OBJECTIVE[key]
        m, h, n = mean_ci(math.nan if r[metric] is None else r[metric] for r in rs)
        es = json.loads(gid) or {"reading": "-", "alpha": None, "k": None, "dt": None}
        rows.append({
            "scenario": key, "controller": kind, "reading": es["reading"],
            "alpha": es["alpha"], "k": es["k"], "dt": es["dt"], "objective": metric,
            "mean": m, "half": h, "n": n,
            "success": sum(bool(r["success"]) for r in rs) / len(rs),
            "handoff_rate": sum(r["t_c"] is not None for r in rs) / len(rs),
            "params": es,
        })
    summary = choose(rows, cfg.keys, cfg.kinds)
    summary["rl_baseline"] = {
        r["scenario"]: {"objective": r["objective"], "mean": r["mean"], "half": r["half"],
                        "success": r["success"]}
        for r in rows if r["controller"] == "rl"
    }
    summary.update({
        "seeds": seeds,
        "policies": {t: {**p.to_dict(),
                         "source": portable_path(p.source, results.parent) if p.source else ""}
                     for t, p in policies.items()},
        "grid": {k: [list(x) for x in v] for k, v in GRID.items()},
        "track3d_horizon": TRACK3D_SWEEP_HORIZON,
        "horizons": {v.settings_key: v.env.horizon for v in variants},
        "reacquire_after": DEFAULT_REACQUIRE_AFTER,
        "rows": rows,
    })
    results.parent.mkdir(parents=True, exist_ok=True)
    results.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    with results.with_suffix(".csv").open("w", newline="") as f:
        fields = [k for k in rows[0] if k != "params"] if rows else []
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["scenario"], r["controller"], r["mean"])))
    return summary


def choose(
    rows: Sequence[dict[str, Any]], keys: Sequence[str], kinds: Sequence[str]
) -> dict[str, Any]:
    """Best row per (scenario, kind, reading); the default reading per kind; the settings."""
    best: dict[str, dict[str, Any]] = {}
    for key in keys:
        for kind in kinds:
            for reading in READINGS:
                cand = [r for r in rows if (r["scenario"], r["controller"], r["reading"])
                        == (key, kind, reading) and math.isfinite(r["mean"])]
                if cand:
                    best.setdefault(key, {})[f"{kind}:{reading}"] = min(
                        cand, key=lambda r: r["mean"])
    default: dict[str, str] = {}
    for kind in kinds:
        wins = {rd: 0 for rd in READINGS}
        total = {rd: 0.0 for rd in READINGS}
        for key in keys:
            b = {rd: best.get(key, {}).get(f"{kind}:{rd}") for rd in READINGS}
            if all(v is not None for v in b.values()):
                winner = min(READINGS, key=lambda rd: b[rd]["mean"])  # type: ignore[index]
                wins[winner] += 1
                for rd in READINGS:
                    total[rd] += b[rd]["mean"]  # type: ignore[index]
        default[kind] = max(READINGS, key=lambda rd: (wins[rd], -total[rd]))
    settings = {
        key: {kind: best[key][f"{kind}:{default[kind]}"]["params"]
              for kind in kinds if f"{kind}:{default[kind]}" in best.get(key, {})}
        for key in keys if key in best
    }
    nice: dict[str, dict[str, Any]] = {}
    for key, per_key in best.items():
        for name, row in per_key.items():
            kind, rname = name.split(":")
            label = rname if kind == "es-drl" else f"es-only {rname}"
            nice.setdefault(key, {})[label] = {
                "controller": kind, "reading": rname, "objective": row["objective"],
                "mean": row["mean"], "half": row["half"], "params": row["params"],
            }
        nice[key]["chosen"] = dict(default)
    return {"default_reading": default, "settings": settings, "best": nice}
