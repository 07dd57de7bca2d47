"""The policies shipped with esdrl (trained by ``esdrl train`` and committed).

They live in the package (``esdrl/policies/<name>/``; the repository's ``policies/`` links
there), so ``pip install`` users get them with no download.
"""

from __future__ import annotations

from pathlib import Path

from esdrl.rl.checkpoint import CheckpointError
from esdrl.rl.policy import Policy, load_policy

__all__ = ["PRETRAINED", "pretrained_dir", "pretrained_policy"]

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
