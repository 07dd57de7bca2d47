"""Resolving the policy arguments of a run (``--policy-push``, ``--policy-pnp``) to snapshots.

Each task's policy is the shipped one unless the run names another, through the one door
every policy argument goes through, the loader registry (:mod:`esdrl.rl.loaders`): a policy
folder, an SB3 ``.zip`` or a shipped name (the ``esdrl`` loader: copied), or anything
another loader takes, ``module:function`` or a plugin's (recorded by name). Either is
loaded here first, so a bad one fails before any worker starts, and snapshotted into
``OUT/policies`` (:func:`snapshot_policy_arg`), so the jobs name it by its content; its
``source`` is where it came from, which outputs name portably
(:func:`esdrl.experiments.provenance.policy_record`).

Used by ``reproduce`` and ``sweep``; the atlas snapshots the rungs it finds instead.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from esdrl.experiments.jobs import LOADER_FILE, PolicyRef, policy_digest, snapshot_policy
from esdrl.storage import atomic

__all__ = ["resolve_policies", "snapshot_policy_arg"]

_FLAGS = {"push": "--policy-push", "pick-and-place": "--policy-pnp"}
LOADER_FORMAT = "esdrl-policy-loader/1"


def resolve_policies(
    tasks: Sequence[str], out: Path, *, policy_push: str | None = None,
    policy_pnp: str | None = None,
) -> dict[str, PolicyRef]:
    """Snapshot the policy of each task into ``out/policies`` (shipped ones by default)."""
    from esdrl.rl.pretrained import pretrained_dir

    refs: dict[str, PolicyRef] = {}
    for task in sorted(set(tasks)):
        override = policy_push if task == "push" else policy_pnp
        if override:
            refs[task] = snapshot_policy_arg(task, override, out / "policies",
                                             option=_FLAGS[task])
            continue
        src = pretrained_dir(task)
        if not (src / "policy.json").is_file():
            raise FileNotFoundError(f"no policy for {task!r} at {src} (shipped policy "
                                    f"missing: pass {_FLAGS[task]} DIR)")
        refs[task] = snapshot_policy(task, src, out / "policies")
    return refs


def snapshot_policy_arg(task: str, spec: str, into: Path, *, option: str = "policy"
                        ) -> PolicyRef:
    """Load the policy argument ``spec`` for ``task`` through its loader (a bad one is a
    ValueError naming ``option``) and snapshot it into ``into``.

    What the ``esdrl`` loader takes (a folder, an SB3 zip, a shipped name) is copied
    (:func:`~esdrl.experiments.jobs.snapshot_policy`, so a shipped policy's episode keys
    do not depend on how it was named). Any other loader's policy is a record,
    ``policy-loader.json``: the loader, the argument, and the sha256 of the source files
    of the code that made it and of the file the argument names (if it is one), so an
    edited ``module:function`` gets new episodes; workers load it with that loader.
    """
    from esdrl.rl.loaders import find_loader

    try:
        loader = find_loader(spec)
        if loader.name == "esdrl":
            return _snapshot_esdrl(task, spec, into)
        policy = loader.load(spec, task)  # fails here, not in a worker
    except ValueError as err:
        raise ValueError(f"{option}: {err}") from None
    # a plugin's loader is code that makes the policy; esdrl's callable loader only imports
    own = () if loader.load.__module__ == "esdrl.rl.loaders" else (loader.load,)
    record = {
        "format": LOADER_FORMAT, "loader": loader.name, "argument": spec, "task": task,
        "code_sha256": _code_digest(*own, policy),
        "file_sha256": _file_digest(Path(spec)),
    }
    blob = (json.dumps(record, indent=1, sort_keys=True) + "\n").encode()
    sha = policy_digest({LOADER_FILE: blob})
    dst = into / f"{task}-{sha[:12]}"
    if not (dst / LOADER_FILE).is_file():
        dst.mkdir(parents=True, exist_ok=True)
        atomic.write_file(dst / LOADER_FILE, blob)
    return PolicyRef(task=task, path=str(dst), sha256=sha, source=spec)


def _snapshot_esdrl(task: str, spec: str, into: Path) -> PolicyRef:
    """A policy folder, SB3 zip or shipped policy, checked for ``task`` and copied."""
    from esdrl.rl.pretrained import resolve_policy_source

    src, shipped = resolve_policy_source(spec)
    if shipped is not None and shipped != task:
        raise ValueError(f"policy {spec!r} is the shipped {shipped!r} policy, not one for "
                         f"{task!r}")
    if src.is_file():
        from esdrl.rl.sb3 import policy_from_sb3

        policy_from_sb3(src, task=task)  # fail here, not in a worker
    return snapshot_policy(task, src, into)


def _code_digest(*objs: Any) -> str:
    """sha256 over the source files of the modules that define ``objs`` (a function, or an
    object's class), in name order; a module without a file counts by its name alone."""
    h = hashlib.sha256()
    modules = {getattr(o, "__module__", None) or type(o).__module__ for o in objs}
    for name in sorted(m for m in modules if m):
        h.update(name.encode() + b"\0")
        file = getattr(sys.modules.get(name), "__file__", None)
        if file and Path(file).is_file():
            h.update(Path(file).read_bytes())
    return h.hexdigest()


def _file_digest(path: Path) -> str | None:
    """sha256 of the file ``path`` names, None if it names no file."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    except OSError:
        return None
