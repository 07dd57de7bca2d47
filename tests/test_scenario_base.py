"""ScenarioMixin's constructor: a scenario is its config class and a task, nothing more."""

from __future__ import annotations

import pickle
from dataclasses import dataclass

import pytest

from esdrl.envs.fetch import FetchPushEnv
from esdrl.envs.scenario_base import ScenarioMixin


@dataclass(frozen=True, kw_only=True)
class StillGoal:
    """A plugin's scenario parameters: a fixed goal and a block start."""

    goal_xy: tuple[float, float] = (1.40, 0.80)
    start_xy: tuple[float, float] = (1.25, 0.75)
    start_noise: float = 0.0

    @property
    def moving(self) -> bool:
        return False

    def goal_at(self, t: float, rest_z: float) -> tuple[float, float, float]:
        return (*self.goal_xy, rest_z)


class StillGoalPush(ScenarioMixin, FetchPushEnv):
    config_class = StillGoal


def test_a_scenario_splits_its_keywords_from_the_tasks_and_pickles() -> None:
    env = StillGoalPush(goal_xy=(1.45, 0.85), contact_sensing="scan")
    assert env.scenario == StillGoal(goal_xy=(1.45, 0.85))
    assert env.contact_sensing == "scan"
    obs, info = env.reset(seed=0)
    assert obs["achieved_goal"][:2] == pytest.approx((1.25, 0.75), abs=1e-3)
    assert obs["desired_goal"][:2].tolist() == [1.45, 0.85]
    assert info["t"] == 0 and not info["off_table"]
    _, _, _, _, info = env.step([0.0, 0.0, 0.0, 0.0])
    assert info["t"] == 1
    assert env._ezpickle_kwargs == {"goal_xy": (1.45, 0.85), "contact_sensing": "scan"}
    assert pickle.loads(pickle.dumps(env)).scenario == env.scenario
    with pytest.raises(TypeError):
        StillGoalPush(no_such_parameter=1)
