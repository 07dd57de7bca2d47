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
    ActionBias,
    ActionDeadzone,
    ActionLatency,
    ActionRotation,
    ActuationGain,
    BlockBias,
    GainDrift,
    GoalBias,
    GripperNoise,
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


# -- issue 36's held-out shifts: latency, deadzone, late rotation, bias, noise, friction ----
def _obs_seq(env: gym.Env[Any, Any], seed: int, actions: list[np.ndarray]) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    out = [np.array(obs["observation"])]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(np.array(obs["observation"]))
    return out


@pytest.mark.parametrize("k", [1, 2, 3])
def test_latency_applies_each_command_exactly_k_steps_late_and_zero_before(k: int) -> None:
    env = ActionLatency(gym.make("esdrl/FetchPickAndPlace-v0"), k)
    rng = np.random.default_rng(k)
    acts = [rng.uniform(-1, 1, 4) for _ in range(12)]
    for _ in range(2):  # reset empties the FIFO
        env.reset(seed=0)
        got = [env.action(a) for a in acts]
        assert all(np.array_equal(g, np.zeros(4)) for g in got[:k])
        assert all(np.array_equal(g, a) for g, a in zip(got[k:], acts[:-k], strict=True))
    # in the simulation: the same as the plain env given k zero actions first, bit for bit
    delayed = _obs_seq(ActionLatency(gym.make("esdrl/FetchPickAndPlace-v0"), k), 5, acts)
    plain = _obs_seq(gym.make("esdrl/FetchPickAndPlace-v0"), 5,
                     [np.zeros(4)] * k + acts[:-k])
    assert all(np.array_equal(d, p) for d, p in zip(delayed, plain, strict=True))
    a = np.array([0.5, 0.5, 0.5, 0.5])
    env.reset(seed=0)
    outs = [env.action(a)]
    a[:] = 0.0  # the caller changes its array: the queued command does not
    outs += [env.action(np.zeros(4)) for _ in range(k)]
    assert outs[k].tolist() == [0.5] * 4 and not outs[k - 1].any()
    assert np.array_equal(ActionLatency(gym.make("esdrl/FetchPush-v0"), 0).action(
        np.array([2.0, 0.1, -3.0, 0.0])), [1.0, 0.1, -1.0, 0.0])  # k = 0: clipped identity


def test_the_deadzone_zeroes_small_commands_and_keeps_or_shifts_the_rest() -> None:
    keep = ActionDeadzone(gym.make("esdrl/FetchPush-v0"), 0.2)
    shift = ActionDeadzone(gym.make("esdrl/FetchPush-v0"), 0.2, shift=True)
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.uniform(-1, 1, 4)
        k, s = keep.action(a), shift.action(a)
        small = np.abs(a[:3]) < 0.2
        assert np.array_equal(k[:3], np.where(small, 0.0, a[:3]))
        assert np.allclose(s[:3], np.where(small, 0.0, a[:3] - 0.2 * np.sign(a[:3])),
                           rtol=0, atol=1e-15)
        assert k[3] == a[3] and s[3] == a[3]  # the fingers pass
    assert keep.action(np.array([0.2, -0.2, 0.19, 0.0])).tolist() == [0.2, -0.2, 0.0, 0.0]
    # a command inside the deadzone is the zero command: the gripper holds, bit for bit
    small = [np.array([0.15, -0.1, 0.05, 0.3])] * 6
    held = _obs_seq(ActionDeadzone(gym.make("esdrl/FetchPush-v0"), 0.2), 2, small)
    still = _obs_seq(gym.make("esdrl/FetchPush-v0"), 2, [np.array([0.0, 0.0, 0.0, 0.3])] * 6)
    assert all(np.array_equal(h, s) for h, s in zip(held, still, strict=True))


