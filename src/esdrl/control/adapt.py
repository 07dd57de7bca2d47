"""Actuation adaptation: estimate the map from command to gripper motion, correct the command.

Any controller's Cartesian command u_t = a_t[:3] moves the gripper by

    d_t = (p_{t+1} - p_t) / DT,   DT = 0.05 (the env's 5 cm per action unit),   d_t ~ M u_t

(eq. plant), p = ``obs["observation"][:3]`` the gripper position. On the nominal plant M = M0,
calibrated per task from nominal episodes (:func:`load_m0`, ``esdrl calibrate-m0``,
M0 ~ diag(0.63, 0.63, 0.5-0.6)). A rotated, reversed, reflected or weakened action frame is
another M. An :class:`AdaptationLaw` watches (u_t, d_t) and proposes a correction C_t; the
:class:`AdaptedController` sends the wrapped controller's action a_t as

    a_cmd[:3] = C_t a_t[:3] / max(1, |C_t a_t[:3]|_inf),   a_cmd[3] = a_t[3]       (eq. cmd)

scaled as a whole (clipping axis by axis would turn the direction), the gripper channel
passing through. While the law proposes nothing (C_t = None) a_cmd = a_t, bit for bit.

The identification law (:class:`ActuationID`, parameters :class:`IDParams`) runs two
recursive least-squares estimates of M with forgetting lambda and a prior of weight p0 at M0:

* similarity model, relative to M0: M_sim = S(w, h) M0 with S(w, h) = [[Re w, -Im w, 0],
  [Im w, Re w, 0], [0, 0, h]]: w = g e^{i phi} (a rotation about z and a gain in the table
  plane, as a complex number), h a gain in z. With v = M0 u (the nominal motion), in complex
  numbers v_xy = v_x + i v_y,

      N <- lambda N + d_xy conj(v_xy),  S <- lambda S + |v_xy|^2,
      w = (N + p0 gamma) / (S + p0 gamma),  gamma = ||M0||_F^2 / 3,
      N_z <- lambda N_z + d_z v_z,  S_z <- lambda S_z + v_z^2,
      h = (N_z + p0 gamma) / (S_z + p0 gamma)                                  (eq. sim)

  (gamma puts the prior's weight p0 in units of |u|^2, as in the full model below);
* full model: M_full = (B + p0 M0)(A + p0 I)^{-1},  A <- lambda A + u u^T,
  B <- lambda B + d u^T, row by row: the z row has its own A_z (eq. full).

A sample (u_t, d_t) counts only with excitation, |u_t| >= u_min, and inside the free
workspace: p_t and p_{t+1} inside the verified reach box (:data:`esdrl.envs.scenario_base.REACH`)
shrunk by ``reach_margin`` (at its limits the arm falls short of the command). A sample
pressing into the table (p_z <= TABLE_TOP_Z + ``table_clearance`` while u_z < 0, with
:data:`~esdrl.envs.scenario_base.TABLE_TOP_Z` the table top) updates the xy part only
(h, and the z row of the full model, skip it).

Choice, per step: each model's one-step prediction error on the sample, before it updates,
is averaged e <- lambda_e e + (1 - lambda_e) |d - M_hat u|; the full model is used while
e_full < ``full_ratio`` e_sim (it can represent a reflection, the similarity model cannot;
on a command in one direction it is rank-deficient and keeps M0's columns elsewhere).

Step change: once the estimate has learnt (``arm_after`` counted samples since it started),
``reset_after`` samples in a row that both models mispredict,
|d - M_hat u| > rel |M_hat u| + abs (``resid_rel``, ``resid_abs``) for M_hat = M_sim and
M_full, mean the plant changed: the statistics restart from those samples alone
(eq. reset). (One model alone mispredicting may just be the wrong model: the similarity
model cannot represent a reflection.)

Correction and guard: with E_t the forgetting sum of |u|^2 over counted samples and
Q = M_hat M0^{-1},

    C_t = M_hat^{-1} M0 = Q^{-1}                                                  (eq. corr)

engaged when E_t >= s_min, sigma_min(Q) >= sigma_min and ||Q - I||_2 > engage; once engaged
it stays engaged until ||Q - I||_2 < release (< engage), sigma_min(Q) < sigma_min or a
reset (hysteresis). Near M0 the law is silent: the wrapped controller's actions pass as
they are.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

from esdrl.control.base import Controller, FloatArray, Obs, as_action, check_int, check_number
from esdrl.control.es_action import ESParams
from esdrl.control.es_offset import OffsetESParams
from esdrl.control.es_rescue import RescueParams

if TYPE_CHECKING:
    from esdrl.envs.scenario_base import ReachBox

__all__ = [
    "DT",
    "LAWS",
    "M0_DIR",
    "M0_FORMAT",
    "MODELS",
    "ActuationID",
    "AdaptationLaw",
    "AdaptedController",
    "AdaptedParams",
    "IDParams",
    "LawSpec",
    "command",
    "law_spec",
    "load_m0",
    "m0_record",
    "read_m0",
    "register_law",
]

#: Seconds per step in d_t = (p_{t+1} - p_t) / DT (eq. plant): 0.05, the env's 5 cm of
#: mocap motion per action unit, so that M0 is of order 1.
DT = 0.05
#: Where the calibrated nominal maps live, one ``<task>.json`` per task (package data).
M0_DIR = Path(__file__).resolve().parent / "m0"
#: The version of the M0 file's layout; a file of another format is refused.
M0_FORMAT = 1
#: What ``esdrl calibrate-m0`` writes into every M0 file: a file without it is not esdrl's.
M0_WRITER = "esdrl calibrate-m0"
MODELS = ("hybrid", "similarity", "full")
Model = Literal["hybrid", "similarity", "full"]


@runtime_checkable
class AdaptationLaw(Protocol):
    """An online law that watches the command and the realised motion and corrects the
    command (module docstring)."""

    name: str

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        """Start an episode from its first observation and info."""

    def observe(self, u: FloatArray, obs: Obs, info: Mapping[str, Any]) -> None:
        """u: the Cartesian command (3,) actually sent at the last step (after any
        correction); obs/info: what the env returned after that step. The gripper
        position is ``obs["observation"][:3]``; d_t = (p_{t+1} - p_t) / 0.05."""

    def correction(self) -> FloatArray | None:
        """C_t, a 3x3 matrix: the wrapped controller's Cartesian action a[:3] is sent as
        C_t a[:3], then the whole 3-vector scaled by 1/max(1, |.|_inf) (never clipped per
        axis). None: not engaged: the wrapped controller's action passes bit for bit."""


