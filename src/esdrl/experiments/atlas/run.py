"""``esdrl atlas``: every controller x policy rung x shift family x severity x seed.

>>> from esdrl.experiments.atlas import AtlasConfig, run_atlas             # doctest: +SKIP
>>> from esdrl.experiments.runner import RunOptions                         # doctest: +SKIP
>>> res = run_atlas("atlas", AtlasConfig(quick=True, run=RunOptions(jobs=2)))  # +SKIP

A thin recipe on the shared layer: it reads the config once, into the plan the rest is given
(:func:`~esdrl.experiments.atlas.plan.plan_atlas`: one job per distinct episode), hands the
runner its jobs, joins the records back into the atlas's cells, finds what they say
(:mod:`esdrl.experiments.atlas.claims`) and writes it up (:mod:`~esdrl.experiments.atlas.writeup`,
:mod:`~esdrl.experiments.atlas.figures`). It imports no other recipe.

Writes into ``out``: ``episodes.jsonl`` (the runner's resumable store: a rerun skips the
episodes it holds), ``atlas.json`` and ``atlas.csv`` (one record per episode and cell),
``comparisons.json`` (every paired controller-minus-RL cell, Holm-adjusted), ``scoreboard.json``
(per controller: wins and losses by split, what it recovers where RL-only fails),
``dr_comparisons.json`` (where a task has a domain-randomised rung: the DR questions),
``envelope.json`` (per controller, every cell where it is significantly worse than another
controller: all pairs, both endpoints, Holm over all), ``adaptation.json`` (where the atlas
runs composed controllers: the laws against each other and against what they wrap, and
their nominal episodes' bit identity),
``atlas.md``, ``figures/`` (see :mod:`esdrl.experiments.atlas.figures`), ``policies/``
(snapshots of the rungs used) and ``run.json`` (config, rungs, plan, seeds and wall-clock,
and its provenance: :mod:`esdrl.experiments.provenance`).
Workers are spawned processes: a script calling :func:`run_atlas` with ``jobs > 1`` needs
the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import csv
import functools
import io
import json
import math
import multiprocessing as mp
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.experiments.atlas.claims import AtlasFindings, ScoreRow, atlas_findings
from esdrl.experiments.atlas.cost import estimate_s, measured_costs
from esdrl.experiments.atlas.figures import family_png, heatmap_png, plot_family, plot_heatmap
from esdrl.experiments.atlas.plan import (
    AtlasConfig,
    AtlasPlan,
    describe_plan,
    plan_atlas,
)
from esdrl.experiments.atlas.reuse import read_atlas_csv, reuse_csv
from esdrl.experiments.atlas.writeup import write_atlas_md
from esdrl.experiments.compare import Comparison
from esdrl.experiments.provenance import check_one_evidence_base, read_run_json, write_run_json
from esdrl.experiments.runner import RunOptions, execute
from esdrl.experiments.settings import ES_SETTINGS_VERSION, settings_sha256
from esdrl.storage import atomic
from esdrl.storage.outdir import output_dir, portable_path

__all__ = ["CSV_FIELDS", "AtlasResult", "join_records", "run_atlas"]

#: Columns of atlas.csv.
CSV_FIELDS = (
    "family", "task", "severity", "severity_rank", "severity_value", "policy",
    "policy_success", "policy_env_steps", "controller", "seed", "metric", "final_d2",
    "mean_d2", "min_d2", "success", "off_table", "unstable", "time_to_goal", "t_c",
    "n_handoffs", "steps", "horizon", "config_hash", "wall_s",
)


@dataclass
class AtlasResult:
    out: Path
    records: list[dict[str, Any]]
    comparisons: list[Comparison]
    new_episodes: int
    wall_s: float
    plan: AtlasPlan


_FROM_EPISODE = ("final_d2", "mean_d2", "min_d2", "success", "off_table", "unstable",
                 "time_to_goal", "t_c", "n_handoffs", "steps", "config_hash", "wall_s")


def join_records(plan: AtlasPlan, episodes: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One atlas record per planned row, with its episode's metrics."""
    by_key = {e["key"]: e for e in episodes}
    out = []
    for row in plan.rows:
        e = by_key[row["key"]]
        rec = {k: v for k, v in row.items() if k != "key"}
        rec.update({k: e.get(k) for k in _FROM_EPISODE})
        rec["unstable"] = bool(e.get("unstable", False))
        out.append(rec)
    return out


