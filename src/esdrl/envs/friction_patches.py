"""The friction-patch scenarios (paper, Fig. push): push over bands of friction across x.

:class:`FrictionPatchesConfig` holds and validates the parameters (bands, goal, start),
:func:`add_friction_patches` edits the stock table into the bands, and
:class:`FetchPushFrictionPatchesEnv` is the environment; both push scenarios (fixed far goal,
circling goal) are registered from it in :mod:`esdrl.envs.scenarios`.

The patches (:func:`add_friction_patches`) are real box geoms in the table body,
felt by the block only; a single patch at mu = 1 reproduces the stock task to 1e-9
(``tests/test_scenarios.py``). Limitation: a block straddling a patch edge touches two
boxes (8 contacts instead of 4), so it rests 0.05 mm higher and up to 0.07 degrees tilted
there, and a slide across an edge differs by under 1 mm at mu = 0.8 (up to 3.5 mm at the
cube's tipping threshold mu = 1) from the same slide on one patch.

**Validated friction** (:data:`MU_RANGE`, 0.1 to 10; other values are a ``ValueError``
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
block at mu = 3 and 10 (at 10 it tumbles, turning 180 degrees over 5.8 cm, as a cube
with mu > 1 must). What the fix changes in the default scenarios: on the 1.2 and 1.5 bands
the block now rests 0.075 and 0.23 mm higher than before (0.424816 -> 0.424890 m and
0.424657 -> 0.424884 m) and their contacts are stiffer; every scenario parameter (the goal
height comes from the widest band, 0.8, unchanged; starts, edges) is as it was, but episode
results on E1-E3 must be re-measured (the contact signal changed too).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import mujoco

from esdrl.envs.fetch import FetchPushEnv
from esdrl.envs.scenario_base import (
    BLOCK_HALF_SIZE,
    TABLE_TOP_Z,
    TABLE_X,
    TRAINING_MU,
    ScenarioMixin,
    _check_on_table,
    _check_reach,
    _check_start,
    _floats,
    _fmt,
    _number,
    _period,
)

__all__ = [
    "MU_RANGE",
    "PATCH_RGBA",
    "FetchPushFrictionPatchesEnv",
    "FrictionPatchesConfig",
    "add_friction_patches",
    "circle_goal",
    "patch_solimp",
]

#: The patch friction range over which the block's contact is validated (module docstring):
#: at rest within 1 mm of its mu = 1 height, slides as Coulomb's v0^2 / (2 mu g) within 5 %.
MU_RANGE = (0.1, 10.0)
#: MuJoCo clamps a constraint's impedance to at most this (``mjMAXIMP``).
_MAX_IMPEDANCE = 0.9999
#: Patch colours in renders and maps, by patch index (blue, amber, red, then repeating).
PATCH_RGBA = (
    (0.36, 0.62, 0.90, 1.0),
    (0.98, 0.72, 0.20, 1.0),
    (0.84, 0.24, 0.22, 1.0),
    (0.45, 0.75, 0.40, 1.0),
    (0.60, 0.45, 0.80, 1.0),
)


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


class FetchPushFrictionPatchesEnv(ScenarioMixin, FetchPushEnv):
    """``esdrl/FetchPush-v0`` on a table of friction patches (paper, Fig. push).

    Keyword arguments: the fields of :class:`FrictionPatchesConfig` (patches ``mu`` and
    ``edges``, ``goal="fixed"`` or ``"circle"`` and its parameters, ``block_start``,
    ``start_noise``), the rest go to the base task (``render_mode``, ...). The patches are
    real geoms (``table0:patch0..``, blue/amber/red) built by :func:`add_friction_patches`.
    Observation, action, reward and info as the base task, plus ``info["off_table"]`` and
    ``info["t"]``.
    """

    config_class = FrictionPatchesConfig
    scenario: FrictionPatchesConfig

    def _edit_spec(self, spec: mujoco.MjSpec) -> None:
        self.patch_geoms = add_friction_patches(spec, self.scenario.mu, self.scenario.edges)

    def _setup_qpos(self) -> Any:
        # Stock settles the block from (1.25, 0.53, 0.40), 2.5 cm deep in the table and, here,
        # on the default 0.8|1.2 seam, where depenetrating from two boxes pushes it sideways
        # and tilts it. Settle it the same way in the middle of the widest band instead.
        xs = (TABLE_X[0], *self.scenario.edges, TABLE_X[1])
        widest = max(itertools.pairwise(xs), key=lambda ab: ab[1] - ab[0])
        qpos = dict(self.initial_qpos)
        qpos["object0:joint"] = [sum(widest) / 2.0, *list(qpos["object0:joint"])[1:]]
        return qpos
