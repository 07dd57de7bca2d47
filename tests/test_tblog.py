"""``esdrl train --tensorboard DIR``: every epoch row of metrics.csv is in the event file,
read back with TensorBoard's own reader."""

from __future__ import annotations

import csv
import pathlib

import pytest

from esdrl.cli import main

pytest.importorskip("tensorboard")


def test_train_logs_each_epoch_row_to_tensorboard(tmp_path: pathlib.Path) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run, tb = tmp_path / "run", tmp_path / "tb"
    sets = ["--set", "episodes_per_epoch=2", "--set", "updates_per_cycle=2", "--set",
            "batch_size=16", "--set", "buffer_episodes=20", "--set", "eval_episodes=1",
            "--set", "hidden=16,16"]
    assert main(["train", "push", "--out", str(run), "--epochs", "2", "--no-progress",
                 "--tensorboard", str(tb), *sets]) == 0
    with (run / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2
    acc = EventAccumulator(str(tb))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {f"train/{k}" for k in rows[0] if k != "epoch"} == tags
    for key in ("success_rate", "eval_final_d2", "critic_loss", "env_steps"):
        events = acc.Scalars(f"train/{key}")
        assert [e.step for e in events] == [1, 2]
        assert [e.value for e in events] == pytest.approx([float(r[key]) for r in rows],
                                                          rel=1e-6)
    assert "config/text_summary" in acc.Tags()["tensors"]  # the TrainConfig, once


def test_tensorboard_logger_without_the_package_names_the_extra(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    from esdrl.rl.tblog import TensorBoardLogger

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    with pytest.raises(ValueError, match=r"esdrl\[tensorboard\]"):
        TensorBoardLogger(tmp_path / "tb")
