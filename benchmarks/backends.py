"""Wall-clock of ``esdrl atlas --quick`` on the ``local`` and the ``ray`` backend, one run each.

Runs the same command twice, each in a fresh temporary output folder and a fresh process,
``--jobs`` workers each (``local``: spawned worker processes; ``ray``: a local Ray instance
with ``--jobs`` CPUs that the command starts and stops itself), and prints, side by side,
the command's wall-clock (what a user waits, Ray's start and stop included), the episodes'
wall-clock from ``run.json`` and their ratio ray / local. It also checks that both runs
wrote the same atlas records (every field but the wall-clock), so the two timings are of
the same work.

    python benchmarks/backends.py [--jobs 2] [--ladder DIR] [--families F,...] [--figures]

Measured here (2 cores, nothing else running; ``python benchmarks/backends.py``, one run,
2026-12-15, 2,976 episodes, the same records on both):

| backend | command wall-clock | episodes wall-clock | episodes/s |
|---|---|---|---|
| local | 144.6 s | 140.4 s | 21.19 |
| ray | 177.6 s | 173.2 s | 17.18 |
| ray / local | 1.23 | 1.23 | |

On one machine Ray costs 23% here (task dispatch and object transfer per 50-400-step
episode); it pays off only where it brings more cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def _run(backend: str, out: Path, args: argparse.Namespace) -> tuple[float, dict[str, Any]]:
    cmd = [sys.executable, "-m", "esdrl.cli", "atlas", "--quick", "--jobs", str(args.jobs),
           "--backend", backend, "--out", str(out), "--no-progress"]
    if args.ladder:
        cmd += ["--ladder", args.ladder]
    if args.families:
        cmd += ["--families", args.families]
    if not args.figures:
        cmd.append("--no-figures")
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    return wall, json.loads((out / "run.json").read_text())


def _outcomes(out: Path) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "wall_s"}
            for r in json.loads((out / "atlas.json").read_text())]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--jobs", type=int, default=2, help="workers (processes or Ray CPUs)")
    ap.add_argument("--ladder", default=None, help="folder searched for rung.json")
    ap.add_argument("--figures", action="store_true", help="also draw the figures")
    ap.add_argument("--families", default=None, help="a subset (default: all, as --quick)")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in ("local", "ray"):
            out = Path(tmp) / backend
            wall, run = _run(backend, out, args)
            rows[backend] = (wall, float(run["episodes_wall_s"]), int(run["new_episodes"]))
            print(f"{backend}: {wall:.1f} s", flush=True)
        same = _outcomes(Path(tmp) / "local") == _outcomes(Path(tmp) / "ray")
    subset = f" --families {args.families}" if args.families else ""
    print(f"\nesdrl atlas --quick{subset} --jobs {args.jobs}, {rows['local'][2]} episodes "
          f"({os.cpu_count()} cores on this machine)")
    print(f"{'backend':<8}{'command s':>12}{'episodes s':>12}{'episodes/s':>12}")
    for b, (wall, ep_s, n) in rows.items():
        print(f"{b:<8}{wall:>12.1f}{ep_s:>12.1f}{n / ep_s:>12.2f}")
    lw, le, _ = rows["local"]
    rw, re_, _ = rows["ray"]
    print(f"{'ray/local':<8}{rw / lw:>12.2f}{re_ / le:>12.2f}")
    print(f"same atlas records on both backends: {'yes' if same else 'NO'}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
