"""The 3D tracking scenario (paper, Fig. PickAndPlace): pick and place onto a moving goal.

:func:`goal_pp` is eq. goalPP, :class:`Track3DConfig` holds and validates its parameters,
and :class:`FetchPickAndPlaceTrack3DEnv` is the environment (stock table, mu = 1),
registered in :mod:`esdrl.envs.scenarios`.

The paper's track is centred at x_c = 0.75 x_max = 1.1625 m with r = 0.15 m, so its near
side (x down to 1.0125 m) passes beyond the table's near edge (x = 1.05 m):
:meth:`Track3DConfig.steps_beyond_table` says at which steps (460 of 2000, 23%), and
``x_shift`` moves the whole track (and the block's start) in x, e.g. so that it stays over
the table (E3's ``inset`` cell, :mod:`esdrl.experiments.specs`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from esdrl.envs.fetch import FetchPickAndPlaceEnv
from esdrl.envs.scenario_base import (
    BLOCK_HALF_SIZE,
    REACH,
    TABLE_X,
    TABLE_Y,
    ScenarioMixin,
    _check_start,
    _floats,
    _fmt,
    _number,
    _period,
)

__all__ = ["FetchPickAndPlaceTrack3DEnv", "Track3DConfig", "goal_pp"]

def goal_pp(
    t: float, *, x_c: float, y_c: float, z0: float, r: float, a_z: float, t_xy: float,
    t_z: float,
) -> tuple[float, float, float]:
    """Eq. goalPP: a circle of radius r in xy (period T_xy) with a slow z sine (period T_z)::

        g_x = x_c + r sin(2 pi t / T_xy),  g_y = y_c + r cos(2 pi t / T_xy),
        g_z = z0 + A_z sin(2 pi t / T_z)

    >>> [round(v, 4) for v in goal_pp(1000, x_c=1.1625, y_c=0.825, z0=0.45, r=0.15,
    ...                               a_z=0.2, t_xy=500, t_z=4000)]
    [1.1625, 0.975, 0.65]
    """
    w_xy = 2.0 * math.pi * t / t_xy
    return (
        x_c + r * math.sin(w_xy),
        y_c + r * math.cos(w_xy),
        z0 + a_z * math.sin(2.0 * math.pi * t / t_z),
    )


@dataclass(frozen=True, kw_only=True)
class Track3DConfig:
    """Pick-and-place with the goal on eq. goalPP (see :func:`goal_pp`).

    Attributes:
        x_max, y_max: the paper's "maximum table bounds" (m), read as the table top's
            largest world coordinates, 1.55 and 1.10; x_c = 0.75 x_max + x_shift = 1.1625
            and y_c = 0.75 y_max = 0.825.
        x_shift: moves the track's centre (and the default block start with it) this far
            in x (m); 0 is the paper's geometry.
        z0: height the goal starts from (m); the paper's 0.45 (the block rests at 0.425).
        r: radius of the xy circle (m), 0.15. a_z: z amplitude (m), 0.20.
        t_xy, t_z: periods (steps, at least :data:`MIN_PERIOD_STEPS` = 4), 500 and 4000.
            Over the default horizon T_z / 2 = 2000 the goal rises from z0 to z0 + A_z
            (t = 1000) and comes back; after that the formula would take it below z0, into
            the table.
        block_start: nominal block centre (m). Default (x_c, y_c), the centre of the track:
            every point of the track is then r = 0.15 m away in xy, whenever the grasp is
            made (and the block is in the stock task's start range in y, 2.75 cm short of it
            in x).
        start_noise: half-width (m) of the seeded uniform offset added to x and y.

    Validated: the goal over t in [0, T_z / 2] (x_c +- r, y_c +- r, z0..z0 + A_z) lies in
    :data:`REACH`; it may leave the table's xy in the air (x down to 1.0125 by default).
    """

    x_max: float = TABLE_X[1]
    y_max: float = TABLE_Y[1]
    x_shift: float = 0.0
    z0: float = 0.45
    r: float = 0.15
    a_z: float = 0.20
    t_xy: float = 500.0
    t_z: float = 4000.0
    block_start: tuple[float, float] | None = None
    start_noise: float = 0.02

    def __post_init__(self) -> None:
        put = object.__setattr__
        for name in ("x_max", "y_max", "z0"):
            put(self, name, _number(name, getattr(self, name), positive=True))
        put(self, "x_shift", _number("x_shift", self.x_shift))
        put(self, "r", _number("r", self.r, nonneg=True))
        put(self, "a_z", _number("a_z", self.a_z, nonneg=True))
        put(self, "t_xy", _period("t_xy", self.t_xy))
        put(self, "t_z", _period("t_z", self.t_z))
        lo = (self.x_c - self.r, self.y_c - self.r, self.z0)
        hi = (self.x_c + self.r, self.y_c + self.r, self.z0 + self.a_z)
        params = (
            f"(x_max, y_max, z0, r, a_z)=({self.x_max:g}, {self.y_max:g}, {self.z0:g}, "
            f"{self.r:g}, {self.a_z:g})" + (f" with x_shift={self.x_shift:g}"
                                              if self.x_shift else "")
        )
        if not (REACH.contains(lo) and REACH.contains(hi)):
            raise ValueError(
                f"{params} put the goal path out of reach: over t in [0, T_z/2] it spans "
                f"{_fmt(lo)}..{_fmt(hi)}, the verified reach box is "
                f"{_fmt(REACH.lo)}..{_fmt(REACH.hi)}"
            )
        noise = _number("start_noise", self.start_noise, nonneg=True)
        put(self, "start_noise", noise)
        if self.block_start is None:
            put(self, "block_start", (self.x_c, self.y_c))
        else:
            put(self, "block_start", _floats("block_start", self.block_start, 2))
        _check_start(self.start_xy, noise, self.block_start)

    @property
    def x_c(self) -> float:
        return 0.75 * self.x_max + self.x_shift

    @property
    def y_c(self) -> float:
        return 0.75 * self.y_max

    @property
    def moving(self) -> bool:
        return True

    @property
    def start_xy(self) -> tuple[float, float]:
        assert self.block_start is not None  # set in __post_init__
        return self.block_start

    def goal_at(self, t: float, rest_z: float = 0.0) -> tuple[float, float, float]:
        """Eq. goalPP after step t (t = 0 at reset); ``rest_z`` is unused."""
        return goal_pp(
            t, x_c=self.x_c, y_c=self.y_c, z0=self.z0, r=self.r, a_z=self.a_z,
            t_xy=self.t_xy, t_z=self.t_z,
        )

    def steps_beyond_table(self, horizon: int, margin: float = 0.0) -> list[int]:
        """The steps t = 1..``horizon`` whose goal lies outside the table top in xy, or
        within ``margin`` (m) of an edge: where a block held at the goal is over the floor
        (``margin`` = :data:`BLOCK_HALF_SIZE`: where part of it is).

        >>> cfg = Track3DConfig()
        >>> len(cfg.steps_beyond_table(2000)), cfg.steps_beyond_table(500)[0]
        (460, 318)
        >>> Track3DConfig(x_shift=0.0625).steps_beyond_table(2000, margin=0.025)
        []
        """
        (x0, x1), (y0, y1) = TABLE_X, TABLE_Y
        out = []
        for t in range(1, horizon + 1):
            x, y, _ = self.goal_at(t)
            if not (x0 + margin <= x <= x1 - margin and y0 + margin <= y <= y1 - margin):
                out.append(t)
        return out

    def inset_shift(self) -> float:
        """The smallest shift in +x (m) that keeps a block centred anywhere on this track
        (half-size :data:`BLOCK_HALF_SIZE`) over the table top's near edge; 0 if it is."""
        return max(0.0, TABLE_X[0] + BLOCK_HALF_SIZE - (self.x_c - self.r))

    def describe(self) -> list[str]:
        return [
            "patches: none (stock table, mu=1)",
            f"goal: eq. goalPP, centre (x_c, y_c) = {_fmt((self.x_c, self.y_c))} "
            f"(0.75 x ({self.x_max:g}, {self.y_max:g})"
            + (f" + ({self.x_shift:g}, 0)" if self.x_shift else "")
            + f"), r={self.r:g} m, z0={self.z0:g} m, "
            f"A_z={self.a_z:g} m, T_xy={self.t_xy:g}, T_z={self.t_z:g} steps; "
            f"g(0) = {_fmt(self.goal_at(0))}, g(T_z/4) = {_fmt(self.goal_at(self.t_z / 4))}",
            f"block start: {_fmt(self.start_xy)} +- {self.start_noise:g} (uniform, x and y), "
            "on the table",
        ]


class FetchPickAndPlaceTrack3DEnv(ScenarioMixin, FetchPickAndPlaceEnv):
    """``esdrl/FetchPickAndPlace-v0`` with the goal on eq. goalPP (paper, Fig. PickAndPlace).

    Keyword arguments: the fields of :class:`Track3DConfig` (``x_max``, ``y_max``,
    ``x_shift``, ``z0``, ``r``, ``a_z``, ``t_xy``, ``t_z``, ``block_start``, ``start_noise``),
    the rest go to the
    base task. Stock table (mu = 1). Observation, action, reward and info as the base task,
    plus ``info["off_table"]`` and ``info["t"]``.
    """

    config_class = Track3DConfig
    scenario: Track3DConfig
