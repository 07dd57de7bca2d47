"""The ``ray`` backend of the runner against the ``local`` one, on real episodes.

The oracle is the ``local`` backend: the same jobs run in this process give the records the
Ray tasks must give, field for field (everything but the wall-clock). The Ray instance is
local, 2 CPUs, started by this module and stopped at its end. Its workers run at the
driver's priority, not Ray's default nice 15, so that they are not starved by whatever else
keeps the machine's cores busy (another pytest worker): the records do not depend on it.
"""

from __future__ import annotations

import json
import shutil
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from esdrl.experiments import ray_backend
from esdrl.experiments.atlas import AtlasConfig
from esdrl.experiments.jobs import EpisodeJob, PolicyRef, policy_files, snapshot_policy
from esdrl.experiments.reproduce import ReproduceConfig, build_jobs
from esdrl.experiments.runner import RunOptions, execute
from esdrl.experiments.specs import eval_seeds, experiment_variants
from esdrl.experiments.store import EPISODES_FILE, read_jsonl
from esdrl.rl.pretrained import pretrained_dir

ray = pytest.importorskip("ray")

HORIZON = 40  # long enough that ES-DRL hands over to ES on some seeds (checked below)
CONTROLLERS = ("rl", "es-drl", "es")  # the policy alone, policy then ES, ES alone


@pytest.fixture(scope="module")
def ray_2cpu() -> Iterator[None]:
    """The caller's own Ray (the backend leaves it running), in the folder of esdrl's
    private ones rather than Ray's default ``$TMPDIR/ray``, and its session folder removed
    after (Ray leaves it; a path under ``tmp_path`` is too long for Ray's sockets)."""
    if ray.is_initialized():  # pragma: no cover - another test left one up
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING",
             _temp_dir=str(ray_backend.ray_temp_dir()), _system_config={"worker_niceness": 0})
    ctx = ray.get_runtime_context()
    session = Path(ctx.get_temp_dir()) / ctx.get_session_name()
    try:
        yield
    finally:
        ray.shutdown()
        ray_backend.remove_session(session)
    assert not ray.is_initialized() and not session.exists()


@pytest.fixture(scope="module")
def snapshots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, PolicyRef]:
    d = tmp_path_factory.mktemp("snapshots") / "policies"
    return {t: snapshot_policy(t, pretrained_dir(t), d) for t in ("push", "pick-and-place")}


def _jobs(policies: dict[str, PolicyRef]) -> list[EpisodeJob]:
    """E0 (push, pick-and-place), E1 (friction patches) and E3 (3D goal), cut short: 30
    episodes, two seeds of each cell."""
    variants = experiment_variants(("E0", "E1", "E3"), quick=True, max_horizon=HORIZON)
    cfg = ReproduceConfig(quick=True, controllers=CONTROLLERS,
                          max_horizon=HORIZON)
    return build_jobs(variants, cfg, policies, eval_seeds(2))


def _outcome(rec: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in rec.items() if k != "wall_s"}


