"""esdrl Fetch tasks: same physics and observation as stock, the paper's reward, contact."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import gymnasium_robotics
import mujoco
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


def _finger_block_gap_x(u: gym.Env, data: mujoco.MjData | None = None) -> float:  # type: ignore[type-arg]
    """Independent oracle: the gap along +x between the finger boxes' front faces and the
    block's back face, from the geoms' world poses and sizes (all near axis-aligned here).

    (``mj_geomDistance`` was tried first: it now and then returns 0 for boxes 3 cm apart.)
    """
    m = u.model  # type: ignore[attr-defined]
    d = u.data if data is None else data  # type: ignore[attr-defined]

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
    """The face hands out the registry's own table (not a copy), and the table names exactly
    the tasks registered under esdrl/: every other esdrl id is a scenario, and each task's id
    builds that task's env class with the stock episode length."""
    from esdrl.envs import registry

    assert esdrl.envs.TASKS is registry.TASKS
    scenarios = {s.env_id for s in registry.SCENARIOS.values()}
    assert set(TASKS.values()) == set(registry.esdrl_ids()) - scenarios
    assert not set(TASKS.values()) & scenarios
    classes = {"push": esdrl.envs.FetchPushEnv, "pick-and-place": esdrl.envs.FetchPickAndPlaceEnv}
    assert set(TASKS) == set(classes)
    for task, env_id in TASKS.items():
        spec = gym.spec(env_id)
        assert registry.load_attr(spec.entry_point, env_id) is classes[task], task
        assert spec.max_episode_steps == registry.EPISODE_STEPS


# -- contact over the whole control step ---------------------------------------------------
def _oracle_substeps(u: gym.Env, scratch: mujoco.MjData) -> tuple[list[bool], list[float]]:  # type: ignore[type-arg]
    """Independent oracle: re-step a copy of the pre-step state one substep at a time and
    record, after each, whether MuJoCo's contact list pairs the block with a gripper geom
    (geoms named by their bodies, not the env's cached sets) and the finger-block gap from
    the geoms' poses (both describe the substep's starting state)."""
    m = u.model  # type: ignore[attr-defined]
    gripper_bodies = {"robot0:gripper_link", "robot0:r_gripper_finger_link",
                      "robot0:l_gripper_finger_link"}
    block = m.geom("object0").id
    seen, gaps = [], []
    for _ in range(u.n_substeps):  # type: ignore[attr-defined]
        mujoco.mj_step(m, scratch, nstep=1)
        hit = False
        for g1, g2 in scratch.contact.geom[: scratch.ncon]:
            other = g2 if g1 == block else g1 if g2 == block else None
            if other is not None and m.body(m.geom_bodyid[other]).name in gripper_bodies:
                hit = True
        seen.append(hit)
        gaps.append(_finger_block_gap_x(u, scratch))
    return seen, gaps


def test_contact_flag_catches_a_touch_between_substeps_that_the_end_reading_misses() -> None:
    env = gym.make("esdrl/FetchPush-v0", max_episode_steps=300)
    u = env.unwrapped
    obs, _ = env.reset(seed=1)
    block = obs["observation"][3:6].copy()
    obs, _ = _goto(env, obs, block + [-0.1, 0, 0.1], 40)
    obs, _ = _goto(env, obs, block + [-0.1, 0, 0.0], 40)
    between_only = 0
    for k in range(24):  # strike at full speed, back off, repeat
        action = np.array([1.0, 0, 0, 0]) if k % 3 == 0 else np.array([-0.3, 0, 0, 0])
        u._set_action(action)  # type: ignore[attr-defined]  # step recomputes the same targets
        scratch = mujoco.MjData(u.model)  # type: ignore[attr-defined]
        mujoco.mj_copyData(scratch, u.model, u.data)  # type: ignore[attr-defined]
        obs, _, _, _, info = env.step(action)
        oracle, gaps = _oracle_substeps(u, scratch)
        scratch.qpos[u._pinned_qpos] = 0.0  # type: ignore[attr-defined]  # push pins fingers
        np.testing.assert_array_equal(scratch.qpos, u.data.qpos)  # type: ignore[attr-defined]
        assert info["contact"] == (any(oracle) or info["contact_end"])
        # geometry agrees: a contact is kept within the gripper's margin (0.001 m)
        for hit, gap in zip(oracle, gaps, strict=True):
            assert gap < 0.001 + 2e-4 if hit else gap > 0.001 - 2e-4
        if info["contact"] and not info["contact_end"]:
            between_only += 1
            assert _finger_block_gap_x(u) > 0.001  # apart again when the step ends
    assert between_only >= 1  # the case the end-of-step reading alone missed


