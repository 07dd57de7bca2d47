"""Bounded extremum seeking (ES): the discrete update law used after contact.

Bounded ES (Scheinker & Krstić 2014, "Extremum seeking with bounded update rates",
Systems & Control Letters 63) lets every channel oscillate at its own frequency and puts
the measured cost into the *phase* of the oscillation, never into its amplitude. The
oscillation therefore advances a little faster where the cost is high and slower where it
is low, and on average the parameters descend the gradient of the unknown cost, while each
update stays bounded by ``dt * sqrt(alpha * omega)`` whatever the cost is, even if it is
noisy or time-varying. Scheinker & Scheinker 2016 ("Bounded extremum seeking with
discontinuous dithers", Automatica 69) show that the cosine may be replaced by other
bounded periodic dithers (square, triangle, ...), which only rescales the averaged
gradient gain by a constant computed here by `dither_gain`.

For each channel ``i`` one `BoundedES.step` performs (eq. uESopt of the paper,
discretised)::

    x_i <- clip(x_i + dt * sqrt(alpha_i * omega_i) * h(omega_i * t + k * J), low_i, high_i)
    t   <- t + dt

whose period-averaged dynamics are, for frequencies ``omega_i`` large against ``k*alpha``
(eq. ES_ave of the paper)::

    d xbar_i / dt = -(k * alpha_i / 2) * dither_gain(h) * dJ/dx_i.

The sign follows eq. uESopt (``+k*J``, ``k > 0`` minimises). The paper's eq. es_update
writes ``cos(omega_i*t - k*J_t)``, which with ``k > 0`` would ascend ``J``; here a
maximiser passes ``-J`` as the cost instead.

What it is for: adapting a handful of bounded parameters (the ES-DRL action channels) online
from one scalar cost measurement per step. What it is not for: fast optimisation of a
known or differentiable cost (use a gradient method), noise-free global search, or
stabilising a plant through a direct control input (there ``u`` itself is the dither term,
see the tests); the class never looks at the plant, only at ``J``. It depends on numpy only.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable, Mapping
from typing import SupportsFloat

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DITHERS", "BoundedES", "dither_gain"]

FloatArray = NDArray[np.float64]
Dither = Callable[[FloatArray], FloatArray]


def _cos(theta: FloatArray) -> FloatArray:
    return np.cos(theta)


def _square(theta: FloatArray) -> FloatArray:
    # sign(cos) with the definite value +1 where cos(theta) == 0, so |h| == 1 everywhere.
    return np.where(np.cos(theta) >= 0.0, 1.0, -1.0)


def _triangle(theta: FloatArray) -> FloatArray:
    # Wrap into [-pi, pi): 1 at theta = 0, -1 at theta = +-pi, linear in between.
    phi = np.mod(theta + np.pi, 2.0 * np.pi) - np.pi
    return 1.0 - 2.0 * np.abs(phi) / np.pi


def _sawtooth(theta: FloatArray) -> FloatArray:
    # Falling ramp: 1 at theta = 0+, reaching -1 just before 2*pi, then jumping back.
    return 1.0 - np.mod(theta, 2.0 * np.pi) / np.pi


DITHERS: Mapping[str, Dither] = types.MappingProxyType(
    {"cos": _cos, "square": _square, "triangle": _triangle, "sawtooth": _sawtooth}
)
"""The known dithers ``h``: each is 2*pi-periodic, bounded by 1 and has zero mean."""

# c_h = <h^2> / <cos^2> = 2 <h^2>, mean over one period (derivation in `dither_gain`).
_GAINS: Mapping[str, float] = types.MappingProxyType(
    {"cos": 1.0, "square": 2.0, "triangle": 2.0 / 3.0, "sawtooth": 2.0 / 3.0}
)


def _known(name: object) -> str:
    if not isinstance(name, str) or name not in DITHERS:
        raise ValueError(f"dither must be one of {sorted(DITHERS)}, got {name!r}")
    return name


def dither_gain(name: str) -> float:
    """Return the averaged-gradient gain ``c_h`` of a dither, relative to ``cos``.

    For ``u_i = sqrt(alpha*omega_i) * h(omega_i*t + k*J)`` with ``h`` 2*pi-periodic,
    bounded and of zero mean, the fast part of ``x_i`` is ``sqrt(alpha/omega_i) * H``
    with ``H`` the zero-mean antiderivative of ``h``. Expanding to first order in the
    small phase shift ``k * dJ/dx_i * sqrt(alpha/omega_i) * H`` and averaging over a
    period (cross-channel terms vanish because the frequencies are distinct and
    non-resonant) leaves ``d xbar_i/dt = k*alpha * <h' H> * dJ/dx_i``. Integrating by
    parts over one period, ``<h' H> = -<h H'> = -<h^2>`` (``H`` is continuous even when
    ``h`` jumps), hence::

        d xbar_i/dt = -(k*alpha/2) * c_h * dJ/dx_i,   c_h = 2 <h^2> = <h^2> / <cos^2>.

    Equivalently ``c_h`` is the sum of the squared Fourier amplitudes of ``h``
    (Parseval). Closed forms: cos ``<cos^2> = 1/2`` so ``c = 1``; square ``h^2 = 1`` so
    ``c = 2`` (the largest possible for ``|h| <= 1``: at equal update-rate bound the
    square dither descends twice as fast as the cosine); triangle and sawtooth are
    linear in the phase, ``<h^2> = (1/2) * int_{-1}^{1} s^2 ds = 1/3``, so ``c = 2/3``.
    The conditions used, as in Scheinker & Scheinker 2016: ``h`` bounded, periodic,
    zero mean, ``<h^2> > 0``, and frequencies without low-order resonances. cos, square
    and triangle are also half-wave symmetric (``<h' H^2> = 0``); the sawtooth is not, so
    on a quadratic cost its averaged equilibrium is shifted by ``O(sqrt(alpha/omega))``
    (``(2*pi/15) * sqrt(alpha/omega_i)`` on ``J = |x - x*|^2 / 2``). In discrete time the
    jumps of square and sawtooth need many samples per period (hundreds in the tests) for
    the averaged rate to be reached; at 10 samples per period use ``cos``.

    Args:
        name: One of ``"cos"``, ``"square"``, ``"triangle"``, ``"sawtooth"``.

    Returns:
        ``c_h``, so that the averaged descent rate on ``J = |x|^2 / 2`` is
        ``k * alpha * c_h / 2``.

    Example:
        >>> [dither_gain(h) for h in ("cos", "square")]
        [1.0, 2.0]
        >>> round(dither_gain("triangle"), 6)
        0.666667
        >>> dither_gain("sine")
        Traceback (most recent call last):
        ...
        ValueError: dither must be one of ['cos', 'sawtooth', 'square', 'triangle'], got 'sine'
    """
    return _GAINS[_known(name)]


def _bounded_es_step(
    x: FloatArray,
    t: float,
    cost: float,
    *,
    amplitude: FloatArray,
    omegas: FloatArray,
    k: float,
    low: FloatArray,
    high: FloatArray,
    h: Dither,
) -> FloatArray:
    """One discrete step of the bounded ES law; ``amplitude = dt * sqrt(alpha * omega)``."""
    # Eq. (uESopt), Euler-discretised: x_i += dt*sqrt(alpha*omega_i)*h(omega_i*t + k*J),
    # then clipped; the cost only shifts the phase, so |step_i| <= dt*sqrt(alpha*omega_i).
    return np.clip(x + amplitude * h(omegas * t + k * cost), low, high)


def _per_channel(name: str, value: ArrayLike, n: int) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(
            f"{name} must be a scalar or have one value per channel ({n}), "
            f"got shape {arr.shape}: {value!r}"
        )
    return arr.copy()


def _finite_float(name: str, value: SupportsFloat) -> float:
    # Strings, bools, complex numbers and arrays other than 0-d are not costs or gains,
    # even where float() would accept them ("1", True, array([0.5])).
    if isinstance(value, str | bytes | bool | complex) or (
        isinstance(value, np.ndarray) and value.ndim != 0
    ):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


class BoundedES:
    """Bounded extremum seeker: minimises a measured cost ``J`` one step at a time.

    Args:
        alpha: Dither-amplitude parameter, ``>= 0`` and finite; a scalar or one value
            per channel. A constant cost makes channel ``i`` oscillate with amplitude
            ``sqrt(alpha_i / omega_i)`` (for ``cos``).
        k: ES gain, finite and ``> 0``; ``k > 0`` *minimises* ``J``. To maximise a
            quantity, pass its negative as the cost.
        omegas: Dither frequencies, one per channel: finite, ``> 0`` and pairwise
            distinct. Their number fixes `n_channels`.
        dt: ES time step, ``> 0``, with more than two samples per fastest dither period
            (``dt * max(omegas) < pi``).
        low: Lower bound, scalar or per channel (may be ``-inf``).
        high: Upper bound, scalar or per channel, ``> low`` on every channel.
        dither: Name of the dither ``h``, one of `DITHERS`.

    Raises:
        ValueError: Naming the parameter and the bad value.

    Example:
        >>> es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.5], dt=0.1)
        >>> es.n_channels
        2
        >>> es.step_bound
        array([0.07071068, 0.08660254])
        >>> BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.0], dt=0.1)
        Traceback (most recent call last):
        ...
        ValueError: omegas must be pairwise distinct, got array([1., 1.])
    """

    def __init__(
        self,
        *,
        alpha: float | ArrayLike,
        k: float,
        omegas: ArrayLike,
        dt: float,
        low: float | ArrayLike = -1.0,
        high: float | ArrayLike = 1.0,
        dither: str = "cos",
    ) -> None:
        om = np.asarray(omegas, dtype=np.float64)
        if om.ndim != 1 or om.size == 0:
            raise ValueError(f"omegas must be a non-empty 1-D array, got {omegas!r}")
        if not (np.all(np.isfinite(om)) and np.all(om > 0.0)):
            raise ValueError(f"omegas must be finite and > 0, got {om!r}")
        if np.unique(om).size != om.size:
            raise ValueError(f"omegas must be pairwise distinct, got {om!r}")
        n = om.size
        a = _per_channel("alpha", alpha, n)
        if not (np.all(np.isfinite(a)) and np.all(a >= 0.0)):
            raise ValueError(f"alpha must be finite and >= 0, got {alpha!r}")
        k_ = _finite_float("k", k)
        if k_ <= 0.0:
            raise ValueError(f"k must be > 0 (pass -J as the cost to maximise J), got {k!r}")
        dt_ = _finite_float("dt", dt)
        if dt_ <= 0.0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if dt_ * float(om.max()) >= math.pi:
            raise ValueError(
                "dt*max(omegas) must be < pi (more than 2 samples per dither period), "
                f"got dt={dt!r}, max(omegas)={float(om.max())!r}"
            )
        lo = _per_channel("low", low, n)
        hi = _per_channel("high", high, n)
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo >= hi):
            raise ValueError(f"low must be < high on every channel, got low={low!r}, high={high!r}")
        self._h = DITHERS[_known(dither)]
        self.dither = dither
        self.alpha = a
        self.k = k_
        self.omegas = om.copy()
        self.dt = dt_
        self.low = lo
        self.high = hi
        self._amplitude = dt_ * np.sqrt(a * om)
        self._omega_max = float(om.max())
        self._x: FloatArray | None = None
        self._t0 = 0.0
        self._n = 0

    @classmethod
    def reference(
        cls,
        n: int,
        *,
        k: float,
        oscillation_size: float = 0.1,
        samples_per_period: float = 10,
        low: float | ArrayLike = -1.0,
        high: float | ArrayLike = 1.0,
        dither: str = "cos",
    ) -> BoundedES:
        """Build the public reference parameterisation (Scheinker; cernml ``ExtremumSeeker``).

        ``omegas = linspace(1, 1.75, n)``, ``dt = 2*pi / (samples_per_period * 1.75)`` and
        ``alpha_i = omega_i * oscillation_size**2``, so that each step moves channel ``i``
        by at most ``omega_i * dt * oscillation_size`` and a constant cost makes it
        oscillate with amplitude ``oscillation_size``.

        Example:
            >>> es = BoundedES.reference(3, k=0.2)
            >>> es.omegas
            array([1.   , 1.375, 1.75 ])
            >>> round(es.dt, 6), es.alpha.round(6).tolist()
            (0.359039, [0.01, 0.01375, 0.0175])
        """
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1:
            raise ValueError(f"n must be an integer >= 1, got {n!r}")
        size = _finite_float("oscillation_size", oscillation_size)
        if size < 0.0:
            raise ValueError(f"oscillation_size must be >= 0, got {oscillation_size!r}")
        sps = _finite_float("samples_per_period", samples_per_period)
        if sps <= 2.0:
            raise ValueError(f"samples_per_period must be > 2, got {samples_per_period!r}")
        omegas = np.linspace(1.0, 1.75, int(n))
        if not math.isfinite(1.75 * size * size):  # size**2 would overflow
            raise ValueError(
                f"oscillation_size={oscillation_size!r}: alpha = omega*oscillation_size**2 "
                "overflows; use a size below 1e150"
            )
        return cls(
            alpha=omegas * size**2,
            k=k,
            omegas=omegas,
            dt=2.0 * math.pi / (sps * 1.75),
            low=low,
            high=high,
            dither=dither,
        )

    def reset(self, x0: ArrayLike, t0: float = 0.0) -> FloatArray:
        """Start from ``x0`` (clipped into ``[low, high]``) at time ``t0``; return a copy.

        The n-th `step` after this call (n = 0, 1, ...) uses ``t = t0 + n*dt``. A bad
        ``x0`` or ``t0`` raises ``ValueError`` and leaves the previous state untouched.

        Example:
            >>> es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.5], dt=0.1)
            >>> es.reset([0.5, 3.0])
            array([0.5, 1. ])
            >>> es.reset([0.5])
            Traceback (most recent call last):
            ...
            ValueError: x0 must have shape (2,), got shape (1,): [0.5]
        """
        x = np.asarray(x0, dtype=np.float64)
        if x.shape != (self.n_channels,):
            raise ValueError(
                f"x0 must have shape ({self.n_channels},), got shape {x.shape}: {x0!r}"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError(f"x0 must be finite, got {x0!r}")
        t0_ = _finite_float("t0", t0)
        self._x = np.clip(x, self.low, self.high)
        self._t0 = t0_
        self._n = 0
        return self._x.copy()

    def step(self, cost: SupportsFloat) -> FloatArray:
        """Feed the cost measured at the current `x`; advance `t` by ``dt``; return new x.

        A NaN or infinite cost (or one whose phase ``omega*t + k*cost`` overflows)
        raises ``ValueError`` and leaves `x` and `t` untouched.

        Example:
            >>> es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0, 1.5], dt=0.1)
            >>> _ = es.reset([0.0, 0.0])
            >>> es.step(0.0)
            array([0.07071068, 0.08660254])
            >>> round(es.t, 12)
            0.1
            >>> es.step(float("nan"))
            Traceback (most recent call last):
            ...
            ValueError: cost must be finite, got nan
        """
        if self._x is None:
            raise RuntimeError("call reset(x0) before step(cost)")
        c = _finite_float("cost", cost)
        t = self.t
        # |omega*t + k*cost| <= max(omega)*|t| + k*|cost|: finite bound -> finite phase.
        if not math.isfinite(self._omega_max * abs(t) + self.k * abs(c)):
            raise ValueError(
                f"cost must keep the phase omega*t + k*cost finite, got cost={cost!r}, "
                f"k={self.k!r}, t={t!r}"
            )
        self._x = _bounded_es_step(
            self._x,
            t,
            c,
            amplitude=self._amplitude,
            omegas=self.omegas,
            k=self.k,
            low=self.low,
            high=self.high,
            h=self._h,
        )
        self._n += 1
        return self._x.copy()

    @property
    def x(self) -> FloatArray:
        """A copy of the current parameters (raises ``RuntimeError`` before `reset`)."""
        if self._x is None:
            raise RuntimeError("call reset(x0) before reading x")
        return self._x.copy()

    @property
    def t(self) -> float:
        """The time the next `step` uses: ``t0 + (steps since reset) * dt``.

        Computed from the step count, so it does not drift by rounding.

        Example:
            >>> es = BoundedES(alpha=0.5, k=1.0, omegas=[1.0], dt=0.25)
            >>> _ = es.reset([0.0], t0=1.0)
            >>> _ = es.step(0.0), es.step(0.0)
            >>> es.t
            1.5
        """
        if self._x is None:
            raise RuntimeError("call reset(x0) before reading t")
        return self._t0 + self._n * self.dt

    @property
    def n_channels(self) -> int:
        """Number of channels, the length of ``omegas``."""
        return int(self.omegas.size)

    @property
    def step_bound(self) -> FloatArray:
        """Per-channel bound on one update, ``dt * sqrt(alpha_i * omega_i)`` (a copy)."""
        return self._amplitude.copy()
