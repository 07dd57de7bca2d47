"""Contact sensing for the Fetch tasks: the step's substeps and what touched the block.

``info`` carries the signals the ES-DRL supervisor switches on, read from MuJoCo's contact
list:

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
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["CONTACT_SENSING", "CONTACT_SENSORS", "ContactSensing", "add_contact_sensors",
           "subtree_geoms", "touching"]

_GRIPPER_BODY = "robot0:gripper_link"
_FINGER_GEOMS = ("robot0:l_gripper_finger_link", "robot0:r_gripper_finger_link")
_FINGER_JOINTS = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint")
_BLOCK_GEOM = "object0"

#: The ways a task senses contact (module docstring); the first is the default.
CONTACT_SENSING = ("sensors", "scan")
#: Names of the contact sensors :func:`add_contact_sensors` adds: gripper subtree vs block,
#: left finger vs block, right finger vs block.
CONTACT_SENSORS = ("esdrl:gripper_block", "esdrl:l_finger_block", "esdrl:r_finger_block")
#: MuJoCo's warnings for a diverged state (it resets the simulation on a bad qacc).
_BAD_STATE_WARNINGS = [int(w) for w in (mujoco.mjtWarning.mjWARN_BADQPOS,
                                         mujoco.mjtWarning.mjWARN_BADQVEL,
                                         mujoco.mjtWarning.mjWARN_BADQACC)]
#: A time before any sample (s): written into the sensors' history before each step.
_LONG_AGO = -1e300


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


def subtree_geoms(model: mujoco.MjModel, root: int) -> NDArray[np.int64]:
    """Ids of the geoms on body ``root``'s kinematic subtree (the gripper: palm, fingers)."""
    in_subtree = np.zeros(model.nbody, dtype=bool)
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root:
            a = model.body_parentid[a]
        in_subtree[b] = a == root
    return np.flatnonzero(in_subtree[model.geom_bodyid])


def touching(data: mujoco.MjData, obj_geom: int, gripper: set[int],
             fingers: set[int]) -> tuple[bool, bool]:
    """(contact, grasp) in ``data``'s active contact list: some geom of ``gripper`` touches
    geom ``obj_geom``; every geom of ``fingers`` does."""
    contact = False
    seen: set[int] = set()
    # A Python loop over ~15 pairs beats a dozen numpy calls on arrays this small.
    for g1, g2 in data.contact.geom.tolist():
        if g1 == obj_geom:
            other = g2
        elif g2 == obj_geom:
            other = g1
        else:
            continue
        if other in gripper:
            contact = True
            seen.add(other)
    return contact, fingers <= seen


class ContactSensing:
    """The step's substeps, and whether the gripper touched and grasped the block in them.
    Mixed into :class:`~esdrl.envs.fetch.FastFetchMixin`, which calls :meth:`_cache_contact`;
    ``_sensor_adr`` is None without the contact sensors (``contact_sensing="scan"``)."""

    model: mujoco.MjModel
    data: mujoco.MjData
    n_substeps: int
    #: How contact is sensed (module docstring), set before the stock constructor runs.
    contact_sensing: str = CONTACT_SENSING[0]

    def _cache_contact(self) -> None:
        m = self.model
        obj = mujoco.mjtObj
        self._obj_geom = mujoco.mj_name2id(m, obj.mjOBJ_GEOM, _BLOCK_GEOM)
        self._finger_geoms = np.array(
            [mujoco.mj_name2id(m, obj.mjOBJ_GEOM, n) for n in _FINGER_GEOMS], dtype=np.int64
        )
        # Every geom on the gripper's kinematic subtree (palm, fingers) counts as gripper.
        root = mujoco.mj_name2id(m, obj.mjOBJ_BODY, _GRIPPER_BODY)
        gripper_geoms = subtree_geoms(m, root)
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

    def contact_state(self) -> tuple[bool, bool]:
        """(contact, grasp) now: any gripper geom touches the block; both fingers touch it.

        Read from MuJoCo's active contact list (``data.contact[:ncon]``); a contact within
        the geoms' margin is active and counts.
        """
        return touching(self.data, self._obj_geom, self._gripper_geom_set, self._finger_set)

    def _contact_end(self) -> tuple[bool, bool]:
        """(contact, grasp) in the state the step ended in."""
        if self._sensor_adr is None:
            return self.contact_state()
        # The sensors as last computed, with the contact list (mj_forward, mj_step).
        gripper, left, right = self.data.sensordata[self._sensor_adr].tolist()
        return gripper > 0, left > 0 and right > 0

    def _simulate(self) -> tuple[bool, bool, bool]:
        """The step's physics, ``n_substeps`` substeps as stock's one
        ``mj_step(nstep=n_substeps)``, sensed or scanned (module docstring). Returns
        (contact at some substep, grasp at some substep, unstable)."""
        m, d = self.model, self.data
        t_end = d.time + self.n_substeps * m.opt.timestep
        warnings = d.warning.number[_BAD_STATE_WARNINGS].tolist()
        scan = self._sensor_adr is None
        contact, grasp = self._substeps_scan() if scan else self._substeps_sensors()
        unstable = (
            abs(d.time - t_end) > 0.5 * m.opt.timestep  # MuJoCo reset the state mid-step
            or warnings != d.warning.number[_BAD_STATE_WARNINGS].tolist()
            or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all())
        )
        return contact, grasp, unstable

    def _substeps_sensors(self) -> tuple[bool, bool]:
        """One ``mj_step(nstep=n_substeps)`` and the contact sensors' samples of it."""
        history = self.data.history
        # Every stored sample older than the step: each substep then appends (the buffer
        # keeps samples in time order, and a reset or a restored state can move time back),
        # so after the step the n_substeps slots hold exactly this step's samples, in the
        # same slots for the three sensors (their cursors move together).
        history[self._hist_times] = _LONG_AGO
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        gripper, left, right = history[self._hist_found].tolist()
        return any(gripper), any(map(min, left, right))  # grasp: both fingers, same substep

    def _substeps_scan(self) -> tuple[bool, bool]:
        """The reference: ``n_substeps`` calls of ``mj_step`` (bit-identical to stock's
        single ``mj_step(nstep=n_substeps)``), scanning the contact list after each.

        After ``mj_step`` the contact list is the one of the substep's starting state, so
        the scans cover substeps 0..n-1 (0 is the previous step's end); the end state is
        read by :meth:`_contact_end`. The scan stops once a grasp (which implies contact)
        is seen.
        """
        m, d = self.model, self.data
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
                    c, grasp = self.contact_state()
                    contact = contact or c
                    break
        return contact, grasp
