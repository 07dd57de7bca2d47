"""Tests of the shared layer of `esdrl.experiments`: metrics on known trajectories, intervals,
seeds, committed settings, the episode config hash, RunOptions, the one comparison, the one
document model and the one palette."""

from __future__ import annotations

import math
import pathlib

import numpy as np
import pytest
from scipy import stats

from esdrl.control import ESParams
from esdrl.experiments import Trajectory, episode_metrics
from esdrl.experiments.jobs import EpisodeJob, PolicyRef
from esdrl.experiments.metrics import mean_ci, student_t_975, summarize, wilson_interval
from esdrl.experiments.settings import ALT_READING_SETTINGS, ES_SETTINGS, ES_SETTINGS_VERSION
from esdrl.experiments.specs import (
    EXPERIMENTS,
    eval_seeds,
    experiment_variants,
    sweep_seeds,
)
from esdrl.storage.outdir import portable_path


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
    assert not set(eval_seeds(1000)) & set(sweep_seeds(100))
    with pytest.raises(ValueError, match="overlap"):
        eval_seeds(3, sweep_seeds(1)[0] - 1)


def test_every_experiment_has_variants_with_a_committed_es_setting() -> None:
    variants = experiment_variants(EXPERIMENTS)
    assert {v.experiment for v in variants} == set(EXPERIMENTS)
    for v in variants:
        assert v.settings_key in ES_SETTINGS
        for kind in ("es-drl", "es"):
            ESParams.from_dict(ES_SETTINGS[v.settings_key][kind])


def test_committed_settings_are_the_sweeps_choice() -> None:
    """Every controller's committed setting, and the other ES-DRL reading's, is the choice
    of the committed sweep named for its kind in ``SWEEP_FILES`` (the old grid files are
    history)."""
    from esdrl.control import REGISTRY
    from esdrl.experiments.settings import SWEEP_FILES
    from esdrl.experiments.sweep import read_results

    sweeps = pathlib.Path(__file__).resolve().parents[1] / "sweeps"
    kinds = {s.settings_kind: s for s in REGISTRY.values() if s.settings_kind is not None}
    assert set(SWEEP_FILES) == set(kinds)
    files = {f: read_results(sweeps / f) for f in set(SWEEP_FILES.values())}
    for key, per in ES_SETTINGS.items():
        assert set(per) == set(kinds), key
        for kind, params in per.items():
            spec = kinds[kind]
            chosen = files[SWEEP_FILES[kind]]["settings"][key][kind]
            assert spec.params_from_dict(params) == spec.params_from_dict(chosen), (key, kind)
    data = files[SWEEP_FILES["es-drl"]]
    assert set(data["alt_reading"]) == set(ALT_READING_SETTINGS)
    for key, params in ALT_READING_SETTINGS.items():
        assert ESParams.from_dict(params) == ESParams.from_dict(data["alt_reading"][key])
        # the other reading: not the one the sweep chose for this key (per key, not one for all)
        assert params["reading"] != data["chosen"][key]["es-drl"] == ES_SETTINGS[key]["es-drl"][
            "reading"]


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


def test_shipped_files_are_named_by_package_and_others_relative_to_the_output() -> None:
    from esdrl.rl.pretrained import pretrained_dir

    out = pathlib.Path("/data/run1")
    assert portable_path(pretrained_dir("pick-and-place"), out) == (
        "esdrl:policies/fetch-pick-and-place")
    assert portable_path("/data/run1/policies/push-ab", out) == "policies/push-ab"
    assert portable_path("/data/mine/pol", out) == "../mine/pol"


def test_an_unknown_controller_gets_a_label_and_its_own_colour() -> None:
    from esdrl.experiments.palette import COLORS, color, label

    assert label("es-new") == "es-new" and label("rl") == "RL-only"
    assert color("es-new") not in COLORS.values()



# -- the options every recipe shares ---------------------------------------------------------
@pytest.mark.parametrize(("kw", "message"), [
    ({"jobs": 0}, r"jobs must be >= 1, got 0"),
    ({"backend": "dask"}, r"backend must be one of \('local', 'ray'\), got 'dask'"),
    ({"address": "head:6379"}, r"address 'head:6379' .* needs backend 'ray'"),
    ({"backend": "ray", "address": "head:port"}, r"address must be HOST:PORT .* 'head:port'"),
])
def test_run_options_refuse_a_bad_value_naming_it(kw: dict[str, object], message: str) -> None:
    from esdrl.experiments.runner import RunOptions

    with pytest.raises(ValueError, match=message):
        RunOptions(**kw)  # type: ignore[arg-type]


