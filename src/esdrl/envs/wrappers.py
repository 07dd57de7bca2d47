"""Distribution shifts that none of the paper's experiments covers, as Gymnasium wrappers.

Each wrapper does one job and works on any esdrl Fetch task or scenario (and on the stock
Gymnasium-Robotics Fetch tasks):

* :class:`MassScale`: the block is heavier or lighter (mass and inertia times ``scale``).
* :class:`ActuationGain`: the gripper's Cartesian commands are scaled per axis, possibly
  reversed in sign, possibly from some step of the episode on or as a function of time.
* :class:`BlockFriction`: the block slides on the whole table with friction mu: one friction
  patch (:func:`esdrl.envs.friction_patches.add_friction_patches`) over the whole table.
* :class:`GainDrift`: the Cartesian gain drifts during the episode, from 1 to a final value.
* :class:`ActionRotation`: the planar (x, y) command is rotated by a fixed angle (a
  mis-mounted base or a wrongly calibrated frame).
* :class:`GoalBias`: the goal the policy sees is off by a fixed distance (a calibration
  error of the goal's sensor); the task, its reward and ``info["d2"]`` keep the true goal.
* :class:`BlockBias`: the block position the policy sees is off by a fixed distance (a
  camera calibration error); the physics, ``achieved_goal`` and ``info`` stay true.
* :class:`ActionLatency`: the command is applied k steps late (a FIFO of k actions).
* :class:`ActionDeadzone`: Cartesian commands smaller than a width are dropped.
* :class:`ActionBias`: a constant vector is added to the Cartesian command.
* :class:`GripperNoise`: the gripper position the policy sees carries white Gaussian noise,
  its stream seeded from the episode's reset seed; the physics and ``info`` stay true.

* :class:`WorkspaceGuard`: the commanded gripper position is kept inside the arm's
  workspace box (:data:`WORKSPACE`), as a real arm's workspace and joint limits would keep
  it; every experiment episode runs under it, whatever the controller.

The two bias wrappers draw the bias's direction in the table plane once per episode, from
the episode's generator (``self.np_random`` after ``reset(seed=...)``), so a seed repeats it.
:class:`GripperNoise` draws every step, so it keeps a generator of its own (seeded from the
reset seed, :data:`NOISE_STREAM`) and leaves the env's untouched.

Each can change its value between episodes (``set_scale``, ``set_mu``; the gains may be a
function of time), which is what :class:`esdrl.envs.randomize.DomainRandomization` uses.

This module is not for the paper's scenarios themselves (friction patches, moving goals):
those are environments in :mod:`esdrl.envs.scenarios`.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from numpy.typing import NDArray

from esdrl.envs.scenario_base import ReachBox

__all__ = [
    "NOISE_STREAM",
    "WORKSPACE",
    "ActionBias",
    "ActionDeadzone",
    "ActionLatency",
    "ActionRotation",
    "ActuationGain",
    "BlockBias",
    "BlockFriction",
    "GainDrift",
    "GoalBias",
    "GripperNoise",
    "MassScale",
    "WorkspaceGuard",
]

Gains = Sequence[float] | NDArray[np.floating[Any]]


class MassScale(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Multiplies the block's mass by ``scale`` (kg/kg), from construction until ``close``.

    The body's rotational inertia is scaled by the same factor (the block stays a box of
    uniform density) and MuJoCo's mass-dependent constants are recomputed
    (``mj_setConst``, on scratch data, so the episode's state is untouched). The stock
    block weighs 2 kg. ``close`` restores the original mass, inertia and constants.

    >>> import esdrl, gymnasium as gym
    >>> env = MassScale(gym.make("esdrl/FetchPush-v0"), 2.5)
    >>> round(float(env.unwrapped.model.body("object0").mass[0]), 6)
    5.0
    >>> env.close()
    """

    def __init__(self, env: gym.Env[Any, Any], scale: float, *, body: str = "object0") -> None:
        _check_scale(scale)
        gym.utils.RecordConstructorArgs.__init__(self, scale=scale, body=body)
        super().__init__(env)
        model: mujoco.MjModel = env.unwrapped.model  # type: ignore[attr-defined]
        self._model = model
        self._body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if self._body < 0:
            raise ValueError(f"body={body!r}: no such body in the model")
        self.scale = float(scale)
        self._mass0 = float(model.body_mass[self._body])
        self._inertia0 = model.body_inertia[self._body].copy()
        self._set(self._mass0 * self.scale, self._inertia0 * self.scale)
        self._restored = False

    def set_scale(self, scale: float) -> None:
        """Change the scale (of the original mass) between episodes, e.g. per episode in
        :class:`esdrl.envs.randomize.DomainRandomization`."""
        _check_scale(scale)
        self.scale = float(scale)
        self._set(self._mass0 * self.scale, self._inertia0 * self.scale)

    def _set(self, mass: float, inertia: NDArray[np.float64]) -> None:
        self._model.body_mass[self._body] = mass
        self._model.body_inertia[self._body] = inertia
        # Subtree masses and the constraint solver's inverse weights depend on body_mass.
        mujoco.mj_setConst(self._model, mujoco.MjData(self._model))

    def close(self) -> None:
        if not self._restored:
            self._set(self._mass0, self._inertia0)
            self._restored = True
        super().close()


