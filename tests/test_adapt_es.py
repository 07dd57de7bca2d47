"""FrameES (esdrl.control.adapt_es): bounded ES adapting the action frame.

Synthetic plant: a pure-numpy point mass p_{t+1} = p_t + 0.05 M u_t driven by a proportional
controller towards targets that change every few steps, M = M0 P (P a rotation, a gain, a
reflection or I), and a two-line wrapper that sends C_t a / max(1, |C_t a|_inf). One env test
drives the shipped push policy through ActionRotation(90).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from esdrl.control.adapt_es import (
    DEFAULT_M0,
    FrameES,
    FrameESParams,
    _uncorrect,
    frame_correction,
)
from esdrl.envs.scenario_base import REACH, TABLE_TOP_Z, ReachBox

M0 = np.diag([0.63, 0.63, 0.62])
EVERYWHERE = ReachBox(lo=(-1e9, -1e9, -1e9), hi=(1e9, 1e9, 1e9))
CENTRE = np.array([1.3, 0.75, 0.55])


def rot_z(deg: float) -> np.ndarray:
    f = math.radians(deg)
    return np.array([[math.cos(f), -math.sin(f), 0.0], [math.sin(f), math.cos(f), 0.0],
                     [0.0, 0.0, 1.0]])


def send(law: FrameES, a: np.ndarray) -> np.ndarray:
    """What the wrapper sends: C_t a scaled as a whole, or a itself when not engaged."""
    c = law.correction()
    if c is None:
        return a
    ca = c @ a
    return ca / max(1.0, float(np.abs(ca).max()))


def closed_loop(law: FrameES, plant: Callable[[int], np.ndarray], steps: int, seed: int,
                hold: int = 15) -> dict[str, Any]:
    """The point mass under a P-controller to targets redrawn every ``hold`` steps."""
    rng = np.random.default_rng(seed)
    p = CENTRE.copy()
    law.reset({"observation": p}, {})
    target = CENTRE
    out: dict[str, list[Any]] = {"a": [], "u": [], "theta": [], "cost": [], "engaged": []}
    for t in range(steps):
        if t % hold == 0:
            target = CENTRE + rng.uniform(-0.15, 0.15, 3)
        a = np.clip(10.0 * (target - p), -1.0, 1.0)
        u = send(law, a)
        p = p + 0.05 * M0 @ plant(t) @ u
        n_before = law.updates
        law.observe(u, {"observation": p}, {})
        out["a"].append(a)
        out["u"].append(u)
        out["theta"].append(law.theta)
        out["engaged"].append(law.engaged)
        if law.updates > n_before:
            out["cost"].append(law.last_cost)
    return {k: np.array(v) for k, v in out.items()}


def rel_err(m: np.ndarray, c: np.ndarray | None) -> float:
    cc = np.eye(3) if c is None else c
    return float(np.linalg.norm(m @ cc - M0) / np.linalg.norm(M0))


# -- parameters ---------------------------------------------------------------------------
def test_params_are_validated_and_round_trip() -> None:
    p = FrameESParams()
    assert p.n_theta == 3 and p.omegas == (1.0, 1.375, 1.75)
    assert FrameESParams.from_dict(p.to_dict()) == p
    q = FrameESParams(signs=True, cost="progress", alpha=0.1)
    assert q.n_theta == 5 and len(q.omegas or ()) == 5
    assert FrameESParams.from_dict(q.to_dict()) == q
    bad: list[tuple[dict[str, Any], str]] = [
        ({"alpha": -0.1}, r"FrameESParams\.alpha must be >= 0, got -0\.1"),
        ({"k": 0.0}, r"FrameESParams\.k must be > 0"),
        ({"k": float("nan")}, r"FrameESParams\.k must be a finite number"),
        ({"dt": True}, r"FrameESParams\.dt must be a finite number"),
        ({"cost": "speed"}, r"FrameESParams\.cost must be one of .*'speed'"),
        ({"signs": 1}, r"FrameESParams\.signs must be a bool, got 1"),
        ({"phi_max": 4.0}, r"FrameESParams\.phi_max must be in \(0, pi\], got 4\.0"),
        ({"log_gain_max": 0.0}, r"FrameESParams\.log_gain_max must be > 0"),
        ({"ema": 1.0}, r"FrameESParams\.ema must be in \[0, 1\), got 1\.0"),
        ({"release_error": 0.2, "engage_error": 0.2}, r"release_error must be < engage_error"),
        ({"engage_steps": 0}, r"FrameESParams\.engage_steps must be an integer >= 1, got 0"),
        ({"release_steps": 2.5}, r"FrameESParams\.release_steps must be an integer >= 1"),
        ({"omegas": (1.0, 1.5)}, r"FrameESParams\.omegas needs 3 frequencies"),
        ({"signs": True, "omegas": (1.0, 1.375, 1.75)}, r"omegas needs 5 frequencies"),
        ({"omegas": (1.0, 1.0, 1.5)}, r"FrameESParams: omegas must be pairwise distinct"),
        ({"dt": 2.0}, r"FrameESParams: dt\*max\(omegas\) must be < pi"),
        ({"dither": "sine"}, r"FrameESParams\.dither must be one of"),
        ({"u_min": -1.0}, r"FrameESParams\.u_min must be >= 0"),
    ]
    for kw, msg in bad:
        with pytest.raises(ValueError, match=msg):
            FrameESParams(**kw)
    with pytest.raises(ValueError, match="unknown keys"):
        FrameESParams.from_dict({"alpha": 0.1, "alpah": 0.2})
    with pytest.raises(ValueError, match="m0 must be a finite 3x3"):
        FrameES(m0=np.eye(2))
    with pytest.raises(ValueError, match="m0 must be invertible"):
        FrameES(m0=np.zeros((3, 3)))
    with pytest.raises(TypeError, match="FrameESParams"):
        FrameES({"alpha": 0.1})  # type: ignore[arg-type]
    assert np.array_equal(FrameES().m0, np.array(DEFAULT_M0))


def test_the_correction_inverts_the_modelled_plant() -> None:
    """C(theta) P(theta) = I with P = diag(s) R_z(phi) G (eq. P_model, C_theta), s = +-1."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        phi, lxy, lz = rng.uniform(-math.pi, math.pi), *rng.uniform(-1.0, 1.0, 2)
        s = rng.choice([-1.0, 1.0], 2)
        p_model = np.diag([*s, 1.0]) @ rot_z(math.degrees(phi)) @ np.diag(np.exp([lxy, lxy, lz]))
        c = frame_correction([phi, lxy, lz, *s])
        assert np.allclose(c @ p_model, np.eye(3), atol=1e-12)
        assert np.allclose(frame_correction([phi, lxy, lz]),
                           np.diag(np.exp([-lxy, -lxy, -lz])) @ rot_z(-math.degrees(phi)))
    for _ in range(20):  # the law's float inverse of C (u~ = C^{-1} u) agrees with C
        theta = (*rng.uniform(-3.0, 3.0, 3), *rng.uniform(-1.0, 1.0, 2))
        v = rng.uniform(-1.0, 1.0, 3)
        for th in (theta[:3], theta):
            back = _uncorrect(tuple(float(x) for x in th), *v)
            assert back is not None
            assert np.allclose(frame_correction(th) @ np.array(back), v, atol=1e-12)
    assert _uncorrect((0.0, 0.0, 0.0, 0.0, 1.0), 1.0, 0.0, 0.0) is None  # C singular
    assert np.array_equal(frame_correction(np.zeros(3)), np.eye(3))
    with pytest.raises(ValueError, match="3 or 5"):
        frame_correction(np.zeros(4))


