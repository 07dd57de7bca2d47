"""ES-only control: bounded ES on channels 0-2 from the first step, the paper's baseline.

No policy is involved, so nothing tells ES where the block is except its cost. The cost is
a parameter: ``"d1+d2"`` (default) is the paper's reward without the bonus (eq. reward),
whose reaching term d1 is the only signal that changes before the gripper touches the
block; ``"d2"`` alone is flat in free space, so ES then wanders until it bumps into the
block by chance. The gripper channel is held at ``gripper``: closed (-1) by default for both
tasks. For push the fingers are pinned anyway; for pick-and-place a closed gripper can only
push the block, which is the honest capability of a controller that has no grasping logic
(ES cannot decide to open and close from d1 + d2).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from esdrl.control.base import GRIPPER_CLOSED, FloatArray, Obs, info_float
from esdrl.control.es_action import ActionES, ESParams

__all__ = ["COSTS", "ESController", "es_cost"]

Cost = Literal["d2", "d1+d2"]
COSTS: tuple[Cost, ...] = ("d2", "d1+d2")


def es_cost(info: Mapping[str, Any], cost: str) -> float:
    """J_t from the step's info: ``d2`` or ``d1 + d2`` (metres)."""
    if cost == "d2":
        return info_float(info, "d2")
    if cost == "d1+d2":
        return info_float(info, "d1") + info_float(info, "d2")
    raise ValueError(f"cost must be one of {COSTS}, got {cost!r}")


class ESController:
    """Bounded ES from t = 0, started at ``a0`` (zero motion), gripper held.

    Args:
        params: ES parameters and reading (:class:`ESParams`).
        cost: ``"d1+d2"`` or ``"d2"`` (module docstring).
        gripper: Value held on channel 3, in [-1, 1].
    """

    name = "es"

    def __init__(
        self, params: ESParams, *, cost: Cost = "d1+d2", gripper: float = GRIPPER_CLOSED
    ) -> None:
        if cost not in COSTS:
            raise ValueError(f"cost must be one of {COSTS}, got {cost!r}")
        if (isinstance(gripper, bool) or not isinstance(gripper, int | float)
                or not -1.0 <= gripper <= 1.0):
            raise ValueError(f"gripper must be in [-1, 1], got {gripper!r}")
        self.params, self.cost, self.gripper = params, cost, float(gripper)
        self._es = ActionES(params)

    @property
    def beta(self) -> int:
        return 0

    def reset(self, obs: Obs, info: Mapping[str, Any]) -> None:
        self._es.reset(np.zeros(3))

    def act(self, obs: Obs, info: Mapping[str, Any]) -> FloatArray:
        xyz = self._es.step(es_cost(info, self.cost))
        return np.append(xyz, self.gripper)
