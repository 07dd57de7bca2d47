"""The episode store: one checksummed JSON line per finished episode, read back on resume.

Every finished episode is appended at once, as one JSON line, to ``DIR/episodes.jsonl``
(:data:`EPISODES_FILE`). A rerun reads that file first (:func:`read_store`) and skips every
episode whose key is already there, so an interrupted run loses at most the episodes in
flight.

Each record carries ``sha256``, the checksum of the rest of the record; reading the store
checks it, so an edited or damaged record raises :class:`StoreError` naming the file and
line instead of being used (records written before checksums existed have none and are
read as they are). A torn last line (a write cut short by a kill or a full disk) is
dropped before the next record is appended (:func:`appender`), so it cannot swallow that
record.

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

__all__ = ["EPISODES_FILE", "StoreError", "appender", "read_jsonl", "read_store",
           "record_sha256"]

EPISODES_FILE = "episodes.jsonl"


class StoreError(ValueError):
    """A record of the results store is damaged or was edited."""


def record_sha256(rec: dict[str, Any]) -> str:
    """Checksum of a record: sha256 of its canonical JSON without the ``sha256`` field."""
    body = {k: v for k, v in rec.items() if k != "sha256"}
    blob = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    """The records of a store, each checked against its ``sha256`` (then dropped).

    An unterminated last line (a write cut short) is skipped; any other line that is not a
    record, or a record whose checksum does not match, raises :class:`StoreError` naming
    ``path`` and the line.
    """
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
        if sha is not None and sha != record_sha256(rec):
            raise StoreError(
                f"{path}:{i}: record {rec['key']!r} does not match its sha256 (edited or "
                "corrupt); delete the line to recompute it"
            )
        yield rec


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


@contextmanager
def appender(folder: Path, *, repair: bool = True) -> Iterator[Callable[[dict[str, Any]], None]]:
    """A function that appends one record (with its checksum) to ``folder``'s store and
    flushes it; ``repair`` first cuts a torn last line."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / EPISODES_FILE
    if repair:
        _drop_torn_tail(path)
    with path.open("a") as f:

        def append(rec: dict[str, Any]) -> None:
            f.write(json.dumps({**rec, "sha256": record_sha256(rec)}, separators=(",", ":"))
                    + "\n")
            f.flush()

        yield append
