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
       and, beside it, ``inset``: the same track   (``x_shift`` = :data:`E3_INSET_X_SHIFT`)
       moved in x so that it stays over the table
E4     beyond the paper: block mass x3, actuation  nominal tasks + :mod:`esdrl.envs.wrappers`
       gain 0.5, xy commands reversed at step 10   (100 / 60)
=====  ==========================================  ===========================================

E4 runs on the nominal tasks with a longer horizon than training's 50 steps, so a controller
that adapts has time to; its ES setting is the nominal task's (chosen without the shift).
E3's ``inset`` cell is a sensitivity check of the paper's geometry, not a cell of the paper:
eq. goalPP centred at x_c = 0.75 x_max takes the goal beyond the table's near edge for 23%
of the steps, where a carried block is over the floor; ``inset`` moves the whole track (and
the block's start) +6.25 cm in x, so that a block held at the goal stays over the table top.
It uses E3's ES setting (chosen on the paper's geometry), and the sweep never runs it.

Evaluation seeds are ``first_seed .. first_seed + n - 1`` (default from :data:`EVAL_SEED0`;
``--first-seed`` checks a result on seeds no run has used); the sweep's are
:data:`SWEEP_SEED0` .. :data:`SWEEP_SEED_END` - 1, and an evaluation range that overlaps them
is refused (:func:`eval_seeds`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from esdrl.control.base import Task
from esdrl.envs.registry import env_task
from esdrl.experiments.episode import EnvSpec
from esdrl.rl.seeding import SEED_MAX

__all__ = [
    "E3_INSET_X_SHIFT",
    "EVAL_SEED0",
    "EXPERIMENTS",
    "SWEEP_SEED0",
    "SWEEP_SEED_END",
    "Variant",
    "eval_seeds",
    "experiment_variants",
    "sweep_seeds",
]

EXPERIMENTS = ("E0", "E1", "E2", "E3", "E4")
EVAL_SEED0 = 0
#: The sweep's seeds: SWEEP_SEED0 .. SWEEP_SEED_END - 1 (a sweep uses the first few dozen).
SWEEP_SEED0 = 1_000_000
SWEEP_SEED_END = 2_000_000
#: E3 inset: eq. goalPP's smallest x is x_c - r = 1.1625 - 0.15 = 1.0125 m; moved by
#: 1.05 + 0.025 - 1.0125 = 0.0625 m, the whole footprint of a block centred on the goal
#: (half-size 0.025 m) stays over the table top (x >= 1.05), and the largest x, 1.375 m,
#: stays in the reach box (x <= 1.50). Checked against the track by the tests.
E3_INSET_X_SHIFT = 0.0625


@dataclass(frozen=True)
class Variant:
    """One env of an experiment, and the ES setting (a key of the settings) it uses."""

    experiment: str
    variant: str
    task: Task
    env: EnvSpec
    settings_key: str
    description: str
    sensitivity_of: str | None = None
    """The variant of the same experiment this one changes one thing of, as a sensitivity
    check (E3 ``inset``: ``track3d``'s track moved over the table); None for the
    experiment's own cells. The sweep never runs a sensitivity variant."""


def _int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return value


def eval_seeds(n: int, first_seed: int = EVAL_SEED0) -> list[int]:
    """The n evaluation reset seeds, ``first_seed`` .. ``first_seed + n - 1``.

    Refused (one line naming the values): n < 1, a negative first seed, a range past
    :data:`~esdrl.rl.seeding.SEED_MAX` (what ``--seed`` takes), and a range that overlaps
    the sweep's seeds (the settings were chosen on those).

    >>> eval_seeds(3, first_seed=5_000_000)
    [5000000, 5000001, 5000002]
    """
    n, first = _int("number of seeds", n), _int("first_seed", first_seed)
    if n < 1:
        raise ValueError(f"number of seeds must be >= 1, got {n!r}")
    if first < 0:
        raise ValueError(f"first_seed must be >= 0 (a reset seed), got {first!r}")
    last = first + n - 1
    if last > SEED_MAX:
        raise ValueError(f"first_seed {first} with {n} seeds gives seeds {first}..{last}, past "
                         f"the largest reset seed {SEED_MAX}; choose first_seed <= "
                         f"{SEED_MAX - n + 1}")
    if first < SWEEP_SEED_END and last >= SWEEP_SEED0:
        raise ValueError(
            f"first_seed {first} with {n} seeds gives seeds {first}..{last}, which overlap the "
            f"sweep's seeds {SWEEP_SEED0}..{SWEEP_SEED_END - 1} (the ES settings were chosen "
            f"on them); choose "
            + (f"first_seed <= {SWEEP_SEED0 - n} or " if n <= SWEEP_SEED0 else "")
            + f"first_seed >= {SWEEP_SEED_END}")
    return list(range(first, first + n))


def sweep_seeds(n: int) -> list[int]:
    """The n sweep reset seeds (disjoint from every evaluation seed)."""
    if n < 1 or n > SWEEP_SEED_END - SWEEP_SEED0:
        raise ValueError(f"number of sweep seeds must be in [1, {SWEEP_SEED_END - SWEEP_SEED0}]"
                         f", got {n!r}")
    return list(range(SWEEP_SEED0, SWEEP_SEED0 + n))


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
        out.append(Variant(
            "E3", "inset", "pick-and-place",
            EnvSpec("pick-and-place-track3d", kwargs={"x_shift": E3_INSET_X_SHIFT},
                    horizon=h(2000, 500)),
            "pick-and-place-track3d",
            f"E3's track and block start moved +{E3_INSET_X_SHIFT * 100:g} cm in x, so a block "
            "held at the goal stays over the table (a sensitivity check, not in the paper)",
            sensitivity_of="track3d",
        ))
    if "E4" in experiments:
        hh = h(100, 60)
        for task, env_id, tag in (("push", "esdrl/FetchPush-v0", "push"),
                                  ("pick-and-place", "esdrl/FetchPickAndPlace-v0", "pnp")):
            t = env_task(env_id)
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