def test_a_late_rotation_starts_at_step_k_and_rearms_at_every_reset() -> None:
    env = ActionRotation(gym.make("esdrl/FetchPickAndPlace-v0"), 90.0, switch_step=6)
    forward = np.array([0.5, 0.0, 0.0, 0.0])
    for _ in range(2):
        env.reset(seed=0)
        _gripper_dx(env, np.array([0.0, 0.0, 1.0, 0.0]), 3)  # t = 0-2: clear of the table
        site = env.unwrapped._grip_site  # type: ignore[attr-defined]
        moves = []
        for _ in range(12):  # t = 3-14
            p0 = env.unwrapped.data.site_xpos[site].copy()  # type: ignore[attr-defined]
            env.step(forward)
            moves.append(env.unwrapped.data.site_xpos[site] - p0)  # type: ignore[attr-defined]
        # +x before step 6 (t = 3-5), +y (90 degrees) once the lag of the mocap has passed
        assert all(m[0] > 0.005 for m in moves[1:3])
        assert all(m[1] > 0.005 and abs(m[0]) < 0.3 * m[1] for m in moves[6:])
    env.reset(seed=0)
    got = [env.action(forward) for _ in range(8)]
    assert all(np.array_equal(g, forward) for g in got[:6])
    assert all(np.allclose(g, [0.0, 0.5, 0.0, 0.0], atol=1e-15) for g in got[6:])
    always = ActionRotation(gym.make("esdrl/FetchPush-v0"), 90.0)
    always.reset(seed=0)
    assert np.allclose(always.action(forward), [0.0, 0.5, 0.0, 0.0], atol=1e-15)


def test_an_action_bias_is_added_to_the_cartesian_command_then_clipped() -> None:
    b = (0.3, -0.2, 0.0)
    env = ActionBias(gym.make("esdrl/FetchPickAndPlace-v0"), b)
    rng = np.random.default_rng(3)
    for _ in range(100):
        a = rng.uniform(-1, 1, 4)
        assert np.array_equal(env.action(a), np.r_[np.clip(a[:3] + b, -1, 1), a[3]])
    env.reset(seed=0)
    _gripper_dx(env, np.array([-0.3, 0.2, 1.0, 0.0]), 3)  # up, the planar bias cancelled
    site = env.unwrapped._grip_site  # type: ignore[attr-defined]
    p0 = env.unwrapped.data.site_xpos[site].copy()  # type: ignore[attr-defined]
    for _ in range(10):
        env.step(np.zeros(4))  # commanding no motion drifts along the bias
    d = env.unwrapped.data.site_xpos[site] - p0  # type: ignore[attr-defined]
    assert d[0] > 0.05 and d[1] < -0.03 and d[0] / -d[1] == pytest.approx(1.5, rel=0.2)


def test_gripper_noise_repeats_with_the_seed_differs_across_seeds_and_leaves_the_env_true(
) -> None:
    acts = [np.random.default_rng(9).uniform(-1, 1, 4) for _ in range(10)]

    def run(seed: int, sigma: float) -> tuple[list[Any], list[Any], list[Any], Any]:
        """What the policy saw, the true observations, (reward, d2) per step and the env's
        generator state at the end."""
        env = GripperNoise(gym.make("esdrl/FetchPush-v0"), sigma)
        obs, _ = env.reset(seed=seed)
        seen, true, infos = [obs], [env.unwrapped._get_obs()], []  # type: ignore[attr-defined]
        for a in acts:
            obs, r, _, _, info = env.step(a)
            seen.append(obs)
            true.append(env.unwrapped._get_obs())  # type: ignore[attr-defined]
            infos.append((r, info["d2"]))
        state = env.unwrapped.np_random.bit_generator.state
        return seen, true, infos, state

    def noise_of(seen: list[Any], true: list[Any]) -> np.ndarray:
        return np.array([s["observation"][:3] - t["observation"][:3]
                         for s, t in zip(seen, true, strict=True)])

    seen, true, infos, state = run(4, 0.01)
    again, _, _, _ = run(4, 0.01)
    other, other_true, _, _ = run(5, 0.01)
    plain_seen, plain_true, plain_infos, plain_state = run(4, 0.0)
    assert all(np.array_equal(s["observation"], a["observation"])
               for s, a in zip(seen, again, strict=True))  # same seed: the same noise
    noise = noise_of(seen, true)
    assert np.abs(noise - noise_of(other, other_true)).min() > 0  # another seed: another
    assert 0.003 < float(noise.std()) < 0.03 and np.all(noise != 0)
    for s, t in zip(seen, true, strict=True):
        assert np.allclose(s["observation"][6:9], t["observation"][6:9] - (
            s["observation"][:3] - t["observation"][:3]), atol=1e-6)  # rel. vector consistent
        assert np.array_equal(s["observation"][3:6], t["observation"][3:6])
        assert np.array_equal(s["observation"][9:], t["observation"][9:])
        assert np.array_equal(s["achieved_goal"], t["achieved_goal"])
        assert np.array_equal(s["desired_goal"], t["desired_goal"])
    # the true state, the reward, d2 and the env's generator: those of the plain env
    assert all(np.array_equal(t["observation"], p["observation"])
               for t, p in zip(true, plain_true, strict=True))
    assert infos == plain_infos and state == plain_state
    assert all(np.array_equal(s["observation"], t["observation"])
               for s, t in zip(plain_seen, plain_true, strict=True))  # sigma 0: the identity


