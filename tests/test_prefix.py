"""Prefix sharing (:mod:`esdrl.experiments.prefix`) and env snapshots
(:mod:`esdrl.envs.snapshot`): a forked episode's record is the one from reset, bit for bit.

The oracle is the episode run from reset (:func:`esdrl.experiments.jobs.run_job`), the path
every record took before prefix sharing."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from esdrl.control import controller_spec
from esdrl.control.rl import RLController
from esdrl.envs.snapshot import EnvState
from esdrl.experiments.atlas.plan import AtlasConfig, plan_atlas
from esdrl.experiments.episode import make_env, run_episode
from esdrl.experiments.families import atlas_families
from esdrl.experiments.jobs import EpisodeJob, _policy, fork_key, run_group, run_job
from esdrl.experiments.prefix import Branch, SharedForward, run_shared
from esdrl.experiments.runner import RunOptions, execute, units

TOPS = ("push-top", "pick-and-place-top")


def _plan(tmp: Path, **kw: Any) -> list[EpisodeJob]:
    fams = kw.get("families")
    tasks = {f.task for f in atlas_families() if fams is None or f.name in fams}
    rungs = tuple(r for r in TOPS if r.split("-top")[0] in tasks)
    cfg = AtlasConfig(seeds=1, max_horizon=60, rungs=rungs, figures=False, **kw)
    return plan_atlas(cfg, tmp).jobs


def _same(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[str]:
    """The fields in which two records differ, wall_s aside."""
    return sorted(k for k in set(a) | set(b) if k != "wall_s" and a.get(k) != b.get(k))


def _groups(jobs: list[EpisodeJob]) -> list[tuple[EpisodeJob, ...]]:
    return [u for u in units(jobs) if len(u) > 1]


def test_every_controller_and_family_forks_bit_for_bit(tmp_path: Path) -> None:
    """Every atlas family at its harshest severity, every controller, both tasks' top
    rungs: the records of the shared run equal those from reset, field for field."""
    cfg = AtlasConfig(seeds=1, max_horizon=60, rungs=TOPS, figures=False)
    plan = plan_atlas(cfg, tmp_path)
    last = {f.name: len(f.severities) - 1 for f in plan.families}
    harshest = {r["key"] for r in plan.rows if r["severity_rank"] == last[r["family"]]}
    jobs = [j for j in plan.jobs if j.key() in harshest]
    groups = _groups(jobs)
    assert {j.controller for u in groups for j in u} == {
        c for c in (j.controller for j in jobs) if controller_spec(c).needs_policy}
    handed = 0
    for unit in groups:
        for shared, alone in zip(run_group(unit), [run_job(j) for j in unit], strict=True):
            assert _same(shared, alone) == [], (shared["controller"], shared["variant"])
            handed += int(shared.get("t_c") is not None)
    assert handed > 20  # forks happened: the ES controllers took over in many episodes


def _departing(policy: Any, k: int) -> Any:
    """A controller that acts as the policy until step k, then pushes in +x."""

    class Departs(RLController):
        name = "departs"

        def reset(self, obs: Any, info: Any) -> None:
            self.t = 0

        def act(self, obs: Any, info: Any) -> Any:
            self.t += 1
            a = super().act(obs, info)
            return a if self.t < k else np.array([1.0, 0.0, 0.0, a[3]])

    return Departs(policy)


@pytest.mark.parametrize("k", [1, 2, 17, 40, 60, 1000])
def test_a_branch_departing_at_any_step(tmp_path: Path, k: int) -> None:
    """Departing at the first step, mid-way, at the last step or never: the trace is the
    one from reset, and the departure step is the first differing action's."""
    job = next(j for j in _plan(tmp_path, families=("pnp-mass",)) if j.controller == "rl")
    assert job.policy is not None
    policy = _policy(job.policy)
    env = make_env(job.env)
    horizon = job.env.horizon
    ref = run_episode(env, _departing(policy, k), seed=3, horizon=horizon,
                      signal_key="grasp", has_switch=False, keep_paths=True)
    branch = Branch(_departing(SharedForward(policy), k), has_switch=False)
    trunk, _ = run_shared(env, RLController(policy), [branch], seed=3, horizon=horizon,
                          signal_key="grasp", keep_paths=True)
    assert branch.departed == (k if k <= horizon else None)
    assert branch.trace is not None and trunk is not None
    for field in ("d2", "signal", "beta"):
        np.testing.assert_array_equal(getattr(branch.trace.trajectory, field),
                                      getattr(ref.trajectory, field))
    for path in ("block", "goal", "gripper"):
        np.testing.assert_array_equal(getattr(branch.trace, path), getattr(ref, path))
    solo = run_episode(env, RLController(policy), seed=3, horizon=horizon,
                       signal_key="grasp", has_switch=False)
    np.testing.assert_array_equal(trunk.trajectory.d2, solo.trajectory.d2)