class ActuationGain(
    gym.ActionWrapper[Any, NDArray[np.float64], NDArray[Any]], gym.utils.RecordConstructorArgs
):
    """Per-axis gains on the gripper's Cartesian commands (action channels 0-2).

    ``a'[i] = g[i](t) * a[i]`` for i = 0, 1, 2 (dx, dy, dz; one unit commands 0.05 m of
    gripper motion per step); the finger command a[3] is left alone. The result is clipped
    to the action space, as the env would. A negative gain reverses that axis; a gain in
    (0, 1) weakens it (gains > 1 saturate at full-scale commands).

    Args:
        env: any Fetch task with the 4-channel action.
        gains: three dimensionless gains, or a callable ``t -> three gains``, where t is
            the number of steps already taken in the episode (0 for the first action).
        switch_step: if given, the gains apply from step ``switch_step`` of each episode
            (actions with t >= switch_step) and the identity before: a mid-episode change
            of the actuation.

    >>> import esdrl, gymnasium as gym
    >>> env = ActuationGain(gym.make("esdrl/FetchPush-v0"), (-1.0, 1.0, 0.5), switch_step=10)
    >>> _ = env.reset(seed=0)
    >>> env.action(np.array([0.4, 0.4, 0.4, 0.0])).tolist()  # t = 0: identity
    [0.4, 0.4, 0.4, 0.0]
    >>> env.gains_at(10).tolist()
    [-1.0, 1.0, 0.5]
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        gains: Gains | Callable[[int], Gains],
        *,
        switch_step: int | None = None,
    ) -> None:
        if callable(gains):
            self._gain_fn: Callable[[int], Gains] | None = gains
            self._gains = np.ones(3)
        else:
            self._gain_fn = None
            self._gains = _check_gains("gains", gains)
        _check_switch_step(switch_step)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1 or space.shape[0] < 3:
            raise ValueError(f"env's action space must be a Box vector of >= 3, got {space}")
        gym.utils.RecordConstructorArgs.__init__(self, gains=gains, switch_step=switch_step)
        super().__init__(env)
        self.switch_step = None if switch_step is None else int(switch_step)
        self._low = np.asarray(space.low, dtype=np.float64)
        self._high = np.asarray(space.high, dtype=np.float64)
        self._t = 0

    def gains_at(self, t: int) -> NDArray[np.float64]:
        """The gains on channels 0-2 for the action at step t of an episode."""
        if self.switch_step is not None and t < self.switch_step:
            return np.ones(3)
        if self._gain_fn is not None:
            return _check_gains(f"gains({t})", self._gain_fn(t))
        return self._gains

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._t = 0
        return super().reset(seed=seed, options=options)

    def action(self, action: NDArray[Any]) -> NDArray[np.float64]:
        a = np.array(action, dtype=np.float64)  # a copy: the caller's action is unchanged
        a[:3] *= self.gains_at(self._t)
        self._t += 1  # action() runs once per step
        return np.clip(a, self._low, self._high)


class BlockFriction(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """The block slides on the whole table with friction ``mu`` (dimensionless).

    At construction the env's model is rebuilt once, from its own XML, with one friction
    patch spanning the table (:func:`esdrl.envs.friction_patches.add_friction_patches`): a
    box felt by the block only, with ``priority=1`` so the contact takes the patch's
    friction ``[mu, 0.005, 0.0001]`` (not the max with the block's) and its ``solimp``,
    stiffened above mu = 1 by :func:`~esdrl.envs.friction_patches.patch_solimp` (the block
    rests within 0.42 mm of its mu = 1 height over
    :data:`~esdrl.envs.friction_patches.MU_RANGE`, 0.1-10; other values are a
    ``ValueError``). The robot keeps the stock table box, so its contacts with the table
    are stock (measured: a gripper dragged along the table ends where it does in the plain
    env), and so are its contacts with the block. The simulation state is carried over and
    the env's cached addresses and renderer are rebuilt (an esdrl task's contact sensors,
    :func:`esdrl.envs.contact.add_contact_sensors`, are added to the rebuilt model too); the
    original model is not changed.
    :meth:`set_mu` sets the patch between episodes. With mu = 1 the task is the stock one to
    1e-9 (the patch tests of ``tests/test_scenarios.py``), not bit for bit.

    Needs a stock Fetch table (one box, body ``table0``); a friction-patch scenario already
    has patches and is refused.

    >>> import esdrl, gymnasium as gym
    >>> env = BlockFriction(gym.make("esdrl/FetchPush-v0"), 0.5)
    >>> env.set_mu(3.0)
    >>> round(float(env.unwrapped.model.geom_friction[env.patch_geom, 0]), 6)
    3.0
    """

    def __init__(self, env: gym.Env[Any, Any], mu: float) -> None:
        from esdrl.envs.contact import _contact_sensor_ids, add_contact_sensors
        from esdrl.envs.friction_patches import add_friction_patches
        from esdrl.envs.scenario_base import TABLE_X

        gym.utils.RecordConstructorArgs.__init__(self, mu=mu)
        super().__init__(env)
        u: Any = env.unwrapped
        old_m, old_d = u.model, u.data
        if mujoco.mj_name2id(old_m, mujoco.mjtObj.mjOBJ_GEOM, "table0:patch0") >= 0:
            raise ValueError("BlockFriction needs the stock Fetch table; this env already has "
                             "friction patches (table0:patch0)")
        spec = mujoco.MjSpec.from_file(u.fullpath)
        (name,) = add_friction_patches(spec, [1.0], TABLE_X)
        sensors = _contact_sensor_ids(old_m)
        if sensors is not None:  # an esdrl task that senses contact with sensors keeps them
            add_contact_sensors(spec, int(old_m.sensor_history[sensors[0], 0]))
        model = spec.compile()
        data = mujoco.MjData(model)
        # Same joints, actuators and mocap bodies (the patch adds geoms and a static body).
        data.time = old_d.time
        for field in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat"):
            getattr(data, field)[:] = getattr(old_d, field)
        # The stock setup edits the model once: the mocap weld's relative pose
        # (reset_mocap_welds); the equality constraints are unchanged by the patch.
        model.eq_data[:] = old_m.eq_data
        model.vis.global_.offwidth = old_m.vis.global_.offwidth
        model.vis.global_.offheight = old_m.vis.global_.offheight
        u.model, u.data = model, data
        u._model_names = u._utils.MujocoModelNames(model)
        renderer = getattr(u, "mujoco_renderer", None)
        if renderer is not None:
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            renderer.close()
            u.mujoco_renderer = MujocoRenderer(model, data, renderer.default_cam_config,
                                               width=renderer.width, height=renderer.height)
        if hasattr(u, "_cache_addresses"):
            u._cache_addresses()  # esdrl's Fetch tasks resolve addresses once
        mujoco.mj_forward(model, data)
        self._model = model
        self.patch_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        self._solimp0 = model.geom_solimp[self.patch_geom].tolist()
        self.mu = math.nan
        self.set_mu(mu)

    def set_mu(self, mu: float) -> None:
        """Change the friction between episodes (the next step feels it)."""
        from esdrl.envs.friction_patches import MU_RANGE, patch_solimp

        lo, hi = MU_RANGE
        if isinstance(mu, bool) or not isinstance(mu, int | float | np.floating) or not (
            lo <= mu <= hi
        ):
            raise ValueError(
                f"mu={mu!r} is outside the validated friction range [{lo:g}, {hi:g}] "
                "(see esdrl.envs.friction_patches)"
            )
        self.mu = float(mu)
        # What add_friction_patches builds for a patch of friction mu, set in place.
        self._model.geom_friction[self.patch_geom, 0] = self.mu
        self._model.geom_solimp[self.patch_geom] = patch_solimp(self.mu, self._solimp0)


def _check_scale(scale: Any) -> None:
    if isinstance(scale, bool) or not isinstance(scale, int | float | np.floating):
        raise ValueError(f"scale must be a number, got {scale!r}")
    if not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be finite and > 0, got {scale!r}")


def _check_switch_step(switch_step: Any) -> None:
    if switch_step is not None and (
        isinstance(switch_step, bool) or not isinstance(switch_step, int | np.integer)
        or switch_step < 0
    ):
        raise ValueError(f"switch_step must be an integer >= 0 or None, got {switch_step!r}")


def _box_action_space(env: gym.Env[Any, Any], n: int) -> tuple[NDArray[np.float64],
                                                                NDArray[np.float64]]:
    """The bounds of ``env``'s action space, which must be a Box vector of >= ``n``."""
    space = env.action_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1 or space.shape[0] < n:
        raise ValueError(f"env's action space must be a Box vector of >= {n}, got {space}")
    return np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)


