"""The ground every scenario stands on: the table, the arm's reach, validation, the mixin.

The stock Fetch table's geometry, the reach box verified for the arm, the validators that
turn a bad scenario parameter into a ``ValueError`` naming it and its value, and
:class:`ScenarioMixin` (step index, goal path, seeded block start, off-table termination).
The scenario families build on it: :mod:`esdrl.envs.friction_patches` and
:mod:`esdrl.envs.track3d`; the registry is :mod:`esdrl.envs.scenarios`.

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
* **Off the table.** A block held by both fingers (``info["grasp"]``: both fingers touched
  it at some substep of the step, or at its end, in a task whose gripper opens and closes)
  is never off the table. With push's fingers pinned closed, both fingertips touch a block
  pushed face-on: that is a push, not a hold, and does not count as held. Otherwise
  ``info["off_table"]`` is true when the block centre is more than 3 cm below the table top
  (it fell past an edge), or lies outside the table top in xy while not lifted (z < rest
  height + 1 cm), or floats: more than 3 cm (:data:`FLOAT_HEIGHT`) above its rest height
  while not falling (vertical velocity >= 0) and untouched by the gripper at every substep
  of the step (a block at rest tipped onto a corner is 1.8 cm up; higher, unheld and not
  falling means it was launched: a solver fault, as MuJoCo's soft contacts gave at
  mu = 1e-6 before :data:`MU_RANGE`). The episode then terminates. So a block carried
  beyond the table's edge (the track of pick-and-place passes 3.75 cm beyond x = 1.05),
  held, or in the air, is not off the table, at any height; one let go there is, as soon
  as it is neither held nor lifted, and one pushed past an edge is once its centre is.
  Before this rule a block held at z 0.429-0.434 beyond the near edge, just under the
  1 cm "lifted" clearance, counted as off: 7 of 10 RL-only episodes of E3 that ended "off
  table" still held it.
* **Start.** The robot starts as in the stock task (gripper at about (1.35, 0.75)); the
  block starts at a documented point plus a seeded uniform offset of +-``start_noise`` in x
  and y, drawn from ``self.np_random`` (the same seed gives the same episode).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Protocol

import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

__all__ = [
    "BLOCK_HALF_SIZE",
    "FLOAT_HEIGHT",
    "GOAL_EDGE_MARGIN",
    "GRIPPER_START_PICK_AND_PLACE",
    "GRIPPER_START_PUSH",
    "MIN_PERIOD_STEPS",
    "REACH",
    "TABLE_TOP_Z",
    "TABLE_X",
    "TABLE_Y",
    "TRAINING_MU",
    "ReachBox",
    "ScenarioMixin",
]

# -- geometry of the stock Fetch XML (table body table0 at (1.3, 0.75, 0.2), half (.25, .35, .2))
TABLE_X = (1.05, 1.55)
TABLE_Y = (0.40, 1.10)
TABLE_TOP_Z = 0.40
BLOCK_HALF_SIZE = 0.025
#: Friction of the stock table and block (the surface the policies were trained on).
TRAINING_MU = 1.0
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

    Mixed in before an esdrl Fetch task; the subclass names its parameters' dataclass,
    :attr:`config_class`.
    """

    #: The scenario's parameters, validated at construction: the constructor's keyword
    #: arguments that are its fields build ``self.scenario``, the rest go to the task.
    config_class: ClassVar[type[Any]]
    scenario: _Scenario
    model: mujoco.MjModel
    data: mujoco.MjData
    goal: NDArray[np.float64]
    height_offset: float
    block_gripper: bool
    np_random: np.random.Generator

    def __init__(self, **kwargs: Any) -> None:
        names = {f.name for f in fields(self.config_class)}
        # Set before the task is built: its model edit and settling read the scenario.
        self.scenario = self.config_class(**{k: v for k, v in kwargs.items() if k in names})
        super().__init__(**{k: v for k, v in kwargs.items() if k not in names})
        m = self.model
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "object0:joint")
        self._block_qpos = int(m.jnt_qposadr[joint])
        self._block_dof = int(m.jnt_dofadr[joint])
        self._rest_z = float(self.height_offset)
        self._moving = self.scenario.moving
        self._t = 0
        EzPickle.__init__(self, **kwargs)  # type: ignore[arg-type]  # the task is an EzPickle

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
        self, block_pos: NDArray[np.float64], vz: float = 0.0, touched: bool = True,
        held: bool = False,
    ) -> bool:
        """Whether a block centre at ``block_pos`` has left the table (module docstring).

        ``held``: both fingers held the block during the step (``info["grasp"]``, where the
        gripper can close); a held block is never off the table. ``vz`` is the block's
        vertical velocity (m/s) and ``touched`` whether the gripper touched it during the
        step: a block more than :data:`FLOAT_HEIGHT` above its rest height that nothing
        touched and that is not falling has left the table too.
        """
        if held:
            return False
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
        held = bool(info["grasp"]) and not self.block_gripper  # push: fingers pinned closed
        off = self.off_table(obs["achieved_goal"], vz, touched=bool(info["contact"]), held=held)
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