@pytest.fixture(scope="module")
def local_records(snapshots: dict[str, PolicyRef],
                  tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    recs, n = execute(_jobs(snapshots), tmp_path_factory.mktemp("local"),
                      RunOptions(progress=False))
    assert n == len(recs)
    return recs


def test_ray_tasks_give_the_local_backends_records_without_the_drivers_files(
    ray_2cpu: None, snapshots: dict[str, PolicyRef], local_records: list[dict[str, Any]],
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    jobs = _jobs(snapshots)
    assert {j.task for j in jobs} == {"push", "pick-and-place"}
    # The driver's snapshot folder moves away as soon as the driver has read it: a task
    # that opened the driver's path would fail, so the weights must travel by value.
    moved: list[tuple[Path, Path]] = []

    def read_then_hide(ref: PolicyRef) -> dict[str, bytes]:
        files = policy_files(ref)
        src = Path(ref.path)
        moved.append((src, src.with_name(src.name + ".hidden")))
        src.rename(moved[-1][1])
        return files

    monkeypatch.setattr(ray_backend, "policy_files", read_then_hide)
    try:
        recs, n = execute(jobs, tmp_path, RunOptions(jobs=2, progress=False, backend="ray"))
    finally:
        for src, hidden in moved:
            hidden.rename(src)
    assert len(moved) == 2  # once per policy, not once per task
    assert n == len(jobs)
    assert [_outcome(r) for r in recs] == [_outcome(r) for r in local_records]
    # The comparison means something: ES took over on some episodes and the outcomes vary.
    assert any(r["t_c"] is not None for r in recs if r["controller"] == "es-drl")
    assert len({r["final_d2"] for r in recs}) > len(recs) // 2
    # The store is the one the local backend writes: every line checked, one per job.
    stored = list(read_jsonl(tmp_path / EPISODES_FILE))
    assert sorted(r["key"] for r in stored) == sorted(j.key() for j in jobs)


def test_ray_resumes_a_store_the_local_backend_began(
    ray_2cpu: None, snapshots: dict[str, PolicyRef], local_records: list[dict[str, Any]],
    tmp_path: Path,
) -> None:
    jobs = _jobs(snapshots)
    first = jobs[::3]
    execute(first, tmp_path, RunOptions(progress=False))
    before = (tmp_path / EPISODES_FILE).read_bytes()
    recs, n = execute(jobs, tmp_path, RunOptions(jobs=2, progress=False, backend="ray"))
    assert n == len(jobs) - len(first)  # the done keys were skipped
    after = (tmp_path / EPISODES_FILE).read_bytes()
    assert after.startswith(before)  # appended to, never rewritten
    assert len(after.splitlines()) == len(jobs)
    assert [_outcome(r) for r in recs] == [_outcome(r) for r in local_records]
    _, n_again = execute(jobs, tmp_path, RunOptions(jobs=2, progress=False, backend="ray"))
    assert n_again == 0


def test_an_interrupt_keeps_finished_episodes_and_a_rerun_completes_the_rest(
    ray_2cpu: None, snapshots: dict[str, PolicyRef], local_records: list[dict[str, Any]],
    tmp_path: Path,
) -> None:
    jobs = _jobs(snapshots)
    seen: list[str] = []

    def stop_after_three(rec: dict[str, Any]) -> None:
        seen.append(rec["key"])
        if len(seen) == 3:
            raise KeyboardInterrupt  # what Ctrl-C raises in the driver

    with pytest.raises(KeyboardInterrupt):
        execute(jobs, tmp_path, RunOptions(jobs=2, progress=False, backend="ray"),
                on_record=stop_after_three)
    kept = [r["key"] for r in read_jsonl(tmp_path / EPISODES_FILE)]
    assert kept == seen  # every finished episode, and only those, is in the store
    assert ray.is_initialized()  # the caller's Ray is left running
    recs, n = execute(jobs, tmp_path, RunOptions(jobs=2, progress=False, backend="ray"))
    assert n == len(jobs) - 3
    # Workers whose tasks were cancelled mid-episode give the same records afterwards.
    assert [_outcome(r) for r in recs] == [_outcome(r) for r in local_records]
    stored = [r["key"] for r in read_jsonl(tmp_path / EPISODES_FILE)]
    assert len(stored) == len(set(stored)) == len(jobs)


def test_a_snapshot_changed_after_it_was_taken_is_refused_before_any_task(
    ray_2cpu: None, snapshots: dict[str, PolicyRef], tmp_path: Path,
) -> None:
    src = Path(snapshots["push"].path)
    copy = tmp_path / "policies" / src.name
    shutil.copytree(src, copy)
    meta = json.loads((copy / "policy.json").read_text())
    meta["epochs"] = -1
    (copy / "policy.json").write_text(json.dumps(meta))
    ref = PolicyRef("push", str(copy), snapshots["push"].sha256)
    jobs = [j for j in _jobs({"push": ref, "pick-and-place": snapshots["pick-and-place"]})
            if j.task == "push" and j.controller == "rl"]
    with pytest.raises(ValueError, match="do not match sha256"):
        execute(jobs, tmp_path / "out", RunOptions(progress=False, backend="ray"))
    assert not list(read_jsonl(tmp_path / "out" / EPISODES_FILE))


# -- options --------------------------------------------------------------------------------
def test_an_unknown_backend_or_an_address_without_ray_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"backend must be one of \('local', 'ray'\), got 'dask'"):
        execute([], tmp_path, RunOptions(backend="dask"))
    with pytest.raises(ValueError, match=r"address 'head:6379' .* needs backend 'ray'"):
        execute([], tmp_path, RunOptions(address="head:6379"))
    with pytest.raises(ValueError, match="backend must be one of"):
        ReproduceConfig(run=RunOptions(backend="Ray"))
    for bad in ("headnode", "head:", ":6379", "head:port", "head:70000"):
        with pytest.raises(ValueError, match=f"address must be HOST:PORT .* got '{bad}'"):
            AtlasConfig(run=RunOptions(backend="ray", address=bad))
    AtlasConfig(run=RunOptions(backend="ray", address="10.0.0.1:6379"))
    assert not (tmp_path / EPISODES_FILE).exists()


def test_an_address_where_nothing_listens_fails_at_once_naming_it() -> None:
    with socket.socket() as s:  # a port that was just free: nothing listens there now
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ray_backend.BackendError,
                       match=rf"address '127.0.0.1:{port}': nothing answers there"):
        ray_backend._connect(ray, 1, f"127.0.0.1:{port}")


def test_a_missing_ray_names_the_extra_to_install(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(ValueError, match=r"pip install 'esdrl\[ray\]'"):
        execute([], tmp_path, RunOptions(backend="ray"))
    from esdrl.cli import main

    assert main(["atlas", "--quick", "--backend", "ray", "--out", str(tmp_path / "a")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("esdrl atlas: error: backend 'ray' needs Ray, which is not installed: "
                   "pip install 'esdrl[ray]'")
    assert not (tmp_path / "a").exists()


@pytest.mark.parametrize("command", ["reproduce", "atlas", "sweep"])
def test_cli_address_without_backend_ray_is_one_line_and_exit_2(
    command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    from esdrl.cli import main

    assert main([command, "--address", "head:6379", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"esdrl {command}: error: --address 'head:6379' joins a Ray cluster: it "
                   "needs --backend ray (got --backend local)")
    assert not (tmp_path / "o").exists()
    with pytest.raises(SystemExit) as exc:
        main([command, "--backend", "spark"])
    assert exc.value.code == 2
