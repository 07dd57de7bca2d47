"""A ladder of policies: snapshots of one training run at chosen in-distribution successes.

Where ES helps a learned policy may depend on how good the policy is, so the robustness
atlas runs every controller on a *ladder* of policies of one task, from weak to strong.
A rung is a snapshot (``esdrl train --snapshot-every N`` keeps ``snapshots/epoch-NNNN/``)
whose measured success is nearest a target (30, 50, 70, 90%).

Selection and measurement use disjoint episodes, so a rung's reported success is not
biased by the choice: every snapshot is scored on ``select_episodes`` episodes of the
evaluation stream with ``select_seed``; the chosen snapshot is then measured on
``episodes`` held-out episodes with ``eval_seed`` (another seed of that stream, hence other
reset seeds: :func:`esdrl.rl.seeding.episode_seed`), and that second number, with its
Wilson interval, is what ``rung.json`` and the rung's README state.

A rung folder is a normal policy folder (``policy.json``, ``policy.safetensors``) plus
``rung.json`` and ``README.md``; :func:`write_rung_record` also marks a shipped policy as
the top rung. The format of ``rung.json`` lives here alone: :class:`Rung` is what is
written and what :func:`read_rung` reads back (the robustness atlas reads rungs through it,
:mod:`esdrl.experiments.atlas.rungs`)::

    {"task": "push", "name": "push-30", "success": 0.305, "success_ci95": [0.245, 0.372],
     "episodes": 200, "eval_seed": 0, "env_steps": 60000, "command": "esdrl train ...",
     "kind": "nominal"}

``kind`` (optional, default ``"nominal"``) is ``"dr"`` for a domain-randomised policy, which
then states its training ranges, ``"randomize": {"friction": [0.5, 5], ...}``. Reading a
rung never executes code from it (JSON only; the policy beside it is safetensors).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.envs.randomize import RandomizeRanges, parse_randomize
from esdrl.rl.evaluate import EvalResult, evaluate_policy
from esdrl.rl.policy import load_policy
from esdrl.rl.pretrained import PRETRAINED
from esdrl.storage import atomic
from esdrl.storage.outdir import claim_output_dir, release_output_dir

__all__ = ["KINDS", "RUNG_FILE", "Rung", "make_ladder", "read_rung", "score_snapshots",
           "write_rung_record"]

RUNG_FILE = "rung.json"
POLICY_FILES = ("policy.json", "policy.safetensors")
#: What a rung was trained on: the nominal task, or under domain randomisation.
KINDS = ("nominal", "dr")


@dataclass(frozen=True)
class Rung:
    """One policy of the ladder and its measured in-distribution success.

    Attributes:
        task: ``"push"`` or ``"pick-and-place"``.
        name: unique per task, e.g. ``"push-30"``.
        success: success rate over ``episodes`` held-out episodes (None: not measured,
            only for a shipped policy without a ``rung.json``).
        success_ci95: its 95% Wilson interval.
        episodes: held-out episodes behind ``success``.
        eval_seed: first reset seed of those episodes.
        env_steps: training env steps (None if not stated).
        command: the command that produced the policy.
        path: the policy folder (where the rung was read from; not written to ``rung.json``).
        kind: ``"nominal"`` or ``"dr"`` (domain-randomised training).
        randomize: a ``"dr"`` rung's training ranges, name -> (LO, HI)
            (:mod:`esdrl.envs.randomize`); None otherwise.
        epochs: training epochs (None if not stated).
        selection: how the snapshot was chosen (target, snapshot, episodes, seed, success).
    """

    task: str
    name: str
    success: float | None
    success_ci95: tuple[float, float] | None
    episodes: int | None
    eval_seed: int | None
    env_steps: int | None
    command: str
    path: Path
    kind: str = "nominal"
    randomize: dict[str, tuple[float, float]] | None = None
    epochs: int | None = None
    selection: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        """The rung as ``rung.json`` holds it (without ``path``: a file names no folder)."""
        return {
            "task": self.task, "name": self.name, "success": self.success,
            "success_ci95": list(self.success_ci95) if self.success_ci95 else None,
            "episodes": self.episodes, "eval_seed": self.eval_seed,
            "env_steps": self.env_steps, "epochs": self.epochs, "selection": self.selection,
            "command": self.command, "kind": self.kind,
            "randomize": None if self.randomize is None else {
                k: list(v) for k, v in self.randomize.items()},
        }


def _fail(path: Path, msg: str) -> ValueError:
    return ValueError(f"{path}: {msg}")


def _int(path: Path, d: dict[str, Any], key: str, *, required: bool) -> int | None:
    v = d.get(key)
    if v is None and not required:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise _fail(path, f"{key} must be an integer >= 0, got {v!r}")
    return v


def _rate(path: Path, key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (
        math.isfinite(v) and 0.0 <= v <= 1.0
    ):
        raise _fail(path, f"{key} must be a number in [0, 1], got {v!r}")
    return float(v)


def read_rung(path: str | Path) -> Rung:
    """Read and validate one ``rung.json`` (its folder must hold a policy)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise _fail(path, f"not valid JSON ({err})") from err
    if not isinstance(d, dict):
        raise _fail(path, f"must hold a JSON object, got {type(d).__name__}")
    task = d.get("task")
    if task not in PRETRAINED:
        raise _fail(path, f"task must be one of {sorted(PRETRAINED)}, got {task!r}")
    name = d.get("name")
    if not isinstance(name, str) or not name.strip():
        raise _fail(path, f"name must be a non-empty string, got {name!r}")
    success = _rate(path, "success", d.get("success"))
    ci = d.get("success_ci95")
    if not (isinstance(ci, list | tuple) and len(ci) == 2):
        raise _fail(path, f"success_ci95 must be [low, high], got {ci!r}")
    lo, hi = _rate(path, "success_ci95[0]", ci[0]), _rate(path, "success_ci95[1]", ci[1])
    if not lo <= success <= hi:
        raise _fail(path, f"success_ci95={ci!r} does not contain success={success!r}")
    folder = path.parent
    if not ((folder / "policy.json").is_file() and (folder / "policy.safetensors").is_file()):
        raise _fail(path, "its folder holds no policy (policy.json + policy.safetensors)")
    command = d.get("command", "")
    if not isinstance(command, str):
        raise _fail(path, f"command must be a string, got {command!r}")
    kind = d.get("kind", "nominal")
    if kind not in KINDS:
        raise _fail(path, f"kind must be one of {list(KINDS)}, got {kind!r}")
    randomize = d.get("randomize")
    if randomize is not None:

        if not isinstance(randomize, dict):
            raise _fail(path, f"randomize must be an object name -> [LO, HI], got {randomize!r}")
        try:
            ranges = RandomizeRanges(**{k: tuple(v) if isinstance(v, list) else v
                                        for k, v in randomize.items()})
        except (TypeError, ValueError) as err:
            raise _fail(path, f"randomize={randomize!r}: {err}") from None
        randomize = {k: (float(v[0]), float(v[1])) for k, v in ranges.to_dict().items()}
    if kind == "dr" and not randomize:
        raise _fail(path, "a kind 'dr' rung must state its randomize ranges")
    selection = d.get("selection")
    if selection is not None and not isinstance(selection, dict):
        raise _fail(path, f"selection must be an object, got {selection!r}")
    return Rung(
        task=task, name=name, success=success, success_ci95=(lo, hi),
        episodes=_int(path, d, "episodes", required=True),
        eval_seed=_int(path, d, "eval_seed", required=False),
        env_steps=_int(path, d, "env_steps", required=False),
        command=command, path=folder, kind=kind, randomize=randomize,
        epochs=_int(path, d, "epochs", required=False),
        selection=selection,
    )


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


