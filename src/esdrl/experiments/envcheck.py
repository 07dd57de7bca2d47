"""``esdrl check-env``: which controllers and shift families an env supports, and why.

In the spirit of Gymnasium's ``check_env``: :func:`check_goal_env` builds the env as the
experiments do (:func:`esdrl.experiments.episode.make_env`, so under
:class:`esdrl.envs.goal.GoalInfo`), resets it once and reports

* what its info gives each key esdrl reads: reported by the env, derived (and how), or
  missing (and why);
* each registered controller: supported, or the key it needs that is missing;
* each shift family of the env's task: supported if it is a wrapper shift of the task
  (:func:`~esdrl.experiments.families.families_on_env`) and its most severe setting builds,
  resets and steps on the env; else why not.

>>> report = check_goal_env("FetchPush-v4", task="push")       # doctest: +SKIP
>>> report.ok, report.controllers["es-rescue"]                  # doctest: +SKIP
(True, None)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

__all__ = ["EnvReport", "check_goal_env"]


@dataclass
class EnvReport:
    """What :func:`check_goal_env` found; ``None`` in ``controllers``/``families`` means
    supported, a string why not. ``problem`` is set (and ``ok`` false) where the env cannot
    be built or is no goal env."""

    env_id: str
    task: str | None = None
    problem: str | None = None
    info: dict[str, str] = field(default_factory=dict)
    controllers: dict[str, str | None] = field(default_factory=dict)
    families: dict[str, str | None] = field(default_factory=dict)
    note: str | None = None

    @property
    def ok(self) -> bool:
        return self.problem is None

    def lines(self) -> list[str]:
        """The report as ``esdrl check-env`` prints it."""
        head = self.env_id + (f" (task {self.task})" if self.task else "")
        if self.problem is not None:
            return [f"{head}: {self.problem}"]
        out = [f"{head}: a goal env", "info:"]
        out += [f"  {k:<12} {v}" for k, v in self.info.items()]
        if self.note:
            out.append(self.note)
            return out
        for title, d in (("controllers", self.controllers), ("families", self.families)):
            out.append(f"{title}:")
            out += [f"  {k:<24} {'yes' if why is None else 'no: ' + why}" for k, why in d.items()]
        return out


def check_goal_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None, *,
                   task: str | None = None) -> EnvReport:
    """Check ``env_id`` (made with ``env_kwargs``) for esdrl's controllers and families
    (module docstring). ``task`` is needed for an id whose task esdrl does not know."""
    from esdrl.control import controller_names, info_needs
    from esdrl.envs.goal import DERIVED_KEYS, GoalInfo
    from esdrl.envs.registry import check_env_id, env_task
    from esdrl.experiments.episode import EnvSpec, make_env
    from esdrl.experiments.families import atlas_families, is_wrapper_shift

    check_env_id(env_id)
    kw = dict(env_kwargs or {})
    report = EnvReport(env_id)
    try:
        report.task = env_task(env_id, task)
    except ValueError as err:
        if task is not None:
            raise
        report.note = f"controllers and families: {err}"
    try:
        env = make_env(EnvSpec(env_id, kwargs=kw, horizon=2))
        try:
            _, info = env.reset(seed=0)
            goal: Any = env
            while not isinstance(goal, GoalInfo):
                goal = goal.env
        finally:
            env.close()
    except Exception as err:  # any failure to build is the report
        report.problem = f"cannot be run by esdrl: {type(err).__name__}: {err}"
        return report
    for key in DERIVED_KEYS:
        if key in goal.derived:
            report.info[key] = f"derived: {goal.derivable[key]}"
        elif key in info:
            report.info[key] = "reported by the env"
        elif key in goal.missing:
            report.info[key] = f"missing: {goal.missing[key]}"
    if report.task is None:
        return report
    t = report.task
    for name in controller_names():
        lacking = [k for k in info_needs(name, t) if k not in info]
        report.controllers[name] = (None if not lacking else
                                    f"needs info[{lacking[0]!r}]: "
                                    f"{goal.missing.get(lacking[0], 'not reported')}")
    for fam in atlas_families(quick=True, every=True):
        if fam.task != t:
            continue
        if not is_wrapper_shift(fam):
            report.families[fam.name] = (f"runs on {fam.severities[0].env.name}'s own env "
                                         "(not a wrapper shift)")
            continue
        sev = fam.severities[-1]
        report.families[fam.name] = _try(replace(sev.env, name=env_id, kwargs=kw, horizon=2))
    return report


def _try(spec: Any) -> str | None:
    """Why the env of ``spec`` does not build, reset and step, or None."""
    from esdrl.experiments.episode import make_env

    try:
        env = make_env(spec)
        try:
            env.reset(seed=0)
            env.step(np.zeros(env.action_space.shape, dtype=env.action_space.dtype))
        finally:
            env.close()
    except Exception as err:  # the failure is the answer
        return f"{type(err).__name__}: {err}"
    return None