def _check_gains(name: str, gains: Any) -> NDArray[np.float64]:
    try:
        g = np.array([float(v) for v in gains], dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be three numbers, got {gains!r}") from err
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"{name} must be three finite numbers, got {gains!r}")
    return g



class GainDrift(ActuationGain):
    """The Cartesian gain drifts linearly from 1 to ``final_gain`` over ``steps`` steps.

    ``g(t) = 1 + (final_gain - 1) * min(t / steps, 1)`` on x, y and z (t = steps already
    taken in the episode), then held: wear, a weakening motor or a payload picked up. The
    finger command is left alone and the result is clipped, as :class:`ActuationGain` does.

    >>> import esdrl, gymnasium as gym
    >>> env = GainDrift(gym.make("esdrl/FetchPush-v0"), 0.2, steps=40)
    >>> [round(float(env.gains_at(t)[0]), 6) for t in (0, 20, 40, 99)]
    [1.0, 0.6, 0.2, 0.2]
    """

    def __init__(self, env: gym.Env[Any, Any], final_gain: float, *, steps: int) -> None:
        if isinstance(final_gain, bool) or not isinstance(final_gain, int | float | np.floating) \
                or not math.isfinite(final_gain):
            raise ValueError(f"final_gain must be a finite number, got {final_gain!r}")
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
            raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
        self.final_gain, self.steps = float(final_gain), int(steps)
        g1, n = self.final_gain, self.steps
        super().__init__(env, lambda t: [1.0 + (g1 - 1.0) * min(t / n, 1.0)] * 3)
        # RecordConstructorArgs: record this wrapper's own arguments, not the lambda.
        gym.utils.RecordConstructorArgs.__init__(self, final_gain=final_gain, steps=steps)