def test_es_drl_supervisor_switches_on_the_every_substep_contact_signal() -> None:
    """The controller reads ``info["contact"]`` (switch_signal), so the new signal drives it:
    its handoffs are those of a supervisor fed ``contact`` and not those of one fed the
    end-of-step reading (a re-acquiring supervisor makes every flicker count)."""
    from esdrl.control import ESDRLController, ESParams, Supervisor

    env = gym.make("esdrl/FetchPush-v0", max_episode_steps=300)
    obs, _ = env.reset(seed=1)
    block = obs["observation"][3:6].copy()
    obs, info = _goto(env, obs, block + [-0.1, 0, 0.1], 40)
    obs, info = _goto(env, obs, block + [-0.1, 0, 0.0], 40)
    ctrl = ESDRLController(lambda o: np.zeros(4), ESParams(), task="push", reacquire_after=0)
    ctrl.reset(obs, info)
    seen, betas = [], []
    for k in range(24):  # the scripted strikes of the test above; the controller only watches
        ctrl.act(obs, info)
        seen.append(info)
        betas.append(ctrl.beta)
        obs, _, _, _, info = env.step(np.array([1.0, 0, 0, 0]) if k % 3 == 0
                                      else np.array([-0.3, 0, 0, 0]))
    new, end = Supervisor(reacquire_after=0), Supervisor(reacquire_after=0)
    beta_new = [new.update(t, inf["contact"])[0] for t, inf in enumerate(seen)]
    beta_end = [end.update(t, inf["contact_end"])[0] for t, inf in enumerate(seen)]
    assert betas == beta_new
    assert sum(beta_new) < sum(beta_end)  # ES holds on through the between-substep touches


# -- contact sensors against the Python scan (contact_sensing="scan", the reference) ------
def _scripted_push(obs: dict[str, Any], rng: np.random.Generator, mem: dict[str, Any]) -> Any:
    """Pushes the block to the goal (kept 10-15 cm inside the table's edges), then on to
    random points of the table: to the point 5.5 cm behind the block (over it when coming
    from in front, along the table else), down, then through the block at 0.3 of full
    speed; 5% random jolts and strikes."""
    o = obs["observation"]
    grip, block = o[:3], o[3:6]
    goal = mem.setdefault("goal", np.clip(obs["desired_goal"][:2], (1.15, 0.55), (1.45, 0.95)))
    if np.linalg.norm(goal - block[:2]) < 0.02:
        mem["goal"] = goal = rng.uniform((1.15, 0.55), (1.45, 0.95))
    u = (goal - block[:2]) / np.linalg.norm(goal - block[:2])
    rel = grip[:2] - block[:2]
    along = float(rel @ u)
    across = float(np.linalg.norm(rel - along * u))
    behind = block[:2] - 0.055 * u
    phase, k = mem.get("phase", 0), mem.get("k", 0) + 1
    if phase == 0:
        if along > 0.01 and grip[2] < block[2] + 0.07 and mem.get("lift", True):
            target = np.array([*grip[:2], block[2] + 0.09])
            mem["lift"] = abs(grip[2] - target[2]) > 0.015
        else:
            z = max(grip[2] - 0.03, block[2] + 0.06) if along > 0.01 else block[2]
            target = np.array([*behind, z])
            if np.abs(grip[:2] - behind).max() < 0.015 or k > 12:
                phase, k, mem["lift"] = 1, 0, True
    elif phase == 1:
        target = np.array([*behind, block[2]])
        if abs(grip[2] - block[2]) < 0.02 or k > 2:
            phase, k = 2, 0
    else:
        target = np.array([*(block[:2] + 0.02 * u), block[2]])
        if along > 0.005 or np.hypot(along, across) > 0.1:
            phase, k = 0, 0
    mem["phase"], mem["k"] = phase, k
    a = np.clip((target - grip) / 0.05 * (1.0 if phase < 2 else 0.3), -1, 1)
    if rng.uniform() < 0.05:
        a = rng.uniform(-1, 1, 3)
    return np.array([*a, rng.uniform(-1, 1)])


