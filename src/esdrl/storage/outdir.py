"""Output folders: which folders are esdrl's, which files in them it wrote, one run at a time.

Every command that writes a folder of results (``train --out``, ``reproduce --out``,
``atlas --out``, ``sweep --out``, ``scenarios --out``, ``ladder --out``) calls
:func:`claim_output_dir` once, before any work:

* a new or empty folder becomes esdrl's: it gets the marker ``.esdrl-output.json``
  (:data:`MARKER`) naming the kind of output it holds;
* a folder whose marker names the same kind is resumed;
* anything else is refused with an :class:`OutputDirError` naming the folder: ``""``, a
  file, a folder inside the installed esdrl package (shipped policies and sweeps are never
  outputs), a non-empty folder without the marker however esdrl-like its content (a
  folder written before the marker existed is given one by ``esdrl migrate DIR``), a
  marker of another kind, or one of the old format that did not list its files.

**The marker lists the files esdrl wrote there** (``"files"``: path relative to the folder
-> the sha256 digests it may have, ``"append"`` for a store esdrl appends checksummed
records to, or ``"dir"`` for a folder esdrl writes as a whole: a checkpoint generation, a
sweep's episode stores). Every file esdrl writes goes through :mod:`esdrl.storage.atomic`, and the
guard this module installs there lets a write replace a file only if the folder's marker
lists it with the digest it has now; the new digest is listed *before* the new file takes
its name, so a kill between the two never leaves esdrl's own file unlisted. So a user's
file is never replaced: not at a name esdrl does not write, and not at a name it does
either, when the content differs from what esdrl wrote (a marker copied into another
folder lists files that are not there, or other bytes). A claim refuses at once a folder
where such a file sits at a name this kind of run writes (:data:`OUTPUTS`), rather than
after the work.

**One run per folder**: a claim holds an exclusive ``flock`` on ``.esdrl-lock`` (:data:`LOCK`)
until :func:`release_output_dir` (or :func:`output_dir`'s block) ends or the process
exits (its claims are released at exit), so a second run on the same folder is refused in
one line naming the pid that holds it, or waits (``wait=True``). The lock file exists only
while a run holds it.

**A run that writes nothing leaves nothing**: a command refused after its claim (nothing
to resume, a bad option checked late) leaves no marker, no lock and no folder it created.
Reading a finished folder (``esdrl atlas --plan``, ``esdrl migrate`` with nothing to do, a
policy from it) writes nothing there, so it works on read-only media; a run that must write
there is refused in one line naming the folder.

:func:`portable_path` is how outputs name a file: package data by its place in the
package, anything else relative to the output folder, never by a machine's absolute path.
"""

from __future__ import annotations

import atexit
import errno
import fcntl
import json
import os
import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esdrl.storage import atomic

__all__ = [
    "APPEND",
    "DIR",
    "LOCK",
    "MARKER",
    "OUTPUTS",
    "OutputDirError",
    "claim_output_dir",
    "find_output_root",
    "is_package_path",
    "locked",
    "note_append",
    "note_dir",
    "output_dir",
    "output_kind",
    "portable_path",
    "read_marker",
    "release_output_dir",
    "write_marker",
]

MARKER = ".esdrl-output.json"
LOCK = ".esdrl-lock"
_FORMAT = "esdrl-output/2"
_OLD_FORMATS = ("esdrl-output/1",)
APPEND, DIR = "append", "dir"
_PACKAGE = Path(__file__).resolve().parents[1]  # esdrl/, this module sits in esdrl/storage/

#: What each kind of run writes, as patterns relative to its folder (``x/``: everything
#: under the folder ``x``). A file at one of these names that the marker does not list
#: (with its current digest) makes a claim fail; ``esdrl migrate`` lists what matches.
OUTPUTS: Mapping[str, tuple[str, ...]] = {
    "train": ("policy.json", "policy.safetensors", "metrics.csv", "curve.png",
              "checkpoint-*/", "checkpoint/", "checkpoint.old/", "checkpoint.tmp/",
              "snapshots/"),
    "reproduce": ("episodes.jsonl", "readings/", "results.json", "results.csv",
                  "readings.json", "report.md", "report.html", "run.json", "figures/",
                  "policies/"),
    "atlas": ("episodes.jsonl", "atlas.json", "atlas.csv", "comparisons.json",
              "dr_comparisons.json", "scoreboard.json", "envelope.json", "atlas.md",
              "run.json", "figures/",
              "policies/"),
    "sweep": ("optuna.journal", "episodes/", "baseline/", "policies/", "optuna_sweep.json",
              "optuna_sweep.csv", "optuna_sweep_*.png"),
    "scenarios": ("*.png",),
    "ladder": ("push-*/", "pick-and-place-*/"),
}

