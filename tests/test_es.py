"""Tests of the bounded-ES law in `esdrl.es`: oracle agreement, averaging theory, bounds."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from esdrl.es import DITHERS, BoundedES, dither_gain

FloatArray = NDArray[np.float64]

# --- helpers -------------------------------------------------------------------------------


def _period_averages(xs: FloatArray, omegas: FloatArray, dt: float) -> FloatArray:
    """Average channel i of ``xs`` (steps x channels) over one period of its own dither."""
    lengths = np.rint(2.0 * np.pi / (omegas * dt)).astype(int)
    m = xs.shape[0] - int(lengths.max())
    out = np.empty((m, xs.shape[1]))
    for i, length in enumerate(lengths):
        c = np.cumsum(np.concatenate([[0.0], xs[:, i]]))
        out[:, i] = ((c[length:] - c[:-length]) / length)[:m]
    return out


def _descend_quadratic(
    dither: str, *, alpha: float, k: float, w0: float, samples: float, t_end_rates: float
) -> tuple[FloatArray, FloatArray, FloatArray, BoundedES]:
    """Run ES on J = |x - x*|^2 / 2 for ``t_end_rates`` predicted time constants."""
    # Irrational frequency ratios: no harmonic of one channel resonates with another's.
    omegas = w0 * np.array([1.0, math.sqrt(2.0), math.sqrt(3.0)])
    # A non-integer number of samples per period avoids a sampling grid locked to a dither.
    dt = 2.0 * math.pi / (samples * float(omegas.max()))
    es = BoundedES(alpha=alpha, k=k, omegas=omegas, dt=dt, low=-np.inf, high=np.inf, dither=dither)
    rate = k * alpha * dither_gain(dither) / 2.0
    x_star = np.array([0.3, -0.2, 0.1])
    x = es.reset(x_star + np.array([0.6, 0.5, -0.4]))
    steps = int(t_end_rates / rate / dt)
    xs = np.empty((steps + 1, 3))
    xs[0] = x
    for j in range(steps):
        x = es.step(0.5 * float(np.sum((x - x_star) ** 2)))
        xs[j + 1] = x
    avg = _period_averages(xs, omegas, dt)
    return np.arange(avg.shape[0], dtype=np.float64) * dt, avg, x_star, es


def _log_rate(t: FloatArray, err: FloatArray) -> float:
    """Decay rate fitted to log(err) while err is between 50% and 5% of its start."""
    sel = (err < 0.5 * err[0]) & (err > 0.05 * err[0])
    return float(-np.polyfit(t[sel], np.log(err[sel]), 1)[0])


# --- a. iterate-for-iterate agreement with the cernml oracle --------------------------------


def test_reference_parameterisation_matches_cernml_extremum_seeker_iterate_for_iterate() -> None:
    es_mod = pytest.importorskip("cernml.extremum_seeking")
    # cernml: amplitude w_i*dt*s, phase w_i*dt*nit + gain*cost with nit = 1 on the first
    # update, clip to the raw bounds (it does not normalise them), decay_rate 1 -> amplitude
    # stays 1. BoundedES.reference gives sqrt(alpha_i*w_i) = w_i*s, and t0 = dt makes the
    # n-th step use t = (n+1)*dt, i.e. nit = n+1.
    n, gain, size, sampling = 4, 2.0, 0.1, 10
    low = np.array([-0.5, -0.4, -0.3, -1.0])
    high = np.array([0.5, 0.6, 0.3, 0.2])

    def cost(x: FloatArray, j: int) -> float:
        # A quadratic whose centre moves partly outside the box, plus a shifting offset.
        centre = np.array([0.8 * np.cos(0.02 * j), -0.7, 0.5 * np.sin(0.03 * j), 0.0])
        return float(np.sum((x - centre) ** 2) + 0.1 * np.sin(0.05 * j))

    seeker = es_mod.ExtremumSeeker(
        gain=gain, oscillation_size=size, oscillation_sampling=sampling, decay_rate=1.0
    )
    es = BoundedES.reference(
        n, k=gain, oscillation_size=size, samples_per_period=sampling, low=low, high=high
    )
    x0 = np.array([0.1, -0.2, 0.0, 0.05])
    oracle = es_mod.Step(x0.copy(), bounds=(low, high))
    x = es.reset(x0, t0=es.dt)
    worst, clipped = 0.0, 0
    for j in range(300):
        oracle = seeker.calc_next_step(oracle, cost=cost(oracle.params, j))
        x = es.step(cost(x, j))
        worst = max(worst, float(np.max(np.abs(oracle.params - x))))
        clipped += int(np.sum((x == low) | (x == high)))
    assert worst < 1e-12
    assert clipped >= 10, "the run must exercise clipping at the bounds"


# --- b. averaging theory: rate k*alpha*c_h/2 -------------------------------------------------


@pytest.mark.parametrize("dither", ["cos", "square", "triangle"])
def test_period_averaged_error_decays_at_rate_k_alpha_c_h_over_2(dither: str) -> None:
    # w0 = 50 >> k*alpha = 1 (averaging), phase shift k*|x-x*|*sqrt(alpha/w) <= 0.2 (first
    # order), 300 samples per period (the discrete jumps of square/triangle are resolved).
    alpha, k = 0.5, 2.0
    t, avg, x_star, _ = _descend_quadratic(
        dither, alpha=alpha, k=k, w0=50.0, samples=300.618, t_end_rates=math.log(30.0)
    )
    fitted = _log_rate(t, np.linalg.norm(avg - x_star, axis=1))
    predicted = k * alpha * dither_gain(dither) / 2.0
    # measured: cos 0.4997 (pred 0.5), square 1.011 (pred 1.0), triangle 0.3335 (pred 1/3)
    assert fitted == pytest.approx(predicted, rel=0.10)


def test_sawtooth_descends_at_rate_k_alpha_c_h_over_2_around_a_shifted_equilibrium() -> None:
    # The sawtooth is not half-wave symmetric: the dither's own part of the cost,
    # k*(alpha/omega_i)*H^2/2 in the phase, averages to a drift 0.5*k*alpha^1.5/sqrt(omega_i)
    # * <h' H^2> with <h' H^2> = (H(0)^2 - <H^2>)/pi = 4*pi/45, shifting the equilibrium by
    # drift/rate = (2*pi/15)*sqrt(alpha/omega_i). So fit x = a + b*exp(-r t), not log|x - x*|.
    alpha, k = 0.5, 2.0
    t, avg, x_star, es = _descend_quadratic(
        "sawtooth", alpha=alpha, k=k, w0=50.0, samples=300.618, t_end_rates=math.log(30.0)
    )
    predicted = k * alpha * dither_gain("sawtooth") / 2.0

    def fit(rate: float) -> tuple[float, FloatArray]:
        basis = np.stack([np.ones_like(t), np.exp(-rate * t)], axis=1)
        coef = np.linalg.lstsq(basis, avg, rcond=None)[0]
        return float(np.sum((avg - basis @ coef) ** 2)), coef[0]

    grid = predicted * np.linspace(0.5, 1.5, 201)
    fitted = float(grid[np.argmin([fit(r)[0] for r in grid])])
    assert fitted == pytest.approx(predicted, rel=0.10)  # measured 1.00 * predicted
    offset = fit(fitted)[1] - x_star
    # measured [0.042, 0.033, 0.026] vs predicted [0.042, 0.035, 0.032]
    np.testing.assert_allclose(offset, 2 * math.pi / 15 * np.sqrt(alpha / es.omegas), rtol=0.3)


# --- c. the update-rate bound holds for any cost ---------------------------------------------


@st.composite
def _es_and_costs(draw: st.DrawFn) -> tuple[BoundedES, FloatArray, list[float]]:
    n = draw(st.integers(1, 5))
    omegas = draw(
        st.lists(st.floats(0.01, 100.0), min_size=n, max_size=n, unique=True).map(np.array)
    )
    dt = draw(st.floats(0.01, 0.99)) * math.pi / float(omegas.max())
    alpha = draw(
        st.one_of(st.floats(0.0, 100.0), st.lists(st.floats(0.0, 100.0), min_size=n, max_size=n))
    )
    low = np.array(draw(st.lists(st.floats(-10.0, 0.0), min_size=n, max_size=n)))
    high = low + np.array(draw(st.lists(st.floats(0.01, 10.0), min_size=n, max_size=n)))
    es = BoundedES(
        alpha=alpha,
        k=draw(st.floats(1e-6, 1e3)),
        omegas=omegas,
        dt=dt,
        low=low,
        high=high,
        dither=draw(st.sampled_from(sorted(DITHERS))),
    )
    x0 = np.array(draw(st.lists(st.floats(-20.0, 20.0), min_size=n, max_size=n)))
    costs = draw(st.lists(st.floats(-1e300, 1e300), min_size=1, max_size=60))
    return es, x0, costs


@settings(max_examples=200, deadline=None)
@given(_es_and_costs())
def test_es_update_never_exceeds_rate_bound_for_any_finite_cost(
    case: tuple[BoundedES, FloatArray, list[float]],
) -> None:
    es, x0, costs = case
    x = es.reset(x0)
    bound = es.step_bound
    np.testing.assert_allclose(bound, es.dt * np.sqrt(es.alpha * es.omegas))
    for c in costs:
        new = es.step(c)
        assert np.all(np.abs(new - x) <= bound + 1e-12)
        assert np.all((es.low <= new) & (new <= es.high))
        x = new


# --- d. tracking a minimum moving on a circle ------------------------------------------------


def test_tracking_error_of_circling_minimum_stays_within_lag_plus_dither_bound() -> None:
    alpha, k = 0.1, 20.0
    lam = k * alpha / 2.0  # averaged gradient-flow rate for cos
    rho, nu = 0.5, 0.1
    centre = np.array([0.2, -0.1])
    omegas = np.array([100.0, 100.0 * math.sqrt(2.0)])
    es = BoundedES(
        alpha=alpha, k=k, omegas=omegas, dt=2 * math.pi / (20 * omegas.max()), low=-2.0, high=2.0
    )
    # Averaged dynamics e' = -lam e - x*' with |x*'| = rho*nu rotating: steady lag
    # rho*nu/sqrt(lam^2 + nu^2). On top, channel i oscillates by sqrt(alpha/omega_i).
    lag = rho * nu / math.sqrt(lam**2 + nu**2)
    dither = math.sqrt(float(np.sum(alpha / omegas)))
    steps = int(2 * 2 * math.pi / nu / es.dt)  # two revolutions
    xs, targets = np.empty((steps, 2)), np.empty((steps, 2))
    x = es.reset(centre)
    for j in range(steps):
        theta = nu * es.t
        target = centre + rho * np.array([math.cos(theta), math.sin(theta)])
        xs[j], targets[j] = x, target
        x = es.step(0.5 * float(np.sum((x - target) ** 2)))
    steady = np.arange(steps) * es.dt > 10.0 / lam
    err = np.linalg.norm(xs - targets, axis=1)[steady]
    # Safety factor 1.2: the averaged picture is exact only as omega -> inf; here the
    # corrections are O(k*alpha/omega) = 2% plus the 20-samples-per-period discretisation
    # (<1%) and the cost-driven phase modulation of the dither. Measured max 0.0915 vs 0.0911.
    assert err.max() <= 1.2 * (lag + dither)
    # Period-averaged (10 slow periods = 0.63 s, target moves 0.06 rad): lag only.
    window = round(10 * 2 * math.pi / float(omegas[0] * es.dt))
    kernel = np.ones(window) / window
    avg_err = np.linalg.norm(
        np.stack([np.convolve(xs[:, i] - targets[:, i], kernel, "valid") for i in (0, 1)], 1),
        axis=1,
    )[steady[: steps - window + 1]]
    assert avg_err.mean() == pytest.approx(lag, rel=0.10)  # measured 0.0500 vs 0.0498
    assert err.max() < 0.25 * rho  # without ES (x held at the centre) the error is rho


# --- e. the paper's first case: stabilisation with a sign-changing control direction --------


def _simulate_stabilisation(
    u_of: Callable[[float, float], float], *, x0: float, dt: float, t_end: float
) -> tuple[FloatArray, FloatArray]:
    """RK4 for x' = 0.5 x + cos(0.2 t) u(t, x): unstable, control direction flips sign."""

    def rhs(t: float, x: float) -> float:
        return 0.5 * x + math.cos(0.2 * t) * u_of(t, x)

    n = int(t_end / dt)
    xs = np.empty(n + 1)
    xs[0] = x = x0
    for j in range(n):
        t = j * dt
        k1 = rhs(t, x)
        k2 = rhs(t + dt / 2, x + dt / 2 * k1)
        k3 = rhs(t + dt / 2, x + dt / 2 * k2)
        k4 = rhs(t + dt, x + dt * k3)
        x += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs[j + 1] = x
        if abs(x) > 1e6:
            return np.arange(j + 2, dtype=np.float64) * dt, xs[: j + 2]
    return np.arange(n + 1, dtype=np.float64) * dt, xs