class ActionRotation(
    gym.ActionWrapper[Any, NDArray[np.float64], NDArray[Any]], gym.utils.RecordConstructorArgs
):
    """Rotates the planar command (action channels 0, 1) by ``degrees`` about z.

    ``a'_xy = R(phi) a_xy`` with ``R(phi) = [[cos phi, -sin phi], [sin phi, cos phi]]``,
    then clipped to the action space; z and the fingers are left alone. 90 degrees sends
    a command for +x to +y; 180 degrees is the xy reversal of :class:`ActuationGain`.

    With ``switch_step`` = k the rotation starts mid-episode: ``a'_t = a_t`` (clipped) for
    t < k and ``R(phi) a_t`` from the action at step k on (t = steps already taken in the
    episode, 0 for the first action; re-armed at every reset), a step change of the plant.
    Without it the rotation holds from the first step.

    >>> import esdrl, gymnasium as gym
    >>> env = ActionRotation(gym.make("esdrl/FetchPush-v0"), 90.0)
    >>> np.round(env.action(np.array([0.5, 0.0, 0.2, 1.0])), 6).tolist()
    [0.0, 0.5, 0.2, 1.0]
    """

    def __init__(self, env: gym.Env[Any, Any], degrees: float, *,
                 switch_step: int | None = None) -> None:
        if isinstance(degrees, bool) or not isinstance(degrees, int | float | np.floating) \
                or not math.isfinite(degrees):
            raise ValueError(f"degrees must be a finite number, got {degrees!r}")
        _check_switch_step(switch_step)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1 or space.shape[0] < 2:
            raise ValueError(f"env's action space must be a Box vector of >= 2, got {space}")
        gym.utils.RecordConstructorArgs.__init__(self, degrees=degrees, switch_step=switch_step)
        super().__init__(env)
        self.degrees = float(degrees)
        self.switch_step = None if switch_step is None else int(switch_step)
        phi = math.radians(self.degrees)
        self._rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        self._low = np.asarray(space.low, dtype=np.float64)
        self._high = np.asarray(space.high, dtype=np.float64)
        self._t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._t = 0
        return super().reset(seed=seed, options=options)

    def action(self, action: NDArray[Any]) -> NDArray[np.float64]:
        a = np.array(action, dtype=np.float64)
        if self.switch_step is None or self._t >= self.switch_step:
            a[:2] = self._rot @ a[:2]
        self._t += 1  # action() runs once per step
        return np.clip(a, self._low, self._high)


