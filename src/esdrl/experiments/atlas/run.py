"""``esdrl atlas``: every controller x policy rung x shift family x severity x seed.

>>> from esdrl.experiments.atlas import AtlasConfig, run_atlas   # doctest: +SKIP
>>> res = run_atlas("atlas", AtlasConfig(quick=True, jobs=2))    # doctest: +SKIP

A thin recipe on the execution layer (:mod:`esdrl.experiments.runner`): it hands the runner
one :class:`~esdrl.experiments.runner.EpisodeJob` per distinct episode and reads the records
back. Distinct, because the same episode can appear in several cells: ES-only uses no
policy, so it runs once per (family, severity, seed), not once per rung; and the nominal
severity of the mass, gain and reversal families is the same env (the nominal task), run
once per controller, rung and seed. A job's variant is its env spec's digest, so its key
(and the resume) does not depend on which families were asked for.

Writes into ``out``: ``episodes.jsonl`` (the runner's resumable store: a rerun skips the
episodes it holds), ``atlas.json`` and ``atlas.csv`` (one record per episode and cell),
``comparisons.json`` (every paired ES-DRL-variant-minus-RL cell, Holm-adjusted),
``dr_comparisons.json`` (where a task has a domain-randomised rung: the DR questions of
:mod:`esdrl.experiments.atlas.dr`),
``atlas.md``, ``figures/`` (see :mod:`esdrl.experiments.atlas.figures`), ``policies/``
(snapshots of the rungs used) and ``run.json`` (config, rungs, plan and wall-clock).
Workers are spawned processes: a script calling :func:`run_atlas` with ``jobs > 1`` needs
the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from esdrl.control import CONTROLLERS, DEFAULT_REACQUIRE_AFTER
from esdrl.experiments.atlas.families import Family, atlas_families, select_families
from esdrl.experiments.atlas.ladder import Rung, policy_rungs, shipped_rung
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.runner import (
    EpisodeJob,
    PolicyRef,
    check_backend,
    check_run_size,
    execute,
    snapshot_policy,
)
from esdrl.experiments.settings import ES_SETTINGS_VERSION, es_params
from esdrl.experiments.specs import eval_seeds
from esdrl.outdir import claim_output_dir
from esdrl.rl.pretrained import POLICIES_DIR

__all__ = [
    "CSV_FIELDS",
    "FULL_SEEDS",
    "QUICK_RUNGS",
    "QUICK_SEEDS",
    "STEP_COST_S",
    "AtlasConfig",
    "AtlasPlan",
    "AtlasResult",
    "es_drl_variants",
    "plan_atlas",
    "run_atlas",
]

FULL_SEEDS, QUICK_SEEDS = 20, 3
#: Rungs per task in ``--quick``: the weakest, the middle one and the strongest.
QUICK_RUNGS = 3
#: CPU cost of one env step with a controller on one core of the project machine (seconds),
#: for the plan's estimate: 0.69 (ES-only) to 0.86 ms (RL-only) measured by
#: ``benchmarks/atlas_cost.py``; a machine shared with other work takes longer.
STEP_COST_S = 0.9e-3

#: Columns of atlas.csv.
CSV_FIELDS = (
    "family", "task", "severity", "severity_rank", "severity_value", "policy",
    "policy_success", "policy_env_steps", "controller", "seed", "metric", "final_d2",
    "mean_d2", "min_d2", "success", "off_table", "unstable", "time_to_goal", "t_c",
    "n_handoffs", "steps", "horizon", "config_hash", "wall_s",
)


def uses_policy(controller: str) -> bool:
    """The runner's rule: every controller but ES-only runs the policy."""
    return controller != "es"


def uses_es(controller: str) -> bool:
    """The runner's rule: every controller but RL-only runs ES."""
    return controller != "rl"


def es_drl_variants(controllers: Sequence[str]) -> list[str]:
    """The controllers that use both the policy and ES (compared with RL in the atlas)."""
    return [c for c in controllers if uses_policy(c) and uses_es(c)]