def _write_records(out: Path, records: Sequence[Mapping[str, Any]]) -> None:
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
    w.writeheader()
    for r in records:
        w.writerow({k: "" if r.get(k) is None else r.get(k) for k in CSV_FIELDS})
    atomic.write_files({out / "atlas.json": json.dumps(list(records), indent=1),
                        out / "atlas.csv": buf.getvalue()})


def _run_history(out: Path) -> list[dict[str, Any]]:
    """Earlier runs into this folder (``run.json`` ``runs``): each one's new episodes and time.

    A resumed or re-rendered atlas keeps the wall-clock of the runs that computed its
    episodes, instead of overwriting it with its own (a re-render computes none). A
    ``run.json`` from before this list existed contributes its one run.
    """
    old = read_run_json(out)
    if old is None:
        return []
    runs = old.get("runs")
    if isinstance(runs, list):
        return [r for r in runs if isinstance(r, dict)]
    if old.get("new_episodes"):
        cfg = old.get("config")
        cfg = cfg if isinstance(cfg, dict) else {}
        return [{"new_episodes": old["new_episodes"],
                 "episodes_wall_s": old.get("episodes_wall_s", 0.0), "jobs": cfg.get("jobs")}]
    return []


def _comparison_json(c: Comparison) -> dict[str, Any]:
    """A heatmap cell as ``comparisons.json`` holds it."""
    return {**c.where, "controller": c.a, **c.numbers(), "successes": c.successes[0],
            "rl_successes": c.successes[1]}


def _dr_json(c: Comparison) -> dict[str, Any]:
    """A DR question's cell as ``dr_comparisons.json`` holds it (win: arm a is better)."""
    return {**c.where, **c.numbers(), "successes": list(c.successes)}


def _score_json(r: ScoreRow) -> dict[str, Any]:
    """A scoreboard line as ``scoreboard.json`` holds it."""
    def num(x: float) -> float | None:
        return x if math.isfinite(x) else None

    return {"controller": r.controller, "cells": dict(r.cells), "wins": dict(r.wins),
            "losses": dict(r.losses), "never_worse": r.never_worse,
            "wins_by_endpoint": dict(r.endpoint_wins or {}),
            "losses_by_endpoint": dict(r.endpoint_losses or {}),
            "own_holm": {"wins": dict(r.own_wins or {}), "losses": dict(r.own_losses or {}),
                         "never_worse": r.never_worse_own,
                         "win_families": list(r.own_win_families or ())},
            "envelope_cells": r.envelope,
            "rl_fail_cells": r.fail_cells, "rl_fail_wins": r.fail_wins,
            "rl_fail_success": num(r.fail_success), "rl_fail_rl_success": num(r.rl_fail_success)}


def _envelope_json(findings: AtlasFindings) -> dict[str, Any]:
    """``envelope.json``: the family's size and, per controller, its envelope's cells."""
    return {"tests": sum(1 for c in findings.pairs if math.isfinite(c.p))
            + sum(1 for c in findings.pairs if math.isfinite(c.p_success)),
            "pairs": len(findings.pairs),
            "controllers": {c: [e.to_dict() for e in cells]
                            for c, cells in findings.envelope.items()}}


def _adaptation_json(findings: AtlasFindings) -> dict[str, Any]:
    """``adaptation.json``: the laws' duels (cells where each side is better) and the
    composed controllers' nominal bit identity."""
    return {"duels": [d.to_dict() for d in findings.duels],
            "nominal_identity": [{"controller": x.controller, "reference": x.reference,
                                  "same": x.same, "episodes": x.n} for x in findings.identity]}


def _warm() -> None:
    """A figure worker's first task: nothing; unpickling it imports this module (matplotlib
    and the figures' code) while the parent is still finding what the records say."""


