"""The Fetch push and pick-and-place tasks as the paper trains and evaluates them.

These are Gymnasium-Robotics' ``FetchPush-v4`` and ``FetchPickAndPlace-v4`` with two
changes and nothing else (the model also carries three contact sensors, which do not act
on the simulation):

* **The paper's dense reward** (eq. ``reward``)::

      r_t = -d1 - d2 + 2 * 1{d2 <= delta},   d1 = |p_ee - p_obj|,  d2 = |p_obj - g|,

  with delta = 0.05 m; an episode step is a success when d2 <= delta. ``d1`` does not
  depend on the goal, so hindsight relabelling stays exact: ``info["d1"]`` carries it and
  :meth:`FastFetchMixin.compute_reward` reads it back (batched too).
* **Speed.** Stock Gymnasium-Robotics resolves every body, site and joint by name on each
  step (``mj_name2id`` and Python loops over joints and equality constraints); that is about
  a third of a step. Here the addresses are resolved once, at construction, the
  observation is built from them in Python floats, and contact is sensed in C (below). It
  is the same observation (same MuJoCo calls, same arithmetic): ``tests/test_envs.py``
  checks equality with the stock task to 1e-12 and ``benchmarks/env_step.py`` measures
  the speed-up.

``info`` also carries the signals the ES-DRL supervisor switches on, read from MuJoCo's
contact list:

* ``contact``: some gripper geom (any geom of the ``robot0:gripper_link`` subtree: palm,
  fingers) touched the block at **any** of the step's 20 physics substeps; ``grasp``: both
  fingers touched it at the same substep. A control step is 40 ms, long enough for a fast
  gripper to strike the block and bounce off between two end-of-step readings. Measured on
  E1 (``push-friction-patches``) with the shipped push policy, seeds 0-9, first 60 steps:
  the first touch comes at step 7-8, the end-of-step reading first fires at step 8-14;
  104 steps touch the block at some substep, 57 at the end of the step.
* ``contact_end``, ``grasp_end``: the same conditions read once, after the step (what
  ``contact``/``grasp`` meant before).
* ``unstable``: MuJoCo reported a bad simulation state during the step (its warning
  counters for bad qpos/qvel/qacc moved, or it reset the state: ``data.time`` is not
  ``time + 0.04``) or qpos/qvel are not finite. The step then returns ``terminated=True``:
  the state is not a continuation of the episode (MuJoCo's auto-reset teleports the block),
  so nothing after it, nor a bootstrapped value from it, means anything. ``False`` on every
  normal step.

**How contact is sensed** (``contact_sensing``, a keyword of ``gym.make``):

* ``"sensors"`` (default): the model carries three MuJoCo contact sensors
  (:func:`add_contact_sensors`, ``mjSENS_CONTACT`` with data ``found``: gripper subtree vs
  block, each finger vs block), each with a history buffer of one sample per substep. The
  step is a single ``mj_step(nstep=20)`` and reads the 20 samples back: no Python runs
  between substeps. After ``mj_step`` a sample, like the contact list, is the one of the
  substep's *starting* state, so the samples cover substeps 0..19 (0 is the previous
  step's end), exactly what the scan below reads.
* ``"scan"``: the reference implementation, what esdrl did before: 20 calls of
  ``mj_step`` (bit-identical to one ``mj_step(nstep=20)``) with a Python scan of the
  contact list after each, skipped where bounding spheres rule a touch out, and stock's
  full ``mj_forward`` after pinning the fingers. Same flags, same physics bit for bit
  (``tests/test_envs.py`` compares them step for step on scripted pushes and grasps), and
  slower (``benchmarks/env_step.py``).

One caveat on ``"sensors"``: MuJoCo's auto-reset after a diverged substep also clears the
history buffers, so on an ``unstable`` step whose state MuJoCo reset *after* substep 0,
``contact``/``grasp`` cover only the substeps after the reset (the scan also read the
ones before). Such a step terminates and its state is meaningless either way.

What the step leaves in ``env.unwrapped.data``: after a push step (fingers pinned) the
poses, the Jacobian inputs (``mj_kinematics``, ``mj_comPos``), the contact list and the
contact sensors are those of the final state, while forces and accelerations are those
of the last substep (``"scan"`` runs a full ``mj_forward``); after a pick-and-place step
everything is the last substep's, as stock leaves it. Neither affects the physics: the
next ``mj_step`` recomputes all of it from the state.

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

import contextlib
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

# gymnasium_robotics prints a notice about its Adroit hand tasks to stderr on import; esdrl
# uses none of them, so keep it off every esdrl command's output.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from gymnasium_robotics.envs.fetch.push import MujocoFetchPushEnv

__all__ = [
    "CONTACT_SENSING",
    "CONTACT_SENSORS",
    "SUCCESS_DISTANCE",
    "FastFetchMixin",
    "FetchPickAndPlaceEnv",
    "FetchPushEnv",
    "add_contact_sensors",
    "distance",
    "paper_reward",
]

#: delta in eq. (reward): the block is at the goal when d2 <= delta (metres).
SUCCESS_DISTANCE = 0.05

_GRIPPER_BODY = "robot0:gripper_link"
_FINGER_GEOMS = ("robot0:l_gripper_finger_link", "robot0:r_gripper_finger_link")
_FINGER_JOINTS = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")
_BLOCK_GEOM = "object0"

#: The ways a task senses contact (module docstring); the first is the default.
CONTACT_SENSING = ("sensors", "scan")
#: Names of the contact sensors :func:`add_contact_sensors` adds: gripper subtree vs block,
#: left finger vs block, right finger vs block.
CONTACT_SENSORS = ("esdrl:gripper_block", "esdrl:l_finger_block", "esdrl:r_finger_block")


def add_contact_sensors(spec: mujoco.MjSpec, nsample: int) -> None:
    """Adds the three contact sensors of :data:`CONTACT_SENSORS` to a Fetch model's spec.

    Each is an ``mjSENS_CONTACT`` sensor reporting only ``found`` (the number of matching
    contacts in ``data.contact``, one slot, no force computed) against the block geom
    ``object0``: the first matches any geom of the ``robot0:gripper_link`` subtree, the
    others one finger geom each. ``nsample`` is the length of each sensor's history buffer:
    ``mj_step`` appends one sample per substep, so ``nsample = n_substeps`` holds a whole
    env step. Sensors do not act on the simulation: the physics is the same bit for bit.
    """
    obj = mujoco.mjtObj
    found = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
    sensed = ((obj.mjOBJ_XBODY, _GRIPPER_BODY), (obj.mjOBJ_GEOM, _FINGER_GEOMS[0]),
              (obj.mjOBJ_GEOM, _FINGER_GEOMS[1]))
    for name, (objtype, objname) in zip(CONTACT_SENSORS, sensed, strict=True):
        spec.add_sensor(
            name=name, type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=objtype, objname=objname,
            reftype=obj.mjOBJ_GEOM, refname=_BLOCK_GEOM,
            intprm=[found, 0, 1],  # data fields, reduce: none, one slot
            nsample=nsample,
        )


def _contact_sensor_ids(model: mujoco.MjModel) -> list[int] | None:
    """Ids of the :data:`CONTACT_SENSORS` in ``model``, or None if it has none of them."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, n) for n in CONTACT_SENSORS]
    if all(i < 0 for i in ids):
        return None
    if any(i < 0 for i in ids):
        raise ValueError(f"the model has some of the contact sensors {CONTACT_SENSORS} but "
                         f"not all (ids {ids}); add them with add_contact_sensors")
    return ids


