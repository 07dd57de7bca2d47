"""Training (esdrl.rl.train, esdrl.rl.config, esdrl.rl.plots): determinism, snapshots,
resume after a kill or Ctrl-C with nothing lost or repeated, starting from another run's
networks, learning-rate schedules, the config's validation, and the run figures."""

from __future__ import annotations

import csv
import json
import math
import pathlib
import signal

import numpy as np
import pytest
import torch
from _helpers import _esdrl, saved_epoch, tiny

import esdrl  # noqa: F401
from esdrl.rl import CheckpointError, TrainConfig, Trainer, load_policy, preset, train
from esdrl.rl.ddpg import DDPGAgent


def weights(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items()}


# -- determinism, snapshots, resume ---------------------------------------------------------
def test_same_seed_gives_identical_weights(tmp_path: pathlib.Path) -> None:
    a = Trainer(tiny(), tmp_path / "a")
    a.run(progress=False)
    b = Trainer(tiny(), tmp_path / "b")
    b.run(progress=False)
    for k, v in weights(a.agent.actor).items():
        torch.testing.assert_close(v, b.agent.actor.state_dict()[k], rtol=0, atol=0)
    c = Trainer(tiny(seed=1), tmp_path / "c")
    c.run(progress=False)
    assert any(not torch.equal(v, c.agent.actor.state_dict()[k])
               for k, v in weights(a.agent.actor).items())


def test_snapshots_are_loadable_policies_and_leave_training_unchanged(
    tmp_path: pathlib.Path,
) -> None:
    plain = Trainer(tiny(n_epochs=3), tmp_path / "plain")
    plain.run(progress=False)
    snap = Trainer(tiny(n_epochs=3), tmp_path / "snap", snapshot_every=2)
    snap.run(progress=False)
    for k, v in weights(plain.agent.actor).items():
        torch.testing.assert_close(v, snap.agent.actor.state_dict()[k], rtol=0, atol=0)
    kept = sorted(p.name for p in (tmp_path / "snap" / "snapshots").iterdir())
    assert kept == ["epoch-0002"]
    pol = load_policy(tmp_path / "snap" / "snapshots" / "epoch-0002")
    assert pol.meta["epochs"] == 2
    with pytest.raises(ValueError, match=r"snapshot_every.*0"):
        Trainer(tiny(), tmp_path / "bad", snapshot_every=0)


@pytest.fixture(scope="module")
def straight_3(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """``tiny(n_epochs=3, n_envs=1)`` run without interruption (the kills' oracle)."""
    d = tmp_path_factory.mktemp("straight") / "straight"
    Trainer(tiny(n_epochs=3, n_envs=1), d).run(progress=False)
    return d


@pytest.mark.parametrize("kill_after_cycles", [1, 2, 3])
def test_resume_after_a_kill_loses_and_repeats_nothing(
    tmp_path: pathlib.Path, kill_after_cycles: int, straight_3: pathlib.Path
) -> None:
    cfg = tiny(n_epochs=3, n_envs=1)
    first = Trainer(cfg, tmp_path / "killed")
    first.run(progress=False, stop_after_cycles=kill_after_cycles)
    assert first.epoch < 3
    result = train(cfg, tmp_path / "killed", resume=True, progress=False)
    assert result.finished
    assert [m["epoch"] for m in result.metrics] == [1, 2, 3]
    final = load_policy(tmp_path / "killed")
    ref = load_policy(straight_3)
    for k, v in ref.actor.state_dict().items():
        torch.testing.assert_close(final.actor.state_dict()[k], v, rtol=0, atol=0)

    def rows(run: pathlib.Path) -> list[dict[str, str]]:
        with open(run / "metrics.csv") as f:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]

    assert rows(tmp_path / "killed") == rows(straight_3)  # every epoch once, same numbers


