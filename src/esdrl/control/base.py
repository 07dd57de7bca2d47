"""The controller interface shared by RL-only, ES-only and ES-DRL, and task constants.

Every controller is driven the same way by an episode loop::

    obs, info = env.reset(seed=s)
    ctrl.reset(obs, info)
    while not done:
        obs, _, terminated, truncated, info = env.step(ctrl.act(obs, info))

``act`` sees the observation and ``info`` of the current step (after ``reset`` or the last
``env.step``) and returns a 4-dim float64 action in [-1, 1]. ``beta`` is the supervisor's
switch of eq. (hybrid_action) for the action just returned: 1 when it came from the RL
policy, 0 when it came from ES.

This module holds no control law; see :mod:`esdrl.control.es_action` (bounded ES on the
action), :mod:`esdrl.control.supervisor` (the beta switch) and the controllers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ACTION_DIM",
    "GRIPPER_CLOSED",
    "SWITCH_SIGNAL",
    "Controller",
    "Obs",
    "PolicyFn",
    "Task",
    "switch_signal",
]

FloatArray = NDArray[np.float64]
Obs = dict[str, NDArray[Any]]
#: A frozen policy: observation dict -> action (what :func:`esdrl.rl.load_policy` returns).
PolicyFn = Callable[[Obs], NDArray[Any]]
Task = Literal["push", "pick-and-place"]

ACTION_DIM = 4
#: Finger command that closes the gripper (the env's action[3] is a finger-joint target).
GRIPPER_CLOSED = -1.0

#: The info flag that marks t_c (eq. beta_switch): first contact for push, first grasp
#: (both fingers on the block) for pick-and-place.
SWITCH_SIGNAL: Mapping[str, str] = {"push": "contact", "pick-and-place": "grasp"}


def switch_signal(task: str) -> str:
    """The ``info`` key whose first True step is t_c for ``task``.

    >>> switch_signal("push"), switch_signal("pick-and-place")
    ('contact', 'grasp')
    """
    if task not in SWITCH_SIGNAL:
        raise ValueError(f"task must be one of {sorted(SWITCH_SIGNAL)}, got {task!r}")
    return SWITCH_SIGNAL[task]


@runtime_checkable
class Controller(Protocol):
    """What the episode loop needs from a controller."""

    name: str

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        """Start an episode from its first observation and info."""

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        """The action for the current step: shape (4,), float64, in [-1, 1]."""

    @property
    def beta(self) -> int:
        """1 if the last action came from the RL policy, 0 if from ES."""


def as_action(a: NDArray[Any]) -> FloatArray:
    """A policy or ES output as a clipped float64 (4,) action; raises on a wrong shape."""
    out = np.asarray(a, dtype=np.float64).reshape(-1)
    if out.shape != (ACTION_DIM,):
        raise ValueError(f"action must have {ACTION_DIM} entries, got shape {np.shape(a)}")
    return np.clip(out, -1.0, 1.0)
