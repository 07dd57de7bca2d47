"""The paper's distribution-shift scenarios (Section "Results") as Gymnasium environments.

Each scenario is a registered env, usable by any policy or controller: the observation and
action spaces are exactly the stock ones, ``info`` keeps every key of the base task (d1, d2,
is_success, contact, grasp, contact_end, grasp_end, unstable) and adds ``off_table`` and
``t``.

============================================  =====================  ==================
id (:func:`make_scenario` name)               shift                  horizon (steps)
============================================  =====================  ==================
``esdrl/FetchPushFrictionPatches-v0``         3 friction patches,    400 (16 s)
(``push-friction-patches``)                   fixed far goal
``esdrl/FetchPushFrictionPatchesCircle-v0``   3 friction patches,    600 (3 periods)
(``push-friction-patches-circle``)            goal on a circle
``esdrl/FetchPickAndPlaceTrack3D-v0``         goal on eq. goalPP     2000 (= T_z / 2)
(``pick-and-place-track3d``)
============================================  =====================  ==================

Horizons are ``max_episode_steps`` at registration; ``gym.make(id, max_episode_steps=N)``
overrides them. One step is 0.04 s. Scenario parameters are keyword arguments of
``gym.make`` / :func:`make_scenario` (the fields of :class:`FrictionPatchesConfig` and
:class:`Track3DConfig`), validated once, at construction, with a ``ValueError`` that names
the parameter and the value.

Conventions (all lengths in metres, world frame, x away from the robot, z up):

* **Table** (stock ``push.xml``/``pick_and_place.xml``): top at z = 0.40, x 1.05-1.55,
  y 0.40-1.10. "x_max, y_max" of the paper are read as the table top's largest world
  coordinates, (1.55, 1.10).
* **Time.** ``t`` is the step index: t = 0 at reset, and after the k-th ``step`` the goal,
  ``desired_goal``, ``info["d2"]`` and the reward use t = k (``info["t"]`` = k).
* **Reach** (:data:`REACH`): the box x 1.00-1.50, y 0.40-1.10, z 0.40-0.75. Verified by
  scripted moves (proportional mocap commands, 100 steps) of the gripper to a grid over it
  (x step 0.02-0.1, y 0.05, z 0.45/0.55/0.65/0.75), at z = max(z, 0.45) (lower, the
  fingertips would meet the table): every point is reached to within 1 cm (0.9 cm worst,
  at the far top corners; under 0.5 cm for x <= 1.46); beyond x = 1.50 the arm falls
  short (1-2 cm at x = 1.55-1.65, up to 9 cm at 1.75). Every goal a scenario can produce,
  and every block start, must lie in it.
* **Friction patches** (:func:`add_friction_patches`): real box geoms in the table body,
  felt by the block only; a single patch at mu = 1 reproduces the stock task to 1e-9
  (``tests/test_scenarios.py``). Limitation: a block straddling a patch edge touches two
  boxes (8 contacts instead of 4), so it rests 0.05 mm higher and up to 0.07 degrees tilted
  there, and a slide across an edge differs by under 1 mm at mu = 0.8 (up to 3.5 mm at the
  cube's tipping threshold mu = 1) from the same slide on one patch.
* **Validated friction** (:data:`MU_RANGE`, 0.1 to 10; other values are a ``ValueError``
  naming the value and the range). MuJoCo's pyramidal friction cone (the Fetch models'
  global default) softens a contact's normal direction as mu grows: with stock contact
  settings a block at rest sank 2.1 mm at mu = 3, 15.9 mm at 5, 0.10 m at 8 and fell
  through the table at 10 (and mu = 1e-6 let the stock reset's deep settling launch it
  5.6 m up). The cone type, ``noslip`` and ``impratio`` are global options that would change
  the robot's own contacts (and the stock-equal observation), so the fix is per patch:
  above mu = 1 a patch's ``solimp`` impedance is raised (:func:`patch_solimp`: (1 - d) / d
  scaled by mu^-3, capped at MuJoCo's 0.9999); at mu <= 1 it is stock. Measured on a single
  patch (block placed at z = 0.425, 60-100 zero-action steps; slides from x = 1.12 at v0
  along +x, 40 steps; ``tests/test_scenarios.py`` checks rest heights at mu 0.1, 0.5, 3, 5,
  10 and slides at 0.1, 0.2, 0.5, 0.8)::

      mu     rest z (m)   vs mu = 1   slide (v0)          Coulomb v0^2/(2 mu g)   error
      0.1    0.424999     +0.11 mm    45.57 mm (0.3 m/s)   45.87 mm               -0.7 %
      0.2    0.424998     +0.11 mm    22.82 mm (0.3 m/s)   22.94 mm               -0.5 %
      0.5    0.424983     +0.09 mm    36.14 mm (0.6 m/s)   36.70 mm               -1.5 %
      0.8    0.424943     +0.05 mm    22.78 mm (0.6 m/s)   22.94 mm               -0.7 %
      1.0    0.424892      0          (tips: a cube slides only below mu = 1)
      1.5    0.424884     -0.01 mm
      3      0.424824     -0.07 mm
      5      0.424737     -0.16 mm
      8      0.424623     -0.27 mm
      10     0.424479     -0.41 mm
      (15    0.422506     -2.4 mm: beyond the range, the impedance cap is reached at 10)

  The reset's settled height (the goal's z) agrees with these to 1e-6, the heights do not
  depend on the block's mass (checked at x0.2 and x10), and a scripted push still moves the
  block (tumbling it, as a cube with mu > 1 must) at mu = 3 and 10. What the fix changes in
  the default scenarios: on the 1.2 and 1.5 bands the block now rests 0.01 and 0.3 mm higher
  than before (0.42466 m on 1.5 before); the goal height comes from the widest band (0.8,
  unchanged), so E1-E3's numbers are as they were.
* **Off the table.** ``info["off_table"]`` is true when the block centre is outside the
  table top in xy while not lifted (z < rest height + 1 cm), or is more than 3 cm below the
  table top, or floats: more than 3 cm (:data:`FLOAT_HEIGHT`) above its rest height while
  not falling (vertical velocity >= 0) and untouched by the gripper at every substep of the
  step (a block at rest tipped onto a corner is 1.8 cm up; higher, unheld and not falling
  means it was launched: a solver fault, as MuJoCo's soft contacts gave at mu = 1e-6 before
  :data:`MU_RANGE`). The episode then terminates. A block carried in the air beyond the
  table's edge (the track of pick-and-place passes 3.75 cm beyond x = 1.05) is not off the
  table, nor is one falling after a release.
* **Start.** The robot starts as in the stock task (gripper at about (1.35, 0.75)); the
  block starts at a documented point plus a seeded uniform offset of +-``start_noise`` in x
  and y, drawn from ``self.np_random`` (the same seed gives the same episode).

This module is not the place for shifts that apply to every task (block mass, actuation
gains): those are wrappers in :mod:`esdrl.envs.wrappers`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from esdrl.envs.fetch import FetchPickAndPlaceEnv, FetchPushEnv

__all__ = [
    "BLOCK_HALF_SIZE",
    "FLOAT_HEIGHT",
    "MIN_PERIOD_STEPS",
    "MU_RANGE",
    "PATCH_RGBA",
    "REACH",
    "SCENARIOS",
    "TABLE_TOP_Z",
    "TABLE_X",
    "TABLE_Y",
    "TRAINING_MU",
    "FetchPickAndPlaceTrack3DEnv",
    "FetchPushFrictionPatchesEnv",
    "FrictionPatchesConfig",
    "ReachBox",
    "Scenario",
    "Track3DConfig",
    "add_friction_patches",
    "circle_goal",
    "describe_scenario",
    "goal_pp",
    "make_scenario",
    "patch_solimp",
    "register_scenarios",
    "resolve_scenario",
    "scenario_config",
]

# -- geometry of the stock Fetch XML (table body table0 at (1.3, 0.75, 0.2), half (.25, .35, .2))
TABLE_X = (1.05, 1.55)
TABLE_Y = (0.40, 1.10)
TABLE_TOP_Z = 0.40
BLOCK_HALF_SIZE = 0.025
#: Friction of the stock table and block (the surface the policies were trained on).
TRAINING_MU = 1.0
#: The patch friction range over which the block's contact is validated (module docstring):
#: at rest within 1 mm of its mu = 1 height, slides as Coulomb's v0^2 / (2 mu g) within 5 %.
MU_RANGE = (0.1, 10.0)
#: MuJoCo clamps a constraint's impedance to at most this (``mjMAXIMP``).
_MAX_IMPEDANCE = 0.9999
#: Shortest goal period (steps) a scenario accepts: the goal is sampled once a step, and at
#: fewer than 4 samples a period it no longer goes round a circle (2 steps: it jumps back
#: and forth; under 2 it aliases onto a slower circle, T and T / (1 - T) look the same).
MIN_PERIOD_STEPS = 4.0
#: The stock reset's gripper position in xy (measured; push and pick-and-place differ).
GRIPPER_START_PUSH = (1.363, 0.749)
GRIPPER_START_PICK_AND_PLACE = (1.342, 0.749)
#: A push goal must lie this far inside every table edge (the block at the goal stays on it).
GOAL_EDGE_MARGIN = 0.05
_OFF_TABLE_DROP = 0.03
#: A block this far above its rest height (m), untouched and not falling, is off the table:
#: a cube tipped onto a corner rises 1.8 cm, so only a launch or a solver fault gets higher.
FLOAT_HEIGHT = 0.03
_LIFT_CLEARANCE = 0.01
#: Patch colours in renders and maps, by patch index (blue, amber, red, then repeating).
PATCH_RGBA = (
    (0.36, 0.62, 0.90, 1.0),
    (0.98, 0.72, 0.20, 1.0),
    (0.84, 0.24, 0.22, 1.0),
    (0.45, 0.75, 0.40, 1.0),
    (0.60, 0.45, 0.80, 1.0),
)


@dataclass(frozen=True)
class ReachBox:
    """An axis-aligned box of gripper positions the arm is known to reach (metres)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def contains(self, point: Iterable[float], tol: float = 1e-9) -> bool:
        p = tuple(point)
        return all(lo - tol <= v <= hi + tol for v, lo, hi in zip(p, self.lo, self.hi, strict=True))


