"""What an atlas costs: one measured cost model, per task and controller, for every estimate.

The model (``cost_model.json`` beside this module) holds, for each task and controller, the
seconds one *planned* env step costs on one idle core: the summed ``wall_s`` of a measured
run's records divided by their planned steps (horizons), so episodes that end early (a
block off the table) and the steps a controller shares with the policy's episode
(:mod:`esdrl.experiments.prefix`) are in it as they happen. Two columns: ``shared`` (the
default run, prefix sharing on) and ``from_reset`` (``--no-share-prefix``). With sharing,
the policy's own episode (RL-only, the trunk) carries the env steps it shares, and every
other controller only what it computes alone.

:func:`estimate_s` is what ``esdrl atlas --plan``, the atlas's announcement and its
``--help`` derive their times from: the core-seconds of the jobs still to run, divided by
the workers by the caller. ``benchmarks/atlas_cost.py --write`` measures the model on
:data:`BENCHMARK_SUBSET` (every controller, both tasks, all rungs) and rewrites the file;
each atlas run records its own measured costs in ``run.json`` (``cost``), by
:func:`measured_costs`, so an estimate can be checked against what a run took.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from esdrl.experiments.jobs import EpisodeJob

__all__ = [
    "BENCHMARK_SUBSET",
    "COST_MODEL_FILE",
    "CostModel",
    "cost_model",
    "estimate_s",
    "measured_costs",
    "plan_minutes",
]

COST_MODEL_FILE = Path(__file__).with_name("cost_model.json")
#: The fixed subset of the full atlas the model is measured on (``esdrl atlas --families
#: ... --seeds 2``): both tasks, every controller and rung, a nominal-plus-mass family, a
#: frame reversal and a moving goal or friction band per task.
BENCHMARK_SUBSET: dict[str, Any] = {
    "families": ("push-mass", "push-reverse-xy", "push-far-friction",
                 "pnp-mass", "pnp-reverse-xy", "pnp-track-speed"),
    "seeds": 2,
}
_COLUMNS = ("shared", "from_reset")


@dataclass(frozen=True)
class CostModel:
    """Seconds per planned env step on one idle core, by column, task and controller."""

    per_step_s: Mapping[str, Mapping[str, Mapping[str, float]]]
    """``{"shared" | "from_reset": {task: {controller: s}}}``."""
    measured: str
    """When and how it was measured (date, command, machine's matmul rate)."""
    plans: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    """The default plans as they were when it was measured, by name (``quick``, ``full``):
    ``episodes``, ``planned_steps`` and ``core_s`` (the estimate, prefix sharing on); what
    ``esdrl atlas --help`` quotes (``tests/test_atlas_cost.py`` checks they are today's)."""

    def step_s(self, task: str, controller: str, *, shared: bool = True) -> float:
        """One planned step's cost; a controller the model has not measured (a plugin's)
        costs the dearest measured controller of its task."""
        col = self.per_step_s["shared" if shared else "from_reset"]
        if task not in col:
            raise ValueError(f"the cost model has no task {task!r} (it has {sorted(col)}): "
                             "refresh it with benchmarks/atlas_cost.py --write")
        by = col[task]
        return float(by.get(controller, max(by.values())))

    def to_dict(self) -> dict[str, Any]:
        return {"per_step_s": {c: {t: dict(v) for t, v in col.items()}
                               for c, col in self.per_step_s.items()},
                "measured": self.measured,
                "plans": {n: dict(p) for n, p in self.plans.items()}}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "cost model") -> CostModel:
        per = d.get("per_step_s") if isinstance(d, Mapping) else None
        if not isinstance(per, Mapping) or sorted(per) != sorted(_COLUMNS):
            raise ValueError(f"{source}: per_step_s must hold {list(_COLUMNS)}")
        out: dict[str, dict[str, dict[str, float]]] = {}
        for col, tasks in per.items():
            if not isinstance(tasks, Mapping):
                raise ValueError(f"{source}: per_step_s[{col!r}] must map task -> controller")
            out[col] = {}
            for task, by in tasks.items():
                if not isinstance(by, Mapping) or not by:
                    raise ValueError(f"{source}: per_step_s[{col!r}][{task!r}] must map "
                                     "controller -> seconds")
                for c, s in by.items():
                    if isinstance(s, bool) or not isinstance(s, int | float) or not s > 0:
                        raise ValueError(f"{source}: per_step_s[{col!r}][{task!r}][{c!r}] "
                                         f"must be seconds > 0, got {s!r}")
                out[col][task] = {c: float(s) for c, s in by.items()}
        plans = d.get("plans", {})
        if not isinstance(plans, Mapping) or not all(
                isinstance(p, Mapping) and all(isinstance(p.get(k), int | float)
                                               for k in ("episodes", "planned_steps", "core_s"))
                for p in plans.values()):
            raise ValueError(f"{source}: plans must map a name to episodes, planned_steps "
                             "and core_s")
        return cls(per_step_s=out, measured=str(d.get("measured", "")),
                   plans={n: {k: float(p[k]) for k in ("episodes", "planned_steps", "core_s")}
                          for n, p in plans.items()})


def plan_minutes(name: str, workers: int, model: CostModel | None = None) -> str:
    """``"episodes about N min on W idle cores"`` for a default plan (``quick``, ``full``)
    as the model saw it (the write-up and figures come after them); ``"(not measured)"``
    when it has none."""
    m = model or cost_model()
    p = m.plans.get(name)
    if p is None:
        return "(not measured)"
    return f"episodes about {p['core_s'] / 60 / workers:.0f} min on {workers} idle cores"


def cost_model(path: Path = COST_MODEL_FILE) -> CostModel:
    """The committed cost model (JSON; read, never executed)."""
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"cost model {path.name}: cannot read it ({err})") from None
    return CostModel.from_dict(raw, source=f"cost model {path.name}")


def estimate_s(jobs: Iterable[EpisodeJob], model: CostModel | None = None, *,
               shared: bool = True) -> float:
    """Core-seconds the ``jobs`` cost by the model: planned steps times the step cost of
    their task and controller."""
    m = model or cost_model()
    return sum(j.env.horizon * m.step_s(j.task, j.controller, shared=shared) for j in jobs)


def measured_costs(records: Sequence[Mapping[str, Any]], horizon: Mapping[str, int]
                   ) -> dict[str, dict[str, dict[str, float]]]:
    """Per task and controller, what the ``records`` computed cost: their summed ``wall_s``,
    planned steps (``horizon``: key -> the job's horizon), steps run, and seconds per
    planned step (the model's unit). Records without ``wall_s`` (reused ones) are left out."""
    acc: dict[tuple[str, str], list[float]] = {}
    for r in records:
        if "wall_s" not in r or r["key"] not in horizon:
            continue
        a = acc.setdefault((str(r["task"]), str(r["controller"])), [0.0, 0.0, 0.0])
        a[0] += float(r["wall_s"])
        a[1] += horizon[r["key"]]
        a[2] += float(r.get("steps", 0))
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (task, c), (wall, planned, ran) in sorted(acc.items()):
        out.setdefault(task, {})[c] = {
            "wall_s": round(wall, 3), "planned_steps": int(planned), "steps": int(ran),
            "s_per_planned_step": wall / planned if planned else 0.0}
    return out
