"""Tests of the robustness atlas (`esdrl.experiments.atlas`): the paired p against SciPy's
paired t-test, rung discovery on folders made here, the plan's sharing of episodes and its
seeds, the generated sentences, the heatmap's marks, the CLI's plan and refusals, and a tiny
end-to-end run that resumes. The families themselves: tests/test_families.py."""

from __future__ import annotations

import csv
import json
import math
import pathlib
import re
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pytest
from _helpers import cli, one_line
from scipy import stats

from esdrl.control import BASELINE, controller_spec, default_controllers
from esdrl.experiments.atlas import (
    FAMILIES,
    AtlasConfig,
    atlas_families,
    compare_cells,
    plan_atlas,
    policy_rungs,
    run_atlas,
)
from esdrl.experiments.atlas.claims import es_drl_variants
from esdrl.experiments.atlas.figures import _mark_color
from esdrl.experiments.atlas.writeup import outcome_sentence
from esdrl.experiments.compare import Comparison
from esdrl.experiments.episode import make_env
from esdrl.experiments.runner import RunOptions
from esdrl.rl.ladder import read_rung
from esdrl.rl.pretrained import pretrained_dir
from esdrl.stats import PairedTest

#: What the recipe runs when no controllers are named (the composed ones, rl+id etc.,
#: included: ControllerSpec.in_atlas).
CONTROLLERS = default_controllers()

# -- statistics -----------------------------------------------------------------------------


def test_atlas_p_values_are_scipys_paired_t_test() -> None:
    rng = np.random.default_rng(1)
    for n, shift in ((5, 0.0), (20, 0.02), (30, -0.05)):
        a = rng.normal(0.1, 0.03, n)
        b = a + shift + rng.normal(0, 0.02, n)
        rows = _rows("f", "s", "x", list(b)) + _rows("f", "s", "rl", list(a))
        (c,) = compare_cells(rows, ["x"], {"f": "final_d2"})
        assert c.p == pytest.approx(stats.ttest_rel(b, a).pvalue, rel=1e-9)
        # one cell, two endpoints: Holm over 2 tests (the smaller p doubled, the larger
        # not below it)
        lo, hi = sorted((c.p, c.p_success))
        want = min(1.0, 2 * c.p) if c.p == lo else max(min(1.0, 2 * lo), hi)
        assert c.p_holm == pytest.approx(want, rel=1e-12)


def _rows(family: str, severity: str, controller: str, values: list[float],
          policy: str = "p") -> list[dict[str, Any]]:
    return [{"family": family, "severity": severity, "policy": policy, "controller": controller,
             "seed": i, "final_d2": v, "success": v <= 0.05} for i, v in enumerate(values)]


def test_compare_cells_marks_a_clear_win_a_clear_loss_and_a_tie() -> None:
    rng = np.random.default_rng(0)
    base = list(rng.uniform(0.15, 0.25, 20))
    rows = (_rows("f", "win", "rl", base) + _rows("f", "win", "v", [0.02] * 20)
            + _rows("f", "loss", "rl", [0.02] * 20) + _rows("f", "loss", "v", base)
            + _rows("f", "tie", "rl", base) + _rows("f", "tie", "v", base)
            + _rows("f", "win", "es", [0.3] * 20, policy="none"))
    out = {c.where["severity"]: c for c in compare_cells(rows, ["v"], {"f": "final_d2"})}
    assert out["win"].outcome == "win" and out["win"].successes == (20, 0)
    assert out["loss"].outcome == "loss" and out["tie"].outcome == "none"
    assert out["tie"].p == 1.0 and len(out) == 3  # ES-only is never paired


def test_sentence_names_the_cells_won_and_lost() -> None:
    fams = [f for f in atlas_families() if f.name in ("pnp-mass", "pnp-reverse-xy")]

    def c(fam: str, sev: str, pol: str, mean: float, p: float) -> Comparison:
        return Comparison({"family": fam, "severity": sev, "policy": pol}, "es-drl", "rl",
                          "final_d2", PairedTest(mean, 0.01, 20, p), p_holm=p)

    comps = [c("pnp-reverse-xy", "k=0", "a", -0.9, 1e-6), c("pnp-reverse-xy", "k=0", "b", -0.8,
             1e-6), c("pnp-mass", "x30", "a", 0.1, 1e-4), c("pnp-mass", "x3", "a", 0.01, 0.5)]
    s = outcome_sentence("es-drl", comps, {"pick-and-place": ["a", "b"]}, fams)
    assert "beats RL-only significantly in 2 of 4 cells (final_d2 in 2, success in 0): " \
        "pnp-reverse-xy at k=0 (every rung), final_d2 -0.900 to -0.800 m." in s
    assert "loses significantly in 1 cell (final_d2 in 1, success in 0): pnp-mass at x30 " \
        "(a), final_d2 +0.100 m." in s
    assert "In the other 1 cell the difference" in s


