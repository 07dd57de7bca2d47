"""DDPG trainer: the update against the paper's equations, HER relabelling, determinism,
resume, and strict, pickle-free loading."""

from __future__ import annotations

import copy
import csv
import itertools
import json
import os
import pathlib
import re
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import esdrl  # noqa: F401
from esdrl.rl import CheckpointError, TrainConfig, Trainer, load_policy, preset, train
from esdrl.rl.buffer import EpisodeReplay
from esdrl.rl.ddpg import Batch, DDPGAgent, ddpg_update, polyak
from esdrl.rl.networks import Actor, Critic, NumpyActor

SRC = pathlib.Path(__file__).resolve().parents[1] / "src" / "esdrl"


def tiny(task: str = "push", **kw: object) -> TrainConfig:
    """A config that trains in about a second: 2-episode epochs, few small updates."""
    base = dict(n_epochs=2, episodes_per_epoch=2, updates_per_cycle=3, batch_size=32,
                buffer_episodes=50, eval_episodes=1, hidden=(32, 32))
    base.update(kw)
    return preset("fast", task, **base)  # type: ignore[arg-type]


def weights(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in module.state_dict().items()}


# -- networks and the update ------------------------------------------------------------
def test_networks_have_the_papers_architecture() -> None:
    actor, critic = Actor(28, 4), Critic(28, 4)
    kinds = [type(m).__name__ for m in actor.net]
    assert kinds == ["Linear", "LayerNorm", "ReLU", "Linear", "LayerNorm", "ReLU", "Linear"]
    assert [m.out_features for m in actor.net if isinstance(m, torch.nn.Linear)] == [256, 256, 4]
    assert critic.net[0].in_features == 32  # [s; a]
    out = actor(torch.randn(100, 28) * 100)
    assert out.abs().max() <= 1.0  # tanh output
    assert critic(torch.randn(5, 28), torch.randn(5, 4)).shape == (5,)


def test_critic_step_follows_the_td_target_of_the_paper() -> None:
    torch.manual_seed(0)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), critic_lr=1e-3)
    b = Batch(torch.randn(64, 6), torch.rand(64, 2) * 2 - 1, torch.randn(64), torch.randn(64, 6),
              (torch.rand(64) < 0.3).float())
    gamma = 0.9
    with torch.no_grad():  # y_i = r_i + gamma (1 - d_i) Q'(s'_i, mu'(s'_i))
        y = b.r + gamma * (1 - b.d) * agent.critic_target(b.s2, agent.actor_target(b.s2))
        expected_loss = ((agent.critic(b.s, b.a) - y) ** 2).mean().item()
    stats = ddpg_update(agent, b, gamma=gamma, tau=0.01)
    assert stats.critic_loss == pytest.approx(expected_loss, rel=1e-6)
    # repeated steps on one batch drive the critic's loss down
    losses = [ddpg_update(agent, b, gamma=gamma, tau=0.01).critic_loss for _ in range(200)]
    assert losses[-1] < 0.2 * losses[0]


def test_actor_step_ascends_q_and_leaves_the_critic_alone() -> None:
    torch.manual_seed(1)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), actor_lr=1e-2, critic_lr=1e-12)
    s = torch.randn(128, 6)
    b = Batch(s, torch.zeros(128, 2), torch.zeros(128), s, torch.ones(128))
    q0 = agent.critic(s, agent.actor(s)).mean().item()
    for _ in range(50):
        ddpg_update(agent, b, gamma=0.0, tau=0.0 + 1e-9)
    assert agent.critic(s, agent.actor(s)).mean().item() > q0
    assert all(p.requires_grad for p in agent.critic.parameters())