class _PlanarBias(gym.ObservationWrapper[Any, Any, Any], gym.utils.RecordConstructorArgs):
    """A bias of fixed length ``distance`` (m) in the table plane, its direction drawn per
    episode from the episode's generator; subclasses say what it shifts."""

    def __init__(self, env: gym.Env[Any, Any], distance: float) -> None:
        if isinstance(distance, bool) or not isinstance(distance, int | float | np.floating) \
                or not (math.isfinite(distance) and distance >= 0):
            raise ValueError(f"distance must be a finite number >= 0 (m), got {distance!r}")
        gym.utils.RecordConstructorArgs.__init__(self, distance=distance)
        super().__init__(env)
        self.distance = float(distance)
        self.bias = np.zeros(3)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        phi = float(self.np_random.uniform(0.0, 2.0 * math.pi))
        self.bias = self.distance * np.array([math.cos(phi), math.sin(phi), 0.0])
        info = dict(info)
        info["observation_bias"] = self.bias.copy()
        return self.observation(obs), info


class GoalBias(_PlanarBias):
    """The policy sees the goal ``distance`` metres off, in a direction drawn per episode.

    ``desired_goal`` is replaced by ``g + b`` with ``|b| = distance`` in the table plane;
    the env's reward, ``info["d2"]`` and ``is_success`` keep the true goal g. A policy that
    trusts what it sees ends about ``distance`` from the goal.

    >>> import esdrl, gymnasium as gym
    >>> env = GoalBias(gym.make("esdrl/FetchPush-v0"), 0.04)
    >>> obs, info = env.reset(seed=0)
    >>> true = env.unwrapped._get_obs()["desired_goal"]
    >>> round(float(np.linalg.norm(obs["desired_goal"] - true)), 6)
    0.04
    """

    def observation(self, observation: Any) -> Any:
        out = dict(observation)
        out["desired_goal"] = np.asarray(observation["desired_goal"]) + self.bias
        return out


class BlockBias(_PlanarBias):
    """The policy sees the block ``distance`` metres off, in a direction drawn per episode.

    The block position (``observation[3:6]``) and the block-minus-gripper vector
    (``observation[6:9]``) are shifted by ``b`` (``|b| = distance``, in the table plane);
    ``achieved_goal``, the physics and ``info`` stay true, as an external tracker would
    measure them for the metrics.

    >>> import esdrl, gymnasium as gym
    >>> env = BlockBias(gym.make("esdrl/FetchPush-v0"), 0.03)
    >>> obs, info = env.reset(seed=0)
    >>> round(float(np.linalg.norm(obs["observation"][3:6] - obs["achieved_goal"])), 6)
    0.03
    """

    def observation(self, observation: Any) -> Any:
        out = dict(observation)
        o = np.array(observation["observation"], dtype=np.float64)
        o[3:6] += self.bias
        o[6:9] += self.bias
        out["observation"] = o.astype(np.asarray(observation["observation"]).dtype)
        return out