class _Figures:
    """The atlas's figures: one per family, then a heatmap per task, in ``out/figures``.

    With ``jobs`` > 1 they are drawn on that many spawned worker processes, started (and
    importing matplotlib) at construction, before the findings are computed; each worker
    is handed only what its figure needs and hands back the PNG's bytes (the bytes
    :func:`~esdrl.experiments.palette.save_figure` writes:
    :func:`~esdrl.experiments.palette.png_bytes`), which this process writes atomically
    (the output folder's lock and marker are this process's), while this process writes
    the rest of the write-up. With ``jobs`` = 1 they are drawn here, as before.
    """

    def __init__(self, jobs: int) -> None:
        self.pool: ProcessPoolExecutor | None = None
        if jobs > 1:
            self.pool = ProcessPoolExecutor(max_workers=jobs,
                                            mp_context=mp.get_context("spawn"))
            for _ in range(jobs):  # each submit starts a worker (spawn starts them on demand)
                self.pool.submit(_warm)
        self.todo: list[tuple[Path, Callable[[], Path] | Future[bytes]]] = []

    def draw(self, out: Path, plan: AtlasPlan, findings: AtlasFindings) -> None:
        """Queue (or, without workers, leave for :meth:`paths`) every figure."""
        n_tests = (sum(1 for c in findings.comparisons if math.isfinite(c.p))
                   + sum(1 for c in findings.comparisons if math.isfinite(c.p_success)))
        for f in plan.families:
            path = out / "figures" / f"{f.name}.png"
            if self.pool is None:
                self.todo.append((path, functools.partial(
                    plot_family, findings.cells, f, plan.rungs[f.task], plan.controllers,
                    path)))
            else:
                cells = {k: v for k, v in findings.cells.items() if k[0] == f.name}
                self.todo.append((path, self.pool.submit(
                    family_png, cells, f, plan.rungs[f.task], plan.controllers)))
        for task, rungs in plan.rungs.items():
            fams = [f for f in plan.families if f.task == task]
            if not (findings.variants and fams):
                continue
            path = out / "figures" / f"heatmap-{task}.png"
            if self.pool is None:
                self.todo.append((path, functools.partial(
                    plot_heatmap, findings.comparisons, fams, rungs, findings.variants, path,
                    n_tests=n_tests)))
            else:
                names = {f.name for f in fams}
                mine = [c for c in findings.comparisons if c.where["family"] in names]
                self.todo.append((path, self.pool.submit(
                    heatmap_png, mine, fams, rungs, findings.variants, n_tests=n_tests)))

    def paths(self) -> list[Path]:
        """Every figure written, in order (drawn here now, or written as workers finish)."""
        for path, job in self.todo:
            if isinstance(job, Future):
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic.write_file(path, job.result())
            else:
                job()
        return [p for p, _ in self.todo]

    def close(self) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)


def run_atlas(out: str | Path, cfg: AtlasConfig | None = None, *,
              announce: bool = True, reuse: str | Path | None = None) -> AtlasResult:
    """Run (or resume) the atlas and write records, comparisons, atlas.md and figures.

    ``reuse``: a published ``atlas.csv`` whose episodes are taken instead of run where
    their definition is the plan's (same config hash; :mod:`esdrl.experiments.atlas.reuse`).
    """
    cfg = cfg or AtlasConfig()
    reused: tuple[Path, dict[Any, Any]] | None = None
    if reuse is not None:  # read before the output folder is touched: a bad file costs nothing
        path = Path(reuse).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"reuse {path.name}: no such file ({path.parent})")
        reused = (path, read_atlas_csv(path))
    with output_dir(out, "atlas") as d:  # before any work; refuses folders not ours
        t0 = time.perf_counter()
        plan = plan_atlas(cfg, d)
        config = cfg.to_dict()
        if config.get("ladder"):
            config["ladder"] = portable_path(config["ladder"], d)
        return _run_atlas(d, plan, cfg.run, config, figures=cfg.figures, t0=t0,
                          announce=announce, reuse=reused)


def _run_atlas(out: Path, plan: AtlasPlan, run: RunOptions, config: dict[str, Any], *,
               figures: bool, t0: float, announce: bool,
               reuse: tuple[Path, dict[Any, Any]] | None = None) -> AtlasResult:
    """Run the plan's episodes (as ``run`` says) and write them up; ``config``: for run.json."""
    n_reused = reuse_csv(reuse[0], plan.jobs, out, rows=reuse[1]) if reuse is not None else 0

    def say(done: int) -> None:
        print(describe_plan(plan, run.jobs, done, shared=run.share_prefix), flush=True)

    fresh: set[str] = set()  # the keys this run computes
    episodes, n_new = execute(plan.jobs, out, run,
                              desc="atlas " + ("quick" if plan.quick else "full"),
                              on_start=say if announce else None,
                              on_record=lambda rec: fresh.add(rec["key"]))
    run_s = time.perf_counter() - t0
    by_key = {e["key"]: e for e in episodes}
    check_one_evidence_base((f"{row['task']}/{row['policy']}", by_key[row["key"]]["config"])
                            for row in plan.rows)
    figs = _Figures(run.jobs if figures else 1)  # its workers start while the rest runs
    try:
        return _write_up(out, plan, run, config, figs, episodes=episodes,
                         figures=figures, run_s=run_s, n_new=n_new, fresh=fresh, t0=t0,
                         reuse=reuse, n_reused=n_reused)
    finally:
        figs.close()


