"""Tests of the controllers in `esdrl.control`: the switch, warm start, held gripper, bounds,
re-acquisition, on scripted info sequences and on one real env episode; and the bad
observations, costs and policies they refuse, named."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from _helpers import SHIPPED
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import (
    CONTROLLERS,
    REGISTRY,
    ESController,
    ESDRLController,
    ESParams,
    RLController,
    Supervisor,
    beta_switch,
    make_controller,
)
from esdrl.rl import load_policy

FloatArray = NDArray[np.float64]


class CountingPolicy:
    """A fake policy whose action encodes the call's step: a_RL(t) is known in advance."""

    def __init__(self) -> None:
        self.calls: list[int] = []

    @staticmethod
    def action_at(t: int) -> FloatArray:
        return np.array([0.1 + 0.01 * t, -0.2, 0.05 * (t % 3), -0.5 + 0.02 * t])

    def __call__(self, obs: dict[str, Any]) -> FloatArray:
        t = int(obs["t"][0])
        self.calls.append(t)
        return self.action_at(t)


def _obs(t: int) -> dict[str, Any]:
    return {"t": np.array([t])}


def _info(signal: bool, *, d2: float = 0.2, key: str = "contact") -> dict[str, Any]:
    info = {"d1": 0.05, "d2": d2, "contact": False, "grasp": False}
    info[key] = signal
    return info


def _drive(ctrl: Any, signals: Sequence[bool], key: str = "contact",
           d2: Sequence[float] | None = None) -> tuple[list[FloatArray], list[int]]:
    ctrl.reset(_obs(0), _info(signals[0], key=key))
    actions, betas = [], []
    for t, s in enumerate(signals):
        cost = 0.3 - 0.001 * t if d2 is None else d2[t]
        actions.append(ctrl.act(_obs(t), _info(s, d2=cost, key=key)))
        betas.append(ctrl.beta)
    return actions, betas


INC = ESParams(alpha=0.02, k=5.0, reading="increment")
DIRECT = ESParams(alpha=0.5, k=5.0, reading="direct")


# -- the switch (eq. beta_switch) ------------------------------------------------------------
@pytest.mark.parametrize("params", [INC, DIRECT], ids=["increment", "direct"])
def test_switch_happens_exactly_at_the_first_contact_step(params: ESParams) -> None:
    pi = CountingPolicy()
    ctrl = ESDRLController(pi, params, task="push")
    signals = [False, False, False, True, False, True, False, False]
    actions, betas = _drive(ctrl, signals)
    assert betas == [1, 1, 1, 0, 0, 0, 0, 0]
    assert ctrl.t_c == 3
    # RL acted before t_c and once more at t_c (for the warm start), never after.
    assert pi.calls == [0, 1, 2, 3]
    for t in range(3):
        np.testing.assert_array_equal(actions[t], pi.action_at(t))
    np.testing.assert_array_equal(actions[3], pi.action_at(3))  # eq. (es_init)


def test_pick_and_place_switches_at_the_first_grasp_not_at_contact() -> None:
    pi = CountingPolicy()
    ctrl = ESDRLController(pi, INC, task="pick-and-place")
    ctrl.reset(_obs(0), _info(False))
    betas = []
    infos = [_info(False), {**_info(False), "contact": True}, {**_info(False), "contact": True},
             _info(True, key="grasp"), _info(False, key="grasp")]
    for t, info in enumerate(infos):
        ctrl.act(_obs(t), info)
        betas.append(ctrl.beta)
    assert betas == [1, 1, 1, 0, 0] and ctrl.t_c == 3


def test_increment_es_state_at_t_c_equals_the_rl_action() -> None:
    pi = CountingPolicy()
    ctrl = ESDRLController(pi, INC, task="push")
    _drive(ctrl, [False, False, True])
    np.testing.assert_array_equal(ctrl.es_state, pi.action_at(2)[:3])


@pytest.mark.parametrize("params", [INC, DIRECT], ids=["increment", "direct"])
def test_gripper_channel_is_held_at_the_rl_command_of_t_c(params: ESParams) -> None:
    pi = CountingPolicy()
    ctrl = ESDRLController(pi, params, task="pick-and-place")
    actions, _ = _drive(ctrl, [False, True, True, False, True, True, True], key="grasp")
    held = pi.action_at(1)[3]
    assert all(a[3] == held for a in actions[1:])


def test_one_way_switch_never_returns_to_rl() -> None:
    ctrl = ESDRLController(CountingPolicy(), INC, task="push")
    _, betas = _drive(ctrl, [True] + [False] * 60)
    assert betas == [0] * 61