def _scripted_grasp(obs: dict[str, Any], rng: np.random.Generator, mem: dict[str, Any]) -> Any:
    """Over the block with the fingers open, down around it, close, carry it to the goal;
    lets go now and then (4% a step, or when it slipped) and starts over; 5% random jolts."""
    o = obs["observation"]
    grip, block, goal = o[:3], o[3:6], obs["desired_goal"]
    phase, k, fingers = mem.get("phase", 0), mem.get("k", 0), 1.0
    if phase == 0:
        target = block + [0.0, 0.0, 0.05]
        if np.abs(grip - target).max() < 0.01:
            phase = 1
    elif phase == 1:
        target = block.copy()
        if np.abs(grip - block).max() < 0.008:
            phase, k = 2, 0
    elif phase == 2:
        target, fingers, k = block.copy(), -1.0, k + 1
        if k >= 3:
            phase = 3
    else:
        target, fingers = goal.copy(), -1.0
        if np.linalg.norm(grip - block) > 0.03 or rng.uniform() < 0.04:
            phase = 0
    mem["phase"], mem["k"] = phase, k
    a = np.clip((target - grip) / 0.05, -1, 1) * (0.5 if phase == 3 else 1.0)
    if rng.uniform() < 0.05:
        a = rng.uniform(-1, 1, 3)
    return np.array([*a, fingers])


def _randomized(env_id: str, ranges: str) -> Any:
    from esdrl.envs import DomainRandomization

    return lambda **kw: DomainRandomization(gym.make(env_id, **kw), ranges)


#: case -> (env maker taking contact_sensing, scripted controller); scenario episodes are
#: cut to 100 steps (the block leaves the table or the goal is reached well before 400).
SENSING_CASES: dict[str, tuple[Any, Any]] = {
    "push": (lambda **kw: gym.make("esdrl/FetchPush-v0", **kw), _scripted_push),
    "pick-and-place": (lambda **kw: gym.make("esdrl/FetchPickAndPlace-v0", **kw),
                       _scripted_grasp),
    "push-friction-patches": (
        lambda **kw: esdrl.envs.make_scenario("push-friction-patches", max_episode_steps=100,
                                              **kw), _scripted_push),
    "push-friction-patches-circle": (
        lambda **kw: esdrl.envs.make_scenario("push-friction-patches-circle",
                                              max_episode_steps=100, **kw), _scripted_push),
    "pick-and-place-track3d": (
        lambda **kw: esdrl.envs.make_scenario("pick-and-place-track3d", max_episode_steps=100,
                                              **kw), _scripted_grasp),
    "push-randomized": (_randomized("esdrl/FetchPush-v0", "friction=0.3:3,mass=0.5:5,gain=0.5:1"),
                        _scripted_push),
    "pick-and-place-randomized": (
        _randomized("esdrl/FetchPickAndPlace-v0", "friction=0.3:3,mass=0.5:3,gain=0.5:1"),
        _scripted_grasp),
}
FLAGS = ("contact", "grasp", "contact_end", "grasp_end", "unstable")


def _bits(a: Any) -> bytes:
    return bytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())


