"""Checkpoints and policies on disk (esdrl.rl.checkpoint): a kill or a full disk at any
operation of a save leaves a complete checkpoint, and stored files that do not match their
checksums, or hold non-finite statistics or a counter of the wrong type, are refused naming
the file.

Faults are injected for real: a forked child process runs a checkpoint save and SIGKILLs
itself at the N-th filesystem operation (write, rename, unlink, rmdir, mkdir; the hook is
``esdrl.storage.atomic.fault_point``), or gets ENOSPC there, or runs under an
``RLIMIT_FSIZE`` so the kernel refuses the write. The parent then checks what is on disk
with the same code ``--resume`` uses, and, end to end, that the resumed run is bit-exact.
"""

from __future__ import annotations

import csv
import json
import math
import os
import pathlib
import re
import resource
import shutil
import signal
import warnings
from collections.abc import Callable

import pytest
import torch
from _helpers import SHIPPED, cli, leftovers, one_line, saved_epoch, tiny

import esdrl  # noqa: F401
import esdrl.rl.checkpoint as ckpt
from esdrl.rl import CheckpointError, Trainer, load_policy, train
from esdrl.storage.failpoints import reset_fault_counter


def test_checkpoint_swap_leaves_a_complete_checkpoint(tmp_path: pathlib.Path) -> None:
    train(tiny(n_epochs=1), tmp_path, progress=False)
    names = {p.name for p in tmp_path.iterdir()}
    assert {"policy.safetensors", "policy.json", "metrics.csv", "curve.png"} <= names
    assert not any(n.endswith((".tmp", ".old", ".del")) or ".tmp" in n for n in names)
    generations = sorted(n for n in names if n.startswith("checkpoint"))
    assert len(generations) == 1 and re.fullmatch(r"checkpoint-\d{6}", generations[0])
    state = json.loads((tmp_path / generations[0] / "state.json").read_text())
    assert state["config"]["seed"] == 0 and "versions" in state
    assert set(state["files"]) == {"model.safetensors", "replay.safetensors"}


# -- running a save in a child process that dies at a chosen operation ----------------------
def in_child(fn: Callable[[], None], **env: str) -> int:
    """Run ``fn`` in a forked child with the fault variables ``env``; return how it ended:
    ``-signal`` if killed by a signal, else its exit code (0 ok, 3 CheckpointError,
    4 OSError, 1 anything else)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - runs in the child
        code = 1
        try:
            os.environ.update(env)
            reset_fault_counter()
            warnings.simplefilter("ignore")
            fn()
            code = 0
        except CheckpointError:
            code = 3
        except OSError:
            code = 4
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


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


# -- full disk: nothing lost, one line ------------------------------------------------------
def test_a_full_disk_at_any_operation_of_a_save_loses_nothing(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    t, base = trained
    n_ops = len(ops_of_one_save(t, tmp_path, base))
    for n in range(1, n_ops + 1):
        d = tmp_path / f"enospc{n}"
        shutil.copytree(base, d)
        status = in_child(save_as(t, d, 2), ESDRL_FAULT_ENOSPC_AT=str(n))
        assert status in (3, 4), n  # CheckpointError, or OSError from a removal
        assert saved_epoch(d) in (1, 2)
        assert load_policy(d).meta["epochs"] in (1, 2)


def test_a_write_the_kernel_refuses_gives_one_line_naming_the_file(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path
) -> None:
    """RLIMIT_FSIZE makes the kernel refuse the write (EFBIG), as a full disk does: in the
    policy export (small limit) and in the checkpoint's replay file (larger limit)."""
    t, base = trained
    replay = next(base.glob("checkpoint-*")) / "replay.safetensors"
    for limit in (1000, replay.stat().st_size - 1):
        d = tmp_path / f"fsize{limit}"
        shutil.copytree(base, d)
        msg = tmp_path / f"msg{limit}"

        def save(limit: int = limit, d: pathlib.Path = d, msg: pathlib.Path = msg) -> None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of a signal
            soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
            try:
                save_as(t, d, 2)()
            except OSError as err:  # esdrl.storage.atomic.WriteError
                resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
                msg.write_text(str(err))
                raise

        assert in_child(save) == 4
        text = msg.read_text()
        assert "\n" not in text and "could not write" in text and str(d) in text
        assert saved_epoch(d) == 1 and load_policy(d).meta["epochs"] in (1, 2)
        assert leftovers(d) == []


# -- checksums and damaged stored files -----------------------------------------------------
def flip_last_byte(path: pathlib.Path) -> None:
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01  # inside the last tensor: the file still parses
    path.write_bytes(bytes(data))


def test_shipped_policies_carry_the_checksum_of_their_weights() -> None:
    for task in ("fetch-push", "fetch-pick-and-place"):
        meta = json.loads((SHIPPED / task / "policy.json").read_text())
        assert meta["weights_sha256"] == ckpt.sha256_file(SHIPPED / task / "policy.safetensors")
        assert load_policy(SHIPPED / task).meta["task"] == meta["task"]


def test_bit_flipped_weights_are_refused_naming_the_file(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, base = trained
    d = tmp_path / "p"
    shutil.copytree(base, d)
    flip_last_byte(d / "policy.safetensors")
    with pytest.raises(CheckpointError, match=r"policy\.safetensors: sha256 .* does not match"):
        load_policy(d)
    code, err = cli("eval", str(d), "--episodes", "1", capsys=capsys)
    assert code == 2 and "policy.safetensors" in one_line(err)
    shutil.copy(base / "policy.safetensors", d / "policy.safetensors")  # as esdrl wrote it
    (model,) = d.glob("checkpoint-*/model.safetensors")
    flip_last_byte(model)
    with pytest.raises(CheckpointError, match=r"no complete checkpoint.*model\.safetensors"), \
            pytest.warns(UserWarning, match="skipping checkpoint"):
        train(tiny(n_epochs=2), d, resume=True, progress=False)


@pytest.mark.parametrize("where", ["checkpoint", "policy"])
def test_nan_normaliser_statistics_are_refused_on_load(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path, where: str
) -> None:
    _, base = trained
    d = tmp_path / "p"
    shutil.copytree(base, d)
    path = next(d.glob("checkpoint-*/state.json")) if where == "checkpoint" else d / "policy.json"
    state = json.loads(path.read_text())
    state["o_norm"]["sum"][3] = math.nan
    path.write_text(json.dumps(state))
    with pytest.raises(CheckpointError, match=rf"{path.name}.*normaliser sum is not finite.*\[3\]"):
        if where == "checkpoint":
            train(tiny(n_epochs=2), d, resume=True, progress=False)
        else:
            load_policy(d)


def test_a_checkpoint_counter_of_the_wrong_type_is_one_line_naming_it(
    trained: tuple[Trainer, pathlib.Path], tmp_path: pathlib.Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, base = trained
    d = tmp_path / "p"
    shutil.copytree(base, d)
    path = next(d.glob("checkpoint-*/state.json"))
    state = json.loads(path.read_text())
    state["counters"]["epoch"] = "two"
    path.write_text(json.dumps(state))
    cfg = tiny(n_epochs=1)
    args = ["train", "push", "--out", str(d), "--resume", "--no-progress", "--epochs", "1"]
    for k in ("episodes_per_epoch", "updates_per_cycle", "batch_size", "buffer_episodes",
              "eval_episodes"):
        args += ["--set", f"{k}={getattr(cfg, k)}"]
    args += ["--set", "hidden=32,32"]
    code, err = cli(*args, capsys=capsys)
    assert code == 2 and "counters.epoch='two'" in one_line(err) and "state.json" in err