ALPHA_E, K_E, OMEGA_E = 2.0, 10.0, 500.0


def test_bounded_es_feedback_stabilises_plant_whose_control_direction_changes_sign() -> None:
    # u = sqrt(alpha*omega) cos(omega t + k V), V = x^2. Averaged: xbar' = (0.5 - k alpha g^2)
    # xbar with g = cos(0.2 t): g^2 >= 0 removes the sign ambiguity; the window where
    # k*alpha*g^2 < 0.5 lasts 2*sqrt(0.5/20)/0.2 = 1.6 s and is too short to matter. What
    # remains is the dither |g| sqrt(alpha/omega) <= sqrt(alpha/omega) = 0.063.
    sq = math.sqrt(ALPHA_E * OMEGA_E)
    dt, t_end = 2 * math.pi / (40 * OMEGA_E), 2 * 2 * math.pi / 0.2  # two sign cycles of g
    level = math.sqrt(ALPHA_E / OMEGA_E)
    for x0 in (1.0, -1.5):
        t, xs = _simulate_stabilisation(
            lambda t, x: sq * math.cos(OMEGA_E * t + K_E * x * x), x0=x0, dt=dt, t_end=t_end
        )
        assert t[-1] >= t_end - dt
        assert np.max(np.abs(xs)) <= 1.05 * abs(x0)  # bounded from the start
        assert np.max(np.abs(xs[t > 5.0])) <= 1.1 * level  # measured 0.0632 vs level 0.0632
    # Contrast: a feedback that assumes the sign of g (u = -5x) diverges once g < 0.
    _, naive = _simulate_stabilisation(lambda t, x: -5.0 * x, x0=1.0, dt=1e-2, t_end=t_end)
    assert np.max(np.abs(naive)) > 1e3


