"""Stable-Baselines3 policies as the RL half of esdrl's controllers.

>>> from esdrl.rl import policy_from_sb3                       # doctest: +SKIP
>>> pi = policy_from_sb3("ddpg_push.zip", task="push")         # doctest: +SKIP
>>> ctrl = make_controller("es-drl", task="push", policy=pi, params=p)  # doctest: +SKIP

:func:`policy_from_sb3` takes a saved SB3 model (``.zip``) or a live one and returns a
callable observation dict -> action, a_t^RL = mu_theta(s_t), that every controller of
:func:`esdrl.control.make_controller` accepts. Supported: the deterministic actors of
DDPG and TD3 (``actor.mu``: Linear/ReLU layers and a final tanh) and of SAC (and TQC,
which shares SAC's actor: ``latent_pi`` then ``mu``, action tanh(mu)) with
``MultiInputPolicy`` on the Fetch observation dict and SB3's default ReLU activations.

What reading a ``.zip`` does and does not execute. SB3's own loader
(``stable_baselines3.common.save_util.load_from_zip_file``) unpickles (cloudpickle) parts
of the archive's ``data`` entry -- spaces, schedules, the policy class -- so loading a
model with SB3 runs code from the file. This module never calls it:

* ``data`` is parsed with :func:`json.loads` only; its pickled entries are never decoded.
  Only the plain ``policy_kwargs`` (``net_arch``) is read, and a pickled ``policy_kwargs``
  (a custom ``activation_fn`` or extractor class) is refused.
* ``policy.pth`` (the weights, torch's zip format) is read by
  ``torch.load(..., weights_only=True)``: PyTorch's restricted unpickler, which builds only
  tensors, primitive containers and an allow-list of torch types and refuses every other
  global, so no code from the file runs (tested with a payload that would create a file).
  The result must be a flat dict of tensors, or it is refused.
* No other entry (optimisers, ``pytorch_variables.pth``) is opened.

Not carried over: observation normalisation done outside the model (``VecNormalize``
statistics live in a separate file SB3 does not put in the zip); a model trained with it
will act on raw observations here. The archive records no env id, so ``task`` is checked by
observation and action sizes only (push and pick-and-place have the same sizes).
"""

from __future__ import annotations

import json
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from esdrl.rl.policy import FixedOrderMLP

__all__ = ["SB3Policy", "is_sb3_zip", "policy_from_sb3"]

#: SB3's ``CombinedExtractor`` flattens each entry of the observation Dict in the Dict's
#: key order; gymnasium sorts the Fetch Dict's keys, so this is the input layout.
OBS_KEYS = ("achieved_goal", "desired_goal", "observation")
#: Sizes of the Fetch observation entries (push and pick-and-place alike) and the action.
FETCH_SIZES = {"achieved_goal": 3, "desired_goal": 3, "observation": 25}
ACT_DIM = 4
_RELU = ("relu", np.zeros(0), np.zeros(0))


def is_sb3_zip(path: str | Path) -> bool:
    """True for an existing file that is a zip archive holding ``data`` and ``policy.pth``."""
    p = Path(path)
    if not p.is_file() or not zipfile.is_zipfile(p):
        return False
    with zipfile.ZipFile(p) as z:
        names = set(z.namelist())
    return {"data", "policy.pth"} <= names