def test_rl_breaks_sentence_names_the_first_severity_below_half() -> None:
    from esdrl.experiments.atlas.claims import rl_breaks
    from esdrl.experiments.atlas.writeup import rl_breaks_sentence
    from esdrl.rl.ladder import Rung

    fams = [f for f in atlas_families() if f.name in ("push-mass", "push-gain")]
    top = Rung("push", "top", 0.99, (0.95, 1.0), 200, 0, None, "", Path("."))
    wins = {"x1": 4, "x3": 2, "x10": 1, "x30": 3}  # 2/4 is half: x10 is the first below
    recs = [{"family": "push-mass", "severity": sev, "controller": "rl", "policy": "top",
             "success": i < k} for sev, k in wins.items() for i in range(4)]
    recs += [{"family": "push-gain", "severity": s.label, "controller": "rl", "policy": "top",
              "success": True} for s in fams[1].severities]
    s = rl_breaks_sentence(rl_breaks(recs, fams, top))
    assert "fewer than half of the seeds at push-mass at x10 (1/4)." in s
    assert "at least half at every severity of push-gain." in s


# -- rungs ----------------------------------------------------------------------------------
def _rung(folder: Path, task: str, name: str, success: float, *, src: Path | None = None,
          tag: str = "") -> Path:
    folder.mkdir(parents=True)
    src = src or pretrained_dir(task)
    shutil.copy(src / "policy.safetensors", folder)
    # A different policy.json byte gives a different snapshot (sha), same behaviour.
    (folder / "policy.json").write_text((src / "policy.json").read_text() + tag)
    lo, hi = max(0.0, success - 0.05), min(1.0, success + 0.05)
    (folder / "rung.json").write_text(json.dumps({
        "task": task, "name": name, "success": success, "success_ci95": [lo, hi],
        "episodes": 200, "eval_seed": 0, "env_steps": 1000, "command": "made by a test"}))
    return folder


def test_policy_rungs_finds_every_rung_json_at_any_depth_sorted_by_success(
    tmp_path: Path,
) -> None:
    _rung(tmp_path / "ladder" / "push-70", "push", "push-70", 0.7)
    _rung(tmp_path / "ladder" / "push-30", "push", "push-30", 0.3)
    _rung(tmp_path / "dr" / "deep" / "push-dr", "push", "push-dr", 0.5)
    _rung(tmp_path / "ladder" / "pnp-50", "pick-and-place", "pnp-50", 0.5)
    (tmp_path / "not-a-rung").mkdir()
    assert [r.name for r in policy_rungs("push", tmp_path)] == ["push-30", "push-dr", "push-70"]
    (pnp,) = policy_rungs("pick-and-place", tmp_path)
    assert pnp.success == 0.5 and pnp.episodes == 200 and pnp.path == tmp_path / "ladder/pnp-50"


def test_a_bad_rung_json_is_an_error_naming_the_file_and_field(tmp_path: Path) -> None:
    f = _rung(tmp_path / "r", "push", "push-30", 0.3) / "rung.json"
    good = json.loads(f.read_text())
    for change, word in (({"success": 1.5}, "success"), ({"task": "reach"}, "task"),
                         ({"success_ci95": [0.5, 0.6]}, "success_ci95"),
                         ({"episodes": -1}, "episodes"), ({"name": ""}, "name")):
        f.write_text(json.dumps({**good, **change}))
        with pytest.raises(ValueError, match=word) as err:
            read_rung(f)
        assert str(f) in str(err.value)
    f.write_text(json.dumps(good))
    (tmp_path / "r" / "policy.safetensors").unlink()
    with pytest.raises(ValueError, match="no policy"):
        read_rung(f)


def test_two_rungs_of_one_name_are_an_error(tmp_path: Path) -> None:
    _rung(tmp_path / "a", "push", "push-30", 0.3)
    _rung(tmp_path / "b", "push", "push-30", 0.4)
    with pytest.raises(ValueError, match="two push rungs are named 'push-30'"):
        policy_rungs("push", tmp_path)


# -- the plan and a tiny run ----------------------------------------------------------------
def _ladder(tmp_path: Path) -> Path:
    root = tmp_path / "ladder"
    _rung(root / "push-weak", "push", "push-weak", 0.3, tag=" ")
    _rung(root / "push-top", "push", "push-top", 0.95)
    return root


