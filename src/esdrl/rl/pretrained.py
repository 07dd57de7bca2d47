"""The policies shipped with esdrl (trained by ``esdrl train`` and committed), by name.

They live in the package (``esdrl/policies/<name>/``; the repository's ``policies/`` links
there), so ``pip install`` users get them with no download, from any folder. Every shipped
policy folder has a ``rung.json`` (:mod:`esdrl.rl.ladder`), and each is named three ways:

- by its rung name, the name ``esdrl ladder`` prints and the atlas's records use
  (``push-30``, ``pick-and-place-70``, ``push-top``, ``push-dr``);
- by its folder under the policies folder (``ladder/push-30``, ``dr/push``,
  ``fetch-push``);
- and the top policy of a task by the task (``push``, ``pick-and-place``).

:func:`resolve_policy_source` turns a policy argument that is a file or such a name into
its folder (or SB3 ``.zip``); :mod:`esdrl.rl.loaders` is the door every policy argument
goes through. Reading the names reads ``rung.json`` files as JSON, nothing else.
"""

from __future__ import annotations

import json
from functools import lru_cache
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
    "shipped_names",
]

POLICIES_DIR = Path(__file__).resolve().parents[1] / "policies"

#: task -> shipped policy folder name
PRETRAINED = {"push": "fetch-push", "pick-and-place": "fetch-pick-and-place"}


@lru_cache(maxsize=1)
def shipped_names() -> dict[str, tuple[str, str]]:
    """Every name of a shipped policy -> (its folder under :data:`POLICIES_DIR`, its task):
    the rung names, the folders and the tasks (for the top policies)."""
    names: dict[str, tuple[str, str]] = {}
    for rung in sorted(POLICIES_DIR.rglob("rung.json")):
        folder = rung.parent.relative_to(POLICIES_DIR).as_posix()
        try:
            d = json.loads(rung.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue  # not a rung; esdrl.rl.ladder.read_rung says why where rungs are read
        if isinstance(d, dict) and d.get("task") in PRETRAINED and isinstance(d.get("name"),
                                                                             str):
            names[folder] = names[d["name"]] = (folder, d["task"])
    for task, folder in PRETRAINED.items():
        names[task] = names[folder] = (folder, task)
    return names


def _names_hint() -> str:
    """The shipped names to list in an error: the tasks and rung names (not the folders)."""
    names = shipped_names()
    short = sorted(n for n in names if "/" not in n and n not in PRETRAINED.values())
    return f"shipped: {', '.join(short)}, or a folder under {POLICIES_DIR.name}/ as dr/push"


def _shipped(name: str) -> tuple[str, str]:
    """(folder, task) of a shipped name; an unknown one lists them."""
    names = shipped_names()
    if name not in names:
        raise ValueError(f"{name!r} is not a shipped policy name ({_names_hint()})")
    return names[name]


def pretrained_dir(name: str) -> Path:
    """The folder of the shipped policy ``name`` (a task, a rung name or a folder name)."""
    return POLICIES_DIR / _shipped(name)[0]


def pretrained_policy(name: str) -> Policy:
    """The shipped frozen policy ``name``: a task (``push``, ``pick-and-place``: the top
    policy), a rung name (``push-30``, ``push-dr``) or a folder name (``dr/push``,
    ``fetch-push``)."""
    folder, task = _shipped(name)
    d = POLICIES_DIR / folder
    if not (d / "policy.json").is_file():
        raise CheckpointError(
            f"shipped policy {name!r} is missing at {d} (train one with `esdrl train`)"
        )
    from esdrl.envs import TASKS

    return load_policy(d, env_id=TASKS[task])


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
    names = shipped_names()
    if str(spec) in names:
        folder, task = names[str(spec)]
        return POLICIES_DIR / folder, task
    if p.is_file() and p.suffix == ".zip":
        raise ValueError(f"{str(spec)!r} is a zip without SB3's 'data' and 'policy.pth'")
    raise ValueError(
        f"{p / 'policy.json'}: file not found, and {str(spec)!r} is neither an SB3 .zip nor "
        f"a shipped policy name ({_names_hint()})"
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
