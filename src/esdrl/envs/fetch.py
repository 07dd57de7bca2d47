"""The Fetch push and pick-and-place tasks as the paper trains and evaluates them.

These are Gymnasium-Robotics' ``FetchPush-v4`` and ``FetchPickAndPlace-v4`` with two
changes and nothing else:

* **The paper's dense reward** (eq. ``reward``)::

      r_t = -d1 - d2 + 2 * 1{d2 <= delta},   d1 = |p_ee - p_obj|,  d2 = |p_obj - g|,

  with delta = 0.05 m; an episode step is a success when d2 <= delta. ``d1`` does not
  depend on the goal, so hindsight relabelling stays exact: ``info["d1"]`` carries it and
  :meth:`FastFetchMixin.compute_reward` reads it back (batched too).
* **Speed.** Stock Gymnasium-Robotics resolves every body, site and joint by name on each
  step (``mj_name2id`` and Python loops over joints and equality constraints); that is about
  a third of a step. Here the addresses are resolved once, at construction, and the
  observation is built from them. It is the same observation (same MuJoCo calls, same
  arithmetic): ``tests/test_envs.py`` checks equality with the stock task to 1e-12 and
  ``benchmarks/env_step.py`` measures the speed-up.

``info`` also carries the signals the ES-DRL supervisor switches on, read from MuJoCo's
contact list:

* ``contact``: some gripper geom touched the block at **any** of the step's 20 physics
  substeps; ``grasp``: both fingers touched it at the same substep. The step runs the
  substeps itself (``mj_step`` once per substep, the same arithmetic as stock's
  ``mj_step(nstep=20)``) and scans the contact list after each. A control step is 40 ms,
  long enough for a fast gripper to strike the block and bounce off between two end-of-step
  readings. Measured on E1 (``push-friction-patches``) with the shipped push policy, seeds
  0-9, first 60 steps: the first touch comes at step 7-8, the end-of-step reading first
  fires at step 8-14; 104 steps touch the block at some substep, 57 at the end of the step.
  The scan costs about 10 % of a step (``benchmarks/env_step.py``): it runs only where
  bounding spheres of a gripper geom and the block overlap.
* ``contact_end``, ``grasp_end``: the same conditions read once, after the step (what
  ``contact``/``grasp`` meant before).
* ``unstable``: MuJoCo reported a bad simulation state during the step (its warning
  counters for bad qpos/qvel/qacc moved, or it reset the state: ``data.time`` is not
  ``time + 0.04``) or qpos/qvel are not finite. The step then returns ``terminated=True``:
  the state is not a continuation of the episode (MuJoCo's auto-reset teleports the block),
  so nothing after it, nor a bootstrapped value from it, means anything. ``False`` on every
  normal step.

A non-finite action is rejected with a ``ValueError`` (MuJoCo would otherwise reset the
simulation silently).

Observation (25 + 3 goal = the paper's 28-dim state, units m, rad, and m or rad per env
step for velocities, exactly as stock):

=====  ==========================================
index  quantity
=====  ==========================================
0-2    gripper (``robot0:grip`` site) position
3-5    block position
6-8    block minus gripper position
9-10   finger joint positions
11-13  block Euler angles
14-16  block linear velocity minus gripper's
17-19  block angular velocity
20-22  gripper linear velocity
23-24  finger joint velocities
=====  ==========================================

Action: 4 values in [-1, 1]: dx, dy, dz of the gripper (scaled by 0.05 m), and the finger
command (ignored in push, where the fingers are pinned closed). One env step is
20 x 2 ms = 0.04 s of simulated time.

This module is not the place for distribution shifts: those are in
:mod:`esdrl.envs.scenarios` and :mod:`esdrl.envs.wrappers`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from gymnasium_robotics.envs.fetch.push import MujocoFetchPushEnv
from numpy.typing import NDArray

__all__ = [
    "SUCCESS_DISTANCE",
    "FastFetchMixin",
    "FetchPickAndPlaceEnv",
    "FetchPushEnv",
    "distance",
    "paper_reward",
]

#: delta in eq. (reward): the block is at the goal when d2 <= delta (metres).
SUCCESS_DISTANCE = 0.05

_GRIPPER_BODY = "robot0:gripper_link"
_FINGER_GEOMS = ("robot0:l_gripper_finger_link", "robot0:r_gripper_finger_link")
_FINGER_JOINTS = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")


def paper_reward(d1: Any, d2: Any) -> Any:
    """Eq. (reward): ``r = -d1 - d2 + 2 * 1{d2 <= delta}``; scalars or arrays.

    >>> round(float(paper_reward(0.1, 0.04)), 6)
    1.86
    >>> paper_reward(np.array([0.0, 0.2]), np.array([0.06, 0.05])).round(3).tolist()
    [-0.06, 1.75]
    """
    d1 = np.asarray(d1, dtype=np.float64)
    d2 = np.asarray(d2, dtype=np.float64)
    return -d1 - d2 + 2.0 * (d2 <= SUCCESS_DISTANCE)


def distance(a: Any, b: Any) -> Any:
    """Euclidean distance over the last axis, ``sqrt(dx^2 + dy^2 + dz^2)``, written out.

    One formula for the step and for :meth:`FastFetchMixin.compute_reward`, element-wise in
    a fixed order, so a single transition and a batch give the same bits (``math.dist`` and
    ``np.linalg.norm`` differ from each other by an ULP now and then).
    """
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])


_NEEDS_D1 = (
    "compute_reward needs info['d1'] (gripper-to-block distance, set by step); with "
    "Stable-Baselines3 pass HerReplayBuffer(..., copy_info_dict=True)"
)


def _d1_of(i: Any) -> Any:
    if not isinstance(i, Mapping) or "d1" not in i:
        keys = sorted(i) if isinstance(i, Mapping) else type(i).__name__
        raise ValueError(f"{_NEEDS_D1}; got an info of {keys}")
    return i["d1"]


def _d1_from_info(info: Any, batch_shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Reads d1 from a step's ``info`` dict, a dict of arrays, or a sequence or object
    array (any shape) of info dicts (batched, as HER replay buffers pass them)."""
    if isinstance(info, Mapping):
        raw = _d1_of(info)
    elif isinstance(info, np.ndarray) and info.dtype == object:
        raw = [_d1_of(i) for i in info.ravel()]
    elif isinstance(info, Sequence | np.ndarray):
        raw = [_d1_of(i) for i in info]
    else:
        raise ValueError(
            f"compute_reward: info must be a dict or a sequence of dicts, got {type(info)}"
        )
    try:
        d1 = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"compute_reward: info['d1'] must be numbers, got {raw!r}") from err
    if not np.all(np.isfinite(d1)):
        raise ValueError(f"compute_reward: info['d1'] must be finite, got {raw!r}")
    if d1.size == math.prod(batch_shape):
        return d1.reshape(batch_shape)
    raise ValueError(
        f"compute_reward: info['d1'] has shape {d1.shape}, goals have batch shape {batch_shape}"
    )