# -- issue 36's held-out shifts: latency, deadzone, action bias, gripper-position noise -----
def _finite_number(name: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating) \
            or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")
    return float(v)


class ActionLatency(
    gym.ActionWrapper[Any, NDArray[np.float64], NDArray[Any]], gym.utils.RecordConstructorArgs
):
    """The whole command is applied ``steps`` = k steps late: a FIFO of k actions.

    ``a'_t = a_{t-k}`` for t >= k and ``a'_t = 0`` for t < k (t = steps already taken in the
    episode): the first k steps hold the zero action (no Cartesian motion, finger command
    0), what a pipeline that has not delivered a command yet applies; every channel is
    delayed, the fingers' included. The result is clipped to the action space, as the env
    would. ``reset`` empties the FIFO; k = 0 is the identity (clipped).

    >>> import esdrl, gymnasium as gym
    >>> env = ActionLatency(gym.make("esdrl/FetchPush-v0"), 2)
    >>> _ = env.reset(seed=0)
    >>> [env.action(np.full(4, 0.1 * i)).round(6).tolist()[0] for i in (1, 2, 3, 4)]
    [0.0, 0.0, 0.1, 0.2]
    """

    def __init__(self, env: gym.Env[Any, Any], steps: int) -> None:
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        self._low, self._high = _box_action_space(env, 1)
        gym.utils.RecordConstructorArgs.__init__(self, steps=steps)
        super().__init__(env)
        self.steps = int(steps)
        self._fifo: deque[NDArray[np.float64]] = deque()
        self._fill()

    def _fill(self) -> None:
        self._fifo = deque(np.zeros(self._low.shape) for _ in range(self.steps))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._fill()
        return super().reset(seed=seed, options=options)

    def action(self, action: NDArray[Any]) -> NDArray[np.float64]:
        self._fifo.append(np.array(action, dtype=np.float64))  # a copy: the caller's may change
        return np.clip(self._fifo.popleft(), self._low, self._high)  # a_{t-k}


class ActionDeadzone(
    gym.ActionWrapper[Any, NDArray[np.float64], NDArray[Any]], gym.utils.RecordConstructorArgs
):
    """Cartesian commands smaller than ``width`` (action units; 1 commands 0.05 m) are dropped.

    Per axis i = 0, 1, 2 (x, y, z), with w = ``width``:

        a'_i = 0 if |a_i| < w, else a_i                      (default: the rest kept)
        a'_i = 0 if |a_i| < w, else sign(a_i) (|a_i| - w)    (``shift=True``: continuous)

    The default keeps commands at or above the width unchanged (a motor that does not move
    below a threshold); ``shift=True`` subtracts the width (a continuous deadzone, which also
    weakens large commands). The finger command passes; the result is clipped.

    >>> import esdrl, gymnasium as gym
    >>> env = ActionDeadzone(gym.make("esdrl/FetchPush-v0"), 0.2)
    >>> env.action(np.array([0.1, -0.5, 0.2, 0.05])).round(6).tolist()
    [0.0, -0.5, 0.2, 0.05]
    """

    def __init__(self, env: gym.Env[Any, Any], width: float, *, shift: bool = False) -> None:
        w = _finite_number("width", width)
        if not 0.0 <= w < 1.0:
            raise ValueError(f"width must lie in [0, 1) (action units), got {width!r}")
        if not isinstance(shift, bool):
            raise ValueError(f"shift must be True or False, got {shift!r}")
        self._low, self._high = _box_action_space(env, 3)
        gym.utils.RecordConstructorArgs.__init__(self, width=width, shift=shift)
        super().__init__(env)
        self.width, self.shift = w, shift

    def action(self, action: NDArray[Any]) -> NDArray[np.float64]:
        a = np.array(action, dtype=np.float64)
        u = a[:3]
        small = np.abs(u) < self.width
        if self.shift:
            u = np.sign(u) * (np.abs(u) - self.width)
        a[:3] = np.where(small, 0.0, u)
        return np.clip(a, self._low, self._high)