def test_the_pnp_friction_families_set_the_block_table_friction() -> None:
    from esdrl.envs.wrappers import BlockFriction
    from esdrl.experiments.episode import make_env
    from esdrl.experiments.families import family

    for name in ("pnp-friction-low", "pnp-friction-high"):
        for sev in family(name).severities[1:]:
            env: Any = make_env(sev.env)
            w = env
            while not isinstance(w, BlockFriction):
                w = w.env
            assert w.mu == sev.value
            model = env.unwrapped.model
            assert model.geom_friction[w.patch_geom, 0] == sev.value
            env.reset(seed=0)
            env.step(np.zeros(4))
            env.close()


@pytest.mark.parametrize(("make", "message"), [
    (lambda e: ActionLatency(e, -1), "steps must be an integer >= 0, got -1"),
    (lambda e: ActionLatency(e, 1.5), "steps must be an integer >= 0, got 1.5"),
    (lambda e: ActionLatency(e, True), "steps must be an integer >= 0, got True"),
    (lambda e: ActionDeadzone(e, 1.0), r"width must lie in \[0, 1\) \(action units\), got 1.0"),
    (lambda e: ActionDeadzone(e, -0.1), r"width must lie in \[0, 1\).*got -0.1"),
    (lambda e: ActionDeadzone(e, float("nan")), "width must be a finite number, got nan"),
    (lambda e: ActionDeadzone(e, 0.1, shift=1), "shift must be True or False, got 1"),
    (lambda e: ActionBias(e, (0.1, 0.2)), r"bias must be three finite numbers, got \(0.1, 0.2\)"),
    (lambda e: ActionBias(e, (0.1, 1.5, 0.0)), r"every \|b_i\| <= 1.*got \(0.1, 1.5, 0.0\)"),
    (lambda e: GripperNoise(e, -0.01), r"sigma must be >= 0 \(m\), got -0.01"),
    (lambda e: GripperNoise(e, "0.01"), "sigma must be a finite number, got '0.01'"),
    (lambda e: ActionRotation(e, 90.0, switch_step=-2),
     "switch_step must be an integer >= 0 or None, got -2"),
])
def test_the_new_wrappers_name_the_bad_parameter_and_its_value(make: Any, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make(gym.make("esdrl/FetchPush-v0"))


def test_the_new_wrappers_are_registered_and_record_their_arguments() -> None:
    from esdrl.envs.registry import wrapper_class
    from esdrl.experiments.episode import EnvSpec, make_env

    for name, kw in (("ActionLatency", {"steps": 2}), ("ActionDeadzone", {"width": 0.1}),
                     ("ActionBias", {"bias": [0.1, 0.1, 0.0]}), ("GripperNoise", {"sigma": 0.01}),
                     ("ActionRotation", {"degrees": 90.0, "switch_step": 5})):
        cls = wrapper_class(name)
        env = make_env(EnvSpec("esdrl/FetchPush-v0", wrappers=((name, kw),), horizon=3))
        assert isinstance(env, cls) and isinstance(env, gym.utils.RecordConstructorArgs)
        assert {k: env._saved_kwargs[k] for k in kw} == kw  # type: ignore[attr-defined]
        env.reset(seed=0)
        env.step(np.zeros(4))
        env.close()
