"""The recipe config base (esdrl.experiments.recipe): the size fields every recipe's config
shares, checked once, recorded in run.json after the recipe's own fields as they always
were; the command line's words for its errors."""

from __future__ import annotations

import json
import pathlib

import pytest

from esdrl.cli import main
from esdrl.experiments.atlas import AtlasConfig
from esdrl.experiments.reproduce import ReproduceConfig
from esdrl.experiments.runner import RunOptions
from esdrl.experiments.specs import SWEEP_SEED0
from esdrl.experiments.sweep import OptunaSweepConfig

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("kw", "message"), [
    ({"seeds": 0}, r"number of seeds must be >= 1, got 0"),
    ({"first_seed": -1}, r"first_seed must be >= 0 \(a reset seed\), got -1"),
    ({"max_horizon": 0}, r"max_horizon must be >= 1, got 0"),
    ({"seeds": 3, "first_seed": SWEEP_SEED0 - 1}, r"overlap the sweep's seeds"),
])
def test_the_size_is_refused_once_naming_the_field(kw: dict[str, int], message: str) -> None:
    for cls in (ReproduceConfig, AtlasConfig):
        with pytest.raises(ValueError, match=message):
            cls(**kw)  # type: ignore[arg-type]


def test_a_sweep_runs_no_evaluation_seeds() -> None:
    with pytest.raises(ValueError, match="seeds come from rungs in a sweep"):
        OptunaSweepConfig(seeds=3)
    with pytest.raises(ValueError, match="first_seed is for evaluation seeds"):
        OptunaSweepConfig(first_seed=5)
    assert OptunaSweepConfig().n_seeds == 0


def test_the_default_seeds_are_the_recipes_full_and_quick() -> None:
    assert (ReproduceConfig().n_seeds, ReproduceConfig(quick=True).n_seeds) == (30, 8)
    assert (AtlasConfig().n_seeds, AtlasConfig(quick=True).n_seeds) == (20, 3)
    assert AtlasConfig(quick=True, seeds=2, first_seed=7).eval_seeds() == [7, 8]


@pytest.mark.parametrize(("cfg", "committed"), [
    (ReproduceConfig(), "docs/results/run.json"),
    (AtlasConfig(), "docs/atlas-quick/run.json"),
    (OptunaSweepConfig(), "src/esdrl/sweeps/tuning/run.json"),
])
def test_run_json_records_the_keys_it_always_had_in_their_order(
    cfg: ReproduceConfig | AtlasConfig | OptunaSweepConfig, committed: str,
) -> None:
    """The committed folders are rerun in place and their run.json compared."""
    recorded = json.loads((ROOT / committed).read_text())["config"]
    assert list(cfg.to_dict()) == list(recorded)


def test_the_run_options_go_to_the_runner_and_the_size_stays_with_the_recipe() -> None:
    cfg = AtlasConfig(seeds=2, max_horizon=4, run=RunOptions(jobs=3, progress=False))
    assert cfg.run == RunOptions(jobs=3, progress=False)
    d = cfg.to_dict()
    assert list(d)[-6:] == ["jobs", "backend", "progress", "seeds", "first_seed", "max_horizon"]
    assert [d[k] for k in list(d)[-6:]] == [3, "local", False, 2, 0, 4]


@pytest.mark.parametrize(("argv", "expected"), [
    (["atlas", "--plan", "--seeds", "0"], "esdrl atlas: error: --seeds must be >= 1, got 0"),
    (["atlas", "--plan", "--max-horizon", "0"],
     "esdrl atlas: error: --max-horizon must be >= 1, got 0"),
    (["reproduce", "--first-seed", "-2"],
     "esdrl reproduce: error: --first-seed must be >= 0 (a reset seed), got -2"),
    (["reproduce", "--jobs", "0"], "esdrl reproduce: error: --jobs must be >= 1, got 0"),
    (["sweep", "--seed", "-1"], "esdrl sweep: error: --seed -1: must be an integer in "
     "[0, 4294967295]"),
])
def test_the_cli_names_its_options_in_an_error(
    argv: list[str], expected: str, tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    if argv[0] == "sweep":
        pytest.importorskip("optuna")
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.strip() == expected
    assert not (tmp_path / "o").exists()
