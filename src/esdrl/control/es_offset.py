"""Bounded ES on a 3-D offset that starts at zero: the adaptive part of es-goal and es-residual.

Both variants keep the policy acting at every step and let bounded ES tune a 3-vector x_t
(the goal offset theta_t of :mod:`esdrl.control.es_goal`, the action residual delta_t of
:mod:`esdrl.control.es_residual`) on the measured cost J_t = d2_t (metres):

    x_{t_0} = 0,
    x_{t+1,i} = clip(x_{t,i} + dt sqrt(alpha omega_i) cos(omega_i s_t + k J_t), -b, b)
                                                                    (eq. uESopt, + k J: minimise)

with s_t = (t - t_0) dt the ES time and t_0 the start: ``"t0"`` (the first step) or ``"t_c"``
(the first step whose ``info`` carries the task's switch signal, the same t_c as ES-DRL's
eq. beta_switch: first contact for push, first grasp for pick-and-place). Before t_0 the
offset is 0, so the controller is exactly the policy.

The bound b (rho or Delta) is enforced **per axis by clipping**, inside the ES law: at every
step |x_i| <= b on each axis, so x lies in the max-norm ball of radius b (Euclidean norm at
most sqrt(3) b). Clipping per axis, not projection onto the Euclidean ball, keeps the three
channels independent, as the averaging analysis of bounded ES assumes. b = 0 or alpha = 0
freezes x at 0. This module holds no controller; it only owns the offset and its start.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from esdrl.control.base import FloatArray, Obs, PolicyFn, switch_signal
from esdrl.control.es_action import REF_DT, REF_OMEGAS, check_es_fields, params_from_dict
from esdrl.es import BoundedES

__all__ = ["STARTS", "OffsetController", "OffsetES", "OffsetESParams"]

Start = Literal["t0", "t_c"]
STARTS: tuple[Start, ...] = ("t0", "t_c")


@dataclass(frozen=True)
class OffsetESParams:
    """Parameters of bounded ES on a zero-started 3-D offset (validated at construction).

    Example:
        >>> p = OffsetESParams(alpha=1e-4, k=30.0, bound=0.05, start="t_c")
        >>> p.step_bound.round(6).tolist()
        [0.00359, 0.00421, 0.00475]
        >>> OffsetESParams(bound=-0.1)
        Traceback (most recent call last):
        ...
        ValueError: OffsetESParams.bound must be >= 0, got -0.1
    """

    alpha: float = 1e-4
    """Dither-amplitude parameter alpha (>= 0): axis i dithers with amplitude
    sqrt(alpha/omega_i) and moves at most dt*sqrt(alpha*omega_i) per step."""
    k: float = 30.0
    """ES gain k (> 0 minimises J = d2, in metres)."""
    dt: float = REF_DT
    """ES time per env step (default: 10 samples per period of the fastest dither)."""
    bound: float = 0.05
    """Per-axis bound b on the offset (rho of es-goal in metres, Delta of es-residual in
    action units), >= 0."""
    start: Start = "t0"
    """When ES starts: ``"t0"`` (first step) or ``"t_c"`` (the switch signal's first step)."""
    omegas: tuple[float, float, float] = field(default=REF_OMEGAS)
    """Dither frequencies omega_1..3, pairwise distinct."""
    dither: str = "cos"
    """Dither shape, one of :data:`esdrl.es.DITHERS`."""

    def __post_init__(self) -> None:
        om = check_es_fields("OffsetESParams", self, nonnegative=("alpha", "bound"))
        if self.start not in STARTS:
            raise ValueError(f"OffsetESParams.start must be one of {STARTS}, got {self.start!r}")
        object.__setattr__(self, "omegas", om)
        # BoundedES validates omegas and dt (naming the bad value); bound 1 is a stand-in
        # because BoundedES needs low < high and b = 0 is legal here.
        BoundedES(alpha=self.alpha, k=self.k, omegas=om, dt=self.dt, low=-1.0, high=1.0,
                  dither=self.dither)

    @property
    def step_bound(self) -> FloatArray:
        """Per-axis bound on one update, dt*sqrt(alpha*omega_i)."""
        bound: FloatArray = self.dt * np.sqrt(self.alpha * np.asarray(self.omegas))
        return bound

    @property
    def frozen(self) -> bool:
        """True when the offset can never leave 0 (alpha = 0 or bound = 0)."""
        return self.alpha == 0.0 or self.bound == 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["omegas"] = list(self.omegas)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> OffsetESParams:
        return params_from_dict(cls, d)


class OffsetES:
    """The offset x_t of one episode: 0 until t_0, then bounded ES on J = d2.

    Call :meth:`reset` at the episode's start and :meth:`update` once per step with that
    step's ``info``; it returns x_t for the action about to be taken.

    Example:
        >>> es = OffsetES(OffsetESParams(alpha=1e-3, k=10.0, bound=0.01), signal_key="contact")
        >>> es.reset()
        >>> xs = [es.update({"d2": 0.1, "contact": False}) for _ in range(200)]
        >>> bool(max(float(np.abs(x).max()) for x in xs) <= 0.01), es.t_start
        (True, 0)
    """

    def __init__(self, params: OffsetESParams, *, signal_key: str) -> None:
        self.params, self.signal_key = params, signal_key
        self._es: BoundedES | None = None
        if not params.frozen:
            b = params.bound
            self._es = BoundedES(alpha=params.alpha, k=params.k, omegas=params.omegas,
                                 dt=params.dt, low=-b, high=b, dither=params.dither)
        self._x = np.zeros(3)
        self._t = 0
        self.t_start: int | None = None

    @property
    def x(self) -> FloatArray:
        """The current offset (a copy)."""
        return self._x.copy()

    def reset(self) -> None:
        self._x = np.zeros(3)
        self._t = 0
        self.t_start = None

    def update(self, info: Mapping[str, Any]) -> FloatArray:
        """x_t from the step's info: 0 before t_0; at t_0 x = 0; then one ES step on d2."""
        t = self._t
        self._t += 1
        if self.t_start is None:
            if self.params.start == "t0" or bool(info[self.signal_key]):
                self.t_start = t
                if self._es is not None:
                    self._es.reset(np.zeros(3))  # x_{t_0} = 0, ES time s = 0
            return self._x.copy()
        if self._es is not None:
            # Eq. (uESopt) with J_t = d2_t: the cost measured after the last action.
            self._x = self._es.step(float(info["d2"]))
        return self._x.copy()


class OffsetController:
    """What es-goal and es-residual share: the policy acts at every step (beta_t = 1) and
    an :class:`OffsetES` tunes a bounded 3-D offset; a subclass says where the offset goes
    (its ``act``)."""

    name = "offset"

    def __init__(self, policy: PolicyFn, params: OffsetESParams, *, task: str) -> None:
        if not isinstance(params, OffsetESParams):
            raise TypeError(f"{self.name} needs OffsetESParams, got {type(params).__name__}")
        self.policy, self.params, self.task = policy, params, task
        self._es = OffsetES(params, signal_key=switch_signal(task))

    @property
    def beta(self) -> int:
        return 1  # the policy produces every action

    @property
    def t_start(self) -> int | None:
        return self._es.t_start

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        self._es.reset()
