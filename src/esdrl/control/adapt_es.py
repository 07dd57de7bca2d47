"""Bounded ES adapting the action frame: the paper's method as an adaptation law.

The law corrects the Cartesian command ``a[:3]`` of any controller for a plant whose
actuation map is off (a rotated or reversed frame, a gain), model-free: it sees only one
measured cost value per step and tunes the frame parameters by bounded extremum seeking
(eq. uESopt of the paper, the form of eq. es_update, as :class:`esdrl.es.BoundedES` runs it).
It is an *adaptation law* in the sense of the wrapper that applies it: the wrapper calls
:meth:`FrameES.reset` at the episode's start, :meth:`FrameES.correction` before each step
and :meth:`FrameES.observe` after it.

Plant and model. The command is u_t = (sent action)[:3], the gripper p_t = obs[0:3], the
realised displacement d_t = (p_{t+1} - p_t) / 0.05 and the nominal map M0 (d = M0 u on the
nominal plant; FACTS: M0 ~ diag(0.63, 0.63, 0.62)). A fault acts on the command before the
arm, as the env's wrappers do, so the plant is M = M0 P with P = I when nominal. The law
models P by the frame parameters

    theta = (phi, l_xy, l_z)                [signs=False]
    theta = (phi, l_xy, l_z, s_x, s_y)      [signs=True]

    P(theta) = diag(s) R_z(phi) G,   G = diag(e^{l_xy}, e^{l_xy}, e^{l_z}),    (eq. P_model)

with R_z the rotation about z and s = (s_x, s_y, 1), s = (1, 1, 1) when ``signs`` is off.
The correction is the inverse of the modelled plant relative to M0:

    M(theta) = M0 P(theta),
    C(theta) = M(theta)^{-1} M0 = G^{-1} R_z(-phi) diag(s),                      (eq. C_theta)

so M C(theta) = M0 when the model is right (C(theta) = P(theta)^{-1} exactly for s_i = +-1,
since then s_i^{-1} = s_i). The wrapper sends u_t = C_t a_t / max(1, |C_t a_t|_inf), a_t the
wrapped controller's a[:3], and the gripper channel unchanged.

Signs. The per-axis signs are what a rotation cannot represent: a reflection (x or y
reversed alone, det P < 0). ES needs continuous parameters, so with ``signs=True`` s_x and
s_y are continuous factors in [-1, 1] started at +1, entering C(theta) directly (eq.
C_theta): the correction then passes continuously from +1 to -1 on an axis (through 0,
where that axis is briefly not driven), instead of jumping. The factors enter the
correction and not the modelled plant so that C(theta) stays bounded (1 / s_i would blow
up at 0). Only x and y: the reversal families reverse x, y or both, never z, and every
further coordinate needs its own dither frequency and slows ES on the others (on the
synthetic plant of the tests a z sign as well made reflections fail in most runs). They
are off by default: a rotation or a reversal of both x and y (phi = pi) needs none.

Cost (measured after each step, on the command the correction produced it from):

    u~_t = C_t^{-1} u_t  (= a_t / max(1, |C_t a_t|_inf): the intended command, as sent)
    J_t  = |w(d_t - M0 u~_t)|^2 / (max(|w d_t|, |w M0 u~_t| / 10) |w M0 u~_t|)
                                                    [cost="prediction"]   (eq. J_pred)
    J_t  = (d1_{t+1} - d1_t) / (0.05 |w M0 u~_t|)  [cost="progress"]     (eq. J_prog)

J_pred is the realised motion against what the command intended under the nominal plant;
since M0 u~_t = M(theta_t) u_t it is also the one-step prediction error of the model, so it
is 0 at P(theta) = P. It is normalised so that it does not scale with the size of the
command (a raw squared error changes with the policy's speed, not with theta, and ES reads
that as the cost's slope), and by |d| |M0 u~| rather than |M0 u~|^2 because that separates
angle and gain: for a planar similarity plant g_t R(phi_t) it is
J = 2 cosh(l_xy - log g_t) - 2 cos(phi - phi_t), minimal at the true gain whatever the angle
(normalised by |M0 u~|^2 alone it pulls the modelled gain up while the angle is wrong, which
flattens J in phi). The floor keeps J bounded when the arm does not move. J_prog is the
approach rate of the gripper to the block (``info["d1"]``) per unit of intended travel, -1
when the gripper closes on the block at the intended speed; it only informs while the
controller steers the gripper to the block (before contact).

ES (eq. uESopt, ``+ k J``: k > 0 minimises), one update per counted sample:

    theta_{i,n+1} = clip(theta_{i,n} + dt sqrt(alpha omega_i) cos(omega_i n dt + k J_n),
                         low_i, high_i)                                          (eq. es_theta)

theta_0 = (0, 0, 0[, 1, 1]) (C = I), bounds |phi| <= ``phi_max``, |l| <= ``log_gain_max``,
s_i in [-1, 1]. Whatever J is, |theta_{i,n+1} - theta_{i,n}| <= dt sqrt(alpha omega_i): the
bounded-ES guarantee on the rate at which the frame can change.

Samples. A step counts (for the guard and for ES) only with enough excitation and inside the
free workspace (the rule issue 36 sets for the identification law too): |u_t| >= ``u_min``;
p_t and p_{t+1} inside the reach box (:data:`esdrl.envs.scenario_base.REACH` unless another
box is given); not pressing into the table. A step that presses (p_t,z < TABLE_TOP_Z +
``table_clearance`` with u_t,z < 0: the table blocks the z motion) is measured in the plane
only: the z components of d, u and u~ are left out of e_t and J_t (the weights
w = (1, 1, 0) below, w = (1, 1, 1) otherwise) and the excitation is |u_t,xy| >= ``u_min``;
the push policy keeps the gripper on the table, so dropping those steps would leave the law
blind on push. Other steps leave theta, the ES time and the guard as they are.

Guard. Whether the plant is off is read from the nominal model's error on the command sent,

    e_t = |w(d_t - M0 u_t)|^2 / |w M0 u_t|^2,
    ebar_n = lambda ebar_{n-1} + (1 - lambda) e_n,                              (eq. guard)

over the counted samples (ebar_0 = 0, lambda = ``ema``). It engages after ``engage_steps``
samples in a row with ebar > ``engage_error`` and releases after ``release_steps`` samples in
a row with ebar < ``release_error`` (hysteresis: release_error < engage_error). e_t does not
depend on theta (it compares d with M0 u, u what was sent), so a corrected faulty plant stays
engaged and a nominal one is released whatever ES has done. Until it engages, and whenever it
is released, :meth:`FrameES.correction` returns None: the wrapped controller's action goes to
the env bit for bit, and ES does not run. The defaults 0.16 / 0.0625 are the prototype's
0.4 / 0.25 on ||M_hat M0^-1 - I|| squared; nominal push episodes stay below 0.015 inside the
reach box.

Measured (2026-12-25, 12 episodes of 50 steps, seeds 3000000-3000011, the shipped top
policies, ActionRotation around the stock env, correction applied by a hand-written wrapper;
successes RL-only / FrameES): push rotation 90: 1 / 10 (alpha 0.05, k 5: 1; alpha 0.3, k 2:
7; cost="progress": 2; signs=True: 1; box=WORKSPACE of esdrl.envs.wrappers: 12);
pick-and-place rotation 90: 1 / 9 (alpha 0.05, k 5: 5); rotation 135: push 1 / 1,
pick-and-place 1 / 1 (push with alpha 0.2, k 6 or alpha 0.4, k 3: 1); rotation 180 (the xy
reversal from step 0): push 1 / 1 (1 with the WORKSPACE box too), pick-and-place 1 / 1.
Nominal: 12 of 12 episodes bit-identical in every one of those runs. Limits: at 135 and
180 degrees ES starts near or at the maximum of J in phi (at the maximum the averaged
gradient is zero) and the faulty policy drives the gripper out of the reach box within
about 5 steps, so ES gets too few samples in 50 steps (it needs some 20-40); with signs on,
the two more dithered coordinates cost more than they give on rotations. These defaults
are the sweep's starting point; the atlas runs the sweep's choice per task
(:data:`esdrl.experiments.settings.ADAPT_SETTINGS`, evidence in ``sweeps/adapt/``).

It depends on numpy, :mod:`esdrl.es` and the scene's geometry (:mod:`esdrl.envs.scenario_base`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from esdrl.control.adapt import AdaptationLaw, LawSpec, load_m0, register_law
from esdrl.control.base import FloatArray, Obs, check_int, check_number
from esdrl.control.es_action import REF_DT, params_from_dict
from esdrl.envs.scenario_base import REACH, TABLE_TOP_Z, ReachBox
from esdrl.es import DITHERS, BoundedES

__all__ = ["COSTS", "DEFAULT_M0", "STEP_SECONDS", "FrameES", "FrameESParams", "frame_correction"]

Cost = Literal["prediction", "progress"]
COSTS: tuple[Cost, ...] = ("prediction", "progress")
#: The nominal map from FACTS ("Adapting to the plant"), until a calibration file exists.
DEFAULT_M0: tuple[tuple[float, float, float], ...] = (
    (0.63, 0.0, 0.0), (0.0, 0.63, 0.0), (0.0, 0.0, 0.62))
#: One env step: the gripper moves 0.05 m per unit of action, d_t = (p_{t+1} - p_t) / 0.05.
STEP_SECONDS = 0.05
#: A correction this badly conditioned is not inverted for u~ (the sample is not counted).
_MAX_COND = 1e8


def _default_omegas(n: int) -> tuple[float, ...]:
    """Scheinker's linspace(1, 1.75, n): distinct, no integer ratios (n = 3: REF_OMEGAS)."""
    return tuple(float(w) for w in np.linspace(1.0, 1.75, n))


