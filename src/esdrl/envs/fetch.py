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

``info`` also carries ``contact`` (any gripper geom touching the block, read from MuJoCo's
contact list) and ``grasp`` (both fingers touching the block), the signals the ES-DRL
supervisor switches on.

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


#: Stable-Baselines3's HerReplayBuffer passes empty info dicts unless told to keep them.
_HER_HINT = (" (with Stable-Baselines3's HerReplayBuffer, pass "
             "replay_buffer_kwargs=dict(copy_info_dict=True))")


def _d1_from_info(info: Any, batch_shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Reads d1 from a step's ``info`` dict, or from a sequence of them (batched)."""
    if isinstance(info, Mapping):
        if "d1" not in info:
            raise ValueError(
                "compute_reward needs info['d1'] (gripper-to-block distance, set by step); "
                f"got info keys {sorted(info)}{_HER_HINT}"
            )
        d1 = np.asarray(info["d1"], dtype=np.float64)
    elif isinstance(info, Sequence | np.ndarray):
        try:
            d1 = np.asarray([i["d1"] for i in info], dtype=np.float64)
        except (KeyError, TypeError) as err:
            raise ValueError(
                f"compute_reward needs info['d1'] in each info dict of a batch{_HER_HINT}"
            ) from err
    else:
        raise ValueError(
            f"compute_reward: info must be a dict or a sequence of dicts, got {type(info)}"
        )
    if d1.size == math.prod(batch_shape):
        return d1.reshape(batch_shape)
    raise ValueError(
        f"compute_reward: info['d1'] has shape {d1.shape}, goals have batch shape {batch_shape}"
    )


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
        self._gripper_geom_set = {int(g) for g in np.flatnonzero(in_subtree[m.geom_bodyid])}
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
        """(contact, grasp): any gripper geom touches the block; both fingers touch it.

        Read from MuJoCo's active contact list (``data.contact[:ncon]``); a contact within
        the geoms' margin is active and counts.
        """
        if not hasattr(self, "_grip_site"):
            self._cache_addresses()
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

    def _step_info(self, obs: Mapping[str, NDArray[np.float64]]) -> dict[str, Any]:
        ee, obj, g = obs["observation"][:3], obs["achieved_goal"], obs["desired_goal"]
        d1 = math.dist(ee, obj)
        d2 = math.dist(obj, g)
        contact, grasp = self.contact_state()
        return {
            "d1": d1,
            "d2": d2,
            "is_success": float(d2 <= SUCCESS_DISTANCE),
            "contact": contact,
            "grasp": grasp,
        }

    # -- Gym API --------------------------------------------------------------------------
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """Eq. (reward) for one transition or a batch; d1 comes from ``info["d1"]``.

        ``info`` is the step's info dict, a dict of arrays, or a sequence of info dicts
        (what HER replay buffers pass). Relabelling ``desired_goal`` leaves d1 unchanged.
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if ag.shape != dg.shape:
            raise ValueError(
                f"compute_reward: achieved_goal shape {ag.shape} != desired_goal {dg.shape}"
            )
        d2 = np.linalg.norm(ag - dg, axis=-1)
        d1 = _d1_from_info(info, d2.shape)
        r = paper_reward(d1, d2)
        return float(r) if r.ndim == 0 else r

    def step(
        self, action: Any
    ) -> tuple[dict[str, NDArray[np.float64]], float, bool, bool, dict[str, Any]]:
        action = np.asarray(action)
        if not np.issubdtype(action.dtype, np.floating):
            action = action.astype(np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"action has shape {action.shape}, expected {self.action_space.shape}"
            )
        action = np.clip(action, self.action_space.low, self.action_space.high)
        self._set_action(action)
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        self._step_callback()
        if self.render_mode == "human":
            self.render()  # type: ignore[attr-defined]
        obs = self._get_obs()  # type: ignore[attr-defined]
        info = self._step_info(obs)
        reward = float(paper_reward(info["d1"], info["d2"]))
        return obs, reward, False, False, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
        obs, _ = super().reset(seed=seed, options=options)  # type: ignore[misc]
        return obs, self._step_info(obs)


class FetchPushEnv(FastFetchMixin, MujocoFetchPushEnv):  # type: ignore[misc]
    """``FetchPush-v4`` with the paper's reward, cached addresses and contact sensing.

    The fingers are pinned closed; the gripper command (action[3]) is ignored.
    ``info["grasp"]`` is always reported but cannot meaningfully occur.
    """

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        super().__init__(reward_type="dense", **kwargs)
        self._cache_addresses()


class FetchPickAndPlaceEnv(FastFetchMixin, MujocoFetchPickAndPlaceEnv):  # type: ignore[misc]
    """``FetchPickAndPlace-v4`` with the paper's reward, cached addresses and contact/grasp
    sensing. Half of the goals are in the air (up to 0.45 m above the table), as stock."""

    def __init__(self, **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        super().__init__(reward_type="dense", **kwargs)
        self._cache_addresses()
