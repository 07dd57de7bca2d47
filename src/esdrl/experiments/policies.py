"""Resolving the policy arguments of a run (``--policy-push``, ``--policy-pnp``) to snapshots.

Each task's policy is the shipped one unless the run names another: a policy folder, an
SB3 ``.zip`` (checked here, so a bad one fails before any worker starts) or a shipped name.
It is snapshotted into ``OUT/policies`` (:func:`esdrl.experiments.jobs.snapshot_policy`),
so the jobs name it by its content; its ``source`` is where it came from, which outputs
name portably (:func:`esdrl.experiments.provenance.policy_record`).

Used by ``reproduce`` and ``sweep``; the atlas snapshots the rungs it finds instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from esdrl.experiments.jobs import PolicyRef, snapshot_policy

__all__ = ["resolve_policies"]

_FLAGS = {"push": "--policy-push", "pick-and-place": "--policy-pnp"}


def resolve_policies(
    tasks: Sequence[str], out: Path, *, policy_push: str | None = None,
    policy_pnp: str | None = None,
) -> dict[str, PolicyRef]:
    """Snapshot the policy of each task into ``out/policies`` (shipped ones by default)."""
    from esdrl.rl.pretrained import pretrained_dir, resolve_policy_source

    refs: dict[str, PolicyRef] = {}
    for task in sorted(set(tasks)):
        override = policy_push if task == "push" else policy_pnp
        if override:  # a folder, an SB3 .zip or a shipped name
            src, shipped = resolve_policy_source(override)
            if shipped is not None and shipped != task:
                raise ValueError(f"policy {override!r} is the shipped {shipped!r} policy, "
                                 f"not one for {task!r}")
            if src.is_file():
                from esdrl.rl.sb3 import policy_from_sb3

                policy_from_sb3(src, task=task)  # fail here, not in a worker
        else:
            src = pretrained_dir(task)
        if not src.is_file() and not (src / "policy.json").is_file():
            raise FileNotFoundError(
                f"no policy for {task!r} at {src}"
                + ("" if override else f" (shipped policy missing: pass {_FLAGS[task]} DIR)")
            )
        refs[task] = snapshot_policy(task, src, out / "policies")
    return refs
