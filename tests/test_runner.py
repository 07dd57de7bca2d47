"""The runner every recipe hands its jobs to (esdrl.experiments.runner): the options they
share, checked and recorded, and an interrupt that keeps the finished episodes."""

from __future__ import annotations

import pathlib

import pytest
from _helpers import cli, one_line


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


def test_ctrl_c_during_reproduce_keeps_the_finished_episodes(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import esdrl.experiments.runner as runner
    from esdrl.experiments.jobs import EpisodeJob
    from esdrl.experiments.store import EPISODES_FILE, read_jsonl

    run_job, done = runner.run_job, []

    def two_then_ctrl_c(job: EpisodeJob) -> dict[str, object]:
        if len(done) == 2:
            raise KeyboardInterrupt  # what SIGINT raises in the driver
        done.append(job)
        return run_job(job)

    monkeypatch.setattr(runner, "run_job", two_then_ctrl_c)
    out = tmp_path / "r"
    code, err = cli("reproduce", "--quick", "--experiments", "E0", "--seeds", "1", "--jobs", "1",
                    "--no-figures", "--no-progress", "--out", str(out), capsys=capsys)
    assert code == 130 and "interrupted" in one_line(err) and "kept" in err
    assert len(list(read_jsonl(out / EPISODES_FILE))) == 2
