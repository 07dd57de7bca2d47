"""The shift wrappers (esdrl.envs.wrappers): the single shifts (mass, actuation gain), those
the atlas's newer families use, and the workspace guard every experiment runs under: each
checked against what it claims (Coulomb's law, an analytic rotation, the unwrapped env's own
reward and distances, the box), plus the module's examples."""

from __future__ import annotations

import doctest
import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from _helpers import _block_qpos, _place_block

import esdrl  # noqa: F401  (registers the esdrl/ ids)
from esdrl.envs import MassScale, make_scenario, wrappers
from esdrl.envs.wrappers import (
    ACTION_SCALE,
    WORKSPACE,
    ActionRotation,
    ActuationGain,
    BlockBias,
    GainDrift,
    GoalBias,
    WorkspaceGuard,
)


def test_the_wrappers_module_examples_hold() -> None:
    res = doctest.testmod(wrappers, optionflags=doctest.ELLIPSIS)
    assert res.attempted >= 5 and res.failed == 0


def test_a_rotation_turns_the_planar_command_by_its_angle_and_keeps_its_length() -> None:
    env = gym.make("esdrl/FetchPush-v0")
    rng = np.random.default_rng(0)
    for deg in (30.0, 90.0, 135.0, -60.0):
        w = ActionRotation(env, deg)
        for _ in range(50):
            a = rng.uniform(-0.6, 0.6, 4)  # |a_xy| < 0.85: no clipping after rotation
            b = w.action(a)
            assert math.isclose(np.hypot(*b[:2]), np.hypot(*a[:2]), rel_tol=1e-12)
            turn = math.degrees(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))
            assert math.isclose((turn - deg + 180) % 360 - 180, 0.0, abs_tol=1e-9)
            assert b[2] == a[2] and b[3] == a[3]
    half = ActionRotation(env, 180.0)
    flip = ActuationGain(env, lambda t: [-1.0, -1.0, 1.0])
    a = np.array([0.3, -0.7, 0.1, -1.0])
    assert np.allclose(half.action(a), flip.action(a), atol=1e-12)


def test_a_drifting_gain_is_one_at_the_start_and_its_final_value_from_steps_on() -> None:
    env = GainDrift(gym.make("esdrl/FetchPush-v0"), 0.05, steps=50)
    assert np.allclose([float(env.gains_at(t)[0]) for t in (0, 50, 99)], [1.0, 0.05, 0.05],
                       rtol=0, atol=1e-15)
    assert math.isclose(float(env.gains_at(25)[2]), 0.525)
    with pytest.raises(ValueError, match="steps must be an integer >= 1, got 0"):
        GainDrift(gym.make("esdrl/FetchPush-v0"), 0.5, steps=0)


def _run(env: gym.Env, seed: int, n: int = 15) -> tuple[list, list, list]:  # type: ignore[type-arg]
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rewards, d2s, seen = [], [], [obs]
    for _ in range(n):
        obs, r, _, _, info = env.step(rng.uniform(-1, 1, 4))
        rewards.append(r)
        d2s.append(info["d2"])
        seen.append(obs)
    return rewards, d2s, seen


@pytest.mark.parametrize("cls", [GoalBias, BlockBias])
def test_a_bias_changes_what_the_policy_sees_only_and_its_direction_repeats_with_the_seed(
    cls: type[GoalBias] | type[BlockBias],
) -> None:
    plain = _run(gym.make("esdrl/FetchPush-v0"), 3)
    biased_env = cls(gym.make("esdrl/FetchPush-v0"), 0.04)
    biased = _run(biased_env, 3)
    assert biased[0] == plain[0] and biased[1] == plain[1]  # reward and d2: the true task
    b = biased_env.bias
    assert math.isclose(float(np.linalg.norm(b)), 0.04) and b[2] == 0.0
    for o_b, o in zip(biased[2], plain[2], strict=True):
        assert np.array_equal(o_b["achieved_goal"], o["achieved_goal"])
        if cls is GoalBias:
            assert np.allclose(o_b["desired_goal"] - o["desired_goal"], b)
            assert np.array_equal(o_b["observation"], o["observation"])
        else:
            assert np.allclose(o_b["observation"][3:6] - o["observation"][3:6], b, atol=1e-6)
            assert np.allclose(o_b["observation"][6:9] - o["observation"][6:9], b, atol=1e-6)
            assert np.array_equal(o_b["desired_goal"], o["desired_goal"])
    again = cls(gym.make("esdrl/FetchPush-v0"), 0.04)
    again.reset(seed=3)
    assert np.array_equal(again.bias, b)
    again.reset(seed=4)
    assert not np.array_equal(again.bias, b)


