"""Output-folder ownership: esdrl writes only into folders it made (or that are empty).

Every command that writes a folder of results (``train --out``, ``reproduce --out``,
``scenarios --out``, and any later one) calls :func:`claim_output_dir` once, before any
work. The folder is then marked with ``.esdrl-output.json`` naming the kind of output it
holds, and a later call of the same kind resumes in it. Anything else is refused with an
:class:`OutputDirError` naming the folder:

* an empty path, or a path that is an existing file;
* a non-empty folder without the marker (the user's own files, or a *copy* of a shipped
  policy, which holds ``policy.json`` but is not a run);
* a marked folder of another kind (a reproduce folder given to ``train``).

Folders written by esdrl before the marker existed are recognised by their content (see
``_LEGACY``) and marked on first use, so old runs still resume.

:func:`portable_path` is how outputs name a file: package data by its place in the
package, anything else relative to the output folder, never by a machine's absolute path.

What it is not for: locking against two processes writing one folder at once.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

__all__ = ["MARKER", "OutputDirError", "claim_output_dir", "output_kind", "portable_path"]

MARKER = ".esdrl-output.json"
_FORMAT = "esdrl-output/1"


class OutputDirError(ValueError):
    """An ``--out`` that esdrl may not write into."""


def _has_checkpoint(d: Path) -> bool:
    return any(
        (p / "state.json").is_file()
        for p in d.iterdir()
        if p.is_dir() and p.name.startswith("checkpoint")
    )


def _has_episode_store(d: Path) -> bool:
    store = d / "episodes.jsonl"
    if not store.is_file():
        return False
    with store.open() as f:
        first = f.readline()
    try:
        rec = json.loads(first)
    except json.JSONDecodeError:
        return False
    return isinstance(rec, dict) and {"key", "config_hash"} <= set(rec)


def _is_ladder(d: Path) -> bool:
    """A folder of policy-ladder rungs (``esdrl ladder``): each subfolder has a rung.json."""
    subs = [p for p in d.iterdir() if p.is_dir()]
    return bool(subs) and all((p / "rung.json").is_file() for p in subs)


# Content that only esdrl writes, per kind: folders from before the marker existed.
_LEGACY: dict[str, Callable[[Path], bool]] = {
    "train": _has_checkpoint,
    "reproduce": _has_episode_store,
    "atlas": _has_episode_store,
    "sweep": _has_episode_store,
    "ladder": _is_ladder,
}


def output_kind(path: str | os.PathLike[str]) -> str | None:
    """The kind recorded in ``path``'s marker, or None if it has no (readable) marker."""
    marker = Path(path) / MARKER
    try:
        data = json.loads(marker.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict) or data.get("format") != _FORMAT:
        return None
    kind = data.get("kind")
    return kind if isinstance(kind, str) else None


def _write_marker(d: Path, kind: str) -> None:
    tmp = d / f".{MARKER}.tmp{os.getpid()}"
    tmp.write_text(json.dumps({"format": _FORMAT, "kind": kind}) + "\n")
    os.replace(tmp, d / MARKER)


def claim_output_dir(path: str | os.PathLike[str], kind: str, *, option: str = "--out") -> Path:
    """Make ``path`` an esdrl output folder of ``kind`` (creating it), or refuse.

    Returns the folder. ``option`` names the parameter in the error message.

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "run"
    >>> claim_output_dir(d, "train") == d, output_kind(d)
    (True, 'train')
    >>> claim_output_dir(d, "reproduce")                   # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    esdrl.outdir.OutputDirError: --out '...run': holds esdrl train output, not reproduce output; ...
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"kind must be a non-empty string, got {kind!r}")
    raw = os.fspath(path)
    if not raw.strip():
        raise OutputDirError(f"{option} {raw!r}: empty path; name a folder")
    d = Path(raw)
    if d.exists() and not d.is_dir():
        raise OutputDirError(f"{option} {raw!r}: exists and is not a folder")
    if not d.exists():
        try:
            d.mkdir(parents=True)
        except OSError as err:
            raise OutputDirError(f"{option} {raw!r}: cannot create the folder ({err})") from None
        _write_marker(d, kind)
        return d
    have = output_kind(d)
    if have is not None:
        if have != kind:
            raise OutputDirError(
                f"{option} {raw!r}: holds esdrl {have} output, not {kind} output; "
                "use another folder"
            )
        return d
    entries = [p.name for p in d.iterdir()]
    legacy = _LEGACY.get(kind)
    if entries and not (legacy is not None and legacy(d)):
        shown = ", ".join(sorted(entries)[:3]) + (", ..." if len(entries) > 3 else "")
        raise OutputDirError(
            f"{option} {raw!r}: folder is not empty and was not written by esdrl {kind} "
            f"(holds {shown}); use a new or empty folder"
        )
    _write_marker(d, kind)
    return d


def portable_path(path: str | os.PathLike[str], out: str | os.PathLike[str]) -> str:
    """How outputs name a file: ``esdrl:<path in the package>`` for package data (the
    shipped policies, the sweep evidence), else the path relative to the output folder
    ``out``; never a machine's absolute path.

    >>> from esdrl.rl.pretrained import pretrained_dir
    >>> portable_path(pretrained_dir("push"), Path("/tmp/results"))
    'esdrl:policies/fetch-push'
    >>> portable_path("/tmp/results/policies/x", Path("/tmp/results"))
    'policies/x'
    """
    p = Path(path).resolve()
    pkg = Path(__file__).resolve().parent  # this module sits at the package's root
    if p.is_relative_to(pkg):
        return "esdrl:" + p.relative_to(pkg).as_posix()
    return Path(os.path.relpath(p, Path(out).resolve())).as_posix()
