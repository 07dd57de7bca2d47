"""Tests of `esdrl.experiments`: metrics on known trajectories, intervals, seeds, and a tiny
end-to-end reproduce run that writes every file and skips finished episodes on a rerun."""

from __future__ import annotations

import csv
import json
import math
import pathlib
import re

import numpy as np
import pytest
import torch

from esdrl.control import CONTROLLERS, ESParams
from esdrl.experiments import ReproduceConfig, Trajectory, episode_metrics, reproduce
from esdrl.experiments.metrics import mean_ci, student_t_975, summarize, wilson_interval
from esdrl.experiments.reproduce import portable_path
from esdrl.experiments.runner import EPISODES_FILE, EpisodeJob, PolicyRef, read_jsonl
from esdrl.experiments.settings import ALT_READING_SETTINGS, ES_SETTINGS, ES_SETTINGS_VERSION
from esdrl.experiments.specs import (
    EXPERIMENTS,
    check_disjoint,
    eval_seeds,
    experiment_variants,
    sweep_seeds,
)

REQUIRED = ("experiment", "controller", "seed", "final_d2", "min_d2", "time_to_goal",
            "tracking_error", "fraction_within_goal", "off_table", "contact_losses")


def _traj(d2: list[float], signal: list[bool], beta: list[int], *, switch: bool,
          off: bool = False, horizon: int | None = None) -> Trajectory:
    return Trajectory(d2=np.array(d2), signal=np.array(signal),
                      beta=np.array(beta, dtype=np.int8), off_table=off,
                      horizon=horizon or len(beta), has_switch=switch)


# -- metrics --------------------------------------------------------------------------------
def test_metrics_of_a_synthetic_switching_episode_have_the_known_values() -> None:
    d2 = [0.30, 0.25, 0.20, 0.10, 0.04, 0.06, 0.03, 0.02]
    sig = [False, False, True, True, False, True, False, True]
    beta = [1, 1, 0, 0, 0, 0, 0]
    m = episode_metrics(_traj(d2, sig, beta, switch=True))
    assert m["t_c"] == 2 and m["n_handoffs"] == 1 and m["first_contact"] == 2
    assert m["final_d2"] == 0.02 and m["min_d2"] == 0.02
    assert m["time_to_goal"] == 4
    assert m["tracking_error"] == pytest.approx(np.mean([0.10, 0.04, 0.06, 0.03, 0.02]))
    assert m["fraction_within_goal"] == pytest.approx(3 / 7)
    assert m["contact_losses"] == 2  # True->False at 3->4 and 5->6
    assert m["last_contact"] == 7 and m["d2_at_t_c"] == 0.20
    assert m["mean_d2"] == pytest.approx(np.mean(d2[1:]))
    assert m["success"] and not m["off_table"] and m["steps"] == 7


def test_metrics_without_a_switch_count_from_the_first_step_and_first_contact() -> None:
    d2 = [0.3, 0.2, 0.2, 0.2]
    m = episode_metrics(_traj(d2, [False, True, False, False], [1, 1, 1], switch=False))
    assert m["t_c"] is None and m["first_contact"] == 1
    assert math.isnan(m["time_to_goal"])
    assert m["tracking_error"] == pytest.approx(0.2) and m["contact_losses"] == 1
    assert not m["success"]


def test_an_episode_cut_short_counts_the_missing_steps_at_its_final_distance() -> None:
    m = episode_metrics(_traj([0.1, 0.04, 0.5], [False] * 3, [1, 1], switch=False,
                              off=True, horizon=10))
    assert m["fraction_within_goal"] == pytest.approx(0.1)
    assert m["mean_d2"] == pytest.approx((0.04 + 9 * 0.5) / 10)
    assert m["tracking_error"] == m["mean_d2"]
    assert m["off_table"] and not m["success"]


def test_student_t_quantiles_match_the_tables() -> None:
    # Standard tables: t_{0.975} for df = 1, 19, 40, 60, 120.
    for df, t in ((1, 12.706), (19, 2.093), (40, 2.021), (60, 2.000), (120, 1.980)):
        assert student_t_975(df) == pytest.approx(t, abs=1.5e-3)


