"""What ``esdrl atlas`` costs: measured per-step cost per controller, and the plan's estimate.

Runs a sample of the quick plan's episodes (seed 0 of every distinct env and controller,
the policy controllers on one rung) in this process and times them with both clocks:
CPU time (``process_time``: what the episode costs on an idle core) and wall-clock
(what it took on this machine now, with whatever else is running). Prints, side by side,
the per-step cost of each controller on each clock and their ratio (the machine's
contention), then the plan sizes of ``--quick`` and the full run and their estimated
wall-clock on ``--jobs`` idle cores.

    python benchmarks/atlas_cost.py [--ladder DIR] [--jobs 2]

The estimate is an upper bound in steps (every episode at its full horizon; blocks that
leave the table end early) and assumes the workers scale linearly.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

from esdrl.experiments.atlas.plan import AtlasConfig, plan_atlas
from esdrl.experiments.jobs import run_job


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ladder", default=None, help="folder searched for rung.json")
    ap.add_argument("--jobs", type=int, default=2, help="workers to estimate for")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        quick = plan_atlas(AtlasConfig(quick=True, ladder=args.ladder), Path(tmp) / "q")
        full = plan_atlas(AtlasConfig(ladder=args.ladder), Path(tmp) / "f")
        seen: set[tuple[str, str]] = set()
        sample = []
        for job in sorted(quick.jobs, key=lambda j: (j.seed, -(j.policy is not None))):
            key = (json.dumps(job.env.to_dict(), sort_keys=True), job.controller)
            if job.seed == 0 and key not in seen:
                seen.add(key)
                sample.append(job)
        cpu: dict[str, float] = defaultdict(float)
        wall: dict[str, float] = defaultdict(float)
        steps: dict[str, int] = defaultdict(int)
        for job in sample:
            run_job(job)  # warm: env built, policy loaded
        for job in sample:
            c0, w0 = time.process_time(), time.perf_counter()
            rec = run_job(job)
            cpu[job.controller] += time.process_time() - c0
            wall[job.controller] += time.perf_counter() - w0
            steps[job.controller] += int(rec["steps"])
    print(f"{len(sample)} sampled episodes, {sum(steps.values())} env steps")
    print(f"{'controller':<20}{'steps':>8}{'CPU ms/step':>14}{'wall ms/step':>14}"
          f"{'wall/CPU':>10}")
    cost = {}
    for c in steps:
        cost[c] = cpu[c] / steps[c]
        print(f"{c:<20}{steps[c]:>8}{cost[c] * 1e3:>14.3f}{wall[c] / steps[c] * 1e3:>14.3f}"
              f"{wall[c] / cpu[c]:>10.2f}")
    for name, plan in (("--quick", quick), ("full", full)):
        core_s = sum(j.env.horizon * cost[j.controller] for j in plan.jobs)
        print(f"{name:<8}: {len(plan.jobs):>6} episodes, {plan.env_steps:>10,} env steps "
              f"(at most): {core_s / 60:6.1f} core-min, {core_s / 60 / args.jobs:6.1f} min "
              f"on {args.jobs} idle cores")


if __name__ == "__main__":
    main()