# The nominal cell's arms differ by 1e-9 on one seed on purpose: SciPy warns of it.
@pytest.mark.filterwarnings("ignore:Precision loss occurred:RuntimeWarning")
def test_law_duels_and_nominal_identity_count_what_they_say() -> None:
    """Synthetic records of one nominal cell and one shifted cell, 20 seeds: rl+id far better
    than rl+es-frame where shifted, identical to RL-only where nominal (but for one seed)."""
    from esdrl.experiments.atlas.claims import compare_pairs, law_duels, nominal_identity
    from esdrl.experiments.families import family

    fam = family("push-mass")
    nominal, shifted = fam.severities[0].label, fam.severities[-1].label
    rows: list[dict[str, Any]] = []
    for seed in range(20):
        for c, d2 in (("rl", 0.2), ("rl+id", 0.01), ("rl+es-frame", 0.3)):
            rows.append({"family": fam.name, "severity": shifted, "policy": "p", "controller": c,
                         "seed": seed, "final_d2": d2 + 1e-3 * seed, "success": d2 < 0.05,
                         "mean_d2": d2, "min_d2": d2, "steps": 50})
        for c in ("rl", "rl+id", "rl+es-frame"):
            d2 = 0.02 + 1e-3 * seed + (1e-9 if (c, seed) == ("rl+id", 7) else 0.0)
            rows.append({"family": fam.name, "severity": nominal, "policy": "p", "controller": c,
                         "seed": seed, "final_d2": d2, "success": True, "mean_d2": 0.03,
                         "min_d2": 0.01, "steps": 50, "config_hash": f"{c}{seed}"})
    ctrls = ["rl", "rl+id", "rl+es-frame"]
    duels = {(d.a, d.b): d for d in law_duels(
        compare_pairs(rows, ctrls, {fam.name: "final_d2"}), ctrls)}
    assert set(duels) == {("rl+id", "rl+es-frame"), ("rl+id", "rl"), ("rl+es-frame", "rl")}
    d = duels[("rl+id", "rl+es-frame")]
    assert d.n_cells == 2 and d.a_better == ((fam.name, shifted, "p"),) and not d.b_better
    assert duels[("rl+es-frame", "rl")].b_better == ((fam.name, shifted, "p"),)
    ident = {(x.controller, x.reference): x for x in nominal_identity(rows, [fam], ctrls)}
    assert (ident[("rl+id", "rl")].same, ident[("rl+id", "rl")].n) == (19, 20)
    assert ident[("rl+es-frame", "rl")].share == 1.0


def test_plan_runs_es_only_once_per_cell_and_the_shared_nominal_task_once(
    tmp_path: Path,
) -> None:
    fams = ("push-mass", "push-gain", "push-reverse-x")
    cfg = AtlasConfig(families=fams, ladder=str(_ladder(tmp_path)),
                      seeds=2, max_horizon=5)
    plan = plan_atlas(cfg, tmp_path / "out")
    n_pol = len([c for c in CONTROLLERS if c != "es"])
    n_sev = 4 * len(fams)
    assert len(plan.rows) == n_sev * 2 * (n_pol * 2 + 1)  # seeds x (policy x rungs + ES)
    distinct_specs = n_sev - len(fams) + 1  # the three nominal severities are one env
    assert len(plan.jobs) == distinct_specs * 2 * (n_pol * 2 + 1)
    es_jobs = [j for j in plan.jobs if j.controller == "es"]
    assert len(es_jobs) == distinct_specs * 2 and all(j.policy is None for j in es_jobs)
    # rl+id runs the policy and no ES (its law is least squares): not a policy-and-ES one
    assert es_drl_variants(CONTROLLERS) == [c for c in CONTROLLERS
                                            if c not in ("rl", "es", "rl+id")]


