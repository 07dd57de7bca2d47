"""Issue 23, "no silent corner left": each probe of the issue, as a test.

Faults are real where that is cheap (a SIGKILL of a forked or spawned driver, a lock held by
another process) and simulated where the real one needs a mount: a full disk is
``os.fsync`` raising ENOSPC, or an encoder that leaves a broken file and reports success
(what ffmpeg did on a full tmpfs). Bad inputs go through ``esdrl.cli.main``; each must be
one line naming the option or the file.
"""

from __future__ import annotations

import errno
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import torch

from esdrl.cli import main
from esdrl.cli.migrate import migrate
from esdrl.experiments.store import EPISODES_FILE, StoreError, read_store
from esdrl.rl import CheckpointError, load_policy
from esdrl.rl.sb3 import policy_from_sb3
from esdrl.storage import atomic
from esdrl.storage.outdir import MARKER, OutputDirError, claim_output_dir, release_output_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "src" / "esdrl" / "policies"


def cli(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(list(args))
    return code, capsys.readouterr().err


def one_line(err: str) -> str:
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def no_space(*_: Any) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


# -- 1, 5: a file is written whole and checked, or the old one stays ----------------------------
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
    atomic.reset_fault_counter()
    args = ["train", "push", "--preset", "fast", "--out", str(tmp_path / "t"), "--no-progress",
            "--epochs", "1"]
    for kv in ("episodes_per_epoch=2", "updates_per_cycle=3", "batch_size=32",
               "buffer_episodes=50", "eval_episodes=1", "hidden=32,32"):
        args += ["--set", kv]
    code, err = cli(*args, capsys=capsys)
    line = one_line(err)
    assert code == 1 and "policy.json" in line and "No space left" in line, line


# -- 2: checksums cannot be opted out of --------------------------------------------------------
def test_a_record_with_its_checksum_deleted_is_refused_naming_migrate(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.experiments.store import appender

    with appender(tmp_path) as put:
        put({"key": "k1", "final_d2": 0.01})
    rec = json.loads((tmp_path / EPISODES_FILE).read_text())
    rec["final_d2"] = 123.0
    del rec["sha256"]
    (tmp_path / EPISODES_FILE).write_text(json.dumps(rec) + "\n")
    with pytest.raises(StoreError, match=r"episodes\.jsonl:1: record 'k1' has no sha256; run "
                                         r"`esdrl migrate"):
        read_store(tmp_path)


@pytest.fixture
def policy_copy(tmp_path: pathlib.Path) -> pathlib.Path:
    d = tmp_path / "pol"
    shutil.copytree(SHIPPED / "fetch-push", d)
    return d


def _edit_meta(d: pathlib.Path, **changes: Any) -> None:
    meta = json.loads((d / "policy.json").read_text())
    for k, v in changes.items():
        if v is None:
            del meta[k]
        else:
            meta[k] = v
    (d / "policy.json").write_text(json.dumps(meta))


def test_a_policy_without_its_checksum_is_refused_and_migrate_adds_it(
    policy_copy: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    d = policy_copy
    _edit_meta(d, weights_sha256=None)
    weights = d / "policy.safetensors"
    good = weights.read_bytes()
    weights.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))  # a flipped weight bit
    code, err = cli("eval", str(d), "--episodes", "1", capsys=capsys)
    assert code == 2 and "esdrl migrate" in one_line(err) and "weights_sha256" in err
    weights.write_bytes(good)
    assert migrate(d) == ["policy.json: weights_sha256 added"]
    assert load_policy(d).meta["weights_sha256"] == atomic.sha256_file(weights)


def test_migrate_refuses_folders_esdrl_did_not_write_and_the_package(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    code, err = cli("migrate", str(tmp_path), capsys=capsys)
    assert code == 2 and "not a folder esdrl wrote" in one_line(err)
    code, err = cli("migrate", str(SHIPPED / "ladder"), capsys=capsys)
    assert code == 2 and "inside the esdrl package" in one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


# -- 3, 10: folders esdrl did not write, one run per folder ---------------------------------------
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


def test_a_ladder_of_a_missing_run_leaves_no_marked_folder(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    code, err = cli("ladder", str(tmp_path / "nonexistent"), "--out", str(tmp_path / "o"),
                    capsys=capsys)
    assert code == 2 and "nonexistent" in one_line(err)
    assert not (tmp_path / "o").exists()


# -- 4, 6, 9: options checked once, at the boundary ----------------------------------------------
@pytest.mark.parametrize(("args", "expected"), [
    (["atlas", "--plan", "--families", "push-mass,push-mass"], "--families 'push-mass,push-mass'"),
    (["atlas", "--plan", "--controllers", "rl,rl,es-drl"], "--controllers 'rl,rl,es-drl'"),
    (["atlas", "--plan", "--families", ""], "--families ''"),
    (["atlas", "--plan", "--controllers", ""], "--controllers ''"),
    (["atlas", "--plan", "--rungs", ""], "--rungs ''"),
    (["sweep", "--rungs", ""], "--rungs ''"),
    (["sweep", "--rungs", "2,2"], "--rungs '2,2'"),
    (["sweep", "--kinds", "es,es"], "--kinds 'es,es'"),
    (["sweep", "--seed", str(2**32)], f"--seed {2**32}"),
    (["sweep", "--seed", str(2**64)], f"--seed {2**64}"),
    (["reproduce", "--experiments", "E1,E1"], "--experiments 'E1,E1'"),
    (["rollout", "E1", "--video", "x.gif", "--seed", "-1"], "--seed -1"),
    (["rollout", "E1", "--video", "x.gif", "--seed", str(2**32)], f"--seed {2**32}"),
    (["rollout", "E1", "--video", "x.gif", "--fps", "inf"], "--fps inf"),
    (["rollout", "E1", "--video", "x.gif", "--fps", "nan"], "--fps nan"),
    (["rollout", "E1", "--video", "x.gif", "--width", "100000"], "--width 100000"),
    (["rollout", "E1", "--video", "x.gif", "--controller", "rl,rl"], "--controller 'rl,rl'"),
    (["eval", "push", "--seed", str(2**32)], f"--seed {2**32}"),
    (["train", "push", "--out", "o", "--seed", "-1"], "--seed -1"),
    (["ladder", "r", "--out", "o", "--select-seed", "-1"], "--select-seed -1"),
    (["ladder", "r", "--out", "o", "--targets", "0.5,0.5"], "--targets '0.5,0.5'"),
])
def test_bad_options_are_refused_in_one_line_before_any_work(
    args: list[str], expected: str, tmp_path: pathlib.Path,
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    code, err = cli(*args, capsys=capsys)
    line = one_line(err)
    assert code == 2 and expected in line, line
    assert list(tmp_path.iterdir()) == []  # nothing written, nothing marked


def test_an_atlas_ladder_without_rungs_is_refused_not_replaced_by_the_shipped_policy(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str],
) -> None:
    (tmp_path / "empty").mkdir()
    code, err = cli("atlas", "--plan", "--quick", "--ladder", str(tmp_path / "empty"),
                    capsys=capsys)
    assert code == 2 and "no rung.json" in one_line(err)


@pytest.mark.parametrize(("changes", "expected"), [
    ({"hidden": [-5]}, r"hidden must be an integer in \[1, 65536\], got -5"),
    ({"obs_dim": 2_000_000_000}, r"obs_dim must be an integer in \[1, 65536\], got 2000000000"),
    ({"hidden": "256"}, "hidden must be a list"),
    ({"act_dim": 4.5}, "act_dim must be an integer"),
])
def test_policy_sizes_are_checked_before_anything_is_allocated(
    policy_copy: pathlib.Path, changes: dict[str, Any], expected: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _edit_meta(policy_copy, **changes)
    with pytest.raises(CheckpointError, match=expected):
        load_policy(policy_copy)
    code, err = cli("eval", str(policy_copy), "--episodes", "1", capsys=capsys)
    assert code == 2 and "policy.json" in one_line(err)


# -- 5, 6, 9: SB3 zips, checked before the first step ---------------------------------------------
def _td3(**override: Any) -> dict[str, Any]:
    g = torch.Generator().manual_seed(0)
    sd: dict[str, Any] = {
        "actor.mu.0.weight": torch.randn(16, 31, generator=g), "actor.mu.0.bias": torch.zeros(16),
        "actor.mu.2.weight": torch.randn(4, 16, generator=g), "actor.mu.2.bias": torch.zeros(4)}
    for k, v in override.items():
        key = "actor." + k.replace("__", ".")
        if v is None:
            del sd[key]
        else:
            sd[key] = v
    return sd


def _zip(path: pathlib.Path, sd: dict[str, Any], data: Any = None) -> pathlib.Path:
    import io

    buf = io.BytesIO()
    torch.save(sd, buf)
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("data", json.dumps({"policy_kwargs": {}} if data is None else data))
        z.writestr("policy.pth", buf.getvalue())
    return path


@pytest.mark.parametrize(("sd", "data", "expected"), [
    (_td3(), [1, 2], "'data' holds a JSON list"),
    (_td3(mu__2__bias=None), None, r"actor\.mu\.2\.bias is missing"),
    ({"actor.latent_pi.0.weight": torch.zeros(16, 31), "actor.latent_pi.0.bias": torch.zeros(16)},
     None, r"actor\.mu\.weight is missing"),
    (_td3(mu__0__weight=torch.zeros(16)), None, r"mu\.0\.weight has shape \(16,\)"),
    (_td3(mu__0__weight=torch.zeros(16, 31, dtype=torch.complex64)), None, "real floats"),
    (_td3(mu__0__weight=torch.zeros(16, 31, dtype=torch.int32)), None, "real floats"),
    (_td3(mu__2__weight=torch.full((4, 16), float("nan"))), None, "not finite"),
    (_td3(mu__2__weight=torch.zeros(4, 15)), None, "layer 1 takes 15 inputs"),
])
def test_a_malformed_sb3_zip_is_refused_on_load_naming_it(
    tmp_path: pathlib.Path, sd: dict[str, Any], data: Any, expected: str,
) -> None:
    assert policy_from_sb3(_zip(tmp_path / "ok.zip", _td3())).act_dim == 4
    with pytest.raises(ValueError, match=rf"bad\.zip.*{expected}"):
        policy_from_sb3(_zip(tmp_path / "bad.zip", sd, data))


# -- 7: workers stop with their driver --------------------------------------------------------
_DRIVER = textwrap.dedent("""
    import pathlib
    import sys
    from esdrl.control import ESParams
    from esdrl.experiments.episode import EnvSpec
    from esdrl.experiments.jobs import EpisodeJob
    from esdrl.experiments.runner import RunOptions, execute

    jobs = [EpisodeJob(experiment="K", variant="push", task="push",
                       env=EnvSpec("esdrl/FetchPush-v0", horizon=50), controller="es", seed=s,
                       params=ESParams(), reacquire_after=None, policy=None,
                       settings_version="test") for s in range(400)]
    if __name__ == "__main__":
        execute(jobs, pathlib.Path(sys.argv[1]), RunOptions(jobs=2, progress=False))
""")


def _children(pid: int) -> list[int]:
    out = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_pool_workers_end_at_once_when_their_driver_is_sigkilled(tmp_path: pathlib.Path) -> None:
    script = tmp_path / "driver.py"
    script.write_text(_DRIVER)
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    driver = subprocess.Popen([sys.executable, str(script), str(out)], env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and driver.poll() is None:  # workers at work
            store = out / EPISODES_FILE
            if store.is_file() and store.read_text().count("\n") >= 2:
                break
            time.sleep(0.2)
        workers = [p for p in _children(driver.pid) if _alive(p)]
        assert len(workers) >= 2, workers
        driver.send_signal(signal.SIGKILL)
        driver.wait()
        t0 = time.monotonic()
        while any(_alive(p) for p in workers) and time.monotonic() - t0 < 10:
            time.sleep(0.05)
        lingered = time.monotonic() - t0
        assert not any(_alive(p) for p in workers)
        assert lingered < 2.0, lingered  # at once (PR_SET_PDEATHSIG), not after an episode
    finally:
        if driver.poll() is None:
            driver.kill()


@pytest.mark.slow
def test_a_sigkilled_ray_driver_leaves_no_ray_process_and_no_session_folder(
    tmp_path: pathlib.Path,
) -> None:
    pytest.importorskip("ray")
    from esdrl.experiments.ray_backend import ray_temp_dir

    script = tmp_path / "driver.py"
    script.write_text(_DRIVER.replace("RunOptions(jobs=2, progress=False)",
                                      "RunOptions(jobs=2, progress=False, backend='ray')"))
    out = tmp_path / "out"
    driver = subprocess.Popen([sys.executable, str(script), str(out)],
                              env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and driver.poll() is None:
        store = out / EPISODES_FILE
        if store.is_file() and store.read_text().count("\n") >= 2:
            break
        time.sleep(0.5)
    ray_procs = [p for p in pathlib.Path("/proc").glob("[0-9]*") if _has_tag(p, f"{driver.pid}-")]
    assert len(ray_procs) >= 2  # Ray's processes carry the run's tag

    def sessions() -> list[str]:
        """The driver's own session folders (Ray names a session after the pid that
        started it), not those of a test running beside this one (pytest -n)."""
        return [p.name for p in ray_temp_dir().glob(f"session_2*_{driver.pid}")]

    assert sessions()  # the check after the kill is not vacuous
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    time.sleep(10)
    left = [p.name for p in pathlib.Path("/proc").glob("[0-9]*")
            if _has_tag(p, f"{driver.pid}-") and _alive(int(p.name))]
    assert left == [], left
    assert sessions() == []


def _has_tag(proc: pathlib.Path, prefix: str) -> bool:
    try:
        env = (proc / "environ").read_bytes()
    except OSError:
        return False
    return f"ESDRL_RAY_TAG={prefix}".encode() in env


# -- 8: a sweep killed N times runs the trials of an uninterrupted one ---------------------------
def _sweep_cfg() -> Any:
    from esdrl.experiments.runner import RunOptions
    from esdrl.experiments.sweep import OptunaSweepConfig

    # One family (4 cells, 4 to 12 episodes a trial): the four kills below cut more than
    # one trial (trial 0 three times, trial 1 once), between episodes inside each.
    return OptunaSweepConfig(keys=("push",), kinds=("es",), trials={"push": 5}, rungs=(1, 3),
                             max_horizon=4, run=RunOptions(progress=False),
                             n_startup_trials=2, families=("push-mass",))


def _killed_at(out: pathlib.Path, k: int) -> int:
    """Run the sweep in a forked child that SIGKILLs itself at its k-th stop check (inside a
    trial, between episodes); return how it ended."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the killed driver
        from esdrl.experiments.sweep import run as sweep_run
        from esdrl.experiments.sweep import run_optuna_sweep

        calls = {"n": 0}
        real = sweep_run._stopping

        def kill_at_k(ctx: Any) -> bool:
            calls["n"] += 1
            if calls["n"] == k:
                os.kill(os.getpid(), signal.SIGKILL)
            return bool(real(ctx))

        sweep_run._stopping = kill_at_k  # type: ignore[assignment]
        try:
            run_optuna_sweep(out, _sweep_cfg())
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    return -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)


def test_a_sweep_killed_four_times_runs_the_trials_of_an_uninterrupted_one(
    tmp_path: pathlib.Path, no_sweep_figure: None,
) -> None:
    from esdrl.experiments.sweep import run_optuna_sweep

    def params(summary: dict[str, Any]) -> list[tuple[Any, ...]]:
        rows = sorted(summary["trials"], key=lambda t: t["number"])
        return [(t["number"], t["state"], *(t[p] for p in ("alpha", "k", "dt", "bound",
                                                           "start"))) for t in rows]

    straight = params(run_optuna_sweep(tmp_path / "straight", _sweep_cfg()))
    out = tmp_path / "killed"
    kills = [k for k in (3, 5, 4, 6) if _killed_at(out, k) == -signal.SIGKILL]
    assert len(kills) == 4
    summary = run_optuna_sweep(out, _sweep_cfg())
    assert params(summary) == straight
    assert sum(t["cuts"] for t in summary["trials"]) >= 1  # some trial really was cut
