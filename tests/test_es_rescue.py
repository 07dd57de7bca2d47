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


# -- the plant watch: flip detector, probation, slow-plant guard ------------------------------
_OLD_KEYS = {"alpha", "k", "dt", "window", "eps", "growth", "recency", "release", "trust",
             "still", "half", "bound", "omegas", "dither"}
_U = np.array([0.03, 0.0, 0.0])  # a 3 cm command along x


def test_the_plant_watch_is_off_by_default_and_keeps_the_old_keys() -> None:
    off = RescueParams()
    assert not off.flips and not off.watches and off.probation == 0
    assert set(off.to_dict()) == _OLD_KEYS  # the episode keys of before the watch
    assert set(RescueParams(reach_alpha=0.5).to_dict()) == _OLD_KEYS | {"reach_alpha",
                                                                         "reach_k"}
    on = RescueParams(flip_steps=3, probation=10, slow_gain=0.2)
    assert {"flip_steps", "flip_c", "flip_min", "probation", "probation_rise",
            "slow_gain"} <= set(on.to_dict())
    assert RescueParams.from_dict(on.to_dict()) == on
    # A part that is off but given a non-default value is kept (the round trip is exact).
    odd = RescueParams(flip_c=0.5)
    assert RescueParams.from_dict(odd.to_dict()) == odd and "flip_steps" in odd.to_dict()