def _write_up(out: Path, plan: AtlasPlan, run: RunOptions, config: dict[str, Any],
              figs: _Figures, *, episodes: list[dict[str, Any]],
              figures: bool, run_s: float, n_new: int, fresh: set[str], t0: float,
              reuse: tuple[Path, dict[Any, Any]] | None, n_reused: int) -> AtlasResult:
    """Everything after the episodes: records, findings, JSON files, figures, atlas.md,
    run.json."""
    records = join_records(plan, episodes)
    _write_records(out, records)
    findings = atlas_findings(records, plan.families, plan.rungs, plan.controllers)
    if figures:
        figs.draw(out, plan, findings)
    atomic.write_json(out / "comparisons.json",
                      [_comparison_json(c) for c in findings.comparisons])
    if findings.dr:
        atomic.write_json(out / "dr_comparisons.json", [_dr_json(c) for c in findings.dr])
    atomic.write_json(out / "scoreboard.json", [_score_json(r) for r in findings.scoreboard])
    atomic.write_json(out / "envelope.json", _envelope_json(findings))
    if findings.duels or findings.identity:
        atomic.write_json(out / "adaptation.json", _adaptation_json(findings))
    pngs = figs.paths() if figures else []
    runs = _run_history(out)
    run_entry: dict[str, Any] = {"new_episodes": n_new, "episodes_wall_s": round(run_s, 2),
                                 "jobs": run.jobs}
    if reuse is not None:
        run_entry.update(reused_episodes=n_reused, reused_from=portable_path(reuse[0], out))
    run_entry["finished"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    runs.append(run_entry)
    write_atlas_md(out / "atlas.md", findings, plan, jobs=run.jobs,
                   figures=[p.relative_to(out) for p in pngs], n_records=len(records),
                   episodes_wall_s=run_s, new_episodes=n_new, runs=runs)
    wall = time.perf_counter() - t0
    # (job, record) of the episodes this run computed: execute returns the jobs' order.
    computed = [(j, e) for j, e in zip(plan.jobs, episodes, strict=True) if e["key"] in fresh]
    info = {
        "config": config,
        "rungs": {t: [{**r.to_dict(), "source": portable_path(r.path, out),
                       "sha256": plan.refs[(t, r.name)].sha256,
                       "path": str(Path(plan.refs[(t, r.name)].path).relative_to(out))}
                      for r in rs] for t, rs in plan.rungs.items()},
        "families": [{"name": f.name, "task": f.task, "description": f.description,
                      "settings_key": f.settings_key, "metric": f.metric,
                      "severities": [{"label": s.label, "value": s.value,
                                      "env": s.env.to_dict()} for s in f.severities]}
                     for f in plan.families],
        "seeds": plan.seeds,
        "records": len(records),
        "episodes": len(plan.jobs),
        "new_episodes": n_new,
        "env_steps_planned": plan.env_steps,
        "env_steps_run": int(sum(e["steps"] for e in episodes)),
        "episodes_wall_s": round(run_s, 2),
        "wall_s": round(wall, 2),
        # What this run's own episodes cost, per task and controller (the cost model's unit:
        # seconds per planned step; esdrl.experiments.atlas.cost), beside the model's estimate.
        "cost": {"share_prefix": run.share_prefix,
                 "measured": measured_costs([e for _, e in computed],
                                            {e["key"]: j.env.horizon for j, e in computed}),
                 "estimate_core_s": round(estimate_s([j for j, _ in computed],
                                                     shared=run.share_prefix), 1),
                 "episodes_core_s": round(sum(float(e["wall_s"]) for _, e in computed), 1)},
        "runs": runs,
    }
    write_run_json(out, info, policies={name: ref for (_, name), ref in plan.refs.items()},
                   settings_version=ES_SETTINGS_VERSION, settings_hash=settings_sha256())
    return AtlasResult(out=out, records=records, comparisons=findings.comparisons,
                       new_episodes=n_new, wall_s=wall, plan=plan)
