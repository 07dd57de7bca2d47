"""es-rescue with and without its plant watch, on one atlas cell: successes and final d2.

A diagnosis, not a benchmark of speed and not a selection: it runs the cell's episodes as
the atlas does (the family's env at the severity, full horizon, the shipped top-rung policy,
the committed es-rescue setting of the family's settings key) for RL-only, es-rescue as
committed, and es-rescue with each part of the plant watch switched on
(:mod:`esdrl.control.es_rescue`: flip detector, probation, slow-plant guard), and prints
successes (final d2 < 0.05 m), mean final d2 and, with ``-v``, every episode's handoffs and
reasons. Thresholds are the ones given on the command line, not chosen here: the sweep
chooses them (``esdrl sweep``, kinds ``rescue-action`` and ``rescue-reach``).

Diagnosis seeds only: 3,000,000 and up (disjoint from the atlas's evaluation seeds 0-99,
the confirmation block 2,000,000+, and the sweep's seeds)::

    python benchmarks/rescue_watch.py pnp-reverse-y k=30 --episodes 20
    python benchmarks/rescue_watch.py pnp-gain 0.1 --episodes 20 -v

About 0.25 s per 100-step pick-and-place episode on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from typing import Any

import esdrl  # noqa: F401  (registers the envs)
from esdrl.control import RescueParams, info_needs, make_controller, switch_signal
from esdrl.experiments.episode import make_env, run_episode
from esdrl.experiments.families import atlas_families
from esdrl.experiments.settings import es_params
from esdrl.rl import load_policy
from esdrl.rl.pretrained import pretrained_dir

FIRST_DIAGNOSIS_SEED = 3_000_000
SUCCESS = 0.05


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("family")
    p.add_argument("severity", help="the severity's label, e.g. k=30 or 0.1")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--first-seed", type=int, default=FIRST_DIAGNOSIS_SEED)
    p.add_argument("--flip-steps", type=int, default=3)
    p.add_argument("--flip-c", type=float, default=0.3)
    p.add_argument("--flip-min", type=float, default=0.01)
    p.add_argument("--probation", type=int, default=10)
    p.add_argument("--probation-rise", type=float, default=0.03)
    p.add_argument("--slow-gain", type=float, default=0.2)
    p.add_argument("--policy", default=None,
                   help="a policy folder (a rung of the ladder); default the shipped top rung")
    p.add_argument("-v", "--verbose", action="store_true")
    a = p.parse_args()
    if a.first_seed < FIRST_DIAGNOSIS_SEED:
        p.error(f"--first-seed {a.first_seed}: diagnosis seeds start at "
                f"{FIRST_DIAGNOSIS_SEED:,}")
    fams = {f.name: f for f in atlas_families()}
    if a.family not in fams:
        p.error(f"unknown family {a.family!r}; known: {', '.join(fams)}")
    fam = fams[a.family]
    sevs = {s.label: s for s in fam.severities}
    if a.severity not in sevs:
        p.error(f"{a.family} has no severity {a.severity!r}; known: {', '.join(sevs)}")
    sev = sevs[a.severity]
    base = es_params(fam.settings_key, "es-rescue")
    assert isinstance(base, RescueParams)
    flip = {"flip_steps": a.flip_steps, "flip_c": a.flip_c, "flip_min": a.flip_min}
    prob = {"probation": a.probation, "probation_rise": a.probation_rise}
    slow = {"slow_gain": a.slow_gain, "flip_min": a.flip_min}
    variants: dict[str, dict[str, Any] | None] = {"rl": None, "es-rescue": {}}
    if base.half == "action":
        variants |= {"+flip": flip, "+flip+probation": flip | prob}
    variants |= {"+slow": slow}
    if base.half == "action":
        variants |= {"+all": flip | prob | slow}
    env = make_env(sev.env)
    policy = load_policy(a.policy if a.policy else pretrained_dir(fam.task))
    seeds = range(a.first_seed, a.first_seed + a.episodes)
    rung = a.policy or "top rung"
    print(f"{a.family} {a.severity}, {rung}, seeds {seeds.start:,}-{seeds.stop - 1:,}, "
          f"horizon {sev.env.horizon}")
    for name, over in variants.items():
        final = []
        for seed in seeds:
            if over is None:
                ctrl = make_controller("rl", task=fam.task, policy=policy)
            else:
                ctrl = make_controller("es-rescue", task=fam.task, policy=policy,
                                       params=dataclasses.replace(base, **over))
            tr = run_episode(env, ctrl, seed=seed, horizon=sev.env.horizon,
                             signal_key=switch_signal(fam.task), has_switch=True,
                             needs=info_needs("es-rescue", fam.task))
            final.append(float(tr.trajectory.d2[-1]))
            sup = getattr(ctrl, "supervisor", None)
            if a.verbose and sup is not None:
                print(f"  {name} {seed}: d2 {final[-1]:.3f} handoffs {sup.handoffs} "
                      f"{sup.reasons}")
        wins = sum(d < SUCCESS for d in final)
        print(f"{name:18s} {wins:2d}/{len(final)} successes, mean final d2 "
              f"{statistics.fmean(final):.4f} m", flush=True)
    env.close()


if __name__ == "__main__":
    main()