def test_bounded_es_increments_drive_the_same_stabilisation() -> None:
    # The ES state integrates u, so its increment over one step is dt*u; apply it through g.
    es = BoundedES(
        alpha=ALPHA_E,
        k=K_E,
        omegas=[OMEGA_E],
        dt=2 * math.pi / (40 * OMEGA_E),
        low=-np.inf,
        high=np.inf,
    )
    theta = es.reset([0.0])
    x, worst_late, t_end = 1.0, 0.0, 2 * math.pi / 0.2
    while es.t < t_end:
        t = es.t
        new_theta = es.step(x * x)
        x += es.dt * 0.5 * x + math.cos(0.2 * t) * float(new_theta[0] - theta[0])
        theta = new_theta
        assert abs(x) <= 1.05
        if t > 5.0:
            worst_late = max(worst_late, abs(x))
    assert worst_late <= 1.1 * math.sqrt(ALPHA_E / OMEGA_E)


# --- f. validation -----------------------------------------------------------------------------

_VALID: dict[str, Any] = {"alpha": 0.5, "k": 1.0, "omegas": [1.0, 1.5, 2.0], "dt": 0.1}


@pytest.mark.parametrize(
    ("override", "name"),
    [
        ({"alpha": -0.1}, "alpha"),
        ({"alpha": math.nan}, "alpha"),
        ({"alpha": math.inf}, "alpha"),
        ({"alpha": [0.1, 0.2]}, "alpha"),
        ({"omegas": [1.0, 1.0, 2.0]}, "omegas"),
        ({"omegas": [1.0, -1.5, 2.0]}, "omegas"),
        ({"omegas": [1.0, 0.0, 2.0]}, "omegas"),
        ({"omegas": [1.0, math.nan, 2.0]}, "omegas"),
        ({"omegas": [1.0, math.inf, 2.0]}, "omegas"),
        ({"omegas": []}, "omegas"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.1}, "dt"),
        ({"dt": math.nan}, "dt"),
        ({"dt": math.pi / 2.0}, "dt"),  # exactly 2 samples per period of omega = 2
        ({"dt": 2.0}, "dt"),
        ({"k": 0.0}, "k"),
        ({"k": -1.0}, "k"),
        ({"k": math.nan}, "k"),
        ({"k": math.inf}, "k"),
        ({"low": 1.0, "high": 1.0}, "low"),
        ({"low": [0.0, 0.0, 2.0], "high": 1.0}, "low"),
        ({"low": math.nan}, "low"),
        ({"low": [-1.0, -1.0]}, "low"),
        ({"high": [1.0, 1.0]}, "high"),
        ({"dither": "sine"}, "dither"),
    ],
)
def test_bad_constructor_argument_raises_value_error_naming_it(
    override: dict[str, Any], name: str
) -> None:
    with pytest.raises(ValueError, match=name) as info:
        BoundedES(**{**_VALID, **override})
    value = next(iter(override.values()))
    if isinstance(value, float):
        assert repr(value) in str(info.value) or str(value) in str(info.value)


