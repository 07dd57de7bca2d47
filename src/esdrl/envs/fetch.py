"""The Fetch push and pick-and-place tasks as the paper trains and evaluates them.

Gymnasium-Robotics' ``FetchPush-v4`` and ``FetchPickAndPlace-v4`` with two changes and
nothing else (the model also carries three contact sensors, which do not act on the
simulation): **the paper's dense reward**, eq. (reward) (:mod:`esdrl.envs.reward`), and
**speed**: the addresses are resolved once, the stock observation is built from them in
Python floats (:mod:`esdrl.envs.observation`) and contact is sensed in C
(:mod:`esdrl.envs.contact`, which also says what ``info``'s contact flags and
``unstable`` are: an unstable step terminates). ``benchmarks/env_step.py`` measures it.

Action: 4 values in [-1, 1]: dx, dy, dz of the gripper (scaled by 0.05 m), and the finger
command (ignored in push, where the fingers are pinned closed). One env step is
20 x 2 ms = 0.04 s of simulated time. A non-finite action is rejected with a
``ValueError`` (MuJoCo would otherwise reset the simulation silently).

What the step leaves in ``env.unwrapped.data``: after a push step (fingers pinned) the
poses, the Jacobian inputs (``mj_kinematics``, ``mj_comPos``), the contact list and the
contact sensors are those of the final state, while forces and accelerations are those
of the last substep (``"scan"`` runs a full ``mj_forward``); after a pick-and-place step
everything is the last substep's, as stock leaves it. Neither affects the physics: the
next ``mj_step`` recomputes all of it from the state.

This module is not the place for distribution shifts: those are in
:mod:`esdrl.envs.scenarios` and :mod:`esdrl.envs.wrappers`.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from esdrl.envs.contact import (
    _FINGER_JOINTS,
    CONTACT_SENSING,
    ContactSensing,
    add_contact_sensors,
)
from esdrl.envs.observation import CachedObservation
from esdrl.envs.reward import SUCCESS_DISTANCE, _distance3, hindsight_reward

# gymnasium_robotics prints a notice about its Adroit hand tasks to stderr on import; esdrl
# uses none of them, so keep it off every esdrl command's output.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from gymnasium_robotics.envs.fetch.push import MujocoFetchPushEnv

__all__ = ["FastFetchMixin", "FetchPickAndPlaceEnv", "FetchPushEnv"]

#: Stock Fetch metadata's render modes (``None``: no rendering).
RENDER_MODES = (None, "human", "rgb_array")


class FastFetchMixin(ContactSensing, CachedObservation):
    """Cached-address observation, the paper's reward and contact sensing for Fetch tasks.

    Mixed in before a Gymnasium-Robotics ``MujocoFetch*Env``; it overrides only the
    per-step methods and leaves reset sampling, rendering and the spaces to the stock class.
    Keyword arguments: ``contact_sensing`` (:data:`~esdrl.envs.contact.CONTACT_SENSING`),
    the rest go to the stock task (``reward_type`` is always the paper's).
    """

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

    def __init__(self, *, contact_sensing: str = CONTACT_SENSING[0], **kwargs: Any) -> None:
        kwargs.pop("reward_type", None)
        if (mode := kwargs.get("render_mode")) not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {list(RENDER_MODES)}, got {mode!r}")
        if contact_sensing not in CONTACT_SENSING:
            raise ValueError(f"contact_sensing must be one of {list(CONTACT_SENSING)}, got "
                             f"{contact_sensing!r}")
        self.contact_sensing = str(contact_sensing)
        super().__init__(reward_type="dense", **kwargs)  # type: ignore[call-arg]
        EzPickle.__init__(self, contact_sensing=contact_sensing, **kwargs)  # type: ignore[arg-type]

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
        """Resolves the observation's, the contact sensing's and the action's addresses."""
        self._cache_observation()
        self._cache_contact()
        m = self.model
        self._pinned_qpos = np.array([
            m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
            for n in _FINGER_JOINTS
        ])
        # The mocap weld (stock: reset_mocap2body_xpos), and position actuators' joints.
        weld = int(np.flatnonzero(m.eq_type == mujoco.mjtEq.mjEQ_WELD)[0])
        b1, b2 = int(m.eq_obj1id[weld]), int(m.eq_obj2id[weld])
        if m.body_mocapid[b1] != -1:
            self._mocap, self._welded_body = int(m.body_mocapid[b1]), b2
        else:
            self._mocap, self._welded_body = int(m.body_mocapid[b2]), b1
        self._act_bias = np.asarray(m.actuator_biastype) != 0
        self._act_qpos = np.asarray(m.jnt_qposadr[m.actuator_trnid[:, 0]])
        self._rot_delta = np.array([1.0, 0.0, 1.0, 0.0])

    # -- RobotEnv hooks, from cached addresses --------------------------------------------
    def _set_action(self, action: NDArray[np.float64]) -> None:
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

    def _step_info(
        self, obs: Mapping[str, NDArray[np.float64]], during: tuple[bool, bool] = (False, False)
    ) -> dict[str, Any]:
        """The step's info; ``during`` is (contact, grasp) seen at the step's substeps."""
        ee = obs["observation"][:3].tolist()
        obj, g = obs["achieved_goal"].tolist(), obs["desired_goal"].tolist()
        d1, d2 = _distance3(ee, obj), _distance3(obj, g)
        contact_end, grasp_end = self._contact_end()
        return {"d1": d1, "d2": d2, "is_success": float(d2 <= SUCCESS_DISTANCE),
                "contact": during[0] or contact_end, "grasp": during[1] or grasp_end,
                "contact_end": contact_end, "grasp_end": grasp_end, "unstable": False}

    # -- Gym API --------------------------------------------------------------------------
    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """:func:`~esdrl.envs.reward.hindsight_reward`: bit for bit the step's reward."""
        return hindsight_reward(achieved_goal, desired_goal, info)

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
            raise ValueError(f"action has shape {action.shape}, expected "
                             f"{self.action_space.shape}")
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
        obs = self._get_obs()
        info = self._step_info(obs, (contact, grasp))
        info["unstable"] = unstable
        d1, d2 = info["d1"], info["d2"]
        reward = -d1 - d2 + (2.0 if d2 <= SUCCESS_DISTANCE else 0.0)  # eq. (reward), scalar
        return obs, reward, unstable, False, info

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


class FetchPickAndPlaceEnv(FastFetchMixin, MujocoFetchPickAndPlaceEnv):  # type: ignore[misc]
    """``FetchPickAndPlace-v4`` with the paper's reward, cached addresses and contact/grasp
    sensing. Half of the goals are in the air (up to 0.45 m above the table), as stock."""