def _readme(rung: Rung, source: str, ci: tuple[float, float], sel: dict[str, Any]) -> str:
    lo, hi = ci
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
    if not sorted((run_dir / "snapshots").glob("epoch-*")):  # before --out is made or marked
        raise ValueError(f"run_dir {str(run_dir)!r}: no snapshots/epoch-* there (a run "
                         "trained with --snapshot-every N)")
    out_dir = claim_output_dir(out_dir, "ladder", option="out_dir")  # before any work
    try:
        return _make_ladder(run_dir, out_dir, targets=targets, select_episodes=select_episodes,
                            select_seed=select_seed, episodes=episodes, eval_seed=eval_seed,
                            train_command=train_command, log=log)
    finally:
        release_output_dir(out_dir)


def _make_ladder(
    run_dir: Path, out_dir: Path, *, targets: Sequence[float], select_episodes: int,
    select_seed: int, episodes: int, eval_seed: int, train_command: str,
    log: Callable[[str], None],
) -> list[Rung]:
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
        selection = {"target": t, "snapshot": name, "episodes": select_episodes,
                     "seed": select_seed, "success": scores[name].success_rate}
        rung_name = f"{task}-{round(100 * t):02d}"
        rung = Rung(
            task=task, name=rung_name, success=res.success_rate,
            success_ci95=res.success_ci95, episodes=episodes, eval_seed=eval_seed,
            env_steps=int(pol.meta["env_steps"]), epochs=int(pol.meta["epochs"]),
            selection=selection, command=train_command, path=out_dir / rung_name,
        )
        dest = rung.path
        dest.mkdir(parents=True, exist_ok=True)
        atomic.write_files({
            **{dest / f: (src / f).read_bytes() for f in POLICY_FILES},
            dest / RUNG_FILE: json.dumps(rung.to_dict(), indent=1) + "\n",
            dest / "README.md": _readme(rung, f"snapshots/{name}", res.success_ci95,
                                        selection)})
        log(f"{rung.name}: {name}, held-out success {res.success_rate:.1%} "
            f"[{res.success_ci95[0]:.1%}, {res.success_ci95[1]:.1%}]")
        rungs.append(rung)
    return rungs


