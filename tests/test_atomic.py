"""esdrl.storage.atomic: every file is written whole and read back, or the old one stays.

A full disk is simulated where the real one needs a mount: ``os.fsync`` raising ENOSPC, the
``ESDRL_FAULT_ENOSPC_AT`` fault point, or an encoder that leaves a broken file and reports
success (what ffmpeg did on a full tmpfs). Each writer exits 1 with one line naming the file.
The kills at every operation of a checkpoint save are tests/test_checkpoint.py's.
"""

from __future__ import annotations

import errno
import os
import pathlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from _helpers import cli, one_line

from esdrl.cli import main
from esdrl.storage import atomic, failpoints
from esdrl.storage.outdir import claim_output_dir, release_output_dir


def no_space(*_: Any) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


W, H = 64, 48


def _fake_frames(variant: Any, controllers: Any, *, summary: dict[str, Any],
                 **_: Any) -> Iterator[np.ndarray]:
    for c in controllers:
        summary[c] = {"final_d2": 0.0, "off_table": False, "first_es_step": None, "steps": 8}
    rng = np.random.default_rng(0)
    return iter([rng.integers(0, 255, (H, W, 3), dtype=np.uint8) for _ in range(8)])


@pytest.fixture
def fake_render(monkeypatch: pytest.MonkeyPatch) -> None:
    """rollout without MuJoCo: 8 random frames (the writer is what is tested)."""
    from esdrl.experiments import rollout as ro

    monkeypatch.setattr(ro, "rollout_frames", _fake_frames)


# -- a file is written whole and checked, or the old one stays ------------------------------
def test_an_mp4_left_broken_by_a_full_disk_exits_1_naming_it_and_keeps_the_old_video(
    tmp_path: pathlib.Path, fake_render: None, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    pytest.importorskip("imageio_ffmpeg")
    from esdrl.experiments import rollout as ro

    video = tmp_path / "v.mp4"
    args = ["rollout", "E1", "--controller", "rl", "--steps", "8", "--width", str(W),
            "--height", str(H), "--video", str(video)]
    assert main(args) == 0
    good = video.read_bytes()
    atomic.check_video(video, frames=8)
    real = ro._write_mp4

    def full_disk(frames: Any, path: pathlib.Path, fps: float) -> int:
        n = real(frames, path, fps)  # ffmpeg on a full disk: a cut file, and no error
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
        return n

    monkeypatch.setattr(ro, "_write_mp4", full_disk)
    code, err = cli(*args, "--force", capsys=capsys)
    line = one_line(err)
    assert code == 1 and "v.mp4" in line and "unchanged" in line, line
    assert video.read_bytes() == good and sorted(p.name for p in tmp_path.iterdir()) == ["v.mp4"]


def test_a_full_disk_during_a_gif_is_one_line_naming_it_exit_1(
    tmp_path: pathlib.Path, fake_render: None, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    gif = tmp_path / "v.gif"
    gif.write_bytes(b"old")
    monkeypatch.setattr(atomic.os, "fsync", no_space)
    code, err = cli("rollout", "E1", "--controller", "rl", "--video", str(gif), "--force",
                    capsys=capsys)
    line = one_line(err)
    assert code == 1 and "v.gif" in line and "No space left" in line, line
    assert gif.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["v.gif"]


def test_a_full_disk_during_the_atlas_records_names_the_file_and_keeps_both_old_files(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    from esdrl.experiments.atlas.run import _write_records

    d = claim_output_dir(tmp_path / "a", "atlas")
    try:
        _write_records(d, [{"family": "f", "rung": "r", "controller": "rl"}])
        before = {n: (d / n).read_bytes() for n in ("atlas.json", "atlas.csv")}
        monkeypatch.setattr(atomic.os, "fsync", no_space)
        with pytest.raises(atomic.WriteError, match=r"atlas\.json: could not write \(No space"):
            _write_records(d, [{"family": "g", "rung": "r", "controller": "rl"}])
    finally:
        release_output_dir(d)
    assert {n: (d / n).read_bytes() for n in before} == before
    assert not [p.name for p in d.iterdir() if ".tmp" in p.name]


def test_a_written_file_that_does_not_read_back_is_refused(tmp_path: pathlib.Path) -> None:
    png = tmp_path / "f.png"
    with pytest.raises(atomic.WriteError, match=r"f\.png: written but not readable back"):
        atomic.write_file(png, b"\x89PNG\r\n\x1a\n broken")
    assert not png.exists() and list(tmp_path.iterdir()) == []


def test_a_full_disk_in_train_exits_1_naming_the_file(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv("ESDRL_FAULT_ENOSPC_AT", "write:policy.json")
    failpoints.reset_fault_counter()
    args = ["train", "push", "--preset", "fast", "--out", str(tmp_path / "t"), "--no-progress",
            "--epochs", "1"]
    for kv in ("episodes_per_epoch=2", "updates_per_cycle=3", "batch_size=32",
               "buffer_episodes=50", "eval_episodes=1", "hidden=32,32"):
        args += ["--set", kv]
    code, err = cli(*args, capsys=capsys)
    line = one_line(err)
    assert code == 1 and "policy.json" in line and "No space left" in line, line
