"""The old sweep of the es-goal and es-residual settings: successive halving on sweep seeds
(settings version 4; evidence kept as history in ``sweeps/variants_sweep.json``, run before
contact became per-substep). ``esdrl sweep`` now runs
:mod:`esdrl.experiments.optuna_sweep`, whose ``--sampler grid`` runs :data:`VARIANT_GRID`.

For every scenario (settings key) and variant in :data:`VARIANT_GRID`, the grid over alpha, k,
dt, the bound (rho for es-goal in metres, Delta for es-residual in action units) and the start
(t0 or t_c) is run on the sweep seeds (:func:`esdrl.experiments.specs.sweep_seeds`, disjoint
from the evaluation seeds) by successive halving (:data:`ROUNDS`): every grid point on a few
seeds, the best ``keep`` of them on more, and so on; the setting with the lowest mean objective
in the last round is chosen (objective as in :data:`esdrl.experiments.sweep.OBJECTIVE`: final
d2 for fixed goals, mean d2 for moving ones). Cheap scenarios (short horizons) get
proportionally more seeds per round (:func:`seed_multiplier`).

Edges: if the choice sits at the lowest or highest value of a numeric axis, that axis is
extended one step beyond (alpha, k, bound by x3, dt by x2; a step past the legal range goes
to its limit: Delta = 1, dt = 0.95 pi / max(omegas)) along
the line through the choice, on the last round's seeds; if the new point is better the choice
moves there and the axis is extended again, up to :data:`MAX_EXTENSIONS` times per axis. The
choice is then interior (a worse neighbour on both sides) or flagged in the output
(``edge``). Only that line is run, not the whole product: it keeps the cost modest.

Resumable: every episode goes to ``DIR/episodes.jsonl`` (:func:`esdrl.experiments.runner.execute`),
so rerunning the same command after an interruption, or after a physics change that alters
the episodes' config hash, computes only what is missing. Results: ``variants_sweep.json``
(every grid point's mean and 95% t-interval per round, the choice, edges, extensions, the
RL-only reference) and ``variants_sweep.csv`` (one row per grid point and scenario).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.control import OffsetESParams
from esdrl.experiments.metrics import mean_ci
from esdrl.experiments.reproduce import ReproduceConfig, portable_path, resolve_policies
from esdrl.experiments.runner import (
    EpisodeJob,
    PolicyRef,
    backend_session,
    check_backend,
    execute,
)
from esdrl.experiments.specs import Variant, sweep_seeds
from esdrl.experiments.sweep import OBJECTIVE, sweep_variants
from esdrl.outdir import claim_output_dir

__all__ = [
    "MAX_EXTENSIONS",
    "ROUNDS",
    "VARIANT_GRID",
    "VariantSweepConfig",
    "run_variant_sweep",
    "seed_multiplier",
]

_REF_DT = 2.0 * math.pi / (10.0 * 1.75)
_DT_MAX = math.pi / 1.75  # BoundedES needs dt * max(omegas) < pi

Axis = tuple[float, ...]
#: variant -> axis -> values. Three values per numeric axis, so an interior optimum exists.
#: es-goal alpha: dither amplitude sqrt(alpha/omega) of 1, 1.7, 3.2 cm on the goal;
#: es-residual alpha: 0.03-0.1 action units (1.6-5 mm per step of commanded motion).
VARIANT_GRID: Mapping[str, Mapping[str, Any]] = {
    "es-goal": {"alpha": (1e-4, 3e-4, 1e-3), "k": (10.0, 30.0, 100.0),
                "dt": (_REF_DT / 2, _REF_DT, 2 * _REF_DT), "bound": (0.015, 0.045, 0.135),
                "start": ("t0", "t_c")},
    "es-residual": {"alpha": (1e-3, 3e-3, 1e-2), "k": (10.0, 30.0, 100.0),
                    "dt": (_REF_DT / 2, _REF_DT, 2 * _REF_DT), "bound": (0.05, 0.15, 0.45),
                    "start": ("t0", "t_c")},
}
_NUMERIC = ("alpha", "k", "dt", "bound")
_RATIO = {"alpha": 3.0, "k": 3.0, "dt": 2.0, "bound": 3.0}
#: Successive halving: (seeds, how many grid points go on to the next round); the last
#: round's best is the choice. Seeds are cumulative (round r reuses round r-1's episodes).
ROUNDS: tuple[tuple[int, int], ...] = ((1, 18), (3, 5), (8, 1))
MAX_EXTENSIONS = 3
#: Sweep horizons of the long scenarios (full horizons would make one scenario dominate).
VARIANT_SWEEP_HORIZON = {"push-friction-patches": 300, "push-friction-patches-circle": 300,
                         "pick-and-place-track3d": 300}


def seed_multiplier(horizon: int) -> int:
    """More seeds per round for short episodes (E0's 50 steps: x2), capped at 2."""
    return max(1, min(2, 400 // max(horizon, 1)))


def _limit(variant: str, axis: str) -> float | None:
    """The largest legal value of an axis with an upper limit (None: unbounded)."""
    if axis == "dt":
        return 0.95 * _DT_MAX
    if axis == "bound" and variant == "es-residual":
        return 1.0
    return None


def _legal(variant: str, axis: str, value: float) -> bool:
    if axis == "dt":
        return 0.0 < value < _DT_MAX
    if axis == "bound" and variant == "es-residual":
        return 0.0 < value <= 1.0
    return value > 0.0


@dataclass(frozen=True)
class VariantSweepConfig:
    keys: tuple[str, ...] = tuple(OBJECTIVE)
    variants: tuple[str, ...] = tuple(VARIANT_GRID)
    jobs: int = 1
    policy_push: str | None = None
    policy_pnp: str | None = None
    progress: bool = True
    max_horizon: int | None = None
    rounds: tuple[tuple[int, int], ...] = ROUNDS
    max_extensions: int = MAX_EXTENSIONS
    grid: Mapping[str, Mapping[str, Any]] | None = None
    """Override of :data:`VARIANT_GRID` (tests, smaller sweeps)."""
    backend: str = "local"
    """Where the episodes run: ``local`` (worker processes) or ``ray`` (Ray tasks)."""
    address: str | None = None
    """Ray cluster to join (``HOST:PORT``; backend ``ray`` only)."""

    def __post_init__(self) -> None:
        check_backend(self.backend, self.address)
        grid = VARIANT_GRID if self.grid is None else self.grid
        bad = [v for v in self.variants if v not in grid]
        if bad:
            raise ValueError(f"variants {bad} unknown; known: {sorted(grid)}")
        bad = [k for k in self.keys if k not in OBJECTIVE]
        if bad:
            raise ValueError(f"scenarios {bad} unknown; known: {sorted(OBJECTIVE)}")
        if not self.rounds or self.rounds[-1][1] != 1:
            raise ValueError(f"rounds must end with keep = 1, got {self.rounds!r}")


def _points(grid: Mapping[str, Any]) -> list[OffsetESParams]:
    return [OffsetESParams(alpha=a, k=k, dt=dt, bound=b, start=s)
            for a, k, dt, b, s in itertools.product(
                grid["alpha"], grid["k"], grid["dt"], grid["bound"], grid["start"])]


def _pid(p: OffsetESParams) -> str:
    return json.dumps(p.to_dict(), sort_keys=True)


def _sweep_env(v: Variant) -> Variant:
    h = VARIANT_SWEEP_HORIZON.get(v.settings_key)
    if h is None or h >= v.env.horizon:
        return v
    from esdrl.experiments.episode import EnvSpec

    return Variant(v.experiment, v.variant, v.task,
                   EnvSpec(v.env.name, v.env.kwargs, v.env.wrappers, h),
                   v.settings_key, v.description)


def _job(v: Variant, name: str, p: OffsetESParams | None, seed: int,
         policy: PolicyRef) -> EpisodeJob:
    return EpisodeJob(experiment="sweep-variants", variant=v.settings_key, task=v.task,
                      env=v.env, controller=name, seed=seed, params=p, reacquire_after=None,
                      policy=policy, settings_version="sweep")


def _halve(
    v: Variant, name: str, grid: Mapping[str, Any], cfg: VariantSweepConfig,
    policy: PolicyRef, out: Path,
) -> tuple[OffsetESParams, dict[str, Any], list[dict[str, Any]]]:
    """Successive halving over ``grid``: the choice, its row, and one row per grid point."""
    metric = OBJECTIVE[v.settings_key]
    mult = seed_multiplier(v.env.horizon)
    alive = _points(grid)
    stats: dict[str, dict[str, Any]] = {}
    for r, (n_seeds, keep) in enumerate(cfg.rounds):
        seeds = sweep_seeds(n_seeds * mult)
        jobs = [_job(v, name, p, s, policy) for p in alive for s in seeds]
        recs, _ = execute(jobs, out, n_jobs=cfg.jobs, progress=cfg.progress,
                          desc=f"{name} {v.settings_key} round {r + 1}",
                          backend=cfg.backend, address=cfg.address)
        by: dict[str, list[dict[str, Any]]] = {}
        for rec in recs:
            by.setdefault(json.dumps(rec["config"]["es"], sort_keys=True), []).append(rec)
        for p in alive:
            rs = by[_pid(p)]
            m, h, n = mean_ci(math.nan if x[metric] is None else x[metric] for x in rs)
            stats[_pid(p)] = {
                "scenario": v.settings_key, "controller": name, **p.to_dict(),
                "objective": metric, "mean": m, "half": h, "n": n, "round": r + 1,
                "success": sum(bool(x["success"]) for x in rs) / len(rs),
                "off_table": sum(bool(x["off_table"]) for x in rs) / len(rs),
            }
        ranked = sorted(alive, key=lambda p: (
            stats[_pid(p)]["mean"] if math.isfinite(stats[_pid(p)]["mean"]) else math.inf,
            _pid(p)))
        alive = ranked[:keep]
    rows = [stats[_pid(p)] for p in _points(grid)]
    for row in rows:
        row.pop("omegas", None)
        row.pop("dither", None)
    return alive[0], stats[_pid(alive[0])], rows


def _edges(grid: Mapping[str, Any], p: OffsetESParams) -> list[str]:
    out = []
    for axis in _NUMERIC:
        vals = sorted(grid[axis])
        x = getattr(p, axis)
        if math.isclose(x, vals[0]):
            out.append(f"{axis}:low")
        elif math.isclose(x, vals[-1]):
            out.append(f"{axis}:high")
    return out


def _evaluate(
    v: Variant, name: str, p: OffsetESParams, cfg: VariantSweepConfig, policy: PolicyRef,
    out: Path,
) -> dict[str, Any]:
    """Mean objective of ``p`` on the last round's seeds (a row like the halving's)."""
    metric = OBJECTIVE[v.settings_key]
    seeds = sweep_seeds(cfg.rounds[-1][0] * seed_multiplier(v.env.horizon))
    rs, _ = execute([_job(v, name, p, s, policy) for s in seeds], out, n_jobs=cfg.jobs,
                    progress=cfg.progress, desc=f"{name} {v.settings_key} edge",
                    backend=cfg.backend, address=cfg.address)
    m, h, n = mean_ci(math.nan if x[metric] is None else x[metric] for x in rs)
    row = {"scenario": v.settings_key, "controller": name, **p.to_dict(), "objective": metric,
           "mean": m, "half": h, "n": n, "round": "edge",
           "success": sum(bool(x["success"]) for x in rs) / len(rs),
           "off_table": sum(bool(x["off_table"]) for x in rs) / len(rs)}
    row.pop("omegas", None)
    row.pop("dither", None)
    return row


def _push_edges(
    v: Variant, name: str, grid: dict[str, Any], best: OffsetESParams, best_row: dict[str, Any],
    cfg: VariantSweepConfig, policy: PolicyRef, out: Path,
) -> tuple[OffsetESParams, dict[str, Any], list[str], list[dict[str, Any]]]:
    """Extend every axis on whose edge the choice sits, one step at a time, until a worse
    neighbour lies beyond it (so the choice is interior) or the axis has grown
    ``max_extensions`` times or hits its legal range. Only the line through the choice is
    run (on the last round's seeds), not the whole product; returns the (possibly moved)
    choice, its row, the log and the rows of the extension points."""
    log: list[str] = []
    rows: list[dict[str, Any]] = []
    grown = dict.fromkeys(_NUMERIC, 0)
    changed = True
    while changed:
        changed = False
        for e in _edges(grid, best):
            axis, side = e.split(":")
            if grown[axis] >= cfg.max_extensions:
                continue
            vals = sorted(grid[axis])
            new = vals[0] / _RATIO[axis] if side == "low" else vals[-1] * _RATIO[axis]
            lim = _limit(name, axis)
            if side == "high" and lim is not None and new > lim > vals[-1]:
                new = lim  # one last step, to the legal limit
            if not _legal(name, axis, new):
                continue
            grid[axis] = tuple(sorted((*vals, new)))
            grown[axis] += 1
            cand = OffsetESParams(**{**best.to_dict(), axis: new})
            row = _evaluate(v, name, cand, cfg, policy, out)
            rows.append(row)
            better = math.isfinite(row["mean"]) and row["mean"] < best_row["mean"]
            log.append(f"{axis} -> {new:.6g}: {row['mean']:.4f} vs {best_row['mean']:.4f}"
                       + (" (moved)" if better else ""))
            if better:
                best, best_row, changed = cand, row, True
    return best, best_row, log, rows


def run_variant_sweep(
    out: str | Path, cfg: VariantSweepConfig, results: str | Path
) -> dict[str, Any]:
    """Run (or resume) the variant sweep in ``out``; write ``results`` (.json and .csv)."""
    with backend_session(cfg.backend):  # on Ray: one start for every round's store calls
        return _run_variant_sweep(out, cfg, results)


def _run_variant_sweep(
    out: str | Path, cfg: VariantSweepConfig, results: str | Path
) -> dict[str, Any]:
    out, results = claim_output_dir(out, "sweep"), Path(results)  # before any work
    variants = [_sweep_env(v) for v in sweep_variants(cfg.keys, cfg.max_horizon)]
    policies = resolve_policies([v.task for v in variants],
                                ReproduceConfig(policy_push=cfg.policy_push,
                                                policy_pnp=cfg.policy_pnp), out)
    settings: dict[str, dict[str, Any]] = {}
    chosen: dict[str, dict[str, Any]] = {}
    all_rows: list[dict[str, Any]] = []
    baseline: dict[str, Any] = {}
    for v in variants:
        metric = OBJECTIVE[v.settings_key]
        n_last = cfg.rounds[-1][0] * seed_multiplier(v.env.horizon)
        rl, _ = execute([_job(v, "rl", None, s, policies[v.task])
                         for s in sweep_seeds(n_last)], out, n_jobs=cfg.jobs,
                        progress=cfg.progress, desc=f"rl {v.settings_key}",
                        backend=cfg.backend, address=cfg.address)
        m, h, n = mean_ci(math.nan if x[metric] is None else x[metric] for x in rl)
        baseline[v.settings_key] = {"objective": metric, "mean": m, "half": h, "n": n,
                                    "success": sum(bool(x["success"]) for x in rl) / len(rl)}
        for name in cfg.variants:
            base = VARIANT_GRID if cfg.grid is None else cfg.grid
            grid = {a: tuple(vals) for a, vals in base[name].items()}
            best, best_row, rows = _halve(v, name, grid, cfg, policies[v.task], out)
            best, best_row, log, ext_rows = _push_edges(
                v, name, grid, best, best_row, cfg, policies[v.task], out)
            rows += ext_rows
            edges = _edges(grid, best)
            settings.setdefault(v.settings_key, {})[name] = {
                k: best.to_dict()[k] for k in ("alpha", "k", "dt", "bound", "start")}
            chosen.setdefault(v.settings_key, {})[name] = {
                "params": settings[v.settings_key][name], "objective": metric,
                "mean": best_row["mean"], "half": best_row["half"], "n": best_row["n"],
                "success": best_row["success"], "edge": edges, "extensions": log,
                "grid": {a: list(vals) for a, vals in grid.items()},
                "horizon": v.env.horizon,
            }
            all_rows += rows
    summary: dict[str, Any] = {
        "settings": settings,
        "chosen": chosen,
        "rl_baseline": baseline,
        "rounds": [list(r) for r in cfg.rounds],
        "seed_multiplier": {v.settings_key: seed_multiplier(v.env.horizon) for v in variants},
        "seeds": sweep_seeds(max(cfg.rounds[-1][0] * seed_multiplier(v.env.horizon)
                                 for v in variants)) if variants else [],
        "horizons": {v.settings_key: v.env.horizon for v in variants},
        "policies": {t: {**p.to_dict(),
                         "source": portable_path(p.source, results.parent) if p.source else ""}
                     for t, p in policies.items()},
        "rows": all_rows,
    }
    results.parent.mkdir(parents=True, exist_ok=True)
    results.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    with results.with_suffix(".csv").open("w", newline="") as f:
        fields = list(all_rows[0]) if all_rows else []
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(all_rows, key=lambda r: (
            r["scenario"], r["controller"], -99 if r["round"] == "edge" else -r["round"],
            r["mean"])))
    return summary
