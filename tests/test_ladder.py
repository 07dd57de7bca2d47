"""The policy ladder (esdrl.rl.ladder): each rung's success measured on episodes its
selection did not see, and ``rung.json``: its kind and randomisation ranges, read and
written."""

from __future__ import annotations

import json
import pathlib
from pathlib import Path

import pytest
from _helpers import _rung_dir, tiny

import esdrl  # noqa: F401
from esdrl.rl import Trainer, load_policy
from esdrl.rl.ladder import read_rung


def test_ladder_measures_each_rung_on_episodes_its_selection_did_not_see(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.rl.evaluate import evaluate_policy
    from esdrl.rl.ladder import make_ladder

    Trainer(tiny(), tmp_path / "run", snapshot_every=1).run(progress=False)
    rungs = make_ladder(tmp_path / "run", tmp_path / "ladder", targets=(0.3, 0.9),
                        select_episodes=2, select_seed=1, episodes=3, eval_seed=0,
                        train_command="esdrl train push ...", log=lambda _: None)
    assert [r.name for r in rungs] == ["push-30", "push-90"]
    for r in rungs:
        d = tmp_path / "ladder" / r.name
        rec = json.loads((d / "rung.json").read_text())
        assert rec["selection"]["seed"] == 1 and rec["eval_seed"] == 0
        # the stated success is the held-out measurement, reproducible with `esdrl eval`
        again = evaluate_policy(load_policy(d), episodes=3, seed=0)
        assert rec["success"] == again.success_rate
        assert "esdrl train push ..." in (d / "README.md").read_text()
    with pytest.raises(ValueError, match="select_seed and eval_seed must differ"):
        make_ladder(tmp_path / "run", tmp_path / "x", select_seed=0, eval_seed=0)


def test_rung_json_kind_and_ranges_are_read_and_optional(tmp_path: Path) -> None:
    old = read_rung(_rung_dir(tmp_path / "old", "push-old", 0.5))
    assert old.kind == "nominal" and old.randomize is None
    dr = read_rung(_rung_dir(tmp_path / "dr", "push-dr", 0.5, kind="dr",
                             randomize={"friction": [0.5, 5], "gain": [0.25, 1]}))
    assert dr.kind == "dr" and dr.randomize == {"friction": (0.5, 5.0), "gain": (0.25, 1.0)}
    assert dr.to_dict()["randomize"] == {"friction": [0.5, 5.0], "gain": [0.25, 1.0]}
    for i, (extra, word) in enumerate((
        ({"kind": "dream"}, "kind must be one of"),
        ({"kind": "dr"}, "must state its randomize ranges"),
        ({"kind": "dr", "randomize": {"mass": [3, 1]}}, "mass=3:1"),
        ({"kind": "dr", "randomize": {"speed": [1, 2]}}, "randomize="),
        ({"kind": "dr", "randomize": [0.5, 5]}, "randomize must be an object"),
    )):
        f = _rung_dir(tmp_path / f"bad{i}", f"push-bad{i}", 0.5, **extra)
        with pytest.raises(ValueError, match=word) as err:
            read_rung(f)
        assert str(f) in str(err.value) and "\n" not in str(err.value)


def test_write_rung_record_marks_a_randomised_policy_as_dr(tmp_path: Path) -> None:
    from esdrl.rl import preset, train
    from esdrl.rl.ladder import write_rung_record

    cfg = preset("fast", "push", n_epochs=1, episodes_per_epoch=2, updates_per_cycle=1,
                 batch_size=16, buffer_episodes=10, eval_episodes=0, hidden=(16, 16),
                 randomize="mass=1:10,friction=0.5:5")
    train(cfg, tmp_path, progress=False)
    write_rung_record(tmp_path, "push-dr", episodes=2, command="test")
    r = read_rung(tmp_path / "rung.json")
    assert r.kind == "dr" and r.randomize == {"friction": (0.5, 5.0), "mass": (1.0, 10.0)}
    assert r.selection is not None and r.selection["snapshot"] == "final"
    sel = {"target": None, "snapshot": "epoch-0001", "episodes": 2, "seed": 1, "success": 0.5}
    write_rung_record(tmp_path, "push-dr", episodes=2, command="test", selection=sel)
    assert read_rung(tmp_path / "rung.json").selection == sel
    with pytest.raises(ValueError, match="equals eval_seed"):
        write_rung_record(tmp_path, "push-dr", episodes=2, selection={**sel, "seed": 0})
    with pytest.raises(ValueError, match="missing"):
        write_rung_record(tmp_path, "push-dr", episodes=2, selection={"seed": 1})