def test_every_recipe_config_records_its_run_options_flat_and_without_the_address() -> None:
    """run.json keeps the fields it always had (jobs, backend, seeds, ...), never a Ray
    address (a machine's, like an absolute path)."""
    from esdrl.experiments import ReproduceConfig
    from esdrl.experiments.atlas import AtlasConfig
    from esdrl.experiments.runner import RunOptions

    run = RunOptions(jobs=3, backend="ray", address="10.0.0.1:6379")
    for cfg in (ReproduceConfig(run=run, seeds=4, max_horizon=9),
                AtlasConfig(run=run, seeds=4, max_horizon=9)):
        d = cfg.to_dict()
        assert {k: d[k] for k in ("jobs", "backend", "seeds", "max_horizon", "progress")} == {
            "jobs": 3, "backend": "ray", "seeds": 4, "max_horizon": 9, "progress": True}
        assert "address" not in d and "run" not in d and "10.0.0.1" not in str(d)
        assert cfg.n_seeds == 4


# -- the one comparison -----------------------------------------------------------------------
def test_a_comparison_is_scipys_paired_t_test_and_its_outcome_follows_holm() -> None:
    from esdrl.experiments.compare import ALPHA, OUTCOMES, holm_adjust, paired

    rng = np.random.default_rng(3)
    b = rng.uniform(0.15, 0.25, 12)
    arms = {"better": b - 0.1 + rng.normal(0, 0.01, 12), "worse": b + 0.1 + rng.normal(0, 0.01, 12),
            "same": b + rng.normal(0, 0.02, 12)}

    def recs(v: np.ndarray, offset: int = 0) -> list[dict[str, object]]:
        return [{"seed": i + offset, "final_d2": float(x), "success": bool(x <= 0.05)}
                for i, x in enumerate(v)]

    raw = [paired({"arm": k}, k, "base", "final_d2", recs(v), recs(b)) for k, v in arms.items()]
    # a seed only one arm has is left out of the pairing
    raw.append(paired({"arm": "shifted"}, "shifted", "base", "final_d2",
                      recs(arms["better"], 6), recs(b)))
    out = holm_adjust(raw)
    for c, v in zip(out[:3], arms.values(), strict=True):
        assert c.p == pytest.approx(stats.ttest_rel(v, b).pvalue, rel=1e-12)
        assert c.mean == pytest.approx(float(np.mean(v - b)), rel=1e-12) and c.n == 12
    assert out[3].n == 6
    assert [c.p_holm for c in out] == pytest.approx(_holm([c.p for c in out]), rel=1e-12)
    assert [c.outcome for c in out[:3]] == ["win", "loss", "none"]
    assert all(c.outcome in OUTCOMES for c in out)
    assert all(c.significant == (c.p_holm < ALPHA) for c in out)
    assert out[0].successes == (int(np.sum(arms["better"] <= 0.05)), int(np.sum(b <= 0.05)))


def _holm(p: list[float]) -> list[float]:
    """Holm (1979) written out: sort, multiply the i-th smallest by m - i, running max."""
    m = len(p)
    order = sorted(range(m), key=lambda i: p[i])
    out, run = [0.0] * m, 0.0
    for rank, i in enumerate(order):
        run = max(run, min(1.0, (m - rank) * p[i]))
        out[i] = run
    return out


# -- the one document model -------------------------------------------------------------------
def test_one_document_renders_the_same_content_as_markdown_and_html() -> None:
    import html.parser

    from esdrl.experiments.document import Block, render_html, render_markdown

    blocks = [Block("h1", "Title"), Block("lead", ("Answer.", "a < b & c")),
              Block("ul", ["one", "two"]), Block("h4", "Small"),
              Block("table", (["x", "y"], [["1", "2"]])), Block("img", ("f/a.png", "cap")),
              Block("imgs", [("f/b.png", "b"), ("f/c.png", "c")]), Block("p", "end")]
    md = render_markdown(blocks)
    assert md == ("# Title\n\n**Answer.** a < b & c\n\n- one\n- two\n\n#### Small\n\n"
                  "| x | y |\n|---|---|\n| 1 | 2 |\n\n![cap](f/a.png)\n\n"
                  "![b](f/b.png)\n![c](f/c.png)\n\nend\n")

    class Text(html.parser.HTMLParser):
        def __init__(self) -> None:
            super().__init__()
            self.text: list[str] = []
            self.srcs: list[str] = []
            self.tag = ""

        def handle_data(self, data: str) -> None:
            if data.strip() and self.tag != "style":
                self.text.append(data.strip())

        def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
            self.tag = tag
            self.srcs += [v for k, v in attrs if k == "src" and v]

    page = Text()
    page.feed(render_html(blocks, title="T"))
    assert page.text == ["T", "Title", "Answer.", "a < b & c", "one", "two", "Small", "x", "y",
                         "1", "2", "cap", "b", "c", "end"]
    assert page.srcs == ["f/a.png", "f/b.png", "f/c.png"]
    with pytest.raises(ValueError, match=r"Block\.kind must be one of"):
        Block("h9", "x")