def command(a: FloatArray, c: FloatArray | None) -> FloatArray:
    """Eq. (cmd): the action sent for the wrapped controller's ``a`` under correction ``c``
    (``a`` itself, the same object, when ``c`` is None).

    >>> command(np.array([0.5, 0.0, 0.2, 1.0]), np.array([[0, 4.0, 0], [-4.0, 0, 0], [0, 0, 1]]))
    array([ 0. , -1. ,  0.1,  1. ])
    """
    if c is None:
        return a
    out = np.array(a, dtype=np.float64)
    v = c @ out[:3]
    out[:3] = v / max(1.0, float(np.max(np.abs(v))))
    return out


class AdaptedController:
    """Any controller with an adaptation law on its Cartesian command (eq. cmd).

    Its ``beta`` is the wrapped controller's; the gripper channel a[3] passes through; when
    the law proposes no correction the wrapped controller's action is returned as it is.
    """

    def __init__(self, inner: Controller, law: AdaptationLaw) -> None:
        self.inner = inner
        self.law = law
        self.name = f"{inner.name}+{law.name}"
        self._sent: FloatArray | None = None
        #: Steps of this episode whose action the law corrected.
        self.engaged_steps = 0

    @property
    def beta(self) -> int:
        return self.inner.beta

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        self.inner.reset(obs, info)
        self.law.reset(obs, info)
        self._sent = None
        self.engaged_steps = 0

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        if self._sent is not None:
            self.law.observe(self._sent[:3], obs, info)
        a = self.inner.act(obs, info)
        c = self.law.correction()
        if c is not None:
            self.engaged_steps += 1
            a = as_action(command(a, c))
        self._sent = a
        return a


