"""The one way esdrl writes a file: whole and checked, or not at all.

Every file esdrl writes (checkpoints, policies, records, reports, figures, videos, markers)
goes through :func:`write_file` (or :func:`write_files`, several files committed together):

1. the content goes to a temporary file in the same folder (``.NAME.tmpPID`` plus the
   name's suffix, so a writer that picks its format by suffix, matplotlib, Pillow or
   ffmpeg, picks the right one; the same file system, so the rename below is atomic);
2. it is flushed and fsynced;
3. it is **read back and checked** (:func:`check_file`, by suffix): JSON is parsed, CSV
   read, Markdown and HTML decoded, a PNG opened and decoded by Pillow, a GIF's frames
   counted, an MP4 reopened and its frames counted by ffmpeg, a safetensors header read;
   a writer that knows more passes its own ``check`` (a video's expected frame count);
4. it is renamed over the final name, and the folder is fsynced.

A failure at any step (a full disk, a kernel that refuses the size, an encoder that wrote
a broken file and said nothing) removes the temporary file, leaves the old file as it was
and raises :class:`WriteError`: an :class:`OSError` whose message is one line naming the
file (the CLI prints it and exits 1).

Who may replace a file in an output folder is not decided here but by a *guard*
(:func:`set_guard`; :mod:`esdrl.storage.outdir` installs the one that reads the folder's marker):
it is asked before anything is written, and told the new files' sha256 before they take
their names (so a marker can list them first). Writers of named single files the user
asked for (``esdrl rollout --video``) pass ``guarded=False``.

Append-only files are not written here: the episode store appends checksummed records
(:mod:`esdrl.experiments.store`), Optuna appends to its journal, TensorBoard to its event
files; the lock file is written in place. Those are the only exceptions.

Fault injection (tests only, ``tests/test_checkpoint.py``): each write and rename calls
:func:`fault_point`. With ``ESDRL_FAULT_KILL_AT=N`` the process SIGKILLs itself at the
N-th operation (counted from process start or :func:`reset_fault_counter`), with
``ESDRL_FAULT_KILL_AT=OP:PART[:K]`` at the K-th ``OP`` on a name containing ``PART``;
``ESDRL_FAULT_ENOSPC_AT`` (same syntax) raises ``OSError(ENOSPC)`` there;
``ESDRL_FAULT_LOG=PATH`` appends one line per operation.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import signal
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Protocol

__all__ = [
    "Content",
    "WriteError",
    "check_file",
    "check_video",
    "fault_point",
    "fsync_dir",
    "reset_fault_counter",
    "set_guard",
    "sha256_file",
    "temp_name",
    "write_file",
    "write_files",
    "write_json",
    "write_synced",
]

#: What a file is written from: its bytes, its text (UTF-8), or a function that writes it
#: to the path it is given (a figure's ``savefig``, a video encoder).
Content = bytes | str | Callable[[Path], object]
Check = Callable[[Path], None]


class WriteError(OSError):
    """A file could not be written whole (one line naming it); the old file is untouched."""

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.errno = code  # the cause's errno (ENOSPC, EFBIG, ...), if any


class Guard(Protocol):
    """Who may replace files: asked before writing, told the new digests before renaming."""

    def check(self, paths: list[Path]) -> None: ...

    def commit(self, digests: dict[Path, str]) -> None: ...


_GUARD: Guard | None = None


def set_guard(guard: Guard | None) -> None:
    """Install the guard every guarded write asks (:mod:`esdrl.storage.outdir` installs its own)."""
    global _GUARD
    _GUARD = guard


# -- fault injection (test hook, see the module docstring) -------------------------------------
_FAULT_OPS = 0
_FAULT_MATCHES: dict[str, int] = {}


def reset_fault_counter() -> None:
    global _FAULT_OPS
    _FAULT_OPS = 0
    _FAULT_MATCHES.clear()


def _fault_hit(spec: str | None, op: str, name: str) -> bool:
    """``N``: the N-th operation; ``OP:PART[:K]``: the K-th (default 1st) ``OP`` on a name
    containing ``PART``."""
    if not spec:
        return False
    if spec.isdigit():
        return int(spec) == _FAULT_OPS
    want_op, _, rest = spec.partition(":")
    part, _, k = rest.partition(":")
    if op != want_op or part not in name:
        return False
    _FAULT_MATCHES[spec] = _FAULT_MATCHES.get(spec, 0) + 1
    return _FAULT_MATCHES[spec] == int(k or 1)


def fault_point(op: str, path: Path) -> None:
    """Mark one filesystem operation (``op`` on ``path``) as a fault site."""
    global _FAULT_OPS
    env = os.environ
    if not ("ESDRL_FAULT_KILL_AT" in env or "ESDRL_FAULT_ENOSPC_AT" in env
            or "ESDRL_FAULT_LOG" in env):
        return
    _FAULT_OPS += 1
    log = env.get("ESDRL_FAULT_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{_FAULT_OPS} {op} {path.name}\n")
    if _fault_hit(env.get("ESDRL_FAULT_KILL_AT"), op, path.name):
        os.kill(os.getpid(), signal.SIGKILL)
    if _fault_hit(env.get("ESDRL_FAULT_ENOSPC_AT"), op, path.name):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


# -- checks: read the bytes back ---------------------------------------------------------------
def _reason(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def _check_json(path: Path) -> None:
    json.loads(path.read_bytes())


def _check_text(path: Path) -> None:
    path.read_bytes().decode("utf-8")


def _check_csv(path: Path) -> None:
    import csv

    with path.open(newline="", encoding="utf-8") as f:
        for _ in csv.reader(f):
            pass


def _check_image(path: Path) -> None:
    from PIL import Image

    with Image.open(path) as im:
        im.load()  # decodes every pixel: a truncated PNG fails here


def _check_zip(path: Path) -> None:
    import zipfile

    with zipfile.ZipFile(path) as z:
        bad = z.testzip()
    if bad is not None:
        raise ValueError(f"member {bad!r} is damaged")


def _check_safetensors(path: Path) -> None:
    from safetensors import safe_open

    with safe_open(str(path), framework="numpy") as f:
        f.keys()


def check_video(path: Path, frames: int | None = None) -> None:
    """A GIF or MP4 that decodes, with ``frames`` frames (of the GIF's delay each) if given.

    Pillow merges identical consecutive GIF frames into one of their summed delay, so a
    GIF is checked by its total duration. An MP4's frames are counted by decoding it with
    the ffmpeg of ``imageio-ffmpeg``.
    """
    if path.suffix.lower() == ".gif":
        from PIL import Image

        with Image.open(path) as im:
            if im.format != "GIF":
                raise ValueError(f"not a GIF ({im.format})")
            total, first = 0, None
            for i in range(getattr(im, "n_frames", 1)):
                im.seek(i)
                im.load()
                d = int(im.info.get("duration", 0))
                first = d if first is None else first
                total += d
        if frames is not None and first and total != frames * first:
            raise ValueError(f"holds {total // first} frames' time, expected {frames}")
        return
    import imageio_ffmpeg

    n, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    if n < 1 or (frames is not None and n != frames):
        raise ValueError(f"decodes to {n} frames, expected {frames if frames else '>= 1'}")


_CHECKS: Mapping[str, Check] = {
    ".json": _check_json, ".csv": _check_csv, ".md": _check_text, ".html": _check_text,
    ".txt": _check_text, ".png": _check_image, ".gif": check_video, ".mp4": check_video,
    ".safetensors": _check_safetensors, ".zip": _check_zip,
}


def check_file(path: Path, suffix: str | None = None) -> None:
    """Read ``path`` back as its suffix (or ``suffix``) says; raise if it is not whole."""
    check = _CHECKS.get((suffix if suffix is not None else path.suffix).lower())
    if check is not None:
        check(path)


# -- writing -----------------------------------------------------------------------------------
def temp_name(path: Path) -> Path:
    """The temporary name a write of ``path`` uses: ``.NAME.tmpPID`` + the suffix."""
    return path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(folder: Path) -> None:
    """Make a rename or removal in ``folder`` durable (no-op where folders cannot be
    opened)."""
    try:
        _fsync(folder)
    except (PermissionError, IsADirectoryError):  # pragma: no cover - not on Linux
        pass


def write_synced(path: Path, content: Content, *, check: Check | None = None,
                 name: Path | None = None,
                 io_errors: tuple[type[Exception], ...] = ()) -> str:
    """Write ``path`` (a fresh name: a temporary file, or a file inside a folder that is
    renamed into place as a whole), fsync it and check it; return its sha256.

    ``name`` is the file the error message names (default ``path``). A failure removes
    ``path`` and raises :class:`WriteError`; so do the exceptions ``io_errors`` of a
    writer function that reports I/O failures in its own type. Any other exception of a
    writer function (a bug, a bad value) is raised as it is, after the removal.
    """
    shown = name if name is not None else path
    try:
        fault_point("write", shown)
        if isinstance(content, bytes | str):
            data = content.encode() if isinstance(content, str) else content
            with path.open("wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
        else:
            try:
                content(path)
            except io_errors as err:  # an encoder's own I/O error (safetensors)
                raise WriteError(f"{shown}: could not write ({_reason(err)})") from None
            _fsync(path)
        try:
            (check or (lambda p: check_file(p, shown.suffix)))(path)
        except WriteError:
            raise
        except Exception as err:  # a reader's OSError too (Pillow's "cannot identify")
            why = _reason(err).replace(str(path), shown.name)
            raise WriteError(f"{shown}: written but not readable back ({why}); "
                             "the file there is unchanged") from None
        return sha256_file(path)
    except WriteError:
        path.unlink(missing_ok=True)
        raise
    except OSError as err:
        path.unlink(missing_ok=True)
        why = err.strerror or _reason(err)
        raise WriteError(f"{shown}: could not write ({why})", err.errno) from None
    except BaseException:
        path.unlink(missing_ok=True)
        raise


def write_files(files: Mapping[Path, Content], *, checks: Mapping[Path, Check] | None = None,
                guarded: bool = True,
                io_errors: tuple[type[Exception], ...] = ()) -> dict[Path, str]:
    """Write several files as one step: every temporary file is written and checked before
    the first takes its name; returns each file's sha256.

    A failure before the renames leaves every old file as it was. The renames follow in
    the order given (a kill between two leaves some files new and the others old, each
    whole).
    """
    paths = [Path(p) for p in files]
    if guarded and _GUARD is not None:
        _GUARD.check(paths)
    temps: dict[Path, Path] = {}
    try:
        digests: dict[Path, str] = {}
        for p, content in zip(paths, files.values(), strict=True):
            tmp = temp_name(p)
            temps[p] = tmp
            digests[p] = write_synced(tmp, content, name=p, check=(checks or {}).get(p),
                                      io_errors=io_errors)
        if guarded and _GUARD is not None:
            _GUARD.commit(digests)
        for p in paths:
            try:
                fault_point("rename", p)
                os.replace(temps[p], p)
            except OSError as err:
                raise WriteError(f"{p}: could not rename into place "
                                 f"({err.strerror or _reason(err)})", err.errno) from None
        for folder in dict.fromkeys(p.parent for p in paths):
            fsync_dir(folder)
        return digests
    finally:
        for tmp in temps.values():
            if tmp.exists():
                tmp.unlink()


def write_file(path: str | os.PathLike[str], content: Content, *, check: Check | None = None,
               guarded: bool = True, io_errors: tuple[type[Exception], ...] = ()) -> str:
    """Write ``path`` atomically and checked (module docstring); return its sha256.

    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "a.json"
    >>> len(write_file(p, '{"a": 1}')), p.read_text()
    (64, '{"a": 1}')
    >>> write_file(p, '{"a": ')                                  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    esdrl.storage.atomic.WriteError: ...a.json: written but not readable back (...); the file ...
    >>> p.read_text(), sorted(q.name for q in p.parent.iterdir())
    ('{"a": 1}', ['a.json'])
    """
    p = Path(path)
    return write_files({p: content}, checks={p: check} if check else None,
                       guarded=guarded, io_errors=io_errors)[p]


def write_json(path: str | os.PathLike[str], obj: object, *, indent: int | None = 1) -> str:
    """``json.dumps(obj, indent=indent)`` written by :func:`write_file`."""
    return write_file(path, json.dumps(obj, indent=indent))
