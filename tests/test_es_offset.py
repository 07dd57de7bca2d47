"""Tests of the ES-DRL variants that keep the policy in the loop (es-goal, es-residual).

What they prove: with a zero ES gain or bound each variant *is* RL-only (bit-exact actions over
a real episode); theta and delta stay inside their bounds at every step whatever the costs
(property test); on a synthetic plant with an unknown bias, es-goal brings the error below the
bound that averaging theory predicts, and without ES the error stays well above it; each
controller is deterministic for a seed; the start at t_c waits for the switch signal; the
registry puts every controller in every scenario's settings.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import (
    CONTROLLERS,
    REGISTRY,
    ESGoalController,
    ESParams,
    ESResidualController,
    OffsetESParams,
    make_controller,
)
from esdrl.experiments.settings import SETTINGS_KEYS, es_params

FloatArray = NDArray[np.float64]
VARIANTS = ("es-goal", "es-residual")
OMEGAS = np.array([1.0, 1.375, 1.75])


def _scripted_push(obs: Mapping[str, Any]) -> FloatArray:
    """A goal-conditioned stand-in policy: go behind the block as seen from the goal it is
    given, then push through it. It reads desired_goal, so a shifted goal changes it."""
    o, g = obs["observation"], obs["desired_goal"]
    grip, block = o[:3], o[3:6]
    u = (g[:2] - block[:2]) / (np.linalg.norm(g[:2] - block[:2]) + 1e-9)
    behind = np.append(block[:2] - 0.06 * u, block[2])
    target = behind if np.linalg.norm(grip[:2] - behind[:2]) > 0.02 else np.append(
        g[:2], block[2])
    return np.append(np.clip(10.0 * (target - grip), -1.0, 1.0), -1.0)


def _episode(name: str, params: Any, seed: int = 3, steps: int = 50,
             policy: Any = _scripted_push) -> FloatArray:
    env = gym.make("esdrl/FetchPush-v0", max_episode_steps=steps)
    ctrl = make_controller(name, task="push", policy=policy, params=params)
    obs, info = env.reset(seed=seed)
    ctrl.reset(obs, info)
    out = []
    for _ in range(steps):
        a = ctrl.act(obs, info)
        out.append(a)
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    env.close()
    return np.asarray(out)


@pytest.fixture(scope="module")
def shipped_push() -> Any:
    from esdrl.rl import pretrained_policy

    try:
        return pretrained_policy("push")
    except FileNotFoundError:  # pragma: no cover - the shipped policy is package data
        pytest.skip("no shipped push policy")


@pytest.mark.parametrize("name", VARIANTS)
@pytest.mark.parametrize("which", ["scripted", "shipped DDPG"])
def test_variant_with_zero_gain_or_bound_equals_rl_only_bit_exact(
    name: str, which: str, request: pytest.FixtureRequest
) -> None:
    pol = _scripted_push if which == "scripted" else request.getfixturevalue("shipped_push")
    rl = _episode("rl", None, policy=pol)
    for p in (OffsetESParams(alpha=0.0, k=30.0, bound=0.1, start="t0"),
              OffsetESParams(alpha=1e-2, k=30.0, bound=0.0, start="t0")):
        assert np.array_equal(_episode(name, p, policy=pol), rl)
    # ... and a live ES does change the actions (the comparison can fail).
    live = OffsetESParams(alpha=1e-2, k=30.0, bound=0.1)
    assert not np.array_equal(_episode(name, live, policy=pol), rl)


@pytest.mark.parametrize("name", VARIANTS)
def test_variant_is_deterministic_for_a_seed(name: str) -> None:
    p = OffsetESParams(alpha=3e-3, k=30.0, bound=0.05, start="t0")
    a, b = _episode(name, p, seed=11), _episode(name, p, seed=11)
    assert np.array_equal(a, b)


class _Recorder:
    """A policy that records the goal it was shown and returns a fixed action."""

    def __init__(self, action: FloatArray) -> None:
        self.action, self.goals = action, []  # type: list[FloatArray]

    def __call__(self, obs: Mapping[str, Any]) -> FloatArray:
        self.goals.append(np.array(obs["desired_goal"], dtype=np.float64))
        return self.action


def _obs(g: FloatArray) -> dict[str, Any]:
    return {"observation": np.zeros(25), "achieved_goal": np.zeros(3), "desired_goal": g}


@settings(max_examples=40, deadline=None)
@given(
    alpha=st.floats(0.0, 5.0), k=st.floats(0.1, 1e3), bound=st.floats(0.0, 1.0),
    start=st.sampled_from(("t0", "t_c")),
    costs=st.lists(st.floats(0.0, 2.0), min_size=1, max_size=120),
    contact=st.lists(st.booleans(), min_size=120, max_size=120),
    a_rl=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
)
def test_theta_and_delta_respect_their_bounds_at_every_step(
    alpha: float, k: float, bound: float, start: str, costs: list[float],
    contact: list[bool], a_rl: list[float],
) -> None:
    p = OffsetESParams(alpha=alpha, k=k, bound=bound, start=start)  # type: ignore[arg-type]
    g = np.array([1.3, 0.75, 0.42])
    rec = _Recorder(np.zeros(4))
    goal = ESGoalController(rec, p, task="push")
    res = ESResidualController(lambda o: np.array(a_rl), p, task="push")
    info0 = {"d2": 0.1, "contact": False}
    goal.reset(_obs(g), info0)
    res.reset(_obs(g), info0)
    prev = np.zeros(3)
    for t, c in enumerate(costs):
        info = {"d2": c, "contact": contact[t]}
        goal.act(_obs(g), info)
        theta = rec.goals[-1] - g
        a = res.act(_obs(g), info)
        delta = res.delta
        assert np.all(np.abs(theta) <= bound + 1e-12)  # |theta_i| <= rho every step
        assert np.all(np.abs(delta) <= bound + 1e-12)  # |delta_i| <= Delta every step
        assert np.all(np.abs(delta - prev) <= p.step_bound + 1e-12)  # eq. uESopt's rate
        prev = delta
        assert np.all(np.abs(a) <= 1.0)
        assert a[3] == np.clip(a_rl[3], -1.0, 1.0)  # gripper channel from RL
        assert np.allclose(a[:3], np.clip(np.clip(a_rl[:3], -1, 1) + delta, -1, 1))
        if start == "t_c" and not any(contact[: t + 1]):
            assert not theta.any() and not delta.any()  # nothing before t_c


def test_start_at_t_c_waits_for_the_switch_signal() -> None:
    p = OffsetESParams(alpha=1e-2, k=10.0, bound=0.5, start="t_c")
    rec = _Recorder(np.zeros(4))
    ctrl = ESGoalController(rec, p, task="pick-and-place")  # t_c = first grasp
    g = np.zeros(3)
    ctrl.reset(_obs(g), {"d2": 0.1, "grasp": False})
    flags = [False] * 5 + [True] + [False] * 10
    for f in flags:
        ctrl.act(_obs(g), {"d2": 0.1, "grasp": f})
    assert ctrl.t_start == 5
    moved = [bool(np.any(x != g)) for x in rec.goals]
    assert moved[:6] == [False] * 6  # theta_{t_c} = 0 ...
    assert all(moved[6:])  # ... and ES runs after it, even when the grasp flickers off


def _plant(alpha: float, k: float, *, K: float, b: FloatArray, steps: int, dt: float,
           rho: float) -> FloatArray:
    """Run es-goal on x_{t+1} = x_t + K (g' - x_t) + b; return |x_t - g| for t = 1..steps."""
    g = np.array([1.3, 0.75, 0.42])

    def policy(o: Mapping[str, Any]) -> FloatArray:  # goal-conditioned P controller
        return np.append(K * (o["desired_goal"] - o["achieved_goal"]), 0.0)

    ctrl = ESGoalController(policy, OffsetESParams(alpha=alpha, k=k, dt=dt, bound=rho,
                                                   start="t0"), task="push")
    x = g.copy()
    obs = {"observation": np.zeros(25), "achieved_goal": x, "desired_goal": g}
    info = {"d2": 0.0, "contact": True}
    ctrl.reset(obs, info)
    err = []
    for _ in range(steps):
        x = x + ctrl.act(obs, info)[:3] + b
        d = float(np.linalg.norm(x - g))
        err.append(d)
        obs = {"observation": np.zeros(25), "achieved_goal": x, "desired_goal": g}
        info = {"d2": d, "contact": True}
    return np.asarray(err)


@pytest.mark.parametrize(("alpha", "k", "K"), [(1e-5, 30.0, 0.5), (3e-5, 100.0, 0.5),
                                               (1e-5, 100.0, 1.0), (3e-5, 100.0, 0.2)])
def test_es_goal_drives_a_biased_p_controller_below_the_averaging_bound(
    alpha: float, k: float, K: float
) -> None:
    """Plant x_{t+1} = x_t + K (g + theta_t - x_t) + b with an unknown bias b per step.

    For a fixed theta the plant settles at x = g + theta + b/K, so J(theta) = d2 =
    |theta - theta*| with theta* = -b/K, a cone (|grad J| = 1 away from theta*). For
    0 < K <= 1, e_t = x_t - g is a convex combination (geometric weights (1-K)^j K) of
    past theta_s - theta*, so |e_t| <= max_s |theta_s - theta*|: the plant's lag only
    shrinks the error, and a bound on theta carries over to e.

    Averaging (eq. ES_ave): theta = thetabar + a fast part; thetabar' = -(k alpha/2) grad J,
    which on the cone moves straight to theta* at speed k alpha/2 (ES time), so the slow
    part arrives after T_c = |theta*| / (k alpha/2) ES time, i.e. T_c/dt steps. The fast
    part of axis i is the sum of dt sqrt(alpha omega_i) cos(omega_i n dt + ...), a sinusoid
    of amplitude A_i = dt sqrt(alpha omega_i) / (2 sin(omega_i dt/2)) = sqrt(alpha/omega_i)
    (1 + O((omega dt)^2)) (the dither amplitude of bounded ES, discretised). After T_c,
    |theta - theta*| <= |A| = sqrt(sum_i A_i^2).

    Remainder: first-order averaging neglects the change of the phase k J within a dither
    period. Where k |A| > 1 that change is not small and the phase locks instead
    (omega_i + k dJ/dt = 0 has a solution): theta then slides towards theta* at speed
    omega_i / k and overshoots it by at most omega_3 dt / k in one step before the lock
    breaks, an O(1/k) term. The test checks the time-average of |e| over the second half
    of the run (which starts after at least 3 T_c) against |A| (conservative: the
    dither's RMS is |A| / sqrt(2)), the worst step against 1.5 |A| + omega_3 dt / k (the
    factor 1.5 is a margin for the one-step delay of J, which measures theta_{t-1}), and
    that without ES the error settles at |b/K|, more than 1.5 |A|, so the test can fail.
    """
    b = np.array([0.01, -0.008, 0.005])
    dt, rho = 2 * math.pi / 17.5, 0.05
    theta_star = np.linalg.norm(b / K)
    t_c_steps = theta_star / (k * alpha / 2) / dt
    steps = int(max(6 * t_c_steps, 2000))
    err = _plant(alpha, k, K=K, b=b, steps=steps, dt=dt, rho=rho)
    amp = dt * np.sqrt(alpha * OMEGAS) / (2 * np.sin(OMEGAS * dt / 2))
    bound = float(np.linalg.norm(amp))
    tail = err[steps // 2:]
    assert tail.mean() <= bound
    assert tail.max() <= 1.5 * bound + OMEGAS[-1] * dt / k
    no_es = _plant(0.0, k, K=K, b=b, steps=200, dt=dt, rho=rho)
    assert no_es[-1] == pytest.approx(theta_star, rel=1e-6)
    assert theta_star > 1.5 * bound


def test_every_registered_controller_has_a_setting_in_every_scenario() -> None:
    assert CONTROLLERS[:4] == ("rl", "es", "es-drl", "es-drl-reacquire")
    assert CONTROLLERS[4:6] == VARIANTS
    assert CONTROLLERS[6:] == ("es-rescue", "rl+id", "es-rescue+id", "rl+es-frame",
                               "es-rescue+es-frame")
    for key in SETTINGS_KEYS:
        for name in CONTROLLERS:
            p = es_params(key, name)
            spec = REGISTRY[name]
            if spec.params_type is None:
                assert p is None
            else:
                assert isinstance(p, spec.params_type)
                c = make_controller(name, task="push", policy=_scripted_push, params=p)
                assert c.name == name
    with pytest.raises(TypeError, match="OffsetESParams"):
        make_controller("es-goal", task="push", policy=_scripted_push, params=ESParams())
    with pytest.raises(ValueError, match="needs a policy"):
        make_controller("es-residual", task="push", policy=None)


def test_offset_params_errors_name_the_parameter_and_value() -> None:
    with pytest.raises(ValueError, match=r"OffsetESParams.start .* 'later'"):
        OffsetESParams(start="later")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"OffsetESParams.k must be > 0 .* -1"):
        OffsetESParams(k=-1.0)
    with pytest.raises(ValueError, match=r"Delta .* 1.5"):
        ESResidualController(_scripted_push, OffsetESParams(bound=1.5), task="push")
    p = OffsetESParams(alpha=2e-4, bound=0.1, start="t_c")
    assert OffsetESParams.from_dict(p.to_dict()) == p
