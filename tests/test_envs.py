"""esdrl Fetch tasks: same physics and observation as stock, the paper's reward, contact."""

from __future__ import annotations

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import pytest

import esdrl
from esdrl.envs import TASKS, paper_reward

gym.register_envs(gymnasium_robotics)

STOCK = {"esdrl/FetchPush-v0": "FetchPush-v4", "esdrl/FetchPickAndPlace-v0": "FetchPickAndPlace-v4"}


@pytest.mark.parametrize("env_id", list(STOCK))
def test_observation_equals_stock_for_same_seed_and_actions(env_id: str) -> None:
    ours, stock = gym.make(env_id), gym.make(STOCK[env_id])
    rng = np.random.default_rng(7)
    worst = 0.0
    for episode in range(4):
        oa, _ = stock.reset(seed=100 + episode)
        ob, _ = ours.reset(seed=100 + episode)
        for key in oa:
            worst = max(worst, float(np.abs(oa[key] - ob[key]).max()))
        for _ in range(50):
            action = rng.uniform(-1.2, 1.2, size=4)  # out-of-range values exercise the clip
            if episode % 2:
                action = action.astype(np.float32)  # as a torch policy would give
            oa, *_ = stock.step(action)
            ob, *_ = ours.step(action)
            for key in oa:
                worst = max(worst, float(np.abs(oa[key] - ob[key]).max()))
    assert worst <= 1e-12


@pytest.mark.parametrize("env_id", list(STOCK))
def test_spaces_are_the_stock_spaces(env_id: str) -> None:
    ours, stock = gym.make(env_id), gym.make(STOCK[env_id])
    assert ours.observation_space == stock.observation_space
    assert ours.action_space == stock.action_space
    assert ours.observation_space["observation"].shape == (25,)
    assert ours.spec is not None and ours.spec.max_episode_steps == 50


def test_paper_reward_formula() -> None:
    assert paper_reward(0.1, 0.2) == pytest.approx(-0.3)
    assert paper_reward(0.1, 0.05) == pytest.approx(2.0 - 0.15)  # boundary counts as success
    assert paper_reward(0.0, 0.0500001) == pytest.approx(-0.0500001)


@pytest.mark.parametrize("env_id", list(STOCK))
def test_step_reward_and_compute_reward_agree_single_and_batched(env_id: str) -> None:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    ags, dgs, infos, rewards = [], [], [], []
    for _ in range(40):
        obs, r, terminated, _, info = env.step(rng.uniform(-1, 1, 4))
        assert not terminated
        ee, obj, g = obs["observation"][:3], obs["achieved_goal"], obs["desired_goal"]
        d1, d2 = np.linalg.norm(ee - obj), np.linalg.norm(obj - g)
        assert info["d1"] == pytest.approx(d1, abs=1e-12)
        assert info["d2"] == pytest.approx(d2, abs=1e-12)
        assert r == pytest.approx(-d1 - d2 + 2.0 * (d2 <= 0.05), abs=1e-12)
        assert info["is_success"] == float(d2 <= 0.05)
        assert env.unwrapped.compute_reward(obj, g, info) == pytest.approx(r, abs=1e-12)
        ags.append(obj)
        dgs.append(g)
        infos.append(info)
        rewards.append(r)
    ag, dg = np.array(ags), np.array(dgs)
    u = env.unwrapped
    batch_list = u.compute_reward(ag, dg, infos)  # a sequence of info dicts (SB3 HER style)
    batch_dict = u.compute_reward(ag, dg, {"d1": np.array([i["d1"] for i in infos])})
    np.testing.assert_allclose(batch_list, rewards, atol=1e-12)
    np.testing.assert_allclose(batch_dict, rewards, atol=1e-12)
    # Relabelling with the achieved goal itself: d2 = 0, so r = -d1 + 2.
    relabelled = u.compute_reward(ag, ag.copy(), infos)
    np.testing.assert_allclose(relabelled, [2.0 - i["d1"] for i in infos], atol=1e-12)


def test_compute_reward_without_d1_is_a_clear_error() -> None:
    env = gym.make("esdrl/FetchPush-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="d1"):
        env.unwrapped.compute_reward(np.zeros(3), np.ones(3), {})


def test_wrong_action_shape_is_a_clear_error() -> None:
    env = gym.make("esdrl/FetchPush-v0", disable_env_checker=True)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))


