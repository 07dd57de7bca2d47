"""``esdrl migrate DIR``: give a folder an older esdrl wrote what this esdrl requires.

This esdrl uses nothing unchecked and writes only into folders its marker lists; folders
written before either existed are refused, each refusal naming this command. It adds:

* **checksums**: the sha256 of every episode record that has none (``**/episodes.jsonl``,
  rewritten whole), ``weights_sha256`` in every ``policy.json`` without it, and the
  checksums of their files in every checkpoint ``state.json`` without them;
* **version-free episode keys**: records whose key hashed the ES settings version get the
  key this esdrl gives the same episode (:func:`esdrl.experiments.jobs.rekeyed`), so a
  later settings version reuses every episode whose setting it left unchanged;
* **the marker** ``.esdrl-output.json`` of the current format, listing the files esdrl
  wrote: for a folder marked by an older esdrl, or for one from before markers, which is
  recognised here by its content (a checkpoint, an episode store, a sweep journal, a
  ladder of rungs). This is the one place where content makes a folder esdrl's, and only
  because the user asked. Of the files there, those at names its kind of run writes
  (:data:`esdrl.storage.outdir.OUTPUTS`) are listed; any other file is left unlisted, so esdrl
  never replaces it.

A folder holding only a policy (``policy.json`` + ``policy.safetensors``) gets its checksum
and no marker: a policy folder is not an output folder. A policy snapshot under
``policies/`` is named by its content and left as it is (the run snapshots its source
again). Records whose checksum does not match, and folders that are not esdrl's (or are
inside the esdrl package), are refused with one line; nothing is changed then.
"""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path
from typing import Any

from esdrl.experiments.jobs import rekeyed
from esdrl.experiments.store import EPISODES_FILE, StoreError, read_jsonl, upgrade_store
from esdrl.rl.checkpoint import STATE, CheckpointError, checkpoint_candidates, read_json
from esdrl.storage import atomic
from esdrl.storage.outdir import (
    APPEND,
    DIR,
    LOCK,
    MARKER,
    OUTPUTS,
    is_package_path,
    locked,
    output_kind,
    read_marker,
    write_marker,
)

__all__ = ["migrate"]

#: Folders each kind writes as a whole (their files are not listed one by one).
_WHOLE: dict[str, tuple[str, ...]] = {
    "train": ("checkpoint-*", "checkpoint", "checkpoint.old", "checkpoint.tmp", "snapshots/*"),
    "sweep": ("episodes",),
}


def _kind_of(d: Path) -> str | None:
    """The kind of esdrl output an older esdrl left in ``d``, from its content."""
    names = {p.name for p in d.iterdir()}
    if checkpoint_candidates(d):
        return "train"
    if "optuna.journal" in names:
        return "sweep"
    if names & {"atlas.json", "atlas.md", "comparisons.json"}:
        return "atlas"
    if EPISODES_FILE in names:
        return "reproduce"
    subs = [p for p in d.iterdir() if p.is_dir()]
    if subs and all((p / "rung.json").is_file() for p in subs):
        return "ladder"
    return None


def _is_policy(d: Path) -> bool:
    try:
        return read_json(d / "policy.json").get("format") == "esdrl-policy/1"
    except CheckpointError:
        return False


def _add_weights_sha(d: Path, root: Path) -> str | None:
    meta = read_json(d / "policy.json")
    if "weights_sha256" in meta:
        return None
    weights = d / "policy.safetensors"
    atomic.check_file(weights)  # a readable safetensors file, or this raises
    meta["weights_sha256"] = atomic.sha256_file(weights)
    atomic.write_file(d / "policy.json", json.dumps(meta, indent=1), guarded=False)
    return f"{_show(d / 'policy.json', root)}: weights_sha256 added"


def _add_checkpoint_sums(d: Path, root: Path) -> str | None:
    state = read_json(d / STATE)
    if state.get("files") is not None:
        return None
    names = sorted(p.name for p in d.iterdir() if p.is_file() and p.name != STATE)
    for n in names:
        atomic.check_file(d / n)
    state["files"] = {n: atomic.sha256_file(d / n) for n in names}
    atomic.write_file(d / STATE, json.dumps(state), guarded=False)
    return f"{_show(d / STATE, root)}: checksums of {len(names)} files added"


def _show(p: Path, root: Path) -> str:
    return p.relative_to(root).as_posix() if p != root else p.name


def _matches(rel: str, patterns: tuple[str, ...]) -> bool:
    return any(fnmatch.fnmatch(rel, p.rstrip("/")) or (p.endswith("/") and fnmatch.fnmatch(
        rel.split("/", 1)[0], p.rstrip("/")) and "/" in rel) for p in patterns)