def _sensors_against_scan(case: str, episodes: int) -> dict[str, int]:
    """Runs the case's scripted controller on the sensor env and the scan env side by side
    and asserts every step equal: each info entry (the flags, d1, d2, ...), reward,
    termination, observation and qpos/qvel, bit for bit. Returns step and flag counts."""
    make, controller = SENSING_CASES[case]
    sensors, scan = make(contact_sensing="sensors"), make(contact_sensing="scan")
    assert sensors.unwrapped.model.nsensor == 3 and scan.unwrapped.model.nsensor == 0
    counts = dict.fromkeys(("episodes", "steps", *FLAGS, "between_substeps_only"), 0)
    for seed in range(episodes):
        rng, mem = np.random.default_rng(seed), {}
        obs, info = sensors.reset(seed=seed)
        obs_ref, info_ref = scan.reset(seed=seed)
        assert info == info_ref
        done, t = False, 0
        while not done:
            action = controller(obs, rng, mem)
            obs, r, term, trunc, info = sensors.step(action)
            obs_ref, r_ref, term_ref, trunc_ref, info_ref = scan.step(action)
            t += 1
            where = f"{case}, seed {seed}, step {t}"
            assert info == info_ref, f"{where}: info differs: " + str(
                {k: (info[k], info_ref[k]) for k in info if info[k] != info_ref.get(k)})
            assert (r, term, trunc) == (r_ref, term_ref, trunc_ref), where
            for key in obs:
                assert _bits(obs[key]) == _bits(obs_ref[key]), f"{where}: obs {key} differs"
            d, d_ref = sensors.unwrapped.data, scan.unwrapped.data
            assert _bits(d.qpos) == _bits(d_ref.qpos), f"{where}: qpos differs"
            assert _bits(d.qvel) == _bits(d_ref.qvel), f"{where}: qvel differs"
            counts["steps"] += 1
            for flag in FLAGS:
                counts[flag] += bool(info[flag])
            counts["between_substeps_only"] += info["contact"] and not info["contact_end"]
            done = term or trunc
        counts["episodes"] += 1
    sensors.close()
    scan.close()
    print(f"{case}: {counts}")
    return counts


@pytest.mark.parametrize("case", list(SENSING_CASES))
def test_contact_sensors_give_the_scans_flags_and_physics_bit_for_bit(case: str) -> None:
    counts = _sensors_against_scan(case, episodes=2)
    assert counts["contact"] >= 0.3 * counts["steps"]  # the script makes contact
    assert counts["between_substeps_only"] > 0  # and touches the slow end reading misses
    if "pick" in case:
        assert counts["grasp"] >= 0.3 * counts["steps"]


@pytest.mark.slow
@pytest.mark.parametrize(("case", "episodes"), [
    ("push", 200), ("pick-and-place", 200), ("push-friction-patches", 200),
    ("push-friction-patches-circle", 200), ("pick-and-place-track3d", 50),
    ("push-randomized", 50), ("pick-and-place-randomized", 50),
])
def test_contact_sensors_equal_the_scan_over_many_scripted_episodes(
    case: str, episodes: int
) -> None:
    counts = _sensors_against_scan(case, episodes)
    assert counts["contact"] > 0.5 * counts["steps"]  # contact in most steps
    if "pick" in case:  # held: touches between substeps only come at grasping and letting go
        assert counts["grasp"] > 0.5 * counts["steps"]
        assert counts["between_substeps_only"] > 0.01 * counts["steps"]
    else:
        assert counts["between_substeps_only"] > 0.1 * counts["steps"]


def test_contact_sensors_stay_right_when_time_is_moved_back_without_their_history() -> None:
    """Restoring an earlier state without the sensors' history (time, qpos, qvel, ...; what
    a user's save/restore or Gymnasium's ``set_state`` does) leaves newer samples in the
    buffer; the step must still read only its own substeps, as the scan does."""
    make, controller = SENSING_CASES["push"]
    envs = [make(contact_sensing="sensors"), make(contact_sensing="scan")]
    spec = int(mujoco.mjtState.mjSTATE_INTEGRATION) & ~int(mujoco.mjtState.mjSTATE_HISTORY)
    contacts = 0
    for seed in range(3):
        rngs = [np.random.default_rng(seed) for _ in envs]
        mems: list[dict[str, Any]] = [{}, {}]
        obs = [env.reset(seed=seed)[0] for env in envs]
        saved: list[Any] = [None, None]
        for t in range(45):
            if t == 30:  # back to step 15's state: time moves back 0.6 s
                for env, state in zip(envs, saved, strict=True):
                    u = env.unwrapped
                    mujoco.mj_setState(u.model, u.data, state, spec)  # type: ignore[attr-defined]
                    mujoco.mj_forward(u.model, u.data)  # type: ignore[attr-defined]
            out = [env.step(controller(o, rng, mem))
                   for env, o, rng, mem in zip(envs, obs, rngs, mems, strict=True)]
            obs = [o for o, *_ in out]
            assert out[0][4] == out[1][4], f"seed {seed}, step {t}"
            contacts += t >= 30 and out[0][4]["contact"]
            if t == 15:
                for i, env in enumerate(envs):
                    u = env.unwrapped
                    saved[i] = np.empty(mujoco.mj_stateSize(u.model, spec))  # type: ignore[attr-defined]
                    mujoco.mj_getState(u.model, u.data, saved[i], spec)  # type: ignore[attr-defined]
    assert contacts >= 10  # after the restore, the gripper touches the block