def test_a_checkpoint_with_foreach_adam_resumes_bit_exact_with_its_own_optimizer(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Checkpoints written before fused Adam (esdrl before issue 22) record foreach=True in
    their optimiser groups; a resume takes the groups from the checkpoint, so such a run
    goes on with the optimiser it started with, as if never stopped."""
    create = DDPGAgent.create.__func__  # type: ignore[attr-defined]

    def with_foreach_adam(cls: type[DDPGAgent], *args: object, **kw: object) -> DDPGAgent:
        agent: DDPGAgent = create(cls, *args, **kw)
        for name in ("actor_opt", "critic_opt"):
            group = getattr(agent, name).param_groups[0]
            setattr(agent, name, torch.optim.Adam(group["params"], lr=group["lr"],
                                                   foreach=True))
        return agent

    cfg = tiny(n_epochs=2, n_envs=1)
    monkeypatch.setattr(DDPGAgent, "create", classmethod(with_foreach_adam))
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    Trainer(cfg, tmp_path / "old").run(progress=False, stop_after_cycles=1)
    monkeypatch.undo()

    (ckpt,) = (tmp_path / "old").glob("checkpoint-*")
    saved = json.loads((ckpt / "state.json").read_text())["opt_groups"]["actor_opt"][0]
    assert saved["foreach"] is True and not saved["fused"]
    resumed = Trainer(cfg, tmp_path / "old")
    resumed.load()
    assert resumed.agent.actor_opt.param_groups[0]["foreach"] is True
    resumed.run(progress=False)
    for k, v in weights(straight.agent.actor).items():
        torch.testing.assert_close(resumed.agent.actor.state_dict()[k], v, rtol=0, atol=0)
    fused = Trainer(cfg, tmp_path / "fused")  # the optimiser matters: fused rounds otherwise
    fused.run(progress=False)
    assert fused.agent.actor_opt.param_groups[0]["fused"] is True
    assert any(not torch.equal(v, fused.agent.actor.state_dict()[k])
               for k, v in weights(straight.agent.actor).items())


def test_training_into_an_existing_run_needs_resume(tmp_path: pathlib.Path) -> None:
    train(tiny(n_epochs=1), tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="resume"):
        train(tiny(n_epochs=1), tmp_path, progress=False)


def test_resume_with_a_different_config_names_the_difference(tmp_path: pathlib.Path) -> None:
    train(tiny(n_epochs=1), tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="batch_size"):
        train(tiny(n_epochs=2, batch_size=16), tmp_path, resume=True, progress=False)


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


# -- starting a run from another run's networks (fine-tuning) -------------------------------
@pytest.fixture(scope="module")
def source_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[pathlib.Path, Trainer]:
    """A finished ``tiny(n_epochs=2)`` run and its trainer (the oracle of what it holds)."""
    d = tmp_path_factory.mktemp("source") / "source"
    t = Trainer(tiny(n_epochs=2), d)
    t.run(progress=False)
    return d, t


def test_init_takes_the_networks_moments_and_normaliser_but_nothing_else(
    tmp_path: pathlib.Path, source_run: tuple[pathlib.Path, Trainer]
) -> None:
    src_dir, src = source_run
    cfg = tiny(n_epochs=1, seed=7, actor_lr=5e-4, randomize="mass=1:3", collectors=1)
    t = Trainer(cfg, tmp_path / "ft")
    t.init_from(src_dir)
    for name, module in t.agent.modules().items():
        for k, v in src.agent.modules()[name].state_dict().items():
            torch.testing.assert_close(module.state_dict()[k], v, rtol=0, atol=0)
    for name, opt in t.agent.optimizers().items():
        theirs = src.agent.optimizers()[name].state_dict()["state"]
        mine = opt.state_dict()["state"]
        assert mine.keys() == theirs.keys()
        for idx in mine:
            for k in ("exp_avg", "exp_avg_sq", "step"):
                torch.testing.assert_close(mine[idx][k], theirs[idx][k], rtol=0, atol=0)
    assert t.agent.actor_opt.param_groups[0]["lr"] == 5e-4  # this run's learning rate
    for norm, theirs_n in ((t.o_norm, src.o_norm), (t.g_norm, src.g_norm)):
        for k, v in theirs_n.state().items():
            np.testing.assert_array_equal(norm.state()[k], v)
    # The first episodes the collectors run act with the loaded policy.
    from esdrl.rl.collector import PolicyVector

    loaded = PolicyVector.of(src.agent.actor, src.o_norm, src.g_norm)
    np.testing.assert_array_equal(t.lagged_policy.actor, loaded.actor)
    np.testing.assert_array_equal(t.lagged_policy.norm, loaded.norm)
    assert (t.epoch, t.episodes, t.env_steps, t.updates, t.cycles) == (0, 0, 0, 0, 0)
    assert t.replay.state_meta()["size"] == 0
    sha = json.loads(next(src_dir.glob("checkpoint-*/state.json")).read_text())["files"]
    assert t.init == {"run": "source", "checkpoint": t.init["checkpoint"],
                      "model_sha256": sha["model.safetensors"], "epochs": 2,
                      "env_steps": src.env_steps, "updates": src.updates, "randomize": None}
    with pytest.raises(ValueError, match="already begun"):
        t.cycles = 1
        t.init_from(src_dir)


def test_a_run_started_from_another_records_it_and_resumes_exactly(
    tmp_path: pathlib.Path, source_run: tuple[pathlib.Path, Trainer]
) -> None:
    src_dir, _ = source_run
    cfg = tiny(n_epochs=3, n_envs=1, randomize="mass=1:3")
    straight = train(cfg, tmp_path / "straight", init=src_dir, progress=False)
    assert straight.finished
    fresh = Trainer(cfg, tmp_path / "fresh")
    fresh.run(progress=False)
    final = load_policy(tmp_path / "straight")
    assert final.meta["init"]["run"] == "source"
    assert any(not torch.equal(v, final.actor.state_dict()[k])
               for k, v in fresh.agent.actor.state_dict().items())  # the start mattered
    killed = Trainer(cfg, tmp_path / "killed")
    killed.init_from(src_dir)
    killed.run(progress=False, stop_after_cycles=2)
    resumed = train(cfg, tmp_path / "killed", resume=True, progress=False)
    assert resumed.finished
    again = load_policy(tmp_path / "killed")
    assert again.meta["init"] == final.meta["init"]
    for k, v in final.actor.state_dict().items():
        torch.testing.assert_close(again.actor.state_dict()[k], v, rtol=0, atol=0)
    assert str(tmp_path) not in (tmp_path / "straight" / "policy.json").read_text()


def test_init_refuses_what_it_cannot_start_from(
    tmp_path: pathlib.Path, source_run: tuple[pathlib.Path, Trainer],
    capsys: pytest.CaptureFixture[str],
) -> None:
    src_dir, _ = source_run
    with pytest.raises(CheckpointError, match=r"hidden.*\(32, 32\).*\(64, 64\)|hidden"):
        Trainer(tiny(hidden=(64, 64)), tmp_path / "a").init_from(src_dir)
    with pytest.raises(CheckpointError, match="task"):
        Trainer(tiny("pick-and-place"), tmp_path / "b").init_from(src_dir)
    (tmp_path / "empty").mkdir()
    with pytest.raises(CheckpointError, match="no complete checkpoint to start from"):
        Trainer(tiny(), tmp_path / "c").init_from(tmp_path / "empty")
    with pytest.raises(ValueError, match="only a new run"):
        train(tiny(), src_dir, resume=True, init=src_dir, progress=False)
    code, _, err = _esdrl(capsys, "train", "push", "--out", str(tmp_path / "d"), "--init",
                          str(tmp_path / "nowhere"), "--set", "hidden=32,32")
    assert code == 2 and "no complete checkpoint to start from" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


# -- levers: n-step returns and learning-rate schedules -------------------------------------
@pytest.mark.parametrize(("schedule", "factor"), [
    ("constant", 1.0),
    ("linear", 0.1 + 0.9 * 0.75),
    ("cosine", 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi / 4))),
])
def test_learning_rate_follows_its_schedule(
    tmp_path: pathlib.Path, schedule: str, factor: float
) -> None:
    # 4 epochs of 2 episodes; one cycle of 2 envs is a quarter of the run's env steps
    tr = Trainer(tiny(n_epochs=4, lr_schedule=schedule), tmp_path / schedule)
    tr.run(progress=False, stop_after_cycles=1)
    for opt, lr in ((tr.agent.actor_opt, 1e-3), (tr.agent.critic_opt, 1e-3)):
        assert opt.param_groups[0]["lr"] == pytest.approx(lr * factor, rel=1e-12)
    tr.close()
    # resumed from that checkpoint, the schedule goes on to its end
    tr2 = Trainer(tiny(n_epochs=4, lr_schedule=schedule), tmp_path / schedule)
    tr2.load()
    assert tr2.run(progress=False).finished
    final = 1.0 if schedule == "constant" else 0.1  # the last cycle's updates run at lr_final
    for opt in (tr2.agent.actor_opt, tr2.agent.critic_opt):
        assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 * final, rel=1e-12)


def test_resume_is_exact_with_n_step_and_a_schedule(tmp_path: pathlib.Path) -> None:
    cfg = tiny(n_epochs=3, n_envs=1, n_step=3, lr_schedule="cosine")
    straight = Trainer(cfg, tmp_path / "straight")
    straight.run(progress=False)
    first = Trainer(cfg, tmp_path / "killed")
    first.run(progress=False, stop_after_cycles=2)
    assert train(cfg, tmp_path / "killed", resume=True, progress=False).finished
    a, b = load_policy(tmp_path / "straight"), load_policy(tmp_path / "killed")
    for k, v in a.actor.state_dict().items():
        torch.testing.assert_close(b.actor.state_dict()[k], v, rtol=0, atol=0)
    # and the levers change training: the same seed with n_step = 1 differs
    plain = Trainer(tiny(n_epochs=3, n_envs=1), tmp_path / "plain")
    plain.run(progress=False)
    assert any(not torch.equal(v, plain.agent.actor.state_dict()[k])
               for k, v in a.actor.state_dict().items())


# -- the config -----------------------------------------------------------------------------
def test_config_validation_names_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"gamma=1\.5"):
        TrainConfig(gamma=1.5)
    with pytest.raises(ValueError, match=r"task='stack'.*known"):
        TrainConfig(task="stack")
    with pytest.raises(ValueError, match="unknown preset 'turbo'"):
        preset("turbo")
    with pytest.raises(ValueError, match="episodes_per_epoch"):
        TrainConfig(episodes_per_epoch=3, n_envs=2)


def test_lever_validation_names_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"n_step=0"):
        TrainConfig(n_step=0)
    with pytest.raises(ValueError, match=r"lr_schedule='step'"):
        TrainConfig(lr_schedule="step")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"lr_final=1\.5"):
        TrainConfig(lr_final=1.5)


# -- figures --------------------------------------------------------------------------------
def test_run_comparison_figure_is_written_and_cut_at_max_steps(tmp_path: pathlib.Path) -> None:
    from esdrl.rl.plots import plot_run_comparison

    rows = [{"env_steps": 5000 * (i + 1), "success_rate": 0.1 * i, "q_mean": 2.0 * i}
            for i in range(6)]
    out = tmp_path / "ablation.png"
    plot_run_comparison({"a": rows, "b": rows[:2], "empty": rows[5:]}, out, max_steps=20000)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*tmp*"))