# -- the law on the synthetic plant -------------------------------------------------------
def test_on_a_frame_turned_90_degrees_the_law_converges_and_the_cost_falls() -> None:
    """The period-averaged theta (bounded ES converges on average; the dither of amplitude
    sqrt(alpha / omega_i) persists) gives C with C M and M C near M0, and J falls."""
    m = M0 @ rot_z(90.0)  # a rotation of 90 degrees times M0 (they commute)
    assert rel_err(m, None) > 1.0  # uncorrected, the plant is far from M0
    converged = 0
    for seed in range(5):
        law = FrameES(FrameESParams(), m0=M0, box=EVERYWHERE)
        run = closed_loop(law, lambda t: rot_z(90.0), 300, seed)
        assert law.engaged and law.correction() is not None
        c = frame_correction(run["theta"][-60:].mean(axis=0))
        cost = run["cost"]
        if (rel_err(m, c) < 0.3 and float(np.linalg.norm(c @ m - M0) / np.linalg.norm(M0)) < 0.3
                and cost[-50:].mean() < 0.25 * cost[:10].mean()):
            converged += 1
            assert abs(run["theta"][-60:, 0].mean() - math.pi / 2) < 0.3
    assert converged >= 4


def test_a_gain_of_one_half_is_learnt_in_log_gain() -> None:
    law = FrameES(FrameESParams(), m0=M0, box=EVERYWHERE)
    run = closed_loop(law, lambda t: 0.5 * np.eye(3), 300, seed=1)
    assert law.engaged
    theta = run["theta"][-60:].mean(axis=0)
    assert abs(theta[1] - math.log(0.5)) < 0.2  # l_xy
    assert abs(theta[0]) < 0.2  # phi stays near 0
    assert rel_err(M0 * 0.5, frame_correction(theta)) < 0.15


