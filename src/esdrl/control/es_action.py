"""Bounded ES on the three Cartesian action channels (eq. es_update), in its two readings.

The paper writes eq. (es_update) as ``a_i = dt * sqrt(alpha * omega_i) * cos(omega_i t - k J_t)``
and warm-starts ES from the RL action at the handoff, ``a^ES_{t_c} = a^RL_{t_c}``
(eq. es_init). The equation can be read two ways, and both are implemented here:

``"increment"``
    The ES state *is* the action: ``a_{t+1} = clip(a_t + dt sqrt(alpha omega_i)
    cos(omega_i t + k d2_t), -1, 1)``, started at ``a_RL(t_c)``. This is the reading under
    which the warm start of eq. (es_init) carries information (the RL pushing velocity).
``"direct"``
    The right-hand side is the action itself, a velocity command, and the parameter that ES
    tunes is the end-effector position: the env moves the gripper by 0.05 m per unit of
    action, so ``a_t = dt sqrt(alpha omega_i) cos(omega_i t + k d2_t)`` is exactly the
    bounded-ES update of the commanded gripper position (in units of 0.05 m). Eq. (es_init)
    then only fixes the action executed at t_c.

Sign: the paper's ``- k J`` assumes J is a performance to maximise; here J = d2 is a cost,
so the minimising form ``+ k d2`` is used, as in :class:`esdrl.es.BoundedES` (k > 0
minimises). The law itself lives in :class:`~esdrl.es.BoundedES`; this module only decides
what its state means. It is not a controller (no gripper channel, no switching): see
:mod:`esdrl.control.esdrl` and :mod:`esdrl.control.es_only`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from esdrl.es import DITHERS, BoundedES

__all__ = ["READINGS", "REF_DT", "REF_OMEGAS", "ActionES", "ESParams", "HeldGripperES",
           "check_es_fields", "params_from_dict"]

FloatArray = NDArray[np.float64]
_P = TypeVar("_P")
Reading = Literal["increment", "direct"]
READINGS: tuple[Reading, ...] = ("increment", "direct")

#: Scheinker's linspace(1, 1.75, 3): distinct, non-resonant dither frequencies.
REF_OMEGAS: tuple[float, float, float] = (1.0, 1.375, 1.75)
#: The reference ES time step: 10 samples per period of the fastest dither.
REF_DT = 2.0 * math.pi / (10.0 * max(REF_OMEGAS))


def check_es_fields(owner: str, params: Any, *, nonnegative: tuple[str, ...] = ("alpha",)
                    ) -> tuple[float, float, float]:
    """The checks every bounded-ES parameter set shares (:class:`ESParams` and
    :class:`~esdrl.control.es_offset.OffsetESParams`), with errors naming ``owner.field``
    and the value: alpha, k, dt (and the ``nonnegative`` fields) finite numbers, those
    >= 0, k > 0, a known dither, three omegas. Returns the omegas as floats.

    >>> check_es_fields("P", ESParams())
    (1.0, 1.375, 1.75)
    """
    for name in ("alpha", "k", "dt", *(n for n in nonnegative if n != "alpha")):
        v = getattr(params, name)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{owner}.{name} must be a finite number, got {v!r}")
    for name in nonnegative:
        if getattr(params, name) < 0:
            raise ValueError(f"{owner}.{name} must be >= 0, got {getattr(params, name)!r}")
    if params.k <= 0:
        raise ValueError(f"{owner}.k must be > 0 (k > 0 minimises d2), got {params.k!r}")
    if params.dither not in DITHERS:
        raise ValueError(f"{owner}.dither must be one of {sorted(DITHERS)}, got {params.dither!r}")
    om = tuple(float(w) for w in params.omegas)
    if len(om) != 3:
        raise ValueError(f"{owner}.omegas needs 3 frequencies (channels 0-2), got {om!r}")
    return (om[0], om[1], om[2])


def params_from_dict(cls: type[_P], d: Mapping[str, Any]) -> _P:
    """``cls(**d)`` for a parameter dataclass, refusing unknown keys (listing the known
    ones) and reading ``omegas`` from a JSON list."""
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = set(d) - known
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown keys {sorted(unknown)}; known {sorted(known)}")
    kw = dict(d)
    if "omegas" in kw:
        om: Sequence[float] = kw["omegas"]
        kw["omegas"] = tuple(float(w) for w in om)
    return cls(**kw)


@dataclass(frozen=True)
class ESParams:
    """Parameters of bounded ES on the action channels 0-2 (validated at construction).

    Example:
        >>> p = ESParams(alpha=0.5, k=5.0, dt=0.359, reading="direct")
        >>> p.omegas
        (1.0, 1.375, 1.75)
        >>> ESParams(alpha=0.5, k=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: ESParams.k must be > 0 (k > 0 minimises d2), got -1.0
    """

    alpha: float = 0.01
    """Dither-amplitude parameter alpha (>= 0): channel i moves at most
    dt*sqrt(alpha*omega_i) per step."""
    k: float = 5.0
    """ES gain k (> 0, minimises J); J = d2 is in metres."""
    dt: float = REF_DT
    """ES time step: one env step advances ES time by dt (default: 10 samples per
    period of the fastest dither)."""
    omegas: tuple[float, float, float] = field(default=REF_OMEGAS)
    """Dither frequencies omega_1..3, pairwise distinct."""
    reading: Reading = "increment"
    """Which reading of eq. (es_update): ``"increment"`` or ``"direct"`` (module docstring)."""
    dither: str = "cos"
    """Dither shape, one of :data:`esdrl.es.DITHERS`."""

    def __post_init__(self) -> None:
        om = check_es_fields("ESParams", self)
        if self.reading not in READINGS:
            raise ValueError(f"ESParams.reading must be one of {READINGS}, got {self.reading!r}")
        object.__setattr__(self, "omegas", om)
        es = self.make_es()  # BoundedES validates omegas and dt (names the bad value)
        if self.reading == "direct" and float(es.step_bound.max()) > 1.0:
            # The action would be clipped and the gripper would no longer follow the ES state.
            raise ValueError(
                "ESParams: in the direct reading dt*sqrt(alpha*max(omegas)) must be <= 1 (the "
                f"largest action), got {float(es.step_bound.max()):.4g} for alpha={self.alpha!r}, "
                f"dt={self.dt!r}"
            )

    def make_es(self) -> BoundedES:
        """A fresh :class:`BoundedES` with these parameters, bounded as the reading needs."""
        bound = 1.0 if self.reading == "increment" else math.inf
        return BoundedES(
            alpha=self.alpha, k=self.k, omegas=self.omegas, dt=self.dt,
            low=-bound, high=bound, dither=self.dither,
        )

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["omegas"] = list(self.omegas)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ESParams:
        return params_from_dict(cls, d)


class ActionES:
    """Bounded ES producing the Cartesian part (channels 0-2) of the action.

    ``reset(a0)`` gives the action for the handoff step (eq. es_init: ``a0`` itself);
    each ``step(J)`` gives the next one. Every step changes the ES state by at most
    ``step_bound = dt * sqrt(alpha * omega_i)`` per channel.

    Example:
        >>> es = ActionES(ESParams(alpha=0.01, k=5.0, reading="increment"))
        >>> es.reset(np.array([0.5, -0.2, 0.0])).tolist()
        [0.5, -0.2, 0.0]
        >>> bool(np.all(np.abs(es.step(0.3) - [0.5, -0.2, 0.0]) <= es.step_bound + 1e-12))
        True
    """

    def __init__(self, params: ESParams) -> None:
        self.params = params
        self._es = params.make_es()
        self._a = np.zeros(3)

    @property
    def step_bound(self) -> FloatArray:
        return self._es.step_bound

    @property
    def state(self) -> FloatArray:
        """The ES parameter x: the action (increment) or the commanded position offset since
        t_c in units of 0.05 m (direct)."""
        return self._es.x

    def reset(self, a0: ArrayLike) -> FloatArray:
        """Warm start at the handoff: the returned action is ``clip(a0)`` (eq. es_init)."""
        a0_ = np.asarray(a0, dtype=np.float64)
        if a0_.size != 3 or not np.all(np.isfinite(a0_)):
            raise ValueError(f"a0 must be 3 finite numbers, got {a0!r}")
        a = np.clip(a0_.reshape(3), -1.0, 1.0)
        if self.params.reading == "increment":
            self._es.reset(a)  # x_{t_c} = a^RL_{t_c}
        else:
            self._es.reset(np.zeros(3))  # position offset from where the gripper is at t_c
        self._a = a
        return a.copy()

    def step(self, cost: float) -> FloatArray:
        """Next action from the cost J_t measured now (eq. es_update, ``+ k J``)."""
        if self.params.reading == "increment":
            self._a = self._es.step(cost)  # a_{t+1} = clip(a_t + dt sqrt(a w) cos(w t + k J))
        else:
            x_prev = self._es.x
            # a_{t+1} = dt sqrt(a w) cos(w t + k J): the ES update of the gripper position.
            self._a = np.clip(self._es.step(cost) - x_prev, -1.0, 1.0)
        return self._a.copy()


class HeldGripperES:
    """The four-channel action of a handoff to :class:`ActionES`: channels 0-2 from bounded
    ES, warm-started at the RL action (eq. es_init), and the gripper held at the RL gripper
    command of the handoff step, so a grasp made by RL is kept. The part ES-DRL and
    es-rescue share.

    Example:
        >>> es = HeldGripperES(ESParams(alpha=0.01, k=5.0, reading="increment"))
        >>> es.handoff(np.array([0.5, -0.2, 0.0, -1.0])).tolist()
        [0.5, -0.2, 0.0, -1.0]
        >>> float(es.step(0.3)[3])
        -1.0
    """

    def __init__(self, params: ESParams) -> None:
        self.es = ActionES(params)
        self.gripper = 0.0

    @property
    def step_bound(self) -> FloatArray:
        """Per-channel bound on one ES step (see :class:`ActionES`)."""
        return self.es.step_bound

    @property
    def state(self) -> FloatArray:
        """The ES parameter x (see :attr:`ActionES.state`)."""
        return self.es.state

    def handoff(self, a_rl: ArrayLike) -> FloatArray:
        """The action of the handoff step: a^ES_{t_c} = a^RL_{t_c} (eq. es_init), gripper
        held from here on."""
        a = np.asarray(a_rl, dtype=np.float64).reshape(-1)
        if a.size != 4:
            raise ValueError(f"a_rl must be a 4-channel action, got shape {a.shape}")
        self.gripper = float(a[3])
        return np.append(self.es.reset(a[:3]), self.gripper)

    def step(self, cost: float) -> FloatArray:
        """The next action from the cost J_t (eq. es_update), gripper held."""
        return np.append(self.es.step(cost), self.gripper)
