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
import uuid
import warnings
from collections.abc import Callable, Iterator

import numpy as np
import pytest
import torch

import esdrl.rl.checkpoint as ckpt
from esdrl.rl import CheckpointError, Trainer, load_policy, preset, train
from esdrl.rl.checkpoint import checkpoint_candidates, latest_checkpoint_dir
from esdrl.storage.outdir import MARKER, OutputDirError, claim_output_dir, output_kind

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
    ``-signal`` if killed by a signal, else its exit code (0 ok, 3 CheckpointError,
    4 OSError, 1 anything else)."""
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
        except OSError:
            code = 4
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


# -- full disk: nothing lost, one line ---------------------------------------------------------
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


def test_a_full_disk_in_any_command_is_one_line_not_a_traceback(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    import esdrl.envs.maps as maps

    def full(name: str, path: object, **kw: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(maps, "plot_scenario_map", full)
    code, err = cli("scenarios", "--out", str(tmp_path / "maps"), capsys=capsys)
    assert code == 1 and "No space left on device" in one_line(err) and "maps" in err


# -- SIGINT ----------------------------------------------------------------------------------
@pytest.fixture
def default_sigint() -> Iterator[None]:
    """Python's own SIGINT handler for the test, whatever the shell gave pytest (a job
    started in the background of a non-interactive shell inherits SIGINT ignored)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.mark.usefixtures("default_sigint")
def test_ctrl_c_stops_training_at_a_checkpoint_and_resume_is_bit_exact(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cfg = tiny(n_epochs=4)  # one cycle an epoch
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    cycle, calls = Trainer.cycle, []

    def cycle_then_ctrl_c(self: Trainer) -> None:
        cycle(self)
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(signal.SIGINT)  # delivered to the trainer's handler

    monkeypatch.setattr(Trainer, "cycle", cycle_then_ctrl_c)
    first = train(cfg, tmp_path / "run", progress=False)
    assert first.interrupted and not first.finished and len(calls) == 2
    assert first.epochs == 2 and saved_epoch(tmp_path / "run") == 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
    monkeypatch.undo()
    result = train(cfg, tmp_path / "run", resume=True, progress=False)
    assert result.finished and not result.interrupted
    for k, v in straight.agent.actor.state_dict().items():
        torch.testing.assert_close(load_policy(tmp_path / "run").actor.state_dict()[k], v,
                                   rtol=0, atol=0)


def _wait_for(cond: Callable[[], bool], proc: subprocess.Popen[str], timeout: float) -> None:
    import time

    end = time.monotonic() + timeout
    while not cond():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "timed out"
        time.sleep(0.2)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_in_the_cli_gives_one_line_and_keeps_the_work(
    tmp_path: pathlib.Path, sig: signal.Signals
) -> None:
    """Ctrl-C, and a plain ``kill`` (SIGTERM takes the same path), stop training at a
    checkpoint with one line on stderr.

    Ctrl-C goes to the whole process group, as from a terminal, while a collector runs:
    the learner and the collector (and multiprocessing's tracker) all exit. The plain
    ``kill`` reaches the learner alone, which trains in its own process here."""
    from test_collector import marked, wait_until  # tests/ is on sys.path

    run, marker = tmp_path / "run", uuid.uuid4().hex
    sets = ["episodes_per_epoch=2", "updates_per_cycle=2", "batch_size=16",
            "buffer_episodes=20", "eval_episodes=1", "hidden=32,32",
            f"collectors={1 if sig == signal.SIGINT else 0}"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "esdrl.cli", "train", "push", "--out", str(run), "--epochs",
         "100000", "--no-progress", *[x for s in sets for x in ("--set", s)]],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "ESDRL_TEST_MARKER": marker}, start_new_session=True,
    )
    try:
        _wait_for(lambda: (run / "metrics.csv").is_file(), proc, 120)
        if sig == signal.SIGINT:
            assert len(marked(marker)) >= 2  # learner and collector (and mp's tracker)
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "interrupted" in err and "--resume" in err
    assert saved_epoch(run) >= 1 and leftovers(run) == []
    wait_until(lambda: not marked(marker), 30, "every process of the run to exit")