def test_the_guard_keeps_every_commanded_position_in_the_box_and_passes_the_rest_unchanged(
) -> None:
    env = WorkspaceGuard(gym.make("esdrl/FetchPickAndPlace-v0"))
    lo, hi = np.array(WORKSPACE.lo), np.array(WORKSPACE.hi)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    unchanged = 0
    for t in range(150):
        # a drift that pushes towards a corner of the box, with noise
        a = np.clip(np.array([1.0, -1.0, 1.0, 0.0]) * (t < 75) - 0.5 * (t >= 75)
                    + rng.normal(0, 0.3, 4), -1, 1)
        p = np.array(obs["observation"][:3], dtype=np.float64)
        g = env.guard(a)
        commanded = p + ACTION_SCALE * g[:3]
        assert np.all(commanded >= lo - 1e-12) or np.any(p < lo)  # sent back in if outside
        assert np.all(commanded <= hi + 1e-12) or np.any(p > hi)
        assert g[3] == a[3]
        if np.all(p + ACTION_SCALE * a[:3] >= lo) and np.all(p + ACTION_SCALE * a[:3] <= hi):
            assert np.array_equal(g, a)
            unchanged += 1
        obs, *_ = env.step(a)
    assert 0 < unchanged < 150 and env.clipped_steps > 0
    with pytest.raises(ValueError, match="box must have lo < hi"):
        WorkspaceGuard(gym.make("esdrl/FetchPush-v0"),
                       type(WORKSPACE)(lo=(1.0, 1.0, 1.0), hi=(0.0, 2.0, 2.0)))


@pytest.mark.parametrize("task", ["push", "pick-and-place"])
def test_under_every_controller_and_random_es_settings_the_gripper_stays_in_the_box(
    task: str,
) -> None:
    """The guard's promise in real episodes: whatever a controller commands (the shipped
    settings with their alpha raised to the legal per-step bound and random dithers, and a
    policy pulled towards a corner of the table), the gripper stays within 1 cm of the box."""
    from dataclasses import replace as dc_replace

    from esdrl.control import CONTROLLERS, controller_spec, make_controller
    from esdrl.experiments.episode import EnvSpec, make_env
    from esdrl.experiments.settings import es_params

    env_id = {"push": "esdrl/FetchPush-v0", "pick-and-place": "esdrl/FetchPickAndPlace-v0"}[task]
    lo, hi = np.array(WORKSPACE.lo) - 0.01, np.array(WORKSPACE.hi) + 0.01
    rng = np.random.default_rng(7)
    corner = np.array([1.0, -1.0, 1.0, 0.0])

    def policy(obs: dict) -> np.ndarray:  # type: ignore[type-arg]
        # a policy that drives up and out, so the box is where the guard acts
        return np.clip(corner + rng.normal(0, 0.5, 4), -1, 1)

    for name in CONTROLLERS:
        spec = controller_spec(name)
        params = es_params(task, name)
        if params is not None and hasattr(params, "k"):
            params = dc_replace(params, k=float(rng.uniform(1, 500)))
        ctrl = make_controller(name, task=task, policy=policy if spec.needs_policy else None,
                               params=params)
        env = make_env(EnvSpec(env_id, horizon=60))
        obs, info = env.reset(seed=int(rng.integers(1 << 16)))
        ctrl.reset(obs, info)
        for _ in range(60):
            obs, _, term, trunc, info = env.step(ctrl.act(obs, info))
            g = np.asarray(obs["observation"][:3])
            assert np.all(g >= lo) and np.all(g <= hi), (name, g)
            if term or trunc:
                break
        env.close()


# -- the single-shift wrappers: MassScale and ActuationGain ---------------------------------
@pytest.mark.parametrize("env_id", ["esdrl/FetchPush-v0", "esdrl/FetchPickAndPlaceTrack3D-v0"])
def test_mass_scale_changes_the_block_mass_and_close_restores_it(env_id: str) -> None:
    env = gym.make(env_id)
    model = env.unwrapped.model
    b = model.body("object0").id
    m0, i0, sub0 = model.body_mass[b], model.body_inertia[b].copy(), model.body_subtreemass[0]
    wrapped = MassScale(env, 3.0)
    assert model.body_mass[b] == pytest.approx(3 * m0) and m0 == pytest.approx(2.0)
    np.testing.assert_allclose(model.body_inertia[b], 3 * i0)
    assert model.body_subtreemass[0] == pytest.approx(sub0 + 2 * m0)  # constants recomputed
    wrapped.reset(seed=0)
    wrapped.step(np.zeros(4))
    wrapped.close()
    assert model.body_mass[b] == m0 and np.array_equal(model.body_inertia[b], i0)


