"""Reuse the episodes of a published ``atlas.csv``: a rerun computes only what changed.

The full atlas is 57,720 episodes, about 10 core-hours; its store (``episodes.jsonl``) is
left out of the repository, but its ``atlas.csv`` is committed with one row per record,
each carrying the episode's ``config_hash`` (the hash of everything that defines the
episode: env and severity, controller and its revision, ES setting, policy sha256 and
forward, metrics version; :meth:`esdrl.experiments.jobs.EpisodeJob.config`). So when one
rung's policy is replaced, every other episode of the plan is still in that CSV.
:func:`reuse_csv` appends to the run's store, for each planned episode the store lacks and
a CSV row gives (same ``config_hash``, controller and seed), a record built from the row:
the job's own key and config, the row's atlas columns (``_FROM_EPISODE`` of
:mod:`esdrl.experiments.atlas.run`, which is all the atlas reads), and ``"reused_from"``
naming the CSV relative to the run's folder. Episodes whose definition changed have a new
hash, find no row, and are run as usual.

What a reused record lacks: the per-step ``d2_series`` and the metrics the atlas does not
write to its CSV (``tracking_error``, ``fraction_within_goal``, ...), which no part of the
atlas reads. The CSV is parsed as data (no code runs); a file that is not an atlas CSV, a
value of the wrong type and two rows that give the same episode different values are
errors naming the file, line and column, before anything is appended.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from esdrl.experiments.jobs import EpisodeJob, episode_key
from esdrl.experiments.store import appender, read_store
from esdrl.storage.outdir import portable_path

__all__ = ["REUSED_COLUMNS", "count_reusable", "read_atlas_csv", "reuse_csv"]

#: The columns a reused record takes from its row, with their types.
REUSED_COLUMNS: dict[str, str] = {
    "final_d2": "float?", "mean_d2": "float?", "min_d2": "float?", "success": "bool",
    "off_table": "bool", "unstable": "bool", "time_to_goal": "int?", "t_c": "int?",
    "n_handoffs": "int?", "steps": "int", "wall_s": "float?",
}
_ID_COLUMNS = ("controller", "seed", "config_hash")

Key = tuple[str, str, int]  # config_hash, controller, seed


def _value(kind: str, text: str, where: str) -> Any:
    if text == "":
        if kind.endswith("?"):  # the atlas writes None (a non-finite float) as ""
            return None
        raise ValueError(f"{where}: empty, expected {kind}")
    base = kind.rstrip("?")
    if base == "bool":
        if text not in ("True", "False"):
            raise ValueError(f"{where}: {text!r} is not True or False")
        return text == "True"
    try:
        if base == "int":
            return int(text)
        v = float(text)
    except ValueError:
        raise ValueError(f"{where}: {text!r} is not {'an integer' if base == 'int' else 'a number'}"
                         ) from None
    if not math.isfinite(v):
        raise ValueError(f"{where}: {text!r} is not finite")
    return v


def read_atlas_csv(path: Path) -> dict[Key, dict[str, Any]]:
    """The episodes of an ``atlas.csv``: (config_hash, controller, seed) -> atlas columns."""
    try:
        f = path.open(newline="", encoding="utf-8")
    except OSError as err:
        raise FileNotFoundError(f"{path}: cannot be read ({err.strerror or err})") from None
    try:
        with f:
            return _read_rows(path, f)
    except UnicodeDecodeError as err:
        raise ValueError(f"{path}: not UTF-8 text (byte {err.start}); give an atlas.csv "
                         "esdrl atlas wrote") from None
    except csv.Error as err:
        raise ValueError(f"{path}: not a CSV file esdrl reads ({err})") from None


def _read_rows(path: Path, f: Any) -> dict[Key, dict[str, Any]]:
    """:func:`read_atlas_csv`'s rows of the open file ``f``."""
    out: dict[Key, dict[str, Any]] = {}
    first_line: dict[Key, int] = {}
    reader = csv.DictReader(f)
    missing = [c for c in (*_ID_COLUMNS, *REUSED_COLUMNS) if c not in (reader.fieldnames or [])]
    if missing:
        raise ValueError(f"{path}: not an atlas.csv (no column {', '.join(missing)})")
    for row in reader:
        line = reader.line_num
        if None in row or any(v is None for v in row.values()):
            raise ValueError(f"{path}, line {line}: wrong number of fields")
        seed = _value("int", row["seed"], f"{path}, line {line}, seed")
        h = row["config_hash"]
        if len(h) != 16 or any(c not in "0123456789abcdef" for c in h):
            raise ValueError(f"{path}, line {line}, config_hash: {h!r} is not 16 hex digits")
        key = (h, row["controller"], seed)
        vals = {c: _value(kind, row[c], f"{path}, line {line}, {c}")
                for c, kind in REUSED_COLUMNS.items()}
        if key in out:
            # one episode in several cells (the shared nominal severity): the same values
            if {k: v for k, v in out[key].items() if k != "wall_s"} != {
                    k: v for k, v in vals.items() if k != "wall_s"}:
                raise ValueError(f"{path}, line {line}: the episode of line "
                                 f"{first_line[key]} (same config_hash, controller and "
                                 "seed) with other values")
            continue
        out[key], first_line[key] = vals, line
    return out


def _reusable(path: Path, jobs: Sequence[EpisodeJob], out: Path,
              rows: Mapping[Key, dict[str, Any]] | None = None) -> list[dict[str, Any]]:
    rows = read_atlas_csv(path) if rows is None else rows
    done = read_store(out)
    source = portable_path(path, out)
    todo = []
    for job in jobs:
        h = job.config_hash()  # hashed once: the key ends with it
        key = episode_key(job.experiment, job.variant, job.controller, job.seed, h)
        if key in done:
            continue
        vals = rows.get((h, job.controller, job.seed))
        if vals is None:
            continue
        todo.append({
            "key": key, "experiment": job.experiment, "variant": job.variant,
            "task": job.task, "controller": job.controller, "seed": job.seed,
            "config_hash": h, **vals, "config": job.config(), "reused_from": source,
        })
    return todo


def count_reusable(path: str | Path, jobs: Sequence[EpisodeJob], out: Path) -> int:
    """How many of ``jobs`` the store at ``out`` lacks and the CSV at ``path`` gives
    (reads only)."""
    return len(_reusable(Path(path), jobs, out))


def reuse_csv(path: str | Path, jobs: Sequence[EpisodeJob], out: Path, *,
              rows: Mapping[Key, dict[str, Any]] | None = None) -> int:
    """Append to ``out``'s store the episodes of ``jobs`` that it lacks and the atlas CSV
    at ``path`` gives (module docstring); returns how many. ``rows``: the CSV as
    :func:`read_atlas_csv` read it already (it is read here otherwise)."""
    todo = _reusable(Path(path), jobs, out, rows)
    if todo:
        with appender(out) as append:
            for rec in todo:
                append(rec)
    return len(todo)
