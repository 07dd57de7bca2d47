"""esdrl.storage.outdir: esdrl writes only into folders its marker says are its own.

A folder esdrl did not write (a user's files, a copy of a shipped one, one with a copied
marker) is refused before any work, a marked folder is resumed by its own kind only, one
run at a time holds a folder, the committed output folders can be rerun in place, and
paths in outputs are relative to the output or name the package.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import time

import pytest
from _helpers import ROOT, SHIPPED, cli, one_line

from esdrl.experiments.store import EPISODES_FILE
from esdrl.storage import atomic
from esdrl.storage.outdir import (
    LOCK,
    MARKER,
    OutputDirError,
    claim_output_dir,
    output_kind,
    portable_path,
    release_output_dir,
)


# -- folders esdrl did not write ------------------------------------------------------------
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


def test_an_out_that_is_a_symlink_loop_is_one_line(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--out loop`` with loop -> other -> loop ended in RuntimeError: Symlink loop."""
    (tmp_path / "loop").symlink_to("other")
    (tmp_path / "other").symlink_to("loop")
    monkeypatch.chdir(tmp_path)
    for cmd in (["train", "push", "--epochs", "1"], ["reproduce", "--quick"], ["scenarios"],
                ["atlas", "--quick"]):
        code, err = cli(*cmd, "--out", "loop", capsys=capsys)
        line = one_line(err)
        assert code == 2 and "--out 'loop': cannot be resolved to a folder" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["loop", "other"]


