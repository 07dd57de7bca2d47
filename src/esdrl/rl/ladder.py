"""A ladder of policies: snapshots of one training run at chosen in-distribution successes.

Where ES helps a learned policy may depend on how good the policy is, so the robustness
atlas runs every controller on a *ladder* of policies of one task, from weak to strong.
A rung is a snapshot (``esdrl train --snapshot-every N`` keeps ``snapshots/epoch-NNNN/``)
whose measured success is nearest a target (30, 50, 70, 90%).

Selection and measurement use disjoint episodes, so a rung's reported success is not
biased by the choice: every snapshot is scored on ``select_episodes`` episodes of the
evaluation stream with ``select_seed``; the chosen snapshot is then measured on
``episodes`` held-out episodes with ``eval_seed`` (another seed of that stream, hence other
reset seeds: :func:`esdrl.rl.train.episode_seed`), and that second number, with its
Wilson interval, is what ``rung.json`` and the rung's README state.

A rung folder is a normal policy folder (``policy.json``, ``policy.safetensors``) plus
``rung.json`` and ``README.md``; :func:`write_rung_record` also marks a shipped policy as
the top rung.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from esdrl.envs.randomize import parse_randomize
from esdrl.outdir import claim_output_dir
from esdrl.rl.checkpoint import atomic_write_text
from esdrl.rl.evaluate import EvalResult, evaluate_policy
from esdrl.rl.policy import load_policy

__all__ = ["RUNG_FILE", "Rung", "make_ladder", "score_snapshots", "write_rung_record"]

RUNG_FILE = "rung.json"
POLICY_FILES = ("policy.json", "policy.safetensors")


@dataclass(frozen=True)
class Rung:
    task: str
    name: str
    success: float
    success_ci95: tuple[float, float]
    episodes: int
    eval_seed: int
    env_steps: int
    epochs: int
    selection: dict[str, Any]
    command: str
    kind: str = "nominal"
    """``"nominal"`` (trained on the nominal task) or ``"dr"`` (domain-randomised)."""
    randomize: dict[str, list[float]] | None = None
    """The training ranges of a ``"dr"`` policy (:mod:`esdrl.envs.randomize`)."""

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["success_ci95"] = list(self.success_ci95)
        return d


def score_snapshots(
    run_dir: Path, *, episodes: int, seed: int,
    progress: Callable[[str, EvalResult], None] | None = None,
) -> dict[str, EvalResult]:
    """Success of every snapshot of ``run_dir`` on the selection episodes."""
    snaps = sorted((run_dir / "snapshots").glob("epoch-*"))
    if not snaps:
        raise ValueError(f"{run_dir}: no snapshots/epoch-* (train with --snapshot-every N)")
    out: dict[str, EvalResult] = {}
    for d in snaps:
        res = evaluate_policy(load_policy(d), episodes=episodes, seed=seed)
        out[d.name] = res
        if progress is not None:
            progress(d.name, res)
    return out


def _readme(rung: Rung, source: str) -> str:
    lo, hi = rung.success_ci95
    sel = rung.selection
    return (
        f"# {rung.name}: a rung of the {rung.task} policy ladder\n\n"
        f"Snapshot `{source}` of one `esdrl train` run, chosen as the snapshot whose success on "
        f"{sel['episodes']} selection episodes (eval seed {sel['seed']}) was nearest "
        f"{sel['target']:.0%} (it scored {sel['success']:.0%}).\n\n"
        f"- in-distribution success over {rung.episodes} held-out episodes (eval seed "
        f"{rung.eval_seed}, disjoint from the selection episodes and from training): "
        f"**{rung.success:.1%}** (95% Wilson CI {lo:.1%}-{hi:.1%})\n"
        f"- training: {rung.epochs} epochs, {rung.env_steps:,} env steps\n"
        f"- made by: `{rung.command}`\n\n"
        f"Measure it again with `esdrl eval <this folder> --episodes {rung.episodes} "
        f"--seed {rung.eval_seed}`.\n"
    )


def make_ladder(
    run_dir: str | Path,
    out_dir: str | Path,
    *,
    targets: Sequence[float] = (0.3, 0.5, 0.7, 0.9),
    select_episodes: int = 100,
    select_seed: int = 1,
    episodes: int = 200,
    eval_seed: int = 0,
    train_command: str = "",
    log: Callable[[str], None] = print,
) -> list[Rung]:
    """Pick one snapshot per target success and write ``out_dir/<task>-<NN>/`` rungs."""
    run_dir = Path(run_dir)
    for t in targets:
        if not 0.0 < t < 1.0:
            raise ValueError(f"targets: each must lie in (0, 1), got {t!r}")
    if select_seed == eval_seed:
        raise ValueError(
            f"select_seed and eval_seed must differ (both {eval_seed!r}): a rung's success "
            "is measured on episodes its selection did not see"
        )
    out_dir = claim_output_dir(out_dir, "ladder", option="out_dir")  # before any work
    scores = score_snapshots(
        run_dir, episodes=select_episodes, seed=select_seed,
        progress=lambda name, r: log(f"  {name}: selection success {r.success_rate:.2f}"),
    )
    rungs: list[Rung] = []
    for t in targets:
        # nearest to the target; the earliest snapshot among equals
        name = min(scores, key=lambda n: (abs(scores[n].success_rate - t), n))
        src = run_dir / "snapshots" / name
        pol = load_policy(src)
        task = str(pol.meta["task"])
        res = evaluate_policy(pol, episodes=episodes, seed=eval_seed)
        rung = Rung(
            task=task, name=f"{task}-{round(100 * t):02d}", success=res.success_rate,
            success_ci95=res.success_ci95, episodes=episodes, eval_seed=eval_seed,
            env_steps=int(pol.meta["env_steps"]), epochs=int(pol.meta["epochs"]),
            selection={"target": t, "snapshot": name, "episodes": select_episodes,
                       "seed": select_seed, "success": scores[name].success_rate},
            command=train_command,
        )
        dest = out_dir / rung.name
        dest.mkdir(parents=True, exist_ok=True)
        for f in POLICY_FILES:
            shutil.copyfile(src / f, dest / f)
        atomic_write_text(dest / RUNG_FILE, json.dumps(rung.to_dict(), indent=1) + "\n")
        atomic_write_text(dest / "README.md", _readme(rung, f"snapshots/{name}"))
        log(f"{rung.name}: {name}, held-out success {rung.success:.1%} "
            f"[{rung.success_ci95[0]:.1%}, {rung.success_ci95[1]:.1%}]")
        rungs.append(rung)
    return rungs


def write_rung_record(
    policy_dir: str | Path, name: str, *, episodes: int = 200, eval_seed: int = 0,
    command: str = "",
) -> Rung:
    """Measure a finished policy (e.g. a shipped one) and write its ``rung.json``; a policy
    trained with ``--randomize`` gets ``"kind": "dr"`` and its ranges. The success is on
    the nominal task (``esdrl eval``), whatever the training distribution."""
    policy_dir = Path(policy_dir)
    pol = load_policy(policy_dir)
    res = evaluate_policy(pol, episodes=episodes, seed=eval_seed)
    spec = pol.meta.get("config", {}).get("randomize")
    rung = Rung(
        task=str(pol.meta["task"]), name=name, success=res.success_rate,
        success_ci95=res.success_ci95, episodes=episodes, eval_seed=eval_seed,
        env_steps=int(pol.meta["env_steps"]), epochs=int(pol.meta["epochs"]),
        selection={"target": None, "snapshot": "final", "episodes": 0, "seed": None,
                   "success": None},
        command=command, kind="nominal" if spec is None else "dr",
        randomize=None if spec is None else parse_randomize(spec).to_dict(),
    )
    atomic_write_text(policy_dir / RUNG_FILE, json.dumps(rung.to_dict(), indent=1) + "\n")
    return rung
