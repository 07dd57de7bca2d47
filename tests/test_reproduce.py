"""Tests of ``esdrl reproduce`` (`esdrl.experiments.reproduce`): a tiny end-to-end run that
writes every file and skips finished episodes on a rerun; the report's comparisons, answer,
headline and verdicts on synthetic records with known outcomes, and its note of how much of
each E3 track lies beyond the table."""

from __future__ import annotations

import csv
import dataclasses
import json
import pathlib
import re

import numpy as np
import pytest
import torch

from esdrl.control import default_controllers
from esdrl.experiments import ReproduceConfig, RunOptions, reproduce
from esdrl.experiments.specs import experiment_variants
from esdrl.experiments.store import EPISODES_FILE, read_jsonl

#: What the recipe runs when no controllers are named (the composed ones, rl+id etc.,
#: are left out: ControllerSpec.in_reproduce).
CONTROLLERS = default_controllers("reproduce")

REQUIRED = ("experiment", "controller", "seed", "final_d2", "min_d2", "time_to_goal",
            "tracking_error", "fraction_within_goal", "off_table", "contact_losses")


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
    cfg = ReproduceConfig(quick=True, experiments=("E0", "E1", "E3"),
                          policy_push=policies[0], policy_pnp=policies[1],
                          seeds=2, max_horizon=12, run=RunOptions(progress=False))
    res = reproduce(tmp_path, cfg)
    n = (2 + 1 + 2) * len(CONTROLLERS) * 2  # variants (E3: track3d, inset) x controllers x seeds
    n_alt = (2 + 1 + 2) * 2  # ES-DRL with the other reading, per variant and seed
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
    again = reproduce(tmp_path, dataclasses.replace(cfg, figures=False))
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


def test_worker_processes_give_the_same_episodes_as_one_process(
    tmp_path: pathlib.Path, policies: tuple[str, str]
) -> None:
    run = RunOptions(progress=False)
    cfg = ReproduceConfig(experiments=("E0",), controllers=("rl", "es-drl"),
                          policy_push=policies[0], policy_pnp=policies[1], figures=False,
                          seeds=2, max_horizon=8, run=run)
    one = reproduce(tmp_path / "one", cfg)
    two = reproduce(tmp_path / "two", dataclasses.replace(
        cfg, run=dataclasses.replace(run, jobs=2)))
    strip = ("wall_s",)
    a = [{k: v for k, v in r.items() if k not in strip} for r in one.records]
    b = [{k: v for k, v in r.items() if k not in strip} for r in two.records]
    assert a == b


def test_reproduce_takes_a_callable_and_a_plugin_loaders_policy(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``--policy-push`` goes through the loader registry like ``esdrl eval``'s POLICY
    (before: "neither an SB3 .zip nor a shipped policy name"). A callable's episodes are
    keyed by its module's source, so editing the function computes them again."""
    import sys

    from esdrl.cli.app import main
    from esdrl.experiments.jobs import LOADER_FILE
    from esdrl.rl import loaders

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))
    monkeypatch.setitem(loaders._LOADERS, "const", loaders.PolicyLoader(
        "const", lambda s: s == "const-policy",
        lambda s, task: lambda obs: np.full(4, 0.5, dtype=np.float32)))
    act = "def pi(obs):\n    return [0.0, 0.0, {}, 0.0]\n"
    (tmp_path / "mypol.py").write_text(act.format(1.0))
    args = ["reproduce", "--quick", "--experiments", "E1", "--controllers", "rl", "--seeds",
            "1", "--max-horizon", "4", "--no-figures", "--no-progress"]

    def run(policy: str, out: str) -> dict[str, object]:
        capsys.readouterr()
        code = main([*args, "--policy-push", policy, "--out", out])
        captured = capsys.readouterr()
        assert code == 0, captured.err
        assert "1 computed now" in captured.out, captured.out
        return json.loads((tmp_path / out / "run.json").read_text())["policies"]["push"]

    try:
        first = run("mypol:pi", "a")
        sys.modules.pop("mypol")
        (tmp_path / "mypol.py").write_text(act.format(-1.0))  # another function
        second = run("mypol:pi", "a")  # same folder, new episode
        plugin = run("const-policy", "b")
    finally:
        sys.modules.pop("mypol", None)
    assert first["source"] == second["source"] == "mypol:pi"
    assert first["sha256"] != second["sha256"] and plugin["source"] == "const-policy"
    record = json.loads(next((tmp_path / "b" / "policies").glob(f"*/{LOADER_FILE}"))
                        .read_text())
    assert record["loader"] == "const" and record["argument"] == "const-policy"
    d2 = {r["config"]["policy"]["sha256"]: r["final_d2"]
          for r in read_jsonl(tmp_path / "a" / EPISODES_FILE)}
    assert len(d2) == 2  # both functions' episodes, each under its own key


