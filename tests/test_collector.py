"""Overlapped collection (``collectors >= 1``): the schedule fixes which policy each
episode acts with, runs are reproducible, ``--resume`` is exact, and no collector process
outlives its trainer, whether it returns, raises, runs out of time, gets Ctrl-C or is
SIGKILLed."""

from __future__ import annotations

import ast
import copy
import csv
import os
import pathlib
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable

import numpy as np
import pytest
import torch

import esdrl  # noqa: F401
from esdrl.rl import CheckpointError, TrainConfig, Trainer, load_policy, preset, train
from esdrl.rl.collector import CollectorError, CollectorPool


def tiny(**kw: object) -> TrainConfig:
    """The 1-second config of tests/_helpers.py's ``tiny``, with one collector process."""
    base = dict(n_epochs=2, episodes_per_epoch=2, updates_per_cycle=3, batch_size=32,
                buffer_episodes=50, eval_episodes=1, hidden=(32, 32), collectors=1)
    base.update(kw)
    return preset("fast", "push", **base)  # type: ignore[arg-type]


def same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sb = b.state_dict()
    return all(torch.equal(v, sb[k]) for k, v in a.state_dict().items())


def alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie is dead)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def marked(marker: str) -> list[int]:
    """Live processes whose environment holds ``ESDRL_TEST_MARKER=marker``."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            env = (d / "environ").read_bytes()
        except OSError:
            continue
        if f"ESDRL_TEST_MARKER={marker}".encode() in env.split(b"\0") and alive(int(d.name)):
            out.append(int(d.name))
    return out


def wait_until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        time.sleep(0.1)


@pytest.fixture
def pool_pids(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The pids of every collector any trainer starts during the test."""
    pids: list[int] = []
    start = CollectorPool.start

    def recording(self: CollectorPool, *args: object, **kw: object) -> None:
        start(self, *args, **kw)  # type: ignore[arg-type]
        pids.extend(self.pids)

    monkeypatch.setattr(CollectorPool, "start", recording)
    return pids


# -- the schedule and determinism ------------------------------------------------------------
def test_episode_k_acts_with_the_policy_published_after_cycle_k_minus_2(
    tmp_path: pathlib.Path,
) -> None:
    # Without exploration noise a stored action is mu(s) of the policy that acted, so the
    # replay shows which one it was. Oracle: copies of the learner's actor and normaliser
    # statistics taken after every cycle, evaluated here.
    cfg = tiny(noise_std=0.0, random_eps=0.0, n_epochs=1, episodes_per_epoch=12)
    held = []
    with Trainer(cfg, tmp_path / "run") as t:
        held.append((copy.deepcopy(t.agent.actor), t.o_norm.mean, t.o_norm.std,
                     t.g_norm.mean, t.g_norm.std))  # P_0
        for _ in range(6):
            t.cycle()
            held.append((copy.deepcopy(t.agent.actor), t.o_norm.mean.copy(),
                         t.o_norm.std.copy(), t.g_norm.mean.copy(), t.g_norm.std.copy()))

    def mu(p: tuple, o: np.ndarray, g: np.ndarray) -> np.ndarray:  # type: ignore[type-arg]
        actor, om, os_, gm, gs = p
        s = np.concatenate([np.clip((o - om) / os_, -5, 5), np.clip((g - gm) / gs, -5, 5)],
                           axis=-1).astype(np.float32)
        with torch.no_grad():
            return actor(torch.from_numpy(s)).numpy()  # type: ignore[no-any-return]

    r = t.replay
    for k in range(1, 7):  # cycle k's two episodes sit in replay slots 2k-2, 2k-1
        rows = slice(2 * k - 2, 2 * k)
        o = r.o[rows, :-1].reshape(-1, r.o.shape[-1])
        g = r.g[rows].reshape(-1, r.g.shape[-1])
        a = r.a[rows].reshape(-1, r.a.shape[-1])
        np.testing.assert_allclose(a, mu(held[max(k - 2, 0)], o, g), rtol=0, atol=1e-5)
        if k >= 3:  # and not the in-process trainer's P_{k-1}
            assert np.abs(a - mu(held[k - 1], o, g)).max() > 1e-3