def _linear(sd: Mapping[str, NDArray[Any]], name: str, source: str
            ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The Linear layer ``name.weight`` / ``name.bias`` as (W^T, b), checked: both present,
    a 2-D weight (out, in) and a 1-D bias (out,), real floats, every entry finite."""
    for part in ("weight", "bias"):
        if f"{name}.{part}" not in sd:
            raise ValueError(f"{source}: {name}.{part} is missing")
    w, b = sd[f"{name}.weight"], sd[f"{name}.bias"]
    for key, x, ndim in ((f"{name}.weight", w, 2), (f"{name}.bias", b, 1)):
        if x.dtype.kind != "f":
            raise ValueError(f"{source}: {key} has dtype {x.dtype}, expected real floats")
        if x.ndim != ndim or 0 in x.shape:
            raise ValueError(f"{source}: {key} has shape {tuple(x.shape)}, expected a "
                             f"non-empty {ndim}-D array")
        if not np.isfinite(x).all():
            raise ValueError(f"{source}: {key} is not finite at "
                             f"{np.argwhere(~np.isfinite(x))[:3].tolist()}")
    if b.shape[0] != w.shape[0]:
        raise ValueError(f"{source}: {name}.bias has {b.shape[0]} entries for "
                         f"{w.shape[0]} outputs")
    return np.asarray(w, np.float32).T.copy(), np.asarray(b, np.float32).copy()


def _layers(sd: Mapping[str, NDArray[Any]], prefix: str, source: str
            ) -> list[tuple[NDArray[np.float32], NDArray[np.float32]]]:
    """The Linear layers ``prefix.N.weight/bias`` in index order, as (W^T, b) pairs."""
    pat = re.compile(re.escape(prefix) + r"\.(\d+)\.weight$")
    idx = sorted(int(m.group(1)) for k in sd if (m := pat.match(k)))
    return [_linear(sd, f"{prefix}.{i}", source) for i in idx]


def _chain(layers: list[tuple[NDArray[np.float32], NDArray[np.float32]]], source: str) -> None:
    """Each layer's input size must be the previous layer's output size."""
    for i in range(1, len(layers)):
        n_out, n_in = layers[i - 1][0].shape[1], layers[i][0].shape[0]
        if n_in != n_out:
            raise ValueError(f"{source}: actor layer {i} takes {n_in} inputs, but layer "
                             f"{i - 1} gives {n_out}")


class SB3Policy:
    """The deterministic actor of an SB3 DDPG/TD3/SAC model, run by
    :class:`~esdrl.rl.policy.FixedOrderMLP`: the same action bits on every x86-64 CPU.

    Args:
        state_dict: The SB3 policy's weights (``policy.pth`` of the zip, or
            ``model.policy.state_dict()``), as tensors or arrays.
        task: Optional ``"push"`` or ``"pick-and-place"``; sets :attr:`env_id` (used by
            ``esdrl eval``) after checking the sizes.
        source: Where the weights came from, for messages.
    """

    def __init__(
        self, state_dict: Mapping[str, Any], *, task: str | None = None, source: str = "model"
    ) -> None:
        # Everything is checked here, before the first step: shapes, real float dtypes,
        # finite entries (each error names ``source``, the zip).
        sd = {k: v.detach().cpu().numpy() if hasattr(v, "detach") else np.asarray(v)
              for k, v in state_dict.items() if k.startswith("actor.")}
        if "actor.latent_pi.0.weight" in sd:  # SAC / TQC: tanh(mu(latent_pi(x)))
            self.kind = "sac"
            self._hidden = _layers(sd, "actor.latent_pi", source)
            self._out = _linear(sd, "actor.mu", source)
        elif "actor.mu.0.weight" in sd:  # DDPG / TD3: tanh(mu(x)), mu = Linear/ReLU stack
            self.kind = "td3"
            layers = _layers(sd, "actor.mu", source)
            self._hidden, self._out = layers[:-1], layers[-1]
        else:
            raise ValueError(
                f"{source}: no DDPG/TD3 ('actor.mu.0.weight') or SAC ('actor.latent_pi.0."
                f"weight') actor in the weights; actor keys: {sorted(sd)[:6]}"
            )
        _chain([*self._hidden, self._out], source)
        self.in_dim = int(self._hidden[0][0].shape[0] if self._hidden else self._out[0].shape[0])
        self.act_dim = int(self._out[0].shape[1])
        expected_in = sum(FETCH_SIZES.values())
        if self.in_dim != expected_in or self.act_dim != ACT_DIM:
            raise ValueError(
                f"{source}: actor maps {self.in_dim} inputs to {self.act_dim} actions; a Fetch "
                f"MultiInputPolicy maps {expected_in} (achieved_goal 3 + desired_goal 3 + "
                f"observation 25) to {ACT_DIM}"
            )
        self.mlp = FixedOrderMLP([
            *(layer for w, b in self._hidden for layer in (("linear", w, b), _RELU)),
            ("linear", *self._out),
        ])
        self.task = task
        self.env_id: str | None = None
        if task is not None:
            from esdrl.envs import TASKS

            if task not in TASKS:
                raise ValueError(f"task must be one of {sorted(TASKS)}, got {task!r}")
            self.env_id = TASKS[task]
        self.source = source

    def state(self, obs: Mapping[str, NDArray[Any]]) -> NDArray[np.float32]:
        """SB3's flattened input: [achieved_goal; desired_goal; observation]."""
        parts = []
        for k in OBS_KEYS:
            v = np.asarray(obs[k], dtype=np.float32)
            if v.shape[-1] != FETCH_SIZES[k]:
                raise ValueError(
                    f"SB3 policy ({self.source}) expects {k} of size {FETCH_SIZES[k]}, got "
                    f"{v.shape[-1]}"
                )
            parts.append(v)
        return np.concatenate(parts, axis=-1)

    def __call__(self, obs: Mapping[str, NDArray[Any]]) -> NDArray[np.float32]:
        """a_t^RL = tanh(mu(s_t)) in [-1, 1]^4 (the Fetch action box, so no rescaling)."""
        return self.mlp(self.state(obs))


