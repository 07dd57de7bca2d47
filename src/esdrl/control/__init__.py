"""Controllers for the Fetch tasks, all behind one interface (``reset``, ``act``, ``beta``).

=====================  ==============================================================
module                 what it holds
=====================  ==============================================================
``base``               the :class:`Controller` protocol, task switch signals
``es_action``          :class:`ESParams`, bounded ES on action channels 0-2 (2 readings)
``supervisor``         the switch beta_t (eq. beta_switch) and its re-acquiring variant
``rl``                 :class:`RLController`: the frozen actor
``es_only``            :class:`ESController`: bounded ES from the first step
``esdrl``              :class:`ESDRLController`: RL until contact, then ES
=====================  ==============================================================

Controllers are built by name with :func:`make_controller` (``"rl"``, ``"es"``,
``"es-drl"``, ``"es-drl-reacquire"``).
"""

from __future__ import annotations

from esdrl.control.base import (
    ACTION_DIM,
    GRIPPER_CLOSED,
    SWITCH_SIGNAL,
    Controller,
    PolicyFn,
    check_policy_task,
    switch_signal,
)
from esdrl.control.es_action import READINGS, ActionES, ESParams
from esdrl.control.es_only import ESController
from esdrl.control.esdrl import ESDRLController
from esdrl.control.rl import RLController
from esdrl.control.supervisor import Supervisor, beta_switch, reacquire_switch

__all__ = [
    "ACTION_DIM",
    "CONTROLLERS",
    "DEFAULT_REACQUIRE_AFTER",
    "GRIPPER_CLOSED",
    "READINGS",
    "SWITCH_SIGNAL",
    "ActionES",
    "Controller",
    "ESController",
    "ESDRLController",
    "ESParams",
    "PolicyFn",
    "RLController",
    "Supervisor",
    "beta_switch",
    "make_controller",
    "reacquire_switch",
    "switch_signal",
]

#: Controller names, in the order reports list them.
CONTROLLERS = ("rl", "es", "es-drl", "es-drl-reacquire")

#: Contact-free ES steps tolerated before the re-acquiring supervisor returns to RL (0.4 s).
#: Measured with the shipped push policy on 60 nominal episodes (seeds 2,000,000+, disjoint
#: from evaluation and sweep): gaps between contact steps while it pushes have median 2
#: steps and 87% of them last <= 10 steps (p95 14, max 30), so 10 rides out the flicker.
DEFAULT_REACQUIRE_AFTER = 10


def make_controller(
    name: str,
    *,
    task: str,
    policy: PolicyFn | None,
    params: ESParams,
    reacquire_after: int = DEFAULT_REACQUIRE_AFTER,
) -> Controller:
    """Build a controller by name; ``policy`` may be None only for ``"es"``."""
    if name not in CONTROLLERS:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")
    switch_signal(task)  # validates task
    if name == "es":
        return ESController(params)
    if policy is None:
        raise ValueError(f"controller {name!r} needs a policy")
    check_policy_task(policy, task)  # policies carry their task in meta
    if name == "rl":
        return RLController(policy)
    ra = reacquire_after if name == "es-drl-reacquire" else None
    return ESDRLController(policy, params, task=task, reacquire_after=ra)