def _check_contact_sensing(value: Any) -> str:
    if value not in CONTACT_SENSING:
        raise ValueError(f"contact_sensing must be one of {list(CONTACT_SENSING)}, got {value!r}")
    return str(value)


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


def _distance3(a: Sequence[float], b: Sequence[float]) -> float:
    """:func:`distance` of two 3-vectors of Python floats: the same float operations in
    the same order (IEEE products, sums and a correctly rounded sqrt), so the same bits."""
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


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
#: A time before any sample (s): written into the sensors' history before each step.
_LONG_AGO = -1e300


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


def _mat2euler(xmat: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_mat2euler_list` as an array."""
    return np.array(_mat2euler_list(xmat))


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
    fullpath: str
    initial_qpos: Any  # stock: a dict of joint values, then the settled qpos array
    initial_qvel: NDArray[np.float64]
    initial_time: float
    width: int
    height: int
    _utils: Any
    _model_names: Any
    #: How contact is sensed (module docstring), set before the stock constructor runs.
    contact_sensing: str = CONTACT_SENSING[0]

    # -- model construction ---------------------------------------------------------------
    def _initialize_simulation(self) -> None:
        """Stock ``MujocoRobotEnv._initialize_simulation``, compiled from an ``MjSpec`` so
        that a scenario's edits (:meth:`_edit_spec`) and the contact sensors go in first.
        The stock setup then runs on the compiled model (it edits ``model.eq_data``)."""
        spec = mujoco.MjSpec.from_file(self.fullpath)
        self._edit_spec(spec)
        if self.contact_sensing == "sensors":
            add_contact_sensors(spec, self.n_substeps)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._model_names = self._utils.MujocoModelNames(self.model)
        self.model.vis.global_.offwidth = self.width
        self.model.vis.global_.offheight = self.height
        self._env_setup(initial_qpos=self._setup_qpos())  # type: ignore[attr-defined]
        self.initial_time = self.data.time
        self.initial_qpos = np.copy(self.data.qpos)
        self.initial_qvel = np.copy(self.data.qvel)
        self._cache_addresses()

    def _edit_spec(self, spec: mujoco.MjSpec) -> None:
        """Edits the model before it is compiled (a scenario's table); nothing here."""

    def _setup_qpos(self) -> Any:
        """The joint values the stock setup settles the robot and block from."""
        return self.initial_qpos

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
        # The contact sensors' history buffers (layout per sensor: user slot, cursor,
        # nsample times, nsample values; MuJoCo's mju_historyInsert).
        ids = _contact_sensor_ids(m)
        self._sensor_adr: list[int] | None = None
        if ids is not None:
            n = self.n_substeps
            bad = [i for i in ids if tuple(m.sensor_history[i]) != (n, 0) or m.sensor_dim[i] != 1]
            if bad:
                raise ValueError(
                    f"contact sensors {[CONTACT_SENSORS[ids.index(i)] for i in bad]} need a "
                    f"history of n_substeps={n} samples of one value each, got "
                    f"{m.sensor_history[bad].tolist()} (add them with add_contact_sensors)"
                )
            adr = [int(m.sensor_historyadr[i]) for i in ids]
            self._sensor_adr = [int(m.sensor_adr[i]) for i in ids]
            self._hist_times = np.concatenate([np.arange(a + 2, a + 2 + n) for a in adr])
            self._hist_found = np.stack([np.arange(a + 2 + n, a + 2 + 2 * n) for a in adr])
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
            m, d = self.model, self.data
            d.qpos[self._pinned_qpos] = 0.0
            if self._sensor_adr is None:
                mujoco.mj_forward(m, d)  # stock's callback, kept as the reference
                return
            # Of mj_forward, what the observation (poses, Jacobians), the next action
            # (gripper pose) and the end-of-step contact reading use; the next mj_step
            # recomputes everything from the state, so the physics is unchanged.
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_collision(m, d)
            mujoco.mj_sensorAcc(m, d)  # the contact sensors' stage

    def _get_obs(self) -> dict[str, NDArray[np.float64]]:
        """Stock ``_get_obs`` (fetch_env.py) from the cached addresses, in Python floats.

        The same float operations as stock's observation (and as
        :meth:`generate_mujoco_observations`, what ``contact_sensing="scan"`` still builds it
        from), bit for bit: the Jacobian products are the same 3 x nv matrix-vector products
        (one stacked 9 x nv product rounds differently), every other operation is an
        elementwise IEEE one, and Python floats skip numpy's per-call overhead on 3-vectors.
        """
        if not hasattr(self, "_grip_site"):
            self._cache_addresses()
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
        """The step's physics, one ``mj_step(nstep=n_substeps)`` as stock, and the contact
        sensors' samples of its substeps. Returns (contact at some substep, grasp at some
        substep, unstable). Without the sensors (``contact_sensing="scan"``):
        :meth:`_simulate_scan`."""
        if self._sensor_adr is None:
            return self._simulate_scan()
        m, d = self.model, self.data
        t_end = d.time + self.n_substeps * m.opt.timestep
        warnings = d.warning.number[_BAD_STATE_WARNINGS].tolist()
        history = d.history
        # Every stored sample older than the step: each substep then appends (the buffer
        # keeps samples in time order, and a reset or a restored state can move time back),
        # so after the step the n_substeps slots hold exactly this step's samples, in the
        # same slots for the three sensors (their cursors move together).
        history[self._hist_times] = _LONG_AGO
        mujoco.mj_step(m, d, nstep=self.n_substeps)
        gripper, left, right = history[self._hist_found].tolist()
        contact = any(gripper)
        grasp = any(map(min, left, right))  # both fingers at the same substep
        unstable = (
            abs(d.time - t_end) > 0.5 * m.opt.timestep  # MuJoCo reset the state mid-step
            or warnings != d.warning.number[_BAD_STATE_WARNINGS].tolist()
            or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
        )
        return contact, grasp, unstable

    def _simulate_scan(self) -> tuple[bool, bool, bool]:
        """The reference: ``n_substeps`` calls of ``mj_step`` (bit-identical to stock's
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
        ee = obs["observation"][:3].tolist()
        obj, g = obs["achieved_goal"].tolist(), obs["desired_goal"].tolist()
        d1, d2 = _distance3(ee, obj), _distance3(obj, g)
        if self._sensor_adr is None:
            contact_end, grasp_end = self._scan_contacts()
        else:  # the sensors as last computed, with the contact list (mj_forward, mj_step)
            gripper, left, right = self.data.sensordata[self._sensor_adr].tolist()
            contact_end, grasp_end = gripper > 0, left > 0 and right > 0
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
        if action.dtype.kind != "f":  # not a floating type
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
        # np.clip's result (dtype included) without its Python layers; no NaN gets here.
        space = self.action_space
        action = np.minimum(np.maximum(action, space.low), space.high)
        self._set_action(action)
        contact, grasp, unstable = self._simulate()
        self._step_callback()
        if self.render_mode == "human":
            self.render()  # type: ignore[attr-defined]
        obs = self._get_obs()  # type: ignore[attr-defined]
        info = self._step_info(obs, (contact, grasp))
        info["unstable"] = unstable
        d1, d2 = info["d1"], info["d2"]
        reward = -d1 - d2 + (2.0 if d2 <= SUCCESS_DISTANCE else 0.0)  # paper_reward, scalar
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

    def __init__(self, *, contact_sensing: str = CONTACT_SENSING[0], **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        _check_render_mode(kwargs)
        self.contact_sensing = _check_contact_sensing(contact_sensing)
        super().__init__(reward_type="dense", **kwargs)
        EzPickle.__init__(self, contact_sensing=contact_sensing, **kwargs)


class FetchPickAndPlaceEnv(FastFetchMixin, MujocoFetchPickAndPlaceEnv):  # type: ignore[misc]
    """``FetchPickAndPlace-v4`` with the paper's reward, cached addresses and contact/grasp
    sensing. Half of the goals are in the air (up to 0.45 m above the table), as stock."""

    def __init__(self, *, contact_sensing: str = CONTACT_SENSING[0], **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        _check_render_mode(kwargs)
        self.contact_sensing = _check_contact_sensing(contact_sensing)
        super().__init__(reward_type="dense", **kwargs)
        EzPickle.__init__(self, contact_sensing=contact_sensing, **kwargs)
