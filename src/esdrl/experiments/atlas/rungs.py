"""The atlas's policy ladder: every policy folder with a ``rung.json``, found by walking a folder.

A rung is a policy folder (``policy.json`` + ``policy.safetensors``) whose ``rung.json``
states what it is and how good it is in distribution; the format and its reading are
:class:`esdrl.rl.ladder.Rung` and :func:`esdrl.rl.ladder.read_rung`, next to the code that
writes it. A ``"dr"`` rung (domain-randomised training) is compared with ES-DRL on the
nominal policies (:mod:`esdrl.experiments.atlas.claims`).

:func:`policy_rungs` reads every ``rung.json`` under the policies folder (the ladder in
``policies/ladder/<task>-<NN>/``, the shipped top rungs ``policies/fetch-push/`` and
``fetch-pick-and-place/``, and anything added later, e.g. domain-randomised policies under
``policies/dr/``), so a new rung joins the atlas by being committed with its ``rung.json``.

Not the place for training or evaluating rungs (``esdrl train``, ``esdrl eval``,
``esdrl ladder``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from esdrl.rl.ladder import RUNG_FILE, Rung, read_rung
from esdrl.rl.pretrained import POLICIES_DIR, PRETRAINED, pretrained_dir

__all__ = ["policy_rungs", "shipped_rung", "top_nominal"]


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
    if root.exists() and not root.is_dir():
        raise FileNotFoundError(f"policies folder {str(root)!r}: is a file, not a folder of "
                                f"policies ({RUNG_FILE} files)")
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
