"""Helpers that several test files share (tests/ is on sys.path: ``from _helpers import
tiny``); fixtures they share are in tests/conftest.py."""

from __future__ import annotations

import json
import pathlib
import shutil
import warnings
from pathlib import Path
from typing import Any

import mujoco
import pytest

import esdrl  # noqa: F401  (registers the envs)
from esdrl.rl import TrainConfig, preset
from esdrl.rl.checkpoint import latest_checkpoint_dir
from esdrl.rl.pretrained import pretrained_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]


SHIPPED = ROOT / "src" / "esdrl" / "policies"


def tiny(task: str = "push", **kw: object) -> TrainConfig:
    """A config that trains in about a second: 2-episode epochs, few small updates."""
    base = dict(n_epochs=2, episodes_per_epoch=2, updates_per_cycle=3, batch_size=32,
                buffer_episodes=50, eval_episodes=1, hidden=(32, 32))
    base.update(kw)
    return preset("fast", task, **base)  # type: ignore[arg-type]


def _esdrl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``esdrl ARGS`` in this process (the entry point as a process: tests/test_install.py,
    tests/test_cli.py's Ctrl-C): the exit code, stdout and stderr. An exception escaping
    ``main`` fails the test, so "no traceback" is what it checks."""
    from esdrl.cli import main

    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as e:  # argparse's own errors
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def cli(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run the CLI in-process (``_esdrl``); return (exit code, stderr)."""
    code, _, err = _esdrl(capsys, *args)
    return code, err


def one_line(err: str) -> str:
    """The one line of ``err`` (a test fails on more, or on a traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def saved_epoch(run_dir: pathlib.Path) -> int:
    """The epoch counter of the checkpoint ``--resume`` would load (no warnings allowed)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a skipped, incomplete candidate fails the test
        d = latest_checkpoint_dir(run_dir)
    assert d is not None, f"no complete checkpoint in {sorted(p.name for p in run_dir.iterdir())}"
    return int(json.loads((d / "state.json").read_text())["counters"]["epoch"])


def leftovers(run_dir: pathlib.Path) -> list[str]:
    """What a save left behind: temporary and half-removed files or folders."""
    return sorted(p.name for p in run_dir.rglob("*")
                  if p.name.endswith((".tmp", ".del")) or ".tmp" in p.name)


def _store_jobs(n: int) -> list:  # type: ignore[type-arg]
    from esdrl.control import ESParams
    from esdrl.experiments.episode import EnvSpec
    from esdrl.experiments.jobs import EpisodeJob

    return [EpisodeJob(experiment="F", variant="push", task="push",
                       env=EnvSpec("esdrl/FetchPush-v0", horizon=3), controller="es", seed=s,
                       params=ESParams(), reacquire_after=None, policy=None,
                       settings_version="test") for s in range(n)]


def _edit_meta(d: pathlib.Path, **changes: Any) -> None:
    meta = json.loads((d / "policy.json").read_text())
    for k, v in changes.items():
        if v is None:
            del meta[k]
        else:
            meta[k] = v
    (d / "policy.json").write_text(json.dumps(meta))


def _block_qpos(env: Any) -> int:
    return int(env.model.jnt_qposadr[env.model.joint("object0:joint").id])


def _block_dof(env: Any) -> int:
    return int(env.model.jnt_dofadr[env.model.joint("object0:joint").id])


def _place_block(env: Any, x: float, y: float, z: float | None = None, vx: float = 0.0) -> None:
    a, v = _block_qpos(env), _block_dof(env)
    env.data.qpos[a : a + 7] = [x, y, env.height_offset if z is None else z, 1, 0, 0, 0]
    env.data.qvel[v : v + 6] = [vx, 0, 0, 0, 0, 0]
    mujoco.mj_forward(env.model, env.data)


def _rung_dir(folder: Path, name: str, success: float, **extra: Any) -> Path:
    folder.mkdir(parents=True)
    src = pretrained_dir("push")
    shutil.copy(src / "policy.safetensors", folder)
    # trailing whitespace: another snapshot (sha) of the same valid policy per rung
    pad = " " * (sum(map(ord, name)) % 97 + 1)
    (folder / "policy.json").write_text((src / "policy.json").read_text() + pad)
    (folder / "rung.json").write_text(json.dumps({
        "task": "push", "name": name, "success": success,
        "success_ci95": [success - 0.05, success + 0.05], "episodes": 200, **extra}))
    return folder / "rung.json"
