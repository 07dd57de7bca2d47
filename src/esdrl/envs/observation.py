"""The stock Fetch observation, built from addresses resolved once.

Stock Gymnasium-Robotics resolves every body, site and joint by name on each step
(``mj_name2id`` and Python loops over joints and equality constraints); that is about a
third of a step. :class:`CachedObservation` resolves the addresses at construction and
builds the observation from them in Python floats. It is the same observation (same MuJoCo
calls, same arithmetic): ``tests/test_envs.py`` checks equality with the stock task to
1e-12 and ``benchmarks/env_step.py`` measures the speed-up.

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
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["CachedObservation"]

_EPS4 = np.finfo(np.float64).eps * 4.0


def _mat2euler_list(xmat: NDArray[np.float64]) -> list[float]:
    """``gymnasium_robotics.utils.rotations.mat2euler`` for one row-major 3x3 matrix.

    The same formulas and branch, in scalar ``math`` (same libm ``atan2``), so the result
    agrees to rounding while skipping the batched version's ~20 us of array overhead.
    """
    m00, m01, m02, m10, m11, m12, _, _, m22 = xmat.tolist()
    cy = math.sqrt(m22 * m22 + m12 * m12)
    if cy > _EPS4:
        return [-math.atan2(m12, m22), -math.atan2(-m02, cy), -math.atan2(m01, m00)]
    return [0.0, -math.atan2(-m02, cy), -math.atan2(-m10, m11)]


class CachedObservation:
    """Stock ``_get_obs`` and ``generate_mujoco_observations`` from cached addresses.
    Mixed into :class:`~esdrl.envs.fetch.FastFetchMixin`, which calls
    :meth:`_cache_observation`; with ``contact_sensing="scan"`` (no contact sensors:
    ``_sensor_adr`` is None) ``_get_obs`` is stock's, on :meth:`generate_mujoco_observations`.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    goal: NDArray[np.float64]
    n_substeps: int
    _sensor_adr: list[int] | None

    def _cache_observation(self) -> None:
        m = self.model
        obj = mujoco.mjtObj
        self._grip_site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "robot0:grip")
        self._obj_site = mujoco.mj_name2id(m, obj.mjOBJ_SITE, "object0")
        # Stock reads the last two joints whose names start with "robot": the fingers.
        robot_joints = [
            j for j in range(m.njnt)
            if (mujoco.mj_id2name(m, obj.mjOBJ_JOINT, j) or "").startswith("robot")
        ]
        self._finger_qpos = np.array([m.jnt_qposadr[j] for j in robot_joints[-2:]])
        self._finger_qvel = np.array([m.jnt_dofadr[j] for j in robot_joints[-2:]])
        self._dt = self.n_substeps * m.opt.timestep
        self._jac_grip, self._jacp_obj, self._jacr_obj = (np.zeros((3, m.nv)) for _ in range(3))

    def _get_obs(self) -> dict[str, NDArray[np.float64]]:
        """Stock ``_get_obs`` (fetch_env.py) from the cached addresses, in Python floats.

        The same float operations as stock's observation (and as
        :meth:`generate_mujoco_observations`, what ``contact_sensing="scan"`` still builds it
        from), bit for bit: the Jacobian products are the same 3 x nv matrix-vector products
        (one stacked 9 x nv product rounds differently), every other operation is an
        elementwise IEEE one, and Python floats skip numpy's per-call overhead on 3-vectors.
        """
        if self._sensor_adr is None:
            return super()._get_obs()  # type: ignore[misc, no-any-return]
        m, d, dt = self.model, self.data, self._dt
        qvel = d.qvel
        mujoco.mj_jacSite(m, d, self._jac_grip, None, self._grip_site)
        mujoco.mj_jacSite(m, d, self._jacp_obj, self._jacr_obj, self._obj_site)
        gvx, gvy, gvz = (self._jac_grip @ qvel).tolist()
        ovx, ovy, ovz = (self._jacp_obj @ qvel).tolist()
        orx, ory, orz = (self._jacr_obj @ qvel).tolist()
        gx, gy, gz = d.site_xpos[self._grip_site].tolist()
        ox, oy, oz = d.site_xpos[self._obj_site].tolist()
        gvx, gvy, gvz = gvx * dt, gvy * dt, gvz * dt
        f1, f2 = d.qvel[self._finger_qvel].tolist()
        obs = np.array([
            gx, gy, gz, ox, oy, oz, ox - gx, oy - gy, oz - gz,
            *d.qpos[self._finger_qpos].tolist(),
            *_mat2euler_list(d.site_xmat[self._obj_site]),
            ovx * dt - gvx, ovy * dt - gvy, ovz * dt - gvz,
            orx * dt, ory * dt, orz * dt,
            gvx, gvy, gvz, f1 * dt, f2 * dt,
        ])
        return {
            "observation": obs,
            "achieved_goal": np.array([ox, oy, oz]),
            "desired_goal": self.goal.copy(),
        }

    def generate_mujoco_observations(self) -> tuple[NDArray[np.float64], ...]:
        m, d, dt = self.model, self.data, self._dt
        grip_pos = d.site_xpos[self._grip_site].copy()
        mujoco.mj_jacSite(m, d, self._jac_grip, None, self._grip_site)
        grip_velp = (self._jac_grip @ d.qvel) * dt
        object_pos = d.site_xpos[self._obj_site].copy()
        object_rot = np.array(_mat2euler_list(d.site_xmat[self._obj_site]))
        mujoco.mj_jacSite(m, d, self._jacp_obj, self._jacr_obj, self._obj_site)
        object_velp = (self._jacp_obj @ d.qvel) * dt - grip_velp
        object_velr = (self._jacr_obj @ d.qvel) * dt
        object_rel_pos = object_pos - grip_pos
        gripper_state = d.qpos[self._finger_qpos]
        gripper_vel = d.qvel[self._finger_qvel] * dt
        return (grip_pos, object_pos, object_rel_pos, gripper_state, object_rot, object_velp,
                object_velr, grip_velp, gripper_vel)