def test_unknown_dither_error_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match="sine") as info:
        dither_gain("sine")
    assert all(name in str(info.value) for name in DITHERS)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"n": 0}, "n"),
        ({"n": 2, "samples_per_period": 2}, "samples_per_period"),
        ({"n": 2, "oscillation_size": -0.1}, "oscillation_size"),
        ({"n": 2, "k": 0.0}, "k"),
    ],
)
def test_bad_reference_argument_raises_value_error_naming_it(
    kwargs: dict[str, Any], name: str
) -> None:
    n = kwargs.pop("n")
    with pytest.raises(ValueError, match=name):
        BoundedES.reference(n, **{"k": 1.0, **kwargs})


def test_rejected_reset_or_step_leaves_x_and_t_unchanged() -> None:
    es = BoundedES(**{**_VALID, "k": 1e300})
    with pytest.raises(RuntimeError):
        es.step(0.0)
    with pytest.raises(RuntimeError):
        _ = es.x
    es.reset([0.1, 0.2, 0.3], t0=1.0)
    es.step(1.0)
    es.step(2.0)
    x, t = es.x, es.t
    bad_x0s: list[list[float] | list[list[float]]] = [
        [0.1, 0.2],
        [0.1, math.nan, 0.3],
        [[0.1, 0.2, 0.3]],
    ]
    for bad_x0 in bad_x0s:
        with pytest.raises(ValueError, match="x0"):
            es.reset(bad_x0)
    with pytest.raises(ValueError, match="t0"):
        es.reset([0.0, 0.0, 0.0], t0=math.inf)
    for bad_cost in (math.nan, math.inf, -math.inf, 1e10):  # 1e10 * k overflows the phase
        with pytest.raises(ValueError, match="cost"):
            es.step(bad_cost)
    np.testing.assert_array_equal(es.x, x)
    assert es.t == t
    assert es.t == pytest.approx(1.0 + 2 * es.dt)


