"""The atlas's domain-randomisation screen (esdrl.experiments.atlas.claims) on synthetic records,
and DR rungs in a quick and a tiny atlas (rung.json's DR marker: tests/test_ladder.py).
Oracles: SciPy's paired t-test and Holm's rule written out for the smallest p; the generated
sentences are checked word for word on known cells."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _helpers import _rung_dir
from scipy import stats

from esdrl.experiments.atlas import AtlasConfig, atlas_families
from esdrl.experiments.atlas.claims import atlas_findings, dr_comparisons
from esdrl.experiments.atlas.plan import AtlasPlan, task_rungs
from esdrl.experiments.atlas.rungs import top_nominal
from esdrl.experiments.atlas.writeup import dr_blocks, dr_sentence, write_atlas_md
from esdrl.experiments.document import render_markdown
from esdrl.experiments.runner import RunOptions
from esdrl.rl.ladder import Rung

N = 20
FAMS = [f for f in atlas_families() if f.name == "push-mass"]
RANGES = {"friction": (0.5, 5.0), "mass": (1.0, 10.0), "gain": (0.25, 1.0)}


def _rung(name: str, success: float, kind: str = "nominal") -> Rung:
    return Rung("push", name, success, (success - 0.03, min(1.0, success + 0.03)), 200, 0,
                1000, "", Path("."), kind=kind, randomize=RANGES if kind == "dr" else None)


#: The DR rung has the highest nominal success: the "top" must still be the nominal one.
RUNGS = {"push": [_rung("push-weak", 0.3), _rung("push-top", 0.95), _rung("push-dr", 0.97, "dr")]}


def _records() -> tuple[list[dict[str, Any]], dict[tuple[str, str, str], np.ndarray]]:
    """final_d2 per (severity, controller, policy) over N seeds, with known outcomes:

    x1 all arms alike; x3 RL on DR far better than ES-DRL on top; x10 ES-DRL on top far
    better than RL on DR; x30 ES-DRL on DR far better than RL on DR. The weak rung is
    terrible everywhere (it must not be used as the top)."""
    rng = np.random.default_rng(0)
    noise = rng.uniform(0.15, 0.25, N)
    good = rng.uniform(0.01, 0.03, N)
    arms = {("es-drl", "push-top"): noise, ("rl", "push-top"): noise,
            ("rl", "push-dr"): noise, ("es-drl", "push-dr"): noise}
    table: dict[tuple[str, str, str], np.ndarray] = {}
    for sev in ("x1", "x3", "x10", "x30"):
        for (c, p), v in arms.items():
            table[(sev, c, p)] = v
        for c in ("rl", "es-drl"):
            table[(sev, c, "push-weak")] = np.full(N, 0.3)
    table[("x3", "rl", "push-dr")] = good
    table[("x10", "es-drl", "push-top")] = good
    table[("x30", "es-drl", "push-dr")] = good
    recs = [{"family": "push-mass", "severity": sev, "controller": c, "policy": p, "seed": i,
             "final_d2": float(v[i]), "success": bool(v[i] <= 0.05)}
            for (sev, c, p), v in table.items() for i in range(N)]
    return recs, table


def test_top_nominal_skips_dr_rungs_even_when_they_score_higher() -> None:
    top = top_nominal(RUNGS["push"])
    assert top is not None and top.name == "push-top"
    assert top_nominal([_rung("push-dr", 0.9, "dr")]) is None


def test_dr_comparisons_find_the_known_winners_with_scipys_p_and_holms_rule() -> None:
    recs, table = _records()
    out = dr_comparisons(recs, FAMS, RUNGS)
    assert len(out) == 3 * 4  # three questions x four severities
    by = {(c.where["question"], c.where["severity"]): c for c in out}
    assert by[("dr-vs-es-drl", "x3")].outcome == "win"  # DR (arm a) beats ES-DRL
    assert by[("dr-vs-es-drl", "x10")].outcome == "loss"  # ES-DRL (arm b) beats DR
    assert by[("es-drl-on-dr", "x30")].outcome == "win"  # ES still adds to the DR policy
    assert by[("dr-vs-rl", "x3")].outcome == "win"
    assert by[("dr-vs-es-drl", "x1")].outcome == "none"
    assert by[("dr-vs-es-drl", "x1")].p == 1.0  # identical arms
    assert by[("es-drl-on-dr", "x3")].outcome == "loss"  # there ES-DRL on DR is the worse
    wins = {k for k, c in by.items() if c.outcome != "none"}
    assert wins == {("dr-vs-es-drl", "x3"), ("dr-vs-es-drl", "x10"), ("es-drl-on-dr", "x3"),
                    ("es-drl-on-dr", "x30"), ("dr-vs-rl", "x3")}
    c = by[("dr-vs-es-drl", "x10")]
    a, b = table[("x10", "rl", "push-dr")], table[("x10", "es-drl", "push-top")]
    assert c.p == pytest.approx(stats.ttest_rel(a, b).pvalue, rel=1e-12)
    assert c.mean == pytest.approx(float(np.mean(a - b)), rel=1e-12)
    assert c.successes == (0, N) and c.where["nominal"] == "push-top"
    assert c.where["dr"] == "push-dr"
    # Holm over all 12 tests: the smallest p is multiplied by 12
    smallest = min(out, key=lambda x: x.p)
    assert smallest.p_holm == pytest.approx(min(1.0, 12 * smallest.p), rel=1e-12)


def test_dr_sentences_name_where_dr_beats_es_drl_and_the_reverse() -> None:
    recs, _ = _records()
    out = dr_comparisons(recs, FAMS, RUNGS)
    (s,) = dr_sentence("dr-vs-es-drl", out, FAMS)
    assert s.startswith("**RL-only on push-dr** vs **ES-DRL on push-top** (push): RL-only on "
                        "push-dr is significantly better in 1 of 4 cells: push-mass at x3 "
                        "(final_d2 difference -")
    assert " ES-DRL on push-top is significantly better in 1 cell: push-mass at x10 " in s
    assert s.endswith("In the other 2 cells the difference is not significant.")
    findings = atlas_findings(recs, FAMS, RUNGS, ("rl", "es-drl"))
    lines = render_markdown(dr_blocks(findings, FAMS, RUNGS)).splitlines()
    assert any("| push-mass | x3 |" in ln and f"{N}/{N}" in ln for ln in lines)
    assert "#### push: push-dr (DR: friction 0.5-5, mass 1-10, gain 0.25-1) against push-top" \
        in lines


def test_no_dr_rung_means_no_dr_screen() -> None:
    recs, _ = _records()
    rungs = {"push": RUNGS["push"][:2]}
    assert dr_comparisons(recs, FAMS, rungs) == []
    assert dr_blocks(atlas_findings(recs, FAMS, rungs, ("rl", "es-drl")), FAMS, rungs) == []


def test_atlas_md_first_screen_has_the_dr_comparison(tmp_path: Path) -> None:
    recs, _ = _records()
    cfg = AtlasConfig(families=("push-mass",), controllers=("rl", "es-drl"), seeds=N)
    findings = atlas_findings(recs, FAMS, RUNGS, cfg.controllers)
    plan = AtlasPlan(families=FAMS, rungs=RUNGS, refs={}, jobs=[], rows=[],
                     controllers=cfg.controllers, seeds=cfg.eval_seeds(), quick=cfg.quick,
                     env=None)
    md = write_atlas_md(tmp_path / "atlas.md", findings, plan, jobs=cfg.run.jobs, figures=[],
                        n_records=len(recs), episodes_wall_s=0.0, new_episodes=0).read_text()
    head = md.split("## Method")[0]
    assert "### Domain randomisation against ES-DRL" in head
    assert "**ES-DRL on push-dr** vs **RL-only on push-dr** (push)" in head
    assert "RL-only with push's strongest rung (push-top)" in head  # not the DR rung
    assert "| push | push-dr | dr: friction 0.5-5, mass 1-10, gain 0.25-1 |" in md


# -- DR rungs in an atlas run ---------------------------------------------------------------
def test_quick_atlas_keeps_every_dr_rung_beside_three_nominal_ones(tmp_path: Path) -> None:
    for i, s in enumerate((0.3, 0.5, 0.7, 0.9)):
        _rung_dir(tmp_path / f"n{i}", f"push-{i}", s)
    _rung_dir(tmp_path / "dr", "push-dr", 0.4, kind="dr", randomize={"mass": [1, 10]})
    names = [r.name for r in task_rungs("push", AtlasConfig(quick=True, ladder=str(tmp_path)))]
    assert names == ["push-0", "push-dr", "push-2", "push-3"]


def test_a_tiny_atlas_with_a_dr_rung_writes_the_dr_screen(tmp_path: Path) -> None:
    from esdrl.experiments.atlas import run_atlas

    ladder = tmp_path / "ladder"
    _rung_dir(ladder / "top", "push-top", 0.95)
    _rung_dir(ladder / "dr", "push-dr", 0.9, kind="dr", randomize={"mass": [1, 10]})
    cfg = AtlasConfig(families=("push-mass",), controllers=("rl", "es-drl"),
                      ladder=str(ladder), figures=False,
                      seeds=2, max_horizon=3, run=RunOptions(progress=False))
    out = tmp_path / "atlas"
    run_atlas(out, cfg, announce=False)
    dr = json.loads((out / "dr_comparisons.json").read_text())
    assert len(dr) == 3 * 4 and {c["dr"] for c in dr} == {"push-dr"}
    assert {c["nominal"] for c in dr} == {"push-top"}
    head = (out / "atlas.md").read_text().split("## Method")[0]
    assert "**RL-only on push-dr** vs **ES-DRL on push-top** (push)" in head
    assert "#### push: push-dr (DR: mass 1-10) against push-top" in head