def test_mean_ci_and_wilson_give_the_textbook_intervals() -> None:
    m, h, n = mean_ci([2.0, 4.0, 6.0, 8.0])
    assert (m, n) == (5.0, 4)
    # t_{0.975, 3} = 3.1824 in 4-digit tables (3.18245 exactly).
    assert h == pytest.approx(3.1824 * np.std([2, 4, 6, 8], ddof=1) / 2, rel=2e-5)
    lo, hi = wilson_interval(10, 20)  # p = 0.5, n = 20 -> [0.299, 0.701]
    assert (lo, hi) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert wilson_interval(20, 20)[1] == 1.0


def test_summary_averages_time_to_goal_over_episodes_that_reached_it() -> None:
    recs = [{"final_d2": 0.1, "min_d2": 0.0, "time_to_goal": t, "tracking_error": 0.1,
             "fraction_within_goal": 0.0, "contact_losses": 0, "mean_d2": 0.1,
             "success": t is not None, "off_table": False} for t in (10, None, 20)]
    s = summarize(recs)
    assert s.means["time_to_goal"][0] == 15.0 and s.rates["reached_goal"][3] == 2


# -- experiment definitions ------------------------------------------------------------------
def test_sweep_seeds_are_disjoint_from_evaluation_seeds() -> None:
    check_disjoint(eval_seeds(1000), sweep_seeds(100))
    with pytest.raises(ValueError, match="overlap"):
        check_disjoint([1, 2, 3], [3, 4])


def test_every_experiment_has_variants_with_a_committed_es_setting() -> None:
    variants = experiment_variants(EXPERIMENTS)
    assert {v.experiment for v in variants} == set(EXPERIMENTS)
    for v in variants:
        assert v.settings_key in ES_SETTINGS
        for kind in ("es-drl", "es"):
            ESParams.from_dict(ES_SETTINGS[v.settings_key][kind])


def test_committed_settings_are_the_sweeps_choice() -> None:
    """Every controller's committed setting, and the other ES-DRL reading's, is the Optuna
    sweep's choice in ``sweeps/optuna_sweep.json`` (the old grid files are history)."""
    from esdrl.control import REGISTRY
    from esdrl.experiments.optuna_sweep import read_results

    sweep = pathlib.Path(__file__).resolve().parents[1] / "sweeps" / "optuna_sweep.json"
    data = read_results(sweep)
    kinds = {s.settings_kind: s for s in REGISTRY.values() if s.settings_kind is not None}
    assert set(data["settings"]) == set(ES_SETTINGS)
    for key, per in ES_SETTINGS.items():
        assert set(data["settings"][key]) == set(per) == set(kinds)
        for kind, params in per.items():
            spec = kinds[kind]
            assert spec.params_from_dict(params) == spec.params_from_dict(
                data["settings"][key][kind]), (key, kind)
    assert set(data["alt_reading"]) == set(ALT_READING_SETTINGS)
    for key, params in ALT_READING_SETTINGS.items():
        assert ESParams.from_dict(params) == ESParams.from_dict(data["alt_reading"][key])
        assert params["reading"] != data["default_reading"]["es-drl"]


def test_config_hash_changes_with_what_changes_an_episode() -> None:
    v = experiment_variants(("E0",))[0]
    pol = PolicyRef("push", "/nowhere", "a" * 64)

    def job(**kw: object) -> EpisodeJob:
        args: dict[str, object] = dict(
            experiment="E0", variant=v.variant, task="push", env=v.env, controller="es-drl",
            seed=0, params=ESParams(), reacquire_after=None, policy=pol,
            settings_version=ES_SETTINGS_VERSION)
        args.update(kw)
        return EpisodeJob(**args)  # type: ignore[arg-type]

    base = job().config_hash()
    assert job(seed=5).config_hash() == base  # the seed is its own part of the key
    assert job(params=ESParams(alpha=0.02)).config_hash() != base
    assert job(policy=PolicyRef("push", "/nowhere", "b" * 64)).config_hash() != base
    rl = job(controller="rl").config_hash()
    assert job(controller="rl", params=ESParams(alpha=0.02)).config_hash() == rl


