"""The distribution-shift scenarios (esdrl.envs.scenarios, friction_patches, track3d, maps):
what each shift is, physically and in time (the wrappers: tests/test_wrappers.py)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from _helpers import _block_dof, _block_qpos, _place_block

import esdrl  # noqa: F401  (registers the envs)
from esdrl.cli import main as cli_main
from esdrl.envs import SCENARIOS, make_scenario
from esdrl.envs.scenario_base import BLOCK_HALF_SIZE, TABLE_X
from esdrl.envs.scenarios import (
    REACH,
    FrictionPatchesConfig,
    Track3DConfig,
    scenario_config,
)
from esdrl.experiments.specs import E3_INSET_X_SHIFT, experiment_variants

BASE_INFO_KEYS = {"d1", "d2", "is_success", "contact", "grasp"}
G = 9.81


def _move_gripper(env: Any, target: np.ndarray, steps: int = 100) -> np.ndarray:
    """A scripted proportional move of the gripper (full-scale commands far away)."""
    for _ in range(steps):
        p = env.data.site_xpos[env._grip_site]
        env.step(np.r_[np.clip((target - p) / 0.05, -1.0, 1.0), 0.0])
    return np.array(env.data.site_xpos[env._grip_site])


# -- every scenario -------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_every_scenario_steps_without_nan_inside_the_stock_spaces(name: str) -> None:
    env = make_scenario(name)
    base_id = "esdrl/FetchPickAndPlace-v0" if "pick" in name else "esdrl/FetchPush-v0"
    stock = gym.make(base_id)
    assert env.observation_space == stock.observation_space
    assert env.action_space == stock.action_space
    assert env.spec is not None and env.spec.max_episode_steps == SCENARIOS[name].max_episode_steps
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    assert info["t"] == 0 and info["off_table"] is False and BASE_INFO_KEYS <= set(info)
    for k in range(1, 51):
        obs, reward, terminated, _, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert all(np.all(np.isfinite(v)) for v in obs.values()) and math.isfinite(reward)
        assert BASE_INFO_KEYS | {"off_table", "t"} <= set(info) and info["t"] == k
        d2 = np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
        assert info["d2"] == pytest.approx(d2)
        if terminated:
            assert info["off_table"]
            break


def test_horizon_is_overridable_through_make() -> None:
    env = make_scenario("push-friction-patches", max_episode_steps=5)
    env.reset(seed=0)
    truncs = [env.step(np.zeros(4))[3] for _ in range(5)]
    assert truncs == [False] * 4 + [True]


def test_unknown_scenario_name_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match=r"push-friction-patches.*pick-and-place-track3d"):
        make_scenario("push-ice-rink")


# -- goal paths -----------------------------------------------------------------------------
def test_circle_goal_after_step_k_is_the_circle_at_t_equals_k() -> None:
    env = make_scenario("push-friction-patches-circle")
    obs, _ = env.reset(seed=0)
    rest = env.unwrapped.height_offset
    # Quarter periods of (1.45, 1.00) + 0.05 (sin, cos)(2 pi t / 200), worked out by hand.
    by_hand = {0: (1.45, 1.05), 50: (1.50, 1.00), 100: (1.45, 0.95), 150: (1.40, 1.00),
               200: (1.45, 1.05)}
    np.testing.assert_allclose(obs["desired_goal"], (*by_hand[0], rest), atol=1e-12)
    for k in range(1, 201):
        obs, _, _, _, info = env.step(np.zeros(4))
        assert info["t"] == k
        want = (1.45 + 0.05 * math.sin(2 * math.pi * k / 200),
                1.00 + 0.05 * math.cos(2 * math.pi * k / 200), rest)
        np.testing.assert_allclose(obs["desired_goal"], want, atol=1e-12)
        if k in by_hand:
            np.testing.assert_allclose(obs["desired_goal"][:2], by_hand[k], atol=1e-12)
        assert info["d2"] == pytest.approx(np.linalg.norm(obs["achieved_goal"] - want))
    u = env.unwrapped
    u._render_callback()  # what render() runs first: moves the goal marker
    np.testing.assert_allclose(u.data.site_xpos[u.model.site("target0").id], obs["desired_goal"],
                               atol=1e-9)


def test_track3d_goal_follows_eq_goalpp() -> None:
    env = make_scenario("pick-and-place-track3d")
    obs, _ = env.reset(seed=0)
    xc, yc = 0.75 * 1.55, 0.75 * 1.10
    np.testing.assert_allclose(obs["desired_goal"], (xc, yc + 0.15, 0.45), atol=1e-12)
    for _ in range(125):
        obs, *_ = env.step(np.zeros(4))
    # t = 125 = T_xy / 4: a quarter turn, and z = z0 + A_z sin(pi / 16).
    np.testing.assert_allclose(
        obs["desired_goal"], (xc + 0.15, yc, 0.45 + 0.2 * math.sin(math.pi / 16)), atol=1e-12)
    cfg = env.unwrapped.scenario
    for t, want in {1000: (xc, yc + 0.15, 0.65), 2000: (xc, yc + 0.15, 0.45),
                    375: (xc - 0.15, yc, 0.45 + 0.2 * math.sin(2 * math.pi * 375 / 4000))}.items():
        np.testing.assert_allclose(cfg.goal_at(t), want, atol=1e-12)


def test_the_paper_track_is_beyond_the_near_edge_for_the_steps_its_sine_says() -> None:
    """x(t) = x_c + r sin(2 pi t / T_xy) < 1.05 exactly where sin < (1.05 - x_c) / r: in each
    period, t from T_xy (pi + asin(s)) / 2 pi to T_xy (2 pi - asin(s)) / 2 pi."""
    cfg = Track3DConfig()
    a = math.asin((cfg.x_c - TABLE_X[0]) / cfg.r)
    lo, hi = cfg.t_xy * (math.pi + a) / (2 * math.pi), cfg.t_xy * (2 * math.pi - a) / (2 * math.pi)
    per_period = [t for t in range(1, 501) if lo < t < hi]
    assert cfg.steps_beyond_table(2000) == [k * 500 + t for k in range(4) for t in per_period]
    assert len(per_period) == 115 and per_period[0] == 318  # 23% of the steps


def test_the_inset_track_keeps_a_held_block_over_the_table_and_in_reach() -> None:
    inset = Track3DConfig(x_shift=E3_INSET_X_SHIFT)
    assert E3_INSET_X_SHIFT == pytest.approx(Track3DConfig().inset_shift(), abs=1e-12)
    assert inset.steps_beyond_table(2000, margin=BLOCK_HALF_SIZE) == []
    assert inset.x_c + inset.r <= REACH.hi[0] and inset.start_xy[0] == inset.x_c
    (e3, e3i) = [v for v in experiment_variants(("E3",))]
    assert (e3.variant, e3i.variant, e3i.sensitivity_of) == ("track3d", "inset", "track3d")
    assert e3i.env.name == e3.env.name and e3i.settings_key == e3.settings_key
    assert dict(e3i.env.kwargs) == {"x_shift": E3_INSET_X_SHIFT}


# -- friction patches -----------------------------------------------------------------------
def _table_contact_frictions(env: Any) -> dict[str, set[float]]:
    m, d, block = env.model, env.data, env._obj_geom
    out: dict[str, set[float]] = {}
    for c in d.contact[: d.ncon]:
        g1, g2 = (int(g) for g in c.geom)
        if block in (g1, g2):
            other = m.geom(g2 if g1 == block else g1).name
            if other.startswith("table0"):
                out.setdefault(other, set()).add(float(c.friction[0]))
    return out


def test_block_table_contact_friction_is_each_patchs_mu_not_the_max_with_the_block() -> None:
    env = make_scenario("push-friction-patches").unwrapped
    env.reset(seed=0)
    for i, (x, mu) in enumerate(((1.15, 0.8), (1.325, 1.2), (1.475, 1.5))):
        _place_block(env, x, 0.55)  # y = 0.55: clear of the gripper at y = 0.75
        for _ in range(3):
            env.step(np.zeros(4))
        # MuJoCo's default would be max(mu, 1.0) = 1.0 for the 0.8 patch.
        assert _table_contact_frictions(env) == {f"table0:patch{i}": {mu}}


def test_slide_distance_on_each_patch_matches_coulomb_v2_over_2_mu_g() -> None:
    """An independent oracle: a block sliding at v0 stops after v0^2 / (2 mu g).

    Low mu (0.4, 0.6, 0.8) so that the cube (half-height = half-width) slides rather than tips;
    stock friction 1.0 would give 20-60 % shorter slides.
    """
    env = make_scenario("push-friction-patches", mu=(0.4, 0.6, 0.8)).unwrapped
    env.reset(seed=0)
    v0 = 0.6
    for x, mu in ((1.10, 0.4), (1.30, 0.6), (1.44, 0.8)):
        _place_block(env, x, 0.55, vx=v0)
        for _ in range(15):
            env.step(np.zeros(4))
        slid = env.data.qpos[_block_qpos(env)] - x
        assert slid == pytest.approx(v0**2 / (2 * mu * G), rel=0.05)


def _one_patch(mu: float) -> Any:
    env = make_scenario("push-friction-patches", mu=(mu,), edges=(1.05, 1.55),
                        block_start=(1.2, 0.75)).unwrapped
    env.reset(seed=0)
    return env


def _rest_height(env: Any) -> float:
    _place_block(env, 1.2, 0.55, z=0.425)  # y = 0.55: clear of the gripper
    for _ in range(60):
        env.step(np.zeros(4))
    return float(env.data.qpos[_block_qpos(env) + 2])


def test_block_rests_within_a_millimetre_of_its_mu_1_height_over_the_validated_range() -> None:
    """Without the stiffened patch contact it sank 2.1 mm at mu 3, 15.9 at 5, fell at 10."""
    ref = _rest_height(_one_patch(1.0))
    for mu in (0.1, 0.5, 3.0, 5.0, 10.0):
        env = _one_patch(mu)
        assert _rest_height(env) == pytest.approx(ref, abs=1e-3), mu
        # and so does the reset's settled block (the goal height comes from it)
        assert env.height_offset == pytest.approx(ref, abs=1e-3), mu


@pytest.mark.parametrize(("mu", "v0"), [(0.1, 0.3), (0.2, 0.4), (0.5, 0.6), (0.8, 0.6)])
def test_slides_match_coulomb_across_the_range_where_the_cube_slides(mu: float, v0: float) -> None:
    """v0^2 / (2 mu g) within 5 %; above mu ~ 1 a cube tips instead of sliding (the friction
    torque about its front edge beats gravity's when mu > half-width / half-height = 1)."""
    env = _one_patch(mu)
    _place_block(env, 1.12, 0.55, vx=v0)
    for _ in range(40):
        env.step(np.zeros(4))
    slid = env.data.qpos[_block_qpos(env)] - 1.12
    assert slid == pytest.approx(v0**2 / (2 * mu * G), rel=0.05)


@pytest.mark.parametrize("mu", [3.0, 10.0])
def test_scripted_push_still_moves_the_block_on_a_high_friction_patch(mu: float) -> None:
    env = _one_patch(mu)
    obs = env._get_obs()
    block = obs["observation"][3:6].copy()
    _move_gripper(env, block + [-0.08, 0.0, 0.08], 40)
    _move_gripper(env, block + [-0.08, 0.0, 0.0], 40)
    start = env.data.qpos[_block_qpos(env)]
    _move_gripper(env, block + [0.10, 0.0, 0.0], 40)  # through the block's position
    pushed = env.data.qpos[_block_qpos(env)] - start
    assert pushed > 0.05
    z = env.data.qpos[_block_qpos(env) + 2]
    assert z > 0.40  # moved on the table, not into it


@pytest.mark.parametrize("mu", [1e-6, 0.09, 10.5, 1e3])
def test_friction_outside_the_validated_range_is_rejected_naming_value_and_range(
    mu: float
) -> None:
    with pytest.raises(ValueError, match=rf"mu\[1\]={mu!r}.*validated friction range \[0.1, 10\]"):
        make_scenario("push-friction-patches", mu=(0.8, mu, 1.5))


def test_all_bands_at_mu_10_keep_the_block_on_the_table_from_reset() -> None:
    """Issue 12: ``mu=(10, 10, 10)`` sank the block through the table at reset."""
    env = make_scenario("push-friction-patches", mu=(10.0, 10.0, 10.0))
    obs, info = env.reset(seed=0)
    ref = _one_patch(1.0).height_offset
    assert obs["achieved_goal"][2] == pytest.approx(ref, abs=1e-3) and not info["off_table"]
    for _ in range(20):
        obs, _, terminated, _, info = env.step(np.zeros(4))
    assert obs["achieved_goal"][2] == pytest.approx(ref, abs=1e-3)
    assert not terminated and not info["unstable"]


def test_patches_are_visible_distinct_boxes_whose_top_is_the_stock_table_top() -> None:
    stock = gym.make("esdrl/FetchPush-v0").unwrapped
    env = make_scenario("push-friction-patches").unwrapped
    # MuJoCo's pyramidal cone couples contact softness to mu: on 0.8 the block rests 0.05 mm
    # higher (and exactly as stock with mu = 1, see the next test).
    assert env.height_offset == pytest.approx(stock.height_offset, abs=1e-4)
    visible = mujoco.MjvOption().geomgroup
    for name in env.patch_geoms:
        g = env.model.geom(name)
        assert env.model.geom_priority[g.id] == 1 and visible[env.model.geom_group[g.id]]
        assert env.data.geom_xpos[g.id][2] + g.size[2] == pytest.approx(0.40)
    assert len({tuple(env.model.geom(n).rgba) for n in env.patch_geoms}) == 3  # distinct
    hidden = env.model.geom("table0:robot_side")  # the stock box, the robot's table
    assert not visible[env.model.geom_group[hidden.id]]


def test_one_patch_at_the_training_mu_reproduces_the_stock_task() -> None:
    """Only the block-table contacts change: with mu = 1 the physics is the stock one."""
    env = make_scenario("push-friction-patches", mu=(1.0,), edges=(1.05, 1.55),
                        block_start=(1.2, 0.75)).unwrapped
    stock = gym.make("esdrl/FetchPush-v0").unwrapped
    rng = np.random.default_rng(0)
    worst, touched = 0.0, 0
    for seed in range(2):
        obs, _ = env.reset(seed=seed)
        stock.reset(seed=seed)
        stock.data.qpos[:] = env.data.qpos  # the scenario's block start
        mujoco.mj_forward(stock.model, stock.data)
        for k in range(60):  # alternately at the block and random: pushes, lifts, slides
            grip, block = obs["observation"][:3], obs["observation"][3:6]
            toward = np.r_[np.clip((block - grip) / 0.05, -1, 1), 0.0]
            action = toward if k % 2 else rng.uniform(-1, 1, 4)
            obs, _, _, _, info = env.step(action)
            ref, *_ = stock.step(action)
            touched += info["contact"]
            worst = max(worst, float(np.abs(obs["observation"] - ref["observation"]).max()))
    assert touched > 5 and worst < 1e-8


def test_an_edge_between_equal_patches_moves_a_sliding_block_by_under_a_millimetre() -> None:
    one = make_scenario("push-friction-patches", mu=(0.8,), edges=(1.05, 1.55),
                        block_start=(1.2, 0.75)).unwrapped
    three = make_scenario("push-friction-patches", mu=(0.8, 0.8, 0.8)).unwrapped
    for x, v0 in ((1.235, 0.5), (1.24, 0.7), (1.385, 0.6)):  # across the edges 1.25, 1.40
        ends = []
        for env in (one, three):
            env.reset(seed=0)
            _place_block(env, x, 0.55, vx=v0)
            for _ in range(20):
                env.step(np.zeros(4))
            ends.append(env.data.qpos[_block_qpos(env) : _block_qpos(env) + 3].copy())
        assert ends[1][0] > x + 0.01  # it did cross
        assert np.abs(ends[0] - ends[1]).max() < 1e-3


def test_edges_inside_the_table_leave_stock_friction_outside_them() -> None:
    env = make_scenario("push-friction-patches", mu=(0.8, 1.5), edges=(1.15, 1.30, 1.45),
                        block_start=(1.25, 0.75)).unwrapped
    env.reset(seed=0)
    _place_block(env, 1.10, 0.55)
    env.step(np.zeros(4))
    assert _table_contact_frictions(env) == {"table0:stock0": {1.0}}


# -- starts, reach, seeding, off-table ------------------------------------------------------
def test_block_starts_on_the_first_patch_within_the_seeded_offset() -> None:
    env = make_scenario("push-friction-patches")
    starts = np.array([env.reset(seed=s)[0]["achieved_goal"][:2] for s in range(20)])
    assert np.all(np.abs(starts - (1.20, 0.75)) <= 0.02 + 1e-3)
    assert np.all(starts[:, 0] + 0.025 < 1.25)  # the whole footprint on the mu = 0.8 band
    assert len(np.unique(starts.round(6), axis=0)) == 20


def test_same_seed_gives_the_same_episode_and_another_seed_does_not() -> None:
    for name in SCENARIOS:
        runs = []
        for seed in (3, 3, 4):
            env = make_scenario(name)
            env.action_space.seed(seed)
            obs, _ = env.reset(seed=seed)
            traj = [obs["observation"]]
            for _ in range(20):
                traj.append(env.step(env.action_space.sample())[0]["observation"])
            runs.append(np.array(traj))
        assert np.array_equal(runs[0], runs[1])
        assert not np.array_equal(runs[0], runs[2])


def test_gripper_reaches_above_every_goal_and_the_reach_box_corners() -> None:
    env = make_scenario("push-friction-patches").unwrapped
    fixed = env.scenario.goal_at(0, 0.425)
    circle = FrictionPatchesConfig(goal="circle")
    track = Track3DConfig()
    targets = [np.array([fixed[0], fixed[1], 0.45])]  # "above the goal"
    targets += [np.array([*circle.goal_at(t, 0.425)[:2], 0.45]) for t in (0, 50, 100, 150)]
    targets += [np.array(track.goal_at(t)) for t in (125, 375, 1000)]
    lo, hi = np.array(REACH.lo), np.array(REACH.hi)
    lo[2] = 0.45  # the fingertips would touch the table below this
    targets += [np.where([i & 1, i & 2, i & 4], hi, lo) for i in range(8)]
    for target in targets:
        env.reset(seed=0)
        _move_gripper(env, np.array([1.3, 0.75, 0.55]), steps=15)  # lift clear of the block
        reached = _move_gripper(env, target)
        assert np.linalg.norm(reached - target) < 0.01, target


def test_block_pushed_off_the_far_edge_terminates_the_episode() -> None:
    env = make_scenario("push-friction-patches")
    env.reset(seed=0)
    _place_block(env.unwrapped, 1.30, 0.55)
    assert env.step(np.zeros(4))[2] is False
    _place_block(env.unwrapped, 1.57, 0.55)  # centre past the far edge at x = 1.55
    _, _, terminated, truncated, info = env.step(np.zeros(4))
    assert info["off_table"] and terminated and not truncated


def test_block_carried_beyond_the_edge_is_off_the_table_only_once_it_falls() -> None:
    env = make_scenario("pick-and-place-track3d")
    env.reset(seed=0)
    _place_block(env.unwrapped, 1.0125, 0.825, z=0.56)  # on the track, in the air
    assert env.step(np.zeros(4))[4]["off_table"] is False
    for _ in range(20):
        _, _, terminated, _, info = env.step(np.zeros(4))
        if terminated:
            break
    assert info["off_table"] and terminated


# -- the off-table rule: held, let go, pushed ----------------------------------------------
def _steer(env: Any, target: np.ndarray, grip: float, steps: int) -> list[dict[str, Any]]:
    """Proportional gripper moves toward ``target`` with gripper command ``grip`` (+1 open,
    -1 close); the infos of the steps taken (it stops at termination)."""
    u, infos = env.unwrapped, []
    for _ in range(steps):
        p = u.data.site_xpos[u._grip_site]
        _, _, terminated, _, info = env.step(np.r_[np.clip((target - p) / 0.05, -1, 1), grip])
        infos.append({**info, "terminated": terminated,
                      "block": np.array(u.data.qpos[_block_qpos(u):_block_qpos(u) + 3])})
        if terminated:
            break
    return infos


def _carry_over_the_near_edge(env: Any) -> list[dict[str, Any]]:
    """E3's held-over-the-edge case: grasp the block where it starts, lift it to z 0.432
    (under the 1 cm "lifted" clearance over its rest height 0.425) and carry it to x 1.02,
    beyond the table's near edge at x = 1.05. Returns the carry's infos."""
    obs, _ = env.reset(seed=0)
    b = obs["achieved_goal"].copy()
    _steer(env, np.r_[b[:2], 0.47], 1.0, 25)  # above the block, fingers open
    _steer(env, b, 1.0, 25)  # down around it
    _steer(env, b, -1.0, 10)  # close
    return _steer(env, np.r_[1.02, b[1], 0.432], -1.0, 40)


def test_a_block_held_by_both_fingers_beyond_the_near_edge_is_never_off_the_table() -> None:
    env = make_scenario("pick-and-place-track3d")
    carry = _carry_over_the_near_edge(env)
    rest = env.unwrapped.height_offset
    assert len(carry) == 40 and not any(i["terminated"] or i["off_table"] for i in carry)
    assert all(i["grasp"] for i in carry)
    x, _, z = carry[-1]["block"]
    # The case the rule is for: outside the table top and not lifted (what counted as off).
    assert x < TABLE_X[0] - 0.02 and z < rest + 0.01


def test_a_block_let_go_beyond_the_edge_is_off_the_table_within_steps() -> None:
    env = make_scenario("pick-and-place-track3d")
    _carry_over_the_near_edge(env)
    drop = _steer(env, np.r_[1.02, 0.84, 0.432], 1.0, 10)  # open the fingers over the floor
    assert drop[-1]["off_table"] and drop[-1]["terminated"] and not drop[-1]["grasp"]
    assert len(drop) <= 5 and drop[-1]["block"][0] < TABLE_X[0]


def test_a_block_pushed_off_the_near_edge_is_off_the_table_though_both_fingertips_touch() -> None:
    """Push's fingers are pinned closed: both fingertips on the block's face is a push (the
    env reports ``grasp``), not a hold, and the block counts as off once past the edge."""
    env = make_scenario("push-friction-patches")
    env.reset(seed=0)
    _place_block(env.unwrapped, 1.12, 0.75)
    _steer(env, np.array([1.19, 0.75, 0.50]), 0.0, 30)  # behind the block, +x side
    _steer(env, np.array([1.19, 0.75, 0.43]), 0.0, 20)
    push = _steer(env, np.array([0.98, 0.75, 0.43]), 0.0, 60)  # toward the robot
    assert any(i["grasp"] for i in push)
    assert push[-1]["off_table"] and push[-1]["terminated"] and len(push) < 60
    assert push[-1]["block"][0] < TABLE_X[0]


# -- validation -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mu": (0.8, 0.0, 1.5)}, r"mu\[1\]=0.0 .*outside the validated friction range"),
        ({"mu": (0.8, 1.2)}, r"edges must have 3 values, got 4"),
        ({"edges": (1.05, 1.40, 1.25, 1.55)}, r"edges must be strictly increasing.*1.4"),
        ({"edges": (1.0, 1.25, 1.40, 1.55)}, r"edges=\(1.0, .*outside the table"),
        ({"goal": "spiral"}, r"goal must be 'fixed' or 'circle', got 'spiral'"),
        ({"goal_xy": (1.53, 0.75)}, r"goal_xy=\(1.53, 0.75\)"),
        ({"goal_xy": (1.47,)}, r"goal_xy must have 2 values"),
        ({"circle_radius": -0.05}, r"circle_radius must be >= 0, got -0.05"),
        ({"circle_period": 0}, r"circle_period must be > 0, got 0"),
        ({"circle_period": 1e-300}, r"circle_period must be >= 4 steps.*got 1e-300"),
        ({"circle_period": 3.9}, r"circle_period must be >= 4 steps.*got 3.9"),
        ({"circle_center": (1.5, 1.0)}, r"circle_center=\(1.5, 1.0\)"),
        ({"start_noise": float("nan")}, r"start_noise must be finite"),
        ({"block_start": (1.06, 0.75)}, r"block_start=\(1.06, 0.75\)"),
    ],
)
def test_friction_patch_parameters_are_validated_by_name(
    kwargs: dict[str, Any], match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        FrictionPatchesConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"r": -0.1}, r"r must be >= 0, got -0.1"),
        ({"r": 0.4}, r"r, a_z\)=\(1.55, 1.1, 0.45, 0.4, 0.2\).*out of reach"),
        ({"z0": 0.9}, r"z0.*0.9.*out of reach"),
        ({"t_xy": -500}, r"t_xy must be > 0, got -500"),
        ({"t_xy": 1e-300}, r"t_xy must be >= 4 steps.*got 1e-300"),
        ({"t_z": 2}, r"t_z must be >= 4 steps.*got 2"),
        ({"t_z": float("inf")}, r"t_z must be finite"),
        ({"x_max": 2.5}, r"x_max.*2.5.*out of reach"),
    ],
)
def test_track3d_parameters_are_validated_by_name(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Track3DConfig(**kwargs)


def test_invalid_parameters_are_rejected_at_make_before_building_the_model() -> None:
    with pytest.raises(ValueError, match=r"mu\[0\]=-1.0 .*outside the validated"):
        make_scenario("push-friction-patches", mu=(-1.0, 1.2, 1.5))
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['radius'\]"):
        scenario_config("push-friction-patches-circle", radius=0.1)


def test_a_launched_block_is_off_the_table_and_a_dropped_one_is_not() -> None:
    """Floating (untouched, > 3 cm above rest, not falling) counts as off the table; a block
    falling back after a release does not."""
    env = make_scenario("push-friction-patches").unwrapped
    env.reset(seed=0)
    rest = env.height_offset
    _place_block(env, 1.15, 0.55, z=rest + 0.10)  # dropped from 10 cm, at rest in the air
    flags = []
    for _ in range(15):
        _, _, terminated, _, info = env.step(np.zeros(4))
        flags.append(info["off_table"] or terminated)
    assert not any(flags)
    assert env.data.qpos[_block_qpos(env) + 2] == pytest.approx(rest, abs=1e-3)  # landed
    _place_block(env, 1.15, 0.55, z=rest + 0.05)
    env.data.qvel[_block_dof(env) + 2] = 1.0  # launched upward
    _, _, terminated, _, info = env.step(np.zeros(4))
    assert info["off_table"] and terminated and not info["contact"]


@pytest.mark.filterwarnings("ignore:.*render_mode='bogus'")
def test_bogus_render_mode_is_rejected_by_name() -> None:
    with pytest.raises(ValueError, match=r"render_mode must be one of .*got 'bogus'"):
        make_scenario("push-friction-patches", render_mode="bogus")
    with pytest.raises(ValueError, match=r"render_mode .*'bogus'"):
        gym.make("esdrl/FetchPickAndPlace-v0", render_mode="bogus")


# -- maps -----------------------------------------------------------------------------------
def test_scenarios_command_writes_one_png_per_scenario(
    tmp_path: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli_main(["scenarios", "--out", str(tmp_path)]) == 0
    for name in SCENARIOS:
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    out = capsys.readouterr().out
    for needle in ("mu=0.8", "edges (1.05, 1.25, 1.4, 1.55)", "fixed at xy (1.47, 0.75)",
                   "radius 0.05 m, period 200 steps", "T_xy=500, T_z=4000",
                   "block start: (1.2, 0.75)", "horizon: 400 steps", "horizon: 2000 steps"):
        assert needle in out