def test_heavier_block_slides_the_same_distance_but_presses_harder() -> None:
    """Coulomb: the slide distance is mass-independent; the normal force scales with mass."""
    slid, normal = [], []
    for scale in (1.0, 4.0):
        env = MassScale(make_scenario("push-friction-patches", mu=(0.4, 0.6, 0.8)), scale)
        u = env.unwrapped
        env.reset(seed=0)
        _place_block(u, 1.10, 0.55, vx=0.5)
        env.step(np.zeros(4))
        force = np.zeros(6)
        forces = []
        for i in range(u.data.ncon):
            if u._obj_geom in u.data.contact[i].geom:
                mujoco.mj_contactForce(u.model, u.data, i, force)
                forces.append(force[0])
        normal.append(sum(forces))
        for _ in range(15):
            env.step(np.zeros(4))
        slid.append(u.data.qpos[_block_qpos(u)] - 1.10)
        env.close()
    assert slid[1] == pytest.approx(slid[0], rel=0.05)
    assert normal[1] == pytest.approx(4 * normal[0], rel=0.05)


@pytest.mark.parametrize("scale", [0.0, -1.0, float("inf"), float("nan"), "2"])
def test_mass_scale_rejects_non_positive_or_non_finite_scales(scale: Any) -> None:
    with pytest.raises(ValueError, match="scale"):
        MassScale(gym.make("esdrl/FetchPush-v0"), scale)


def _gripper_dx(env: gym.Env[Any, Any], action: np.ndarray, steps: int) -> list[float]:
    dxs = []
    for _ in range(steps):
        x0 = env.unwrapped.data.site_xpos[env.unwrapped._grip_site][0]  # type: ignore[attr-defined]
        env.step(action)
        dxs.append(env.unwrapped.data.site_xpos[env.unwrapped._grip_site][0] - x0)  # type: ignore[attr-defined]
    return dxs


def test_negative_gain_reverses_the_gripper_motion_direction() -> None:
    lift = np.array([0.0, 0.0, 1.0, 0.0])
    forward = np.array([0.6, 0.0, 0.0, 0.0])
    moved = {}
    for gain in (1.0, -1.0):
        env = ActuationGain(gym.make("esdrl/FetchPickAndPlace-v0"), (gain, 1.0, 1.0))
        env.reset(seed=0)
        _gripper_dx(env, lift, 3)  # clear of the table
        moved[gain] = sum(_gripper_dx(env, forward, 8))
    assert moved[1.0] > 0.1 and moved[-1.0] < -0.1
    assert moved[-1.0] == pytest.approx(-moved[1.0], rel=0.1)


def test_gains_apply_from_switch_step_of_each_episode() -> None:
    env = ActuationGain(gym.make("esdrl/FetchPickAndPlace-v0"), (-1.0, 1.0, 1.0), switch_step=6)
    forward = np.array([0.5, 0.0, 0.0, 0.0])
    for _ in range(2):  # the switch re-arms at every reset
        env.reset(seed=0)
        dxs = _gripper_dx(env, forward, 14)
        assert all(d > 0 for d in dxs[1:6]) and all(d < 0 for d in dxs[8:])
    assert np.array_equal(env.action(forward), forward * [-1, 1, 1, 1])  # t = 14 >= 6


def test_callable_gains_are_evaluated_at_each_step_and_validated() -> None:
    env = ActuationGain(gym.make("esdrl/FetchPush-v0"), lambda t: (1.0, 0.1 * t, -1.0))
    env.reset(seed=0)
    a = np.array([0.5, 0.5, 0.5, 0.3])
    assert env.action(a).tolist() == [0.5, 0.0, -0.5, 0.3]
    assert env.action(a).tolist() == pytest.approx([0.5, 0.05, -0.5, 0.3])
    assert a.tolist() == [0.5, 0.5, 0.5, 0.3]  # the caller's action is not modified
    with pytest.raises(ValueError, match=r"gains\(0\)"):
        bad = ActuationGain(gym.make("esdrl/FetchPush-v0"), lambda t: (1.0, float("nan"), 1.0))
        bad.reset(seed=0)
        bad.step(a)
    with pytest.raises(ValueError, match="gains must be three finite numbers"):
        ActuationGain(gym.make("esdrl/FetchPush-v0"), (1.0, 2.0))
    with pytest.raises(ValueError, match="switch_step must be an integer >= 0 or None, got -1"):
        ActuationGain(gym.make("esdrl/FetchPush-v0"), (1.0, 1.0, 1.0), switch_step=-1)
