"""Checkpoints and policies on disk: safetensors weights plus JSON metadata, no pickle.

Two artefacts live in a run directory:

* the **policy** (``policy.safetensors`` + ``policy.json``): the actor's weights, and the
  config, normaliser statistics, env id, sizes, package versions and step/epoch counts that
  are needed to run it. This is what ``esdrl eval`` and :func:`esdrl.rl.load_policy` read
  and what ``policies/`` ships.
* the **training checkpoint** (``checkpoint/``): all networks, optimiser moments, the
  replay buffer, random-generator states and counters, so ``--resume`` continues exactly.

Every file is written to a temporary name and renamed into place; the checkpoint folder is
swapped in whole (``checkpoint.tmp`` -> ``checkpoint``), so a run killed mid-write leaves
the previous checkpoint intact. Loading reads tensors with safetensors and metadata with
``json``: neither can execute code from the file. Malformed files raise
:class:`CheckpointError` with the path and what was wrong.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from safetensors import SafetensorError
from safetensors.numpy import load_file as np_load_file
from safetensors.numpy import save_file as np_save_file
from safetensors.torch import load_file, save_file

__all__ = [
    "CheckpointError",
    "atomic_write_text",
    "load_tensors",
    "package_versions",
    "read_json",
    "save_tensors",
]


class CheckpointError(ValueError):
    """A checkpoint or policy file is missing, truncated, corrupt or does not match."""


def package_versions() -> dict[str, str]:
    import gymnasium
    import gymnasium_robotics
    import mujoco

    import esdrl

    return {
        "esdrl": esdrl.__version__,
        "torch": torch.__version__,
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "gymnasium": gymnasium.__version__,
        "gymnasium_robotics": getattr(gymnasium_robotics, "__version__", "unknown"),
    }


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp{os.getpid()}")


def atomic_write_text(path: Path, text: str) -> None:
    tmp = _tmp(path)
    tmp.write_text(text)
    os.replace(tmp, path)


def save_tensors(path: Path, tensors: dict[str, torch.Tensor]) -> None:
    tmp = _tmp(path)
    save_file({k: v.detach().contiguous().cpu() for k, v in tensors.items()}, str(tmp))
    os.replace(tmp, path)


def save_arrays(path: Path, arrays: dict[str, NDArray[Any]]) -> None:
    tmp = _tmp(path)
    np_save_file({k: np.ascontiguousarray(v) for k, v in arrays.items()}, str(tmp))
    os.replace(tmp, path)


def _read_safetensors(path: Path, loader: Any) -> Any:
    if not path.is_file():
        raise CheckpointError(f"{path}: file not found")
    try:
        return loader(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file ({err})") from None


def load_tensors(path: Path) -> dict[str, torch.Tensor]:
    tensors: dict[str, torch.Tensor] = _read_safetensors(path, load_file)
    return tensors


def load_arrays(path: Path) -> dict[str, NDArray[Any]]:
    arrays: dict[str, NDArray[Any]] = _read_safetensors(path, np_load_file)
    return arrays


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


def swap_in_dir(tmp_dir: Path, final_dir: Path) -> None:
    """Replace ``final_dir`` by the fully written ``tmp_dir`` (old one kept until done)."""
    old = final_dir.with_name(final_dir.name + ".old")
    if old.exists():
        shutil.rmtree(old)
    if final_dir.exists():
        os.replace(final_dir, old)
    os.replace(tmp_dir, final_dir)
    if old.exists():
        shutil.rmtree(old)


def latest_checkpoint_dir(run_dir: Path) -> Path | None:
    """The complete checkpoint folder of a run, or None (a half-swapped one is recovered)."""
    for name in ("checkpoint", "checkpoint.old"):
        d = run_dir / name
        if (d / "state.json").is_file():
            return d
    return None