@dataclass(frozen=True)
class AtlasConfig:
    """Settings of one ``atlas`` run (written to ``run.json``)."""

    quick: bool = False
    """Fewer seeds, rungs (:data:`QUICK_RUNGS`) and shorter horizons."""
    seeds: int | None = None
    """Seeds per cell; default 20 (full) or 3 (quick)."""
    families: tuple[str, ...] | None = None
    """Families to run (default all, :data:`~esdrl.experiments.atlas.families.FAMILIES`)."""
    controllers: tuple[str, ...] = CONTROLLERS
    ladder: str | None = None
    """Folder searched for ``rung.json`` (default the package's policies folder)."""
    rungs: tuple[str, ...] | None = None
    """Rung names to run (default every rung found; e.g. ``push-top,push-dr``). A task
    whose rungs are all left out keeps none, so its families must be left out too."""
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
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad:
            raise ValueError(f"controllers {bad} unknown; known: {list(CONTROLLERS)}")
        if "rl" not in self.controllers:
            raise ValueError(f"controllers must include 'rl' (the atlas compares with it), "
                             f"got {list(self.controllers)}")
        check_run_size(self.jobs, self.seeds, self.max_horizon)
        check_backend(self.backend, self.address)
        if self.rungs is not None and not self.rungs:
            raise ValueError("rungs must name at least one rung (or be None for all)")

    @property
    def n_seeds(self) -> int:
        if self.seeds is not None:
            return self.seeds
        return QUICK_SEEDS if self.quick else FULL_SEEDS

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        del d["address"]  # a machine's, like an absolute path
        return d


def _spec_id(env: EnvSpec) -> str:
    blob = json.dumps(env.to_dict(), sort_keys=True, separators=(",", ":"))
    return f"{env.name}#{hashlib.sha256(blob.encode()).hexdigest()[:10]}"