@dataclass(frozen=True)
class FrameESParams:
    """Parameters of :class:`FrameES` (validated at construction; errors name the field).

    Example:
        >>> p = FrameESParams()
        >>> p.n_theta, p.omegas
        (3, (1.0, 1.375, 1.75))
        >>> FrameESParams(signs=True).n_theta
        5
        >>> FrameESParams(release_error=0.2, engage_error=0.1)
        Traceback (most recent call last):
        ...
        ValueError: FrameESParams.release_error must be < engage_error (hysteresis), got 0.2 >= 0.1
    """

    alpha: float = 0.2
    """Dither-amplitude parameter alpha (>= 0): theta_i moves at most dt sqrt(alpha omega_i)
    per counted step and dithers with amplitude sqrt(alpha / omega_i) (radians for phi)."""
    k: float = 3.0
    """ES gain k (> 0 minimises J; J_pred is dimensionless, J_prog in units of the intended
    travel)."""
    dt: float = REF_DT
    """ES time per counted step (default: 10 samples per period of the fastest dither)."""
    omegas: tuple[float, ...] | None = None
    """Dither frequencies, one per coordinate of theta, pairwise distinct; None:
    linspace(1, 1.75, n_theta) (for 3: (1, 1.375, 1.75), as es_action's REF_OMEGAS)."""
    dither: str = "cos"
    """Dither shape, one of :data:`esdrl.es.DITHERS`."""
    cost: Cost = "prediction"
    """The measured cost J: ``"prediction"`` (eq. J_pred) or ``"progress"`` (eq. J_prog)."""
    signs: bool = False
    """Adapt per-axis sign factors s_x, s_y as well (module docstring, "Signs")."""
    phi_max: float = math.pi
    """Bound on |phi| (rad), in (0, pi]."""
    log_gain_max: float = math.log(4.0)
    """Bound on |l_xy| and |l_z| (the modelled gains lie in [e^-b, e^b]), > 0."""
    u_min: float = 0.25
    """Excitation: a step counts only with |u_t| >= u_min (action units), >= 0."""
    table_clearance: float = 0.03
    """A step with p_z < TABLE_TOP_Z + table_clearance and u_z < 0 presses into the table
    and is measured in the plane only (m), >= 0."""
    ema: float = 0.7
    """lambda of the guard's running mean (eq. guard), in [0, 1)."""
    engage_error: float = 0.16
    """The guard engages after ``engage_steps`` counted samples in a row with ebar above it."""
    release_error: float = 0.0625
    """The guard releases after ``release_steps`` counted samples in a row with ebar below it
    (< engage_error)."""
    engage_steps: int = 3
    """Counted samples in a row above engage_error to engage, >= 1."""
    release_steps: int = 5
    """Counted samples in a row below release_error to release, >= 1."""

    def __post_init__(self) -> None:
        o = "FrameESParams"
        for name in ("alpha", "k", "dt", "phi_max", "log_gain_max", "u_min", "table_clearance",
                     "ema", "engage_error", "release_error"):
            check_number(o, name, getattr(self, name))
        for name in ("alpha", "u_min", "table_clearance", "release_error"):
            if getattr(self, name) < 0:
                raise ValueError(f"{o}.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.k <= 0:
            raise ValueError(f"{o}.k must be > 0 (k > 0 minimises J), got {self.k!r}")
        if not 0.0 < self.phi_max <= math.pi:
            raise ValueError(f"{o}.phi_max must be in (0, pi], got {self.phi_max!r}")
        if self.log_gain_max <= 0:
            raise ValueError(f"{o}.log_gain_max must be > 0, got {self.log_gain_max!r}")
        if not 0.0 <= self.ema < 1.0:
            raise ValueError(f"{o}.ema must be in [0, 1), got {self.ema!r}")
        if self.release_error >= self.engage_error:
            raise ValueError(f"{o}.release_error must be < engage_error (hysteresis), got "
                             f"{self.release_error!r} >= {self.engage_error!r}")
        check_int(o, "engage_steps", self.engage_steps, low=1)
        check_int(o, "release_steps", self.release_steps, low=1)
        if self.cost not in COSTS:
            raise ValueError(f"{o}.cost must be one of {COSTS}, got {self.cost!r}")
        if not isinstance(self.signs, bool):
            raise ValueError(f"{o}.signs must be a bool, got {self.signs!r}")
        if self.dither not in DITHERS:
            raise ValueError(f"{o}.dither must be one of {sorted(DITHERS)}, got {self.dither!r}")
        if self.omegas is None:
            om = _default_omegas(self.n_theta)
        else:
            try:
                om = tuple(float(w) for w in self.omegas)
            except (TypeError, ValueError):
                raise ValueError(f"{o}.omegas must be a sequence of numbers, got "
                                 f"{self.omegas!r}") from None
            if len(om) != self.n_theta:
                raise ValueError(f"{o}.omegas needs {self.n_theta} frequencies (one per "
                                 f"coordinate of theta, signs={self.signs}), got {om!r}")
        object.__setattr__(self, "omegas", om)
        try:  # BoundedES checks omegas (finite, > 0, distinct) and dt (dt max(omega) < pi)
            self.make_es()
        except ValueError as err:
            raise ValueError(f"{o}: {err}") from None

    @property
    def n_theta(self) -> int:
        """The number of frame parameters: 3, or 5 with signs."""
        return 5 if self.signs else 3

    @property
    def theta0(self) -> FloatArray:
        """The start theta_0: the identity correction."""
        return np.array([0.0, 0.0, 0.0, 1.0, 1.0][: self.n_theta])

    @property
    def low(self) -> FloatArray:
        b = self.log_gain_max
        return np.array([-self.phi_max, -b, -b, -1.0, -1.0][: self.n_theta])

    @property
    def high(self) -> FloatArray:
        b = self.log_gain_max
        return np.array([self.phi_max, b, b, 1.0, 1.0][: self.n_theta])

    @property
    def step_bound(self) -> FloatArray:
        """Per-coordinate bound on one update of theta, dt sqrt(alpha omega_i)."""
        bound: FloatArray = self.dt * np.sqrt(self.alpha * np.asarray(self.omegas))
        return bound

    def make_es(self) -> BoundedES:
        """A fresh :class:`BoundedES` on theta, bounded as :attr:`low`, :attr:`high` say."""
        return BoundedES(alpha=self.alpha, k=self.k, omegas=self.omegas or (), dt=self.dt,
                         low=self.low, high=self.high, dither=self.dither)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["omegas"] = list(self.omegas or ())
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FrameESParams:
        return params_from_dict(cls, d)


def frame_correction(theta: ArrayLike) -> FloatArray:
    """C(theta) = G^{-1} R_z(-phi) diag(s) (eq. C_theta), for theta of length 3 or 5.

    >>> np.round(frame_correction([np.pi / 2, 0.0, 0.0]) @ [0.0, 1.0, 0.0], 12).tolist()
    [1.0, 0.0, 0.0]
    >>> frame_correction([0.0, np.log(2.0), 0.0, -1.0, 1.0]).diagonal().tolist()
    [-0.5, 0.5, 1.0]
    """
    th = np.asarray(theta, dtype=np.float64).reshape(-1)
    if th.size not in (3, 5):
        raise ValueError(f"theta must have 3 or 5 coordinates, got {th.size}")
    phi, l_xy, l_z = float(th[0]), float(th[1]), float(th[2])
    c, s = math.cos(phi), math.sin(phi)
    rot_inv = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # R_z(-phi)
    g_inv = np.array([math.exp(-l_xy), math.exp(-l_xy), math.exp(-l_z)])
    out: FloatArray = g_inv[:, None] * rot_inv
    if th.size == 5:
        out[:, :2] *= th[3:5][None, :]  # ... diag(s_x, s_y, 1): column j scaled by s_j
    return out


class FrameES:
    """Bounded ES on the frame theta = (phi, l_xy, l_z[, s]): an adaptation law.

    Args:
        params: The :class:`FrameESParams`.
        m0: The nominal map M0 (3x3, invertible); default :data:`DEFAULT_M0`.
        box: The free workspace of the gripper; default :data:`~esdrl.envs.scenario_base.REACH`.

    Example (a point mass p <- p + 0.05 M0 R_z(90 deg) u, driven to targets by a
    proportional controller, far from any table; the wrapper's part written out; a small
    dither, alpha = 0.05, so that the last C shows the frame ES converged to):
        >>> m0 = np.diag([0.63, 0.63, 0.62])
        >>> rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        >>> anywhere = ReachBox(lo=(-9.0, -9.0, -9.0), hi=(9.0, 9.0, 9.0))
        >>> law = FrameES(FrameESParams(alpha=0.05, k=5.0), m0=m0, box=anywhere)
        >>> p, rng = np.array([1.3, 0.75, 0.55]), np.random.default_rng(1)
        >>> law.reset({"observation": p}, {})
        >>> law.correction() is None
        True
        >>> for t in range(300):
        ...     if t % 15 == 0:
        ...         target = np.array([1.3, 0.75, 0.55]) + rng.uniform(-0.15, 0.15, 3)
        ...     a = np.clip(10.0 * (target - p), -1.0, 1.0)
        ...     C = law.correction()
        ...     u = a if C is None else C @ a / max(1.0, float(np.abs(C @ a).max()))
        ...     p = p + 0.05 * m0 @ rot @ u
        ...     law.observe(u, {"observation": p}, {})
        >>> C = law.correction()
        >>> law.engaged, bool(np.linalg.norm(m0 @ rot @ C - m0) < 0.35 * np.linalg.norm(m0))
        (True, True)
    """

    name = "es-frame"

    def __init__(self, params: FrameESParams | None = None, *, m0: ArrayLike | None = None,
                 box: ReachBox = REACH) -> None:
        self.params = FrameESParams() if params is None else params
        if not isinstance(self.params, FrameESParams):
            raise TypeError(f"FrameES needs FrameESParams, got {type(self.params).__name__}")
        m = np.asarray(DEFAULT_M0 if m0 is None else m0, dtype=np.float64)
        if m.shape != (3, 3) or not np.all(np.isfinite(m)):
            raise ValueError(f"m0 must be a finite 3x3 array, got {m0!r}")
        if np.linalg.cond(m) > _MAX_COND:
            raise ValueError(f"m0 must be invertible, got {m0!r}")
        if not isinstance(box, ReachBox):
            raise TypeError(f"box must be a ReachBox, got {type(box).__name__}")
        self.m0: FloatArray = m.copy()
        self.box = box
        # The per-step algebra runs on plain floats: NumPy's per-call overhead on 3-vectors
        # would be most of the law's cost per step.
        self._m = tuple(float(v) for v in m.reshape(-1))
        self._lo = tuple(float(v) for v in box.lo)
        self._hi = tuple(float(v) for v in box.hi)
        self._z_press = TABLE_TOP_Z + self.params.table_clearance
        self._es = self.params.make_es()
        self._p = (0.0, 0.0, 0.0)
        self.reset({"observation": np.zeros(3)}, {"d1": 0.0})

    @property
    def theta(self) -> FloatArray:
        """The current frame parameters (a copy)."""
        return self._theta.copy()

    @property
    def step_bound(self) -> FloatArray:
        """Per-coordinate bound on one update of theta (eq. es_theta)."""
        return self.params.step_bound

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        """Start an episode: theta_0 (C = I), guard released, statistics cleared."""
        self._set_theta(self._es.reset(self.params.theta0))
        self._theta_sent: tuple[float, ...] | None = None
        o = obs["observation"]
        self._p = (float(o[0]), float(o[1]), float(o[2]))
        self._d1 = _d1(info, self.params.cost)
        self.engaged = False
        self.ebar = 0.0
        self.last_cost: float | None = None
        self.samples = self.updates = 0
        self._above = self._below = 0

    def correction(self) -> FloatArray | None:
        """C_t = C(theta_t) (eq. C_theta) while the guard is engaged, else None."""
        if not self.engaged:
            self._theta_sent = None
            return None
        self._theta_sent = self._theta_f
        return self._c.copy()

    def observe(self, u: FloatArray, obs: Obs, info: Mapping[str, Any]) -> None:
        """Measure the step just taken (u: the command sent) and update guard and theta."""
        ux, uy, uz = float(u[0]), float(u[1]), float(u[2])
        o = obs["observation"]
        q = (float(o[0]), float(o[1]), float(o[2]))
        p, self._p = self._p, q
        d1_prev, self._d1 = self._d1, _d1(info, self.params.cost)
        th, self._theta_sent = self._theta_sent, None
        # Module docstring, "Samples": finite, inside the box, excited; pressing: the plane.
        if not all(math.isfinite(v) for v in (ux, uy, uz, *q)):
            return
        lo, hi = self._lo, self._hi
        if not all(lo[i] <= p[i] <= hi[i] and lo[i] <= q[i] <= hi[i] for i in range(3)):
            return
        wz = 0.0 if (p[2] < self._z_press and uz < 0.0) else 1.0
        if math.sqrt(ux * ux + uy * uy + wz * uz * uz) < self.params.u_min:
            return
        dx, dy, dz = ((q[0] - p[0]) / STEP_SECONDS, (q[1] - p[1]) / STEP_SECONDS,
                      wz * (q[2] - p[2]) / STEP_SECONDS)
        mx, my, mz = self._m0_times(ux, uy, uz, wz)
        # Eq. (guard): the nominal model's error on the sent command, its running mean.
        e = ((dx - mx) ** 2 + (dy - my) ** 2 + (dz - mz) ** 2) / max(mx * mx + my * my
                                                                     + mz * mz, 1e-12)
        lam = self.params.ema
        self.ebar = lam * self.ebar + (1.0 - lam) * e
        self.samples += 1
        was_engaged = self.engaged
        self._guard()
        if not (was_engaged and th is not None):
            return  # ES runs only on steps the correction drove
        u_int = _uncorrect(th, ux, uy, uz)  # u~_t = C_t^{-1} u_t
        if u_int is None:
            return
        ix, iy, iz = self._m0_times(*u_int, wz)
        n2 = ix * ix + iy * iy + iz * iz
        if n2 <= 1e-12:
            return
        n = math.sqrt(n2)
        if self.params.cost == "prediction":
            # Eq. (J_pred): normalised by |d| |M0 u~|, |d| floored at a tenth of |M0 u~|.
            nd = max(math.sqrt(dx * dx + dy * dy + dz * dz), 0.1 * n)
            cost = ((dx - ix) ** 2 + (dy - iy) ** 2 + (dz - iz) ** 2) / (nd * n)
        else:
            if d1_prev is None or self._d1 is None:
                return
            cost = (self._d1 - d1_prev) / (STEP_SECONDS * n)  # eq. (J_prog)
        self.last_cost = cost
        # Eq. (es_theta): one bounded-ES step on the measured cost.
        self._set_theta(self._es.step(cost))
        self.updates += 1

    def _set_theta(self, theta: FloatArray) -> None:
        self._theta = theta
        self._theta_f = tuple(float(v) for v in theta)
        self._c = frame_correction(theta)

    def _m0_times(self, x: float, y: float, z: float, wz: float) -> tuple[float, float, float]:
        """w (M0 v): the nominal motion of the command v, z output weighted by wz."""
        m = self._m
        return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z,
                wz * (m[6] * x + m[7] * y + m[8] * z))

    def _guard(self) -> None:
        """Engage/release with hysteresis on ebar (eq. guard)."""
        pr = self.params
        if not self.engaged:
            self._above = self._above + 1 if self.ebar > pr.engage_error else 0
            if self._above >= pr.engage_steps:
                self.engaged, self._above, self._below = True, 0, 0
        else:
            self._below = self._below + 1 if self.ebar < pr.release_error else 0
            if self._below >= pr.release_steps:
                self.engaged, self._above, self._below = False, 0, 0