def test_contact_sensing_must_be_sensors_or_scan() -> None:
    with pytest.raises(ValueError, match=r"contact_sensing must be one of \['sensors', "
                                         r"'scan'\], got 'fast'"):
        gym.make("esdrl/FetchPush-v0", contact_sensing="fast")


# -- bad inputs and unstable steps --------------------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_is_rejected_naming_the_action(bad: float) -> None:
    env = gym.make("esdrl/FetchPush-v0", disable_env_checker=True)
    env.reset(seed=0)
    match = r"action must be finite, got array\(\[ *0\., *-?(nan|inf)"
    with pytest.raises(ValueError, match=match):
        env.step(np.array([0.0, bad, 0.0, 0.0]))


@pytest.mark.parametrize("env_id", list(STOCK))
def test_a_diverged_simulation_step_terminates_with_info_unstable(
    env_id: str, tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning to ./MUJOCO_LOG.TXT
    steps = []
    for sensing in ("sensors", "scan"):
        env = gym.make(env_id, disable_env_checker=True, contact_sensing=sensing)
        _, info = env.reset(seed=0)
        assert info["unstable"] is False
        _, _, terminated, _, info = env.step(np.zeros(4))
        assert info["unstable"] is False and not terminated
        u = env.unwrapped
        u.data.qvel[0] = 1e12  # type: ignore[attr-defined]  # beyond mjMAXVAL: MuJoCo resets
        obs, _, terminated, _, info = env.step(np.zeros(4))
        assert info["unstable"] is True and terminated
        steps.append((info, _bits(obs["observation"]), _bits(u.data.qpos)))  # type: ignore[attr-defined]
    assert steps[0] == steps[1]  # the reset came before substep 0: the same flags


# -- compute_reward -------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", [*STOCK, "esdrl/FetchPickAndPlaceTrack3D-v0"])
def test_compute_reward_equals_the_step_reward_bit_for_bit(env_id: str) -> None:
    env = gym.make(env_id)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    u = env.unwrapped
    ags, dgs, infos, rewards = [], [], [], []
    for _ in range(60):
        obs, r, *_, info = env.step(rng.uniform(-1, 1, 4))
        assert u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == r
        ags.append(obs["achieved_goal"])
        dgs.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(r)
    batch = u.compute_reward(np.array(ags), np.array(dgs), infos)
    np.testing.assert_array_equal(batch, rewards)
    # SB3's HerReplayBuffer hands over a (batch, n_envs) object array of info dicts
    grid = np.empty((len(infos), 1), dtype=object)
    grid[:, 0] = infos
    out = u.compute_reward(np.array(ags)[:, None], np.array(dgs)[:, None], grid)
    np.testing.assert_array_equal(out[:, 0], rewards)


def test_compute_reward_rejects_non_finite_d1_and_names_her_copy_info_dict() -> None:
    u = gym.make("esdrl/FetchPush-v0").unwrapped
    with pytest.raises(ValueError, match=r"info\['d1'\] must be finite, got nan"):
        u.compute_reward(np.zeros(3), np.ones(3), {"d1": float("nan")})
    with pytest.raises(ValueError, match=r"HerReplayBuffer\(\.\.\., copy_info_dict=True\)"):
        u.compute_reward(np.zeros((2, 3)), np.ones((2, 3)), [{}, {}])
    with pytest.raises(ValueError, match="goals must be finite"):
        u.compute_reward(np.full(3, np.nan), np.ones(3), {"d1": 0.1})


ALL_IDS = [i for i in gym.registry if i.startswith("esdrl/")]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_check_env_passes_ten_times_on_every_registered_env(env_id: str) -> None:
    env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    for _ in range(10):
        env = gym.make(env_id)
        env_checker.check_env(env.unwrapped, warn=False)
        env.close()
