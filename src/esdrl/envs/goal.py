"""Any goal env in esdrl: the info its episodes and controllers read, derived where missing.

esdrl's episode loop, its evaluation and its controllers read ``info["d2"]`` (block to
goal), ``info["d1"]`` (gripper to block), the contact flags (``contact``, ``grasp``,
``contact_end``, ``grasp_end``) and ``is_success``; esdrl's own tasks report them all
(:mod:`esdrl.envs.fetch`). Any other Gymnasium env whose observation is a dict with
``observation``, ``achieved_goal`` and ``desired_goal`` (the GoalEnv convention, stock
``FetchPush-v4`` and ``FetchPickAndPlace-v4`` included) runs under :class:`GoalInfo`,
which fills in, after every reset and step, what the env's info lacks:

* ``d2`` = ||achieved_goal - desired_goal||, and ``is_success`` = d2 <= 0.05 m
  (:data:`~esdrl.envs.reward.SUCCESS_DISTANCE`, the Fetch tasks' threshold): always.
* ``d1`` = ||observation[0:3] - achieved_goal||, where ``observation[0:3]`` is the gripper:
  the env has MuJoCo ``model``/``data`` with the Fetch grip site ``robot0:grip`` and the
  first reset's ``observation[0:3]`` is that site's position (the Fetch layout).
* the contact flags, where the env exposes MuJoCo ``model``/``data`` with the Fetch names
  (body ``robot0:gripper_link``, finger geoms ``robot0:l/r_gripper_finger_link``, block
  geom ``object0``): read from MuJoCo's contact list after the step
  (:func:`esdrl.envs.contact.touching`), so ``contact`` = ``contact_end`` (esdrl's own
  tasks also see the touches between two readings, at the step's substeps).
* ``off_table`` = False on an env without the Fetch grip site (the block-below-the-table
  test of :func:`esdrl.experiments.episode.off_table` is the Fetch table's); such an env
  also runs without the workspace guard, whose box is the Fetch workspace
  (:attr:`GoalInfo.fetch_layout`, :func:`esdrl.experiments.episode.make_env`).

What the env reports itself is never replaced. What cannot be derived stays missing, and
:attr:`GoalInfo.missing` says why; :meth:`GoalInfo.require` turns a missing key a
controller needs into one line naming the key, the env and the reason. ``esdrl check-env
ID`` prints all of it (:func:`esdrl.experiments.families.check_goal_env`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["CONTACT_KEYS", "DERIVED_KEYS", "GOAL_KEYS", "GoalInfo", "goal_env_problem"]

#: The observation entries of a goal env (the GoalEnv convention).
GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
#: The contact flags (:mod:`esdrl.envs.contact`).
CONTACT_KEYS = ("contact", "grasp", "contact_end", "grasp_end")
#: Every info key :class:`GoalInfo` may derive.
DERIVED_KEYS = ("d2", "is_success", "d1", *CONTACT_KEYS, "off_table")

_GRIP_SITE = "robot0:grip"


def goal_env_problem(env: gym.Env[Any, Any]) -> str | None:
    """Why ``env`` is not a goal env (its observation space is not a dict with
    :data:`GOAL_KEYS`), or None if it is one."""
    space = env.observation_space
    if not isinstance(space, gym.spaces.Dict):
        return f"its observation space is {type(space).__name__}, not a Dict with {GOAL_KEYS}"
    lacking = [k for k in GOAL_KEYS if k not in space.spaces]
    if lacking:
        return f"its observation dict has no {lacking} (it has {sorted(space.spaces)})"
    return None


def _mujoco(env: gym.Env[Any, Any]) -> tuple[Any, Any] | None:
    """The env's MuJoCo ``(model, data)``, or None where it exposes none."""
    u = env.unwrapped
    model, data = getattr(u, "model", None), getattr(u, "data", None)
    if model is None or data is None:
        return None
    import mujoco

    if isinstance(model, mujoco.MjModel) and isinstance(data, mujoco.MjData):
        return model, data
    return None