def _uncorrect(th: tuple[float, ...], x: float, y: float, z: float
               ) -> tuple[float, float, float] | None:
    """C(theta)^{-1} v = diag(s)^{-1} R_z(phi) G v (eq. C_theta inverted); None where a sign
    factor is (numerically) 0 and C is singular."""
    phi, l_xy, l_z = th[0], th[1], th[2]
    g, gz = math.exp(l_xy), math.exp(l_z)
    c, s = math.cos(phi), math.sin(phi)
    rx, ry = g * (c * x - s * y), g * (s * x + c * y)  # R_z(phi) G v
    if len(th) == 5:
        if abs(th[3]) < 1e-9 or abs(th[4]) < 1e-9:
            return None
        rx, ry = rx / th[3], ry / th[4]  # diag(s)^{-1}
    return (rx, ry, gz * z)


def _d1(info: Mapping[str, Any], cost: str) -> float | None:
    """info["d1"] when the progress cost needs it (a missing key names itself)."""
    if cost != "progress":
        return None
    if "d1" not in info:
        raise KeyError("FrameES with cost='progress' needs info['d1'] (gripper-block distance)")
    return float(info["d1"])


def _as_law(law: FrameES) -> AdaptationLaw:
    """Type check only: a FrameES is an adaptation law (mypy checks this assignment)."""
    return law


def _m0_key(task: str) -> Mapping[str, Any]:
    return {"m0": load_m0(task).tolist()}


# The paper's method in the adaptation role: composed controllers "<inner>+es-frame".
register_law(LawSpec(
    "es-frame", FrameESParams, lambda p, task: FrameES(p, m0=load_m0(task)), "ES frame",
    key_data=_m0_key, uses_es=True))