def write_rung_record(
    policy_dir: str | Path, name: str, *, episodes: int = 200, eval_seed: int = 0,
    command: str = "", selection: dict[str, Any] | None = None,
) -> Rung:
    """Measure a finished policy (e.g. a shipped one) and write its ``rung.json``; a policy
    trained with ``--randomize`` gets ``"kind": "dr"`` and its ranges. The success is on
    the nominal task (``esdrl eval``), whatever the training distribution.

    ``selection`` says how a snapshot was chosen when it is not the final policy, with the
    keys of :attr:`Rung.selection` (``target`` may be None: chosen by the best success on
    ``episodes`` episodes of eval seed ``seed``, e.g. under the training ranges); its
    ``seed`` must differ from ``eval_seed``, so the recorded success is on other episodes.
    """
    policy_dir = Path(policy_dir)
    if selection is None:
        selection = {"target": None, "snapshot": "final", "episodes": 0, "seed": None,
                     "success": None}
    else:
        missing = {"target", "snapshot", "episodes", "seed", "success"} - set(selection)
        if missing:
            raise ValueError(f"selection={selection!r}: missing {sorted(missing)}")
        if selection["seed"] == eval_seed:
            raise ValueError(f"selection seed {selection['seed']!r} equals eval_seed "
                             f"{eval_seed!r}: the recorded success must be on other episodes")
    pol = load_policy(policy_dir)
    res = evaluate_policy(pol, episodes=episodes, seed=eval_seed)
    spec = pol.meta.get("config", {}).get("randomize")
    rung = Rung(
        task=str(pol.meta["task"]), name=name, success=res.success_rate,
        success_ci95=res.success_ci95, episodes=episodes, eval_seed=eval_seed,
        env_steps=int(pol.meta["env_steps"]), epochs=int(pol.meta["epochs"]),
        selection=dict(selection), command=command, path=policy_dir,
        kind="nominal" if spec is None else "dr",
        randomize=None if spec is None else {
            k: (float(v[0]), float(v[1])) for k, v in parse_randomize(spec).to_dict().items()},
    )
    atomic.write_file(policy_dir / RUNG_FILE, json.dumps(rung.to_dict(), indent=1) + "\n")
    return rung