# Names only esdrl's own writes make: temporary files (.NAME.tmpPID[.suffix]) and folders
# (NAME.tmp, .NAME.tmp), and folders being removed (NAME.del).
_TEMP = re.compile(r"^(\..+\.tmp\d+(\.[^.]+)?|\.?.+\.tmp|.+\.del)$")
_BOOKKEEPING = (MARKER, LOCK)


class OutputDirError(ValueError):
    """An ``--out`` (or a file in it) that esdrl may not write into."""


# -- the marker -------------------------------------------------------------------------------
def _load(folder: Path) -> dict[str, Any] | None:
    try:
        data = json.loads((folder / MARKER).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def read_marker(folder: str | os.PathLike[str]) -> dict[str, Any] | None:
    """``folder``'s marker if it is one of the current format (kind and file listing)."""
    data = _load(Path(folder))
    if data is None or data.get("format") != _FORMAT or not isinstance(data.get("kind"), str):
        return None
    files = data.get("files")
    if not isinstance(files, dict):
        return None
    return data


def output_kind(path: str | os.PathLike[str]) -> str | None:
    """The kind named by ``path``'s marker (of any format), or None without one."""
    data = _load(Path(path))
    if data is None or data.get("format") not in (_FORMAT, *_OLD_FORMATS):
        return None
    kind = data.get("kind")
    return kind if isinstance(kind, str) else None


def write_marker(folder: Path, kind: str, files: Mapping[str, Any]) -> None:
    """Write ``folder``'s marker (the caller holds the folder's lock)."""
    body = {"format": _FORMAT, "kind": kind, "files": dict(sorted(files.items()))}
    atomic.write_file(folder / MARKER, json.dumps(body, indent=0) + "\n", guarded=False)


def find_output_root(path: str | os.PathLike[str]) -> Path | None:
    """The nearest folder at or above ``path`` holding a marker (of any format)."""
    p = Path(os.path.abspath(path))
    for d in (p, *p.parents):
        if (d / MARKER).is_file():
            return d
    return None


def _rel(root: Path, path: Path) -> str:
    return Path(os.path.relpath(os.path.abspath(path), root)).as_posix()


def _covered(files: Mapping[str, Any], rel: str) -> bool:
    """Whether ``rel`` lies in a folder the marker lists as written whole, or in one of
    esdrl's temporary folders."""
    parts = rel.split("/")
    if any(_TEMP.match(p) for p in parts[:-1]):
        return True
    return any(files.get("/".join(parts[:i]) + "/") == DIR for i in range(1, len(parts)))


def _owned(root: Path, files: Mapping[str, Any], rel: str) -> bool:
    """Whether the file ``root/rel`` as it is now is one esdrl wrote."""
    if _covered(files, rel) or _TEMP.match(rel.rsplit("/", 1)[-1]):
        return True
    entry = files.get(rel)
    if entry == APPEND:
        return True
    return isinstance(entry, list) and atomic.sha256_file(root / rel) in entry


# -- the lock ---------------------------------------------------------------------------------
@dataclass
class _Held:
    fd: int
    kind: str
    count: int = 1
    pid: int = 0  # the process that claimed (a forked child inherits the table, not the claim)
    fresh: bool = False  # the claim wrote the marker: the folder held nothing before
    made: Path | None = None  # the outermost folder the claim created


_HELD: dict[Path, _Held] = {}  # resolved folder -> this process's lock on it


def _holder(folder: Path) -> str:
    try:
        pid = (folder / LOCK).read_text().strip()
    except OSError:
        pid = ""
    return f"pid {pid}" if pid.isdigit() else "another process"


def _lock(folder: Path, *, wait: bool, option: str, raw: str) -> int:
    """Take ``folder``'s lock: an exclusive ``flock`` on :data:`LOCK`, which holds this
    process's pid while held and is removed by :func:`_unlock`. A lock taken on a file its
    holder removed meanwhile is let go and taken again on the new one, so that a run waiting
    for the folder excludes the next one as its predecessor did."""
    path = folder / LOCK
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:  # read-only media, a folder of another user's
            raise OutputDirError(f"{option} {raw!r}: esdrl cannot write into this folder "
                                 f"({err.strerror}); name a folder you can write") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputDirError(
                    f"{option} {raw!r}: another esdrl run ({_holder(folder)}) is writing this "
                    "folder; wait for it to finish, or use another folder") from None
            raise
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def _unlock(folder: Path, fd: int) -> None:
    """Let go of a lock :func:`_lock` took: the lock file goes first, while still held."""
    try:
        os.unlink(folder / LOCK)
    except FileNotFoundError:
        pass
    os.close(fd)


@contextmanager
def locked(folder: str | os.PathLike[str]) -> Iterator[None]:
    """``folder``'s lock for one change (a marker update, ``esdrl migrate``): this process's
    claim, or taken for the block; another run holding it is an :class:`OutputDirError`."""
    root = Path(folder)
    if root.resolve() in _HELD:
        yield
        return
    fd = _lock(root, wait=False, option="folder", raw=str(root))
    try:
        yield
    finally:
        _unlock(root, fd)


# -- the guard of esdrl.storage.atomic: which files a write may replace -------------------------
def _roots(paths: list[Path]) -> dict[Path, list[Path]]:
    out: dict[Path, list[Path]] = {}
    for p in paths:
        root = find_output_root(p.parent)
        if root is not None:
            out.setdefault(root, []).append(p)
    return out


class _MarkerGuard:
    """Replaces only files the folder's marker lists with their current digest; lists new
    digests before the files take their names."""

    def check(self, paths: list[Path]) -> None:
        for root, ps in _roots(paths).items():
            data = read_marker(root)
            if data is None:
                raise OutputDirError(f"{ps[0]}: {root} was marked by an esdrl from before "
                                     f"markers listed their files; run `esdrl migrate {root}`"
                                     " once")
            for p in ps:
                rel = _rel(root, p)
                if p.is_symlink() or (p.exists() and not p.is_file()):
                    raise OutputDirError(f"{p}: not a plain file; esdrl replaces only files "
                                         "it wrote")
                if p.exists() and not _owned(root, data["files"], rel):
                    raise OutputDirError(
                        f"{p}: esdrl did not write this file (it is not listed in "
                        f"{root / MARKER}, or it changed since); move it away or use "
                        "another folder")

    def commit(self, digests: dict[Path, str]) -> None:
        for root, ps in _roots(list(digests)).items():
            _update(root, {_rel(root, p): digests[p] for p in ps})


def _update(root: Path, new: Mapping[str, str]) -> None:
    """List ``new`` (rel -> digest, :data:`APPEND` or :data:`DIR`) in ``root``'s marker,
    keeping the digest each file has now; drop entries of files that are gone."""
    with locked(root):
        data = read_marker(root)
        if data is None:
            raise OutputDirError(f"{root}: its marker is missing or from an older esdrl; "
                                 f"run `esdrl migrate {root}` once")
        files: dict[str, Any] = data["files"]
        changed = False
        for rel, value in new.items():
            if value not in (APPEND, DIR) and _covered(files, rel):
                continue
            old = files.get(rel)
            if value in (APPEND, DIR):
                if old != value:
                    files[rel] = value
                    changed = True
                continue
            keep = []
            path = root / rel
            if isinstance(old, list) and path.is_file():
                now = atomic.sha256_file(path)
                keep = [now] if now in old and now != value else []
            files[rel] = [*keep, value]
            changed = True
        for rel in [r for r in files if r not in new]:
            if not (root / rel.rstrip("/")).exists():
                del files[rel]
                changed = True
        if changed:
            write_marker(root, data["kind"], files)


def note_dir(path: Path) -> None:
    """List the folder ``path`` (about to be renamed into place, or to be filled by worker
    processes) as written whole by esdrl, in the marker of the output folder it is in."""
    root = find_output_root(path.parent)
    if root is not None:
        _update(root, {_rel(root, path) + "/": DIR})


def note_append(path: Path) -> None:
    """List ``path`` (a store esdrl is about to create) as append-only, if it is in an
    output folder and not yet listed."""
    root = find_output_root(path.parent)
    if root is None:
        return
    data = read_marker(root)
    rel = _rel(root, path)
    if data is not None and (data["files"].get(rel) == APPEND or _covered(data["files"], rel)):
        return
    _update(root, {rel: APPEND})


atomic.set_guard(_MarkerGuard())


# -- claiming ---------------------------------------------------------------------------------
def is_package_path(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` lies inside the installed esdrl package (its policies, sweeps)."""
    return Path(os.path.abspath(path)).resolve().is_relative_to(_PACKAGE)


def _looks_like_esdrl(d: Path) -> bool:
    """Content an older esdrl wrote (only ever used to word a refusal)."""
    names = {p.name for p in d.iterdir()}
    return bool(names & {"episodes.jsonl", "optuna.journal", MARKER}) or any(
        n.startswith("checkpoint") for n in names) or any(
        (p / "rung.json").is_file() for p in d.iterdir() if p.is_dir())


def _foreign(d: Path, files: Mapping[str, Any], kind: str) -> list[str]:
    """Files at names this kind writes that the marker does not list as they are now."""
    bad: list[str] = []
    for rel, entry in files.items():
        if isinstance(entry, list) and (d / rel).is_file() and not _owned(d, files, rel):
            bad.append(rel)
    for pattern in OUTPUTS.get(kind, ()):
        folder = pattern.endswith("/")
        for p in sorted(d.glob(pattern.rstrip("/"))):
            rel = _rel(d, p)
            if folder and p.is_dir():
                if _covered(files, rel + "/x"):
                    continue
                bad += [r for f in sorted(p.rglob("*")) if f.is_file()
                        and not _owned(d, files, r := _rel(d, f)) and r not in bad]
            elif not folder and p.is_file() and rel not in bad and not _owned(d, files, rel):
                bad.append(rel)
    return bad


def claim_output_dir(
    path: str | os.PathLike[str], kind: str, *, option: str = "--out", wait: bool = False
) -> Path:
    """Make ``path`` an esdrl output folder of ``kind`` (creating it) and hold its lock, or
    refuse (module docstring). Returns the folder.

    ``option`` names the parameter in the error message. A folder another process holds is
    refused, or waited for with ``wait``. Claims in one process nest: each is ended by one
    :func:`release_output_dir` (or the process's end).

    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "run"
    >>> claim_output_dir(d, "train") == d, output_kind(d)
    (True, 'train')
    >>> claim_output_dir(d, "reproduce")                   # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    esdrl.storage.outdir.OutputDirError: --out '...run': holds esdrl train output, not ...
    >>> release_output_dir(d)
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"kind must be a non-empty string, got {kind!r}")
    raw = os.fspath(path)
    if not raw.strip():
        raise OutputDirError(f"{option} {raw!r}: empty path; name a folder")
    d = Path(raw)
    try:
        d.resolve()
    except (RuntimeError, OSError) as err:  # a symlink loop (RuntimeError before Python 3.13)
        raise OutputDirError(f"{option} {raw!r}: cannot be resolved to a folder ({err}); "
                             "name a folder, not a loop of symbolic links") from None
    if d.exists() and not d.is_dir():
        raise OutputDirError(f"{option} {raw!r}: exists and is not a folder")
    if is_package_path(d):
        raise OutputDirError(f"{option} {raw!r}: is inside the esdrl package ({_PACKAGE}); "
                             "its policies and sweeps are never outputs; name a folder of "
                             "your own")
    held = _HELD.get(d.resolve()) if d.exists() else None
    if held is not None:
        if held.kind != kind:
            raise OutputDirError(f"{option} {raw!r}: holds esdrl {held.kind} output, not "
                                 f"{kind} output; use another folder")
        held.count += 1
        return d
    made = None
    if not d.exists():
        made = next(p for p in reversed([d, *d.parents]) if not p.exists())
        try:
            d.mkdir(parents=True)
        except OSError as err:
            raise OutputDirError(f"{option} {raw!r}: cannot create the folder ({err})") from None
    data = _load(d)
    if data is None:  # a folder without a marker: only an empty one is taken
        entries = sorted(p.name for p in d.iterdir() if p.name != LOCK)
        if entries:
            shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
            hint = (f"; if an esdrl from before markers wrote it, run `esdrl migrate {raw}`"
                    if _looks_like_esdrl(d) else "")
            raise OutputDirError(
                f"{option} {raw!r}: folder is not empty and has no esdrl marker (holds "
                f"{shown}); use a new or empty folder{hint}")
    elif data.get("format") in _OLD_FORMATS:
        raise OutputDirError(f"{option} {raw!r}: marked by an esdrl from before markers "
                             f"listed their files; run `esdrl migrate {raw}` once")
    elif read_marker(d) is None:
        raise OutputDirError(f"{option} {raw!r}: {MARKER} is not an esdrl marker; use "
                             "another folder")
    elif data["kind"] != kind:
        raise OutputDirError(f"{option} {raw!r}: holds esdrl {data['kind']} output, not "
                             f"{kind} output; use another folder")
    try:
        fd = _lock(d, wait=wait, option=option, raw=raw)
    except OutputDirError:
        _remove_made(d, made)
        raise
    fresh = False
    try:
        data = read_marker(d)  # again, under the lock
        if data is None:
            if sorted(p.name for p in d.iterdir() if p.name not in _BOOKKEEPING):
                raise OutputDirError(f"{option} {raw!r}: another run filled the folder "
                                     "meanwhile; use a new or empty folder")
            write_marker(d, kind, {})
            fresh = True
        else:
            bad = _foreign(d, data["files"], kind)
            if bad:
                shown = ", ".join(bad[:3]) + (", ..." if len(bad) > 3 else "")
                raise OutputDirError(
                    f"{option} {raw!r}: holds {shown}, which esdrl did not write there (not "
                    f"listed in its {MARKER}, or changed since; a copied marker does not make "
                    "files esdrl's); move them away or use another folder")
    except BaseException:
        _unlock(d, fd)
        _remove_made(d, made)
        raise
    _HELD[d.resolve()] = _Held(fd, kind, pid=os.getpid(), fresh=fresh, made=made)
    return d


def _remove_made(d: Path, made: Path | None) -> None:
    """Remove the folders a claim of ``d`` created, ``d`` up to ``made``, while empty."""
    if made is None:
        return
    d, made = d.resolve(), made.resolve()
    if not d.is_relative_to(made):  # pragma: no cover - made is d or one of its parents
        return
    for p in [d, *d.parents]:
        try:
            p.rmdir()
        except OSError:
            return
        if p == made:
            return


def release_output_dir(path: str | os.PathLike[str]) -> None:
    """End one :func:`claim_output_dir` of ``path`` by this process (the last one frees the
    lock and removes the lock file). A run that wrote nothing leaves nothing: where the claim
    marked an empty or new folder and nothing else was written there since (a command
    refused after its claim), the marker goes, and the folders the claim created."""
    key = Path(path).resolve()
    held = _HELD.get(key)
    if held is None:
        return
    held.count -= 1
    if held.count > 0:
        return
    del _HELD[key]
    if held.pid != os.getpid():  # a forked child's copy: the claim and its file are the parent's
        os.close(held.fd)  # (never LOCK_UN: that would free the parent's lock)
        return
    data = read_marker(key) if held.fresh else None
    if data is not None and not data["files"] and {p.name for p in key.iterdir()} <= set(
            _BOOKKEEPING):
        (key / MARKER).unlink()
        _unlock(key, held.fd)
        _remove_made(key, held.made)
        return
    _unlock(key, held.fd)


@atexit.register
def _release_all() -> None:
    """At exit, end the claims this process still holds (a command that returned with its
    folder claimed), so that their lock files go too."""
    for key, held in list(_HELD.items()):
        if held.pid == os.getpid():
            held.count = 1
            release_output_dir(key)


@contextmanager
def output_dir(path: str | os.PathLike[str], kind: str, *, option: str = "--out",
               wait: bool = False) -> Iterator[Path]:
    """:func:`claim_output_dir` for the length of a ``with`` block."""
    d = claim_output_dir(path, kind, option=option, wait=wait)
    try:
        yield d
    finally:
        release_output_dir(d)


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
    if p.is_relative_to(_PACKAGE):
        return "esdrl:" + p.relative_to(_PACKAGE).as_posix()
    return Path(os.path.relpath(p, Path(out).resolve())).as_posix()