def test_tiny_atlas_writes_records_answer_and_figures_and_a_rerun_computes_nothing(
    tmp_path: Path,
) -> None:
    cfg = AtlasConfig(families=("push-mass",), ladder=str(_ladder(tmp_path)),
                      seeds=2, max_horizon=3, run=RunOptions(progress=False))
    out = tmp_path / "atlas"
    res = run_atlas(out, cfg, announce=False)
    n_pol = len([c for c in CONTROLLERS if c != "es"])
    assert len(res.records) == 4 * 2 * (n_pol * 2 + 1) and res.new_episodes == len(res.plan.jobs)
    recs = json.loads((out / "atlas.json").read_text())
    need = {"family", "severity", "policy", "policy_success", "controller", "seed", "final_d2",
            "mean_d2", "success", "off_table", "unstable"}
    assert all(need <= set(r) for r in recs)
    assert {r["policy"] for r in recs} == {"push-weak", "push-top", "none"}
    assert {r["policy_success"] for r in recs if r["policy"] == "push-weak"} == {0.3}
    with (out / "atlas.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(recs)
    md = (out / "atlas.md").read_text()
    head = md.split("## Method")[0]
    for c in es_drl_variants(CONTROLLERS):
        assert "beats RL-only significantly in" in head and f"of {4 * 2} cells" in head, c
    run = json.loads((out / "run.json").read_text())
    assert run["records"] == len(recs) and run["episodes"] == len(res.plan.jobs)
    assert [r["name"] for r in run["rungs"]["push"]] == ["push-weak", "push-top"]
    assert not Path(run["rungs"]["push"][0]["path"]).is_absolute()
    for name in ("run.json", "atlas.md", "atlas.json", "atlas.csv", "comparisons.json",
                 "envelope.json"):
        text = (out / name).read_text()  # outputs name files relative to out, or by package
        assert str(out) not in text and str(tmp_path) not in text, name
        assert not re.search(r"(?<![\w.])/(?:tmp|work|home|root|usr)/", text), name
    comps = json.loads((out / "comparisons.json").read_text())
    assert len(comps) == 4 * 2 * len([c for c in CONTROLLERS if c != BASELINE])
    assert {c["outcome"] for c in comps} <= {"win", "loss", "none"}
    assert all({"p_success", "p_holm_success", "success_outcome", "metric_outcome"} <= set(c)
               for c in comps)  # both endpoints
    board = json.loads((out / "scoreboard.json").read_text())
    assert all(set(b["losses_by_endpoint"]) == {"metric", "success"}
               and isinstance(b["own_holm"]["never_worse"], bool)
               and isinstance(b["envelope_cells"], int) for b in board)
    adapt = json.loads((out / "adaptation.json").read_text())
    duels = {(d["a"], d["b"]): d for d in adapt["duels"]}
    assert {("rl+id", "rl+es-frame"), ("es-rescue+id", "es-rescue+es-frame"),
            ("rl+id", "rl"), ("es-rescue+id", "es-rescue")} <= set(duels)
    assert all(d["n_cells"] == 4 * 2 for d in duels.values())
    ident = {(x["controller"], x["reference"]): x for x in adapt["nominal_identity"]}
    assert set(ident) == {("rl+id", "rl"), ("rl+es-frame", "rl"), ("es-rescue+id", "es-rescue"),
                          ("es-rescue+id", "rl"), ("es-rescue+es-frame", "es-rescue"),
                          ("es-rescue+es-frame", "rl")}
    # 3 steps: no law engages (the id law arms after 5 samples), so every nominal episode
    # (2 rungs x 2 seeds, distinct) is its inner controller's
    for (c, ref), x in ident.items():
        assert x["episodes"] == 2 * 2, (c, ref)
        if ref == controller_spec(c).inner:
            assert x["same"] == x["episodes"], (c, ref)
    assert "## Adaptation: the laws against each other" in md
    env = json.loads((out / "envelope.json").read_text())
    assert set(env["controllers"]) == set(CONTROLLERS)
    n_ctrl = len(CONTROLLERS)
    assert env["pairs"] == 4 * 2 * n_ctrl * (n_ctrl - 1) // 2 and env["tests"] <= 2 * env["pairs"]
    assert "never worse, Holm over its own cells and both endpoints" in head
    assert "## Envelope: where each controller is worse than another" in head
    assert "significantly worse than another controller in" in head
    assert (out / "figures" / "push-mass.png").is_file()
    assert (out / "figures" / "heatmap-push.png").is_file()
    again = run_atlas(out, replace(cfg, figures=False), announce=False)  # drawn above
    assert again.new_episodes == 0
    assert [r["final_d2"] for r in again.records] == [r["final_d2"] for r in res.records]
    # the re-render keeps the wall-clock of the run that computed the episodes
    runs = json.loads((out / "run.json").read_text())["runs"]
    assert [r["new_episodes"] for r in runs] == [len(res.plan.jobs), 0]
    assert f"all computed by 1 run(s): {len(res.plan.jobs)} in " in (out / "atlas.md").read_text()


def test_a_rerun_reusing_a_published_csv_computes_only_the_changed_rungs_episodes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    """Oracle: the first run's own records. After one rung's policy changes, a run into a
    new folder with ``reuse=`` the first run's atlas.csv computes exactly that rung's
    episodes; every other row is the first run's, column for column."""
    ladder = _ladder(tmp_path)
    cfg = AtlasConfig(families=("push-mass",), ladder=str(ladder), figures=False,
                      seeds=2, max_horizon=3, run=RunOptions(progress=False))
    run_atlas(tmp_path / "a", cfg, announce=False)
    weak = ladder / "push-weak" / "policy.json"
    weak.write_text(weak.read_text() + "  ")  # a new sha256: new episode definitions
    from esdrl.cli import main

    assert main(["atlas", "--plan", "--families", "push-mass", "--ladder", str(ladder),
                 "--seeds", "2", "--max-horizon", "3", "--out", str(tmp_path / "b"),
                 "--reuse", str(tmp_path / "a" / "atlas.csv")]) == 0
    planned = capsys.readouterr().out
    second = run_atlas(tmp_path / "b", cfg, announce=False, reuse=tmp_path / "a" / "atlas.csv")
    changed = {r["key"] for r in second.plan.rows if r["policy"] == "push-weak"}
    assert 0 < len(changed) < len(second.plan.jobs)
    assert second.new_episodes == len(changed)
    n_reused = len(second.plan.jobs) - len(changed)
    assert f"{n_reused} of the episodes to run are in it (taken, not run)" in planned

    def rows(folder: str) -> list[dict[str, str]]:
        with (tmp_path / folder / "atlas.csv").open() as f:
            return list(csv.DictReader(f))

    a, b = rows("a"), rows("b")
    assert len(a) == len(b)
    kept = [(x, y) for x, y in zip(a, b, strict=True) if x["policy"] != "push-weak"]
    assert kept and all(x == y for x, y in kept)
    assert all(x["config_hash"] != y["config_hash"] for x, y in zip(a, b, strict=True)
               if x["policy"] == "push-weak")
    run = json.loads((tmp_path / "b" / "run.json").read_text())["runs"][-1]
    assert run["reused_episodes"] == len(second.plan.jobs) - len(changed)
    assert run["reused_from"] == "../a/atlas.csv"
    assert "taken from ../a/atlas.csv" in (tmp_path / "b" / "atlas.md").read_text()
    # a rerun of the new folder reuses nothing more and computes nothing
    again = run_atlas(tmp_path / "b", cfg, announce=False, reuse=tmp_path / "a" / "atlas.csv")
    assert again.new_episodes == 0
    assert json.loads((tmp_path / "b" / "run.json").read_text())["runs"][-1][
        "reused_episodes"] == 0


_CSV_ROW = {"family": "push-mass", "task": "push", "severity": "x1", "severity_rank": "0",
            "severity_value": "1.0", "policy": "push-top", "policy_success": "0.95",
            "policy_env_steps": "1000", "controller": "rl", "seed": "0", "metric": "final_d2",
            "final_d2": "0.25", "mean_d2": "0.2", "min_d2": "0.1", "success": "False",
            "off_table": "False", "unstable": "False", "time_to_goal": "", "t_c": "",
            "n_handoffs": "0", "steps": "3", "horizon": "3",
            "config_hash": "0123456789abcdef", "wall_s": "0.5"}


@pytest.mark.parametrize(("change", "message"), [
    ({"success": None}, r"not an atlas.csv \(no column success\)"),
    ({"success": "maybe"}, r"line 2, success: 'maybe' is not True or False"),
    ({"steps": "1.5"}, r"line 2, steps: '1.5' is not an integer"),
    ({"final_d2": "nan"}, r"line 2, final_d2: 'nan' is not finite"),
    ({"config_hash": "0123"}, r"line 2, config_hash: '0123' is not 16 hex digits"),
    ({"again": {"final_d2": "0.3"}}, r"line 3: the episode of line 2 .* with other values"),
])
def test_a_bad_csv_to_reuse_is_one_error_naming_file_line_and_column_and_nothing_is_stored(
    tmp_path: Path, change: dict[str, Any], message: str,
) -> None:
    from esdrl.experiments.atlas.reuse import read_atlas_csv

    row = dict(_CSV_ROW)
    second = dict(row, **change.pop("again", {})) if "again" in change else None
    for k, v in change.items():
        if v is None:
            del row[k]
        else:
            row[k] = v
    path = tmp_path / "atlas.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        w.writeheader()
        w.writerow(row)
        if second is not None:
            w.writerow(second)
    with pytest.raises(ValueError, match=re.escape(str(path)) + ".*" + message):
        read_atlas_csv(path)
    # same row twice with the same values is one episode in two cells: fine
    ok = tmp_path / "ok.csv"
    with ok.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(_CSV_ROW))
        w.writeheader()
        w.writerows([_CSV_ROW, dict(_CSV_ROW, family="push-gain", wall_s="0.7")])
    got = read_atlas_csv(ok)
    assert got == {("0123456789abcdef", "rl", 0): {
        "final_d2": 0.25, "mean_d2": 0.2, "min_d2": 0.1, "success": False,
        "off_table": False, "unstable": False, "time_to_goal": None, "t_c": None,
        "n_handoffs": 0, "steps": 3, "wall_s": 0.5}}
    cfg = AtlasConfig(families=("push-mass",), ladder=str(_ladder(tmp_path)), figures=False,
                      seeds=1, max_horizon=3, run=RunOptions(progress=False))
    with pytest.raises(ValueError, match=message):
        run_atlas(tmp_path / "out", cfg, announce=False, reuse=path)
    assert not (tmp_path / "out").exists()  # refused before the folder was made


