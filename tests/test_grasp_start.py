"""Grasped starts for pick-and-place training (``esdrl.envs.grasp_start``): the block is
held, the draw has its own stream, p = 0 is the stock task, and only training uses it."""

from __future__ import annotations

import pathlib
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import esdrl  # noqa: F401  (registers the envs)
from esdrl.envs.grasp_start import GraspedStart
from esdrl.envs.randomize import DomainRandomization
from esdrl.rl import TrainConfig, preset
from esdrl.rl.train import Trainer

PNP = "esdrl/FetchPickAndPlace-v0"
TABLE_BLOCK_Z = 0.425  # a block at rest on the table (its centre, m)


def _rel(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Block position relative to the grip site (observation[6:9] of a Fetch task)."""
    return np.asarray(obs["observation"][6:9])


def test_a_grasped_start_holds_the_block_while_the_arm_lifts_and_moves() -> None:
    env = GraspedStart(gym.make(PNP), 1.0)
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert info["grasped_start"] and info["grasp"], seed
        assert np.linalg.norm(_rel(obs)) < 0.02, (seed, _rel(obs))
        assert obs["achieved_goal"][2] > TABLE_BLOCK_Z + 0.05  # in the air, in the gripper
        for _ in range(10):
            obs, *_ = env.step(np.array([0.3, -0.3, 0.5, -1.0]))
        assert np.linalg.norm(_rel(obs)) < 0.02, (seed, _rel(obs))
    env.close()


def test_opening_the_fingers_drops_the_block() -> None:
    """The grasp is physical, not a weld: released, the block falls."""
    env = GraspedStart(gym.make(PNP), 1.0)
    obs, _ = env.reset(seed=0)
    z0 = obs["achieved_goal"][2]
    for _ in range(15):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert obs["achieved_goal"][2] < z0 - 0.05
    env.close()


def test_p_zero_is_the_stock_task_bit_for_bit() -> None:
    wrapped, plain = GraspedStart(gym.make(PNP), 0.0), gym.make(PNP)
    rng = np.random.default_rng(0)
    for seed in range(3):
        a, info = wrapped.reset(seed=seed)
        b, _ = plain.reset(seed=seed)
        assert info["grasped_start"] is False
        for _ in range(10):
            for k in a:
                np.testing.assert_array_equal(a[k], b[k])
            act = rng.uniform(-1, 1, 4)
            a, b = wrapped.step(act)[0], plain.step(act)[0]
    wrapped.close()
    plain.close()


def test_the_draw_has_its_own_stream_and_leaves_the_others_alone() -> None:
    """About p of the seeds start grasped, each seed always the same way; the goal and the
    domain randomisation's values are those of the env without the wrapper."""
    spec = "mass=1:30,gain=0.1:1"
    env = GraspedStart(DomainRandomization(gym.make(PNP), spec), 0.5)
    ref = DomainRandomization(gym.make(PNP), spec)
    grasped = []
    for seed in range(200):
        obs, info = env.reset(seed=seed)
        r_obs, r_info = ref.reset(seed=seed)
        assert info["randomization"] == r_info["randomization"]
        np.testing.assert_array_equal(obs["desired_goal"], r_obs["desired_goal"])
        if not info["grasped_start"]:
            np.testing.assert_array_equal(obs["observation"], r_obs["observation"])
        grasped.append(info["grasped_start"])
    # Binomial(200, 0.5): P(outside 70-130) < 1e-5.
    assert 70 <= sum(grasped) <= 130
    again = [env.reset(seed=s)[1]["grasped_start"] for s in range(20)]
    assert again == grasped[:20]
    env.close()
    ref.close()


@pytest.mark.parametrize("p", [-0.1, 1.5, float("nan"), True, "0.5"])
def test_a_bad_probability_is_refused_naming_it(p: Any) -> None:
    with pytest.raises(ValueError, match=r"GraspedStart p=.*must be a number in \[0, 1\]"):
        GraspedStart(gym.make(PNP), p)
    with pytest.raises(ValueError, match=r"grasp_start=.*must be a number in \[0, 1\]"):
        preset("fast", "pick-and-place", grasp_start=p)


def test_push_has_no_grasp_to_start_from() -> None:
    with pytest.raises(ValueError, match="pick-and-place"):
        GraspedStart(gym.make("esdrl/FetchPush-v0"), 0.5)
    with pytest.raises(ValueError, match=r"TrainConfig.grasp_start=0.5: only pick-and-place"):
        preset("fast", "push", grasp_start=0.5)
    assert TrainConfig().grasp_start == 0.0


@pytest.mark.parametrize("collectors", [0, 1], ids=["in-process", "collector"])
def test_training_episodes_start_grasped_and_evaluation_starts_stock(
    tmp_path: pathlib.Path, collectors: int,
) -> None:
    """With p = 1 every stored training episode begins with the block at grip height,
    in-process and in a collector; the evaluation envs are the stock task."""
    cfg = preset("fast", "pick-and-place", n_epochs=1, episodes_per_epoch=2, n_envs=2,
                 updates_per_cycle=2, batch_size=16, buffer_episodes=10, eval_episodes=1,
                 hidden=(16, 16), grasp_start=1.0, collectors=collectors)
    with Trainer(cfg, tmp_path / "run") as t:
        t.run(progress=False)
        start_z = t.replay.ag[:2, 0, 2].copy()
        assert not any(isinstance(e, GraspedStart) for e in t.eval_envs)
    assert (start_z > TABLE_BLOCK_Z + 0.05).all(), start_z
    plain = preset("fast", "pick-and-place", n_epochs=1, episodes_per_epoch=2, n_envs=2,
                   updates_per_cycle=2, batch_size=16, buffer_episodes=10, eval_episodes=1,
                   hidden=(16, 16), collectors=collectors)
    with Trainer(plain, tmp_path / "plain") as t:
        t.run(progress=False)
        assert np.allclose(t.replay.ag[:2, 0, 2], TABLE_BLOCK_Z, atol=0.002)


def test_a_randomisation_ramp_reaches_the_dr_inside_the_grasped_starts() -> None:
    """training_envs wraps the DR inside GraspedStart; the curriculum still finds it."""
    from esdrl.rl.collector import set_randomize_widths, training_envs

    cfg = preset("fast", "pick-and-place", randomize="mass=1:30", randomize_ramp=10,
                 grasp_start=0.5, n_envs=2)
    envs = training_envs(cfg, 2)
    assert all(isinstance(e, GraspedStart) and isinstance(e.env, DomainRandomization)
               for e in envs)
    set_randomize_widths(cfg, envs, 4)
    assert [e.env.width for e in envs] == [0.4, 0.5]  # type: ignore[attr-defined]
    for e in envs:
        e.close()
