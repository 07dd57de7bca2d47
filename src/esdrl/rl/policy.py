"""A trained, frozen policy: obs dict -> action, loaded strictly and without pickle.

>>> from esdrl.rl import load_policy                     # doctest: +SKIP
>>> pi = load_policy("policies/fetch-push")              # doctest: +SKIP
>>> action = pi(obs)   # obs: the Fetch observation dict  # doctest: +SKIP
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from esdrl.rl.checkpoint import (
    CheckpointError,
    atomic_write_text,
    load_tensors,
    package_versions,
    read_json,
    save_tensors,
    verify_sha256,
)
from esdrl.rl.networks import Actor
from esdrl.rl.normalizer import IdentityNormalizer, RunningNormalizer

__all__ = ["POLICY_FORMAT", "Policy", "load_policy", "save_policy"]

POLICY_FORMAT = "esdrl-policy/1"
WEIGHTS, META = "policy.safetensors", "policy.json"


def _numpy_layers(actor: Actor) -> list[tuple[str, NDArray[np.float32], NDArray[np.float32]]]:
    """The actor's layers as numpy arrays: ("linear"|"layernorm"|"relu", weight, bias)."""
    layers: list[tuple[str, NDArray[np.float32], NDArray[np.float32]]] = []
    empty = np.zeros(0, np.float32)
    for m in actor.net:
        if isinstance(m, torch.nn.Linear):
            layers.append(("linear", m.weight.detach().numpy().T.copy(),
                           m.bias.detach().numpy().copy()))
        elif isinstance(m, torch.nn.LayerNorm):
            layers.append(("layernorm", m.weight.detach().numpy().copy(),
                           m.bias.detach().numpy().copy()))
        elif isinstance(m, torch.nn.ReLU):
            layers.append(("relu", empty, empty))
        else:  # pragma: no cover - Actor only builds the three kinds
            raise TypeError(f"unsupported layer {m!r}")
    return layers


class Policy:
    """The frozen actor mu_theta with its input normalisation; no exploration noise.

    Calls on a single observation run the actor in numpy from weights copied at
    construction: at batch 1 torch's per-op dispatch dominates (measured here about
    150 us a call, a quarter of an env step, against ~30 us in numpy; see
    ``benchmarks/controller_overhead.py``). Batched calls use torch. Both give the same
    action to float32 rounding (``tests/test_rl.py``).
    """

    def __init__(
        self,
        actor: Actor,
        o_norm: RunningNormalizer,
        g_norm: RunningNormalizer,
        meta: dict[str, Any],
    ) -> None:
        self.actor = actor  # used under inference_mode only; not modified here
        self._layers = _numpy_layers(actor)
        identity = isinstance(o_norm, IdentityNormalizer)
        self._mean = np.concatenate([o_norm.mean, g_norm.mean]) * (not identity)
        self._std = np.where(identity, 1.0, np.concatenate([o_norm.std, g_norm.std]))
        self._clip = np.inf if identity else o_norm.clip
        self._ln_eps = float(next(
            (m.eps for m in actor.net if isinstance(m, torch.nn.LayerNorm)), 1e-5))
        self.o_norm, self.g_norm = o_norm, g_norm
        self.meta = meta
        self.env_id: str = meta["env_id"]
        self.obs_dim: int = int(meta["obs_dim"])
        self.goal_dim: int = int(meta["goal_dim"])
        self.act_dim: int = int(meta["act_dim"])

    def state(self, obs: dict[str, NDArray[Any]]) -> NDArray[np.float32]:
        """s = [o; g] (normalised as in training), batched over leading axes; a missing,
        non-numeric or non-finite entry raises ValueError naming it."""
        for key in ("observation", "desired_goal"):
            if key not in obs:
                raise ValueError(f"obs has no {key!r} entry (it has {sorted(obs)})")
        o, g = np.asarray(obs["observation"]), np.asarray(obs["desired_goal"])
        for key, x in (("observation", o), ("desired_goal", g)):
            if x.dtype.kind not in "fiu":
                raise ValueError(f"obs[{key!r}] is not numeric (dtype {x.dtype})")
            if not np.isfinite(x).all():
                bad = np.flatnonzero(~np.isfinite(x)).tolist()
                raise ValueError(f"obs[{key!r}] is not finite at entries {bad}")
        if o.shape[-1] != self.obs_dim or g.shape[-1] != self.goal_dim:
            raise ValueError(
                f"policy for {self.env_id} expects observation size {self.obs_dim} and goal "
                f"size {self.goal_dim}, got {o.shape[-1]} and {g.shape[-1]}"
            )
        # One pass over [o; g] with the two normalisers' statistics side by side.
        z = (np.concatenate([o, g], axis=-1) - self._mean) / self._std
        out: NDArray[np.float32] = np.clip(z, -self._clip, self._clip).astype(np.float32)
        return out

    def _forward_numpy(self, s: NDArray[np.float32]) -> NDArray[np.float32]:
        h = s
        for kind, w, b in self._layers:
            if kind == "linear":
                h = h @ w + b
            elif kind == "layernorm":
                mu = h.mean(axis=-1, keepdims=True)
                var = ((h - mu) ** 2).mean(axis=-1, keepdims=True)
                h = (h - mu) / np.sqrt(var + self._ln_eps) * w + b
            else:
                h = np.maximum(h, 0.0)
        out: NDArray[np.float32] = np.tanh(h).astype(np.float32)
        return out

    def __call__(self, obs: dict[str, NDArray[Any]]) -> NDArray[np.float32]:
        """a_t^RL = mu_theta(s_t), in [-1, 1]^act_dim (batched if obs is)."""
        s = self.state(obs)
        if s.ndim == 1:
            return self._forward_numpy(s)
        with torch.inference_mode():
            a = self.actor(torch.from_numpy(s))
        out: NDArray[np.float32] = a.numpy()
        return out


