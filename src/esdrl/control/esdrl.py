"""ES-DRL control: RL until contact, then bounded ES warm-started from RL (eq. hybrid_action).

    a_t = beta_t a^RL_t + (1 - beta_t) a^ES_t,             (eq. hybrid_action)

with beta_t from :class:`~esdrl.control.supervisor.Supervisor` (eq. beta_switch, optionally
re-acquiring), a^ES started at a^RL_{t_c} (eq. es_init) and driven by J_t = d2 (eq. es_update,
in the reading chosen by ``ESParams.reading``). The gripper channel is held at the RL
gripper command of the handoff step, so a grasp made by RL is kept.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from esdrl.control.base import (
    FloatArray,
    Obs,
    PolicyFn,
    as_action,
    check_obs,
    check_policy_task,
    info_float,
    info_value,
    switch_signal,
)
from esdrl.control.es_action import ESParams, HeldGripperES
from esdrl.control.supervisor import Supervisor

__all__ = ["ESDRLController"]


class ESDRLController:
    """The hybrid controller; ``reacquire_after`` makes its supervisor re-acquiring.

    Args:
        policy: The frozen actor (observation dict -> action).
        params: ES parameters and reading.
        task: ``"push"`` (t_c at first contact) or ``"pick-and-place"`` (first grasp).
        reacquire_after: ``None`` for the paper's one-way switch, or the number of
            consecutive contact-free ES steps after which RL takes over again.

    Only the selected branch of eq. (hybrid_action) is evaluated: beta is binary, so the
    policy runs only in RL mode and at handoffs.
    """

    def __init__(
        self,
        policy: PolicyFn,
        params: ESParams,
        *,
        task: str,
        reacquire_after: int | None = None,
    ) -> None:
        self.signal_key = switch_signal(task)
        check_policy_task(policy, task)
        self.policy, self.params, self.task = policy, params, task
        self.supervisor = Supervisor(reacquire_after=reacquire_after)
        self.name = "es-drl" if reacquire_after is None else "es-drl-reacquire"
        self._es = HeldGripperES(params)
        self._t = 0

    @property
    def beta(self) -> int:
        return self.supervisor.beta

    @property
    def t_c(self) -> int | None:
        return self.supervisor.t_c

    @property
    def es_state(self) -> FloatArray:
        """The ES parameter x (see :attr:`ActionES.state`)."""
        return self._es.state

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        self.supervisor.reset()
        self._t = 0

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        check_obs(obs)
        beta, handoff = self.supervisor.update(self._t, bool(info_value(info, self.signal_key)))
        self._t += 1
        if beta == 1:
            return as_action(self.policy(obs))
        if handoff:  # eq. (es_init), the gripper held while ES runs
            return self._es.handoff(as_action(self.policy(obs)))
        return self._es.step(info_float(info, "d2"))  # eq. (es_update)
