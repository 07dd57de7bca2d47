"""Faults and bad inputs (issue 12): nothing lost, nothing silent.

Faults are injected for real: a forked child process runs a checkpoint save and SIGKILLs
itself at the N-th filesystem operation (write, rename, unlink, rmdir, mkdir; the hook is
``esdrl.rl.checkpoint.fault_point``), or gets ENOSPC there, or runs under an
``RLIMIT_FSIZE`` so the kernel refuses the write. The parent then checks what is on disk
with the same code ``--resume`` uses, and, end to end, that the resumed run is bit-exact.
Bad inputs are tried through the public API and the CLI; each must fail with one line that
names the parameter and the value.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import pathlib
import resource
import shutil
import signal
import subprocess
import sys
import warnings
from collections.abc import Callable

import numpy as np
import pytest
import torch

import esdrl.rl.checkpoint as ckpt
from esdrl.outdir import MARKER, OutputDirError, claim_output_dir, output_kind
from esdrl.rl import CheckpointError, Trainer, load_policy, preset, train
from esdrl.rl.checkpoint import checkpoint_candidates, latest_checkpoint_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "src" / "esdrl" / "policies"


def tiny(task: str = "push", **kw: object):  # type: ignore[no-untyped-def]
    """The 1-second config of tests/test_rl.py: 2-episode epochs, few small updates."""
    base = dict(n_epochs=2, episodes_per_epoch=2, updates_per_cycle=3, batch_size=32,
                buffer_episodes=50, eval_episodes=1, hidden=(32, 32))
    base.update(kw)
    return preset("fast", task, **base)  # type: ignore[arg-type]


# -- running a save in a child process that dies at a chosen operation ------------------------
def in_child(fn: Callable[[], None], **env: str) -> int:
    """Run ``fn`` in a forked child with the fault variables ``env``; return how it ended:
    ``-signal`` if killed by a signal, else its exit code (0 ok, 3 CheckpointError, 1 other)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - runs in the child
        code = 1
        try:
            os.environ.update(env)
            ckpt.reset_fault_counter()
            warnings.simplefilter("ignore")
            fn()
            code = 0
        except CheckpointError:
            code = 3
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def saved_epoch(run_dir: pathlib.Path) -> int:
    """The epoch counter of the checkpoint ``--resume`` would load (no warnings allowed)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a skipped, incomplete candidate fails the test
        d = latest_checkpoint_dir(run_dir)
    assert d is not None, f"no complete checkpoint in {sorted(p.name for p in run_dir.iterdir())}"
    return int(json.loads((d / "state.json").read_text())["counters"]["epoch"])


def leftovers(run_dir: pathlib.Path) -> list[str]:
    return sorted(p.name for p in run_dir.rglob("*")
                  if p.name.endswith((".tmp", ".del")) or ".tmp" in p.name)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Trainer, pathlib.Path]:
    """A trainer after one epoch, with its run folder (one complete checkpoint)."""
    d = tmp_path_factory.mktemp("base") / "run"
    t = Trainer(tiny(n_epochs=1), d)
    t.run(progress=False)
    return t, d


def save_as(t: Trainer, run_dir: pathlib.Path, epoch: int) -> Callable[[], None]:
    """A save of ``t`` into ``run_dir`` whose checkpoint says ``epoch`` (to tell saves apart)."""
    def fn() -> None:
        t.run_dir, t.epoch = run_dir, epoch
        t.save()
    return fn


def ops_of_one_save(t: Trainer, tmp: pathlib.Path, base: pathlib.Path) -> list[str]:
    d = tmp / "count"
    shutil.copytree(base, d)
    log = tmp / "ops.log"
    assert in_child(save_as(t, d, 2), ESDRL_FAULT_LOG=str(log)) == 0
    return log.read_text().splitlines()


def test_a_save_has_at_least_16_kill_points_covering_write_rename_and_remove(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    t, base = trained
    ops = ops_of_one_save(t, tmp_path, base)
    kinds = {line.split()[1] for line in ops}
    assert len(ops) >= 16 and {"write", "rename", "unlink", "rmdir", "mkdir"} <= kinds


def test_a_kill_at_any_operation_of_a_save_leaves_a_complete_checkpoint(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    t, base = trained
    n_ops = len(ops_of_one_save(t, tmp_path, base))
    for n in range(1, n_ops + 1):
        d = tmp_path / f"kill{n}"
        shutil.copytree(base, d)
        assert in_child(save_as(t, d, 2), ESDRL_FAULT_KILL_AT=str(n)) == -signal.SIGKILL
        assert saved_epoch(d) in (1, 2), n  # the old checkpoint, or the new one in full
        assert in_child(save_as(t, d, 3)) == 0  # the next save works and cleans up
        assert saved_epoch(d) == 3 and leftovers(d) == [], (n, leftovers(d))
        assert load_policy(d).meta["epochs"] == 3


def two_kills(t: Trainer, base: pathlib.Path, tmp_path: pathlib.Path, stride: int) -> int:
    """Kill at operation i of one save, then at operation j of the next, for every i and
    every ``stride``-th j; return the number of pairs tried."""
    n_ops = len(ops_of_one_save(t, tmp_path, base))
    pairs = 0
    for i in range(1, n_ops + 1):
        first = tmp_path / f"first{i}"
        shutil.copytree(base, first)
        assert in_child(save_as(t, first, 2), ESDRL_FAULT_KILL_AT=str(i)) == -signal.SIGKILL
        for j in range(1 + i % stride, n_ops + 1, stride):
            d = tmp_path / f"pair{i}-{j}"
            shutil.copytree(first, d)
            status = in_child(save_as(t, d, 3), ESDRL_FAULT_KILL_AT=str(j))
            assert status in (0, -signal.SIGKILL)  # a short save may end before op j
            assert saved_epoch(d) in (1, 2, 3), (i, j)
            shutil.rmtree(d)
            pairs += 1
    return pairs


def test_two_kills_in_a_row_never_leave_a_run_that_cannot_resume(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    """Each first kill point, with a quarter of the second kill points (staggered so every
    j is paired with some i); the full grid is the slow test below."""
    assert two_kills(*trained, tmp_path, stride=4) >= 60


@pytest.mark.slow
def test_two_kills_in_a_row_at_every_pair_of_points(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    assert two_kills(*trained, tmp_path, stride=1) >= 250


def test_the_issues_double_kill_resumes_bit_exact(tmp_path: pathlib.Path) -> None:
    """The issue's case: killed while a checkpoint is renamed into place, then again while a
    replay file is removed; the third sitting finishes with the weights of a straight run."""
    cfg = tiny(n_epochs=3)
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    run = tmp_path / "killed"
    train(tiny(n_epochs=1), run, progress=False)

    def resume() -> None:
        train(cfg, run, resume=True, progress=False)

    assert in_child(resume, ESDRL_FAULT_KILL_AT="rename:checkpoint-") == -signal.SIGKILL
    assert in_child(resume, ESDRL_FAULT_KILL_AT="unlink:replay.safetensors:2") == -signal.SIGKILL
    result = train(cfg, run, resume=True, progress=False)
    assert result.finished and [m["epoch"] for m in result.metrics] == [1, 2, 3]
    for k, v in straight.agent.actor.state_dict().items():
        torch.testing.assert_close(load_policy(run).actor.state_dict()[k], v, rtol=0, atol=0)

    def rows(d: pathlib.Path) -> list[dict[str, str]]:
        with open(d / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]

    assert rows(run) == rows(tmp_path / "straight") and leftovers(run) == []