def save_policy(
    run_dir: Path,
    actor: Actor,
    o_norm: RunningNormalizer,
    g_norm: RunningNormalizer,
    meta: dict[str, Any],
) -> None:
    """Write ``policy.safetensors`` and ``policy.json`` (with the weights' sha256), each
    atomically."""
    run_dir.mkdir(parents=True, exist_ok=True)
    sha = save_tensors(run_dir / WEIGHTS, dict(actor.state_dict()))
    full = {
        "format": POLICY_FORMAT,
        **meta,
        "normalize": not isinstance(o_norm, IdentityNormalizer),
        "o_norm": {k: v.tolist() for k, v in o_norm.state().items()},
        "g_norm": {k: v.tolist() for k, v in g_norm.state().items()},
        "clip_obs": o_norm.clip,
        "versions": package_versions(),
        "weights_sha256": sha,
    }
    atomic_write_text(run_dir / META, json.dumps(full, indent=1))


def _require(meta: dict[str, Any], key: str, path: Path) -> Any:
    if key not in meta:
        raise CheckpointError(f"{path}: missing key {key!r}")
    return meta[key]


def load_policy(path: str | Path, *, env_id: str | None = None) -> Policy:
    """Load a policy directory written by ``esdrl train``.

    ``env_id``, if given, must be the task the policy was trained on; otherwise a
    :class:`CheckpointError` names both. Truncated or corrupt files, weights whose sha256
    differs from ``weights_sha256`` in ``policy.json``, weights whose shapes do not match
    the recorded sizes and non-finite normaliser statistics raise :class:`CheckpointError`
    too.
    """
    path = Path(path)
    if path.is_file():
        path = path.parent
    meta_path = path / META
    meta = read_json(meta_path)
    if meta.get("format") != POLICY_FORMAT:
        raise CheckpointError(
            f"{meta_path}: format {meta.get('format')!r}, expected {POLICY_FORMAT!r}"
        )
    trained_on = _require(meta, "env_id", meta_path)
    if env_id is not None and env_id != trained_on:
        raise CheckpointError(
            f"{path}: policy was trained on {trained_on!r}, not on {env_id!r}"
        )
    try:
        obs_dim, goal_dim, act_dim = (
            int(_require(meta, k, meta_path)) for k in ("obs_dim", "goal_dim", "act_dim")
        )
        hidden = tuple(int(h) for h in _require(meta, "hidden", meta_path))
        clip = float(meta.get("clip_obs", 5.0))
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"{meta_path}: malformed sizes ({err})") from None
    # Policies written before checksums existed have none; every policy esdrl writes has one.
    if "weights_sha256" in meta:
        verify_sha256(path / WEIGHTS, meta["weights_sha256"])
    tensors = load_tensors(path / WEIGHTS)
    actor = Actor(obs_dim + goal_dim, act_dim, hidden)
    expected = {k: tuple(v.shape) for k, v in actor.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != got:
        diff = sorted(set(expected.items()) ^ set(got.items()))[:4]
        raise CheckpointError(
            f"{path / WEIGHTS}: weights do not match an actor for obs {obs_dim} + goal "
            f"{goal_dim} -> action {act_dim}, hidden {hidden}; differing entries: {diff}"
        )
    actor.load_state_dict(tensors, strict=True)
    actor.requires_grad_(False)
    if meta.get("normalize", False):
        o_norm = RunningNormalizer(obs_dim, clip=clip)
        g_norm = RunningNormalizer(goal_dim, clip=clip)
        try:
            o_norm.load_state({k: np.asarray(v) for k, v in meta["o_norm"].items()})
            g_norm.load_state({k: np.asarray(v) for k, v in meta["g_norm"].items()})
        except (KeyError, ValueError, TypeError) as err:
            raise CheckpointError(f"{meta_path}: bad normaliser statistics ({err})") from None
    else:
        o_norm, g_norm = IdentityNormalizer(obs_dim), IdentityNormalizer(goal_dim)
    return Policy(actor, o_norm, g_norm, meta)
