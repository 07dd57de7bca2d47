"""How long ``esdrl --help``, ``--version`` and ``CMD --help`` take to answer, before and after.

Each command is started ``--runs`` times as a fresh process (``python -m esdrl.cli ...``,
what the console script does), the trees interleaved run by run so that both see the same
load; it prints each median (and min-max) and the ratio of medians, before / after.

    python benchmarks/cli_startup.py --before main --runs 15   # a git ref, exported to /tmp
    python benchmarks/cli_startup.py --before /path/to/old/checkout
    python benchmarks/cli_startup.py                           # this tree only
    python benchmarks/cli_startup.py --before REF --work       # and commands that do work

``--work`` adds three that load policies and run episodes: ``esdrl eval fetch-push
--episodes 1``, ``esdrl atlas --plan --quick``, and a process that does what an atlas or
reproduce worker does (imports :mod:`esdrl.experiments.jobs`, loads the shipped push
policy, runs one 20-step ES-DRL episode).

The interpreter is this one (``sys.executable``), so both trees use the same installed
dependencies; ``PYTHONPATH`` points each run at its tree's ``src``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
COMMANDS = (("--help",), ("--version",), ("train", "--help"), ("atlas", "--help"),
            ("rollout", "--help"))
WORKER = (
    "from esdrl.control import ESParams\n"
    "from esdrl.experiments.episode import EnvSpec\n"
    "from esdrl.experiments.jobs import EpisodeJob, PolicyRef, run_job\n"
    "from esdrl.rl.pretrained import pretrained_dir\n"
    "ref = PolicyRef(task='push', path=str(pretrained_dir('push')), sha256='x')\n"
    "run_job(EpisodeJob(experiment='T', variant='push', task='push',\n"
    "    env=EnvSpec('esdrl/FetchPush-v0', horizon=20), controller='es-drl', seed=0,\n"
    "    params=ESParams(), reacquire_after=None, policy=ref, settings_version='t'))\n"
)
WORK = (("eval", "fetch-push", "--episodes", "1"), ("atlas", "--plan", "--quick"),
        ("<worker>",))


def _tree(spec: str, tmp: Path) -> Path:
    """A folder holding ``src/esdrl``: ``spec`` itself, or the git ref ``spec`` exported."""
    p = Path(spec)
    if (p / "src" / "esdrl").is_dir():
        return p
    dest = tmp / "before"
    dest.mkdir()
    blob = subprocess.run(["git", "-C", str(HERE), "archive", spec, "src"], check=True,
                          capture_output=True).stdout
    archive = tmp / "before.tar"
    archive.write_bytes(blob)
    with tarfile.open(archive) as tar:
        tar.extractall(dest, filter="data")
    return dest


def _once(tree: Path, args: tuple[str, ...]) -> float:
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "ESDRL_DISABLE_PLUGIN_AUTOLOAD": "1"}
    t0 = time.perf_counter()
    argv = ["-c", WORKER] if args == ("<worker>",) else ["-m", "esdrl.cli", *args]
    subprocess.run([sys.executable, *argv], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tree)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", default=None, help="a git ref or a checkout (folder with src/)")
    ap.add_argument("--after", default=str(HERE), help="default: this checkout")
    ap.add_argument("--runs", type=int, default=11)
    ap.add_argument("--work", action="store_true", help="also commands that load policies "
                    "and run episodes (see above)")
    a = ap.parse_args()
    commands = COMMANDS + WORK if a.work else COMMANDS
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"after": Path(a.after)}
        if a.before:
            trees = {"before": _tree(a.before, Path(tmp)), **trees}
        times: dict[tuple[str, tuple[str, ...]], list[float]] = {
            (t, c): [] for t in trees for c in commands}
        for _ in range(a.runs):
            for c in commands:
                for t, tree in trees.items():  # interleaved: same load for both
                    times[(t, c)].append(_once(tree, c))
    print(f"{a.runs} runs each, interleaved; load average at the end "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"{'command':<32}" + "".join(f"{t + ' median (min-max) s':>32}" for t in trees)
          + ("   before / after" if len(trees) == 2 else ""))
    for c in commands:
        name = "a worker's episode" if c == ("<worker>",) else "esdrl " + " ".join(c)
        row = f"{name:<32}"
        med = {}
        for t in trees:
            v = times[(t, c)]
            med[t] = statistics.median(v)
            row += f"{f'{med[t]:.3f} ({min(v):.3f}-{max(v):.3f})':>32}"
        if len(trees) == 2:
            row += f"   {med['before'] / med['after']:.1f}x"
        print(row)


if __name__ == "__main__":
    main()