def test_branches_that_depart_together_fork_again_from_each_other(tmp_path: Path) -> None:
    """Two branches depart at step 10 with the same action and go on together; a third
    departs with them and leaves them at step 12: every trace is the one from reset."""
    job = next(j for j in _plan(tmp_path, families=("push-mass",)) if j.controller == "rl")
    assert job.policy is not None
    policy = _policy(job.policy)
    env = make_env(job.env)

    def late(pol: Any) -> Any:
        inner = _departing(pol, 10)

        class Late(type(inner)):  # type: ignore[misc]
            def act(self, obs: Any, info: Any) -> Any:
                a = super().act(obs, info)
                return a if self.t < 12 else np.array([-1.0, 0.0, 0.0, a[3]])

        return Late(pol)

    makers = [lambda p: _departing(p, 10), lambda p: _departing(p, 10), late]
    refs = [run_episode(env, m(policy), seed=4, horizon=job.env.horizon, signal_key="contact",
                        has_switch=False, keep_paths=True) for m in makers]
    branches = [Branch(m(SharedForward(policy)), has_switch=False) for m in makers]
    run_shared(env, RLController(policy), branches, seed=4, horizon=job.env.horizon,
               signal_key="contact", trunk_needed=False, keep_paths=True)
    for b, ref in zip(branches, refs, strict=True):
        assert b.departed == 10 and b.trace is not None
        np.testing.assert_array_equal(b.trace.trajectory.d2, ref.trajectory.d2)
        np.testing.assert_array_equal(b.trace.trajectory.beta, ref.trajectory.beta)
        np.testing.assert_array_equal(b.trace.gripper, ref.gripper)
    assert refs[0].gripper is not None and refs[2].gripper is not None
    assert not np.array_equal(refs[0].gripper, refs[2].gripper)  # the third left at 12


@pytest.mark.parametrize("family", ["push-far-friction", "pnp-mass", "push-circle-speed",
                                    "pnp-gain-drift", "push-block-bias", "pnp-track-speed"])
def test_a_snapshot_puts_the_episode_back(family: str) -> None:
    """Step, snapshot, step on, restore, step again with the same actions: the same
    observations, infos and rewards, bit for bit (model edits, moving goals, biases and
    drifting gains included)."""
    fams = {f.name: f for f in atlas_families()}
    if family not in fams:
        pytest.skip(f"no family {family}")
    env = make_env(fams[family].severities[-1].env)
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, size=(40, 4))
    env.reset(seed=5)
    for a in acts[:15]:
        env.step(a)
    state = EnvState(env)

    def roll() -> list[Any]:
        out = []
        for a in acts[15:]:
            obs, r, term, trunc, info = env.step(a)
            out.append((obs["observation"].tobytes(), obs["desired_goal"].tobytes(),
                        obs["achieved_goal"].tobytes(), r, term, trunc,
                        sorted((k, repr(v)) for k, v in info.items())))
            if term or trunc:
                break
        return out

    first = roll()
    state.restore(env)
    assert roll() == first


def test_shared_forward_computes_once_and_hands_out_copies() -> None:
    calls = []

    def policy(obs: Any) -> Any:
        calls.append(1)
        return np.asarray(obs["observation"][:4], dtype=np.float64) * 0.5

    f = SharedForward(policy)
    obs = {"observation": np.arange(6.0), "desired_goal": np.zeros(3)}
    a, b = f(obs), f({k: v.copy() for k, v in obs.items()})
    assert len(calls) == 1 and a is not b
    np.testing.assert_array_equal(a, b)
    a[0] = 99.0
    assert f(obs)[0] == 0.0
    f({"observation": np.arange(6.0), "desired_goal": np.ones(3)})  # another goal
    assert len(calls) == 2


def test_execute_with_and_without_sharing_gives_the_same_store(tmp_path: Path) -> None:
    """The runner, two workers: the records of ``share_prefix`` on and off agree, and a
    controller that does not declare ``forks`` runs alone."""
    jobs = [j for j in _plan(tmp_path / "p", families=("push-reverse-xy",))
            if j.seed == 0]
    on, _ = execute(jobs, tmp_path / "on", RunOptions(jobs=2, progress=False))
    off, _ = execute(jobs, tmp_path / "off", RunOptions(jobs=2, progress=False,
                                                        share_prefix=False))
    assert [_same(a, b) for a, b in zip(on, off, strict=True)] == [[]] * len(jobs)
    assert all(len(u) == 1 for u in units(jobs, share_prefix=False))
    es_only = [j for j in jobs if not controller_spec(j.controller).needs_policy]
    assert es_only and all(fork_key(j) is None for j in es_only)


def test_share_prefix_is_validated() -> None:
    with pytest.raises(ValueError, match="share_prefix must be true or false, got 'yes'"):
        RunOptions(share_prefix="yes")  # type: ignore[arg-type]