def test_reset_clips_x0_and_state_accessors_return_copies() -> None:
    es = BoundedES(**_VALID, low=[-1.0, 0.0, -1.0], high=[1.0, 1.0, 0.5])
    x = es.reset([-3.0, 0.5, 0.7])
    np.testing.assert_array_equal(x, [-1.0, 0.5, 0.5])
    x[:] = 9.0
    es.x[:] = 9.0
    es.step_bound[:] = 9.0
    np.testing.assert_array_equal(es.x, [-1.0, 0.5, 0.5])
    assert np.all(es.step_bound < 1.0)


@pytest.mark.parametrize("cost", [None, np.array([0.1, 0.2]), 1j, "0.5", [0.1]])
def test_bounded_es_step_names_cost(cost: object) -> None:
    from esdrl.es import BoundedES

    es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.5], dt=0.1)
    es.reset([0.0, 0.0])
    with pytest.raises(ValueError, match=r"^cost must be a real number"):
        es.step(cost)  # type: ignore[arg-type]
    np.testing.assert_array_equal(es.x, [0.0, 0.0])  # untouched


def test_bounded_es_construction_names_the_bad_value() -> None:
    from esdrl.es import BoundedES

    with pytest.raises(ValueError, match=r"oscillation_size=1e\+308"):
        BoundedES.reference(3, k=1.0, oscillation_size=1e308)
    for k in ("1", True, 1j):
        with pytest.raises(ValueError, match=r"^k must be a real number"):
            BoundedES(alpha=0.5, k=k, omegas=[1.0], dt=0.1)  # type: ignore[arg-type]
    assert BoundedES(alpha=0.5, k=np.float32(2.0), omegas=[1.0], dt=0.1).k == 2.0