#: The verified reach region (see the module docstring for how it was measured).
REACH = ReachBox(lo=(1.00, 0.40, 0.40), hi=(1.50, 1.10, 0.75))


# -- validation helpers ---------------------------------------------------------------------
def _floats(name: str, value: Any, n: int | None = None) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a sequence of numbers, got {value!r}") from err
    if n is not None and len(vals) != n:
        raise ValueError(f"{name} must have {n} values, got {len(vals)}: {value!r}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return vals


def _number(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be a number, got {value!r}") from err
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    if nonneg and v < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return v


def _period(name: str, value: Any) -> float:
    v = _number(name, value, positive=True)
    if v < MIN_PERIOD_STEPS:
        raise ValueError(
            f"{name} must be >= {MIN_PERIOD_STEPS:g} steps (the goal is sampled once a step; "
            f"a shorter period no longer traces its circle), got {value!r}"
        )
    return v


def _check_reach(name: str, value: Any, lo: Sequence[float], hi: Sequence[float]) -> None:
    """Raises unless the box [lo, hi] (some goal or start set) lies in :data:`REACH`."""
    if not (REACH.contains(lo) and REACH.contains(hi)):
        raise ValueError(
            f"{name}={value!r} puts goal or start points out of reach: they span "
            f"{_fmt(lo)}..{_fmt(hi)}, the verified reach box is {_fmt(REACH.lo)}..{_fmt(REACH.hi)}"
        )


def _check_start(start: tuple[float, float], noise: float, value: Any) -> None:
    """The block's whole footprint, for any start offset, must be on the table top."""
    h = noise + BLOCK_HALF_SIZE
    (x, y), eps = start, 1e-9
    if not (
        TABLE_X[0] - eps <= x - h and x + h <= TABLE_X[1] + eps
        and TABLE_Y[0] - eps <= y - h and y + h <= TABLE_Y[1] + eps
    ):
        raise ValueError(
            f"block_start={value!r} with start_noise={noise!r} puts the block (half-size "
            f"{BLOCK_HALF_SIZE}) off the table top x {TABLE_X}, y {TABLE_Y}"
        )
    _check_reach("block_start", value, (x - noise, y - noise, 0.45), (x + noise, y + noise, 0.45))


def _fmt(p: Iterable[float]) -> str:
    return "(" + ", ".join(f"{v:.5g}" for v in p) + ")"


# -- goal paths -----------------------------------------------------------------------------
def circle_goal(
    t: float, center: Sequence[float], radius: float, period: float
) -> tuple[float, float]:
    """The push scenario's moving goal in xy, with eq. goalPP's phase convention::

        g_x = c_x + r sin(2 pi t / T),   g_y = c_y + r cos(2 pi t / T)

    >>> [round(v, 6) for v in circle_goal(50, (1.45, 1.0), 0.05, 200)]
    [1.5, 1.0]
    """
    w = 2.0 * math.pi * t / period
    return center[0] + radius * math.sin(w), center[1] + radius * math.cos(w)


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


# -- scenario configurations (pure data, validated once) ------------------------------------
@dataclass(frozen=True, kw_only=True)
class FrictionPatchesConfig:
    """Push over friction bands across x; a fixed goal on the far band or a circling one.

    Attributes:
        mu: friction coefficient (sliding, dimensionless) of each band, nearest the robot
            first, each in :data:`MU_RANGE` (0.1-10); training used 1.0 everywhere. The
            paper's 0.8, 1.2, 1.5 by default.
        edges: x of the band boundaries (m), ``len(mu) + 1`` increasing values inside the
            table's x range 1.05-1.55; table outside [edges[0], edges[-1]] keeps the stock
            surface (mu = 1). Default (1.05, 1.25, 1.40, 1.55): bands 0.20, 0.15, 0.15 m deep.
        goal: ``"fixed"`` (``goal_xy``) or ``"circle"`` (``circle_*``).
        goal_xy: the fixed goal (m), at the block's rest height. Default (1.47, 0.75): on the
            far (1.5) band, 8 cm from the far edge, in line with the start along +x.
        circle_center, circle_radius, circle_period: the circling goal, eq. ``circle_goal``,
            at the block's rest height; centre (m), radius (m), period (steps, at least
            :data:`MIN_PERIOD_STEPS` = 4). Default
            (1.45, 1.00), 0.05 m, 200 steps: near the far corner (1.55, 1.10) with every point
            0.05 m or more inside both edges, on the far band and in reach.
        block_start: nominal block centre (m). Default: 5 mm + start_noise + half the block
            before the first inner edge (x = 1.20 by default, so the block's whole footprint
            is on the first band for any offset), at the goal's (or circle centre's) y.
        start_noise: half-width (m) of the seeded uniform offset added to x and y.
    """

    mu: tuple[float, ...] = (0.8, 1.2, 1.5)
    edges: tuple[float, ...] = (1.05, 1.25, 1.40, 1.55)
    goal: str = "fixed"
    goal_xy: tuple[float, float] = (1.47, 0.75)
    circle_center: tuple[float, float] = (1.45, 1.00)
    circle_radius: float = 0.05
    circle_period: float = 200.0
    block_start: tuple[float, float] | None = None
    start_noise: float = 0.02

    def __post_init__(self) -> None:
        put = object.__setattr__
        mu = _floats("mu", self.mu)
        if not mu:
            raise ValueError(f"mu must have at least one value, got {self.mu!r}")
        lo_mu, hi_mu = MU_RANGE
        for i, m in enumerate(mu):
            if not lo_mu <= m <= hi_mu:
                raise ValueError(
                    f"mu[{i}]={m!r} (mu={self.mu!r}) is outside the validated friction range "
                    f"[{lo_mu:g}, {hi_mu:g}] (the block's resting and sliding contact is "
                    "checked there, see esdrl.envs.scenarios)"
                )
        put(self, "mu", mu)
        edges = _floats("edges", self.edges, len(mu) + 1)
        if any(b <= a for a, b in itertools.pairwise(edges)):
            raise ValueError(f"edges must be strictly increasing, got {self.edges!r}")
        if edges[0] < TABLE_X[0] - 1e-9 or edges[-1] > TABLE_X[1] + 1e-9:
            raise ValueError(f"edges={self.edges!r} reach outside the table's x range {TABLE_X}")
        put(self, "edges", edges)
        if self.goal not in ("fixed", "circle"):
            raise ValueError(f"goal must be 'fixed' or 'circle', got {self.goal!r}")
        gx, gy = _floats("goal_xy", self.goal_xy, 2)
        put(self, "goal_xy", (gx, gy))
        _check_on_table("goal_xy", self.goal_xy, (gx, gy), (gx, gy))
        _check_reach("goal_xy", self.goal_xy, (gx, gy, TABLE_TOP_Z), (gx, gy, TABLE_TOP_Z))
        cx, cy = _floats("circle_center", self.circle_center, 2)
        put(self, "circle_center", (cx, cy))
        r = _number("circle_radius", self.circle_radius, nonneg=True)
        put(self, "circle_radius", r)
        put(self, "circle_period", _period("circle_period", self.circle_period))
        lo, hi = (cx - r, cy - r), (cx + r, cy + r)
        what = f"circle_center={self.circle_center!r}, circle_radius"
        _check_on_table(what, r, lo, hi)
        _check_reach(what, r, (*lo, TABLE_TOP_Z), (*hi, TABLE_TOP_Z))
        noise = _number("start_noise", self.start_noise, nonneg=True)
        put(self, "start_noise", noise)
        if self.block_start is None:
            x0 = edges[1] - BLOCK_HALF_SIZE - noise - 0.005
            if x0 - noise - BLOCK_HALF_SIZE < edges[0] - 1e-9:
                raise ValueError(
                    f"edges={edges!r}: the first band ({edges[1] - edges[0]:.3f} m) is too "
                    f"narrow for the default block start with start_noise={noise}; pass "
                    "block_start=(x, y)"
                )
            y0 = gy if self.goal == "fixed" else cy
            put(self, "block_start", (x0, y0))
        else:
            put(self, "block_start", _floats("block_start", self.block_start, 2))
        _check_start(self.start_xy, noise, self.block_start)

    @property
    def moving(self) -> bool:
        return self.goal == "circle"

    @property
    def start_xy(self) -> tuple[float, float]:
        assert self.block_start is not None  # set in __post_init__
        return self.block_start

    def goal_at(self, t: float, rest_z: float) -> tuple[float, float, float]:
        """The goal after step t (t = 0 at reset); z is the block's rest height."""
        if self.goal == "fixed":
            return (*self.goal_xy, rest_z)
        gx, gy = circle_goal(t, self.circle_center, self.circle_radius, self.circle_period)
        return gx, gy, rest_z

    def patch_at(self, x: float) -> float:
        """Friction under a block centre at x (the stock 1.0 outside the bands)."""
        for lo, hi, m in zip(self.edges, self.edges[1:], self.mu, strict=False):
            if lo <= x < hi:
                return m
        return self.mu[-1] if x == self.edges[-1] else TRAINING_MU

    def describe(self) -> list[str]:
        bands = ", ".join(
            f"x {lo:.3f}-{hi:.3f}: mu={m:g}"
            for lo, hi, m in zip(self.edges, self.edges[1:], self.mu, strict=False)
        )
        if self.goal == "fixed":
            goal = f"fixed at xy {_fmt(self.goal_xy)}, z = block rest height (~0.425)"
        else:
            goal = (
                f"circle, centre {_fmt(self.circle_center)}, radius {self.circle_radius:g} m, "
                f"period {self.circle_period:g} steps, z = block rest height (~0.425); "
                f"g(0) = {_fmt(self.goal_at(0, 0.425))}"
            )
        return [
            f"patches (edges {_fmt(self.edges)}): {bands}",
            f"goal: {goal}",
            f"block start: {_fmt(self.start_xy)} +- {self.start_noise:g} (uniform, x and y), "
            f"on mu={self.patch_at(self.start_xy[0]):g}",
        ]


def _check_on_table(name: str, value: Any, lo: Sequence[float], hi: Sequence[float]) -> None:
    m, eps = GOAL_EDGE_MARGIN, 1e-9
    if not (
        TABLE_X[0] + m - eps <= lo[0] and hi[0] <= TABLE_X[1] - m + eps
        and TABLE_Y[0] + m - eps <= lo[1] and hi[1] <= TABLE_Y[1] - m + eps
    ):
        raise ValueError(
            f"{name}={value!r} puts goal points (xy {_fmt(lo)}..{_fmt(hi)}) less than "
            f"{m} m inside the table top x {TABLE_X}, y {TABLE_Y}"
        )


@dataclass(frozen=True, kw_only=True)
class Track3DConfig:
    """Pick-and-place with the goal on eq. goalPP (see :func:`goal_pp`).

    Attributes:
        x_max, y_max: the paper's "maximum table bounds" (m), read as the table top's
            largest world coordinates, 1.55 and 1.10; x_c = 0.75 x_max = 1.1625 and
            y_c = 0.75 y_max = 0.825.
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
        put(self, "r", _number("r", self.r, nonneg=True))
        put(self, "a_z", _number("a_z", self.a_z, nonneg=True))
        put(self, "t_xy", _period("t_xy", self.t_xy))
        put(self, "t_z", _period("t_z", self.t_z))
        lo = (self.x_c - self.r, self.y_c - self.r, self.z0)
        hi = (self.x_c + self.r, self.y_c + self.r, self.z0 + self.a_z)
        params = (
            f"(x_max, y_max, z0, r, a_z)=({self.x_max:g}, {self.y_max:g}, {self.z0:g}, "
            f"{self.r:g}, {self.a_z:g})"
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
        return 0.75 * self.x_max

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

    def describe(self) -> list[str]:
        return [
            "patches: none (stock table, mu=1)",
            f"goal: eq. goalPP, centre (x_c, y_c) = {_fmt((self.x_c, self.y_c))} "
            f"(0.75 x ({self.x_max:g}, {self.y_max:g})), r={self.r:g} m, z0={self.z0:g} m, "
            f"A_z={self.a_z:g} m, T_xy={self.t_xy:g}, T_z={self.t_z:g} steps; "
            f"g(0) = {_fmt(self.goal_at(0))}, g(T_z/4) = {_fmt(self.goal_at(self.t_z / 4))}",
            f"block start: {_fmt(self.start_xy)} +- {self.start_noise:g} (uniform, x and y), "
            "on the table",
        ]


ScenarioConfig = FrictionPatchesConfig | Track3DConfig


def _split_kwargs(
    config: type[ScenarioConfig], kwargs: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    names = {f.name for f in fields(config)}
    ours = {k: v for k, v in kwargs.items() if k in names}
    return ours, {k: v for k, v in kwargs.items() if k not in names}


# -- the friction-patch builder (MjSpec edit, beside the task) ------------------------------
def patch_solimp(mu: float, solimp: Sequence[float]) -> list[float]:
    """The patch's ``solimp`` for friction ``mu``: stiffer than ``solimp`` above mu = 1.

    MuJoCo's pyramidal friction cone (the Fetch models' default, global) regularises each
    pyramid edge with R_py ~ 2 mu^2 R_n, so the contact's normal direction grows softer with
    mu and a block on a mu = 5 patch sinks 15.9 mm, on mu = 10 it falls through the table.
    Raising the impedance d (``solimp`` dmin and dmax) shrinks R_n ~ (1 - d) / d; scaling
    (1 - d) / d by mu^-3 (measured: mu^-2 alone leaves the block 2.4 mm low at mu = 5),
    capped at MuJoCo's ``mjMAXIMP`` = 0.9999, keeps the resting block within 0.42 mm of its
    mu = 1 height over :data:`MU_RANGE`. At mu <= 1 ``solimp`` is returned unchanged, so the
    stock surface (mu = 1) is exactly stock. The width, midpoint and power are kept.

    >>> patch_solimp(1.0, [0.9, 0.95, 0.001, 0.5, 2.0])
    [0.9, 0.95, 0.001, 0.5, 2.0]
    >>> [round(v, 5) for v in patch_solimp(2.0, [0.9, 0.95, 0.001, 0.5, 2.0])[:2]]
    [0.9863, 0.99346]
    """
    out = [float(v) for v in solimp]
    if mu > 1.0:
        for i in (0, 1):
            ratio = (1.0 - out[i]) / out[i] / mu**3
            out[i] = min(1.0 / (1.0 + ratio), _MAX_IMPEDANCE)
    return out


def add_friction_patches(
    spec: mujoco.MjSpec,
    mu: Sequence[float],
    edges: Sequence[float],
    *,
    table: str = "table0",
    block: str = "object0",
) -> list[str]:
    """Gives the table one box per x band, each with its own friction against the block.

    The bands are real geoms (``{table}:patch0..``, coloured :data:`PATCH_RGBA`) of the
    table body, each spanning the table's full height and y range, so the top stays at
    z = 0.40 and the block rests as before. Each has ``friction=[mu, 0.005, 0.0001]`` and
    ``priority=1`` (the block's is 0): MuJoCo then takes the contact's friction from the
    patch instead of the element-wise max of the two geoms, so a 0.8 patch really gives
    0.8. Above mu = 1 the patch's ``solimp`` is stiffened (:func:`patch_solimp`) so that the
    block rests at the same height on every patch. Table outside [edges[0], edges[-1]] gets
    stock-friction boxes (``{table}:stock0..``, the table's material).

    Only the block feels the patches: they sit on a collision bit of their own that only the
    block also gets. The stock box stays, as the table for everything else, in a static body
    ``{table}:robot_side`` at the same pose, in geom group 3 (hidden in renders), and its
    contacts with the block are excluded (body ``<exclude>``). So the robot's contacts with
    the table are exactly stock (patches shared with the fingers would change their condim,
    friction and solref, and fingers resting across a patch edge double the contact count),
    and with ``mu`` all 1 the block's contacts are the stock ones, in the stock geom order.
    Returns the band geom names, in x order.
    """
    body = spec.body(table)
    (box,) = list(body.geoms)  # stock: one unnamed box
    hx, hy, hz = (float(v) for v in box.size)
    bx = float(body.pos[0] + box.pos[0])
    lo_x, hi_x = bx - hx, bx + hx
    bands: list[tuple[float, float, float | None]] = []
    if edges[0] > lo_x + 1e-9:
        bands.append((lo_x, edges[0], None))
    bands += [(a, b, m) for a, b, m in zip(edges, edges[1:], mu, strict=False)]
    if edges[-1] < hi_x - 1e-9:
        bands.append((edges[-1], hi_x, None))
    # A collision bit no geom uses yet: patches collide with the block and nothing else.
    used = 0
    for g in spec.geoms:
        used |= int(g.contype) | int(g.conaffinity)
    bit = 1
    while bit & used:
        bit <<= 1
    block_geom = spec.geom(block)
    block_geom.contype = int(block_geom.contype) | bit
    block_geom.conaffinity = int(block_geom.conaffinity) | bit
    # The stock box moves to its own body (added last), hidden, the robot's table.
    robot_side = spec.worldbody.add_body(name=f"{table}:robot_side", pos=list(body.pos),
                                         quat=list(body.quat))
    robot_side.add_geom(
        name=f"{table}:robot_side", type=box.type, size=list(box.size), pos=list(box.pos),
        quat=list(box.quat), mass=box.mass, material=box.material, friction=list(box.friction),
        group=3,
    )
    spec.add_exclude(bodyname1=block_geom.parent.name, bodyname2=robot_side.name)
    base_friction, material = list(box.friction), box.material
    (_, box_y, box_z), body_x = (float(v) for v in box.pos), float(body.pos[0])
    spec.delete(box)
    names = []
    n_stock = n_patch = 0
    for a, b, m in bands:
        g = body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[(b - a) / 2.0, hy, hz],
            pos=[(a + b) / 2.0 - body_x, box_y, box_z],
            contype=bit, conaffinity=bit, priority=1,
        )
        if m is None:
            g.name, g.material, g.friction = f"{table}:stock{n_stock}", material, base_friction
            n_stock += 1
        else:
            g.name, g.friction = f"{table}:patch{n_patch}", [m, *base_friction[1:]]
            g.solimp = patch_solimp(m, list(g.solimp))
            g.rgba = list(PATCH_RGBA[n_patch % len(PATCH_RGBA)])
            n_patch += 1
        names.append(g.name)
    return names


# -- environments ---------------------------------------------------------------------------
class _Scenario(Protocol):
    @property
    def moving(self) -> bool: ...
    @property
    def start_xy(self) -> tuple[float, float]: ...
    @property
    def start_noise(self) -> float: ...
    def goal_at(self, t: float, rest_z: float) -> tuple[float, float, float]: ...


class ScenarioMixin:
    """Step index t, a goal path, a seeded block start and off-table termination.

    Mixed in before an esdrl Fetch task; the subclass sets ``self.scenario`` before the
    base constructor runs and calls :meth:`_init_scenario` after it.
    """

    scenario: _Scenario
    model: mujoco.MjModel
    data: mujoco.MjData
    goal: NDArray[np.float64]
    height_offset: float
    np_random: np.random.Generator

    def _init_scenario(self) -> None:
        m = self.model
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object0:joint")
        self._block_qpos = int(m.jnt_qposadr[joint])
        self._block_dof = int(m.jnt_dofadr[joint])
        self._rest_z = float(self.height_offset)
        self._moving = self.scenario.moving
        self._t = 0

    @property
    def t(self) -> int:
        """Steps taken since reset (the goal path's time index)."""
        return self._t

    def _reset_sim(self) -> bool:
        ok = bool(super()._reset_sim())  # type: ignore[misc]  # stock robot reset
        n = self.scenario.start_noise
        x0, y0 = self.scenario.start_xy
        dx, dy = self.np_random.uniform(-n, n, size=2)
        a = self._block_qpos
        self.data.qpos[a : a + 2] = (x0 + dx, y0 + dy)
        mujoco.mj_forward(self.model, self.data)
        self._t = 0
        return ok

    def _sample_goal(self) -> NDArray[np.float64]:
        return np.array(self.scenario.goal_at(0, self._rest_z))

    def off_table(
        self, block_pos: NDArray[np.float64], vz: float = 0.0, touched: bool = True
    ) -> bool:
        """Whether a block centre at ``block_pos`` has left the table (module docstring).

        ``vz`` is the block's vertical velocity (m/s) and ``touched`` whether the gripper
        touched it during the step: a block more than :data:`FLOAT_HEIGHT` above its rest
        height that nothing touched and that is not falling has left the table too.
        """
        x, y, z = block_pos.tolist()
        over = TABLE_X[0] <= x <= TABLE_X[1] and TABLE_Y[0] <= y <= TABLE_Y[1]
        lifted = z >= self._rest_z + _LIFT_CLEARANCE
        floating = not touched and vz >= 0.0 and z > self._rest_z + FLOAT_HEIGHT
        return (not over and not lifted) or z < TABLE_TOP_Z - _OFF_TABLE_DROP or floating

    def step(
        self, action: Any
    ) -> tuple[dict[str, NDArray[np.float64]], float, bool, bool, dict[str, Any]]:
        self._t += 1
        if self._moving:
            self.goal = np.array(self.scenario.goal_at(self._t, self._rest_z))
        obs, reward, terminated, truncated, info = super().step(action)  # type: ignore[misc]
        vz = float(self.data.qvel[self._block_dof + 2])
        off = self.off_table(obs["achieved_goal"], vz, bool(info["contact"]))
        info["off_table"] = off
        info["t"] = self._t
        return obs, reward, bool(terminated or off), truncated, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)  # type: ignore[misc]
        info["off_table"] = self.off_table(obs["achieved_goal"])
        info["t"] = self._t
        return obs, info


class FetchPushFrictionPatchesEnv(ScenarioMixin, FetchPushEnv):
    """``esdrl/FetchPush-v0`` on a table of friction patches (paper, Fig. push).

    Keyword arguments: the fields of :class:`FrictionPatchesConfig` (patches ``mu`` and
    ``edges``, ``goal="fixed"`` or ``"circle"`` and its parameters, ``block_start``,
    ``start_noise``), the rest go to the base task (``render_mode``, ...). The patches are
    real geoms (``table0:patch0..``, blue/amber/red) built by :func:`add_friction_patches`.
    Observation, action, reward and info as the base task, plus ``info["off_table"]`` and
    ``info["t"]``.
    """

    scenario: FrictionPatchesConfig
    initial_qpos: Any  # stock: a dict of joint values, then the settled qpos array

    def __init__(self, **kwargs: Any) -> None:
        ours, base = _split_kwargs(FrictionPatchesConfig, kwargs)
        self.scenario = FrictionPatchesConfig(**ours)
        super().__init__(**base)
        self._init_scenario()
        EzPickle.__init__(self, **kwargs)

    def _initialize_simulation(self) -> None:
        # Stock MujocoRobotEnv._initialize_simulation, with the table edited before compiling.
        spec = mujoco.MjSpec.from_file(self.fullpath)
        self.patch_geoms = add_friction_patches(spec, self.scenario.mu, self.scenario.edges)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._model_names = self._utils.MujocoModelNames(self.model)
        self.model.vis.global_.offwidth = self.width
        self.model.vis.global_.offheight = self.height
        # Stock settles the block from (1.25, 0.53, 0.40), 2.5 cm deep in the table and, here,
        # on the default 0.8|1.2 seam, where depenetrating from two boxes pushes it sideways
        # and tilts it. Settle it the same way in the middle of the widest band instead.
        xs = (TABLE_X[0], *self.scenario.edges, TABLE_X[1])
        widest = max(itertools.pairwise(xs), key=lambda ab: ab[1] - ab[0])
        qpos = dict(self.initial_qpos)
        qpos["object0:joint"] = [sum(widest) / 2.0, *list(qpos["object0:joint"])[1:]]
        self._env_setup(initial_qpos=qpos)
        self.initial_time = self.data.time
        self.initial_qpos = np.copy(self.data.qpos)
        self.initial_qvel = np.copy(self.data.qvel)
        self._cache_addresses()


class FetchPickAndPlaceTrack3DEnv(ScenarioMixin, FetchPickAndPlaceEnv):
    """``esdrl/FetchPickAndPlace-v0`` with the goal on eq. goalPP (paper, Fig. PickAndPlace).

    Keyword arguments: the fields of :class:`Track3DConfig` (``x_max``, ``y_max``, ``z0``,
    ``r``, ``a_z``, ``t_xy``, ``t_z``, ``block_start``, ``start_noise``), the rest go to the
    base task. Stock table (mu = 1). Observation, action, reward and info as the base task,
    plus ``info["off_table"]`` and ``info["t"]``.
    """

    scenario: Track3DConfig

    def __init__(self, **kwargs: Any) -> None:
        ours, base = _split_kwargs(Track3DConfig, kwargs)
        self.scenario = Track3DConfig(**ours)
        super().__init__(**base)
        self._init_scenario()
        EzPickle.__init__(self, **kwargs)


# -- registry (MuJoCo Playground style) -----------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """One registered scenario: its name, Gymnasium id, entry point, defaults and horizon."""

    name: str
    env_id: str
    entry_point: str
    config: type[ScenarioConfig]
    max_episode_steps: int
    gripper_start_xy: tuple[float, float]
    kwargs: Mapping[str, Any] = field(default_factory=dict)


_MODULE = "esdrl.envs.scenarios"
#: name -> scenario. Horizons: fixed goal 400 steps (16 s, several times the ~50 a trained
#: push needs, so a slowed or adapting controller can finish), circle 600 (3 periods),
#: track 2000 (T_z / 2: the goal rises and returns to z0).
SCENARIOS: dict[str, Scenario] = {
    s.name: s
    for s in (
        Scenario("push-friction-patches", "esdrl/FetchPushFrictionPatches-v0",
                 f"{_MODULE}:FetchPushFrictionPatchesEnv", FrictionPatchesConfig, 400,
                 GRIPPER_START_PUSH),
        Scenario("push-friction-patches-circle", "esdrl/FetchPushFrictionPatchesCircle-v0",
                 f"{_MODULE}:FetchPushFrictionPatchesEnv", FrictionPatchesConfig, 600,
                 GRIPPER_START_PUSH, {"goal": "circle"}),
        Scenario("pick-and-place-track3d", "esdrl/FetchPickAndPlaceTrack3D-v0",
                 f"{_MODULE}:FetchPickAndPlaceTrack3DEnv", Track3DConfig, 2000,
                 GRIPPER_START_PICK_AND_PLACE),
    )
}


def register_scenarios() -> None:
    """Register every scenario with Gymnasium (idempotent)."""
    for s in SCENARIOS.values():
        if s.env_id not in gym.registry:
            gym.register(id=s.env_id, entry_point=s.entry_point,
                         max_episode_steps=s.max_episode_steps, kwargs=dict(s.kwargs))


def resolve_scenario(name: str) -> Scenario:
    """The scenario called ``name`` (a :data:`SCENARIOS` name or its env id)."""
    for s in SCENARIOS.values():
        if name in (s.name, s.env_id):
            return s
    known = ", ".join(f"{s.name} ({s.env_id})" for s in SCENARIOS.values())
    raise ValueError(f"unknown scenario {name!r}; known scenarios: {known}")


def make_scenario(name: str, **overrides: Any) -> gym.Env[Any, Any]:
    """``gym.make`` of a scenario by name or id; ``overrides`` are scenario parameters or
    ``gym.make`` arguments (``max_episode_steps``, ``render_mode``, ...).

    >>> env = make_scenario("push-friction-patches", mu=(0.5, 1.0, 2.0))
    >>> env.unwrapped.scenario.mu
    (0.5, 1.0, 2.0)
    """
    register_scenarios()
    return gym.make(resolve_scenario(name).env_id, **overrides)


def scenario_config(name: str, **overrides: Any) -> ScenarioConfig:
    """A scenario's validated parameters without building the simulation."""
    s = resolve_scenario(name)
    valid = {f.name for f in fields(s.config)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown} for scenario {s.name!r}; valid: {sorted(valid)}"
        )
    return s.config(**{**s.kwargs, **overrides})


def describe_scenario(name: str, max_episode_steps: int | None = None, **overrides: Any) -> str:
    """A scenario's key numbers: patches, goal, block start and horizon, one per line."""
    s = resolve_scenario(name)
    cfg = scenario_config(name, **overrides)
    steps = s.max_episode_steps if max_episode_steps is None else max_episode_steps
    lines = [f"{s.name} ({s.env_id})", *cfg.describe()]
    lines.append(f"robot start: stock reset (gripper at {_fmt(s.gripper_start_xy)} in xy)")
    lines.append(f"horizon: {steps} steps ({steps * 0.04:g} s)")
    return "\n".join(lines)
