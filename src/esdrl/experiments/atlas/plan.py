"""What an ``esdrl atlas`` run is, and its plan: the config, the rungs, the jobs, the layout.

:class:`AtlasConfig` says which families, controllers and rungs; :func:`plan_atlas` turns it
into one :class:`~esdrl.experiments.jobs.EpisodeJob` per distinct episode and, for each
record of the atlas, which job gives it. Distinct, because the same episode can appear in
several cells: a controller without a policy (ES-only) runs once per (family, severity,
seed), not once per rung; and the nominal severity of the mass, gain and reversal families
is the same env (the nominal task), run once per controller, rung and seed. A job's
variant is its env spec's digest, so its key (and the resume) does not depend on which
families were asked for. :func:`describe_plan` prints its size and estimated cost
(``esdrl atlas --plan``).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from esdrl.control import (
    BASELINE,
    DEFAULT_REACQUIRE_AFTER,
    REGISTRY,
    controller_names,
    controller_spec,
    default_controllers,
)
from esdrl.experiments.atlas.rungs import policy_rungs, shipped_rung
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.families import (
    Family,
    atlas_families,
    families_on_env,
    select_families,
)
from esdrl.experiments.jobs import EpisodeJob, PolicyRef, snapshot_policy
from esdrl.experiments.recipe import RecipeConfig, refuse_duplicates
from esdrl.experiments.settings import ES_SETTINGS_VERSION, es_params
from esdrl.experiments.store import read_store
from esdrl.rl.ladder import Rung
from esdrl.rl.pretrained import POLICIES_DIR

__all__ = [
    "FULL_SEEDS",
    "QUICK_RUNGS",
    "QUICK_SEEDS",
    "AtlasConfig",
    "AtlasPlan",
    "count_done",
    "describe_plan",
    "plan_atlas",
    "task_rungs",
]

FULL_SEEDS, QUICK_SEEDS = 20, 3
#: Rungs per task in ``--quick``: the weakest, the middle one and the strongest.
QUICK_RUNGS = 3


@dataclass(frozen=True)
class AtlasConfig(RecipeConfig):
    """Settings of one ``atlas`` run (written to ``run.json``); ``seeds`` per cell default to
    20 full, 3 quick."""

    quick: bool = False
    """Fewer seeds, rungs (:data:`QUICK_RUNGS`) and shorter horizons."""
    families: tuple[str, ...] | None = None
    """Families to run (default all, :func:`~esdrl.experiments.families.family_names`)."""
    controllers: tuple[str, ...] = field(default_factory=default_controllers)
    """Default: every registered controller with ``in_atlas`` (a plugin's included, and
    the four composed ones: ``rl+id``, ``es-rescue+id``, ``rl+es-frame``,
    ``es-rescue+es-frame``)."""
    ladder: str | None = None
    """Folder searched for ``rung.json`` (default the package's policies folder)."""
    rungs: tuple[str, ...] | None = None
    """Rung names to run (default every rung found; e.g. ``push-top,push-dr``). A task
    whose rungs are all left out keeps none, so its families must be left out too."""
    reacquire_after: int = DEFAULT_REACQUIRE_AFTER
    figures: bool = True
    env: str | None = None
    """A registered Gymnasium id to run the wrapper shifts on, in place of the task's
    nominal env (:func:`~esdrl.experiments.families.families_on_env`); None: the atlas's
    own envs."""
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    """``gym.make`` keywords of ``env`` (only with ``env``)."""
    env_task: str | None = None
    """The task of ``env`` when esdrl does not know it (``push`` or ``pick-and-place``)."""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        refuse_duplicates(self, ("families", "controllers", "rungs"), "a cell would count twice")
        bad = [c for c in self.controllers if c not in REGISTRY]
        if bad:
            raise ValueError(f"controllers {bad} unknown; known: {list(controller_names())}")
        if BASELINE not in self.controllers:
            raise ValueError(f"controllers must include {BASELINE!r} (the atlas compares with "
                             f"it), got {list(self.controllers)}")
        if self.ladder is not None and not str(self.ladder).strip():
            raise ValueError("ladder '': name a folder (or None for the shipped policies)")
        if self.rungs is not None and not self.rungs:
            raise ValueError("rungs must name at least one rung (or be None for all)")
        if not isinstance(self.env_kwargs, Mapping):
            raise ValueError(f"env_kwargs must be a mapping of gym.make keywords, got "
                             f"{self.env_kwargs!r}")
        if self.env is None and (self.env_kwargs or self.env_task is not None):
            raise ValueError(f"env_kwargs {dict(self.env_kwargs)!r} / env_task "
                             f"{self.env_task!r} given without env: name the Gymnasium id")
        if self.env is not None:
            from esdrl.envs.registry import check_env_kwargs, env_task

            env_task(self.env, self.env_task)  # a known id and a task, before any work
            check_env_kwargs(self.env, self.env_kwargs, f"env_kwargs {dict(self.env_kwargs)}")
        super().__post_init__()  # the size, before any work

    def default_seeds(self) -> int:
        return QUICK_SEEDS if self.quick else FULL_SEEDS


def _spec_id(env: EnvSpec) -> str:
    blob = json.dumps(env.to_dict(), sort_keys=True, separators=(",", ":"))
    return f"{env.name}#{hashlib.sha256(blob.encode()).hexdigest()[:10]}"


def task_rungs(task: str, cfg: AtlasConfig) -> list[Rung]:
    """The rungs the run uses for ``task``: every one found (quick: the weakest, middle and
    top nominal rungs, and every domain-randomised one); the shipped policy alone, of
    unmeasured success, when no ``rung.json`` exists yet."""
    root = Path(cfg.ladder) if cfg.ladder else POLICIES_DIR
    rungs = policy_rungs(task, root)
    if not rungs and cfg.ladder is not None:  # never the shipped policy in its place
        raise ValueError(f"ladder {cfg.ladder!r}: no rung.json of task {task!r} under it; "
                         f"add rungs, or leave out the {task} families (--families)")
    rungs = rungs or [shipped_rung(task)]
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
    """The run as its config makes it: its jobs, each record's job, controllers, seeds, env."""

    families: list[Family]
    rungs: dict[str, list[Rung]]
    refs: dict[tuple[str, str], PolicyRef]
    jobs: list[EpisodeJob]
    rows: list[dict[str, Any]]
    """Per atlas record: family, severity, policy, controller, seed, ... and ``key``."""
    controllers: tuple[str, ...]
    seeds: list[int]
    quick: bool
    env: str | None
    """``ID {kwargs}``: the env the shifts are on, or None for the atlas's own envs."""

    @property
    def env_steps(self) -> int:
        return sum(j.env.horizon for j in self.jobs)


def _all(cfg: AtlasConfig) -> AtlasConfig:
    return replace(cfg, rungs=None)


def plan_atlas(cfg: AtlasConfig, out: Path) -> AtlasPlan:
    """Families, rungs (snapshotted into ``out/policies``), jobs and record layout."""
    # --quick runs the quick families; a family it names is run whether quick or not.
    fams = select_families(cfg.families, atlas_families(quick=cfg.quick,
                                                        max_horizon=cfg.max_horizon,
                                                        every=cfg.families is not None))
    if cfg.env is not None:
        fams = families_on_env(fams, cfg.env, cfg.env_kwargs, task=cfg.env_task)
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
    seeds = cfg.eval_seeds()
    jobs: dict[str, EpisodeJob] = {}
    rows: list[dict[str, Any]] = []
    for fam in fams:
        for rank, sev in enumerate(fam.severities):
            for c in cfg.controllers:
                spec = controller_spec(c)
                params = es_params(fam.settings_key, c) if spec.takes_params else None
                for rung in rungs[fam.task] if spec.needs_policy else [None]:
                    ref = refs[(fam.task, rung.name)] if rung is not None else None
                    for s in seeds:
                        job = EpisodeJob(
                            experiment="atlas", variant=_spec_id(sev.env), task=fam.task,
                            env=sev.env, controller=c, seed=s, params=params,
                            reacquire_after=cfg.reacquire_after if spec.reacquires else None,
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
    kw = f" {json.dumps(dict(cfg.env_kwargs), sort_keys=True)}" if cfg.env_kwargs else ""
    return AtlasPlan(families=fams, rungs=rungs, refs=refs, jobs=list(jobs.values()),
                     rows=rows, controllers=tuple(cfg.controllers), seeds=seeds,
                     quick=cfg.quick, env=None if cfg.env is None else f"{cfg.env}{kw}")


def count_done(plan: AtlasPlan, folder: Path) -> int:
    """How many of the plan's distinct episodes ``folder``'s store already holds (read only;
    0 without a store). Keys hash the policies' content, not where they were snapshotted,
    so a plan made in another folder counts the same."""
    have = read_store(folder)
    return sum(1 for j in plan.jobs if j.key() in have)


def describe_plan(plan: AtlasPlan, workers: int, done: int = 0, *,
                  shared: bool = True) -> str:
    """The plan's size and its estimated cost on ``workers`` processes, printed before the
    run: the measured cost model's (:mod:`esdrl.experiments.atlas.cost`) core-time of the
    plan's episodes, times the share still to run, with prefix sharing on (``shared``) or
    every episode from reset."""
    from esdrl.experiments.atlas.cost import cost_model, estimate_s

    n_rows, n_jobs, steps = len(plan.rows), len(plan.jobs), plan.env_steps
    model = cost_model()
    left = (n_jobs - done) / n_jobs if n_jobs else 0.0
    core_min = estimate_s(plan.jobs, model, shared=shared) * left / 60.0
    rungs = "; ".join(f"{t}: {', '.join(r.name for r in rs)}" for t, rs in plan.rungs.items())
    on_env = f"  on env {plan.env} (in place of the task's nominal env)\n" if plan.env else ""
    how = "prefix sharing" if shared else "every episode from reset"
    return (
        f"atlas plan: {len(plan.families)} families, "
        f"{sum(len(f.severities) for f in plan.families)} severities, "
        f"{len(plan.controllers)} controllers, {len(plan.seeds)} seeds; rungs {rungs}\n"
        f"  families: {', '.join(f.name for f in plan.families)}\n"
        f"{on_env}"
        f"  controllers: {', '.join(plan.controllers)}\n"
        f"  {n_rows} records from {n_jobs} distinct episodes ({done} already done), "
        f"at most {steps:,} env steps: about {core_min:.0f} core-min by the cost model "
        f"({how}; {model.measured}), {core_min / workers:.0f} min with {workers} "
        f"worker(s) on idle cores, then the write-up and figures"
    )
