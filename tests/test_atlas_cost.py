"""The atlas's cost model (:mod:`esdrl.experiments.atlas.cost`): one measured model behind
every estimate, checked against the arithmetic it claims and against today's plans."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from esdrl.experiments.atlas.cost import (
    CostModel,
    cost_model,
    estimate_s,
    measured_costs,
    plan_minutes,
)
from esdrl.experiments.atlas.plan import AtlasConfig, describe_plan, plan_atlas


def _model(**plans: Any) -> CostModel:
    col = {"push": {"rl": 1e-3, "es-drl": 2e-3}, "pick-and-place": {"rl": 3e-3}}
    return CostModel(per_step_s={"shared": col, "from_reset": {
        t: {c: 2 * s for c, s in by.items()} for t, by in col.items()}},
        measured="test", plans=plans)


def test_the_committed_model_loads_and_covers_every_default_controller() -> None:
    from esdrl.control import default_controllers

    m = cost_model()
    for col in ("shared", "from_reset"):
        for task in ("push", "pick-and-place"):
            assert set(default_controllers()) <= set(m.per_step_s[col][task])
    assert m.measured


def test_the_help_quotes_the_plans_of_today(tmp_path: Path) -> None:
    """The plan sizes the model's estimates were made for are today's default plans (else
    the model must be measured again: python benchmarks/atlas_cost.py --write), and the
    estimate it stores is the model's arithmetic on them."""
    m = cost_model()
    for name, cfg in (("quick", AtlasConfig(quick=True)), ("full", AtlasConfig())):
        plan = plan_atlas(cfg, tmp_path / name)
        stored = m.plans[name]
        assert (stored["episodes"], stored["planned_steps"]) == (len(plan.jobs),
                                                                 plan.env_steps), name
        assert stored["core_s"] == pytest.approx(estimate_s(plan.jobs, m), abs=0.1)
    minutes = m.plans["quick"]["core_s"] / 120
    assert plan_minutes("quick", 2, m) == f"episodes about {minutes:.0f} min on 2 idle cores"


def test_estimate_is_planned_steps_times_the_step_cost(tmp_path: Path) -> None:
    plan = plan_atlas(AtlasConfig(quick=True, families=("push-mass",),
                                  controllers=("rl", "es-drl", "es-rescue")), tmp_path)
    m = _model()
    want = sum(j.env.horizon * {"rl": 1e-3, "es-drl": 2e-3, "es-rescue": 2e-3}[j.controller]
               for j in plan.jobs)  # es-rescue, unmeasured: the dearest of its task
    assert estimate_s(plan.jobs, m) == pytest.approx(want)
    assert estimate_s(plan.jobs, m, shared=False) == pytest.approx(2 * want)
    text = describe_plan(plan, 2, shared=True)
    assert "by the cost model" in text and cost_model().measured in text


def test_measured_costs_sum_what_the_records_computed() -> None:
    recs = [{"key": "a", "task": "push", "controller": "rl", "wall_s": 0.2, "steps": 40},
            {"key": "b", "task": "push", "controller": "rl", "wall_s": 0.4, "steps": 50},
            {"key": "c", "task": "push", "controller": "rl", "steps": 50}]  # reused: no wall_s
    got = measured_costs(recs, {"a": 50, "b": 50, "c": 50})
    assert got == {"push": {"rl": {"wall_s": 0.6, "planned_steps": 100, "steps": 90,
                                   "s_per_planned_step": pytest.approx(0.006)}}}


@pytest.mark.parametrize("bad, match", [
    ({"per_step_s": {"shared": {}}}, "per_step_s must hold"),
    ({"per_step_s": {"shared": {"push": {"rl": -1}}, "from_reset": {}}},
     r"per_step_s\['shared'\]\['push'\]\['rl'\] must be seconds > 0, got -1"),
    ({"per_step_s": {"shared": {"push": {}}, "from_reset": {}}}, "must map controller"),
])
def test_a_bad_model_file_is_refused_naming_the_field(bad: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        CostModel.from_dict(bad)


def test_round_trip_and_unknown_task() -> None:
    m = _model(quick={"episodes": 1.0, "planned_steps": 2.0, "core_s": 3.0})
    assert CostModel.from_dict(m.to_dict()) == m
    with pytest.raises(ValueError, match="no task 'lift'"):
        m.step_s("lift", "rl")
    assert plan_minutes("full", 2, replace(m, plans={})) == "(not measured)"