def test_the_actor_step_backpropagates_into_the_actor_alone() -> None:
    """Oracle: on a copy of the agent, the critic step done by hand, then the actor loss's
    gradient with respect to the actor's parameters only (torch.autograd.grad)."""
    torch.manual_seed(2)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), actor_lr=1e-3, critic_lr=1e-3)
    b = Batch(torch.randn(64, 6), torch.rand(64, 2) * 2 - 1, torch.randn(64),
              torch.randn(64, 6), torch.zeros(64))
    ref = copy.deepcopy(agent)
    with torch.no_grad():
        y = b.r + 0.9 * ref.critic_target(b.s2, ref.actor_target(b.s2))
    ref.critic_opt.zero_grad()
    ((ref.critic(b.s, b.a) - y) ** 2).mean().backward()
    ref.critic_opt.step()
    critic_grad = [p.grad.clone() for p in ref.critic.parameters()]  # type: ignore[union-attr]
    pi = ref.actor(b.s)
    actor_loss = -ref.critic(b.s, pi).mean() + 0.5 * (pi**2).mean()
    actor_grad = torch.autograd.grad(actor_loss, list(ref.actor.parameters()))

    ddpg_update(agent, b, gamma=0.9, tau=0.1, action_l2=0.5, update_targets=False)
    for p, g in zip(agent.actor.parameters(), actor_grad, strict=True):
        torch.testing.assert_close(p.grad, g, rtol=0, atol=0)
    for p, g in zip(agent.critic.parameters(), critic_grad, strict=True):  # nothing added
        torch.testing.assert_close(p.grad, g, rtol=0, atol=0)
    assert all(p.requires_grad for p in agent.critic.parameters())


def test_numpy_actor_equals_the_torch_actor_to_float32_rounding() -> None:
    torch.manual_seed(3)
    actor = Actor(28, 4, (64, 32))
    with torch.no_grad():  # LayerNorm gains and shifts away from 1 and 0
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    s = (torch.randn(500, 28) * 2).clamp(-5, 5)
    with torch.no_grad():
        ref = actor(s).numpy()
    mu = NumpyActor.of(actor)
    np.testing.assert_allclose(mu(s.numpy()), ref, rtol=0, atol=2e-6)
    np.testing.assert_allclose(mu(s[0].numpy()), ref[0], rtol=0, atol=2e-6)  # one state
    # from the flat vector the collectors receive (parameters() order)
    flat = NumpyActor(28, 4, (64, 32))
    flat.load(torch.nn.utils.parameters_to_vector(actor.parameters()).detach().numpy())
    np.testing.assert_array_equal(flat(s.numpy()), mu(s.numpy()))
    with torch.no_grad():  # a copy: later changes to the torch actor do not reach it
        actor.net[0].weight.mul_(-1.0)
    np.testing.assert_allclose(mu(s.numpy()), ref, rtol=0, atol=2e-6)
    assert np.abs(NumpyActor.of(actor)(s.numpy()) - ref).max() > 0.1
    with pytest.raises(ValueError, match=r"shape \(3,\), expected \(4260,\)"):
        flat.load(np.zeros(3, np.float32))


@pytest.mark.parametrize("target_every", ["update", "cycle"])
def test_a_cycle_is_its_updates_in_order_then_the_polyak_step(target_every: str) -> None:
    """Oracle: ddpg_update on each minibatch in turn and polyak, the Polyak step after
    each (``update``) or once at the end (``cycle``)."""
    from esdrl.rl.ddpg import ddpg_cycle

    torch.manual_seed(4)
    agent = DDPGAgent.create(6, 2, hidden=(16, 16), actor_lr=1e-3, critic_lr=1e-3)
    batches = [Batch(torch.randn(32, 6), torch.rand(32, 2) * 2 - 1, torch.randn(32),
                     torch.randn(32, 6), torch.zeros(32), torch.rand(32))  # m-step discounts
               for _ in range(5)]
    ref = copy.deepcopy(agent)
    kw = dict(gamma=0.9, tau=0.1, action_l2=0.5, target_clip=(-3.0, 3.0))
    expected = [ddpg_update(ref, b, **kw, update_targets=target_every == "update")  # type: ignore[arg-type]
                for b in batches]
    if target_every == "cycle":
        polyak(ref.actor_target, ref.actor, 0.1)
        polyak(ref.critic_target, ref.critic, 0.1)
    got = ddpg_cycle(agent, batches, **kw, target_every=target_every)  # type: ignore[arg-type]
    assert got == expected
    for name, module in ref.modules().items():
        for p, q in zip(module.parameters(), agent.modules()[name].parameters(), strict=True):
            torch.testing.assert_close(q, p, rtol=0, atol=0)
    assert ddpg_cycle(agent, [], **kw) == []  # type: ignore[arg-type]


def test_polyak_is_the_convex_combination() -> None:
    a, b = torch.nn.Linear(3, 3), torch.nn.Linear(3, 3)
    wa, wb = a.weight.detach().clone(), b.weight.detach().clone()
    polyak(a, b, 0.25)
    torch.testing.assert_close(a.weight.detach(), 0.25 * wb + 0.75 * wa)


