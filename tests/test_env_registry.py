"""esdrl.envs.registry's map from Gymnasium ids to tasks (env_task) and its id check."""

from __future__ import annotations

import pytest

from esdrl.envs.registry import SCENARIOS, STOCK_TASKS, TASKS, check_env_id, env_task


def test_every_esdrl_id_maps_to_its_task() -> None:
    for task, env_id in TASKS.items():
        assert env_task(env_id) == task
        assert env_task(env_id, task) == task
    for s in SCENARIOS.values():
        assert env_task(s.env_id) == s.task


def test_gymnasium_robotics_ids_are_known_with_their_task() -> None:
    # Registered on first use (gym.register_envs(gymnasium_robotics)), no --task needed.
    assert dict(STOCK_TASKS) == {"FetchPush-v4": "push",
                                 "FetchPickAndPlace-v4": "pick-and-place"}
    for env_id, task in STOCK_TASKS.items():
        check_env_id(env_id)
        assert env_task(env_id) == task
    with pytest.raises(ValueError, match="'FetchSlide-v4': esdrl does not know its task"):
        env_task("FetchSlide-v4")


def test_another_id_needs_a_task_and_a_known_id_refuses_another() -> None:
    assert env_task("CartPole-v1", "pick-and-place") == "pick-and-place"
    with pytest.raises(ValueError, match=r"'CartPole-v1': esdrl does not know its task; "
                                         r"name it with task= or --task \(pick-and-place, push\)"):
        env_task("CartPole-v1")
    with pytest.raises(ValueError, match="task 'push': env 'esdrl/FetchPickAndPlace-v0' is a "
                                         "'pick-and-place' env"):
        env_task("esdrl/FetchPickAndPlace-v0", "push")
    with pytest.raises(ValueError, match=r"task 'lift' unknown; known: \['pick-and-place', "
                                         r"'push'\]"):
        env_task("CartPole-v1", "lift")


def test_an_unknown_id_lists_esdrl_ids_in_the_callers_words() -> None:
    check_env_id("esdrl/FetchPush-v0")
    with pytest.raises(ValueError, match=r"^env 'my/Nope-v0': not a registered Gymnasium id; "
                                         r"esdrl's: .*esdrl/FetchPush-v0.* \(a plugin may "
                                         r"register more\)$"):
        env_task("my/Nope-v0", "push")
    with pytest.raises(ValueError, match=r"^--env 'my/Nope-v0': .* \(see here\)$"):
        check_env_id("my/Nope-v0", "--env", "see here")
