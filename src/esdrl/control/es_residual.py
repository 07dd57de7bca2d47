"""es-residual: bounded ES adds a residual to the policy's Cartesian action (not in the paper).

    a_t = clip(a^RL_t + [delta_t, 0], -1, 1),   a^RL_t = mu_theta(s_t),
    delta_{t_0} = 0,  delta_{t+1} = clip(delta_t + dt sqrt(alpha omega_i)
                                         cos(omega_i s_t + k J_t), -Delta, Delta),  J_t = d2_t
                                                                    (eq. uESopt, per axis)

delta acts on channels 0-2 only (action units: 1 is 5 cm of commanded gripper motion per
step); the gripper channel is the policy's. delta is clipped per axis to [-Delta, Delta] at
every step (:mod:`esdrl.control.es_offset`) and starts at 0 at t_0 = 0 or at t_c.

What it can correct: a bias of the closed loop in the *velocity* the policy commands (an
actuation gain, a drift), with the policy still acting at every step (beta_t = 1).

Failure modes:

- delta is a velocity offset: a constant delta moves the gripper by 0.05 delta m every step,
  so J = d2 depends on the integral of delta, not on delta itself. The map delta -> J is
  dynamic; the policy's feedback absorbs a small constant delta (it re-aims), and only what
  it cannot absorb shows in J. Averaging theory for a static map does not apply.
- J = d2 has no gradient while the block does not move (before contact, after it is lost).
- A large Delta overrides the policy: |delta| near 1 is as fast as the policy's own largest
  command, so ES can drive the gripper away from the block or the block off the table.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from esdrl.control.base import FloatArray, Obs, PolicyFn, as_action
from esdrl.control.es_offset import OffsetController, OffsetESParams

__all__ = ["ESResidualController"]


class ESResidualController(OffsetController):
    """The policy's action plus a bounded-ES residual on channels 0-2 (module docstring).

    Args:
        policy: The frozen actor (observation dict -> action).
        params: Bounded ES on delta; ``params.bound`` is Delta (action units, <= 1).
        task: ``"push"`` or ``"pick-and-place"`` (its switch signal starts ES when
            ``params.start == "t_c"``).
    """

    name = "es-residual"

    def __init__(self, policy: PolicyFn, params: OffsetESParams, *, task: str) -> None:
        super().__init__(policy, params, task=task)
        if params.bound > 1.0:
            raise ValueError(
                f"es-residual: Delta (params.bound) must be <= 1 (the largest action), "
                f"got {params.bound!r}")

    @property
    def delta(self) -> FloatArray:
        """The residual delta_t of the last action (action units)."""
        return self._es.x

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        a = as_action(self.policy(obs))
        delta = self._es.update(info)
        a[:3] = np.clip(a[:3] + delta, -1.0, 1.0)  # the gripper channel a[3] stays RL's
        return a