def test_beta_switch_is_the_papers_step_function() -> None:
    assert [beta_switch(t, 4) for t in range(7)] == [1, 1, 1, 1, 0, 0, 0]
    assert all(beta_switch(t, None) == 1 for t in range(5))


# -- bounded ES on the action ----------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(
    alpha=st.floats(1e-4, 2.0), k=st.floats(0.1, 50.0),
    costs=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=40),
)
def test_increment_es_steps_never_exceed_the_bounded_es_rate(
    alpha: float, k: float, costs: list[float]
) -> None:
    p = ESParams(alpha=alpha, k=k, reading="increment")
    ctrl = ESDRLController(CountingPolicy(), p, task="push")
    actions, _ = _drive(ctrl, [True] * len(costs), d2=costs)
    bound = ctrl._es.step_bound
    steps = np.abs(np.diff(np.array(actions)[:, :3], axis=0))
    assert np.all(steps <= bound + 1e-12)
    assert np.all(np.abs(np.array(actions)) <= 1.0)


@settings(max_examples=25, deadline=None)
@given(
    alpha=st.floats(1e-3, 4.0), k=st.floats(0.1, 50.0),
    costs=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=40),
)
def test_direct_es_actions_are_bounded_position_updates(
    alpha: float, k: float, costs: list[float]
) -> None:
    p = ESParams(alpha=alpha, k=k, reading="direct")
    ctrl = ESDRLController(CountingPolicy(), p, task="push")
    actions, _ = _drive(ctrl, [True] * len(costs), d2=costs)
    es_actions = np.array(actions)[1:, :3]  # after the handoff action a_RL(t_c)
    assert np.all(np.abs(es_actions) <= np.minimum(ctrl._es.step_bound, 1.0) + 1e-12)
    # The ES parameter is the commanded position offset: the sum of the ES actions.
    np.testing.assert_allclose(ctrl.es_state, es_actions.sum(axis=0), atol=1e-9)


def test_es_descends_d2_on_a_static_map_in_the_direct_reading() -> None:
    # d2 = |x - x*| of the commanded position: bounded ES must get close (averaging theory).
    p = ESParams(alpha=0.5, k=10.0, reading="direct")
    ctrl = ESController(p, cost="d2")
    target = np.array([0.8, -0.5, 0.3])
    x = np.zeros(3)
    ctrl.reset(_obs(0), _info(False))
    xs = []
    for _ in range(3000):
        d2 = float(np.linalg.norm(x - target)) * 0.05
        x = x + ctrl.act(_obs(0), {"d1": 0.0, "d2": d2})[:3]
        xs.append(x)
    # The dither keeps x oscillating (amplitude sqrt(alpha/omega) ~ 0.6); its average sits
    # at the optimum.
    assert np.linalg.norm(np.mean(xs[-200:], axis=0) - target) < 0.1


def test_es_only_holds_the_gripper_closed_and_never_needs_a_policy() -> None:
    ctrl = make_controller("es", task="pick-and-place", policy=None, params=DIRECT)
    actions, betas = _drive(ctrl, [False, True, False, True])
    assert all(a[3] == -1.0 for a in actions) and betas == [0, 0, 0, 0]


def test_rl_controller_is_the_clipped_policy_output() -> None:
    ctrl = RLController(lambda obs: np.array([2.0, -3.0, 0.5, 0.0], dtype=np.float32))
    ctrl.reset(_obs(0), _info(False))
    a = ctrl.act(_obs(0), _info(True))
    assert a.dtype == np.float64 and a.tolist() == [1.0, -1.0, 0.5, 0.0] and ctrl.beta == 1


# -- re-acquisition ---------------------------------------------------------------------------
def test_reacquire_returns_to_rl_after_the_debounce_and_to_es_at_the_next_contact() -> None:
    pi = CountingPolicy()
    ctrl = ESDRLController(pi, INC, task="push", reacquire_after=3)
    #          0      1      2     3      4     5      6      7      8      9      10    11
    signals = [False, False, True, False, True, False, False, False, False, False, True, False]
    actions, betas = _drive(ctrl, signals)
    # handoff at 2; flicker at 3 (1 step) keeps ES; lost from 5: 4th lost step (8) -> RL.
    assert betas == [1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 0, 0]
    assert ctrl.supervisor.handoffs == [2, 10]
    # Re-warm-started at the second contact: ES starts again from a_RL(10).
    np.testing.assert_array_equal(actions[10], pi.action_at(10))
    assert pi.calls == [0, 1, 2, 8, 9, 10]


def test_contact_flicker_shorter_than_the_debounce_keeps_es() -> None:
    ctrl = ESDRLController(CountingPolicy(), INC, task="push", reacquire_after=2)
    _, betas = _drive(ctrl, [True, False, False, True, False, True, False, False, True])
    assert betas == [0] * 9


