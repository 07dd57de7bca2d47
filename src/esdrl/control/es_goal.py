"""es-goal: the policy acts at every step on a goal shifted by bounded ES (not in the paper).

    a_t = mu_theta(o_t, g_t + theta_t),                              (policy on a shifted goal)
    theta_{t_0} = 0,  theta_{t+1} = clip(theta_t + dt sqrt(alpha omega_i)
                                         cos(omega_i s_t + k J_t), -rho, rho),  J_t = d2_t
                                                                    (eq. uESopt, per axis)

The observation dict keeps ``observation`` and ``achieved_goal`` as measured; only the
``desired_goal`` the policy sees is replaced by g_t + theta_t. The cost is always the
distance of the block to the *true* goal g_t (``info["d2"]``). theta (metres) is clipped per
axis to [-rho, rho] at every step (:mod:`esdrl.control.es_offset`); it starts at 0 at t_0 = 0
or at t_c (first contact or grasp, the ES-DRL switch signal).

What it can correct: a steady offset between where the policy brings the block and the goal
(a friction or mass change, an actuation gain the policy was not trained on), and the lag
behind a moving goal, by aiming the policy past the goal, while the policy keeps the
contact skill it learned (it acts at every step; beta_t = 1 throughout).

Failure modes:

- J = d2 has no gradient in theta while the block does not move: before contact, or after the
  block is lost, theta only dithers (start ``"t_c"`` avoids the first of these).
- The policy is trained on goals inside its training box; g + theta outside it is out of
  distribution, and a large rho lets the policy chase a fake goal, e.g. off the table edge.
  rho bounds this, at the price of not correcting offsets larger than rho per axis.
- The block responds to theta through the policy's closed loop, with a lag of several steps;
  a dither much faster than that loop (small period omega_i / dt) sees no response and the
  averaged gradient vanishes; a dither much slower adapts slowly.
- With start ``"t0"`` on pick-and-place, theta also shifts where the policy thinks the goal
  is while it grasps; a shift of the z goal can make it lift early.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from esdrl.control.base import FloatArray, Obs, as_action
from esdrl.control.es_offset import OffsetController

__all__ = ["ESGoalController"]


class ESGoalController(OffsetController):
    """The policy on the goal g + theta_t, theta tuned by bounded ES on d2 (module docstring).

    Args:
        policy: The frozen actor (observation dict -> action).
        params: Bounded ES on theta; ``params.bound`` is rho (metres).
        task: ``"push"`` or ``"pick-and-place"`` (its switch signal starts ES when
            ``params.start == "t_c"``).
    """

    name = "es-goal"

    @property
    def theta(self) -> FloatArray:
        """The goal offset theta_t of the last action (metres)."""
        return self._es.x

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        theta = self._es.update(info)
        seen = dict(obs)  # the caller's dict is not modified
        seen["desired_goal"] = obs["desired_goal"] + theta  # g_t + theta_t
        return as_action(self.policy(seen))