def _listing(d: Path, kind: str) -> tuple[dict[str, Any], list[str]]:
    """(the marker's files of ``kind``'s outputs in ``d``, the files left unlisted)."""
    files: dict[str, Any] = {}
    left: list[str] = []
    whole = _WHOLE.get(kind, ())
    for p in sorted(d.rglob("*")):
        rel = p.relative_to(d).as_posix()
        if p.name in (MARKER, LOCK) or not p.is_file():
            continue
        top = next((w for w in whole if fnmatch.fnmatch(rel.rsplit("/", 1)[0], w)
                    or any(fnmatch.fnmatch("/".join(rel.split("/")[:i]), w)
                           for i in range(1, rel.count("/") + 1))), None)
        if top is not None:
            parts = rel.split("/")
            i = next(i for i in range(1, len(parts)) if fnmatch.fnmatch("/".join(parts[:i]),
                                                                         top))
            files["/".join(parts[:i]) + "/"] = DIR
        elif _matches(rel, OUTPUTS.get(kind, ())):
            files[rel] = APPEND if p.name in (EPISODES_FILE, "optuna.journal") else [
                atomic.sha256_file(p)]
        else:
            left.append(rel)
    return files, left


def _check_current(d: Path) -> list[str]:
    """A folder with a current marker was written by an esdrl with checksums: anything
    without one was edited since, and is not given one here. Its records' keys may still
    predate version-free keys: those are re-keyed."""
    for store in sorted(d.rglob(EPISODES_FILE)):
        try:
            for _ in read_jsonl(store):
                pass
        except StoreError as err:
            raise ValueError(f"{err}; its marker lists its files, so an esdrl with checksums "
                             "wrote it: the record was edited since (delete the line to "
                             "recompute it)") from None
    for meta in sorted(d.rglob("policy.json")):
        if "weights_sha256" not in read_json(meta):
            raise ValueError(f"{meta}: no weights_sha256 in a folder an esdrl with checksums "
                             "wrote; it was edited since")
    lines: list[str] = []
    stores = [p for p in sorted(d.rglob(EPISODES_FILE))
              if any(upgrade_store(p, rekeyed, write=False)[1:])]
    if stores:  # else nothing is written, not even the lock: it works on read-only media
        with locked(d):
            for store in stores:
                lines += _rekey_lines(store, d, *upgrade_store(store, rekeyed))
    return lines or [f"{d}: nothing to do (its marker lists its files; every checksum is in "
                     "place)"]


def _rekey_lines(store: Path, d: Path, n: int, added: int, changed: int,
                 dropped: int) -> list[str]:
    lines = [f"{_show(store, d)}: sha256 added to {added} of {n} records"] if added else []
    if changed:
        lines.append(f"{_show(store, d)}: {changed} of {n} records given version-free keys"
                     + (f" ({dropped} duplicates dropped)" if dropped else ""))
    return lines


def migrate(folder: str | Path) -> list[str]:
    """Migrate ``folder`` (module docstring); returns one line per thing done."""
    d = Path(folder)
    if not d.is_dir():
        raise ValueError(f"{str(folder)!r}: not a folder")
    if is_package_path(d):
        raise ValueError(f"{str(folder)!r}: inside the esdrl package, which ships its files "
                         "with their checksums; nothing to migrate")
    if read_marker(d) is not None:
        return _check_current(d)
    kind = output_kind(d) or _kind_of(d)  # an old marker's kind, or the content's
    if kind is None:
        if not _is_policy(d):
            raise ValueError(f"{str(folder)!r}: not a folder esdrl wrote (no {MARKER}, no "
                             "checkpoint, episode store, sweep journal, ladder or policy); "
                             "nothing changed")
        if "weights_sha256" in read_json(d / "policy.json"):
            return [f"{d}: the policy has its checksum; nothing to do"]
        with locked(d):
            line = _add_weights_sha(d, d)
        return [line or f"{d}: the policy has its checksum; nothing to do"]
    lines: list[str] = []
    with locked(d):
        try:
            for store in sorted(d.rglob(EPISODES_FILE)):
                lines += _rekey_lines(store, d, *upgrade_store(store, rekeyed))
        except StoreError as err:
            raise ValueError(f"{err}; the stores before it were given their checksums, "
                             "nothing else changed") from None
        for meta in sorted(d.rglob("policy.json")):
            if meta.relative_to(d).as_posix().startswith("policies/"):
                continue  # content-addressed snapshots: named by their bytes
            line = _add_weights_sha(meta.parent, d)
            if line:
                lines.append(line)
        for ck in checkpoint_candidates(d) if kind == "train" else []:
            line = _add_checkpoint_sums(ck, d)
            if line:
                lines.append(line)
        files, left = _listing(d, kind)
        write_marker(d, kind, files)  # last: the folder is claimable from here on
        lines.append(f"marked as esdrl {kind} output: {len(files)} entries listed in {MARKER}")
        if left:
            shown = ", ".join(left[:5]) + (", ..." if len(left) > 5 else "")
            lines.append(f"left unlisted ({len(left)}; esdrl never replaces them): {shown}")
    return lines