def test_supervisor_rejects_a_negative_debounce() -> None:
    with pytest.raises(ValueError, match="reacquire_after"):
        Supervisor(reacquire_after=-1)


# -- construction -----------------------------------------------------------------------------
def test_es_params_errors_name_the_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"ESParams.reading .* 'both'"):
        ESParams(reading="both")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"alpha must be >= 0, got -0\.1"):
        ESParams(alpha=-0.1)
    with pytest.raises(ValueError, match="direct reading"):
        ESParams(alpha=10.0, reading="direct")
    with pytest.raises(ValueError, match="omegas must be pairwise distinct"):
        ESParams(omegas=(1.0, 1.0, 1.5))
    assert ESParams.from_dict(DIRECT.to_dict()) == DIRECT


def test_every_controller_name_builds_and_unknown_names_list_the_known() -> None:
    for name in CONTROLLERS:
        uses_es_params = REGISTRY[name].params_type is ESParams
        c = make_controller(name, task="push", policy=CountingPolicy(),
                            params=INC if uses_es_params else None)
        assert c.name == name
    with pytest.raises(ValueError, match="es-drl-reacquire"):
        make_controller("hybrid", task="push", policy=None, params=INC)


# -- one real episode -------------------------------------------------------------------------
class GoalPolicy(CountingPolicy):
    """A fake policy whose action also moves with the goal it is shown (10 x g[:3])."""

    def __call__(self, obs: dict[str, Any]) -> FloatArray:
        a = super().__call__(obs)
        return a + np.append(10.0 * np.asarray(obs["desired_goal"]), 0.0)


@pytest.mark.parametrize("name", [n for n in CONTROLLERS if REGISTRY[n].inner is None])
def test_every_registry_property_is_what_the_controller_does(name: str) -> None:
    """What code asks the registry instead of a name, checked against behaviour: the
    baseline acts as the policy alone; a controller that needs no policy builds without
    one and never calls it; ES shows in the actions; one with a switch hands over (beta
    1 -> 0) at the first contact; one that re-acquires hands back after its debounce.
    (A composed controller, ``rl+id``, is its inner one's: tests/test_adapt.py.)"""
    from esdrl.control import BASELINE, METHOD, controller_spec

    spec = controller_spec(name)
    on_failure = spec.hands_over_on == "failure"
    # contact at step 2; a failure-triggered switch also needs the policy to stall after it
    signals = [False, False, True] + ([True] * 40 if on_failure else [False] * 7)
    pi = GoalPolicy()
    ctrl = make_controller(name, task="push", policy=pi if spec.needs_policy else None,
                           reacquire_after=2)

    def obs(t: int) -> dict[str, Any]:
        return {"t": np.array([t]), "desired_goal": np.zeros(3)}

    ctrl.reset(obs(0), _info(False))
    actions, betas = [], []
    for t, sig in enumerate(signals):
        d2 = 0.3 if on_failure else 0.3 - 0.01 * t  # no progress at all, or steady progress
        actions.append(ctrl.act(obs(t), _info(sig, d2=d2)))
        betas.append(ctrl.beta)
    if not spec.needs_policy:
        assert pi.calls == []
    policy_alone = all(np.allclose(a, np.clip(CountingPolicy.action_at(t), -1, 1))
                       for t, a in enumerate(actions))
    assert spec.baseline == (spec.needs_policy and policy_alone)
    assert spec.uses_es == (not policy_alone)
    switched = 0 in betas[2:] if on_failure else betas[2] == 0
    assert spec.has_switch == (betas[:2] == [1, 1] and switched)
    if on_failure:  # the policy keeps the arm through the contact until its progress fails
        assert betas[:20] == [1] * 20
    after = betas[betas.index(0):] if 0 in betas else []
    assert spec.reacquires == (spec.has_switch and 1 in after and not on_failure)
    assert spec.es_with_policy == (spec.needs_policy and spec.uses_es)
    assert [n for n in CONTROLLERS if controller_spec(n).baseline] == [BASELINE]
    assert [n for n in CONTROLLERS if controller_spec(n).method] == [METHOD]
    assert controller_spec(METHOD).has_switch and not controller_spec(METHOD).reacquires


def _scripted_push(obs: dict[str, Any]) -> FloatArray:
    """Go behind the block (seen from the goal), then push through it: contact within ~20."""
    o, g = obs["observation"], obs["desired_goal"]
    grip, block = o[:3], o[3:6]
    u = (g[:2] - block[:2]) / (np.linalg.norm(g[:2] - block[:2]) + 1e-9)
    behind = np.array([*(block[:2] - 0.06 * u), block[2]])
    target = behind if np.linalg.norm(grip[:2] - behind[:2]) > 0.01 else np.array(
        [*(block[:2] + 0.05 * u), block[2]])
    return np.clip(np.append((target - grip) * 15.0, -1.0), -1.0, 1.0)


