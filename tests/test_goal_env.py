"""Any goal env in esdrl (esdrl.envs.goal): stock Fetch ids and a user's GoalEnv that is
not Fetch get the info the episode loop, evaluation and the controllers read, derived where
it can be and refused in one line where it cannot."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import esdrl  # noqa: F401
from esdrl.control import make_controller
from esdrl.envs.goal import GoalInfo
from esdrl.envs.registry import is_registered
from esdrl.experiments.episode import EnvSpec, make_env, run_episode
from esdrl.rl.evaluate import evaluate_policy
from esdrl.rl.pretrained import pretrained_policy

POINT_ID = "test-goal/PointGoal-v0"


class PointGoalEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """A point moved by the first three action channels towards a goal: a GoalEnv with no
    MuJoCo, no gripper and no block, and an info that says nothing."""

    def __init__(self) -> None:
        box = gym.spaces.Box(-10.0, 10.0, (3,), np.float64)
        self.observation_space = gym.spaces.Dict(
            {"observation": box, "achieved_goal": box, "desired_goal": box})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self._p = np.zeros(3)
        self._g = np.zeros(3)

    def _obs(self) -> dict[str, np.ndarray]:
        return {"observation": self._p.copy(), "achieved_goal": self._p.copy(),
                "desired_goal": self._g.copy()}

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        self._p = np.zeros(3)
        self._g = self.np_random.uniform(-0.3, 0.3, 3)
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        self._p = self._p + 0.05 * np.clip(np.asarray(action, dtype=np.float64)[:3], -1, 1)
        return self._obs(), 0.0, False, False, {}


if POINT_ID not in gym.registry:
    gym.register(POINT_ID, entry_point=PointGoalEnv, max_episode_steps=50)


def _to_goal(obs: dict[str, np.ndarray]) -> np.ndarray:
    a = np.zeros(4)
    a[:3] = np.clip(20.0 * (obs["desired_goal"] - obs["achieved_goal"]), -1.0, 1.0)
    return a


def test_stock_fetch_ids_are_registered_where_esdrl_takes_an_id() -> None:
    assert is_registered("FetchPush-v4") and is_registered("FetchPickAndPlace-v4")
    assert not is_registered("FetchJuggle-v4")


def test_a_users_goal_env_evaluates_with_d2_derived() -> None:
    res = evaluate_policy(_to_goal, episodes=3, seed=0, env_id=POINT_ID)
    assert res.success_rate == 1.0 and res.mean_final_d2 < 0.01
    env = GoalInfo(gym.make(POINT_ID))
    obs, info = env.reset(seed=0)
    assert info["d2"] == pytest.approx(float(np.linalg.norm(obs["desired_goal"])))
    assert set(env.derived) == {"d2", "is_success", "off_table"} and not info["off_table"]
    assert "no MuJoCo" in env.missing["contact"] and "d1" in env.missing


def test_a_contact_controller_on_an_env_without_contact_is_one_line() -> None:
    env = make_env(EnvSpec(POINT_ID, horizon=20))
    rl = make_controller("rl", task="push", policy=_to_goal)
    trace = run_episode(env, rl, seed=0, horizon=20, signal_key="contact", has_switch=False)
    assert trace.trajectory.d2[-1] < 0.01 and not trace.trajectory.off_table
    ctrl = make_controller("es-drl", task="push", policy=_to_goal)
    with pytest.raises(ValueError) as err:
        run_episode(env, ctrl, seed=0, horizon=20, signal_key="contact", has_switch=True,
                    needs=("contact",))
    msg = str(err.value)
    assert "\n" not in msg and "'es-drl'" in msg and "info['contact']" in msg
    assert POINT_ID in msg and "no MuJoCo" in msg


@pytest.mark.parametrize("task,stock,ours", [("push", "FetchPush-v4", "esdrl/FetchPush-v0"),
                                             ("pick-and-place", "FetchPickAndPlace-v4",
                                              "esdrl/FetchPickAndPlace-v0")])
def test_stock_fetch_gets_d1_d2_and_contact_as_esdrls_own_task(task: str, stock: str,
                                                                ours: str) -> None:
    policy = pretrained_policy(task)
    a, b = make_env(EnvSpec(stock, horizon=50)), make_env(EnvSpec(ours, horizon=50))
    (_, ia), (ob, ib) = a.reset(seed=3), b.reset(seed=3)
    touched = 0
    for _ in range(40):
        for key in ("d1", "d2", "contact_end", "grasp_end"):
            assert ia[key] == pytest.approx(ib[key], abs=1e-9), key
        touched += bool(ia["contact_end"])
        act = policy(ob)
        (_, _, _, _, ia), (ob, _, _, _, ib) = a.step(act), b.step(act)
    assert touched > 0  # the contact flag was exercised, not only False == False


def test_esdrls_own_tasks_get_nothing_derived() -> None:
    env = make_env(EnvSpec("esdrl/FetchPush-v0"))
    env.reset(seed=0)
    goal: Any = env
    while not isinstance(goal, GoalInfo):
        goal = goal.env
    assert goal.derived == () and goal.fetch_layout


def test_an_env_that_is_not_a_goal_env_is_one_line() -> None:
    with pytest.raises(ValueError, match=r"'CartPole-v1' is not a goal env: its observation "
                       r"space is Box"):
        make_env(EnvSpec("CartPole-v1"))