# -- end to end -----------------------------------------------------------------------------
def _random_policy(d: pathlib.Path, env_id: str, task: str) -> pathlib.Path:
    from esdrl.rl.networks import Actor
    from esdrl.rl.normalizer import IdentityNormalizer
    from esdrl.rl.policy import save_policy

    torch.manual_seed(0)
    save_policy(d, Actor(28, 4), IdentityNormalizer(25), IdentityNormalizer(3), {
        "env_id": env_id, "task": task, "obs_dim": 25, "goal_dim": 3, "act_dim": 4,
        "hidden": [256, 256], "epochs": 0})
    return d


@pytest.fixture(scope="module")
def policies(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, str]:
    d = tmp_path_factory.mktemp("policies")
    return (str(_random_policy(d / "push", "esdrl/FetchPush-v0", "push")),
            str(_random_policy(d / "pnp", "esdrl/FetchPickAndPlace-v0", "pick-and-place")))


def test_tiny_reproduce_writes_every_file_and_a_rerun_computes_nothing(
    tmp_path: pathlib.Path, policies: tuple[str, str]
) -> None:
    cfg = ReproduceConfig(quick=True, seeds=2, max_horizon=12, experiments=("E0", "E1", "E3"),
                          policy_push=policies[0], policy_pnp=policies[1], progress=False)
    res = reproduce(tmp_path, cfg)
    n = (2 + 1 + 1) * len(CONTROLLERS) * 2  # variants x controllers x seeds
    n_alt = (2 + 1 + 1) * 2  # ES-DRL with the other reading, per variant and seed
    assert res.new_episodes == n + n_alt and len(res.records) == n
    assert len(json.loads((tmp_path / "readings.json").read_text())) == n_alt
    data = json.loads((tmp_path / "results.json").read_text())
    assert len(data) == n and all(set(REQUIRED) <= set(r) and "config" in r for r in data)
    assert {r["controller"] for r in data} == set(CONTROLLERS)
    with (tmp_path / "results.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n and set(REQUIRED) <= set(rows[0])
    report = (tmp_path / "report.md").read_text()
    assert "E1" in report and "the claim that" in report
    page = (tmp_path / "report.html").read_text()
    assert "<b>Answer.</b>" in page and "src='figures/forest_vs_rl.png'" in page
    assert (tmp_path / "figures" / "fig_push.png").is_file()
    assert (tmp_path / "figures" / "fig_pick_and_place.png").is_file()
    assert (tmp_path / "figures" / "forest_vs_rl.png").is_file()
    first = report.split("## Headline")[0]
    assert "arXiv:2604.01142" in first and "Saxena, R. Fierro and A. Scheinker" in first
    assert "**Question.**" in first and "**Answer.**" in first
    assert "figures/forest_vs_rl.png" in first
    assert f"{n} episodes in the tables ({n} computed in this run, 0 resumed" in report
    assert f"plus {n_alt} of ES-DRL under the other reading ({n_alt} computed" in report
    _assert_no_absolute_path(tmp_path, policies)

    # An interrupted write leaves a torn last line: it is ignored, and nothing is recomputed.
    with (tmp_path / EPISODES_FILE).open("a") as f:
        f.write('{"key": "E0|push|rl|0|trunc')
    lines = (tmp_path / EPISODES_FILE).read_text().count("\n")
    again = reproduce(tmp_path, ReproduceConfig(**{**cfg.__dict__, "figures": False}))
    assert again.new_episodes == 0 and len(again.records) == n
    assert f"{n} episodes in the tables (0 computed in this run, {n} resumed" in (
        tmp_path / "report.md").read_text()
    assert (tmp_path / EPISODES_FILE).read_text().count("\n") == lines
    assert len(list(read_jsonl(tmp_path / EPISODES_FILE))) == n


_OUTPUTS = ("report.md", "report.html", "run.json", "results.json", "results.csv",
            "readings.json")
# A POSIX absolute path in running text or JSON: "/" after a quote, space, "(" or "=" (or
# at the start of a line), followed by a folder name and another "/".
_ABS = re.compile(r"""(?:^|[\s"'(=`])/(?:[\w.-]+/)+[\w.-]*""", re.M)


def _assert_no_absolute_path(out: pathlib.Path, policies: tuple[str, ...]) -> None:
    """No output names a file by a machine's absolute path (repo, package, out, policies)."""
    import esdrl

    roots = {str(out), str(out.resolve()), str(pathlib.Path(esdrl.__file__).resolve().parent),
             str(pathlib.Path.cwd()), *policies}
    for name in _OUTPUTS:
        text = (out / name).read_text()
        for root in roots:
            assert root not in text, f"{name} names {root}"
        hits = [m.group(0) for m in _ABS.finditer(text)]
        assert not hits, f"{name} has absolute paths {hits[:3]}"
    run = json.loads((out / "run.json").read_text())
    assert run["config"]["policy_push"].startswith("../")  # relative to the output folder
    assert {p["source"] for p in run["policies"].values()} == {
        run["config"]["policy_push"], run["config"]["policy_pnp"]}


def test_the_absolute_path_check_catches_one(tmp_path: pathlib.Path) -> None:
    for name in _OUTPUTS:
        (tmp_path / name).write_text("ok: policies/push-1234 and esdrl:policies/fetch-push\n")
    (tmp_path / "run.json").write_text(json.dumps({
        "config": {"policy_push": "../a", "policy_pnp": "../b"},
        "policies": {"push": {"source": "../a"}, "pnp": {"source": "../b"}}}))
    _assert_no_absolute_path(tmp_path, ())
    (tmp_path / "report.md").write_text('Policies: push: "/home/me/pol" (epochs 3)')
    with pytest.raises(AssertionError, match="absolute paths"):
        _assert_no_absolute_path(tmp_path, ())


def test_shipped_files_are_named_by_package_and_others_relative_to_the_output() -> None:
    from esdrl.rl.pretrained import pretrained_dir

    out = pathlib.Path("/data/run1")
    assert portable_path(pretrained_dir("pick-and-place"), out) == (
        "esdrl:policies/fetch-pick-and-place")
    assert portable_path("/data/run1/policies/push-ab", out) == "policies/push-ab"
    assert portable_path("/data/mine/pol", out) == "../mine/pol"


def test_worker_processes_give_the_same_episodes_as_one_process(
    tmp_path: pathlib.Path, policies: tuple[str, str]
) -> None:
    cfg = ReproduceConfig(seeds=2, max_horizon=8, experiments=("E0",),
                          controllers=("rl", "es-drl"), policy_push=policies[0],
                          policy_pnp=policies[1], progress=False, figures=False)
    one = reproduce(tmp_path / "one", cfg)
    two = reproduce(tmp_path / "two", ReproduceConfig(**{**cfg.__dict__, "jobs": 2}))
    strip = ("wall_s",)
    a = [{k: v for k, v in r.items() if k not in strip} for r in one.records]
    b = [{k: v for k, v in r.items() if k not in strip} for r in two.records]
    assert a == b


def test_a_missing_shipped_policy_names_the_override_flag(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import esdrl.rl.pretrained as pretrained

    monkeypatch.setattr(pretrained, "pretrained_dir", lambda task: tmp_path / "none" / task)
    with pytest.raises(FileNotFoundError, match=r"shipped policy missing: pass --policy-p"):
        reproduce(tmp_path, ReproduceConfig(experiments=("E0",), progress=False))


# -- report: statistics and the first screen -------------------------------------------------
def _rec(exp: str, variant: str, ctrl: str, seed: int, d2: float, *, off: bool = False,
         frac: float = 0.0, horizon: int = 50) -> dict[str, object]:
    return {"experiment": exp, "variant": variant, "controller": ctrl, "seed": seed,
            "final_d2": d2, "mean_d2": d2, "min_d2": d2, "tracking_error": d2,
            "time_to_goal": None, "fraction_within_goal": frac, "contact_losses": 0,
            "success": d2 <= 0.05 and not off, "off_table": off, "t_c": None,
            "config": {"env": {"horizon": horizon}}}


def _cells_with(shift: dict[str, float], controllers: tuple[str, ...], seeds: int = 12
                ) -> list[dict[str, object]]:
    """E0 push and E2 records: RL at 0.10 m plus noise, each controller ``shift[c]`` off."""
    rng = np.random.default_rng(1)
    out = []
    for exp, var in (("E0", "push"), ("E2", "friction-circle")):
        base = 0.10 + rng.normal(0, 0.01, seeds)
        for c in controllers:
            noise = rng.normal(0, 0.002, seeds)
            out += [_rec(exp, var, c, s, float(base[s] + shift.get(c, 0.0) + noise[s]),
                         off=exp == "E2" and c == "rl", frac=0.4)
                    for s in range(seeds)]
    return out


def _variants() -> list[object]:
    return [v for v in experiment_variants(("E0", "E2")) if v.variant != "pick-and-place"]


def test_comparisons_cover_every_controller_and_apply_holm_over_the_table() -> None:
    from esdrl.experiments.report import comparisons
    from esdrl.stats import holm

    ctrls = ("rl", "es", "es-drl", "es-goal", "es-residual")  # names the report never saw
    recs = _cells_with({"es": 0.1, "es-drl": 0.03, "es-goal": -0.03, "es-residual": 0.0},
                       ctrls)
    comps = comparisons(recs, _variants(), ctrls)  # type: ignore[arg-type]
    pairs = {(x.cell, x.controller, x.baseline) for x in comps}
    for cell in ("E0 push", "E2 friction-circle"):
        for c in ctrls[1:]:
            assert (cell, c, "rl") in pairs
        for c in ("es", "es-goal", "es-residual"):
            assert (cell, c, "es-drl") in pairs
    assert len(comps) == 2 * (4 + 3)
    assert [x.p_holm for x in comps] == pytest.approx(holm([x.test.p for x in comps]))
    out = {(x.cell, x.controller, x.baseline): x.outcome() for x in comps}
    assert out[("E0 push", "es-goal", "rl")] == "better"
    assert out[("E0 push", "es-drl", "rl")] == "worse"
    assert out[("E0 push", "es-residual", "rl")] == "n.s."
    assert {x.metric for x in comps if x.cell.startswith("E2")} == {"mean_d2"}


def test_the_answer_is_generated_from_the_numbers() -> None:
    from esdrl.experiments.report import _answer, comparisons

    ctrls = ("rl", "es-drl", "es-goal")
    v = _variants()
    worse = _cells_with({"es-drl": 0.03, "es-goal": -0.03}, ctrls)
    better = _cells_with({"es-drl": -0.03, "es-goal": 0.03}, ctrls)
    a = _answer(comparisons(worse, v, ctrls), worse, v, ctrls)  # type: ignore[arg-type]
    b = _answer(comparisons(better, v, ctrls), better, v, ctrls)  # type: ignore[arg-type]
    assert a != b
    assert "ES-DRL ends closer to the goal than RL-only in 0 of 2 cells (none), farther in 2" in a
    assert "in 2 of 2 cells (E0 push, E2 friction-circle), farther in 0" in b
    assert a.startswith("Mostly no") and b.startswith("Yes")
    assert "ES-goal is better than RL-only in 2" in a
    # E2: RL drops the block off the table in every episode; the answer says so.
    assert "RL-only in E2 friction-circle (12/12)" in a
    assert len(re.findall(r"[.!?](?:\s|$)", a)) == 3  # three sentences


def test_headline_reports_tracking_cells_by_time_in_goal_and_shows_off_table() -> None:
    from esdrl.experiments.report import _headline

    ctrls = ("rl", "es-drl")
    recs = _cells_with({"es-drl": 0.03}, ctrls)
    table = _headline(recs, _variants(), ctrls)[0].content  # type: ignore[arg-type]
    head, rows = table
    assert head == ["cell", "primary metric", "RL-only", "ES-DRL"]
    e0, e2 = rows
    assert e0[1] == "final d2" and "/12 ok" in e0[2] and "off 0/12" in e0[2]
    assert e2[1] == "mean d2" and "40% in goal" in e2[2] and "ok" not in e2[2]
    assert "off 12/12" in e2[2]


def test_intervals_are_cut_to_the_metric_range() -> None:
    from esdrl.experiments.report import _ci, _pm

    assert _ci("time_to_goal", (36.5, 463.8, 2), 1, horizon=100) == "36.5 [0.0, 100.0]"
    assert _ci("fraction_within_goal", (0.46, 5.88, 2), 2) == "0.46 [0.00, 1.00]"
    assert _ci("final_d2", (0.036, 0.030, 30)) == "0.036 ± 0.030"
    assert _ci("final_d2", (0.02, 0.05, 3)) == "0.020 [0.000, 0.070]"
    assert _pm(-0.5, 0.1) == "-0.500 ± 0.100"  # a difference has no floor


def test_verdict_uses_the_holm_adjusted_p_value_when_given() -> None:
    from esdrl.experiments.report import verdict

    # Unadjusted, the interval excludes 0; Holm-adjusted, it is not significant.
    assert verdict(-0.02, 0.015, 30).startswith("holds (the paired 95%")
    assert verdict(-0.02, 0.015, 30, 0.2, 26).startswith("holds in the mean but not")
    assert "Holm-adjusted p = 0.004 over 26 tests" in verdict(0.05, 0.01, 30, 0.004, 26)


def test_d2_bands_hold_an_early_ended_episode_at_its_last_value_to_the_horizon() -> None:
    from esdrl.experiments.figures import _padded

    d = _padded([[0.3, 0.2, 0.1], [0.3, 0.25, 0.2, 0.4, 0.5]], 7)
    assert d.shape == (2, 7)
    assert list(d[0]) == [0.3, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1]
    assert list(d[1, 4:]) == [0.5, 0.5, 0.5]


def test_an_unknown_controller_gets_a_label_and_its_own_colour() -> None:
    from esdrl.experiments.labels import COLORS, color, label

    assert label("es-new") == "es-new" and label("rl") == "RL-only"
    assert color("es-new") not in COLORS.values()


def test_variant_sweep_halves_flags_edges_and_resumes(
    tmp_path: pathlib.Path, policies: tuple[str, str]
) -> None:
    from esdrl.experiments.variant_sweep import VariantSweepConfig, run_variant_sweep

    grid = {"es-goal": {"alpha": (1e-4, 1e-3), "k": (10.0, 30.0), "dt": (0.359,),
                        "bound": (0.01, 0.05), "start": ("t0", "t_c")}}
    cfg = VariantSweepConfig(keys=("push",), variants=("es-goal",), max_horizon=4,
                             rounds=((1, 3), (2, 1)), max_extensions=1, grid=grid,
                             policy_push=policies[0], policy_pnp=policies[1], progress=False)
    s = run_variant_sweep(tmp_path, cfg, tmp_path / "vs")
    c = s["chosen"]["push"]["es-goal"]
    rows = [r for r in s["rows"] if r["controller"] == "es-goal"]
    assert len([r for r in rows if r["round"] != "edge"]) == 16  # the whole product
    assert sum(r["round"] == 2 for r in rows) == 3  # the best 3 went on
    assert c["n"] == 2 * 2  # last round: 2 seeds x the short-episode multiplier
    # Every axis whose value was at an edge grew by one value (max_extensions=1).
    for axis in ("alpha", "k", "dt", "bound"):
        assert len(c["grid"][axis]) == len(grid["es-goal"][axis]) + 1
    assert s["settings"]["push"]["es-goal"] == c["params"]
    assert (tmp_path / "vs.json").is_file() and (tmp_path / "vs.csv").is_file()
    assert str(tmp_path) not in (tmp_path / "vs.json").read_text()  # no machine paths
    lines = (tmp_path / EPISODES_FILE).read_text().count("\n")
    assert run_variant_sweep(tmp_path, cfg, tmp_path / "vs2")["settings"] == s["settings"]
    assert (tmp_path / EPISODES_FILE).read_text().count("\n") == lines  # nothing recomputed


def test_the_report_shows_the_rollout_gifs_of_its_folder_by_relative_path(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.experiments.report import _media_blocks, render_markdown

    assert _media_blocks(tmp_path) == []
    (tmp_path / "media").mkdir()
    for name in ("e2.gif", "e1.gif"):
        (tmp_path / "media" / name).write_bytes(b"GIF89a")
    md = render_markdown(_media_blocks(tmp_path))
    assert md.index("](media/e1.gif)") < md.index("](media/e2.gif)")
    assert str(tmp_path) not in md
