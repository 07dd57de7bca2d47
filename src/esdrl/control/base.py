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

import math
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
    "check_int",
    "check_number",
    "check_obs",
    "check_policy_task",
    "info_float",
    "info_value",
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
    """A policy or ES output as a clipped float64 (4,) action; raises on a wrong shape or
    a non-finite entry (clipping would hide a NaN from a damaged policy)."""
    out = np.asarray(a, dtype=np.float64).reshape(-1)
    if out.shape != (ACTION_DIM,):
        raise ValueError(f"action must have {ACTION_DIM} entries, got shape {np.shape(a)}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"action must be finite, got {out.tolist()!r}")
    return np.clip(out, -1.0, 1.0)


def check_number(owner: str, name: str, v: Any, *, low: float | None = None,
                 high: float | None = None, strict_low: bool = False,
                 strict_high: bool = False) -> float:
    """``v`` as a float, or a ValueError naming ``owner.name`` and the value: a finite number
    (not a bool) within [low, high] (open at a ``strict_`` end). The parameter dataclasses'
    one number check."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be a finite number, got {v!r}")
    if low is not None and (v < low or (strict_low and v == low)):
        raise ValueError(f"{owner}.{name} must be {'>' if strict_low else '>='} {low:g}, "
                         f"got {v!r}")
    if high is not None and (v > high or (strict_high and v == high)):
        raise ValueError(f"{owner}.{name} must be {'<' if strict_high else '<='} {high:g}, "
                         f"got {v!r}")
    return float(v)


def check_int(owner: str, name: str, v: Any, *, low: int) -> int:
    """``v``, or a ValueError naming ``owner.name`` and the value: an integer (not a bool)
    >= ``low``."""
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"{owner}.{name} must be an integer >= {low}, got {v!r}")
    return int(v)


def check_obs(obs: Obs, required: tuple[str, ...] = ()) -> None:
    """Raise ValueError naming what is wrong unless ``obs`` is a dict of finite arrays
    holding the ``required`` keys. (Which keys a policy reads is the policy's business:
    :class:`esdrl.rl.Policy` requires ``observation`` and ``desired_goal``.)"""
    if not isinstance(obs, Mapping):
        raise ValueError(f"obs must be a dict of arrays, got {type(obs).__name__}")
    for key in required:
        if key not in obs:
            raise ValueError(f"obs has no {key!r} entry (it has {sorted(obs)})")
    for key in obs:
        try:
            x = np.asarray(obs[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"obs[{key!r}] is not numeric: {obs[key]!r}") from None
        if not np.isfinite(x).all():
            bad = np.flatnonzero(~np.isfinite(x)).tolist()
            raise ValueError(f"obs[{key!r}] is not finite at entries {bad}")


def info_value(info: Mapping[str, Any], key: str) -> Any:
    """``info[key]``, or a ValueError naming the missing key."""
    if not isinstance(info, Mapping) or key not in info:
        have = sorted(info) if isinstance(info, Mapping) else type(info).__name__
        raise ValueError(f"info has no {key!r} entry (it has {have})")
    return info[key]


def info_float(info: Mapping[str, Any], key: str) -> float:
    """``info[key]`` as a finite float, or a ValueError naming the key and the value."""
    v = info_value(info, key)
    try:
        out = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"info[{key!r}] must be a number, got {v!r}") from None
    if not np.isfinite(out):
        raise ValueError(f"info[{key!r}] must be finite, got {v!r}")
    return out


def check_policy_task(policy: PolicyFn, task: str) -> None:
    """Refuse a policy whose ``meta`` says it was trained on another task (a plain
    callable without ``meta`` is accepted as it is)."""
    meta = getattr(policy, "meta", None)
    if isinstance(meta, Mapping) and "task" in meta and meta["task"] != task:
        raise ValueError(
            f"policy was trained on task {meta['task']!r}, not on task={task!r}"
        )