def test_on_the_nominal_plant_the_law_stays_silent_bit_for_bit() -> None:
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        noise = rng.normal(0.0, 0.02, (400, 3, 3))  # a 2% error on the plant map, each step
        law = FrameES(FrameESParams(), m0=M0, box=EVERYWHERE)
        run = closed_loop(law, lambda t, n=noise: np.eye(3) + n[t], 400, seed)
        assert not run["engaged"].any()
        assert run["u"].tobytes() == run["a"].tobytes()  # sent exactly what was asked
        assert law.samples > 100 and law.updates == 0  # measured, never adapted


def test_every_update_of_theta_is_bounded_by_dt_sqrt_alpha_omega() -> None:
    """The bounded-ES guarantee, per coordinate, whatever the cost (a reversed plant gives
    the largest costs; signs on for five coordinates)."""
    for params in (FrameESParams(alpha=0.2, k=30.0), FrameESParams(signs=True, alpha=0.1)):
        law = FrameES(params, m0=M0, box=EVERYWHERE)
        run = closed_loop(law, lambda t: rot_z(180.0) * (1.0 + 0.5 * math.sin(t)), 300, seed=2)
        steps = np.abs(np.diff(np.vstack([params.theta0, run["theta"]]), axis=0))
        bound = params.step_bound
        assert np.all(steps <= bound + 1e-12)
        assert np.all(steps.max(axis=0) > 0.5 * bound)  # the bound is approached: not vacuous
        assert law.updates > 100


def test_the_guard_engages_on_a_step_change_and_releases_with_hysteresis() -> None:
    """Nominal for 60 steps, turned by 90 degrees until 200, nominal again."""
    def plant(t: int) -> np.ndarray:
        return rot_z(90.0) if 60 <= t < 200 else np.eye(3)

    law = FrameES(FrameESParams(), m0=M0, box=EVERYWHERE)
    run = closed_loop(law, plant, 320, seed=4)
    eng = run["engaged"]
    assert not eng[:60].any()
    first_on = int(np.argmax(eng))
    assert 60 <= first_on < 75
    assert eng[first_on:200].all()  # the corrected faulty plant stays engaged
    assert not eng[230:].any()  # released after the fault went
    assert np.array_equal(run["u"][240:], run["a"][240:])
    # Hysteresis: one counted sample above engage_error does not engage (engage_steps = 3).
    law2 = FrameES(FrameESParams(ema=0.0), m0=M0, box=EVERYWHERE)
    p = CENTRE.copy()
    law2.reset({"observation": p}, {})
    for t in range(6):
        u = np.array([1.0, 0.0, 0.0])
        plant_t = rot_z(90.0) if t in (1, 3) else np.eye(3)  # two single faulty samples
        p = p + 0.05 * M0 @ plant_t @ send(law2, u)
        law2.observe(u, {"observation": p}, {})
        assert not law2.engaged


def test_only_excited_samples_in_the_free_workspace_count() -> None:
    law = FrameES(FrameESParams(), m0=M0, box=REACH)
    p = np.array([1.3, 0.75, 0.55])
    law.reset({"observation": p}, {})

    def step(u: np.ndarray, p: np.ndarray) -> np.ndarray:
        q = p + 0.05 * M0 @ rot_z(90.0) @ u
        law.observe(u, {"observation": q}, {})
        return q

    p = step(np.array([0.1, 0.1, 0.0]), p)  # |u| < u_min
    assert law.samples == 0
    p = step(np.array([0.0, 0.5, 0.0]), p)
    assert law.samples == 1
    far = np.array([REACH.hi[0] + 0.01, 0.75, 0.55])  # beyond the reach box
    law.reset({"observation": far}, {})
    step(np.array([0.0, 0.5, 0.0]), far)
    assert law.samples == 0
    low = np.array([1.3, 0.75, TABLE_TOP_Z + 0.01])  # at the table, commanding down:
    law.reset({"observation": low}, {})
    step(np.array([0.1, 0.1, -0.9]), low)  # |u| > u_min but little of it in the plane
    assert law.samples == 0
    law.reset({"observation": low}, {})
    q = low + 0.05 * M0 @ np.array([0.0, 0.5, 0.0])  # the table stops z: no z motion at all
    law.observe(np.array([0.0, 0.5, -0.5]), {"observation": q}, {})
    assert law.samples == 1 and law.ebar < 1e-20  # measured in the plane: no error
    law.reset({"observation": low}, {})
    step(np.array([0.5, 0.0, 0.5]), low)  # at the table, lifting: counts
    assert law.samples == 1


