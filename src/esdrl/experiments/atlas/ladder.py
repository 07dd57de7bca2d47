"""The policy ladder: every policy folder with a ``rung.json``, found by walking a folder.

A rung is a policy folder (``policy.json`` + ``policy.safetensors``) whose ``rung.json``
states what it is and how good it is in distribution::

    {"task": "push", "name": "push-30", "success": 0.305, "success_ci95": [0.245, 0.372],
     "episodes": 200, "eval_seed": 0, "env_steps": 60000, "command": "esdrl train ...",
     "kind": "nominal"}

``kind`` (optional, default ``"nominal"``) is ``"dr"`` for a domain-randomised policy, which
then states its training ranges, ``"randomize": {"friction": [0.5, 5], ...}``; the atlas
compares those with ES-DRL on the nominal policies (:mod:`esdrl.experiments.atlas.dr`).

:func:`policy_rungs` reads every ``rung.json`` under the policies folder (the ladder in
``policies/ladder/<task>-<NN>/``, the shipped top rungs ``policies/fetch-push/`` and
``fetch-pick-and-place/``, and anything added later, e.g. domain-randomised policies under
``policies/dr/``), so a new rung joins the atlas by being committed with its ``rung.json``.
Reading a rung never executes code from it (JSON and safetensors only).

Not the place for training or evaluating rungs (``esdrl train``, ``esdrl eval``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.rl.pretrained import POLICIES_DIR, PRETRAINED, pretrained_dir

__all__ = ["KINDS", "RUNG_FILE", "Rung", "policy_rungs", "read_rung", "shipped_rung",
           "top_nominal"]

RUNG_FILE = "rung.json"
#: What a rung was trained on: the nominal task, or under domain randomisation.
KINDS = ("nominal", "dr")


@dataclass(frozen=True)
class Rung:
    """One policy of the ladder and its measured in-distribution success.

    Attributes:
        task: ``"push"`` or ``"pick-and-place"``.
        name: unique per task, e.g. ``"push-30"``.
        success: success rate over ``episodes`` held-out episodes (None: not measured,
            only for the shipped policy without a ``rung.json``, see :func:`shipped_rung`).
        success_ci95: its 95% Wilson interval.
        episodes: held-out episodes behind ``success``.
        eval_seed: first reset seed of those episodes.
        env_steps: training env steps (None if not stated).
        command: the command that produced the policy.
        path: the policy folder.
        kind: ``"nominal"`` or ``"dr"`` (domain-randomised training).
        randomize: a ``"dr"`` rung's training ranges, name -> (LO, HI); None otherwise.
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

    def to_dict(self) -> dict[str, Any]:
        return {
            "task": self.task, "name": self.name, "success": self.success,
            "success_ci95": list(self.success_ci95) if self.success_ci95 else None,
            "episodes": self.episodes, "eval_seed": self.eval_seed,
            "env_steps": self.env_steps, "command": self.command, "path": str(self.path),
            "kind": self.kind,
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
        from esdrl.envs.randomize import RandomizeRanges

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
    return Rung(
        task=task, name=name, success=success, success_ci95=(lo, hi),
        episodes=_int(path, d, "episodes", required=True),
        eval_seed=_int(path, d, "eval_seed", required=False),
        env_steps=_int(path, d, "env_steps", required=False),
        command=command, path=folder, kind=kind, randomize=randomize,
    )


def policy_rungs(task: str, root: str | Path = POLICIES_DIR) -> list[Rung]:
    """Every rung of ``task`` under ``root`` (any depth), weakest first.

    Ties in success are broken by name. Two rungs of one task with the same name are an
    error (records name the policy by it).

    >>> [r.name for r in policy_rungs("push")]  # doctest: +SKIP
    ['push-30', 'push-50', 'push-70', 'push-90', 'fetch-push']
    """
    if task not in PRETRAINED:
        raise ValueError(f"task must be one of {sorted(PRETRAINED)}, got {task!r}")
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"policies folder {root} does not exist")
    rungs = [r for r in (read_rung(p) for p in sorted(root.rglob(RUNG_FILE))) if r.task == task]
    seen: dict[str, Path] = {}
    for r in rungs:
        if r.name in seen:
            raise ValueError(
                f"two {task} rungs are named {r.name!r}: {seen[r.name]} and {r.path}"
            )
        seen[r.name] = r.path
    return sorted(rungs, key=lambda r: (r.success if r.success is not None else -1.0, r.name))


def top_nominal(rungs: Sequence[Rung]) -> Rung | None:
    """The strongest nominal rung of ``rungs`` (sorted weakest first), if any."""
    nominal = [r for r in rungs if r.kind == "nominal"]
    return nominal[-1] if nominal else None


def shipped_rung(task: str) -> Rung:
    """The shipped policy of ``task`` as a rung of unmeasured success (no ``rung.json``)."""
    path = pretrained_dir(task)
    return Rung(task=task, name=PRETRAINED[task], success=None, success_ci95=None,
                episodes=None, eval_seed=None, env_steps=None, command="", path=path)