@pytest.mark.usefixtures("default_sigint")
def test_sigterm_takes_the_ctrl_c_path() -> None:
    from esdrl.cli.app import _sigterm_as_ctrl_c

    with pytest.raises(KeyboardInterrupt):  # no SIGINT handler of the command's own
        _sigterm_as_ctrl_c(signal.SIGTERM, None)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a background job's inherited SIGINT
    with pytest.raises(KeyboardInterrupt):
        _sigterm_as_ctrl_c(signal.SIGTERM, None)
    seen: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))  # training's
    _sigterm_as_ctrl_c(signal.SIGTERM, None)
    assert seen == [signal.SIGINT]


def test_the_cli_leaves_no_sigterm_handler_behind(capsys: pytest.CaptureFixture[str]) -> None:
    from esdrl.cli import main

    before = signal.getsignal(signal.SIGTERM)
    assert main(["eval", "/nonexistent/policy"]) != 0
    assert signal.getsignal(signal.SIGTERM) is before


@pytest.mark.usefixtures("default_sigint")
def test_reproduce_workers_ignore_ctrl_c_so_the_driver_alone_stops() -> None:
    """SIGINT reaches the whole process group; pool workers must not print tracebacks."""
    import multiprocessing as mp

    from esdrl.experiments.jobs import init_worker

    with mp.get_context("spawn").Pool(1, initializer=init_worker) as pool:
        assert pool.apply(signal.getsignal, (signal.SIGINT,)) == signal.SIG_IGN
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # driver unchanged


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