def _read_zip(path: Path) -> dict[str, Any]:
    """The weights of an SB3 zip, read without running code from it (module docstring)."""
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data").decode())
            raw = z.read("policy.pth")
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not a Stable-Baselines3 model zip ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: 'data' holds a JSON {type(data).__name__}, not SB3's object "
                         "of model attributes; not a Stable-Baselines3 model zip")
    kwargs = data.get("policy_kwargs", {})
    if isinstance(kwargs, dict) and ":serialized:" in kwargs:
        raise ValueError(
            f"{path}: policy_kwargs is pickled (a custom activation_fn or class); esdrl reads "
            "only plain policy_kwargs such as net_arch and never unpickles"
        )
    return _state_dict(raw, source=f"{path.name}: policy.pth")


def _state_dict(raw: bytes, *, source: str) -> dict[str, NDArray[Any]]:
    """The tensors of a ``torch.save``-d state dict as numpy arrays, via torch's
    ``weights_only`` loader (no code from the file runs; anything but tensors is refused)."""
    import io
    import pickle

    import torch

    try:
        sd = torch.load(io.BytesIO(raw), weights_only=True, map_location="cpu")
    except (pickle.UnpicklingError, RuntimeError, ValueError, EOFError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"{source}: refusing to load it ({first})") from None
    if not isinstance(sd, Mapping):
        raise ValueError(f"{source}: holds {type(sd).__name__}, expected a state dict")
    bad = [k for k, v in sd.items() if not isinstance(v, torch.Tensor)]
    if bad:
        raise ValueError(f"{source}: entries {bad[:4]} are not tensors")
    out: dict[str, NDArray[Any]] = {}
    for k, v in sd.items():
        try:
            out[str(k)] = v.detach().numpy()
        except (TypeError, RuntimeError) as err:  # bfloat16 and other non-numpy types
            raise ValueError(f"{source}: entry {k!r} ({v.dtype}) is not an array of real "
                             f"floats ({str(err).splitlines()[0]})") from None
    return out


def policy_from_sb3(path_or_model: str | Path | Any, *, task: str | None = None) -> SB3Policy:
    """An SB3 model (``.zip`` path, or a live ``DDPG``/``TD3``/``SAC``) as an esdrl policy.

    ``task`` (``"push"`` / ``"pick-and-place"``), if given, is recorded and the sizes are
    checked against it. Raises :class:`ValueError` naming the file for anything else.
    """
    if isinstance(path_or_model, str | Path):
        p = Path(path_or_model)
        if not p.is_file():
            raise ValueError(f"SB3 model {str(p)!r}: file not found")
        return SB3Policy(_read_zip(p), task=task, source=p.name)
    policy = getattr(path_or_model, "policy", None)
    if policy is None or not hasattr(policy, "state_dict"):
        raise ValueError(
            f"policy_from_sb3 takes a .zip path or an SB3 model, got {type(path_or_model)!r}"
        )
    return SB3Policy(policy.state_dict(), task=task, source=type(path_or_model).__name__)