def test_a_missing_shipped_policy_names_the_override_flag(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import esdrl.rl.pretrained as pretrained

    monkeypatch.setattr(pretrained, "pretrained_dir", lambda task: tmp_path / "none" / task)
    with pytest.raises(FileNotFoundError, match=r"shipped policy missing: pass --policy-p"):
        reproduce(tmp_path, ReproduceConfig(experiments=("E0",),
                                            run=RunOptions(progress=False)))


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
    from esdrl.experiments.reproduce.claims import cell_name, comparisons
    from esdrl.stats import holm

    ctrls = ("rl", "es", "es-drl", "es-goal", "es-residual")  # names the report never saw
    recs = _cells_with({"es": 0.1, "es-drl": 0.03, "es-goal": -0.03, "es-residual": 0.0},
                       ctrls)
    comps = comparisons(recs, _variants(), ctrls)  # type: ignore[arg-type]
    pairs = {(cell_name(x), x.a, x.b) for x in comps}
    for cell in ("E0 push", "E2 friction-circle"):
        for c in ctrls[1:]:
            assert (cell, c, "rl") in pairs
        for c in ("es", "es-goal", "es-residual"):
            assert (cell, c, "es-drl") in pairs
    assert len(comps) == 2 * (4 + 3)
    # success is a co-primary endpoint where the goal is fixed (E0), not where it moves (E2);
    # Holm over every test of both endpoints
    assert all((x.success_test is None) == (x.where["experiment"] == "E2") for x in comps)
    fixed = [i for i, x in enumerate(comps) if x.success_test is not None]
    both = holm([x.test.p for x in comps] + [comps[i].p_success for i in fixed])
    assert [x.p_holm for x in comps] == pytest.approx(both[:len(comps)])
    assert [comps[i].p_holm_success for i in fixed] == pytest.approx(both[len(comps):])
    out = {(cell_name(x), x.a, x.b): x.outcome for x in comps}
    assert out[("E0 push", "es-goal", "rl")] == "win"
    assert out[("E0 push", "es-drl", "rl")] == "loss"
    assert out[("E0 push", "es-residual", "rl")] == "none"
    assert {x.metric for x in comps if x.where["experiment"] == "E2"} == {"mean_d2"}


def test_the_answer_is_generated_from_the_numbers() -> None:
    from esdrl.experiments.reproduce.claims import report_findings

    ctrls = ("rl", "es-drl", "es-goal")
    v = _variants()
    worse = _cells_with({"es-drl": 0.03, "es-goal": -0.03}, ctrls)
    better = _cells_with({"es-drl": -0.03, "es-goal": 0.03}, ctrls)
    a = report_findings(worse, v, ctrls).answer  # type: ignore[arg-type]
    b = report_findings(better, v, ctrls).answer  # type: ignore[arg-type]
    assert a != b
    assert "ES-DRL does better than RL-only in 0 of 2 cells (none), worse in 2" in a
    assert "in 2 of 2 cells (E0 push, E2 friction-circle), worse in 0" in b
    assert a.startswith("Mostly no") and b.startswith("Yes")
    assert "ES-goal is better than RL-only in 2" in a
    # E2: RL drops the block off the table in every episode; the answer says so.
    assert "RL-only in E2 friction-circle (12/12)" in a
    assert len(re.findall(r"[.!?](?:\s|$)", a)) == 3  # three sentences


def test_headline_reports_tracking_cells_by_time_in_goal_and_shows_off_table() -> None:
    from esdrl.experiments.reproduce.claims import report_findings
    from esdrl.experiments.reproduce.report import _headline

    ctrls = ("rl", "es-drl")
    recs = _cells_with({"es-drl": 0.03}, ctrls)
    v = _variants()
    table = _headline(report_findings(recs, v, ctrls), v, ctrls)[0].content  # type: ignore[arg-type]
    head, rows = table
    assert head == ["cell", "primary metric", "RL-only", "ES-DRL"]
    e0, e2 = rows
    assert e0[1] == "final d2" and "/12 ok" in e0[2] and "off 0/12" in e0[2]
    assert e2[1] == "mean d2" and "40% in goal" in e2[2] and "ok" not in e2[2]
    assert "off 12/12" in e2[2]


def test_intervals_are_cut_to_the_metric_range() -> None:
    from esdrl.experiments.palette import format_metric, format_pm

    assert format_metric("time_to_goal", (36.5, 463.8, 2), 1, horizon=100) == (
        "36.5 [0.0, 100.0]")
    assert format_metric("fraction_within_goal", (0.46, 5.88, 2), 2) == "0.46 [0.00, 1.00]"
    assert format_metric("final_d2", (0.036, 0.030, 30)) == "0.036 ± 0.030"
    assert format_metric("final_d2", (0.02, 0.05, 3)) == "0.020 [0.000, 0.070]"
    assert format_pm(-0.5, 0.1) == "-0.500 ± 0.100"  # a difference has no floor


def test_verdict_uses_the_holm_adjusted_p_value_when_given() -> None:
    from esdrl.experiments.reproduce.claims import verdict

    # Unadjusted, the interval excludes 0; Holm-adjusted, it is not significant.
    assert verdict(-0.02, 0.015, 30).startswith("holds (the paired 95%")
    assert verdict(-0.02, 0.015, 30, 0.2, 26).startswith("holds in the mean but not")
    assert "Holm-adjusted p = 0.004 over 26 tests" in verdict(0.05, 0.01, 30, 0.004, 26)


def test_d2_bands_hold_an_early_ended_episode_at_its_last_value_to_the_horizon() -> None:
    from esdrl.experiments.reproduce.figures import _padded

    d = _padded([[0.3, 0.2, 0.1], [0.3, 0.25, 0.2, 0.4, 0.5]], 7)
    assert d.shape == (2, 7)
    assert list(d[0]) == [0.3, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1]
    assert list(d[1, 4:]) == [0.5, 0.5, 0.5]


def test_the_report_shows_the_rollout_gifs_of_its_folder_by_relative_path(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.experiments.document import render_markdown
    from esdrl.experiments.reproduce.report import _media_blocks

    assert _media_blocks(tmp_path) == []
    (tmp_path / "media").mkdir()
    for name in ("e2.gif", "e1.gif"):
        (tmp_path / "media" / name).write_bytes(b"GIF89a")
    md = render_markdown(_media_blocks(tmp_path))
    assert md.index("](media/e1.gif)") < md.index("](media/e2.gif)")
    assert str(tmp_path) not in md


# -- E3's tracks in the report --------------------------------------------------------------
def test_the_report_says_what_share_of_each_e3_track_is_beyond_the_table() -> None:
    from esdrl.experiments.reproduce.claims import track_note
    from esdrl.experiments.sweep.spaces import sweep_cells

    e3, e3i = experiment_variants(("E3",))
    assert "460 of the 2000 steps (23.0%), all of them beyond its near edge" in str(
        track_note(e3))
    assert "stays over the table top" in str(track_note(e3i))
    assert track_note(experiment_variants(("E1",))[0]) is None
    # the inset is a sensitivity check, never a cell the sweep judges a setting on
    assert not any("inset" in c.name for c in sweep_cells(("pick-and-place-track3d",))[
        "pick-and-place-track3d"])


def test_the_comparison_table_shows_both_endpoints_where_the_goal_is_fixed() -> None:
    from esdrl.experiments.reproduce.claims import comparisons
    from esdrl.experiments.reproduce.report import _comparison_blocks

    ctrls = ("rl", "es-drl")
    recs = _cells_with({"es-drl": -0.07}, ctrls)  # E0: es-drl ends near 0.03 m: successes
    comps = comparisons(recs, _variants(), ctrls)  # type: ignore[arg-type]
    table, legend = _comparison_blocks(comps, ctrls)
    (e0, e2) = table.content[1]
    assert e0[0] == "E0 push" and "; 12 vs 0 ok (p " in e0[2] and e0[2].endswith(" win")
    assert e2[0] == "E2 friction-circle" and " ok (p" not in e2[2]  # the goal moves
    assert "all 3 tests of this table, both endpoints together" in legend.content