def test_cli_prints_the_plan_and_rejects_an_unknown_family(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from esdrl.cli import main

    push = ",".join(f for f in FAMILIES if f.startswith("push-"))
    ladder = str(_ladder(tmp_path))
    # A ladder of push rungs only: the pick-and-place families are not run on the shipped
    # policy in its place, they are refused (issue 23), so the plan names push families.
    assert main(["atlas", "--quick", "--plan", "--out", str(tmp_path / "a"),
                 "--ladder", ladder]) == 2
    assert "no rung.json of task 'pick-and-place'" in capsys.readouterr().err
    assert main(["atlas", "--quick", "--plan", "--out", str(tmp_path / "a"),
                 "--ladder", ladder, "--families", push]) == 0
    out = capsys.readouterr().out
    assert "atlas plan:" in out and "env steps" in out and "push-weak, push-top" in out
    assert not (tmp_path / "a").exists()  # --plan writes nothing, so the real run can claim it
    assert main(["atlas", "--plan", "--families", "push-nope", "--out", str(tmp_path)]) == 2
    assert "unknown atlas family ['push-nope']" in capsys.readouterr().err


def test_cli_plan_counts_what_the_out_folders_store_already_holds(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from esdrl.cli import main

    args = ["atlas", "--families", "push-mass", "--controllers", "rl", "--rungs", "push-top",
            "--seeds", "1", "--max-horizon", "2", "--no-figures", "--no-progress",
            "--jobs", "1", "--out", str(tmp_path / "a")]  # counting needs no worker processes
    assert main([*args, "--plan"]) == 0
    assert "(0 already done)" in capsys.readouterr().out
    assert main(args) == 0
    assert "(0 already done)" in capsys.readouterr().out  # the run's own announcement
    before = (tmp_path / "a" / "episodes.jsonl").read_bytes()
    assert main([*args, "--plan"]) == 0
    assert "4 distinct episodes (4 already done)" in capsys.readouterr().out
    assert (tmp_path / "a" / "episodes.jsonl").read_bytes() == before  # read only
    assert main(args) == 0  # a resumed run counts from the store it reads once
    assert "4 distinct episodes (4 already done)" in capsys.readouterr().out


def test_rungs_selects_a_subset_and_an_unknown_name_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from esdrl.cli import main

    ladder = str(_ladder(tmp_path))
    cfg = AtlasConfig(families=("push-mass",), ladder=ladder, rungs=("push-top",),
                      seeds=2, max_horizon=5)
    plan = plan_atlas(cfg, tmp_path / "out")
    assert [r.name for r in plan.rungs["push"]] == ["push-top"]
    assert {row["policy"] for row in plan.rows} == {"push-top", "none"}
    with pytest.raises(ValueError, match=r"rungs \['push-tpo'\]: none is a rung of task 'push'"):
        plan_atlas(replace(cfg, rungs=("push-tpo",)), tmp_path / "out2")
    with pytest.raises(ValueError, match=r"rungs \['pnp-top'\]: not a rung.*push-weak"):
        plan_atlas(replace(cfg, rungs=("push-top", "pnp-top")), tmp_path / "out3")
    with pytest.raises(ValueError, match="at least one rung"):
        AtlasConfig(rungs=())
    assert main(["atlas", "--plan", "--families", "push-mass", "--ladder", ladder,
                 "--rungs", "push-weak", "--out", str(tmp_path / "a")]) == 0
    assert "rungs push: push-weak\n" in capsys.readouterr().out


@pytest.mark.slow
def test_every_distinct_env_of_the_atlas_builds_resets_and_steps_without_nan() -> None:
    specs = {json.dumps(s.env.to_dict(), sort_keys=True): s.env
             for f in atlas_families() for s in f.severities}
    for spec in specs.values():
        env = make_env(spec)
        obs, info = env.reset(seed=0)
        for _ in range(3):
            obs, _, term, _, info = env.step(np.array([0.5, 0.0, 0.0, 0.0]))
            if term:
                break
        assert np.all(np.isfinite(obs["observation"])) and math.isfinite(info["d2"]), spec
        env.close()


def test_atlas_tables_cut_distance_intervals_at_zero() -> None:
    from esdrl.experiments.atlas.writeup import _cell, _mean
    from esdrl.experiments.metrics import summarize

    rs = summarize([{"final_d2": v, "success": v < 0.05} for v in (0.01, 0.02, 0.7)])
    m = (0.01 + 0.02 + 0.7) / 3
    assert _mean(rs, "final_d2").startswith(f"{m:.3f} [0.000, ")  # m - h < 0 here
    assert "[0.000, " in _cell(rs, "final_d2").split(";")[1]
    tight = summarize([{"final_d2": v, "success": True} for v in (0.010, 0.011, 0.012)])
    assert _mean(tight, "final_d2") == "0.011 ± 0.002"


# -- the wrapper shifts on a Gymnasium id of the user's (issue 21) ---------------------------


def test_atlas_on_an_id_runs_there_says_so_and_the_cli_checks_its_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from esdrl.cli import main

    env = "esdrl/FetchPushFrictionPatches-v0"
    kw = {"mu": [1.0, 1.0, 3.0]}
    cfg = AtlasConfig(families=("push-mass",), controllers=("rl",),
                      ladder=str(_ladder(tmp_path)), env=env, env_kwargs=kw,
                      seeds=1, max_horizon=3, run=RunOptions(progress=False), figures=False)
    out = tmp_path / "atlas"
    res = run_atlas(out, cfg, announce=False)
    envs = {json.dumps(j.env.to_dict(), sort_keys=True) for j in res.plan.jobs}
    assert all(json.loads(e)["name"] == env and json.loads(e)["kwargs"] == kw for e in envs)
    assert f"The shifts ran on {env} " in (out / "atlas.md").read_text()
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["env"] == env and run["config"]["env_kwargs"] == kw
    assert main(["atlas", "--plan", "--rungs", "push-top", "--env", env, "--env-kwargs",
                 json.dumps(kw), "--out", str(tmp_path / "p")]) == 0
    assert f"on env {env} " in capsys.readouterr().out
    assert main(["atlas", "--plan", "--env-kwargs", "{}x", "--env", env,
                 "--out", str(tmp_path / "p")]) == 2
    assert "--env-kwargs '{}x': not JSON" in capsys.readouterr().err
    assert main(["atlas", "--plan", "--task", "push", "--out", str(tmp_path / "p")]) == 2
    assert "given without env" in capsys.readouterr().err


# -- refusals, first seeds, figures ---------------------------------------------------------
def test_an_atlas_ladder_without_rungs_is_refused_not_replaced_by_the_shipped_policy(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    (tmp_path / "empty").mkdir()
    code, err = cli("atlas", "--plan", "--quick", "--ladder", str(tmp_path / "empty"),
                    capsys=capsys)
    assert code == 2 and "no rung.json" in one_line(err)


def test_the_atlas_plans_its_episodes_on_the_first_seed_s_range(tmp_path: pathlib.Path) -> None:
    from esdrl.experiments.atlas import AtlasConfig
    from esdrl.experiments.atlas.plan import plan_atlas

    plan = plan_atlas(AtlasConfig(families=("push-mass",), controllers=("rl",),
                                  rungs=("push-top",),
                                  seeds=2, first_seed=3_000_000), tmp_path)
    assert {j.seed for j in plan.jobs} == {r["seed"] for r in plan.rows} == {3_000_000,
                                                                            3_000_001}


def test_significance_marks_contrast_with_the_cell_they_are_on() -> None:
    """WCAG contrast of the mark against the cell, for cells across the heatmap's colour map
    (the luminance formula of WCAG 2.x is the oracle, not the threshold we chose)."""
    cmap = matplotlib.colormaps["RdBu_r"]

    def lum(rgb: tuple[float, ...]) -> float:
        lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb[:3]]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    for x in [i / 20 for i in range(21)]:
        cell = cmap(x)
        mark = (0.0, 0.0, 0.0) if _mark_color(cell) == "k" else (1.0, 1.0, 1.0)
        hi, lo = sorted((lum(cell), lum(mark)), reverse=True)
        assert (hi + 0.05) / (lo + 0.05) >= 3.0, (x, _mark_color(cell))


# -- success as a co-primary endpoint, the envelope, the own-family rule ------------------
def _success_rows(family: str, severity: str, controller: str, ok: list[bool],
                  policy: str = "p") -> list[dict[str, Any]]:
    """Records whose d2 is the same for every controller (the t-test sees no difference)
    except through success: a success at 0.049 m, a failure at 0.051 m."""
    return [{"family": family, "severity": severity, "policy": policy, "controller": controller,
             "seed": i, "final_d2": 0.049 if s else 0.051, "success": s}
            for i, s in enumerate(ok)]


def test_compare_cells_holms_over_both_endpoints_and_a_bimodal_cell_is_a_loss() -> None:
    from esdrl.stats import holm, mcnemar_exact

    rng = np.random.default_rng(4)
    base = list(rng.uniform(0.01, 0.045, 20))
    bimodal = base[:9] + [0.052, 0.055, 0.06, 0.058, 0.051, 0.07, 0.053, 0.056, 0.9, 0.054,
                          0.057]
    rows = (_rows("f", "bimodal", "rl", base) + _rows("f", "bimodal", "v", bimodal)
            + _rows("f", "same", "rl", base) + _rows("f", "same", "v", base))
    out = compare_cells(rows, ["v"], {"f": "final_d2"})
    want = holm([c.p for c in out] + [c.p_success for c in out])  # 4 tests
    assert [c.p_holm for c in out] == pytest.approx(want[:2], rel=1e-12)
    assert [c.p_holm_success for c in out] == pytest.approx(want[2:], rel=1e-12)
    b = {c.where["severity"]: c for c in out}["bimodal"]
    assert b.successes == (9, 20) and b.p_holm > ALPHA_
    assert b.p_success == pytest.approx(mcnemar_exact([x <= 0.05 for x in bimodal],
                                                      [x <= 0.05 for x in base]).p)
    assert b.p_holm_success < ALPHA_ and b.outcome == "loss" and b.metric_outcome == "none"


ALPHA_ = 0.05


def test_envelope_lists_the_cells_where_a_controller_is_worse_than_another() -> None:
    from esdrl.experiments.atlas.claims import compare_pairs, envelope

    ok, bad = [True] * 20, [True] * 4 + [False] * 16
    rows = (_success_rows("f", "s1", "rl", ok) + _success_rows("f", "s1", "x", ok)
            + _success_rows("f", "s1", "y", bad)      # y worse than rl and x in s1
            + _success_rows("f", "s2", "rl", bad) + _success_rows("f", "s2", "x", ok)
            + _success_rows("f", "s2", "y", ok)       # rl worse than x and y in s2
            + _success_rows("f", "s3", "rl", ok) + _success_rows("f", "s3", "x", ok)
            + _success_rows("f", "s3", "y", ok)
            + _success_rows("f", "s1", "es", bad, policy="none"))  # no policy: every rung
    ctrls = ["rl", "x", "y", "es"]
    pairs = compare_pairs(rows, ctrls, {"f": "final_d2"})
    assert len(pairs) == 6 + 3 + 3  # es has records in s1 only
    assert {(p.a, p.b) for p in pairs} == {(a, b) for i, a in enumerate(ctrls)
                                           for b in ctrls[i + 1:]}
    env = envelope(pairs, ctrls)
    assert env["x"] == []
    (y,) = env["y"]
    assert (y.family, y.severity, y.policy) == ("f", "s1", "p")
    assert sorted(c for c, _, _ in y.worse_than) == ["rl", "x"]
    # d2 differs by 2 mm on the discordant seeds only: the t-test says it too, not only
    # McNemar
    assert all("success" in ends for _, ends, _ in y.worse_than)
    assert [(e.severity, sorted(c for c, _, _ in e.worse_than)) for e in env["rl"]] == [
        ("s2", ["x", "y"])]
    assert [(e.severity, sorted(c for c, _, _ in e.worse_than)) for e in env["es"]] == [
        ("s1", ["rl", "x"])]
    assert all(p < ALPHA_ for e in env["y"] for _, _, p in e.worse_than)
    d = y.to_dict()
    assert d["severity"] == "s1" and {w["controller"] for w in d["worse_than"]} == {"rl", "x"}


def test_the_own_family_rule_can_fail_where_holm_over_every_controller_passes() -> None:
    from esdrl.experiments.atlas.claims import envelope, own_family, scoreboard
    from esdrl.experiments.families import family
    from esdrl.experiments.metrics import summarize

    fam = family("push-mass")
    sev = [s.label for s in fam.severities]
    base = np.linspace(0.02, 0.035, 20)
    pattern = np.array([1.0, -1.0] * 10)  # a fixed zero-mean spread: p known in advance
    rows: list[dict[str, Any]] = []
    for s in sev:
        rows += _rows(fam.name, s, "rl", list(base))
        # "many" differs from RL-only by a zero-mean spread in every cell (p = 1): it
        # only makes the family of tests larger
        rows += _rows(fam.name, s, "many", list(base + 0.01 * pattern))
        # "one" is 4.5 mm worse in the first cell (p = 0.004), the same elsewhere
        rows += _rows(fam.name, s, "one", list(base + (0.0045 + 0.006 * pattern
                                                       if s == sev[0] else 0.0)))
    ctrls = ["many", "one"]
    comps = compare_cells(rows, ctrls, {fam.name: "final_d2"})
    mine = [c for c in comps if c.a == "one"]
    cell0 = next(c for c in mine if c.where["severity"] == sev[0])
    assert cell0.p == pytest.approx(0.004036, rel=1e-3)
    assert cell0.outcome == "none"  # Holm over 2 x 2 x 4 tests: 16 p > 0.05
    own = {c.where["severity"]: c for c in own_family(comps, "one")}
    assert own[sev[0]].outcome == "loss"  # Holm over its own 2 x 4 tests: 8 p < 0.05
    assert own[sev[0]].p_holm < cell0.p_holm
    cells = {}
    for r in rows:
        cells.setdefault((r["family"], r["severity"], r["controller"], r["policy"]), []).append(r)
    summaries = {k: summarize(v) for k, v in cells.items()}
    board = {r.controller: r for r in scoreboard(comps, [fam], summaries, ctrls,
                                                 envelope([], ["rl", *ctrls]))}
    assert board["one"].never_worse and board["one"].never_worse_own is False
    assert sum((board["one"].own_losses or {}).values()) == 1
    assert board["one"].endpoint_losses == {"metric": 0, "success": 0}
    assert board["one"].envelope == 0 and board["one"].own_win_families == ()


def test_scoreboard_and_envelope_text_show_both_endpoints_and_the_cells() -> None:
    from esdrl.experiments.atlas.claims import EnvelopeCell, ScoreRow
    from esdrl.experiments.atlas.writeup import envelope_sentence, scoreboard_blocks

    fams = [f for f in atlas_families() if f.name in ("pnp-mass", "pnp-reverse-y")]
    row = ScoreRow("es-rescue", {"tuning": 10, "held-out": 4}, {"tuning": 3, "held-out": 1},
                   {"tuning": 0, "held-out": 0}, 5, 2, 0.5, 0.1,
                   endpoint_wins={"metric": 3, "success": 2},
                   endpoint_losses={"metric": 0, "success": 0},
                   own_wins={"tuning": 4, "held-out": 1}, own_losses={"tuning": 1, "held-out": 0},
                   own_win_families=("pnp-reverse-y", "pnp-mass"), envelope=1)
    head, (cells,) = scoreboard_blocks([row])[0].content
    assert cells[1:7] == ["3 / 0 of 10", "1 / 0 of 4", "3 / 2; 0 / 0", "**yes**",
                          "no (1 losses); 5 wins in 2 families", "1"]
    assert "never worse, Holm over its own cells and both endpoints" in head
    e = EnvelopeCell("es-rescue", "pnp-reverse-y", "k=30", "pick-and-place-top",
                     (("es-drl", ("success",), 0.001),))
    s = envelope_sentence("es-rescue", [e], 14, fams)
    assert s == ("**ES-rescue** is significantly worse than another controller in 1 of 14 "
                 "cells: pnp-reverse-y k=30 pick-and-place-top (than ES-DRL on success).")
    many = [replace(e, severity=f"k={k}") for k in range(25)]
    assert envelope_sentence("es-rescue", many, 30, fams).endswith("cells: pnp-reverse-y 25.")
    assert "in none of its 14 cells" in envelope_sentence("es-rescue", [], 14, fams)


def test_figures_drawn_on_workers_are_the_bytes_drawn_in_process(tmp_path: Path) -> None:
    """--jobs 2 draws the figures on two spawned workers and writes their bytes here: the
    same PNGs, byte for byte, as --jobs 1 draws in-process, listed in the folder's marker
    (a third write-up, in-process, may replace them)."""
    cfg = AtlasConfig(families=("push-mass",), ladder=str(_ladder(tmp_path)),
                      seeds=2, max_horizon=3, run=RunOptions(jobs=1, progress=False))
    out = tmp_path / "atlas"
    run_atlas(out, cfg, announce=False)
    names = ("push-mass.png", "heatmap-push.png")
    here = {n: (out / "figures" / n).read_bytes() for n in names}
    for n in names:
        (out / "figures" / n).unlink()  # drawn again, not left over
    again = run_atlas(out, replace(cfg, run=RunOptions(jobs=2, progress=False)),
                      announce=False)
    assert again.new_episodes == 0
    assert {n: (out / "figures" / n).read_bytes() for n in names} == here
    run_atlas(out, cfg, announce=False)  # the workers' files are this folder's own
    assert {n: (out / "figures" / n).read_bytes() for n in names} == here