# -- replay and hindsight relabelling ---------------------------------------------------
def _fill_replay(env_id: str, n_episodes: int = 4) -> tuple[EpisodeReplay, gym.Env]:  # type: ignore[type-arg]
    env = gym.make(env_id)
    rb = EpisodeReplay(capacity_episodes=10, horizon=50, obs_dim=25, goal_dim=3, act_dim=4)
    rng = np.random.default_rng(0)
    for k in range(n_episodes):
        obs, _ = env.reset(seed=k)
        ep = {"o": np.zeros((1, 51, 25)), "ag": np.zeros((1, 51, 3)), "g": np.zeros((1, 50, 3)),
              "a": np.zeros((1, 50, 4)), "d1": np.zeros((1, 50))}
        for t in range(50):
            ep["o"][0, t], ep["ag"][0, t], ep["g"][0, t] = (
                obs["observation"], obs["achieved_goal"], obs["desired_goal"])
            a = rng.uniform(-1, 1, 4)
            ep["a"][0, t] = a
            obs, _, _, _, info = env.step(a)
            ep["d1"][0, t] = info["d1"]
        ep["o"][0, 50], ep["ag"][0, 50] = obs["observation"], obs["achieved_goal"]
        rb.add(ep)
    return rb, env


def test_her_goals_are_future_achieved_goals_and_rewards_are_recomputed() -> None:
    rb, env = _fill_replay("esdrl/FetchPush-v0")
    rng = np.random.default_rng(1)
    b = rb.sample(2000, rng, env.unwrapped.compute_reward, her_ratio=0.8)  # type: ignore[attr-defined]
    ag_all = rb.ag[: rb.size]
    relabelled = 0
    for o, g, r, o2 in zip(b["o"], b["g"], b["r"], b["o2"], strict=True):
        ep = int(np.flatnonzero((rb.o[: rb.size] == o).all(axis=2).any(axis=1))[0])
        t = int(np.flatnonzero((rb.o[ep] == o).all(axis=1))[0])
        if not np.array_equal(g, rb.g[ep, t]):
            relabelled += 1
            # the new goal is achieved later in the same episode
            assert any(np.array_equal(g, ag_all[ep, tf]) for tf in range(t + 1, 51))
        np.testing.assert_array_equal(o2, rb.o[ep, t + 1])
        d2 = np.linalg.norm(rb.ag[ep, t + 1].astype(np.float64) - g)
        assert r == pytest.approx(-rb.d1[ep, t] - d2 + 2 * (d2 <= 0.05), abs=1e-5)
    assert 0.7 < relabelled / len(b["g"]) < 0.85


def test_without_her_the_stored_goal_is_kept() -> None:
    rb, env = _fill_replay("esdrl/FetchPush-v0", 2)
    b = rb.sample(500, np.random.default_rng(0), env.unwrapped.compute_reward, 0.0)  # type: ignore[attr-defined]
    stored = {tuple(g) for g in rb.g[: rb.size].reshape(-1, 3)}
    assert all(tuple(g) in stored for g in b["g"])


# -- determinism, checkpoints, resume ---------------------------------------------------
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


# -- starting a run from another run's networks (fine-tuning) ----------------------------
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


# -- loading is strict and pickle-free ------------------------------------------------------
@pytest.fixture(scope="module")
def policy_dir(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    d = tmp_path_factory.mktemp("policy")
    train(tiny(n_epochs=1), d, progress=False)
    return d


def test_loaded_policy_acts_like_the_trained_actor(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    env = gym.make("esdrl/FetchPush-v0")
    obs, _ = env.reset(seed=0)
    a = pi(obs)
    assert a.shape == (4,) and np.all(np.abs(a) <= 1)
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    np.testing.assert_allclose(pi(batch)[0], a, atol=1e-6)
    assert pi.meta["epochs"] == 1 and pi.meta["config"]["preset"] == "fast"


def _copy(src: pathlib.Path, dst: pathlib.Path) -> pathlib.Path:
    dst.mkdir()
    for name in ("policy.json", "policy.safetensors"):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def test_truncated_weights_fail_with_a_clear_error(policy_dir: pathlib.Path,
                                                    tmp_path: pathlib.Path) -> None:
    d = _copy(policy_dir, tmp_path / "p")
    data = (d / "policy.safetensors").read_bytes()
    (d / "policy.safetensors").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"policy\.safetensors"):
        load_policy(d)


def test_bfloat16_weights_are_refused_naming_the_file(policy_dir: pathlib.Path,
                                                       tmp_path: pathlib.Path) -> None:
    """A policy is read as numpy arrays, and numpy has no bfloat16: a clear error, not a
    traceback, even with a matching checksum."""
    import hashlib

    from safetensors.torch import load_file, save_file

    d = _copy(policy_dir, tmp_path / "p")
    w = d / "policy.safetensors"
    save_file({k: v.to(torch.bfloat16) for k, v in load_file(str(w)).items()}, str(w))
    meta = json.loads((d / "policy.json").read_text())
    meta["weights_sha256"] = hashlib.sha256(w.read_bytes()).hexdigest()
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match=r"policy\.safetensors: not a readable.*bfloat16"):
        load_policy(d)


