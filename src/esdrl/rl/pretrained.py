"""The policies shipped with esdrl (trained by ``esdrl train`` and committed), by name.

They live in the package (``esdrl/policies/<name>/``; the repository's ``policies/`` links
there), so ``pip install`` users get them with no download, from any folder. A policy
argument of the CLI (``esdrl eval P``, ``--policy-push P``, ``--policy``) is resolved by
:func:`resolve_policy_source`: a folder holding ``policy.json``, a Stable-Baselines3
``.zip``, or a shipped name (``push``, ``pick-and-place``, ``fetch-push``,
``fetch-pick-and-place``).
"""

from __future__ import annotations

from pathlib import Path

from esdrl.rl.checkpoint import CheckpointError
from esdrl.rl.policy import Policy, load_policy
from esdrl.rl.sb3 import SB3Policy, is_sb3_zip, policy_from_sb3

__all__ = [
    "PRETRAINED",
    "load_policy_source",
    "pretrained_dir",
    "pretrained_policy",
    "resolve_policy_source",
]

POLICIES_DIR = Path(__file__).resolve().parents[1] / "policies"

#: task -> shipped policy folder name
PRETRAINED = {"push": "fetch-push", "pick-and-place": "fetch-pick-and-place"}


def pretrained_dir(task: str) -> Path:
    if task not in PRETRAINED:
        raise ValueError(f"no shipped policy for task {task!r}; known: {sorted(PRETRAINED)}")
    return POLICIES_DIR / PRETRAINED[task]


def pretrained_policy(task: str) -> Policy:
    """The shipped frozen policy for ``push`` or ``pick-and-place``."""
    d = pretrained_dir(task)
    if not (d / "policy.json").is_file():
        raise CheckpointError(
            f"shipped policy for {task!r} is missing at {d} (train one with `esdrl train`)"
        )
    from esdrl.envs import TASKS

    return load_policy(d, env_id=TASKS[task])


def _shipped_names() -> dict[str, str]:
    """Every accepted shipped name -> task: the task names and the folder names."""
    return {**{t: t for t in PRETRAINED}, **{d: t for t, d in PRETRAINED.items()}}


def resolve_policy_source(spec: str | Path) -> tuple[Path, str | None]:
    """Where the policy named by ``spec`` is, and the task of a shipped name (else None).

    A path wins over a name: a folder with ``policy.json`` (or that file itself) or an SB3
    ``.zip``. Otherwise ``spec`` must be a shipped name. Anything else is a
    :class:`ValueError` that lists the shipped names.
    """
    p = Path(spec)
    if (p / "policy.json").is_file() or (p.name == "policy.json" and p.is_file()):
        return (p if p.is_dir() else p.parent), None
    if is_sb3_zip(p):
        return p, None
    names = _shipped_names()
    if str(spec) in names:
        task = names[str(spec)]
        return pretrained_dir(task), task
    if p.is_file() and p.suffix == ".zip":
        raise ValueError(f"{str(spec)!r} is a zip without SB3's 'data' and 'policy.pth'")
    raise ValueError(
        f"{p / 'policy.json'}: file not found, and {str(spec)!r} is neither an SB3 .zip nor "
        f"a shipped policy name (shipped: {sorted(names)})"
    )


def load_policy_source(spec: str | Path, *, task: str | None = None) -> Policy | SB3Policy:
    """Load what :func:`resolve_policy_source` finds; ``task`` (if given) must match it."""
    from esdrl.envs import TASKS

    path, shipped_task = resolve_policy_source(spec)
    if task is not None and shipped_task is not None and task != shipped_task:
        raise ValueError(f"policy {str(spec)!r} is the shipped {shipped_task!r} policy, "
                         f"not one for {task!r}")
    t = task or shipped_task
    if path.is_file():
        return policy_from_sb3(path, task=t)
    return load_policy(path, env_id=TASKS[t] if t is not None else None)
