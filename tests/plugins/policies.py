"""Plain-callable policies for ``--policy module:function`` tests (no registrations here)."""

from __future__ import annotations

from typing import Any

import numpy as np


def towards_goal(obs: dict[str, Any]) -> np.ndarray:
    """Move the gripper straight at the goal: a callable obs -> action, nothing more."""
    a = np.zeros(4)
    a[:3] = np.clip(10.0 * (obs["desired_goal"] - obs["observation"][:3]), -1.0, 1.0)
    return a


def make_still() -> Any:
    """A factory (``module:make_still()``): the policy that never moves."""
    return lambda obs: np.zeros(4)
