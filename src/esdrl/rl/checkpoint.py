"""Checkpoints and policies on disk: safetensors weights plus JSON metadata, no pickle.

Two artefacts live in a run directory:

* the **policy** (``policy.safetensors`` + ``policy.json``): the actor's weights, and the
  config, normaliser statistics, env id, sizes, package versions, step/epoch counts and the
  weights' sha256 that are needed to run it. This is what ``esdrl eval`` and
  :func:`esdrl.rl.load_policy` read and what ``policies/`` ships.
* the **training checkpoint** (``checkpoint-NNNNNN/``, N the save's generation): all
  networks, optimiser moments, the replay buffer, random-generator states and counters, so
  ``--resume`` continues exactly. ``state.json`` lists the sha256 of every other file.

Why it survives a kill at any point: a generation is written in full into
``checkpoint-NNNNNN.tmp/`` (each file fsynced), then renamed into place in one step, and
only then are the older generations removed (each first renamed to ``*.del``, so a
half-removed folder never looks like a checkpoint). So a complete generation exists at
every instant, and :func:`latest_checkpoint_dir` returns the newest one whose files match
their checksums; leftovers (``*.tmp``, ``*.del``, ``.NAME.tmpPID``) are removed by the next
save (:func:`remove_leftovers`). Single files are written to a temporary name, fsynced and
renamed (:mod:`esdrl.storage.atomic`, which also reads each file back before it takes its name).
A write that fails (full disk) removes its temporary file and raises
:class:`esdrl.storage.atomic.WriteError` (an ``OSError``) naming the path, leaving the previous
files intact. Checksums are not optional: a ``state.json`` without them (written before
they existed) is refused with a message naming ``esdrl migrate DIR``.

Loading reads tensors with safetensors and metadata with ``json``: neither can execute
code from the file. Malformed files raise :class:`CheckpointError` with the path and what
was wrong.

torch is imported by the functions that read or write torch tensors, not with this module:
:func:`esdrl.rl.load_policy` reads a policy through :func:`load_arrays` (numpy), so an
atlas or reproduce worker that only loads and runs policies never pays torch's import.

Fault injection (tests only, ``tests/test_checkpoint.py``): every filesystem operation of a
save (write, rename, unlink, rmdir, mkdir) is a failpoint (:mod:`esdrl.storage.failpoints`:
``ESDRL_FAULT_KILL_AT``, ``ESDRL_FAULT_ENOSPC_AT``, ``ESDRL_FAULT_LOG``).
"""

from __future__ import annotations

import json
import os
import re
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from safetensors import SafetensorError
from safetensors.numpy import load_file as np_load_file

from esdrl.storage import atomic
from esdrl.storage.atomic import sha256_file
from esdrl.storage.failpoints import fault_point
from esdrl.storage.outdir import note_dir

if TYPE_CHECKING:
    import torch

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "checkpoint_candidates",
    "latest_checkpoint_dir",
    "load_tensors",
    "package_versions",
    "read_json",
    "require_checkpoint",
    "sha256_file",
    "write_checkpoint",
]

CHECKPOINT_FORMAT = "esdrl-checkpoint/2"
_READABLE_FORMATS = ("esdrl-checkpoint/1", CHECKPOINT_FORMAT)
STATE = "state.json"
_GEN = re.compile(r"^checkpoint-(\d{6,})$")
# Layout of esdrl <= 0.1 (checkpoint.tmp -> checkpoint, old kept as checkpoint.old), newest
# first: a complete checkpoint.tmp was written after checkpoint, checkpoint.old before it.
_LEGACY = ("checkpoint.tmp", "checkpoint", "checkpoint.old")


class CheckpointError(ValueError):
    """A checkpoint or policy file is missing, truncated, corrupt or does not match."""


# -- files ---------------------------------------------------------------------------------
def package_versions() -> dict[str, str]:
    import gymnasium
    import gymnasium_robotics
    import mujoco
    import torch

    import esdrl

    return {
        "esdrl": esdrl.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "gymnasium": gymnasium.__version__,
        "gymnasium_robotics": getattr(gymnasium_robotics, "__version__", "unknown"),
    }