class ActionBias(
    gym.ActionWrapper[Any, NDArray[np.float64], NDArray[Any]], gym.utils.RecordConstructorArgs
):
    """A constant ``bias`` b (three numbers, action units) added to the Cartesian command.

    ``a'_{0:3} = clip(a_{0:3} + b, -1, 1)`` (clipped to the action space), the finger
    command a[3] unchanged: a miscalibrated zero of the velocity command, so a policy
    commanding no motion drifts by 0.05 b m per step. Each |b_i| must be <= 1.

    >>> import esdrl, gymnasium as gym
    >>> env = ActionBias(gym.make("esdrl/FetchPush-v0"), (0.2, -0.1, 0.0))
    >>> env.action(np.array([0.9, 0.0, 0.0, 1.0])).round(6).tolist()
    [1.0, -0.1, 0.0, 1.0]
    """

    def __init__(self, env: gym.Env[Any, Any], bias: Gains) -> None:
        b = _check_gains("bias", bias)
        if np.any(np.abs(b) > 1.0):
            raise ValueError(f"bias must have every |b_i| <= 1 (action units), got {bias!r}")
        self._low, self._high = _box_action_space(env, 3)
        gym.utils.RecordConstructorArgs.__init__(self, bias=bias)
        super().__init__(env)
        self.bias = b

    def action(self, action: NDArray[Any]) -> NDArray[np.float64]:
        a = np.array(action, dtype=np.float64)
        a[:3] += self.bias
        return np.clip(a, self._low, self._high)


#: The second word of the seed of :class:`GripperNoise`'s stream (``SeedSequence([seed,
#: NOISE_STREAM])``): a constant of its own, so the stream is not the env's generator nor
#: any other stream esdrl derives from the same seed.
NOISE_STREAM = 0x6E6F6973  # "nois"


class GripperNoise(gym.ObservationWrapper[Any, Any, Any], gym.utils.RecordConstructorArgs):
    """The gripper position the policy sees carries white Gaussian noise of ``sigma`` (m).

    At every observation (the reset's included), with n_t ~ N(0, sigma^2 I_3) drawn afresh:

        observation[0:3] = p_t + n_t,    observation[6:9] = (o_t - p_t) - n_t

    so the block-minus-gripper vector stays consistent with the noisy reading (the block's
    own position, ``achieved_goal``, the goal, the physics and ``info`` stay true: the metrics
    are the true task's). The stream is a generator of its own, ``default_rng(SeedSequence(
    [seed, NOISE_STREAM]))``, made at every ``reset(seed=seed)``: a seed repeats the
    episode's noise exactly and the env's own generator (``np_random``) is not drawn from.
    A reset without a seed continues the current stream (a fresh, unseeded one if none).

    >>> import esdrl, gymnasium as gym
    >>> env = GripperNoise(gym.make("esdrl/FetchPush-v0"), 0.01)
    >>> obs, _ = env.reset(seed=0)
    >>> true = env.unwrapped._get_obs()["observation"]
    >>> bool(0 < np.linalg.norm(obs["observation"][:3] - true[:3]) < 0.1)
    True
    """

    def __init__(self, env: gym.Env[Any, Any], sigma: float) -> None:
        s = _finite_number("sigma", sigma)
        if s < 0:
            raise ValueError(f"sigma must be >= 0 (m), got {sigma!r}")
        gym.utils.RecordConstructorArgs.__init__(self, sigma=sigma)
        super().__init__(env)
        self.sigma = s
        self._rng: np.random.Generator | None = None
        self.noise = np.zeros(3)
        """The noise n_t of the last observation (m)."""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), NOISE_STREAM]))
        elif self._rng is None:
            self._rng = np.random.default_rng()
        return super().reset(seed=seed, options=options)

    def observation(self, observation: Any) -> Any:
        if self._rng is None:
            raise RuntimeError("GripperNoise: call reset() before step()")
        self.noise = self._rng.normal(0.0, self.sigma, 3) if self.sigma > 0 else np.zeros(3)
        out = dict(observation)
        o = np.array(observation["observation"], dtype=np.float64)
        o[0:3] += self.noise
        o[6:9] -= self.noise
        out["observation"] = o.astype(np.asarray(observation["observation"]).dtype)
        return out


