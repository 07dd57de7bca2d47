"""What a run records about itself: ``run.json``, written by one function for every recipe.

``reproduce`` and ``atlas`` each describe their run (config, policies or rungs, seeds,
counts, wall-clock) and hand it to :func:`write_run_json`; this is the one place where
fields every run should carry are added. :func:`policy_record` is how any output names a
policy snapshot: its content (task, sha256, epochs) and its source, named portably
(:func:`esdrl.outdir.portable_path`: package data by its place in the package, anything
else relative to the folder the output is in).

Not for the episodes themselves (:mod:`esdrl.experiments.store`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from esdrl import atomic
from esdrl.experiments.jobs import PolicyRef
from esdrl.outdir import portable_path

__all__ = ["RUN_FILE", "policy_record", "read_run_json", "write_run_json"]

RUN_FILE = "run.json"


def policy_record(ref: PolicyRef, relative_to: Path) -> dict[str, Any]:
    """A policy snapshot as outputs in ``relative_to`` name it."""
    return {**ref.to_dict(),
            "source": portable_path(ref.source, relative_to) if ref.source else ""}


def write_run_json(out: Path, info: Mapping[str, Any]) -> Path:
    """Write ``out/run.json``: the run's own description (``config`` first), as given."""
    path = out / RUN_FILE
    atomic.write_json(path, dict(info))
    return path


def read_run_json(out: Path) -> dict[str, Any] | None:
    """The ``run.json`` an earlier run left in ``out``, if it is readable JSON object."""
    path = out / RUN_FILE
    if not path.is_file():
        return None
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return old if isinstance(old, dict) else None
