"""Training runs side by side: throughput, held-out success, and learning curves by env steps.

Reads each run folder written by ``esdrl train`` (``metrics.csv``, ``policy.json``) and, if
present, ``RUN.eval.json`` beside it (``esdrl eval RUN --json``), and prints

* per run: epochs, env steps and updates reached, wall-clock, env steps/s, updates/s, and
  the held-out success with its 95% Wilson interval;
* per group: the same summed or pooled over its runs (success pooled over all episodes);
* the learning curves per epoch (one epoch = the same env steps in every run): each
  group's mean training success and mean in-training evaluation success over its runs, up
  to the last epoch every run of both groups reached, with the mean difference.

Comparing by env steps, not wall-clock, keeps a shared machine's load out of the curves.

    python benchmarks/compare_runs.py --group old=RUN,RUN,RUN --group new=RUN,RUN,RUN
        [--plot curves.png]
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from esdrl.stats import wilson_interval


def read_run(run: Path) -> dict[str, Any]:
    with (run / "metrics.csv").open() as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    meta = json.loads((run / "policy.json").read_text())
    out: dict[str, Any] = {"name": run.name, "rows": rows, "env_steps": meta["env_steps"],
                           "updates": meta["updates"], "wall_s": meta["wall_s"],
                           "epochs": meta["epochs"]}
    ev = run.with_name(run.name + ".eval.json")
    if ev.is_file():
        e = json.loads(ev.read_text())
        out["successes"] = round(e["success_rate"] * e["episodes"])
        out["episodes"] = e["episodes"]
    return out


def fmt_success(k: int | None, n: int | None) -> str:
    if k is None or n is None:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.0%} ({lo:.0%}-{hi:.0%})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--group", action="append", required=True, metavar="NAME=RUN[,RUN...]")
    ap.add_argument("--plot", type=Path, help="also draw the curves to this PNG")
    args = ap.parse_args()
    groups: dict[str, list[dict[str, Any]]] = {}
    for spec in args.group:
        name, _, runs = spec.partition("=")
        groups[name] = [read_run(Path(r)) for r in runs.split(",")]

    print(f"{'run':16s} {'epochs':>6s} {'env steps':>10s} {'updates':>8s} {'wall s':>7s} "
          f"{'steps/s':>8s} {'upd/s':>6s}  held-out success (95% Wilson)")
    for name, runs in groups.items():
        for r in runs:
            print(f"{name + ' ' + r['name']:16s} {r['epochs']:6d} {r['env_steps']:10d} "
                  f"{r['updates']:8d} {r['wall_s']:7.1f} {r['env_steps'] / r['wall_s']:8.1f} "
                  f"{r['updates'] / r['wall_s']:6.1f}  "
                  f"{fmt_success(r.get('successes'), r.get('episodes'))}")
        steps = sum(r["env_steps"] for r in runs)
        upd = sum(r["updates"] for r in runs)
        wall = sum(r["wall_s"] for r in runs)
        has = all("successes" in r for r in runs)
        k = sum(r["successes"] for r in runs) if has else None
        n = sum(r["episodes"] for r in runs) if has else None
        print(f"{name + ' (all)':16s} {'':6s} {steps / len(runs):10.0f} {upd / len(runs):8.0f} "
              f"{wall / len(runs):7.1f} {steps / wall:8.1f} {upd / wall:6.1f}  "
              f"{fmt_success(k, n)}   (mean per run; rates pooled)")
        print()

    names = list(groups)
    n_epochs = min(len(r["rows"]) for runs in groups.values() for r in runs)
    print(f"Learning curves, mean over each group's runs, epochs 1-{n_epochs} (one epoch = "
          f"{int(groups[names[0]][0]['rows'][0]['env_steps'])} env steps)")
    head = "".join(f" {n + ' train':>11s} {n + ' eval':>10s}" for n in names)
    print(f"{'epoch':>5s} {'env steps':>9s}{head}", end="")
    if len(names) == 2:
        print(f" {'d train':>8s} {'d eval':>7s}")
    else:
        print()
    curves: dict[str, dict[str, Any]] = {}
    for name, runs in groups.items():
        curves[name] = {
            key: np.array([[r["rows"][e][key] for e in range(n_epochs)] for r in runs])
            for key in ("success_rate", "eval_success_rate")
        }
    for e in range(n_epochs):
        steps = int(groups[names[0]][0]["rows"][e]["env_steps"])
        line = f"{e + 1:5d} {steps:9d}"
        for name in names:
            c = curves[name]
            line += (f" {c['success_rate'][:, e].mean():11.3f} "
                     f"{c['eval_success_rate'][:, e].mean():10.3f}")
        if len(names) == 2:
            a, b = curves[names[1]], curves[names[0]]
            dt = a["success_rate"][:, e].mean() - b["success_rate"][:, e].mean()
            de = a["eval_success_rate"][:, e].mean() - b["eval_success_rate"][:, e].mean()
            line += f" {dt:+8.3f} {de:+7.3f}"
        print(line)
    if len(names) == 2:
        a, b = curves[names[1]], curves[names[0]]
        d = a["success_rate"].mean(axis=0) - b["success_rate"].mean(axis=0)
        spread = np.concatenate([a["success_rate"], b["success_rate"]]).std(axis=0, ddof=1)
        print(f"\nTraining success, {names[1]} - {names[0]}, over epochs 1-{n_epochs}: mean "
              f"{d.mean():+.3f}, largest |difference| {np.abs(d).max():.3f}; the seeds' own "
              f"spread (std over all {a['success_rate'].shape[0] + b['success_rate'].shape[0]}"
              f" runs per epoch) has median {np.median(spread):.3f}")
    if args.plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 4))
        colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
        for (name, runs), color in zip(groups.items(), colors, strict=False):
            for i, r in enumerate(runs):
                x = [row["env_steps"] for row in r["rows"]]
                y = [row["success_rate"] for row in r["rows"]]
                ax.plot(x, y, color=color, alpha=0.8, lw=1.2,
                        label=name if i == 0 else None)
        ax.set_xlabel("env steps")
        ax.set_ylabel("training success per epoch")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(f"\nwrote {args.plot.name}")


if __name__ == "__main__":
    main()