# --- g. reference values and dither gains ------------------------------------------------------


def test_reference_parameterisation_values() -> None:
    es = BoundedES.reference(5, k=0.2, oscillation_size=0.1, samples_per_period=10)
    np.testing.assert_allclose(es.omegas, np.linspace(1.0, 1.75, 5))
    assert es.dt == pytest.approx(2 * math.pi / (10 * 1.75))
    np.testing.assert_allclose(es.alpha, es.omegas * 0.01)
    np.testing.assert_allclose(es.step_bound, es.omegas * es.dt * 0.1)
    assert (es.k, es.n_channels, es.dither) == (0.2, 5, "cos")
    np.testing.assert_array_equal(es.low, -np.ones(5))
    np.testing.assert_array_equal(es.high, np.ones(5))
    assert BoundedES.reference(1, k=1.0).omegas.tolist() == [1.0]
    es_mod = pytest.importorskip("cernml.extremum_seeking")
    seeker = es_mod.ExtremumSeeker(oscillation_sampling=10)
    assert es.dt == pytest.approx(seeker.get_time_step(), rel=1e-15)
    np.testing.assert_array_equal(es.omegas, seeker.get_dithering_freqs(5))


def test_nth_step_after_reset_uses_time_t0_plus_n_dt() -> None:
    es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.3], dt=0.1, low=-np.inf, high=np.inf)
    x = es.reset([0.0, 0.0], t0=2.5)
    for n in range(50):
        t = 2.5 + n * 0.1
        expected = x + es.step_bound * np.cos(es.omegas * t + 0.7)
        x = es.step(0.7)
        np.testing.assert_allclose(x, expected, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", sorted(DITHERS))
def test_dither_is_bounded_zero_mean_and_2pi_periodic(name: str) -> None:
    h = DITHERS[name]
    theta = np.linspace(-10.0, 10.0, 200_001)
    values = h(theta)
    assert np.all(np.abs(values) <= 1.0)
    np.testing.assert_allclose(h(theta + 2 * np.pi), values, atol=1e-9)
    grid = np.arange(400_000, dtype=np.float64) * (2 * np.pi / 400_000)
    assert abs(float(np.mean(h(grid)))) < 1e-5


def test_square_and_triangle_dithers_have_the_phase_of_cos() -> None:
    tri, sq = DITHERS["triangle"], DITHERS["square"]
    np.testing.assert_allclose(
        tri(np.array([0.0, np.pi / 2, np.pi, -np.pi])), [1, 0, -1, -1], atol=1e-15
    )
    theta = np.array([0.0, 1.0, np.pi / 2, 2.0, np.pi, 3 * np.pi / 2, -np.pi / 2])
    assert set(sq(theta).tolist()) <= {-1.0, 1.0}  # definite values where cos(theta) == 0
    np.testing.assert_array_equal(sq(np.array([0.0, 1.0, 2.0, np.pi])), [1, 1, -1, -1])


@pytest.mark.parametrize("name", sorted(DITHERS))
def test_dither_gain_matches_finite_phase_shift_average(name: str) -> None:
    # Independent of the integration by parts in the derivation: average h(theta + eps H)
    # directly, H the zero-mean antiderivative of h; it equals -eps*c_h/2 + O(eps^2).
    h = DITHERS[name]
    n = 2_000_000
    theta = (np.arange(n, dtype=np.float64) + 0.5) * (2 * np.pi / n)
    big_h = np.cumsum(h(theta)) * (2 * np.pi / n)
    big_h -= big_h.mean()
    eps = 1e-3
    numeric = -2.0 * float(np.mean(h(theta + eps * big_h))) / eps
    assert numeric == pytest.approx(dither_gain(name), rel=5e-3)
    assert 2.0 * float(np.mean(h(theta) ** 2)) == pytest.approx(dither_gain(name), rel=1e-6)
