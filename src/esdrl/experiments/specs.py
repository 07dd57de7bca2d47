"""The experiments E0-E4: which env, task, horizon and ES setting each cell uses.

=====  ==========================================  ===========================================
id     what                                        env (horizon, full / quick)
=====  ==========================================  ===========================================
E0     nominal tasks, in distribution              ``esdrl/FetchPush-v0``,
                                                   ``esdrl/FetchPickAndPlace-v0`` (50 / 50)
E1     friction patches, fixed far goal            ``push-friction-patches`` (400 / 200)
E2     friction patches, goal on a circle          ``push-friction-patches-circle`` (600 / 300)
       (r 0.05 m, period 200 steps)
E3     pick-and-place, 3D goal of eq. goalPP       ``pick-and-place-track3d`` (2000 / 500)
E4     beyond the paper: block mass x3, actuation  nominal tasks + :mod:`esdrl.envs.wrappers`
       gain 0.5, xy commands reversed at step 10   (100 / 60)
=====  ==========================================  ===========================================

E4 runs on the nominal tasks with a longer horizon than training's 50 steps, so a controller
that adapts has time to; its ES setting is the nominal task's (chosen without the shift).
Evaluation seeds start at :data:`EVAL_SEED0`; the sweep's at :data:`SWEEP_SEED0`, so the two
never overlap (checked by :func:`check_disjoint`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from esdrl.control.base import Task
from esdrl.experiments.episode import EnvSpec

__all__ = [
    "EVAL_SEED0",
    "EXPERIMENTS",
    "SWEEP_SEED0",
    "Variant",
    "check_disjoint",
    "eval_seeds",
    "experiment_variants",
    "sweep_seeds",
]

EXPERIMENTS = ("E0", "E1", "E2", "E3", "E4")
EVAL_SEED0 = 0
SWEEP_SEED0 = 1_000_000
_MAX_SEEDS = SWEEP_SEED0 - EVAL_SEED0


@dataclass(frozen=True)
class Variant:
    """One env of an experiment, and the ES setting (a key of the settings) it uses."""

    experiment: str
    variant: str
    task: Task
    env: EnvSpec
    settings_key: str
    description: str


def eval_seeds(n: int) -> list[int]:
    """The n evaluation reset seeds."""
    if not 1 <= n <= _MAX_SEEDS:
        raise ValueError(f"number of seeds must be in [1, {_MAX_SEEDS}], got {n!r}")
    return list(range(EVAL_SEED0, EVAL_SEED0 + n))


def sweep_seeds(n: int) -> list[int]:
    """The n sweep reset seeds (disjoint from every evaluation seed)."""
    if n < 1:
        raise ValueError(f"number of sweep seeds must be >= 1, got {n!r}")
    return list(range(SWEEP_SEED0, SWEEP_SEED0 + n))


def check_disjoint(evaluation: Iterable[int], sweep: Iterable[int]) -> None:
    """Raise if a sweep seed is also an evaluation seed."""
    common = sorted(set(evaluation) & set(sweep))
    if common:
        raise ValueError(f"sweep and evaluation seeds overlap: {common[:5]}")


def _h(full: int, quick: int, is_quick: bool, max_horizon: int | None) -> int:
    h = quick if is_quick else full
    return h if max_horizon is None else min(h, max_horizon)


def experiment_variants(
    experiments: Sequence[str] = EXPERIMENTS, *, quick: bool = False,
    max_horizon: int | None = None,
) -> list[Variant]:
    """The variants of the named experiments (horizons cut to ``max_horizon`` if given)."""
    unknown = [e for e in experiments if e not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; known: {list(EXPERIMENTS)}")

    def h(full: int, q: int) -> int:
        return _h(full, q, quick, max_horizon)

    out: list[Variant] = []
    if "E0" in experiments:
        out += [
            Variant("E0", "push", "push", EnvSpec("esdrl/FetchPush-v0", horizon=h(50, 50)),
                    "push", "FetchPush in distribution (random block and goal)"),
            Variant("E0", "pick-and-place", "pick-and-place",
                    EnvSpec("esdrl/FetchPickAndPlace-v0", horizon=h(50, 50)),
                    "pick-and-place", "FetchPickAndPlace in distribution"),
        ]
    if "E1" in experiments:
        out.append(Variant(
            "E1", "friction-fixed", "push",
            EnvSpec("push-friction-patches", horizon=h(400, 200)),
            "push-friction-patches",
            "push over friction patches mu = 0.8 / 1.2 / 1.5, fixed goal on the far patch",
        ))
    if "E2" in experiments:
        out.append(Variant(
            "E2", "friction-circle", "push",
            EnvSpec("push-friction-patches-circle", horizon=h(600, 300)),
            "push-friction-patches-circle",
            "push over friction patches, goal on a circle (r 0.05 m, period 200 steps)",
        ))
    if "E3" in experiments:
        out.append(Variant(
            "E3", "track3d", "pick-and-place",
            EnvSpec("pick-and-place-track3d", horizon=h(2000, 500)),
            "pick-and-place-track3d",
            "pick-and-place, goal on eq. goalPP (r 0.15 m, T_xy 500, A_z 0.2 m, T_z 4000)",
        ))
    if "E4" in experiments:
        hh = h(100, 60)
        for task, env_id, tag in (("push", "esdrl/FetchPush-v0", "push"),
                                  ("pick-and-place", "esdrl/FetchPickAndPlace-v0", "pnp")):
            t: Task = "push" if task == "push" else "pick-and-place"
            out += [
                Variant("E4", f"{tag}-mass-x3", t,
                        EnvSpec(env_id, wrappers=(("MassScale", {"scale": 3.0}),), horizon=hh),
                        task, f"{task}, block mass x3 (6 kg)"),
                Variant("E4", f"{tag}-gain-0.5", t,
                        EnvSpec(env_id, wrappers=(("ActuationGain",
                                                   {"gains": [0.5, 0.5, 0.5]}),), horizon=hh),
                        task, f"{task}, Cartesian actuation gain 0.5 on x, y, z"),
                Variant("E4", f"{tag}-reversed-xy", t,
                        EnvSpec(env_id, wrappers=(("ActuationGain", {
                            "gains": [-1.0, -1.0, 1.0], "switch_step": 10}),), horizon=hh),
                        task, f"{task}, x and y commands reversed in sign from step 10 on"),
            ]
    return out
