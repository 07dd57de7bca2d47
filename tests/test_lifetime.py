"""Workers stop with their driver, however it ends (here: SIGKILLed for real): pool workers
by esdrl.storage.lifetime (PR_SET_PDEATHSIG), and, in a slow test, a private Ray's processes
by the reaper of esdrl.experiments.ray_reaper."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from _helpers import ROOT

from esdrl.experiments.store import EPISODES_FILE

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