@pytest.mark.parametrize("reacquire", [None, 5])
def test_real_push_episode_switches_at_the_first_contact_with_the_rl_action(
    reacquire: int | None,
) -> None:
    env = gym.make("esdrl/FetchPush-v0", max_episode_steps=80)
    calls: list[FloatArray] = []

    def policy(obs: dict[str, Any]) -> FloatArray:
        calls.append(_scripted_push(obs))
        return calls[-1]

    ctrl = ESDRLController(policy, INC, task="push", reacquire_after=reacquire)
    obs, info = env.reset(seed=3)
    ctrl.reset(obs, info)
    contacts, betas, states = [], [], []
    for _ in range(80):
        contacts.append(bool(info["contact"]))
        a = ctrl.act(obs, info)
        betas.append(ctrl.beta)
        if ctrl.t_c is not None and len(states) == 0:
            states.append(ctrl.es_state)
            np.testing.assert_array_equal(a, calls[-1])  # executed a = a_RL(t_c)
        obs, _, _, _, info = env.step(a)
    env.close()
    assert True in contacts, "the scripted policy should touch the block"
    first = contacts.index(True)
    assert ctrl.t_c == first and betas.index(0) == first
    np.testing.assert_allclose(states[0], np.clip(calls[first][:3], -1, 1))
    if reacquire is None:
        assert betas[first:] == [0] * (80 - first)


# -- bad observations, costs and policies: named --------------------------------------------
@pytest.fixture(scope="module")
def push_policy():  # type: ignore[no-untyped-def]
    return load_policy(SHIPPED / "fetch-push")


def _fetch_obs() -> dict[str, np.ndarray]:
    import gymnasium as gym

    obs, _ = gym.make("esdrl/FetchPush-v0").reset(seed=0)
    return obs  # type: ignore[no-any-return]


@pytest.mark.parametrize("name", ["rl", "es-drl", "es-drl-reacquire"])
def test_controllers_name_a_nan_observation_a_missing_goal_or_contact(
    push_policy, name: str  # type: ignore[no-untyped-def]
) -> None:
    from esdrl.control import ESParams, make_controller

    obs = _fetch_obs()
    info = {"contact": False, "grasp": False, "d1": 0.1, "d2": 0.1}
    ctrl = make_controller(name, task="push", policy=push_policy, params=ESParams())
    ctrl.reset(obs, info)
    assert np.all(np.isfinite(ctrl.act(obs, info)))
    bad = {**obs, "observation": obs["observation"].copy()}
    bad["observation"][4] = np.nan
    with pytest.raises(ValueError, match=r"obs\['observation'\] is not finite at entries \[4\]"):
        ctrl.act(bad, info)
    bad = {**obs, "desired_goal": obs["desired_goal"] * np.inf}
    with pytest.raises(ValueError, match=r"obs\['desired_goal'\] is not finite"):
        ctrl.act(bad, info)
    with pytest.raises(ValueError, match="obs has no 'desired_goal'"):
        ctrl.act({k: v for k, v in obs.items() if k != "desired_goal"}, info)
    if name != "rl":
        with pytest.raises(ValueError, match="info has no 'contact'"):
            ctrl.act(obs, {"d1": 0.1, "d2": 0.1})


def test_es_controllers_name_a_missing_or_nan_cost() -> None:
    from esdrl.control import ESParams, make_controller

    obs = _fetch_obs()
    es = make_controller("es", task="push", policy=None, params=ESParams())
    es.reset(obs, {})
    with pytest.raises(ValueError, match="info has no 'd1'"):
        es.act(obs, {"d2": 0.1})
    with pytest.raises(ValueError, match=r"info\['d2'\] must be finite, got nan"):
        es.act(obs, {"d1": 0.1, "d2": math.nan})


def test_a_policy_of_the_other_task_is_refused(push_policy) -> None:  # type: ignore[no-untyped-def]
    from esdrl.control import ESParams, make_controller

    pnp = load_policy(SHIPPED / "fetch-pick-and-place")
    for name in ("rl", "es-drl"):
        with pytest.raises(ValueError, match="trained on task 'pick-and-place', not on task='pu"):
            make_controller(name, task="push", policy=pnp, params=ESParams())
    plain = lambda obs: push_policy(obs)  # noqa: E731 - a callable without meta
    assert make_controller("rl", task="pick-and-place", policy=plain, params=ESParams())