def _write_new(path: Path, write: Callable[[Path], object]) -> str:
    """Write ``path`` (a fresh name inside a folder renamed into place later) with
    ``write``, fsync and read it back; return its sha256 (:func:`esdrl.storage.atomic.write_synced`:
    a failure removes the partial file and raises :class:`~esdrl.storage.atomic.WriteError`)."""
    return atomic.write_synced(path, write, io_errors=(SafetensorError,))


def _read_safetensors(path: Path, loader: Any) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: file not found")
    try:
        return loader(str(path))
    # TypeError: a dtype numpy has no type for (bfloat16), read through safetensors.numpy
    except (SafetensorError, OSError, ValueError, RuntimeError, TypeError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file ({err})") from None


def load_tensors(path: Path, sha256: str | None = None) -> dict[str, torch.Tensor]:
    """Tensors of a safetensors file; with ``sha256``, the file must have that checksum."""
    from safetensors.torch import load_file

    if sha256 is not None:
        verify_sha256(path, sha256)
    tensors: dict[str, torch.Tensor] = _read_safetensors(path, load_file)
    return tensors


def load_arrays(path: Path, sha256: str | None = None) -> dict[str, NDArray[Any]]:
    """Arrays of a safetensors file, as numpy (no torch); with ``sha256``, the file must
    have that checksum."""
    if sha256 is not None:
        verify_sha256(path, sha256)
    arrays: dict[str, NDArray[Any]] = _read_safetensors(path, np_load_file)
    return arrays


def verify_sha256(path: Path, expected: object) -> None:
    if not path.is_file():
        raise CheckpointError(f"{path}: file not found")
    if not isinstance(expected, str) or not re.fullmatch(r"[0-9a-f]{64}", expected):
        raise CheckpointError(f"{path}: recorded sha256 {expected!r} is not a sha256 digest")
    got = sha256_file(path)
    if got != expected:
        raise CheckpointError(
            f"{path}: sha256 {got[:12]}... does not match the recorded {expected[:12]}... "
            "(file corrupt or changed)"
        )


def read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError(f"{path}: file not found")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CheckpointError(f"{path}: not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


# -- folders ---------------------------------------------------------------------------------
def _remove_tree(d: Path) -> None:
    """Remove a folder we wrote, one fault point per entry (a kill may land between)."""
    for p in sorted(d.iterdir()):
        if p.is_dir() and not p.is_symlink():
            _remove_tree(p)
        else:
            fault_point("unlink", p)
            p.unlink()
    fault_point("rmdir", d)
    d.rmdir()


def remove_dir(d: Path) -> None:
    """Retire ``d``: rename it to ``d.del`` (one atomic step), then delete that."""
    gone = d.with_name(d.name + ".del")
    if gone.exists():
        _remove_tree(gone)
    fault_point("rename", gone)
    os.replace(d, gone)
    _remove_tree(gone)


def replace_dir(tmp: Path, final: Path) -> None:
    """Put the complete folder ``tmp`` at ``final``, retiring what was there (listed in the
    output folder's marker first, :func:`esdrl.storage.outdir.note_dir`)."""
    note_dir(final)
    if final.exists():
        remove_dir(final)
    fault_point("rename", final)
    os.replace(tmp, final)


# Names only an interrupted save makes: checkpoint-N.tmp, X.del, .epoch-N.tmp, .NAME.tmpPID
# (+ the name's suffix: esdrl.storage.atomic.temp_name).
_LEFTOVER = re.compile(
    r"^(checkpoint-\d{6,}\.tmp|(checkpoint(-\d{6,}|\.old|\.tmp)?|epoch-\d{4,})\.del"
    r"|\.epoch-\d{4,}\.tmp|\..+\.tmp\d+(\.[^.]+)?)$"
)


def _is_leftover(p: Path) -> bool:
    return _LEFTOVER.match(p.name) is not None


def remove_leftovers(d: Path) -> None:
    """Delete what an interrupted save left in ``d``: ``*.tmp``/``*.del`` folders of
    checkpoints and snapshots and ``.NAME.tmpPID`` files. Nothing else is touched."""
    if not d.is_dir():
        return
    for p in d.iterdir():
        if not _is_leftover(p):  # (a legacy checkpoint.tmp may be complete: kept)
            continue
        if p.is_dir() and not p.is_symlink():
            _remove_tree(p)
        else:
            p.unlink(missing_ok=True)


def _generation(name: str) -> int | None:
    m = _GEN.match(name)
    return int(m.group(1)) if m else None


def checkpoint_candidates(run_dir: Path) -> list[Path]:
    """Checkpoint folders of a run, newest first (generations, then the legacy layout)."""
    if not run_dir.is_dir():
        return []
    gens = sorted(
        ((g, p) for p in run_dir.iterdir() if (g := _generation(p.name)) is not None),
        reverse=True,
    )
    legacy = [run_dir / n for n in _LEGACY if (run_dir / n).is_dir()]
    return [p for _, p in gens] + legacy


def checkpoint_problem(d: Path) -> str | None:
    """Why ``d`` is not a complete checkpoint, or None if it is."""
    try:
        state = read_json(d / STATE)
    except CheckpointError as err:
        return str(err)
    if state.get("format") not in _READABLE_FORMATS:
        return f"{d / STATE}: format {state.get('format')!r}, expected {CHECKPOINT_FORMAT!r}"
    files = state.get("files")
    if files is None:  # format 1: written before checksums; never trusted unchecked
        return (f"{d / STATE}: lists no checksums (written by an esdrl from before them); "
                f"run `esdrl migrate {d.parent}` once")
    if not isinstance(files, dict) or not files:
        return f"{d / STATE}: 'files' must map file names to sha256, got {files!r}"
    for name, sha in files.items():
        try:
            verify_sha256(d / str(name), sha)
        except CheckpointError as err:
            return str(err)
    return None


def latest_checkpoint_dir(run_dir: Path) -> Path | None:
    """The newest complete checkpoint folder of a run, or None.

    Incomplete or corrupt candidates are skipped with a warning naming them (after a
    kill only ``*.tmp``/``*.del`` folders can be incomplete, and those are never
    candidates).
    """
    for d in checkpoint_candidates(run_dir):
        problem = checkpoint_problem(d)
        if problem is None:
            return d
        warnings.warn(f"skipping checkpoint {d}: {problem}", stacklevel=2)
    return None


def require_checkpoint(run_dir: Path, purpose: str) -> Path:
    """The newest complete checkpoint of ``run_dir``, or a :class:`CheckpointError` naming
    why each candidate is not one (``purpose``: what the caller wants it for)."""
    ckpt = latest_checkpoint_dir(run_dir)
    if ckpt is None:
        found = "; ".join(f"{d.name}: {checkpoint_problem(d)}"
                          for d in checkpoint_candidates(run_dir))
        raise CheckpointError(f"{run_dir}: no complete checkpoint to {purpose}"
                              + (f" ({found})" if found else ""))
    return ckpt


def write_checkpoint(
    run_dir: Path,
    writers: dict[str, Callable[[Path], object]],
    state: dict[str, Any],
) -> Path:
    """Write a new checkpoint generation and retire the older ones; return its folder.

    ``writers`` maps file names to functions writing that file; ``state`` is stored as
    ``state.json`` with the files' sha256 under ``"files"``.
    """
    existing = checkpoint_candidates(run_dir)
    gen = 1 + max((g for p in existing if (g := _generation(p.name)) is not None), default=0)
    final = run_dir / f"checkpoint-{gen:06d}"
    tmp = final.with_name(final.name + ".tmp")
    if tmp.exists():
        _remove_tree(tmp)
    try:
        fault_point("mkdir", tmp)
        tmp.mkdir()
    except OSError as err:
        raise atomic.WriteError(f"{tmp}: could not create ({err.strerror or err})",
                                err.errno) from None
    try:
        files = {name: _write_new(tmp / name, w) for name, w in writers.items()}
        text = json.dumps({**state, "format": CHECKPOINT_FORMAT, "generation": gen,
                           "files": files})
        _write_new(tmp / STATE, lambda p: p.write_text(text))
    except (atomic.WriteError, CheckpointError):
        _remove_tree(tmp)
        raise
    note_dir(final)  # listed in the run's marker before it takes its name
    fault_point("rename", final)
    os.replace(tmp, final)
    atomic.fsync_dir(run_dir)
    for old in existing:  # only now: a complete newer generation is in place
        remove_dir(old)
    return final