# -- parameters ------------------------------------------------------------------------------
@dataclass(frozen=True)
class IDParams:
    """The identification law's parameters (module docstring; validated at construction).

    Defaults: the prototype's (``../shared/FACTS.md``, "Adapting to the plant"), the
    sweep's starting point; the atlas runs the sweep's choice
    (:data:`esdrl.experiments.settings.ADAPT_SETTINGS`).

    >>> IDParams(release=0.5, engage=0.4)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: IDParams.release must be < engage (0.4), got 0.5
    """

    model: Model = "hybrid"
    """Which estimate corrects: both, chosen per step by prediction error, or one alone."""
    lam: float = 0.85
    """Forgetting factor lambda of both estimates (0 < lambda <= 1)."""
    p0: float = 0.5
    """Weight of the prior at M0 (in units of |u|^2)."""
    u_min: float = 0.25
    """Excitation: a sample counts only with |u| >= u_min (action units)."""
    reach_margin: float = 0.02
    """A sample counts only with the gripper this far (m) inside the reach box."""
    table_clearance: float = 0.03
    """Gripper z (m) above the table top under which a downward command presses into it."""
    s_min: float = 1.0
    """Excitation E (forgetting sum of |u|^2) needed to engage, and to arm the reset."""
    sigma_min: float = 0.05
    """Smallest singular value of Q = M_hat M0^-1 to engage (a well-conditioned estimate)."""
    engage: float = 0.4
    """Engage when ||Q - I||_2 exceeds this ..."""
    release: float = 0.25
    """... and release when it falls below this (hysteresis, < engage)."""
    full_ratio: float = 0.5
    """Use the full model while its prediction error is below this times the similarity's."""
    err_lam: float = 0.85
    """Forgetting of the averaged prediction errors."""
    resid_rel: float = 0.6
    resid_abs: float = 0.1
    """A sample is surprising when |d - M_hat u| > resid_rel |M_hat u| + resid_abs."""
    reset_after: int = 2
    """Surprising samples in a row that restart the estimates (a step change) ..."""
    arm_after: int = 5
    """... counted once this many samples have been learnt since the (re)start."""

    def __post_init__(self) -> None:
        o = "IDParams"
        if self.model not in MODELS:
            raise ValueError(f"IDParams.model must be one of {MODELS}, got {self.model!r}")
        check_number(o, "lam", self.lam, low=0.0, high=1.0, strict_low=True)
        check_number(o, "p0", self.p0, low=0.0, strict_low=True)
        check_number(o, "u_min", self.u_min, low=0.0)
        check_number(o, "reach_margin", self.reach_margin, low=0.0, high=0.1)
        check_number(o, "table_clearance", self.table_clearance, low=0.0, high=0.2)
        check_number(o, "s_min", self.s_min, low=0.0)
        check_number(o, "sigma_min", self.sigma_min, low=0.0, high=1.0, strict_low=True)
        check_number(o, "engage", self.engage, low=0.0, strict_low=True)
        check_number(o, "release", self.release, low=0.0)
        if self.release >= self.engage:
            raise ValueError(f"IDParams.release must be < engage ({self.engage:g}), got "
                             f"{self.release!r}")
        check_number(o, "full_ratio", self.full_ratio, low=0.0)
        check_number(o, "err_lam", self.err_lam, low=0.0, high=1.0, strict_high=True)
        check_number(o, "resid_rel", self.resid_rel, low=0.0)
        check_number(o, "resid_abs", self.resid_abs, low=0.0)
        for name in ("reset_after", "arm_after"):
            v = getattr(self, name)
            check_int(o, name, v, low=1)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> IDParams:
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"IDParams: unknown keys {sorted(unknown)}; known {sorted(known)}")
        return cls(**dict(d))