def test_corrupt_json_fails_with_a_clear_error(policy_dir: pathlib.Path,
                                               tmp_path: pathlib.Path) -> None:
    d = _copy(policy_dir, tmp_path / "p")
    (d / "policy.json").write_text('{"format": "esdrl-policy/1", "env_')
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(d)


def test_size_mismatch_names_the_sizes(policy_dir: pathlib.Path, tmp_path: pathlib.Path) -> None:
    d = _copy(policy_dir, tmp_path / "p")
    meta = json.loads((d / "policy.json").read_text())
    meta["obs_dim"] = 24
    (d / "policy.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="obs 24"):
        load_policy(d)


def test_task_mismatch_names_both_tasks(policy_dir: pathlib.Path) -> None:
    with pytest.raises(CheckpointError, match=r"FetchPush-v0.*FetchPickAndPlace-v0"):
        load_policy(policy_dir, env_id="esdrl/FetchPickAndPlace-v0")


def test_observation_of_the_wrong_size_is_rejected(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    with pytest.raises(ValueError, match="observation size 25"):
        pi({"observation": np.zeros(10), "desired_goal": np.zeros(3)})


def test_no_pickle_in_any_load_path() -> None:
    """No unrestricted unpickling anywhere: the one torch.load (SB3 weights) is
    ``weights_only=True``, PyTorch's allow-list loader."""
    offenders = []
    for path in SRC.rglob("*.py"):
        text = path.read_text()
        if re.search(r"pickle\.loads?\(|pickle\.Unpickler|np\.load\(|allow_pickle=True", text):
            offenders.append(path.name)
        for call in re.findall(r"torch\.load\(.*", text):
            if "weights_only=True" not in call:
                offenders.append(f"{path.name}: {call}")
    assert not offenders


def test_config_validation_names_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"gamma=1\.5"):
        TrainConfig(gamma=1.5)
    with pytest.raises(ValueError, match=r"task='stack'.*known"):
        TrainConfig(task="stack")
    with pytest.raises(ValueError, match="unknown preset 'turbo'"):
        preset("turbo")
    with pytest.raises(ValueError, match="episodes_per_epoch"):
        TrainConfig(episodes_per_epoch=3, n_envs=2)


# -- CLI ----------------------------------------------------------------------------------
def _esdrl(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``esdrl ARGS`` in this process (the entry point as a process: tests/test_install.py,
    tests/test_faults.py): the exit code, stdout and stderr. An exception escaping
    ``main`` fails the test, so "no traceback" is what it checks."""
    from esdrl.cli import main

    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as e:  # argparse's own errors
        code = int(e.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_train_then_eval_json(tmp_path: pathlib.Path,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    sets = ["--set", "episodes_per_epoch=2", "--set", "updates_per_cycle=2", "--set",
            "batch_size=16", "--set", "buffer_episodes=20", "--set", "eval_episodes=1"]
    code, _, err = _esdrl(capsys, "train", "push", "--preset", "fast", "--out", str(out),
                          "--epochs", "1", "--no-progress", *sets)
    assert code == 0, err
    code, stdout, err = _esdrl(capsys, "eval", str(out), "--episodes", "3", "--json")
    assert code == 0, err
    res = json.loads(stdout.strip().splitlines()[-1])
    assert res["episodes"] == 3 and 0.0 <= res["success_rate"] <= 1.0
    assert "mean_final_d2" in res


def test_cli_errors_are_one_line_not_tracebacks(tmp_path: pathlib.Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _esdrl(capsys, "eval", str(tmp_path / "missing"))
    assert code == 2 and "missing': no loader takes it" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    code, _, err = _esdrl(capsys, "train", "push", "--out", str(tmp_path / "x"), "--set",
                          "gamma=2")
    assert code == 2 and "gamma=2.0" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()  # refused before anything is written


def test_policy_acts_like_the_float32_torch_actor(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    env = gym.make("esdrl/FetchPush-v0")
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=5)
    for _ in range(30):
        with torch.inference_mode():
            ref = pi.actor(torch.from_numpy(pi.state(obs))).numpy()
        np.testing.assert_allclose(pi(obs), ref, atol=1e-5)
        obs, *_ = env.step(rng.uniform(-1, 1, 4))


def _rollout_obs(pi: Any, n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """n observations of push episodes driven by ``pi`` and, every third step, at random."""
    env = gym.make("esdrl/FetchPush-v0")
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    seen: list[dict[str, np.ndarray]] = []
    for t in range(n):
        seen.append(obs)
        obs, *_ = env.step(pi(obs) if t % 3 else rng.uniform(-1, 1, 4))
        if t % 40 == 39:
            obs, _ = env.reset(seed=seed + t)
    return {k: np.stack([o[k] for o in seen]) for k in ("observation", "desired_goal",
                                                        "achieved_goal")}


@pytest.mark.parametrize("which", ["trained here", "shipped push"])
def test_policy_actions_are_the_float64_actor_rounded_to_float32(
    policy_dir: pathlib.Path, which: str,
) -> None:
    from esdrl.rl import pretrained_policy

    pi = load_policy(policy_dir) if which == "trained here" else pretrained_policy("push")
    obs = _rollout_obs(pi, 120)
    s = pi.state(obs)
    actor64 = copy.deepcopy(pi.actor).double()  # the oracle: torch, in float64
    with torch.inference_mode():
        ref = actor64(torch.from_numpy(s.astype(np.float64))).numpy()
    a = np.stack([pi({k: v[i] for k, v in obs.items()}) for i in range(len(s))])
    assert a.dtype == np.float32
    # At most one float32 ulp from the float64 network, and almost always its rounding.
    assert np.all(np.abs(a - ref) <= np.spacing(np.abs(ref).astype(np.float32)))
    assert np.mean(a == ref.astype(np.float32)) >= 0.99


def test_batched_calls_return_the_bits_of_single_calls(policy_dir: pathlib.Path) -> None:
    pi = load_policy(policy_dir)
    obs = _rollout_obs(pi, 37)  # more than two chunks of FixedOrderMLP.CHUNK, not a multiple
    single = np.stack([pi({k: v[i] for k, v in obs.items()}) for i in range(37)])
    assert pi(obs).tobytes() == single.tobytes()
    grid = {k: v[:36].reshape(6, 6, -1) for k, v in obs.items()}
    assert pi(grid).shape == (6, 6, 4)
    assert pi(grid).reshape(36, 4).tobytes() == single[:36].tobytes()


@pytest.mark.parametrize("hidden", [(256, 256), (7,), (5, 9, 3)])
def test_actor_shapes_are_the_torch_actors_state_dict(hidden: tuple[int, ...]) -> None:
    from esdrl.rl.policy import actor_shapes

    sd = Actor(28, 4, hidden).state_dict()
    assert actor_shapes(28, 4, hidden) == {k: tuple(v.shape) for k, v in sd.items()}


@pytest.mark.parametrize("which", ["trained here", "shipped pick-and-place"])
def test_loading_without_torch_gives_the_bits_of_the_torch_loaded_actor(
    policy_dir: pathlib.Path, which: str,
) -> None:
    """load_policy reads numpy arrays; the oracle reads the same file into a torch Actor
    (safetensors.torch) and builds the fixed-order network from its parameters."""
    from esdrl.rl.checkpoint import load_tensors
    from esdrl.rl.policy import FixedOrderMLP
    from esdrl.rl.pretrained import pretrained_dir

    d = policy_dir if which == "trained here" else pretrained_dir("pick-and-place")
    pi = load_policy(d)
    actor = Actor(pi.obs_dim + pi.goal_dim, pi.act_dim, tuple(pi.meta["hidden"]))
    actor.load_state_dict(load_tensors(d / "policy.safetensors"), strict=True)
    oracle = FixedOrderMLP.from_actor(actor)
    s = pi.state(_rollout_obs(pi, 40))
    assert pi.mlp(s).tobytes() == oracle(s).tobytes()
    for k, v in actor.state_dict().items():  # the lazily built module has the same weights
        assert torch.equal(pi.actor.state_dict()[k], v)


def test_loading_a_policy_and_running_an_episode_job_leaves_torch_out() -> None:
    """What an atlas or reproduce worker does (load a shipped policy, run an ES-DRL episode)
    does not import torch, so each worker's start does not pay for it."""
    from test_collector import torch_modules_after  # tests/ is on sys.path

    code = (
        "from esdrl.control import ESParams\n"
        "from esdrl.experiments.episode import EnvSpec\n"
        "from esdrl.experiments.jobs import EpisodeJob, PolicyRef, run_job\n"
        "from esdrl.rl.pretrained import pretrained_dir\n"
        "ref = PolicyRef(task='push', path=str(pretrained_dir('push')), sha256='x')\n"
        "job = EpisodeJob(experiment='T', variant='push', task='push',\n"
        "    env=EnvSpec('esdrl/FetchPush-v0', horizon=20), controller='es-drl', seed=0,\n"
        "    params=ESParams(), reacquire_after=None, policy=ref, settings_version='t')\n"
        "assert run_job(job)['final_d2'] >= 0\n"
    )
    assert torch_modules_after(code) == []


def test_fixed_tanh_is_within_4_ulps_of_libm_and_exact_at_the_ends() -> None:
    import math

    from esdrl.rl.policy import fixed_tanh

    x = np.concatenate([np.linspace(-25, 25, 20001), np.geomspace(1e-300, 3, 2000),
                        -np.geomspace(1e-12, 3, 500)]).tolist()
    ours = np.array([fixed_tanh(v) for v in x])
    libm = np.array([math.tanh(v) for v in x])
    assert np.all(np.abs(ours - libm) <= 4 * np.spacing(np.abs(libm)))
    assert np.all(np.diff(ours[:20001]) >= 0)  # monotone on the grid
    assert fixed_tanh(30.0) == 1.0 and fixed_tanh(-30.0) == -1.0
    assert math.copysign(1.0, fixed_tanh(-0.0)) == -1.0 and fixed_tanh(1e-300) == 1e-300
    assert math.isnan(fixed_tanh(math.nan))


#: Emulated CPUs: the kernels each library would pick on an AVX2 machine and on an SSE4.2
#: one, forced by the libraries' own dispatch overrides (each a ceiling or a kernel this
#: CPU can run: the AVX2 one only where the CPU has AVX2 and FMA).
EMULATED_CPUS = {
    "avx2": {"OPENBLAS_CORETYPE": "Haswell", "NPY_DISABLE_CPU_FEATURES": "X86_V4",
             "ATEN_CPU_CAPABILITY": "avx2", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
             "DNNL_MAX_CPU_ISA": "AVX2"},
    "sse": {"OPENBLAS_CORETYPE": "Nehalem", "NPY_DISABLE_CPU_FEATURES": "X86_V3,X86_V4",
            "ATEN_CPU_CAPABILITY": "default", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2",
            "DNNL_MAX_CPU_ISA": "SSE41", "MKL_CBWR": "COMPATIBLE",
            "GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX512F"},
}

_DIGESTS = """
import hashlib, json, sys
import numpy as np
from esdrl.rl.pretrained import pretrained_policy
from esdrl.rl.sb3 import SB3Policy

def digests(path):
    d = np.load(path)
    obs = {k: d[k] for k in ("observation", "desired_goal", "achieved_goal")}
    each = [{k: v[i] for k, v in obs.items()} for i in range(len(d["observation"]))]
    pi = pretrained_policy("push")
    one = lambda f: np.stack([f(o) for o in each])
    sb3 = SB3Policy({k: d[k] for k in d.files if k.startswith("actor.")})
    w1 = pi.actor.net[0].weight.detach().numpy().T.copy()
    blas32 = np.stack([pi.state(o) @ w1 for o in each])  # the old float32 forward's sgemv
    h = lambda a: hashlib.sha256(a.tobytes()).hexdigest()
    return {"policy": h(one(pi)), "batched": h(pi(obs)), "sb3": h(one(sb3)),
            "sb3_batched": h(sb3(obs)), "float32_blas": h(blas32)}

if __name__ == "__main__":
    print(json.dumps(digests(sys.argv[1])))
"""


def test_actions_are_the_same_bits_under_every_emulated_cpu(tmp_path: pathlib.Path) -> None:
    """Policy and SB3Policy actions, single and batched, compared byte for byte between
    this process and subprocesses whose numpy, OpenBLAS, torch, MKL and oneDNN are forced
    to other kernels; the first layer's float32 BLAS product is the control that shows
    the forcing takes effect."""
    import platform

    from esdrl.experiments.machine import DISPATCH_ENV, cpu_info, numpy_blas
    from esdrl.rl import pretrained_policy

    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("the emulated kernels are x86's")
    flags = cpu_info()["flags"]
    emulated = {k: v for k, v in EMULATED_CPUS.items()
                if k != "avx2" or (flags["avx2"] and flags["fma"])}
    rng = np.random.default_rng(3)
    obs = _rollout_obs(pretrained_policy("push"), 24, seed=11)
    sizes = [31, 64, 64, 4]  # an SB3 TD3 actor: Linear/ReLU/Linear/ReLU/Linear, tanh
    sb3 = {}
    for i, (n_in, n_out) in enumerate(itertools.pairwise(sizes)):
        sb3[f"actor.mu.{2 * i}.weight"] = rng.normal(0, n_in**-0.5, (n_out, n_in))
        sb3[f"actor.mu.{2 * i}.bias"] = rng.normal(0, 0.1, n_out)
    data = tmp_path / "obs.npz"
    np.savez(data, **obs, **{k: v.astype(np.float32) for k, v in sb3.items()})
    script = tmp_path / "digests.py"
    script.write_text(_DIGESTS)
    clean = {k: v for k, v in os.environ.items() if k not in DISPATCH_ENV}
    procs = {name: subprocess.Popen([sys.executable, str(script), str(data)],
                                    env={**clean, **over}, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
             for name, over in emulated.items()}
    ns: dict[str, Any] = {}
    exec(compile(_DIGESTS, "digests", "exec"), ns)  # the same code, in this process
    got = {"native": ns["digests"](data)}
    for name, p in procs.items():
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-2000:]
        got[name] = json.loads(out.strip().splitlines()[-1])
    for key in ("policy", "batched", "sb3", "sb3_batched"):
        assert {g[key] for g in got.values()} == {got["native"][key]}, (key, got)
    assert got["native"]["policy"] == got["native"]["batched"]
    if numpy_blas()["openblas_core"] is not None:  # the control: OpenBLAS kernels moved
        assert len({g["float32_blas"] for g in got.values()}) > 1, got


def test_ladder_measures_each_rung_on_episodes_its_selection_did_not_see(
    tmp_path: pathlib.Path,
) -> None:
    from esdrl.rl.evaluate import evaluate_policy
    from esdrl.rl.ladder import make_ladder

    Trainer(tiny(), tmp_path / "run", snapshot_every=1).run(progress=False)
    rungs = make_ladder(tmp_path / "run", tmp_path / "ladder", targets=(0.3, 0.9),
                        select_episodes=2, select_seed=1, episodes=3, eval_seed=0,
                        train_command="esdrl train push ...", log=lambda _: None)
    assert [r.name for r in rungs] == ["push-30", "push-90"]
    for r in rungs:
        d = tmp_path / "ladder" / r.name
        rec = json.loads((d / "rung.json").read_text())
        assert rec["selection"]["seed"] == 1 and rec["eval_seed"] == 0
        # the stated success is the held-out measurement, reproducible with `esdrl eval`
        again = evaluate_policy(load_policy(d), episodes=3, seed=0)
        assert rec["success"] == again.success_rate
        assert "esdrl train push ..." in (d / "README.md").read_text()
    with pytest.raises(ValueError, match="select_seed and eval_seed must differ"):
        make_ladder(tmp_path / "run", tmp_path / "x", select_seed=0, eval_seed=0)


def test_run_comparison_figure_is_written_and_cut_at_max_steps(tmp_path: pathlib.Path) -> None:
    from esdrl.rl.plots import plot_run_comparison

    rows = [{"env_steps": 5000 * (i + 1), "success_rate": 0.1 * i, "q_mean": 2.0 * i}
            for i in range(6)]
    out = tmp_path / "ablation.png"
    plot_run_comparison({"a": rows, "b": rows[:2], "empty": rows[5:]}, out, max_steps=20000)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*tmp*"))