def test_reproduce_refuses_a_folder_with_the_users_report(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "report.md").write_text("my notes")
    code, err = cli("reproduce", "--quick", "--out", str(tmp_path), capsys=capsys)
    assert code == 2 and str(tmp_path) in one_line(err) and "report.md" in err
    assert (tmp_path / "report.md").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def test_a_copy_of_the_shipped_ladder_is_not_ladder_output(tmp_path: pathlib.Path) -> None:
    copy = tmp_path / "ladder"
    shutil.copytree(SHIPPED / "ladder", copy)
    before = {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    for d in (copy, SHIPPED / "ladder", SHIPPED / "ladder" / "pick-and-place-30"):
        with pytest.raises(OutputDirError):
            claim_output_dir(d, "ladder")
    assert {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()} == before
    assert not (SHIPPED / "ladder" / MARKER).exists()


def test_a_users_report_beside_an_episode_store_is_not_sweep_output(
    tmp_path: pathlib.Path,
) -> None:
    (tmp_path / "report.md").write_text("my notes")
    (tmp_path / EPISODES_FILE).write_text("")
    for kind in ("sweep", "reproduce", "atlas"):
        with pytest.raises(OutputDirError, match="no esdrl marker"):
            claim_output_dir(tmp_path, kind)
    assert sorted(p.name for p in tmp_path.iterdir()) == [EPISODES_FILE, "report.md"]


def test_a_copied_marker_does_not_make_the_users_files_esdrls(tmp_path: pathlib.Path) -> None:
    ours = claim_output_dir(tmp_path / "ours", "atlas")
    atomic.write_file(ours / "atlas.md", "# esdrl's atlas\n")
    release_output_dir(ours)
    user = tmp_path / "user"
    user.mkdir()
    (user / "atlas.md").write_text("# my own atlas\n")
    shutil.copy(ours / MARKER, user / MARKER)
    with pytest.raises(OutputDirError, match=r"holds atlas\.md, which esdrl did not write"):
        claim_output_dir(user, "atlas")
    with pytest.raises(OutputDirError, match=r"atlas\.md: esdrl did not write this file"):
        atomic.write_file(user / "atlas.md", "# overwritten\n")
    assert (user / "atlas.md").read_text() == "# my own atlas\n"
    assert claim_output_dir(ours, "atlas") == ours  # esdrl's own folder resumes
    atomic.write_file(ours / "atlas.md", "# esdrl's atlas, again\n")
    release_output_dir(ours)


def test_a_ladder_of_a_missing_run_leaves_no_marked_folder(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    code, err = cli("ladder", str(tmp_path / "nonexistent"), "--out", str(tmp_path / "o"),
                    capsys=capsys)
    assert code == 2 and "nonexistent" in one_line(err)
    assert not (tmp_path / "o").exists()


# -- marked folders, one run at a time ------------------------------------------------------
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


def test_a_second_run_on_a_folder_is_refused_in_one_line_naming_the_holder(
    tmp_path: pathlib.Path,
) -> None:
    d = tmp_path / "run"
    ready_r, ready_w = os.pipe()
    done_r, done_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the other run
        try:
            claim_output_dir(d, "atlas")
            os.write(ready_w, b"1")
            os.read(done_r, 1)
        finally:
            os._exit(0)
    try:
        assert os.read(ready_r, 1) == b"1"
        with pytest.raises(OutputDirError, match=rf"another esdrl run \(pid {pid}\) is writing"):
            claim_output_dir(d, "atlas")
    finally:
        os.write(done_w, b"1")
        os.waitpid(pid, 0)
    assert claim_output_dir(d, "atlas") == d  # free once that run ended
    release_output_dir(d)


def test_a_refused_command_leaves_nothing_behind(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Refused after the claim of its --out (nothing to resume; an atlas family that does
    not exist): no marker, no lock, no folder the claim made (``new/run`` and ``new``), and
    an empty folder of the user's stays empty."""
    empty = tmp_path / "empty"
    empty.mkdir()
    for out in (tmp_path / "new" / "run", empty):
        code, err = cli("train", "push", "--resume", "--out", str(out), capsys=capsys)
        assert code == 2 and "no complete checkpoint" in one_line(err)
        code, err = cli("atlas", "--quick", "--families", "no-such-family", "--out", str(out),
                        capsys=capsys)
        assert code == 2 and "no-such-family" in one_line(err)
    assert [p.name for p in tmp_path.rglob("*")] == ["empty"]


def test_the_lock_file_lives_while_a_run_holds_the_folder(tmp_path: pathlib.Path) -> None:
    """Released, the folder holds its outputs and marker only. A run that waited for the
    folder holds it after its holder removed the lock file: a third run is refused."""
    d = claim_output_dir(tmp_path / "run", "atlas")
    assert (d / LOCK).read_text() == f"{os.getpid()}\n"
    atomic.write_file(d / "atlas.md", "# atlas\n")
    waiter = subprocess.Popen(
        [sys.executable, "-c", "import sys; from esdrl.storage.outdir import "
         "claim_output_dir as c; print('waiting', flush=True); c(sys.argv[1], 'atlas', "
         "wait=True); print('held', flush=True); sys.stdin.read()", str(d)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert waiter.stdout is not None and waiter.stdout.readline() == "waiting\n"
        time.sleep(1.0)  # the waiter is in flock(), on the file this process holds
        release_output_dir(d)
        assert waiter.stdout.readline() == "held\n"
        with pytest.raises(OutputDirError,
                           match=rf"another esdrl run \(pid {waiter.pid}\) is writing"):
            claim_output_dir(d, "atlas")
    finally:
        waiter.communicate("", timeout=60)
    assert sorted(p.name for p in d.iterdir()) == [MARKER, "atlas.md"]


def _read_only(folder: pathlib.Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``esdrl ARGS`` with ``folder`` mounted read-only (a bind mount in a mount namespace
    of its own, ``unshare -rm``: nothing changes outside the command)."""
    return subprocess.run(
        ["unshare", "-rm", "sh", "-c", 'mount --bind -o ro "$0" "$0" && exec "$@"', str(folder),
         sys.executable, "-m", "esdrl.cli", *args],
        capture_output=True, text=True, timeout=600)


def _can_mount() -> bool:
    return shutil.which("unshare") is not None and subprocess.run(
        ["unshare", "-rm", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_mount(), reason="needs unshare -rm (user namespaces)")
def test_a_finished_folder_on_read_only_media_is_read_and_a_rerun_refused_in_one_line(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    atlas = ["atlas", "--quick", "--families", "push-mass", "--controllers", "rl", "--rungs",
             "push-top", "--seeds", "1", "--max-horizon", "5", "--jobs", "1", "--no-progress"]
    d = tmp_path / "finished"
    code, _ = cli(*atlas, "--out", str(d), capsys=capsys)
    assert code == 0
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    plan = _read_only(d, *atlas, "--plan", "--out", str(d))
    assert plan.returncode == 0 and "(4 already done)" in plan.stdout, plan.stderr
    migrate = _read_only(d, "migrate", str(d))
    assert migrate.returncode == 0 and "nothing to do" in migrate.stdout, migrate.stderr
    rerun = _read_only(d, *atlas, "--out", str(d))
    line = one_line(rerun.stderr)
    assert rerun.returncode == 2 and line == (
        f"esdrl atlas: error: --out {str(d)!r}: esdrl cannot write into this folder "
        "(Read-only file system); name a folder you can write"), rerun.stderr
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before


# -- the committed output folders -----------------------------------------------------------
def test_the_committed_results_folder_is_marked_as_reproduce_output() -> None:
    assert output_kind(ROOT / "docs" / "results") == "reproduce"
    assert (ROOT / "docs" / "results" / MARKER).is_file()


def _marked_folders() -> list[str]:
    return sorted(str(p.parent.relative_to(ROOT)) for top in ("docs", "sweeps")
                  for p in (ROOT / top).rglob(".esdrl-output.json"))


def test_there_are_marked_result_folders() -> None:
    assert {"docs/atlas", "docs/atlas-dr", "docs/atlas-quick", "docs/results"} <= set(
        _marked_folders())


@pytest.mark.parametrize("folder", _marked_folders())
def test_a_committed_output_folder_can_be_rerun_in_place(folder: str) -> None:
    """Its marker (current format) lists every file at a name its kind writes with the
    digest the file has, so ``esdrl atlas --out docs/atlas --reuse docs/atlas/atlas.csv``
    (or ``reproduce --out docs/results``) resumes the folder instead of refusing it as
    another's. Files re-rendered elsewhere and copied in without their marker, or edited by
    hand, fail here (``esdrl migrate`` after removing the marker re-lists a folder that is
    esdrl's)."""
    from esdrl.storage.outdir import _foreign, read_marker

    d = ROOT / folder
    marker = read_marker(d)
    assert marker is not None and marker.get("format") == "esdrl-output/2", marker
    assert _foreign(d, marker["files"], marker["kind"]) == []


# -- paths in outputs -----------------------------------------------------------------------
def test_shipped_files_are_named_by_package_and_others_relative_to_the_output() -> None:
    from esdrl.rl.pretrained import pretrained_dir

    out = pathlib.Path("/data/run1")
    assert portable_path(pretrained_dir("pick-and-place"), out) == (
        "esdrl:policies/fetch-pick-and-place")
    assert portable_path("/data/run1/policies/push-ab", out) == "policies/push-ab"
    assert portable_path("/data/mine/pol", out) == "../mine/pol"