#: The arm's workspace (m): the box the guard keeps the commanded gripper position in. The
#: table top (x 1.05-1.55, y 0.40-1.10, z 0.40) with room around it: the shipped push policy
#: commands positions up to x 1.77 (past the far edge, where it lowers the gripper to
#: z 0.30) and pick-and-place lifts goals to z 0.875; measured over 60 nominal episodes of
#: each shipped policy (100 steps), no commanded position left this box.
WORKSPACE = ReachBox(lo=(0.95, 0.30, 0.30), hi=(1.80, 1.20, 0.95))
#: Metres of gripper motion per unit of action on channels 0-2 (the Fetch tasks' scale).
ACTION_SCALE = 0.05


class WorkspaceGuard(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Keeps the commanded gripper position inside ``box`` (default :data:`WORKSPACE`).

    With p_t the gripper position of the last observation (``observation[0:3]``) and one
    action unit commanding 0.05 m, the Cartesian channels become

        a'_i = clip(clip(a_i, (lo_i - p_i) / 0.05, (hi_i - p_i) / 0.05), -1, 1),  i = x, y, z

    so the commanded position p_t + 0.05 a'_t stays in the box (a gripper outside it is
    sent back in at full speed). The fingers are left alone, and an action that commands a
    position inside the box passes unchanged, bit for bit. Wrap it directly around the task
    (inside the action shifts, such as :class:`ActuationGain`), so that it limits what the
    arm is finally commanded, whatever a controller or a shift asked for.

    >>> import esdrl, gymnasium as gym
    >>> env = WorkspaceGuard(gym.make("esdrl/FetchPush-v0"))
    >>> obs, _ = env.reset(seed=0)
    >>> for _ in range(40):
    ...     obs, *_ = env.step(np.array([0.0, 0.0, 1.0, 0.0]))  # straight up
    >>> bool(obs["observation"][2] <= WORKSPACE.hi[2] + 0.01)
    True
    """

    def __init__(self, env: gym.Env[Any, Any], box: ReachBox | None = None) -> None:
        box = WORKSPACE if box is None else box
        lo, hi = np.asarray(box.lo, dtype=np.float64), np.asarray(box.hi, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ValueError(f"box must have lo < hi on x, y and z, got {box!r}")
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1 or space.shape[0] < 3:
            raise ValueError(f"env's action space must be a Box vector of >= 3, got {space}")
        gym.utils.RecordConstructorArgs.__init__(self, box=box)
        super().__init__(env)
        self.box = box
        self._lo, self._hi = lo, hi
        self._alow = np.asarray(space.low, dtype=np.float64)
        self._ahigh = np.asarray(space.high, dtype=np.float64)
        self._p: NDArray[np.float64] | None = None
        self.clipped_steps = 0
        """Steps of the current episode whose command the guard changed."""

    def _remember(self, obs: Any) -> None:
        self._p = np.array(obs["observation"][:3], dtype=np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._remember(obs)
        self.clipped_steps = 0
        return obs, info

    def guard(self, action: NDArray[Any]) -> NDArray[np.float64]:
        """The action with its Cartesian command kept inside the box."""
        if self._p is None:
            raise RuntimeError("WorkspaceGuard: call reset() before step()")
        a = np.array(action, dtype=np.float64)
        lo = (self._lo - self._p) / ACTION_SCALE
        hi = (self._hi - self._p) / ACTION_SCALE
        a[:3] = np.minimum(np.maximum(a[:3], lo), hi)
        return np.clip(a, self._alow, self._ahigh)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        a = self.guard(action)
        if not np.array_equal(a, np.clip(np.asarray(action, dtype=np.float64), self._alow,
                                          self._ahigh)):
            self.clipped_steps += 1
        obs, reward, terminated, truncated, info = self.env.step(a)
        self._remember(obs)
        return obs, reward, terminated, truncated, info