def task_rungs(task: str, cfg: AtlasConfig) -> list[Rung]:
    """The rungs the run uses for ``task``: every one found (quick: the weakest, middle and
    top nominal rungs, and every domain-randomised one); the shipped policy alone, of
    unmeasured success, when no ``rung.json`` exists yet."""
    root = Path(cfg.ladder) if cfg.ladder else POLICIES_DIR
    rungs = policy_rungs(task, root) or [shipped_rung(task)]
    if cfg.rungs is not None:
        rungs = [r for r in rungs if r.name in cfg.rungs]
        if not rungs:
            raise ValueError(f"rungs {list(cfg.rungs)}: none is a rung of task {task!r}; "
                             f"leave out its families or name one of its rungs")
    nominal = [r for r in rungs if r.kind == "nominal"]
    if cfg.quick and len(nominal) > QUICK_RUNGS:
        keep = {r.name for r in (nominal[0], nominal[len(nominal) // 2], nominal[-1])}
        rungs = [r for r in rungs if r.name in keep or r.kind == "dr"]
    return rungs


@dataclass
class AtlasPlan:
    """The jobs to run and, for each record of the atlas, which job gives it."""

    families: list[Family]
    rungs: dict[str, list[Rung]]
    refs: dict[tuple[str, str], PolicyRef]
    jobs: list[EpisodeJob]
    rows: list[dict[str, Any]]
    """Per atlas record: family, severity, policy, controller, seed, ... and ``key``."""

    @property
    def env_steps(self) -> int:
        return sum(j.env.horizon for j in self.jobs)


def _all(cfg: AtlasConfig) -> AtlasConfig:
    return replace(cfg, rungs=None)


def plan_atlas(cfg: AtlasConfig, out: Path) -> AtlasPlan:
    """Families, rungs (snapshotted into ``out/policies``), jobs and record layout."""
    fams = select_families(cfg.families, atlas_families(quick=cfg.quick,
                                                        max_horizon=cfg.max_horizon))
    tasks: list[str] = sorted({f.task for f in fams})
    rungs: dict[str, list[Rung]] = {t: task_rungs(t, cfg) for t in tasks}
    if cfg.rungs is not None:
        found = {r.name for rs in rungs.values() for r in rs}
        unknown = [n for n in cfg.rungs if n not in found]
        if unknown:
            raise ValueError(f"rungs {unknown}: not a rung of the families' tasks; found: "
                             f"{sorted(r.name for t in tasks for r in task_rungs(t, _all(cfg)))}")
    refs: dict[tuple[str, str], PolicyRef] = {
        (t, r.name): snapshot_policy(t, r.path, out / "policies") for t in tasks for r in rungs[t]
    }
    seeds = eval_seeds(cfg.n_seeds)
    jobs: dict[str, EpisodeJob] = {}
    rows: list[dict[str, Any]] = []
    for fam in fams:
        for rank, sev in enumerate(fam.severities):
            for c in cfg.controllers:
                params = es_params(fam.settings_key, c) if uses_es(c) else None
                for rung in rungs[fam.task] if uses_policy(c) else [None]:
                    ref = refs[(fam.task, rung.name)] if rung is not None else None
                    for s in seeds:
                        job = EpisodeJob(
                            experiment="atlas", variant=_spec_id(sev.env), task=fam.task,
                            env=sev.env, controller=c, seed=s, params=params,
                            reacquire_after=cfg.reacquire_after
                            if c == "es-drl-reacquire" else None,
                            policy=ref, settings_version=ES_SETTINGS_VERSION,
                            extra=cfg.extra,
                        )
                        key = job.key()
                        jobs.setdefault(key, job)
                        rows.append({
                            "family": fam.name, "task": fam.task, "severity": sev.label,
                            "severity_rank": rank, "severity_value": sev.value,
                            "policy": rung.name if rung is not None else "none",
                            "policy_success": rung.success if rung is not None else None,
                            "policy_env_steps": rung.env_steps if rung is not None else None,
                            "controller": c, "seed": s, "metric": fam.metric,
                            "horizon": sev.env.horizon, "key": key,
                        })
    return AtlasPlan(families=fams, rungs=rungs, refs=refs, jobs=list(jobs.values()),
                     rows=rows)


def describe_plan(plan: AtlasPlan, cfg: AtlasConfig, done: int = 0) -> str:
    """The plan's size and its estimated cost, for printing before the run."""
    n_rows, n_jobs, steps = len(plan.rows), len(plan.jobs), plan.env_steps
    core_min = steps * STEP_COST_S / 60.0
    rungs = "; ".join(f"{t}: {', '.join(r.name for r in rs)}" for t, rs in plan.rungs.items())
    return (
        f"atlas plan: {len(plan.families)} families, "
        f"{sum(len(f.severities) for f in plan.families)} severities, "
        f"{len(cfg.controllers)} controllers, {cfg.n_seeds} seeds; rungs {rungs}\n"
        f"  {n_rows} records from {n_jobs} distinct episodes ({done} already done), "
        f"at most {steps:,} env steps: about {core_min:.0f} core-min at "
        f"{STEP_COST_S * 1e3:.1f} ms/step, {core_min / cfg.jobs:.0f} min with "
        f"{cfg.jobs} worker(s) on idle cores (less if blocks leave the table early)"
    )


@dataclass
class AtlasResult:
    out: Path
    records: list[dict[str, Any]]
    comparisons: list[Any]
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
    (out / "atlas.json").write_text(json.dumps(list(records), indent=1))
    with (out / "atlas.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(CSV_FIELDS), extrasaction="ignore")
        w.writeheader()
        for r in records:
            w.writerow({k: "" if r.get(k) is None else r.get(k) for k in CSV_FIELDS})


def _run_history(path: Path) -> list[dict[str, Any]]:
    """Earlier runs into this folder (``run.json`` ``runs``): each one's new episodes and time.

    A resumed or re-rendered atlas keeps the wall-clock of the runs that computed its
    episodes, instead of overwriting it with its own (a re-render computes none). A
    ``run.json`` from before this list existed contributes its one run.
    """
    if not path.is_file():
        return []
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return []
    if not isinstance(old, dict):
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


def run_atlas(out: str | Path, cfg: AtlasConfig | None = None, *,
              announce: bool = True) -> AtlasResult:
    """Run (or resume) the atlas and write records, comparisons, atlas.md and figures."""
    from esdrl.experiments.atlas.compare import compare_cells
    from esdrl.experiments.atlas.dr import dr_comparisons
    from esdrl.experiments.atlas.writeup import write_atlas_md
    from esdrl.experiments.runner import read_jsonl

    cfg = cfg or AtlasConfig()
    out = claim_output_dir(out, "atlas")  # before any work; refuses folders not ours
    t0 = time.perf_counter()
    plan = plan_atlas(cfg, out)
    if announce:
        have = {r["key"] for r in read_jsonl(out / "episodes.jsonl")}
        print(describe_plan(plan, cfg, sum(1 for j in plan.jobs if j.key() in have)),
              flush=True)
    episodes, n_new = execute(plan.jobs, out, n_jobs=cfg.jobs, progress=cfg.progress,
                              desc="atlas " + ("quick" if cfg.quick else "full"),
                              backend=cfg.backend, address=cfg.address)
    run_s = time.perf_counter() - t0
    records = join_records(plan, episodes)
    _write_records(out, records)
    variants = es_drl_variants(cfg.controllers)
    comparisons = compare_cells(records, variants, {f.name: f.metric for f in plan.families})
    (out / "comparisons.json").write_text(
        json.dumps([c.to_dict() for c in comparisons], indent=1))
    dr = dr_comparisons(records, plan.families, plan.rungs)
    if dr:
        (out / "dr_comparisons.json").write_text(json.dumps([c.to_dict() for c in dr], indent=1))
    figures: list[Path] = []
    if cfg.figures:
        from esdrl.experiments.atlas.figures import plot_family, plot_heatmap

        for fam in plan.families:
            figures.append(plot_family(records, fam, plan.rungs[fam.task], cfg.controllers,
                                       out / "figures" / f"{fam.name}.png"))
        n_tests = sum(1 for c in comparisons if math.isfinite(c.p))
        for task, rungs in plan.rungs.items():
            fams = [f for f in plan.families if f.task == task]
            if variants and fams:
                figures.append(plot_heatmap(comparisons, fams, rungs, variants,
                                            out / "figures" / f"heatmap-{task}.png",
                                            n_tests=n_tests))
    runs = _run_history(out / "run.json")
    runs.append({"new_episodes": n_new, "episodes_wall_s": round(run_s, 2), "jobs": cfg.jobs,
                 "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    write_atlas_md(out / "atlas.md", records=records, comparisons=comparisons,
                   families=plan.families, rungs=plan.rungs, cfg=cfg,
                   figures=[p.relative_to(out) for p in figures],
                   n_episodes=len(plan.jobs), episodes_wall_s=run_s, new_episodes=n_new,
                   runs=runs)
    wall = time.perf_counter() - t0
    from esdrl.experiments.reproduce import portable_path

    config = cfg.to_dict()
    if config.get("ladder"):
        config["ladder"] = portable_path(config["ladder"], out)
    run_info = {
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
        "seeds": eval_seeds(cfg.n_seeds),
        "records": len(records),
        "episodes": len(plan.jobs),
        "new_episodes": n_new,
        "env_steps_planned": plan.env_steps,
        "env_steps_run": int(sum(e["steps"] for e in episodes)),
        "episodes_wall_s": round(run_s, 2),
        "wall_s": round(wall, 2),
        "runs": runs,
    }
    (out / "run.json").write_text(json.dumps(run_info, indent=1))
    return AtlasResult(out=out, records=records, comparisons=comparisons, new_episodes=n_new,
                       wall_s=wall, plan=plan)