def _finger_block_gap_x(u: gym.Env) -> float:  # type: ignore[type-arg]
    """Independent oracle: the gap along +x between the finger boxes' front faces and the
    block's back face, from the geoms' world poses and sizes (all near axis-aligned here).

    (``mj_geomDistance`` was tried first: it now and then returns 0 for boxes 3 cm apart.)
    """
    m, d = u.model, u.data  # type: ignore[attr-defined]

    def x_extent(g: int) -> tuple[float, float]:
        half = np.abs(d.geom_xmat[g].reshape(3, 3)) @ m.geom_size[g]
        return d.geom_xpos[g][0] - half[0], d.geom_xpos[g][0] + half[0]

    block_back = x_extent(u._obj_geom)[0]  # type: ignore[attr-defined]
    finger_front = max(x_extent(int(g))[1] for g in u._finger_geoms)  # type: ignore[attr-defined]
    return float(block_back - finger_front)


def _goto(env: gym.Env, obs: dict, target: np.ndarray, steps: int, grip: float = -1.0):  # type: ignore[type-arg]
    info: dict = {}  # type: ignore[type-arg]
    for _ in range(steps):
        a = np.append(np.clip((target - obs["observation"][:3]) / 0.05, -1, 1), grip)
        obs, _, _, _, info = env.step(a)
        if np.abs(target - obs["observation"][:3]).max() < 0.004:
            break
    return obs, info


def test_contact_turns_on_at_the_touching_step_and_off_when_backing_away() -> None:
    env = gym.make("esdrl/FetchPush-v0", max_episode_steps=300)
    obs, info = env.reset(seed=1)
    assert not info["contact"]
    block = obs["observation"][3:6].copy()
    obs, info = _goto(env, obs, block + [-0.1, 0, 0.1], 40)
    obs, info = _goto(env, obs, block + [-0.1, 0, 0.0], 40)
    assert not info["contact"]
    flags, dists = [], []
    for _ in range(15):  # creep toward the block, 1 cm a step
        obs, _, _, _, info = env.step(np.array([0.2, 0.0, 0.0, 0.0]))
        flags.append(info["contact"])
        dists.append(_finger_block_gap_x(env.unwrapped))
    first = flags.index(True)
    assert first > 0 and not any(flags[:first])
    # MuJoCo keeps a contact once the gap is below the geoms' margin (gripper: 0.001 m):
    # every step before the switch was farther than that, the switching step is within it.
    assert min(dists[:first]) > 0.001
    assert dists[first] < 0.001 + 2e-4
    for _ in range(5):  # back away
        obs, _, _, _, info = env.step(np.array([-0.5, 0.0, 0.0, 0.0]))
    assert not info["contact"]
    assert _finger_block_gap_x(env.unwrapped) > 0.01
    assert not env.unwrapped.contact_state()[0]


def test_grasp_needs_both_fingers_on_the_block() -> None:
    env = gym.make("esdrl/FetchPickAndPlace-v0", max_episode_steps=300)
    obs, info = env.reset(seed=2)
    block = obs["observation"][3:6].copy()
    obs, info = _goto(env, obs, block + [0, 0, 0.1], 40, grip=1.0)  # open above the block
    obs, info = _goto(env, obs, block + [0, 0, 0.0], 40, grip=1.0)  # lower around it
    assert not info["grasp"]
    for _ in range(10):  # close
        obs, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, -1.0]))
    assert info["grasp"] and info["contact"]
    z0 = obs["achieved_goal"][2]
    obs, info = _goto(env, obs, obs["observation"][:3] + [0, 0, 0.1], 20, grip=-1.0)
    assert info["grasp"] and obs["achieved_goal"][2] > z0 + 0.05  # lifted, so really held
    for _ in range(10):  # open: the block drops, the grasp is gone
        obs, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, 1.0]))
    assert not info["grasp"]


def test_reset_info_carries_the_step_keys() -> None:
    env = gym.make("esdrl/FetchPush-v0")
    _, info = env.reset(seed=0)
    assert {"d1", "d2", "is_success", "contact", "grasp"} <= set(info)


def test_seeded_reset_is_repeatable() -> None:
    a, b = gym.make("esdrl/FetchPickAndPlace-v0"), gym.make("esdrl/FetchPickAndPlace-v0")
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    for key in oa:
        np.testing.assert_array_equal(oa[key], ob[key])


def test_headless_rgb_render() -> None:
    env = gym.make("esdrl/FetchPush-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.shape == (120, 160, 3)
    assert frame.std() > 5  # a scene, not a blank buffer
    env.close()


def test_tasks_table_matches_registry() -> None:
    assert esdrl.envs.TASKS is TASKS
    for env_id in TASKS.values():
        assert env_id in gym.registry