# -- the nominal map M0 ----------------------------------------------------------------------
def _check_matrix(what: str, m: Any) -> FloatArray:
    try:
        a = np.asarray(m, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a 3x3 matrix of numbers, got {m!r}") from None
    if a.shape != (3, 3) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be a finite 3x3 matrix, got {m!r}")
    if np.linalg.svd(a, compute_uv=False)[-1] < 1e-3:
        raise ValueError(f"{what} is singular (smallest singular value < 1e-3): {a.tolist()}")
    return a


def m0_record(task: str, m0: FloatArray, provenance: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON content of an M0 file (what ``esdrl calibrate-m0`` writes)."""
    return {"format": M0_FORMAT, "writer": M0_WRITER, "task": task,
            "m0": _check_matrix("m0", m0).tolist(), "provenance": dict(provenance)}


def read_m0(path: Path, task: str | None = None) -> FloatArray:
    """M0 from an M0 file, validated: parsed as JSON data (never executed), of this format,
    written by esdrl, of ``task`` (when given), a finite, non-singular 3x3 matrix."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"M0 file {path}: not readable JSON ({err})") from None
    if not isinstance(d, dict) or d.get("writer") != M0_WRITER:
        raise ValueError(f"M0 file {path}: not written by {M0_WRITER!r}")
    if d.get("format") != M0_FORMAT:
        raise ValueError(f"M0 file {path}: format {d.get('format')!r}, this esdrl reads "
                         f"{M0_FORMAT}")
    if task is not None and d.get("task") != task:
        raise ValueError(f"M0 file {path}: task {d.get('task')!r}, wanted {task!r}")
    if not isinstance(d.get("provenance"), dict):
        raise ValueError(f"M0 file {path}: no provenance")
    return _check_matrix(f"M0 file {path}: m0", d.get("m0"))


_M0_CACHE: dict[str, FloatArray] = {}


def load_m0(task: str) -> FloatArray:
    """The committed nominal map of ``task`` (``M0_DIR/<task>.json``), read once."""
    if task not in _M0_CACHE:
        path = M0_DIR / f"{task}.json"
        if not path.is_file():
            raise ValueError(f"no calibrated M0 for task {task!r} ({path}): run "
                             f"`esdrl calibrate-m0 --task {task}`")
        _M0_CACHE[task] = read_m0(path, task)
    return _M0_CACHE[task].copy()


# -- the identification law ------------------------------------------------------------------
# 3-vectors as tuples and 3x3 matrices as row-major 9-tuples of floats: the law runs every
# step, and for 3x3 algebra plain floats cost a fraction of NumPy's per-call overhead.
Vec = tuple[float, float, float]
Mat = tuple[float, ...]
_EYE: Mat = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _mv(m: Mat, v: Vec) -> Vec:
    return (m[0] * v[0] + m[1] * v[1] + m[2] * v[2],
            m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
            m[6] * v[0] + m[7] * v[1] + m[8] * v[2])


def _vm(v: Vec, m: Mat) -> Vec:
    """The row vector v times m."""
    return (v[0] * m[0] + v[1] * m[3] + v[2] * m[6],
            v[0] * m[1] + v[1] * m[4] + v[2] * m[7],
            v[0] * m[2] + v[1] * m[5] + v[2] * m[8])


def _mm(a: Mat, b: Mat) -> Mat:
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    return (a0 * b0 + a1 * b3 + a2 * b6, a0 * b1 + a1 * b4 + a2 * b7, a0 * b2 + a1 * b5 + a2 * b8,
            a3 * b0 + a4 * b3 + a5 * b6, a3 * b1 + a4 * b4 + a5 * b7, a3 * b2 + a4 * b5 + a5 * b8,
            a6 * b0 + a7 * b3 + a8 * b6, a6 * b1 + a7 * b4 + a8 * b7, a6 * b2 + a7 * b5 + a8 * b8)


def _gram_eig_range(m: Mat) -> tuple[float, float]:
    """(smallest, largest) eigenvalue of m^T m (the squared extreme singular values of m),
    by the closed form for a symmetric 3x3 matrix (trigonometric solution of its cubic)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = m
    s00 = a0 * a0 + a3 * a3 + a6 * a6
    s11 = a1 * a1 + a4 * a4 + a7 * a7
    s22 = a2 * a2 + a5 * a5 + a8 * a8
    s01 = a0 * a1 + a3 * a4 + a6 * a7
    s02 = a0 * a2 + a3 * a5 + a6 * a8
    s12 = a1 * a2 + a4 * a5 + a7 * a8
    off = s01 * s01 + s02 * s02 + s12 * s12
    if off == 0.0:
        return min(s00, s11, s22), max(s00, s11, s22)
    q = (s00 + s11 + s22) / 3.0
    d0, d1, d2 = s00 - q, s11 - q, s22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0)
    # det((S - qI) / p) / 2, clamped against rounding
    r = (d0 * (d1 * d2 - s12 * s12) - s01 * (s01 * d2 - s12 * s02)
         + s02 * (s01 * s12 - d1 * s02)) / (2.0 * p ** 3)
    phi = math.acos(max(-1.0, min(1.0, r))) / 3.0
    hi = q + 2.0 * p * math.cos(phi)
    lo = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return max(lo, 0.0), hi


def _inv(m: Mat) -> Mat:
    a, b, c, d, e, f, g, h, i = m
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    r = 1.0 / det
    return (A * r, (c * h - b * i) * r, (b * f - c * e) * r,
            B * r, (a * i - c * g) * r, (c * d - a * f) * r,
            C * r, (b * g - a * h) * r, (a * e - b * d) * r)


def _norm(v: Vec) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _sim_matrix(w: complex, h: float) -> Mat:
    return (w.real, -w.imag, 0.0, w.imag, w.real, 0.0, 0.0, 0.0, h)


class ActuationID:
    """Identification of M by recursive least squares (module docstring, eqs. sim, full,
    reset, corr), with its guard."""

    name = "id"

    def __init__(self, params: IDParams, m0: FloatArray, reach: ReachBox | None = None,
                 table_z: float | None = None) -> None:
        # The scene's geometry (imported here: esdrl.control does not load MuJoCo).
        from esdrl.envs.scenario_base import REACH, TABLE_TOP_Z

        reach = REACH if reach is None else reach
        table_z = TABLE_TOP_Z if table_z is None else table_z
        self.params = params
        self.m0 = _check_matrix("m0", m0)
        self._m0: Mat = tuple(float(x) for x in self.m0.reshape(-1))
        self._m0_inv: Mat = _inv(self._m0)
        self._gamma = float(np.sum(self.m0 ** 2)) / 3.0  # eq. sim
        m = params.reach_margin
        self._lo = tuple(float(v) + m for v in reach.lo)
        self._hi = tuple(float(v) - m for v in reach.hi)
        self._floor = float(table_z) + params.table_clearance
        self._recent: deque[tuple[Vec, Vec, bool]] = deque(maxlen=params.reset_after)
        self.resets = 0
        self._clear()
        self._p: Vec | None = None

    def _clear(self) -> None:
        self._n, self._s = 0j, 0.0            # eq. sim, xy: N, S
        self._nz, self._sz = 0.0, 0.0         # eq. sim, z
        self._a = [0.0] * 9                   # eq. full, xy rows: A
        self._az = [0.0] * 9                  # eq. full, z row: A_z
        self._b = [0.0] * 9                   # eq. full: B
        self._e = 0.0                         # excitation E
        self._learnt = 0                      # samples learnt since the (re)start
        self._err_sim = self._err_full = 0.0
        self._surprised = 0
        self._engaged = False
        self._m_sim: Mat = self._m0
        self._m_full: Mat = self._m0
        self._c: FloatArray | None = None

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        self._clear()
        self._recent.clear()
        self.resets = 0
        self._p = self._gripper(obs)

    @staticmethod
    def _gripper(obs: Obs) -> Vec:
        if "observation" not in obs:
            raise ValueError(f"obs has no 'observation' entry (it has {sorted(obs)}): the "
                             "adaptation law reads the gripper at obs['observation'][:3]")
        x = obs["observation"]
        return (float(x[0]), float(x[1]), float(x[2]))

    @property
    def m_hat(self) -> FloatArray:
        """The estimate in use (the chosen model's)."""
        return np.array(self._m_hat()).reshape(3, 3)

    def _m_hat(self) -> Mat:
        return self._m_full if self._uses_full() else self._m_sim

    @property
    def engaged(self) -> bool:
        return self._engaged

    def _uses_full(self) -> bool:
        p = self.params
        if p.model != "hybrid":
            return p.model == "full"
        return self._e > 0 and self._err_full < p.full_ratio * self._err_sim

    def observe(self, u: FloatArray, obs: Obs, info: Mapping[str, Any]) -> None:
        q = self._gripper(obs)
        p, self._p = self._p, q
        if p is None:
            raise RuntimeError("ActuationID.observe before reset")
        uu: Vec = (float(u[0]), float(u[1]), float(u[2]))
        counts, pressing = self._accepts(uu, p, q)
        if not counts:
            return
        d: Vec = ((q[0] - p[0]) / DT, (q[1] - p[1]) / DT, (q[2] - p[2]) / DT)  # eq. plant
        prm = self.params
        # step change (eq. reset): both estimates, before they learn the sample, mispredict
        # it (one alone may just be the wrong model: a reflection is no similarity)
        surprising = (self._surprising(self._m_sim, uu, d, pressing)
                      and self._surprising(self._m_full, uu, d, pressing))
        self._recent.append((uu, d, pressing))
        if surprising and self._learnt >= prm.arm_after:
            self._surprised += 1
        else:
            self._surprised = 0
        if self._surprised >= prm.reset_after:
            recent = list(self._recent)
            self._clear()
            self.resets += 1
            for ru, rd, rp in recent:
                self._learn(ru, rd, rp)
        else:
            self._learn(uu, d, pressing)
        self._guard()

    def _surprising(self, m: Mat, u: Vec, d: Vec, pressing: bool) -> bool:
        pred = _mv(m, u)
        rz = 0.0 if pressing else d[2] - pred[2]
        resid = math.sqrt((d[0] - pred[0]) ** 2 + (d[1] - pred[1]) ** 2 + rz * rz)
        prm = self.params
        return resid > prm.resid_rel * _norm(pred) + prm.resid_abs

    def accepts(self, u: FloatArray, p: FloatArray, q: FloatArray) -> tuple[bool, bool]:
        """(counts, pressing) of the sample of command ``u`` from gripper position ``p`` to
        ``q``: it counts with excitation (|u| >= u_min) inside the shrunk reach box in x and
        y and under its top in z (the table top is its floor: there a sample counts, its z
        part only when not pressing, u_z < 0 at z <= table top + table_clearance)."""
        return self._accepts(*((float(x[0]), float(x[1]), float(x[2])) for x in (u, p, q)))

    def _accepts(self, u: Vec, p: Vec, q: Vec) -> tuple[bool, bool]:
        lo, hi = self._lo, self._hi
        inside = (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and p[2] <= hi[2]
                  and lo[0] <= q[0] <= hi[0] and lo[1] <= q[1] <= hi[1] and q[2] <= hi[2])
        counts = inside and _norm(u) >= self.params.u_min
        return counts, u[2] < 0 and min(p[2], q[2]) <= self._floor

    def _learn(self, u: Vec, d: Vec, pressing: bool) -> None:
        prm = self.params
        lam, p0 = prm.lam, prm.p0
        # one-step prediction errors before the update (the choice of model)
        el = prm.err_lam
        for name, m in (("_err_sim", self._m_sim), ("_err_full", self._m_full)):
            pr = _mv(m, u)
            rz = 0.0 if pressing else d[2] - pr[2]
            e = math.sqrt((d[0] - pr[0]) ** 2 + (d[1] - pr[1]) ** 2 + rz * rz)
            setattr(self, name, el * getattr(self, name) + (1 - el) * e)
        # eq. sim
        v = _mv(self._m0, u)
        vxy = complex(v[0], v[1])
        self._n = lam * self._n + complex(d[0], d[1]) * vxy.conjugate()
        self._s = lam * self._s + v[0] * v[0] + v[1] * v[1]
        pg = p0 * self._gamma
        w = (self._n + pg) / (self._s + pg)
        if not pressing:
            self._nz = lam * self._nz + d[2] * v[2]
            self._sz = lam * self._sz + v[2] * v[2]
        h = (self._nz + pg) / (self._sz + pg)
        self._m_sim = _mm(_sim_matrix(w, h), self._m0)
        # eq. full, row by row: M rows = (B + p0 M0) rows (A + p0 I)^-1
        a, az, b, m0 = self._a, self._az, self._b, self._m0
        for i in range(3):
            for j in range(3):
                k = 3 * i + j
                a[k] = lam * a[k] + u[i] * u[j]
                if i < 2:
                    b[k] = lam * b[k] + d[i] * u[j]
        if not pressing:
            for k in range(9):
                az[k] = lam * az[k] + u[k // 3] * u[k % 3]
            for j in range(3):
                b[6 + j] = lam * b[6 + j] + d[2] * u[j]
        ai = _inv(tuple(a[k] + p0 * _EYE[k] for k in range(9)))
        azi = _inv(tuple(az[k] + p0 * _EYE[k] for k in range(9)))
        r0 = _vm((b[0] + p0 * m0[0], b[1] + p0 * m0[1], b[2] + p0 * m0[2]), ai)
        r1 = _vm((b[3] + p0 * m0[3], b[4] + p0 * m0[4], b[5] + p0 * m0[5]), ai)
        r2 = _vm((b[6] + p0 * m0[6], b[7] + p0 * m0[7], b[8] + p0 * m0[8]), azi)
        self._m_full = (*r0, *r1, *r2)
        self._e = lam * self._e + u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
        self._learnt += 1

    def _guard(self) -> None:
        """Engage/release with hysteresis (module docstring) and compute C = Q^-1."""
        prm = self.params
        if self._uses_full():
            q = _mm(self._m_full, self._m0_inv)
            smin = math.sqrt(_gram_eig_range(q)[0])
            dist = math.sqrt(_gram_eig_range(tuple(x - e for x, e in zip(q, _EYE, strict=True)))[1])
        else:  # Q = S(w, h): singular values |w|, |h|; ||Q - I||_2 = max(|w - 1|, |h - 1|)
            w = (self._n + prm.p0 * self._gamma) / (self._s + prm.p0 * self._gamma)
            h = (self._nz + prm.p0 * self._gamma) / (self._sz + prm.p0 * self._gamma)
            smin = min(abs(w), abs(h))
            dist = max(abs(w - 1), abs(h - 1))
        ok = self._e >= prm.s_min and smin >= prm.sigma_min
        if self._engaged:
            self._engaged = ok and dist >= prm.release
        else:
            self._engaged = ok and dist > prm.engage
        # eq. corr: C = M_hat^-1 M0
        self._c = (np.array(_mm(_inv(self._m_hat()), self._m0)).reshape(3, 3)
                   if self._engaged else None)

    def correction(self) -> FloatArray | None:
        return self._c


# -- laws by kind, and the parameters of a composed controller -------------------------------
@dataclass(frozen=True)
class LawSpec:
    """One adaptation law a controller can be composed with (``esdrl.control.compose``)."""

    kind: str
    """Short name: the composed controller is ``<inner>+<kind>``."""
    params_type: type[Any]
    """Its parameters: a frozen dataclass with ``to_dict``/``from_dict``."""
    build: Callable[[Any, str], AdaptationLaw]
    """(params, task) -> a fresh law."""
    label: str
    """Shown after the inner controller's label in reports (``RL-only + ID``)."""
    key_data: Callable[[str], Mapping[str, Any]] | None = None
    """task -> data the law reads besides its parameters (a calibration), which then enters
    every episode's key."""
    uses_es: bool = False
    """The law is bounded ES (a composed controller with it then counts as using ES)."""
    revision: int = 1
    """The version of what the law's code does with its parameters: bumped after a change
    that alters its episodes, it enters the key of every composed controller's episodes."""
    forks: bool = True
    """It is a deterministic function of what it has observed, so a composed controller
    whose inner one forks forks too (:attr:`esdrl.control.ControllerSpec.forks`)."""


_LAWS: dict[str, LawSpec] = {}
#: kind -> law, read-only (:func:`register_law` adds to it).
LAWS: Mapping[str, LawSpec] = MappingProxyType(_LAWS)


def register_law(spec: LawSpec, *, replace: bool = False) -> LawSpec:
    if not isinstance(spec.kind, str) or not spec.kind or "+" in spec.kind or "," in spec.kind:
        raise ValueError(f"law kind must be a non-empty string without '+' or ',', got "
                         f"{spec.kind!r}")
    if spec.kind in _LAWS and not replace:
        raise ValueError(f"adaptation law {spec.kind!r} is already registered")
    _LAWS[spec.kind] = spec
    return spec


def law_spec(kind: str) -> LawSpec:
    if kind not in _LAWS:
        raise ValueError(f"adaptation law must be one of {sorted(_LAWS)}, got {kind!r}")
    return _LAWS[kind]


#: The inner controllers' parameter types, by name (how :class:`AdaptedParams` reads them).
_INNER_TYPES: Mapping[str, type[ESParams] | type[OffsetESParams] | type[RescueParams]] = {
    t.__name__: t for t in (ESParams, OffsetESParams, RescueParams)}


@dataclass(frozen=True)
class AdaptedParams:
    """A composed controller's parameters: the inner controller's (None for one without,
    e.g. RL-only) and its adaptation law's, of kind ``law``."""

    inner: ESParams | OffsetESParams | RescueParams | None = None
    law: str = "id"
    law_params: Any = None
    """The law's parameters (None: its type's defaults)."""

    def __post_init__(self) -> None:
        spec = law_spec(self.law)
        if self.law_params is None:
            object.__setattr__(self, "law_params", spec.params_type())
        elif not isinstance(self.law_params, spec.params_type):
            raise ValueError(f"AdaptedParams.law_params must be {spec.params_type.__name__} "
                             f"for law {self.law!r}, got {self.law_params!r}")
        if self.inner is not None and not isinstance(self.inner, tuple(_INNER_TYPES.values())):
            raise ValueError(f"AdaptedParams.inner must be one of {sorted(_INNER_TYPES)} or "
                             f"None, got {self.inner!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"inner": None if self.inner is None else self.inner.to_dict(),
                "inner_type": None if self.inner is None else type(self.inner).__name__,
                "law": self.law, "law_params": self.law_params.to_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AdaptedParams:
        known = {"inner", "inner_type", "law", "law_params"}
        unknown = set(d) - known
        if unknown:
            raise ValueError(f"AdaptedParams: unknown keys {sorted(unknown)}; known "
                             f"{sorted(known)}")
        law = str(d.get("law", "id"))
        spec = law_spec(law)
        inner = None
        if d.get("inner") is not None:
            t = d.get("inner_type")
            if t not in _INNER_TYPES:
                raise ValueError(f"AdaptedParams.inner_type must be one of "
                                 f"{sorted(_INNER_TYPES)}, got {t!r}")
            inner = _INNER_TYPES[str(t)].from_dict(d["inner"])
        lp = d.get("law_params")
        return cls(inner=inner, law=law,
                   law_params=None if lp is None else spec.params_type.from_dict(lp))


def _m0_key(task: str) -> Mapping[str, Any]:
    return {"m0": load_m0(task).tolist()}


register_law(LawSpec(
    "id", IDParams, lambda p, task: ActuationID(p, load_m0(task)), "ID", key_data=_m0_key))