@pytest.mark.parametrize(("kw", "name"), [
    ({"flip_steps": -1}, "flip_steps"), ({"flip_steps": 2.5}, "flip_steps"),
    ({"flip_c": -0.1}, "flip_c"), ({"flip_min": 0.0}, "flip_min"),
    ({"probation": -3}, "probation"), ({"probation_rise": 0.0}, "probation_rise"),
    ({"slow_gain": -0.1}, "slow_gain"), ({"slow_gain": 1.0}, "slow_gain"),
    ({"slow_gain": math.nan}, "slow_gain"),
])
def test_the_plant_watchs_parameters_are_validated_by_name(kw: dict, name: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(ValueError, match=rf"RescueParams\.{name}"):
        RescueParams(**kw)


def test_the_flip_detector_and_probation_need_the_action_half() -> None:
    with pytest.raises(ValueError, match="flip_steps and probation need half='action'"):
        RescueParams(half="goal", flip_steps=3)
    with pytest.raises(ValueError, match="half='action'"):
        RescueParams(half="goal", probation=5)
    assert RescueParams(half="goal", slow_gain=0.2).slow_gain == 0.2


def _watch_run(sup: RescueSupervisor, d2: list[float], signal: list[bool],
               motion: list[tuple[np.ndarray, np.ndarray] | None]) -> list[int]:
    return [sup.update(t, d, s, None, None, m)
            for t, (d, s, m) in enumerate(zip(d2, signal, motion, strict=True))]


def test_a_plant_moving_against_the_command_hands_over_at_once_for_good() -> None:
    p = RescueParams(window=20, trust=1.0, release=2, flip_steps=3, flip_c=0.3)
    sup = RescueSupervisor(p)
    n = 60
    fwd, back = (0.6 * _U, _U), (-0.6 * _U, _U)
    # Armed at t = 0, the plant follows until t = 5, then moves against the command.
    motion = [None] + [fwd] * 5 + [back] * (n - 6)
    betas = _watch_run(sup, [0.3] * n, [True] * 8 + [False] * (n - 8), motion)
    # Flip steps at t = 6, 7, 8: the run is complete at t = 8; no W = 20 steps of wait.
    assert sup.flips == [8] and sup.handoffs == [8] and sup.reasons == ["flip"]
    assert betas[:8] == [1] * 8 and set(betas[8:]) == {0}
    # Contact lost from t = 8 (release 2) and no progress for > 2W: ES keeps the arm.
    assert sup.for_good and sup.mode == "es"
    # The trust region still gives the arm back, for good.
    assert sup.update(n, 0.3 + 1.01, True, None, None, back) == 1
    assert sup.reasons[-1] == "trust"
    assert sup.update(n + 1, 1.31, True, None, None, back) == 1 and sup.handoffs == [8]


def test_small_commands_neither_count_nor_break_a_run_and_a_good_step_does() -> None:
    p = RescueParams(window=20, flip_steps=3, flip_min=0.01)
    tiny = (-np.array([0.004, 0.0, 0.0]), np.array([0.005, 0.0, 0.0]))  # |u| = 5 mm
    back, fwd = (-0.5 * _U, _U), (0.5 * _U, _U)
    sup = RescueSupervisor(p)
    _watch_run(sup, [0.3] * 6, [True] * 6, [None, back, tiny, back, tiny, back])
    assert sup.flips == [5] and sup.reasons == ["flip"]
    sup = RescueSupervisor(p)
    _watch_run(sup, [0.3] * 7, [True] * 7, [None, back, back, fwd, back, back, tiny])
    assert sup.flips == [] and sup.handoffs == []
    # A weak plant (d . u > 0) is no flip, however weak: the detector is silent.
    sup = RescueSupervisor(p)
    _watch_run(sup, [0.3] * 10, [True] * 10, [None] + [(0.05 * _U, _U)] * 9)
    assert sup.flips == [] and sup.handoffs == []


def test_the_flip_waits_for_the_arming_and_is_off_after_the_trust_region() -> None:
    p = RescueParams(window=3, eps=0.005, trust=0.05, release=100, flip_steps=2)
    back = (-0.5 * _U, _U)
    sup = RescueSupervisor(p)
    # No switch signal yet: the run completes at t = 2 but nothing is armed.
    _watch_run(sup, [0.3] * 4, [False] * 4, [None, back, back, back])
    assert sup.flips == [2] and sup.handoffs == []
    # The first signal at t = 4: the run is still complete, ES takes over at once.
    assert sup.update(4, 0.3, True, None, None, back) == 0 and sup.reasons == ["flip"]
    # Within the success distance no flip handoff: a plant that is done needs no rescue.
    near = RescueSupervisor(p)
    _watch_run(near, [0.04] * 5, [True] * 5, [None] + [back] * 4)
    assert near.handoffs == []
    # After the trust region, no flip hands over either.
    sup = RescueSupervisor(p)
    _watch_run(sup, [0.3] * 4 + [0.36] + [0.36] * 5, [True] * 10, [None] * 5 + [back] * 5)
    assert sup.reasons == ["stall", "trust"] and sup.flips == [6] and sup.handoffs == [3]


def test_a_flip_while_es_holds_the_arm_drops_the_es_stall_release() -> None:
    p = RescueParams(window=3, eps=0.005, trust=1.0, release=100, flip_steps=2)
    back = (-0.5 * _U, _U)
    sup = RescueSupervisor(p)
    # Stall handoff at t = 3 (no watch yet), then ES's own commands go the wrong way.
    betas = _watch_run(sup, [0.3] * 30, [True] * 30, [None] * 4 + [back] * 26)
    assert sup.handoffs == [3] and sup.flips == [5] and sup.for_good
    assert sup.reasons == ["stall"] and set(betas[3:]) == {0}  # no es-stall at t = 9
    # Without the detector the same run hands back at 9 (the old behaviour).
    old = RescueSupervisor(RescueParams(window=3, eps=0.005, trust=1.0, release=100))
    _watch_run(old, [0.3] * 30, [True] * 30, [None] * 4 + [back] * 26)
    assert old.reasons[:2] == ["stall", "es-stall"] and old.handoffs[:2] == [3, 12]


def test_a_rise_of_d2_in_the_probation_sends_the_arm_back_to_es_for_good() -> None:
    p = RescueParams(window=5, eps=0.005, trust=1.0, release=100, probation=5,
                     probation_rise=0.03)
    sup = RescueSupervisor(p)
    # Stall handoff at 5, es-stall release at 15 (2W) with d2 = 0.3; then the policy makes
    # d2 rise: 0.335 > 0.3 + r at t = 17, within the probation (15-20).
    d2 = [0.3] * 16 + [0.31, 0.335, 0.34] + [0.34] * 30
    betas = _run(sup, d2, [True] * len(d2))
    assert sup.reasons == ["stall", "es-stall", "probation"] and sup.handoffs == [5, 17]
    assert betas[15:17] == [1, 1] and set(betas[17:]) == {0} and sup.for_good
    # Off (P = 0), the rise waits for the trigger's W RL steps, as before, and ES is
    # released again by its own stall.
    off = RescueSupervisor(RescueParams(window=5, eps=0.005, trust=1.0, release=100))
    _run(off, d2, [True] * len(d2))
    assert off.handoffs[:2] == [5, 20] and off.reasons[2:4] == ["stall", "es-stall"]
    # The same rise after the probation window is no probation failure.
    late = RescueSupervisor(p)
    d2 = [0.3] * 22 + [0.34] * 3
    _run(late, d2, [True] * len(d2))
    assert "probation" not in late.reasons and not late.for_good


def test_the_slow_plant_guard_vetoes_stall_handoffs_after_a_slow_approach() -> None:
    w = 5
    p = RescueParams(window=w, eps=0.005, growth=0.03, release=100, slow_gain=0.2)
    # Approach (no signal) for 8 steps at a realised gain 0.06 along the command, then a
    # stall after the grasp: the trigger would fire at t = 13; the guard vetoes it.
    motion = [None] + [(0.06 * _U, _U)] * 7 + [(0.0 * _U, _U)] * 12
    sig = [False] * 8 + [True] * 12
    sup = RescueSupervisor(p)
    assert set(_watch_run(sup, [0.3] * 20, sig, motion)) == {1}
    assert sup.slow and sup.vetoes and sup.vetoes[0] == 13 and sup.handoffs == []
    # Growth is not vetoed.
    grow = RescueSupervisor(p)
    _watch_run(grow, [0.3] * 14 + [0.31, 0.32, 0.33, 0.34, 0.35, 0.36], sig, motion)
    assert grow.reasons and grow.reasons[0] == "growth"
    # A full-gain approach (0.63), one rotated by 60 degrees (g_hat 0.3 <= g_s but outside
    # the 45-degree cone) and too short a one (W - 1 counted steps) are not slow.
    c, s60 = math.cos(math.pi / 3), math.sin(math.pi / 3)
    rotated = 0.6 * np.array([c * _U[0], s60 * _U[0], 0.0])
    p = RescueParams(window=w, eps=0.005, growth=0.03, release=100, slow_gain=0.35)
    for approach, n in (((0.63 * _U, _U), 7), ((rotated, _U), 7), ((0.06 * _U, _U), w - 2)):
        m = [None] + [approach] * n + [(0.0 * _U, _U)] * (19 - n)
        s = [False] * (n + 1) + [True] * (19 - n)
        other = RescueSupervisor(p)
        _watch_run(other, [0.3] * 20, s, m)
        assert not other.slow and other.handoffs and other.reasons[0] == "stall"


@pytest.fixture(scope="module")
def pnp_policy():  # type: ignore[no-untyped-def]
    return load_policy(pretrained_dir("pick-and-place"), env_id="esdrl/FetchPickAndPlace-v0")


#: Settings version 8's pick-and-place es-rescue (approach arm on, no plant watch): the
#: base the watch's mechanism tests below were written on, kept so they test the same thing.
_PNP_V8 = RescueParams(
    alpha=0.036089493703971555, k=323.565651706897, dt=0.7180783208205241, window=10,
    eps=0.005, growth=0.03, recency=10, release=10, trust=0.1, still=0.01, half="action",
    bound=0.1, omegas=(1.0, 1.375, 1.75), dither="cos",
    reach_alpha=0.153702188471403, reach_k=27.96005107655641)


def _pnp_setting(**watch: object) -> RescueParams:
    """Version 8's pick-and-place setting with the watch's parts given here."""
    from dataclasses import replace

    return replace(_PNP_V8, **watch)  # type: ignore[arg-type]


def _shipped_watch_off(task: str) -> RescueParams:
    """The shipped setting of ``task`` with its plant watch turned off."""
    from dataclasses import replace

    from esdrl.experiments.settings import es_params

    p = es_params(task, "es-rescue")
    assert isinstance(p, RescueParams)
    return replace(p, flip_steps=0, probation=0, slow_gain=0.0)


_WATCH_ON = {"flip_steps": 3, "flip_c": 0.3, "probation": 10, "probation_rise": 0.03,
             "slow_gain": 0.2}


def test_on_the_nominal_plant_the_watch_is_silent_and_the_episodes_are_unchanged(
        pnp_policy, push_policy) -> None:  # type: ignore[no-untyped-def]
    from esdrl.experiments.settings import es_params

    for task, env_id, pol, off, on in (
            ("pick-and-place", "esdrl/FetchPickAndPlace-v0", pnp_policy, _pnp_setting(),
             replace_watch(_pnp_setting(), "pick-and-place")),
            ("push", "esdrl/FetchPush-v0", push_policy, RescueParams(alpha=0.3, k=30.0),
             replace_watch(RescueParams(alpha=0.3, k=30.0), "push")),
            # the shipped settings (version 9: the watch on), against themselves without it
            ("pick-and-place", "esdrl/FetchPickAndPlace-v0", pnp_policy,
             _shipped_watch_off("pick-and-place"), es_params("pick-and-place", "es-rescue")),
            ("push", "esdrl/FetchPush-v0", push_policy, _shipped_watch_off("push"),
             es_params("push", "es-rescue"))):
        assert isinstance(on, RescueParams) and on.watches and not off.watches
        env = gym.make(env_id, max_episode_steps=100)
        a_ctrl = make_controller("es-rescue", task=task, policy=pol, params=off)
        b_ctrl = make_controller("es-rescue", task=task, policy=pol, params=on)
        for seed in range(1_000_000, 1_000_005):
            a_off, beta_off, _ = _episode(env, a_ctrl, seed, 100)
            a_on, beta_on, _ = _episode(env, b_ctrl, seed, 100)
            sup = b_ctrl.supervisor  # type: ignore[attr-defined]
            assert sup.flips == [] and sup.vetoes == [] and not sup.slow, (task, seed)
            assert "flip" not in sup.reasons and "probation" not in sup.reasons
            assert a_on.tobytes() == a_off.tobytes() and beta_on == beta_off, (task, seed)
        env.close()


def replace_watch(p: RescueParams, task: str) -> RescueParams:
    from dataclasses import replace

    # The goal half (push's) takes only the slow-plant guard.
    kw = _WATCH_ON if p.half == "action" else {"slow_gain": _WATCH_ON["slow_gain"]}
    return replace(p, **kw)  # type: ignore[arg-type]


def test_on_a_plant_reversed_after_the_grasp_the_flip_hands_over_and_es_keeps_the_arm(
        pnp_policy) -> None:  # type: ignore[no-untyped-def]
    env = ActuationGain(gym.make("esdrl/FetchPickAndPlace-v0", max_episode_steps=100),
                        (1.0, -1.0, 1.0), switch_step=30)  # pnp-reverse-y, k = 30
    ctrl = make_controller("es-rescue", task="pick-and-place", policy=pnp_policy,
                           params=_pnp_setting(flip_steps=3))
    flipped = 0
    for seed in range(1_000_000, 1_000_004):
        _, betas, _ = _episode(env, ctrl, seed, 100)
        sup = ctrl.supervisor  # type: ignore[attr-defined]
        if "flip" in sup.reasons:
            flipped += 1
            assert all(f >= 30 for f in sup.flips)  # never before the reversal
            i = sup.reasons.index("flip")
            # After the flip only the trust region may give the arm back.
            assert not {"es-stall", "lost"} & set(sup.reasons[i + 1:])
            if "trust" not in sup.reasons[i:]:  # ES has held the arm since the flip
                assert sup.reasons[-1] == "flip" and set(betas[sup.handoffs[-1]:]) == {0}
    assert flipped >= 3
    env.close()


def test_at_gain_0_1_the_flip_is_silent_and_the_guard_vetoes_the_stall_handoffs(
        pnp_policy) -> None:  # type: ignore[no-untyped-def]
    env = ActuationGain(gym.make("esdrl/FetchPickAndPlace-v0", max_episode_steps=100),
                        (0.1, 0.1, 0.1))  # pnp-gain 0.1
    rl = make_controller("rl", task="pick-and-place", policy=pnp_policy)
    ctrl = make_controller("es-rescue", task="pick-and-place", policy=pnp_policy,
                           params=_pnp_setting(**_WATCH_ON))
    vetoed = 0
    for seed in range(1_000_000, 1_000_004):
        a_rl, _, _ = _episode(env, rl, seed, 100)
        a, _, _ = _episode(env, ctrl, seed, 100)
        sup = ctrl.supervisor  # type: ignore[attr-defined]
        assert sup.slow and sup.flips == [] and "stall" not in sup.reasons, seed
        vetoed += bool(sup.vetoes)
        if not sup.handoffs:  # no handoff: the episode is RL-only's, bit for bit
            assert a.tobytes() == a_rl.tobytes()
    assert vetoed >= 1
    env.close()


def test_the_slow_plant_guard_also_vetoes_the_approach_arms_stall() -> None:
    w = 5
    p = RescueParams(window=w, eps=0.005, reach_alpha=0.5, slow_gain=0.2)
    slow = [None] + [(0.06 * _U, _U)] * 29
    sup = RescueSupervisor(p)
    betas = [sup.update(t, 0.3, False, None, 0.2, m) for t, m in enumerate(slow)]
    assert set(betas) == {1} and sup.slow and sup.vetoes and sup.handoffs == []
    # The same d1 stall on a full-gain approach: the approach arm takes over, as before.
    fast = RescueSupervisor(p)
    [fast.update(t, 0.3, False, None, 0.2, (0.63 * _U, _U) if t else None) for t in range(30)]
    assert not fast.slow and fast.reasons[0] == "reach-stall"
    # A d1 rise on the slow plant is growth, and is not vetoed.
    grow = RescueSupervisor(p)
    d1 = [0.2] * 10 + [0.2 + 0.01 * j for j in range(1, 21)]
    [grow.update(t, 0.3, False, None, d, m) for t, (d, m) in enumerate(zip(d1, slow,
                                                                          strict=True))]
    assert grow.slow and grow.reasons[0] == "reach-growth"