def test_the_progress_cost_is_the_approach_rate_on_d1() -> None:
    """J_prog = (d1_{t+1} - d1_t) / (0.05 |M0 u~_t|), u~ the intended command (eq. J_prog)."""
    law = FrameES(FrameESParams(cost="progress", ema=0.0, engage_steps=1), m0=M0,
                  box=EVERYWHERE)
    block = CENTRE + np.array([0.2, 0.05, 0.0])
    p = CENTRE.copy()
    law.reset({"observation": p}, {"d1": float(np.linalg.norm(block - p))})
    expected = None
    for _ in range(3):
        a = np.array([1.0, 0.3, 0.0])
        c = law.correction()
        u = a if c is None else c @ a / max(1.0, float(np.abs(c @ a).max()))
        q = p + 0.05 * M0 @ rot_z(90.0) @ u
        d1, d1_next = float(np.linalg.norm(block - p)), float(np.linalg.norm(block - q))
        law.observe(u, {"observation": q}, {"d1": d1_next})
        if c is not None:
            u_int = a / max(1.0, float(np.abs(c @ a).max()))
            expected = (d1_next - d1) / (0.05 * float(np.linalg.norm(M0 @ u_int)))
        p = q
    assert law.updates == 2 and expected is not None
    assert law.last_cost == pytest.approx(expected, rel=1e-9)
    with pytest.raises(KeyError, match="d1"):
        law.reset({"observation": p}, {})


# -- the real env ---------------------------------------------------------------------------
def _env_episode(env: Any, policy: Any, law: FrameES | None, seed: int,
                 steps: int = 50) -> dict[str, Any]:
    """One episode; the law's correction applied by hand as the wrapper would."""
    obs, info = env.reset(seed=seed)
    if law is not None:
        law.reset(obs, info)
    acts, costs, engaged = [], [], []
    for _ in range(steps):
        a = np.asarray(policy(obs), dtype=np.float64)
        if law is not None:
            c = law.correction()
            if c is not None:
                ca = c @ a[:3]
                a = a.copy()
                a[:3] = ca / max(1.0, float(np.abs(ca).max()))
        acts.append(a)
        obs, _, term, trunc, info = env.step(a)
        if law is not None:
            n = law.updates
            law.observe(a[:3], obs, info)
            engaged.append(law.engaged)
            if law.updates > n:
                costs.append(law.last_cost)
        if term or trunc:
            break
    return {"a": np.array(acts), "info": info, "cost": np.array(costs),
            "engaged": engaged}


def test_with_the_push_policy_nominal_is_untouched_and_a_turned_frame_is_adapted() -> None:
    import gymnasium as gym

    from esdrl.envs.wrappers import ActionRotation
    from esdrl.rl.policy import load_policy
    from esdrl.rl.pretrained import pretrained_dir

    policy = load_policy(pretrained_dir("push"), env_id="esdrl/FetchPush-v0")
    nominal = gym.make("esdrl/FetchPush-v0")
    for seed in range(1_000_000, 1_000_004):
        rl = _env_episode(nominal, policy, None, seed)
        es = _env_episode(nominal, policy, FrameES(), seed)
        assert not any(es["engaged"])
        assert es["a"].tobytes() == rl["a"].tobytes()  # bit for bit
    turned = ActionRotation(gym.make("esdrl/FetchPush-v0"), 90.0)
    adapted = 0
    for seed in range(1_000_000, 1_000_006):
        es = _env_episode(turned, policy, FrameES(), seed)
        assert True in es["engaged"][:5]  # the guard sees the turned frame at once
        cost = es["cost"]
        if cost.size >= 20:  # enough samples inside the reach box to adapt on
            adapted += 1
            assert cost[-10:].mean() < 0.6 * cost[:5].mean()
    assert adapted >= 3
    nominal.close()
    turned.close()