def test_same_seed_and_collectors_give_identical_weights(tmp_path: pathlib.Path) -> None:
    cfg = tiny(n_envs=2, collectors=2, n_epochs=3)
    a = Trainer(cfg, tmp_path / "a")
    ra = a.run(progress=False)
    b = Trainer(cfg, tmp_path / "b")
    rb = b.run(progress=False)
    assert ra.finished and rb.finished and a.pool is None
    assert same_weights(a.agent.actor, b.agent.actor)
    assert same_weights(a.agent.critic, b.agent.critic)
    assert [m["critic_loss"] for m in ra.metrics] == [m["critic_loss"] for m in rb.metrics]
    # the number of collectors is part of the result (own exploration generators)
    c = Trainer(cfg.replace(collectors=0), tmp_path / "c")
    c.run(progress=False)
    assert not same_weights(a.agent.actor, c.agent.actor)


# -- resume ------------------------------------------------------------------------------------
def rows(run: pathlib.Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


@pytest.fixture(scope="module")
def straight(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A 4-epoch run of ``tiny(n_epochs=4)`` without interruption."""
    d = tmp_path_factory.mktemp("straight") / "run"
    train(tiny(n_epochs=4), d, progress=False)
    return d


def test_stop_mid_epoch_and_resume_gives_the_straight_runs_weights(
    tmp_path: pathlib.Path, straight: pathlib.Path
) -> None:
    cfg = tiny(n_epochs=4)  # one cycle an epoch
    first = Trainer(cfg, tmp_path / "run")
    first.run(progress=False, stop_after_cycles=2)  # checkpoint with E_3 in flight
    assert first.epoch == 2 and first.pool is None
    result = train(cfg, tmp_path / "run", resume=True, progress=False)
    assert result.finished and [m["epoch"] for m in result.metrics] == [1, 2, 3, 4]
    assert same_weights(load_policy(tmp_path / "run").actor, load_policy(straight).actor)
    assert rows(tmp_path / "run") == rows(straight)
    with pytest.raises(CheckpointError, match="collectors"):  # state differs in-process
        train(cfg.replace(collectors=0, n_epochs=5), tmp_path / "run", resume=True,
              progress=False)


def cli(out: pathlib.Path, epochs: int, *extra: str) -> list[str]:
    sets = ["episodes_per_epoch=2", "updates_per_cycle=3", "batch_size=32",
            "buffer_episodes=50", "eval_episodes=1", "hidden=32,32", "collectors=1"]
    return [sys.executable, "-m", "esdrl.cli", "train", "push", "--out", str(out),
            "--epochs", str(epochs), "--no-progress",
            *[x for s in sets for x in ("--set", s)], *extra]


def test_sigkill_of_the_learner_leaves_no_collector_and_resume_is_exact(
    tmp_path: pathlib.Path, straight: pathlib.Path
) -> None:
    run, marker = tmp_path / "run", uuid.uuid4().hex
    env = {**os.environ, "ESDRL_TEST_MARKER": marker,
           # the learner SIGKILLs itself while renaming its 2nd checkpoint into place
           "ESDRL_FAULT_KILL_AT": "rename:checkpoint-:2"}
    proc = subprocess.run(cli(run, 4), env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    wait_until(lambda: not marked(marker), 30, "the orphaned collector to exit")
    from esdrl.cli import main  # the CLI's --resume, in this process

    assert main(cli(run, 4, "--resume")[3:]) == 0
    assert same_weights(load_policy(run).actor, load_policy(straight).actor)
    assert rows(run) == rows(straight)


# -- shutdown ------------------------------------------------------------------------------------
# Ctrl-C of the whole process group while a collector runs: tests/test_cli.py
# (test_ctrl_c_in_the_cli_gives_one_line_and_keeps_the_work[ctrl-c]).


def test_a_time_budget_and_an_exception_both_stop_the_collectors(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch, pool_pids: list[int]
) -> None:
    t = Trainer(tiny(n_epochs=100_000), tmp_path / "budget")
    # the budget is checked before each cycle, so the first cycle (an epoch) always runs
    result = t.run(progress=False, max_minutes=0.01)
    assert not result.finished and result.epochs > 0
    assert len(pool_pids) == 1 and not alive(pool_pids[0]) and t.pool is None

    calls: list[int] = []
    learn = Trainer._learn

    def failing(self: Trainer) -> None:
        calls.append(1)
        if len(calls) == 3:
            raise ZeroDivisionError("injected")
        learn(self)

    monkeypatch.setattr(Trainer, "_learn", failing)
    t = Trainer(tiny(n_epochs=10), tmp_path / "raises")
    with pytest.raises(ZeroDivisionError, match="injected"):
        t.run(progress=False)
    assert len(pool_pids) == 2 and not alive(pool_pids[1]) and t.pool is None


def test_a_dead_collector_is_an_error_naming_it(tmp_path: pathlib.Path) -> None:
    with Trainer(tiny(n_epochs=10), tmp_path / "run") as t:
        t.cycle()
        assert t.pool is not None
        os.kill(t.pool.pids[0], signal.SIGKILL)
        with pytest.raises(CollectorError, match=r"collector 0 .*exited unexpectedly"):
            for _ in range(3):  # E_2 may already be in the pipe
                t.cycle()
    assert t.pool is None


def test_collectors_must_divide_n_envs() -> None:
    with pytest.raises(ValueError, match=r"collectors=3.*n_envs=2"):
        preset("fast", "push", collectors=3)
    with pytest.raises(ValueError, match=r"collectors=-1"):
        preset("fast", "push", collectors=-1)
    assert preset("fast-overlap", "push").collectors == 1


def test_an_error_inside_a_collector_reaches_the_learner_with_its_traceback(
    tmp_path: pathlib.Path,
) -> None:
    t = Trainer(tiny(), tmp_path / "run")
    p = t.published_policy()
    bad = t.cfg.replace()
    object.__setattr__(bad, "task", "no-such-task")  # fails in the child only
    with CollectorPool(bad, n_actor=p.actor.size, n_norm=p.norm.size) as pool:
        pool.start(0, 0, p, p, t.collector_rng)
        with pytest.raises(CollectorError, match=r"(?s)collector 0: Traceback.*no-such-task"):
            pool.receive()


def torch_modules_after(code: str) -> list[str]:
    """The torch modules a fresh interpreter holds after running ``code`` (which must
    succeed)."""
    probe = "import sys\nprint(sorted(m for m in sys.modules if m.split('.')[0] == 'torch'))\n"
    r = subprocess.run([sys.executable, "-c", code + probe], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    mods: list[str] = ast.literal_eval(r.stdout.strip().splitlines()[-1])
    return mods


def test_a_collector_process_does_not_import_torch() -> None:
    """What a collector imports and runs (this module, the environments, the numpy actor)
    leaves torch out, so that each collector's start does not pay for torch's import."""
    code = (
        "import numpy as np\n"
        "from esdrl.rl import preset\n"
        "from esdrl.rl.collector import run_episodes, space_dims, training_envs, explore\n"
        "from esdrl.rl.numpy_actor import NumpyActor\n"
        "cfg = preset('fast', 'push', randomize='friction=0.5:5')\n"
        "envs = training_envs(cfg, 1)\n"
        "o, g, a = space_dims(envs[0])\n"
        "actor = NumpyActor(o + g, a, (8, 8))\n"
        "rng = np.random.default_rng(0)\n"
        "run_episodes(envs, [0], lambda o_, g_: explore(\n"
        "    actor(np.concatenate([o_, g_], -1)), 0.1, 0.1, rng), o, g, a)\n"
    )
    assert torch_modules_after(code) == []
