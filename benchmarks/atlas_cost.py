"""What ``esdrl atlas`` costs, measured: prefix sharing against every episode from reset,
per task and controller, and the cost model every estimate derives from.

Runs the fixed subset of the full atlas (:data:`esdrl.experiments.atlas.cost.
BENCHMARK_SUBSET`: both tasks, every controller and rung) twice through the runner with
``--jobs`` workers, once with prefix sharing and once every episode from reset, and
prints side by side, per task and controller, the seconds per planned step of each (the
records' ``wall_s`` over their horizons) and their ratio, then both runs' wall-clock and
its ratio, and checks that the two runs' records agree field for field (``wall_s``
aside). Then the estimates of ``--quick`` and the full plan on ``--jobs`` idle cores.

    python benchmarks/atlas_cost.py [--jobs 2] [--write]

``--write`` rewrites the committed model (``src/esdrl/experiments/atlas/cost_model.json``)
from this run; run it on idle cores (the model is a per-core cost).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from esdrl.experiments.atlas.cost import (
    BENCHMARK_SUBSET,
    COST_MODEL_FILE,
    CostModel,
    estimate_s,
    measured_costs,
)
from esdrl.experiments.atlas.plan import AtlasConfig, plan_atlas
from esdrl.experiments.runner import RunOptions, execute
from esdrl.storage import atomic


def matmul_gflops() -> float:
    """A 1-thread 256x256 float32 matmul's rate (the machine's speed, noted with the model)."""
    a = np.random.default_rng(0).standard_normal((256, 256)).astype(np.float32)
    best = float("inf")
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(50):
            a @ a
        best = min(best, (time.perf_counter() - t) / 50)
    return 2 * 256**3 / best / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (and cores "
                    "the estimates are for)")
    ap.add_argument("--write", action="store_true", help="rewrite the committed cost model")
    args = ap.parse_args()
    gflops = matmul_gflops()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        plan = plan_atlas(AtlasConfig(**BENCHMARK_SUBSET), root / "plan")
        horizon = {j.key(): j.env.horizon for j in plan.jobs}
        runs, wall = {}, {}
        for col, share in (("from_reset", False), ("shared", True)):
            t = time.perf_counter()
            runs[col], _ = execute(plan.jobs, root / col, RunOptions(
                jobs=args.jobs, progress=False, share_prefix=share))
            wall[col] = time.perf_counter() - t
        quick = plan_atlas(AtlasConfig(quick=True), root / "q")
        full = plan_atlas(AtlasConfig(), root / "f")
    differ = sum(1 for a, b in zip(runs["shared"], runs["from_reset"], strict=True)
                 for k in set(a) | set(b) if k != "wall_s" and a.get(k) != b.get(k))
    cost = {col: measured_costs(runs[col], horizon) for col in runs}
    print(f"subset {BENCHMARK_SUBSET}: {len(plan.jobs)} episodes, {plan.env_steps:,} planned "
          f"steps, {args.jobs} workers; matmul {gflops:.1f} GFLOP/s (1 thread)")
    print(f"{'task':<16}{'controller':<20}{'from reset':>12}{'shared':>10}{'ratio':>8}"
          "   (ms per planned step)")
    for task in cost["shared"]:
        for c, m in cost["shared"][task].items():
            r = cost["from_reset"][task][c]["s_per_planned_step"]
            s = m["s_per_planned_step"]
            print(f"{task:<16}{c:<20}{r * 1e3:>12.3f}{s * 1e3:>10.3f}{r / s:>8.2f}")
    print(f"wall-clock: from reset {wall['from_reset']:.1f} s, shared {wall['shared']:.1f} s: "
          f"{wall['from_reset'] / wall['shared']:.2f}x; fields differing: {differ}")
    model = CostModel(
        per_step_s={col: {t: {c: m["s_per_planned_step"] for c, m in by.items()}
                          for t, by in cost[col].items()} for col in cost},
        measured=f"measured {time.strftime('%Y-%m-%d')} by benchmarks/atlas_cost.py, "
                 f"{args.jobs} workers, matmul {gflops:.0f} GFLOP/s")
    plans = {}
    for name, p in (("quick", quick), ("full", full)):
        plans[name] = {"episodes": len(p.jobs), "planned_steps": p.env_steps,
                       "core_s": round(estimate_s(p.jobs, model), 1)}
        for col in ("shared", "from_reset"):
            core_s = estimate_s(p.jobs, model, shared=col == "shared")
            print(f"{name:<8} {col:<11}: {len(p.jobs):>6} episodes, {p.env_steps:>10,} "
                  f"planned steps: {core_s / 60:6.1f} core-min, "
                  f"{core_s / 60 / args.jobs:6.1f} min on {args.jobs} idle cores")
    if args.write:
        atomic.write_json(COST_MODEL_FILE, replace(model, plans=plans).to_dict())
        print(f"wrote {COST_MODEL_FILE.name}")


if __name__ == "__main__":
    main()