class GoalInfo(gym.Wrapper[Any, Any, Any, Any]):
    """Adds to a goal env's info what esdrl reads and the env does not report (module
    docstring). ``derivable`` maps each key it can derive to how; ``missing`` each key it
    cannot to why; after the first reset, ``derived`` holds the keys it actually fills in
    (those the env's info lacked)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        problem = goal_env_problem(env)
        if problem is not None:
            raise ValueError(f"env {_env_name(env)!r} is not a goal env: {problem}")
        super().__init__(env)
        self.derivable: dict[str, str] = {
            "d2": "||achieved_goal - desired_goal||",
            "is_success": "d2 <= 0.05 m",
        }
        self.missing: dict[str, str] = {}
        self.derived: tuple[str, ...] = ()
        self._gripper_site: int | None = None
        #: The env has the Fetch grip site (its coordinates are the Fetch workspace's).
        self.fetch_layout = False
        self._touch: tuple[int, set[int], set[int]] | None = None
        sim = _mujoco(env)
        if sim is None:
            why = "the env exposes no MuJoCo model/data (env.unwrapped.model, .data)"
            self.missing["d1"] = why
            self.missing.update(dict.fromkeys(CONTACT_KEYS, why))
            self.derivable["off_table"] = "False (no Fetch table)"
            return
        import mujoco

        from esdrl.envs.contact import _BLOCK_GEOM, _FINGER_GEOMS, _GRIPPER_BODY, subtree_geoms

        model, self._data = sim
        obj = mujoco.mjtObj
        site = mujoco.mj_name2id(model, obj.mjOBJ_SITE, _GRIP_SITE)
        if site < 0:
            self.missing["d1"] = f"the MuJoCo model has no gripper site {_GRIP_SITE!r}"
            self.derivable["off_table"] = "False (no Fetch table)"
        else:
            self._gripper_site = site
            self.fetch_layout = True
            self.derivable["d1"] = (f"||observation[0:3] - achieved_goal|| (observation[0:3] "
                                    f"is site {_GRIP_SITE!r})")
        body = mujoco.mj_name2id(model, obj.mjOBJ_BODY, _GRIPPER_BODY)
        block = mujoco.mj_name2id(model, obj.mjOBJ_GEOM, _BLOCK_GEOM)
        fingers = [mujoco.mj_name2id(model, obj.mjOBJ_GEOM, n) for n in _FINGER_GEOMS]
        absent = ([f"body {_GRIPPER_BODY!r}"] if body < 0 else []) + (
            [f"geom {_BLOCK_GEOM!r}"] if block < 0 else []) + [
            f"geom {n!r}" for n, g in zip(_FINGER_GEOMS, fingers, strict=True) if g < 0]
        if absent:
            self.missing.update(dict.fromkeys(
                CONTACT_KEYS, f"the MuJoCo model has no {', '.join(absent)}"))
        else:
            self._touch = (block, {int(g) for g in subtree_geoms(model, body)},
                           {int(g) for g in fingers})
            how = (f"MuJoCo's contact list after the step: a geom of {_GRIPPER_BODY!r} "
                   f"touches {_BLOCK_GEOM!r}")
            both = f"MuJoCo's contact list after the step: both fingers touch {_BLOCK_GEOM!r}"
            self.derivable.update(zip(CONTACT_KEYS, (how, both, how, both), strict=True))

    def require(self, keys: Iterable[str], who: str) -> None:
        """A ``ValueError`` naming the first of ``keys`` the env neither reports nor lets
        esdrl derive, and why; ``who`` is what needs it (``"controller 'es-rescue'"``)."""
        for key in keys:
            if key in self.missing and key not in self._reported:
                raise ValueError(f"{who} needs info[{key!r}], which env "
                                 f"{_env_name(self.env)!r} does not report and esdrl cannot "
                                 f"derive: {self.missing[key]}")

    _reported: frozenset[str] = frozenset()

    def _fill(self, obs: Mapping[str, Any], info: dict[str, Any]) -> dict[str, Any]:
        if not self.derived:
            return info
        from esdrl.envs.reward import SUCCESS_DISTANCE

        ag = np.asarray(obs["achieved_goal"], dtype=np.float64)
        new: dict[str, Any] = {}
        if "d2" in self.derived:
            new["d2"] = float(np.linalg.norm(ag - np.asarray(obs["desired_goal"])))
        if "is_success" in self.derived:
            d2 = new["d2"] if "d2" in new else float(info["d2"])
            new["is_success"] = float(d2 <= SUCCESS_DISTANCE)
        if "d1" in self.derived:
            ee = np.asarray(obs["observation"], dtype=np.float64)[:3]
            new["d1"] = float(np.linalg.norm(ee - ag))
        if self._touch is not None and any(k in self.derived for k in CONTACT_KEYS):
            from esdrl.envs.contact import touching

            contact, grasp = touching(self._data, *self._touch)
            for key, v in zip(CONTACT_KEYS, (contact, grasp, contact, grasp), strict=True):
                if key in self.derived:
                    new[key] = v
        if "off_table" in self.derived:
            new["off_table"] = False
        return {**new, **info}  # what the env reports wins

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if self._gripper_site is not None and "d1" in self.derivable:
            at = np.asarray(self._data.site_xpos[self._gripper_site])
            if not np.allclose(np.asarray(obs["observation"])[:3], at, atol=1e-6):
                del self.derivable["d1"]
                self.missing["d1"] = (f"observation[0:3] is not the position of site "
                                      f"{_GRIP_SITE!r} (not the Fetch layout)")
        self._reported = frozenset(info)
        self.derived = tuple(k for k in DERIVED_KEYS if k in self.derivable and k not in info)
        return obs, self._fill(obs, info)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._fill(obs, info)


def _env_name(env: gym.Env[Any, Any]) -> str:
    spec = env.unwrapped.spec if env.unwrapped.spec is not None else env.spec
    return spec.id if spec is not None else type(env.unwrapped).__name__
