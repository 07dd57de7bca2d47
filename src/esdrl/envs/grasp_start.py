"""Training episodes that start with the block held in the gripper (pick-and-place).

Pick-and-place is slow to learn because exploration rarely closes the fingers on the block
and lifts it: until it does, relabelled goals in the air teach nothing. Starting a fraction
p of the training episodes from a grasped state gives the learner carrying and placing from
its first epochs; the other episodes, and every evaluation, start as stock.

The grasped state, built after the stock reset (goal and block position already drawn):

* the block's free joint is moved to the grip site, upright and at rest;
* both finger joints are set to 0.026 m, just wider than the block's 0.025 m half-size;
* two environment steps with the gripper command -1 (close, no motion) let the fingers
  close on it. On 20 seeds the block stays within 2 cm of the grip site through 10 further
  steps of lifting and moving, and falls when the fingers open
  (``tests/test_grasp_start.py``).

The goal is unchanged, so HER relabelling and the reward are those of the stock task. The
draw of "grasped or not" comes from a generator of its own, seeded from the reset seed, so
the task's and the domain randomisation's streams are the ones they would be without it.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

__all__ = ["FINGER_OPEN", "SETTLE_STEPS", "GraspedStart"]

#: Finger joint positions set before closing (m): the block's half-size is 0.025.
FINGER_OPEN = 0.026
#: Environment steps of "close, stand still" that settle the grasp.
SETTLE_STEPS = 2
_STREAM = 0x67726173  # "gras": this wrapper's generator, apart from the task's


class GraspedStart(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """With probability ``p`` per reset, start the episode with the block grasped
    (module docstring). ``info["grasped_start"]`` says which start an episode had.

    >>> import esdrl, gymnasium as gym
    >>> env = GraspedStart(gym.make("esdrl/FetchPickAndPlace-v0"), 1.0)
    >>> _, info = env.reset(seed=0)
    >>> info["grasped_start"], info["grasp"]
    (True, True)
    >>> env.close()
    """

    def __init__(self, env: gym.Env[Any, Any], p: float) -> None:
        if isinstance(p, bool) or not isinstance(p, int | float) or not (
            math.isfinite(p) and 0.0 <= p <= 1.0
        ):
            raise ValueError(f"GraspedStart p={p!r}: must be a number in [0, 1]")
        u = env.unwrapped
        m = getattr(u, "model", None)
        names = ("robot0:l_gripper_finger_joint", "robot0:r_gripper_finger_joint",
                 "object0:joint")
        ids = [-1 if m is None else mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)
               for n in names]
        if m is None or min(ids) < 0 or getattr(u, "block_gripper", True):
            raise ValueError(f"GraspedStart needs a Fetch env with a block and a free gripper "
                             f"(pick-and-place), got {env.spec.id if env.spec else env!r}")
        gym.utils.RecordConstructorArgs.__init__(self, p=p)
        super().__init__(env)
        self.p = float(p)
        self._fingers = [int(m.jnt_qposadr[i]) for i in ids[:2]]
        self._block_q = int(m.jnt_qposadr[ids[2]])
        self._block_v = int(m.jnt_dofadr[ids[2]])
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "robot0:grip")
        self._rng = np.random.default_rng(_STREAM)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng([seed, _STREAM])
        grasped = bool(self._rng.random() < self.p)
        if grasped:
            obs, info = self._grasp(info)
        info["grasped_start"] = grasped
        return obs, info

    def _grasp(self, reset_info: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
        u: Any = self.env.unwrapped
        m, d = u.model, u.data
        grip = d.site_xpos[self._site].copy()
        for q in self._fingers:
            d.qpos[q] = FINGER_OPEN
        b, v = self._block_q, self._block_v
        d.qpos[b:b + 3] = grip
        d.qpos[b + 3:b + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qvel[v:v + 6] = 0.0
        mujoco.mj_forward(m, d)
        close = np.array([0.0, 0.0, 0.0, -1.0])
        for _ in range(SETTLE_STEPS):  # the stock env's step: no time limit, no wrappers
            obs, _, _, _, info = u.step(close)
        keep = {k: v for k, v in reset_info.items() if k not in info}  # randomization
        return obs, {**info, **keep}
