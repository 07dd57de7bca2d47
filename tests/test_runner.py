"""The runner every recipe hands its jobs to (esdrl.experiments.runner): the options they
share, checked and recorded, and an interrupt that keeps the finished episodes."""

from __future__ import annotations

import pathlib

import pytest
from _helpers import cli, one_line


@pytest.mark.parametrize(("kw", "message"), [
    ({"jobs": 0}, r"jobs must be >= 1, got 0"),
    ({"backend": "dask"}, r"backend must be one of \('local', 'ray'\), got 'dask'"),
    ({"address": "head:6379"}, r"address 'head:6379' .* needs backend 'ray'"),
    ({"backend": "ray", "address": "head:port"}, r"address must be HOST:PORT .* 'head:port'"),
])
def test_run_options_refuse_a_bad_value_naming_it(kw: dict[str, object], message: str) -> None:
    from esdrl.experiments.runner import RunOptions

    with pytest.raises(ValueError, match=message):
        RunOptions(**kw)  # type: ignore[arg-type]


def test_every_recipe_config_records_its_run_options_flat_and_without_the_address() -> None:
    """run.json keeps the fields it always had (jobs, backend, seeds, ...), never a Ray
    address (a machine's, like an absolute path)."""
    from esdrl.experiments import ReproduceConfig
    from esdrl.experiments.atlas import AtlasConfig
    from esdrl.experiments.runner import RunOptions

    run = RunOptions(jobs=3, backend="ray", address="10.0.0.1:6379")
    for cfg in (ReproduceConfig(run=run, seeds=4, max_horizon=9),
                AtlasConfig(run=run, seeds=4, max_horizon=9)):
        d = cfg.to_dict()
        assert {k: d[k] for k in ("jobs", "backend", "seeds", "max_horizon", "progress")} == {
            "jobs": 3, "backend": "ray", "seeds": 4, "max_horizon": 9, "progress": True}
        assert "address" not in d and "run" not in d and "10.0.0.1" not in str(d)
        assert cfg.n_seeds == 4


def test_ctrl_c_during_reproduce_keeps_the_finished_episodes(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import esdrl.experiments.runner as runner
    from esdrl.experiments.jobs import EpisodeJob
    from esdrl.experiments.store import EPISODES_FILE, read_jsonl

    run_unit, done = runner.run_unit, []

    def two_then_ctrl_c(unit: tuple[EpisodeJob, ...]) -> list[dict[str, object]]:
        if len(done) >= 2:
            raise KeyboardInterrupt  # what SIGINT raises in the driver
        recs = run_unit(unit)
        done.extend(recs)
        return recs

    monkeypatch.setattr(runner, "run_unit", two_then_ctrl_c)
    out = tmp_path / "r"
    code, err = cli("reproduce", "--quick", "--experiments", "E0", "--seeds", "1", "--jobs", "1",
                    "--no-figures", "--no-progress", "--out", str(out), capsys=capsys)
    assert code == 130 and "interrupted" in one_line(err) and "kept" in err
    assert len(list(read_jsonl(out / EPISODES_FILE))) == len(done) >= 2


_KILLED_RUN = '''
import json, sys
from pathlib import Path
from esdrl.control import ESParams
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.jobs import EpisodeJob
from esdrl.experiments.runner import RunOptions, execute
from esdrl.experiments.store import read_store
from esdrl.plugins import load_plugin

plugin, out, backend, times = sys.argv[1], Path(sys.argv[2]), sys.argv[3], int(sys.argv[4])
load_plugin(plugin)
def job(seed, env):
    return EpisodeJob("t", env.wrappers[0][0] if env.wrappers else "plain", "push", env,
                      "es", seed, ESParams(), None, None, "v")
plain = EnvSpec("esdrl/FetchPush-v0", horizon=5)
killer = EnvSpec("esdrl/FetchPush-v0", wrappers=(("KillWorker", {
    "marker": str(out.parent / "marker"), "times": times}),), horizon=4)  # runs last
jobs = [job(s, plain) for s in range(3)] + [job(0, killer)]
try:
    _, new = execute(jobs, out, RunOptions(jobs=2, backend=backend, progress=False))
    print(json.dumps({"new": new, "error": None, "stored": sorted(read_store(out))}))
except ChildProcessError as err:  # esdrl.experiments.runner.WorkerDied
    print(json.dumps({"new": None, "error": str(err), "stored": sorted(read_store(out))}))
'''


@pytest.mark.parametrize("backend", ["local", "ray"])
@pytest.mark.parametrize("times", [1, 2])
def test_a_killed_worker_is_noticed_its_episode_rerun_once_and_the_run_ends(
    backend: str, times: int, tmp_path: pathlib.Path,
) -> None:
    """A worker SIGKILLed mid-episode (as by the out-of-memory killer): the episode runs
    again on a fresh worker and the run completes; killed twice, the run stops with one
    line naming the episode, the finished records kept. Never a wait without end: with
    multiprocessing.Pool the driver waited forever for the lost episode (a timeout here)."""
    import json
    import os
    import subprocess
    import sys

    if backend == "ray":
        pytest.importorskip("ray")
    plugin = pathlib.Path(__file__).parent / "plugins" / "killer.py"
    out = tmp_path / "out"
    env = {**os.environ, "ESDRL_DISABLE_PLUGIN_AUTOLOAD": "1", "ESDRL_PLUGINS": ""}
    try:
        done = subprocess.run(
            [sys.executable, "-c", _KILLED_RUN, str(plugin), str(out), backend, str(times)],
            capture_output=True, text=True, env=env, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the run did not end within 240 s after its worker was killed "
                    f"({backend})")
    assert done.returncode == 0, done.stderr
    res = json.loads(done.stdout.splitlines()[-1])
    assert len(list((tmp_path / "marker").iterdir())) == times  # killed that often
    plain = [k for k in res["stored"] if k.startswith("t|plain|")]
    if times == 1:  # run again, on a fresh worker: every episode done
        assert res["new"] == 4 and res["error"] is None
        assert len(res["stored"]) == 4 and len(plain) == 3
    else:  # the run stops naming the episode, with what finished kept
        msg = res["error"]
        assert "\n" not in msg and msg.startswith("episode t|KillWorker|es|0|")
        assert "died running it twice" in msg and str(out / "episodes.jsonl") in msg
        assert not [k for k in res["stored"] if "KillWorker" in k]
        assert len(plain) >= 2  # the killer runs last: at most one other was in flight