#: MuJoCo's warnings for a diverged state (it resets the simulation on a bad qacc).
_BAD_STATE_WARNINGS = [
    int(mujoco.mjtWarning.mjWARN_BADQPOS),
    int(mujoco.mjtWarning.mjWARN_BADQVEL),
    int(mujoco.mjtWarning.mjWARN_BADQACC),
]

_EPS4 = np.finfo(np.float64).eps * 4.0


def _mat2euler(xmat: NDArray[np.float64]) -> NDArray[np.float64]:
    """``gymnasium_robotics.utils.rotations.mat2euler`` for one row-major 3x3 matrix.

    The same formulas and branch, in scalar ``math`` (same libm ``atan2``), so the result
    agrees to rounding while skipping the batched version's ~20 us of array overhead.
    """
    m00, m01, m02, m10, m11, m12, _, _, m22 = xmat.tolist()
    cy = math.sqrt(m22 * m22 + m12 * m12)
    if cy > _EPS4:
        return np.array(
            [-math.atan2(m12, m22), -math.atan2(-m02, cy), -math.atan2(m01, m00)]
        )
    return np.array([0.0, -math.atan2(-m02, cy), -math.atan2(-m10, m11)])


class FastFetchMixin:
    """Cached-address observation, the paper's reward and contact sensing for Fetch tasks.

    Mixed in before a Gymnasium-Robotics ``MujocoFetch*Env``; it overrides only the
    per-step methods and leaves reset sampling, rendering and the spaces to the stock class.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    goal: NDArray[np.float64]
    n_substeps: int
    block_gripper: bool
    render_mode: str | None
    action_space: Any

    def _cache_addresses(self) -> None:
        m = self.model
        obj = mujoco.mjtObj
        self._grip_site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "robot0:grip")
        self._obj_site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "object0")
        self._obj_geom = mujoco.mj_name2id(m, obj.mjOBJ_GEOM, "object0")
        self._finger_geoms = np.array(
            [mujoco.mj_name2id(m, obj.mjOBJ_GEOM, n) for n in _FINGER_GEOMS], dtype=np.int64
        )
        # Stock reads the last two joints whose names start with "robot": the fingers.
        robot_joints = [
            j for j in range(m.njnt)
            if (mujoco.mj_id2name(m, obj.mjOBJ_JOINT, j) or "").startswith("robot")
        ]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in robot_joints[-2:]])
        self._finger_qvel = np.array([m.jnt_dofadr[j] for j in robot_joints[-2:]])
        self._pinned_qpos = np.array(
            [m.jnt_qposadr[mujoco.mj_name2id(m, obj.mjOBJ_JOINT, n)] for n in _FINGER_JOINTS]
        )
        # Every geom on the gripper's kinematic subtree (palm, fingers) counts as gripper.
        root = mujoco.mj_name2id(m, obj.mjOBJ_BODY, _GRIPPER_BODY)
        in_subtree = np.zeros(m.nbody, dtype=bool)
        for b in range(m.nbody):
            a = b
            while a > 0 and a != root:
                a = m.body_parentid[a]
            in_subtree[b] = a == root
        gripper_geoms = np.flatnonzero(in_subtree[m.geom_bodyid])
        self._gripper_geom_set = {int(g) for g in gripper_geoms}
        # Contact gates (cheap tests that skip the contact-list scan at a substep where no
        # gripper geom can touch the block). Coarse: the gripper body is farther from the
        # block body than the farthest gripper geom reaches (centre offset + bounding
        # radius + the fingers' full travel) + the block's bounding radius + margins + 1 cm.
        # Fine: no gripper geom's bounding sphere overlaps the block's (+ both margins).
        mujoco.mj_forward(m, self.data)
        d = self.data
        reach = max(
            float(np.linalg.norm(d.geom_xpos[g] - d.xpos[root])) + float(m.geom_rbound[g])
            for g in gripper_geoms
        )
        finger_joints = [mujoco.mj_name2id(m, obj.mjOBJ_JOINT, n) for n in _FINGER_JOINTS]
        travel = float(np.abs(m.jnt_range[finger_joints]).max())
        r_obj = float(m.geom_rbound[self._obj_geom])
        margin_obj = float(m.geom_margin[self._obj_geom])
        self._obj_body = int(m.geom_bodyid[self._obj_geom])
        self._grip_body = root
        self._gate = (reach + travel + r_obj + 2.0 * float(m.geom_margin.max()) + 0.01) ** 2
        self._sphere_gates = [
            (3 * int(g), (float(m.geom_rbound[g]) + r_obj + float(m.geom_margin[g])
                          + margin_obj + 1e-4) ** 2)
            for g in gripper_geoms
        ]
        self._finger_set = {int(g) for g in self._finger_geoms}
        # The mocap weld (stock: reset_mocap2body_xpos), and position actuators' joints.
        weld = int(np.flatnonzero(m.eq_type == mujoco.mjtEq.mjEQ_WELD)[0])
        b1, b2 = int(m.eq_obj1id[weld]), int(m.eq_obj2id[weld])
        if m.body_mocapid[b1] != -1:
            self._mocap, self._welded_body = int(m.body_mocapid[b1]), b2
        else:
            self._mocap, self._welded_body = int(m.body_mocapid[b2]), b1
        self._act_bias = np.asarray(m.actuator_biastype) != 0
        self._act_qpos = np.asarray(m.jnt_qposadr[m.actuator_trnid[:, 0]])
        self._dt = self.n_substeps * m.opt.timestep
        self._jac_grip = np.zeros((3, m.nv))
        self._jacp_obj = np.zeros((3, m.nv))
        self._jacr_obj = np.zeros((3, m.nv))
        self._rot_delta = np.array([1.0, 0.0, 1.0, 0.0])

    # -- RobotEnv hooks, from cached addresses --------------------------------------------
    def _set_action(self, action: NDArray[np.float64]) -> None:
        if not hasattr(self, "_grip_site"):
            self._cache_addresses()
        pos_ctrl = action[:3] * 0.05  # at most 5 cm of mocap motion a step
        gripper_ctrl = 0.0 if self.block_gripper else float(action[3])
        d = self.data
        # Position actuators: target = current joint position + command (ctrl_set_action).
        for i in range(self.model.nu):
            if self._act_bias[i]:
                d.ctrl[i] = d.qpos[self._act_qpos[i]] + gripper_ctrl
            else:
                d.ctrl[i] = gripper_ctrl
        # Mocap moves relative to the welded gripper body (mocap_set_action).
        d.mocap_pos[self._mocap] = d.xpos[self._welded_body] + pos_ctrl
        d.mocap_quat[self._mocap] = d.xquat[self._welded_body] + self._rot_delta

    def _step_callback(self) -> None:
        if self.block_gripper:
            self.data.qpos[self._pinned_qpos] = 0.0
            mujoco.mj_forward(self.model, self.data)

    def generate_mujoco_observations(self) -> tuple[NDArray[np.float64], ...]:
        if not hasattr(self, "_grip_site"):
            self._cache_addresses()
        m, d, dt = self.model, self.data, self._dt
        grip_pos = d.site_xpos[self._grip_site].copy()
        mujoco.mj_jacSite(m, d, self._jac_grip, None, self._grip_site)
        grip_velp = (self._jac_grip @ d.qvel) * dt
        object_pos = d.site_xpos[self._obj_site].copy()
        object_rot = _mat2euler(d.site_xmat[self._obj_site])
        mujoco.mj_jacSite(m, d, self._jacp_obj, self._jacr_obj, self._obj_site)
        object_velp = (self._jacp_obj @ d.qvel) * dt - grip_velp
        object_velr = (self._jacr_obj @ d.qvel) * dt
        object_rel_pos = object_pos - grip_pos
        gripper_state = d.qpos[self._finger_qpos]
        gripper_vel = d.qvel[self._finger_qvel] * dt
        return (
            grip_pos,
            object_pos,
            object_rel_pos,
            gripper_state,
            object_rot,
            object_velp,
            object_velr,
            grip_velp,
            gripper_vel,
        )

    # -- contact sensing ------------------------------------------------------------------
    def contact_state(self) -> tuple[bool, bool]:
        """(contact, grasp) now: any gripper geom touches the block; both fingers touch it.

        Read from MuJoCo's active contact list (``data.contact[:ncon]``); a contact within
        the geoms' margin is active and counts.
        """
        if not hasattr(self, "_grip_site"):
            self._cache_addresses()
        return self._scan_contacts()

    def _scan_contacts(self) -> tuple[bool, bool]:
        obj_geom, gripper, fingers = self._obj_geom, self._gripper_geom_set, self._finger_set
        contact = False
        touching: set[int] = set()
        # A Python loop over ~15 pairs beats a dozen numpy calls on arrays this small.
        for g1, g2 in self.data.contact.geom.tolist():
            if g1 == obj_geom:
                other = g2
            elif g2 == obj_geom:
                other = g1
            else:
                continue
            if other in gripper:
                contact = True
                touching.add(other)
        return contact, fingers <= touching

    def _simulate(self) -> tuple[bool, bool, bool]:
        """The step's physics: ``n_substeps`` calls of ``mj_step`` (bit-identical to stock's
        single ``mj_step(nstep=n_substeps)``), scanning the contact list after each.

        After ``mj_step`` the contact list is the one of the substep's starting state, so
        the scans cover substeps 0..n-1 (0 is the previous step's end); the end state is
        read by :meth:`_step_info`. Returns (contact at some substep, grasp at some
        substep, unstable); the scan stops once a grasp (which implies contact) is seen.
        """
        m, d = self.model, self.data
        t_end = d.time + self.n_substeps * m.opt.timestep
        warnings = d.warning.number[_BAD_STATE_WARNINGS].tolist()
        contact = grasp = False
        # Python floats from memoryviews: a third of the cost of numpy scalar arithmetic.
        xpos, gxpos = memoryview(d.xpos.reshape(-1)), memoryview(d.geom_xpos.reshape(-1))
        a, b, gate = 3 * self._grip_body, 3 * self._obj_body, self._gate
        o, spheres = 3 * self._obj_geom, self._sphere_gates
        for _ in range(self.n_substeps):
            mujoco.mj_step(m, d)
            if grasp:
                continue
            # Poses are the substep's starting state, the one its contact list belongs to.
            dx, dy, dz = xpos[a] - xpos[b], xpos[a + 1] - xpos[b + 1], xpos[a + 2] - xpos[b + 2]
            if dx * dx + dy * dy + dz * dz >= gate:
                continue
            ox, oy, oz = gxpos[o], gxpos[o + 1], gxpos[o + 2]
            for g, r2 in spheres:
                dx, dy, dz = gxpos[g] - ox, gxpos[g + 1] - oy, gxpos[g + 2] - oz
                if dx * dx + dy * dy + dz * dz < r2:
                    c, grasp = self._scan_contacts()
                    contact = contact or c
                    break
        unstable = (
            abs(d.time - t_end) > 0.5 * m.opt.timestep  # MuJoCo reset the state mid-step
            or warnings != d.warning.number[_BAD_STATE_WARNINGS].tolist()
            or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
        )
        return contact, grasp, unstable

    def _step_info(
        self, obs: Mapping[str, NDArray[np.float64]], during: tuple[bool, bool] = (False, False)
    ) -> dict[str, Any]:
        """The step's info; ``during`` is (contact, grasp) seen at the step's substeps."""
        ee, obj, g = obs["observation"][:3], obs["achieved_goal"], obs["desired_goal"]
        d1 = float(distance(ee, obj))
        d2 = float(distance(obj, g))
        contact_end, grasp_end = self._scan_contacts()
        return {
            "d1": d1,
            "d2": d2,
            "is_success": float(d2 <= SUCCESS_DISTANCE),
            "contact": during[0] or contact_end,
            "grasp": during[1] or grasp_end,
            "contact_end": contact_end,
            "grasp_end": grasp_end,
            "unstable": False,
        }

    # -- Gym API --------------------------------------------------------------------------
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Eq. (reward) for one transition or a batch; d1 comes from ``info["d1"]``.

        ``info`` is the step's info dict, a dict of arrays, or a sequence or object array of
        info dicts (what HER replay buffers pass). Relabelling ``desired_goal`` leaves d1
        unchanged. The same float operations as the step's reward, so the two agree bit for
        bit.
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if ag.shape != dg.shape or ag.shape[-1:] != (3,):
            raise ValueError(
                f"compute_reward: achieved_goal shape {ag.shape} and desired_goal shape "
                f"{dg.shape} must be equal, (..., 3)"
            )
        if not (np.isfinite(ag).all() and np.isfinite(dg).all()):
            raise ValueError(
                f"compute_reward: goals must be finite, got achieved_goal={achieved_goal!r}, "
                f"desired_goal={desired_goal!r}"
            )
        d2 = distance(ag, dg)
        d1 = _d1_from_info(info, d2.shape)
        r = paper_reward(d1, d2)
        return float(r) if r.ndim == 0 else r

    def step(
        self, action: Any
    ) -> tuple[dict[str, NDArray[np.float64]], float, bool, bool, dict[str, Any]]:
        action = np.asarray(action)
        if not np.issubdtype(action.dtype, np.floating):
            try:
                action = action.astype(np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"action must be numbers, got {action!r}") from err
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action has shape {action.shape}, expected {self.action_space.shape}"
            )
        if not np.isfinite(action).all():
            raise ValueError(f"action must be finite, got {action!r}")
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self._set_action(action)
        contact, grasp, unstable = self._simulate()
        self._step_callback()
        if self.render_mode == "human":
            self.render()  # type: ignore[attr-defined]
        obs = self._get_obs()  # type: ignore[attr-defined]
        info = self._step_info(obs, (contact, grasp))
        info["unstable"] = unstable
        reward = float(paper_reward(info["d1"], info["d2"]))
        return obs, reward, unstable, False, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        obs, _ = super().reset(seed=seed, options=options)  # type: ignore[misc]
        return obs, self._step_info(obs)


#: Stock Fetch metadata's render modes (``None``: no rendering).
RENDER_MODES = (None, "human", "rgb_array")


def _check_render_mode(kwargs: Mapping[str, Any]) -> None:
    mode = kwargs.get("render_mode")
    if mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be one of {list(RENDER_MODES)}, got {mode!r}")


class FetchPushEnv(FastFetchMixin, MujocoFetchPushEnv):  # type: ignore[misc]
    """``FetchPush-v4`` with the paper's reward, cached addresses and contact sensing.

    The fingers are pinned closed; the gripper command (action[3]) is ignored.
    ``info["grasp"]`` is always reported but cannot meaningfully occur.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        _check_render_mode(kwargs)
        super().__init__(reward_type="dense", **kwargs)
        self._cache_addresses()


class FetchPickAndPlaceEnv(FastFetchMixin, MujocoFetchPickAndPlaceEnv):  # type: ignore[misc]
    """``FetchPickAndPlace-v4`` with the paper's reward, cached addresses and contact/grasp
    sensing. Half of the goals are in the air (up to 0.45 m above the table), as stock."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        _check_render_mode(kwargs)
        super().__init__(reward_type="dense", **kwargs)
        self._cache_addresses()
