"""es-rescue: the trigger, the trust region and the ES half's bounds (esdrl.control.es_rescue)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import (
    ESRescueController,
    RescueParams,
    RescueSupervisor,
    make_controller,
)
from esdrl.control.es_rescue import MAX_STEP_BOUND, REACH_NEAR, SUCCESS_D2
from esdrl.envs.wrappers import ActuationGain
from esdrl.rl import load_policy
from esdrl.rl.pretrained import pretrained_dir


def _run(sup: RescueSupervisor, d2: list[float], signal: list[bool]) -> list[int]:
    return [sup.update(t, d, s) for t, (d, s) in enumerate(zip(d2, signal, strict=True))]


def test_a_policy_that_keeps_making_progress_never_hands_over() -> None:
    p = RescueParams(window=5, eps=0.005)
    d2 = [0.3 - 0.01 * t for t in range(26)]  # 1 cm of progress a step, to 0.05 m
    assert _run(RescueSupervisor(p), d2, [True] * len(d2)) == [1] * len(d2)


def test_no_handoff_before_the_first_contact_whatever_the_progress() -> None:
    sup = RescueSupervisor(RescueParams(window=3))
    assert _run(sup, [0.3] * 50, [False] * 50) == [1] * 50
    assert sup.handoffs == []


def test_a_stall_after_contact_hands_over_once_w_rl_steps_have_passed() -> None:
    p = RescueParams(window=4, eps=0.005, recency=10, release=100)
    d2 = [0.3, 0.25, 0.2] + [0.2] * 10
    sup = RescueSupervisor(p)
    beta = _run(sup, d2, [True] * len(d2))
    # Armed at t = 0; the window d2_{t-4}..d2_t first shows < eps of progress at t = 6.
    assert sup.handoffs == [6] and sup.reasons[0] == "stall"
    assert beta[:6] == [1] * 6 and beta[6] == 0


def test_no_handoff_once_the_block_is_within_the_success_distance() -> None:
    d2 = [0.3, 0.1] + [SUCCESS_D2 * 0.9] * 40
    sup = RescueSupervisor(RescueParams(window=3))
    assert set(_run(sup, d2, [True] * len(d2))) == {1}


def test_no_handoff_when_the_contact_is_older_than_the_recency_window() -> None:
    d2 = [0.3] * 40
    signal = [True] + [False] * 39
    sup = RescueSupervisor(RescueParams(window=3, recency=2))
    assert set(_run(sup, d2, signal)) == {1}


def test_growth_on_a_reversed_plant_hands_over_within_w_steps_of_the_reversal() -> None:
    w, k = 20, 40
    # The policy brings the block to 0.15 m, then the plant reverses and d2 grows 2 cm a step.
    d2 = [0.3 - 0.005 * t for t in range(k)] + [0.105 + 0.02 * j for j in range(1, 40)]
    sup = RescueSupervisor(RescueParams(window=w, eps=0.001, growth=0.03, release=100))
    _run(sup, d2, [True] * len(d2))
    assert sup.handoffs and k <= sup.handoffs[0] <= k + w
    assert sup.reasons[0] == "growth"


def test_the_trust_region_reverts_to_rl_and_disables_the_trigger_for_the_episode() -> None:
    p = RescueParams(window=3, eps=0.005, trust=0.05, release=100)
    sup = RescueSupervisor(p)
    stall = [0.3, 0.3, 0.3, 0.3, 0.3]
    _run(sup, stall, [True] * 5)
    assert sup.beta == 0 and sup.handoffs == [3]
    # ES makes it worse: beyond d2_h + Delta = 0.35 it reverts at once, for good.
    after = [0.32, 0.34, 0.36] + [0.36] * 30
    beta = [sup.update(5 + j, d, True) for j, d in enumerate(after)]
    assert beta[:2] == [0, 0] and beta[2] == 1
    assert sup.reasons[1] == "trust"
    assert set(beta[2:]) == {1} and sup.handoffs == [3]


def test_an_es_stall_returns_to_rl_after_2w_steps_and_the_trigger_can_fire_again() -> None:
    p = RescueParams(window=3, eps=0.005, trust=1.0, release=100)
    sup = RescueSupervisor(p)
    beta = _run(sup, [0.3] * 30, [True] * 30)
    # Handoff at 3, ES stalls from 3 to 9 (2W = 6 steps), RL for W steps, again.
    assert sup.handoffs == [3, 12, 21]
    assert sup.reasons == ["stall", "es-stall"] * 3
    assert beta[3:9] == [0] * 6 and beta[9] == 1


def test_a_lost_contact_returns_the_arm_to_rl() -> None:
    p = RescueParams(window=3, recency=10, release=2, trust=1.0)
    sup = RescueSupervisor(p)
    _run(sup, [0.3] * 5, [True] * 5)
    assert sup.beta == 0
    beta = [sup.update(5 + j, 0.3, False) for j in range(3)]
    assert beta == [0, 0, 1] and sup.reasons[-1] == "lost"


@settings(max_examples=60, deadline=None)
@given(
    alpha=st.floats(0.0, 1.2), k=st.floats(0.1, 300.0), dt=st.floats(0.05, 0.37),
    window=st.integers(1, 25), trust=st.floats(0.01, 0.5),
    reach=st.sampled_from([0.0, 0.05, 0.5, 1.2]),
    d2=st.lists(st.floats(0.0, 1.5), min_size=5, max_size=120),
    signal=st.lists(st.booleans(), min_size=120, max_size=120),
    seed=st.integers(0, 2**16),
)
def test_es_actions_respect_the_step_bound_and_the_trust_region_is_never_exceeded_twice(
    alpha: float, k: float, dt: float, window: int, trust: float, reach: float,
    d2: list[float], signal: list[bool], seed: int,
) -> None:
    cap = (MAX_STEP_BOUND / dt) ** 2 / 1.75 * 0.99
    alpha, reach = min(alpha, cap), min(reach, cap)
    p = RescueParams(alpha=alpha, k=k, dt=dt, window=window, trust=trust, reach_alpha=reach)
    rng = np.random.default_rng(seed)
    pol = lambda obs: rng.uniform(-1, 1, 4)  # noqa: E731
    ctrl = ESRescueController(pol, p, task="push")
    obs = {"observation": np.zeros(25), "desired_goal": np.zeros(3),
           "achieved_goal": np.zeros(3)}
    ctrl.reset(obs, {})
    bound = p.es_params().make_es().step_bound
    reach_bound = p.reach_params().make_es().step_bound if p.reaches else None
    held = None
    prev_mode = "rl"
    for t, d in enumerate(d2):
        a = ctrl.act(obs, {"d2": d, "d1": d2[-1 - t % len(d2)], "contact": signal[t]})
        mode = ctrl.supervisor.mode
        assert a.shape == (4,) and np.all(np.abs(a) <= 1.0)
        if prev_mode == mode == "es":  # an ES step (not the handoff): bounded by dt*sqrt(a w)
            assert np.all(np.abs(a[:3]) <= bound + 1e-12)
            assert a[3] == held  # the gripper command is held
        if prev_mode == mode == "reach":  # the approach arm's ES step, within its own bound
            assert reach_bound is not None and np.all(np.abs(a[:3]) <= reach_bound + 1e-12)
        if prev_mode != "es" and mode == "es":
            held = a[3]
        prev_mode = mode
    # After a trust-region revert no handoff follows, nor an approach after its own.
    sup = ctrl.supervisor
    if "trust" in sup.reasons:
        i = sup.reasons.index("trust")
        assert sup.reasons[i + 1:] == []
    if "reach-trust" in sup.reasons:
        i = sup.reasons.index("reach-trust")
        assert not [r for r in sup.reasons[i + 1:] if r.startswith("reach-")]


def test_rescue_params_refuse_a_bang_bang_step_and_name_the_parameter() -> None:
    with pytest.raises(ValueError, match="step bound"):
        RescueParams(alpha=3.0, k=30.0)
    with pytest.raises(ValueError, match=r"RescueParams\.window"):
        RescueParams(window=0)
    with pytest.raises(ValueError, match=r"RescueParams\.trust"):
        RescueParams(trust=-1.0)
    with pytest.raises(ValueError, match="unknown keys"):
        RescueParams.from_dict({"alpha": 0.1, "wndow": 3})
    assert RescueParams.from_dict(RescueParams().to_dict()) == RescueParams()


@pytest.fixture(scope="module")
def push_policy():  # type: ignore[no-untyped-def]
    return load_policy(pretrained_dir("push"), env_id="esdrl/FetchPush-v0")


def _episode(env: gym.Env, ctrl, seed: int, steps: int):  # type: ignore[no-untyped-def]
    obs, info = env.reset(seed=seed)
    ctrl.reset(obs, info)
    acts, betas = [], []
    for _ in range(steps):
        a = ctrl.act(obs, info)
        acts.append(a)
        betas.append(ctrl.beta)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    return np.array(acts), betas, info


def test_with_a_policy_that_succeeds_every_action_is_the_policys_bit_for_bit(push_policy) -> None:  # type: ignore[no-untyped-def]
    env = gym.make("esdrl/FetchPush-v0")
    rescue = make_controller("es-rescue", task="push", policy=push_policy,
                             params=RescueParams(alpha=0.3, k=30.0))
    rl = make_controller("rl", task="push", policy=push_policy)
    checked = 0
    for seed in range(1_000_000, 1_000_006):
        a_rl, _, info = _episode(env, rl, seed, 50)
        if not info["is_success"]:
            continue
        a_es, betas, _ = _episode(env, rescue, seed, 50)
        assert set(betas) == {1}
        assert a_es.tobytes() == a_rl.tobytes()
        checked += 1
    assert checked >= 4  # the shipped policy succeeds on most nominal episodes
    env.close()


def test_on_pick_and_place_reversed_after_the_grasp_es_takes_over() -> None:
    pol = load_policy(pretrained_dir("pick-and-place"), env_id="esdrl/FetchPickAndPlace-v0")
    env = ActuationGain(gym.make("esdrl/FetchPickAndPlace-v0", max_episode_steps=100),
                        (-1.0, -1.0, 1.0), switch_step=30)
    ctrl = make_controller("es-rescue", task="pick-and-place", policy=pol,
                           params=RescueParams(alpha=0.3, k=30.0, window=20))
    fired = 0
    for seed in range(1_000_000, 1_000_004):
        _, betas, _ = _episode(env, ctrl, seed, 100)
        if ctrl.handoffs:
            fired += 1
            assert betas[ctrl.handoffs[0]] == 0
    assert fired >= 3
    env.close()


def test_no_handoff_while_the_goal_moves_more_than_still_over_the_window() -> None:
    p = RescueParams(window=3, still=0.01)
    sup = RescueSupervisor(p)
    goals = [np.array([1.3 + 0.005 * t, 0.75, 0.42]) for t in range(30)]  # 0.5 cm a step
    beta = [sup.update(t, 0.3, True, goals[t]) for t in range(30)]
    assert set(beta) == {1}
    sup.reset()
    still = np.array([1.3, 0.75, 0.42])
    beta = [sup.update(t, 0.3, True, still) for t in range(30)]
    assert 0 in beta


def test_the_goal_half_keeps_the_policy_acting_on_a_bounded_goal_offset() -> None:
    rho = 0.04
    p = RescueParams(half="goal", alpha=1e-3, k=50.0, bound=rho, window=3, trust=10.0)
    seen: list[np.ndarray] = []

    def pol(obs):  # type: ignore[no-untyped-def]
        seen.append(np.array(obs["desired_goal"]))
        return np.array([0.1, -0.2, 0.3, -1.0])

    ctrl = ESRescueController(pol, p, task="push")
    g = np.array([1.3, 0.75, 0.42])
    obs = {"observation": np.zeros(25), "desired_goal": g.copy(), "achieved_goal": np.zeros(3)}
    ctrl.reset(obs, {})
    rng = np.random.default_rng(0)
    betas = []
    for _t in range(80):
        a = ctrl.act(obs, {"d2": 0.3 + 0.01 * rng.standard_normal(), "contact": True})
        betas.append(ctrl.beta)
        assert a.tolist() == [0.1, -0.2, 0.3, -1.0]  # every action is the policy's
    t_h = betas.index(0)
    # Up to and at the handoff the policy sees the true goal; after it, g + theta, |theta| <= rho.
    assert all(np.array_equal(s, g) for s in seen[: t_h + 1])
    offs = np.array(seen[t_h + 1:]) - g
    assert np.all(np.abs(offs) <= rho + 1e-12) and np.abs(offs).max() > 0
    assert set(betas[t_h:]) == {0}  # only the trust region releases the goal half


# -- the approach arm (ES on d1 before the first switch signal) ------------------------------
def _reach_run(sup: RescueSupervisor, d1: list[float], signal: list[bool]) -> list[int]:
    return [sup.update(t, 0.3, s, None, d) for t, (d, s) in
            enumerate(zip(d1, signal, strict=True))]


def test_the_approach_arm_is_off_by_default_and_its_fields_stay_out_of_the_setting() -> None:
    off = RescueParams()
    assert not off.reaches and "reach_alpha" not in off.to_dict()  # keys of before the arm
    on = RescueParams(reach_alpha=0.5, reach_k=20.0)
    assert on.reaches and on.to_dict()["reach_alpha"] == 0.5
    assert RescueParams.from_dict(on.to_dict()) == on
    with pytest.raises(ValueError, match=r"RescueParams\.reach_alpha"):
        RescueParams(reach_alpha=-0.1)
    with pytest.raises(ValueError, match="approach arm's step bound"):
        RescueParams(reach_alpha=3.0)
    # Off, it never fires before the first signal, and needs no d1.
    sup = RescueSupervisor(RescueParams(window=3))
    assert _run(sup, [0.3] * 10, [False] * 10) == [1] * 10


def test_the_approach_arm_takes_over_when_reaching_stalls_and_returns_at_the_signal() -> None:
    p = RescueParams(window=3, eps=0.005, reach_alpha=0.5)
    sup = RescueSupervisor(p)
    betas = _reach_run(sup, [0.2] * 8, [False] * 5 + [True] * 3)
    assert betas[:3] == [1, 1, 1] and betas[3:5] == [0, 0]  # W RL steps, then the stall
    assert sup.handoffs == [3] and betas[5:] == [1, 1, 1]  # the first contact: back to RL
    assert sup.reasons == ["reach-stall", "reached"] and sup.mode == "rl"
    # Within d1* of the block it never takes over, stall or not.
    near = RescueSupervisor(p)
    assert _reach_run(near, [REACH_NEAR - 0.01] * 10, [False] * 10) == [1] * 10


def test_the_approach_arms_trust_region_ends_it_for_the_episode() -> None:
    p = RescueParams(window=3, eps=0.005, trust=0.05, reach_alpha=0.5)
    sup = RescueSupervisor(p)
    d1 = [0.2] * 4 + [0.26] + [0.3] * 20  # handoff at 0.2, then 6 cm worse: beyond Delta
    betas = _reach_run(sup, d1, [False] * len(d1))
    assert sup.handoffs == [3] and betas[4] == 1 and set(betas[4:]) == {1}
    assert sup.reasons == ["reach-stall", "reach-trust"]


def test_in_the_approach_arm_es_moves_the_arm_within_its_bound_and_the_gripper_is_the_policys(
) -> None:
    p = RescueParams(window=2, eps=0.005, reach_alpha=0.4, reach_k=30.0, trust=10.0)
    grips = iter(np.tile([-1.0, 1.0], 50))
    pol = lambda obs: np.array([0.9, -0.9, 0.5, next(grips)])  # noqa: E731
    ctrl = ESRescueController(pol, p, task="push")
    obs = {"observation": np.zeros(25), "desired_goal": np.zeros(3),
           "achieved_goal": np.zeros(3)}
    ctrl.reset(obs, {})
    bound = p.reach_params().make_es().step_bound
    modes = []
    for t in range(40):
        a = ctrl.act(obs, {"d2": 0.3, "d1": 0.2 + 0.001 * math.sin(t), "contact": False})
        modes.append(ctrl.supervisor.mode)
        if t > 0 and modes[-2] == modes[-1] == "reach":
            assert np.all(np.abs(a[:3]) <= bound + 1e-12)
        if modes[-1] == "reach":
            assert a[3] == (-1.0 if t % 2 == 0 else 1.0)  # the policy's gripper, live
    assert modes[2] == "reach" and "reach" in modes


def test_on_pick_and_place_with_a_rotated_frame_the_approach_arm_reaches_a_grasp() -> None:
    """A 90-degree rotation of the planar command: the policy never grasps the block; with
    the approach arm, ES brings the gripper to it and the policy closes on it."""
    from esdrl.envs.wrappers import ActionRotation

    pol = load_policy(pretrained_dir("pick-and-place"), env_id="esdrl/FetchPickAndPlace-v0")
    env = ActionRotation(gym.make("esdrl/FetchPickAndPlace-v0", max_episode_steps=100), 90.0)
    rl = make_controller("rl", task="pick-and-place", policy=pol)
    reach = make_controller("es-rescue", task="pick-and-place", policy=pol, params=RescueParams(
        alpha=0.3, k=30.0, window=10, trust=0.1, reach_alpha=1.0, reach_k=30.0))

    def grasped(ctrl, seed: int) -> bool:  # type: ignore[no-untyped-def]
        obs, info = env.reset(seed=seed)
        ctrl.reset(obs, info)
        for _ in range(100):
            obs, _, term, trunc, info = env.step(ctrl.act(obs, info))
            if info["grasp"]:
                return True
            if term or trunc:
                break
        return False

    seeds = range(1_000_000, 1_000_006)
    n_rl = sum(grasped(rl, seed) for seed in seeds)
    n_reach = sum(grasped(reach, seed) for seed in seeds)
    assert n_rl == 0 and n_reach >= 4
    env.close()
