"""The episode store: one checksummed JSON line per finished episode, read back on resume.

Every finished episode is appended at once, as one JSON line, to ``DIR/episodes.jsonl``
(:data:`EPISODES_FILE`). A rerun reads that file first (:func:`read_store`) and skips every
episode whose key is already there, so an interrupted run loses at most the episodes in
flight.

Each record carries ``sha256``, the checksum of the rest of the record; reading the store
checks it, so an edited or damaged record raises :class:`StoreError` naming the file and
line instead of being used. Checksums are not optional: a record without one (written
before they existed, or with it deleted) is refused too, naming ``esdrl migrate DIR``,
which adds them to old stores (:func:`upgrade_store`). A torn last line (a write cut short
by a kill or a full disk) is dropped before the next record is appended (:func:`appender`),
so it cannot swallow that record; an append the disk refuses is an
:class:`esdrl.storage.atomic.WriteError` naming the store.

The store is the one file esdrl appends to rather than writes whole (each record is its
own checksummed unit); a new store is listed in its output folder's marker as append-only
before it is created (:func:`esdrl.storage.outdir.note_append`).

Not for running episodes (:mod:`esdrl.experiments.runner`) or for what a record holds
(:func:`esdrl.experiments.jobs.run_job`).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from esdrl.storage import atomic
from esdrl.storage.outdir import find_output_root, note_append

__all__ = [
    "EPISODES_FILE",
    "StoreError",
    "appender",
    "read_jsonl",
    "read_store",
    "record_sha256",
    "upgrade_store",
]

EPISODES_FILE = "episodes.jsonl"


class StoreError(ValueError):
    """A record of the results store is damaged or was edited."""


def record_sha256(rec: dict[str, Any]) -> str:
    """Checksum of a record: sha256 of its canonical JSON without the ``sha256`` field."""
    body = {k: v for k, v in rec.items() if k != "sha256"}
    blob = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _migrate_hint(path: Path) -> str:
    root = find_output_root(path.parent) or path.parent
    return f"run `esdrl migrate {root}` once to add checksums to records from before them"


def read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    """The records of a store, each checked against its ``sha256`` (then dropped).

    An unterminated last line (a write cut short) is skipped; any other line that is not a
    record, a record without a checksum, or one whose checksum does not match, raises
    :class:`StoreError` naming ``path`` and the line.
    """
    for rec, _ in _records(path, unchecked=False):
        yield rec


def _records(path: Path, *, unchecked: bool) -> Iterator[tuple[dict[str, Any], bool]]:
    """(record, whether it carried a checksum); ``unchecked``: records without one pass."""
    if not path.is_file():
        return
    with path.open("rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    for i, raw in enumerate(lines, 1):
        torn = i == len(lines)  # after the last newline: complete lines end in "\n"
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            if torn:
                continue
            raise StoreError(
                f"{path}:{i}: not a JSON record; delete the line to recompute it"
            ) from None
        if not (isinstance(rec, dict) and isinstance(rec.get("key"), str)):
            if torn:
                continue
            raise StoreError(f"{path}:{i}: not an episode record (no 'key')")
        sha = rec.pop("sha256", None)
        if sha is None and not unchecked:
            raise StoreError(f"{path}:{i}: record {rec['key']!r} has no sha256; "
                             + _migrate_hint(path))
        if sha is not None and sha != record_sha256(rec):
            raise StoreError(
                f"{path}:{i}: record {rec['key']!r} does not match its sha256 (edited or "
                "corrupt); delete the line to recompute it"
            )
        yield rec, sha is not None


def _drop_torn_tail(path: Path) -> None:
    """Cut an unterminated last line, so the next append starts on a line of its own."""
    if not path.is_file():
        return
    with path.open("rb+") as f:
        size = f.seek(0, os.SEEK_END)
        if size == 0:
            return
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return
        # Scan back to the last newline (records are at most a few hundred kB).
        pos = size
        while pos > 0:
            step = min(1 << 16, pos)
            f.seek(pos - step)
            chunk = f.read(step)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                f.truncate(pos - step + nl + 1)
                return
            pos -= step
        f.truncate(0)


def read_store(folder: Path) -> dict[str, dict[str, Any]]:
    """The records of ``folder``'s store by key (empty if it has none)."""
    return {r["key"]: r for r in read_jsonl(folder / EPISODES_FILE)}


def _line(rec: dict[str, Any]) -> str:
    return json.dumps({**rec, "sha256": record_sha256(rec)}, separators=(",", ":")) + "\n"


@contextmanager
def appender(folder: Path, *, repair: bool = True) -> Iterator[Callable[[dict[str, Any]], None]]:
    """A function that appends one record (with its checksum) to ``folder``'s store and
    flushes it; ``repair`` first cuts a torn last line. A refused write is a
    :class:`~esdrl.storage.atomic.WriteError` naming the store."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / EPISODES_FILE
    if not path.exists():
        note_append(path)
    try:
        if repair:
            _drop_torn_tail(path)
        f = path.open("a")
    except OSError as err:
        raise atomic.WriteError(f"{path}: could not open for appending "
                                f"({err.strerror or err})", err.errno) from None
    with f:

        def append(rec: dict[str, Any]) -> None:
            try:
                f.write(_line(rec))
                f.flush()
            except OSError as err:
                raise atomic.WriteError(f"{path}: could not append a record "
                                        f"({err.strerror or err}); the records before it "
                                        "are kept", err.errno) from None

        yield append


def upgrade_store(
    path: Path, rekey: Callable[[dict[str, Any]], dict[str, Any] | None] | None = None, *,
    write: bool = True,
) -> tuple[int, int, int, int]:
    """Give every record of the store ``path`` that has none its checksum, and, with
    ``rekey``, every record ``rekey`` returns a new form for that form (``esdrl migrate``:
    :func:`esdrl.experiments.jobs.rekeyed`), rewriting the store whole; a record whose new
    key another record has already is dropped (the same episode, twice). Returns (records
    read, checksums added, records re-keyed, duplicates dropped); ``write=False`` only
    counts. Records whose checksum does not match are an error, as on reading, and nothing
    is written then."""
    pairs = list(_records(path, unchecked=True))
    added = sum(not had for _, had in pairs)
    out: list[dict[str, Any]] = []
    seen: set[str] = set()
    changed = dropped = 0
    for rec, _ in pairs:
        new = rekey(rec) if rekey is not None else None
        if new is not None:
            rec, changed = new, changed + 1
        if rec["key"] in seen:
            dropped += 1
            continue
        seen.add(rec["key"])
        out.append(rec)
    if write and (added or changed or dropped):
        atomic.write_file(path, "".join(_line(r) for r in out), guarded=False,
                          check=lambda p: _check_all(p, len(out)))
    return len(pairs), added, changed, dropped


def _check_all(path: Path, n: int) -> None:
    if sum(1 for _ in read_jsonl(path)) != n:
        raise ValueError(f"does not hold the {n} records written")