# -- output folders ----------------------------------------------------------------------------
def cli(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run the CLI in-process (tests/test_rl.py's ``_esdrl``); return (exit code, stderr)."""
    from test_rl import _esdrl  # tests/ is on sys.path

    code, _, err = _esdrl(capsys, *args)
    return code, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_train_refuses_a_folder_it_did_not_write_and_changes_nothing(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "metrics.csv").write_text("my,data\n")
    (mine / "policy.json").write_text("{}")
    copy_of_shipped = tmp_path / "fetch-push"
    shutil.copytree(SHIPPED / "fetch-push", copy_of_shipped)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    for d in (mine, copy_of_shipped):
        for resume in ([], ["--resume"]):
            code, err = cli("train", "push", "--out", str(d), "--epochs", "1", *resume,
                            capsys=capsys)
            assert code == 2 and str(d) in one_line(err) and "not empty" in err
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before


def test_an_out_that_is_a_file_or_empty_is_refused_before_any_work(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    train_mod = sys.modules["esdrl.rl.train"]

    def no_work(*a: object, **k: object) -> None:
        raise AssertionError("an env was built before --out was checked")

    monkeypatch.setattr(train_mod.gym, "make", no_work)
    f = tmp_path / "file.txt"
    f.write_text("keep me")
    monkeypatch.chdir(tmp_path)
    for cmd in (["train", "push", "--epochs", "1"], ["reproduce", "--quick"], ["scenarios"]):
        for out in (str(f), ""):
            code, err = cli(*cmd, "--out", out, capsys=capsys)
            line = one_line(err)
            assert code == 2 and f"--out {out!r}" in line, line
    assert f.read_text() == "keep me" and sorted(p.name for p in tmp_path.iterdir()) == [
        "file.txt"]


def test_reproduce_refuses_a_folder_with_the_users_report(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "report.md").write_text("my notes")
    code, err = cli("reproduce", "--quick", "--out", str(tmp_path), capsys=capsys)
    assert code == 2 and str(tmp_path) in one_line(err) and "report.md" in err
    assert (tmp_path / "report.md").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def test_marked_folders_are_resumed_by_their_own_kind_only(tmp_path: pathlib.Path) -> None:
    d = claim_output_dir(tmp_path / "r", "reproduce")
    (d / "report.md").write_text("written by esdrl")
    assert claim_output_dir(d, "reproduce") == d and output_kind(d) == "reproduce"
    with pytest.raises(OutputDirError, match="holds esdrl reproduce output, not train"):
        claim_output_dir(d, "train")
    with pytest.raises(OutputDirError, match="inside the esdrl package"):
        claim_output_dir(SHIPPED / "fetch-push", "train")
    (tmp_path / "empty").mkdir()
    assert output_kind(claim_output_dir(tmp_path / "empty", "atlas")) == "atlas"


def test_the_committed_results_folder_is_marked_as_reproduce_output() -> None:
    assert output_kind(ROOT / "docs" / "results") == "reproduce"
    assert (ROOT / "docs" / "results" / MARKER).is_file()


def test_a_run_from_before_the_marker_and_generations_still_resumes(
    tmp_path: pathlib.Path,
) -> None:
    """The layout of esdrl <= 0.1 (checkpoint/ + checkpoint.old/, no marker, no
    checksums), as the runs now in progress have: refused until `esdrl migrate` lists its
    files, then resumed bit-exact."""
    from esdrl.cli.migrate import migrate

    cfg = tiny(n_epochs=2)
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    run = tmp_path / "old"
    train(tiny(n_epochs=1), run, progress=False)
    (run / MARKER).unlink()
    (gen,) = run.glob("checkpoint-*")
    state = json.loads((gen / "state.json").read_text())
    state["format"] = "esdrl-checkpoint/1"
    del state["files"], state["generation"]
    (gen / "state.json").write_text(json.dumps(state))
    gen.rename(run / "checkpoint")
    shutil.copytree(run / "checkpoint", run / "checkpoint.old")
    (run / "checkpoint.old" / "replay.safetensors").unlink()  # the issue's half-removed old
    with pytest.raises(OutputDirError, match="esdrl migrate"):
        train(cfg, run, resume=True, progress=False)
    assert any("marked as esdrl train output" in line for line in migrate(run))
    result = train(cfg, run, resume=True, progress=False)
    assert result.finished and output_kind(run) == "train"
    assert next(p.name for p in checkpoint_candidates(run)).startswith("checkpoint-")
    assert not (run / "checkpoint").exists() and not (run / "checkpoint.old").exists()
    for k, v in straight.agent.actor.state_dict().items():
        torch.testing.assert_close(load_policy(run).actor.state_dict()[k], v, rtol=0, atol=0)


# -- checksums and damaged stored files ------------------------------------------------------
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


def _store_jobs(n: int) -> list:  # type: ignore[type-arg]
    from esdrl.control import ESParams
    from esdrl.experiments.episode import EnvSpec
    from esdrl.experiments.jobs import EpisodeJob

    return [EpisodeJob(experiment="F", variant="push", task="push",
                       env=EnvSpec("esdrl/FetchPush-v0", horizon=3), controller="es", seed=s,
                       params=ESParams(), reacquire_after=None, policy=None,
                       settings_version="test") for s in range(n)]


def test_a_torn_last_line_never_swallows_the_next_record(tmp_path: pathlib.Path) -> None:
    from esdrl.experiments.runner import RunOptions, execute
    from esdrl.experiments.store import EPISODES_FILE, read_jsonl

    quiet = RunOptions(progress=False)
    jobs = _store_jobs(3)
    execute(jobs[:1], tmp_path, quiet)
    store = tmp_path / EPISODES_FILE
    with store.open("a") as f:
        f.write('{"key": "F|push|es|1|torn", "final_d2": 0.')  # a write cut short
    records, new = execute(jobs[:2], tmp_path, quiet)
    assert new == 1 and [r["seed"] for r in records] == [0, 1]
    assert [r["seed"] for r in read_jsonl(store)] == [0, 1]
    assert execute(jobs[:2], tmp_path, quiet)[1] == 0  # nothing lost, nothing redone


def test_an_edited_or_damaged_record_is_refused_naming_file_and_line(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.experiments.runner import RunOptions, execute
    from esdrl.experiments.store import EPISODES_FILE, StoreError, read_jsonl

    quiet = RunOptions(progress=False)
    jobs = _store_jobs(2)
    execute(jobs, tmp_path, quiet)
    store = tmp_path / EPISODES_FILE
    good = store.read_text()
    lines = good.splitlines(keepends=True)
    rec = json.loads(lines[1])
    rec["final_d2"] = 999.0
    store.write_text(lines[0] + json.dumps(rec) + "\n")
    with pytest.raises(StoreError, match=rf"{EPISODES_FILE}:2: .*does not match its sha256"):
        list(read_jsonl(store))
    store.write_text("not json\n" + good)
    with pytest.raises(StoreError, match=rf"{EPISODES_FILE}:1: not a JSON record"):
        execute(jobs, tmp_path, quiet)
    from esdrl.cli.migrate import migrate

    legacy = [{k: v for k, v in json.loads(x).items() if k != "sha256"} for x in lines]
    store.write_text("".join(json.dumps(r) + "\n" for r in legacy))  # before checksums
    with pytest.raises(StoreError, match=rf"{EPISODES_FILE}:1: .*no sha256.*esdrl migrate"):
        execute(jobs, tmp_path, quiet)
    assert f"{EPISODES_FILE}: sha256 added to 2 of 2 records" in migrate(tmp_path)
    assert execute(jobs, tmp_path, quiet)[1] == 0 and store.read_text() == good


def test_migrate_gives_old_keys_the_version_free_form_and_the_episodes_are_reused(
    tmp_path: pathlib.Path
) -> None:
    """Records whose key hashed the settings version (as stores written before keys became
    version-free): `esdrl migrate` re-keys them (a duplicate dropped), a run then computes
    nothing, and its records are the ones it would have computed (an independent run)."""
    import hashlib

    from esdrl.cli.migrate import migrate
    from esdrl.experiments.runner import RunOptions, execute
    from esdrl.experiments.store import EPISODES_FILE, appender, read_jsonl

    quiet = RunOptions(progress=False)
    jobs = _store_jobs(2)
    fresh, _ = execute(jobs, tmp_path / "fresh", quiet)

    def old_form(rec: dict, version: str) -> dict:  # type: ignore[type-arg]
        cfg = {k: v for k, v in rec["config"].items() if k != "controller_revision"}
        cfg["es_settings_version"] = version
        blob = json.dumps(cfg, sort_keys=True, separators=(",", ":"))
        h = hashlib.sha256(blob.encode()).hexdigest()[:16]
        return {**rec, "config": cfg, "config_hash": h,
                "key": f"F|push|es|{rec['seed']}|{h}"}

    old = tmp_path / "old"
    old.mkdir()
    execute(jobs[:0], old, quiet)  # marks the folder as esdrl's
    with appender(old) as append:
        for rec in (old_form(fresh[0], "6"), old_form(fresh[1], "6"), old_form(fresh[1], "5")):
            append(rec)
    assert not {j.key() for j in jobs} & {r["key"] for r in read_jsonl(old / EPISODES_FILE)}
    lines = migrate(old)
    assert f"{EPISODES_FILE}: 3 of 3 records given version-free keys (1 duplicates dropped)" \
        in lines
    records, new = execute(jobs, old, quiet)
    assert new == 0
    assert [r["key"] for r in read_jsonl(old / EPISODES_FILE)] == [j.key() for j in jobs]
    strip = ("wall_s", "sha256")
    assert [{k: v for k, v in r.items() if k not in strip} for r in records] == [
        {k: v for k, v in r.items() if k not in strip} for r in fresh]
    assert migrate(old) == [f"{old}: nothing to do (its marker lists its files; every "
                            "checksum is in place)"]


# -- every CLI value: one line naming the parameter and the value ------------------------------
@pytest.mark.parametrize(("args", "expected"), [
    (["train", "push", "--set", "seed=5"], "--set 'seed=5': seed is not set with --set; use "
     "--seed"),
    (["train", "push", "--set", "task=pick-and-place"], "--set 'task=pick-and-place'"),
    (["train", "push", "--set", "preset=paper"], "use --preset"),
    (["train", "push", "--max-minutes", "nan"], "max_minutes=nan"),
    (["train", "push", "--max-minutes", "-1"], "max_minutes=-1.0"),
    (["train", "push", "--seed", str(2**70)], f"seed={2**70}"),
    (["train", "push", "--seed", "-3"], "seed=-3"),
    (["train", "push", "--epochs", "0"], "n_epochs=0"),
    (["train", "push", "--snapshot-every", "0"], "snapshot_every must be a positive integer"),
    (["eval", "SHIPPED", "--seed", "-1"], "--seed -1"),
    (["eval", "SHIPPED", "--episodes", "0"], "episodes=0"),
    (["reproduce", "--experiments", ","], "--experiments ','"),
    (["reproduce", "--experiments", "E9"], "['E9'] unknown"),
    (["reproduce", "--jobs", "0"], "jobs must be >= 1"),
])
def test_bad_cli_values_are_one_line_naming_parameter_and_value(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], args: list[str], expected: str,
) -> None:
    args = [str(SHIPPED / "fetch-push") if a == "SHIPPED" else a for a in args]
    if args[0] in ("train", "reproduce"):
        args += ["--out", str(tmp_path / "out")]
    code, err = cli(*args, capsys=capsys)
    assert code == 2 and expected in one_line(err)
    assert not (tmp_path / "out").exists() or args[0] == "train"


# -- controllers and BoundedES ------------------------------------------------------------------
@pytest.fixture(scope="module")
def push_policy():  # type: ignore[no-untyped-def]
    return load_policy(SHIPPED / "fetch-push")


def _fetch_obs() -> dict[str, np.ndarray]:
    import gymnasium as gym

    obs, _ = gym.make("esdrl/FetchPush-v0").reset(seed=0)
    return obs  # type: ignore[no-any-return]


@pytest.mark.parametrize("name", ["rl", "es-drl", "es-drl-reacquire"])
def test_controllers_name_a_nan_observation_a_missing_goal_or_contact(
    push_policy, name: str  # type: ignore[no-untyped-def]
) -> None:
    from esdrl.control import ESParams, make_controller

    obs = _fetch_obs()
    info = {"contact": False, "grasp": False, "d1": 0.1, "d2": 0.1}
    ctrl = make_controller(name, task="push", policy=push_policy, params=ESParams())
    ctrl.reset(obs, info)
    assert np.all(np.isfinite(ctrl.act(obs, info)))
    bad = {**obs, "observation": obs["observation"].copy()}
    bad["observation"][4] = np.nan
    with pytest.raises(ValueError, match=r"obs\['observation'\] is not finite at entries \[4\]"):
        ctrl.act(bad, info)
    bad = {**obs, "desired_goal": obs["desired_goal"] * np.inf}
    with pytest.raises(ValueError, match=r"obs\['desired_goal'\] is not finite"):
        ctrl.act(bad, info)
    with pytest.raises(ValueError, match="obs has no 'desired_goal'"):
        ctrl.act({k: v for k, v in obs.items() if k != "desired_goal"}, info)
    if name != "rl":
        with pytest.raises(ValueError, match="info has no 'contact'"):
            ctrl.act(obs, {"d1": 0.1, "d2": 0.1})


def test_es_controllers_name_a_missing_or_nan_cost() -> None:
    from esdrl.control import ESParams, make_controller

    obs = _fetch_obs()
    es = make_controller("es", task="push", policy=None, params=ESParams())
    es.reset(obs, {})
    with pytest.raises(ValueError, match="info has no 'd1'"):
        es.act(obs, {"d2": 0.1})
    with pytest.raises(ValueError, match=r"info\['d2'\] must be finite, got nan"):
        es.act(obs, {"d1": 0.1, "d2": math.nan})


def test_a_policy_of_the_other_task_is_refused(push_policy) -> None:  # type: ignore[no-untyped-def]
    from esdrl.control import ESParams, make_controller

    pnp = load_policy(SHIPPED / "fetch-pick-and-place")
    for name in ("rl", "es-drl"):
        with pytest.raises(ValueError, match="trained on task 'pick-and-place', not on task='pu"):
            make_controller(name, task="push", policy=pnp, params=ESParams())
    plain = lambda obs: push_policy(obs)  # noqa: E731 - a callable without meta
    assert make_controller("rl", task="pick-and-place", policy=plain, params=ESParams())


@pytest.mark.parametrize("cost", [None, np.array([0.1, 0.2]), 1j, "0.5", [0.1]])
def test_bounded_es_step_names_cost(cost: object) -> None:
    from esdrl.es import BoundedES

    es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.5], dt=0.1)
    es.reset([0.0, 0.0])
    with pytest.raises(ValueError, match=r"^cost must be a real number"):
        es.step(cost)  # type: ignore[arg-type]
    np.testing.assert_array_equal(es.x, [0.0, 0.0])  # untouched


def test_bounded_es_construction_names_the_bad_value() -> None:
    from esdrl.es import BoundedES

    with pytest.raises(ValueError, match=r"oscillation_size=1e\+308"):
        BoundedES.reference(3, k=1.0, oscillation_size=1e308)
    for k in ("1", True, 1j):
        with pytest.raises(ValueError, match=r"^k must be a real number"):
            BoundedES(alpha=0.5, k=k, omegas=[1.0], dt=0.1)  # type: ignore[arg-type]
    assert BoundedES(alpha=0.5, k=np.float32(2.0), omegas=[1.0], dt=0.1).k == 2.0
