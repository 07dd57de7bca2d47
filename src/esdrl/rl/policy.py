"""A trained, frozen policy: obs dict -> action, loaded strictly and without pickle.

>>> from esdrl.rl import load_policy                     # doctest: +SKIP
>>> pi = load_policy("policies/fetch-push")              # doctest: +SKIP
>>> action = pi(obs)   # obs: the Fetch observation dict  # doctest: +SKIP

The actor runs in :class:`FixedOrderMLP`, whose actions are the same bits on every x86-64
CPU. A float32 forward pass through a BLAS or through torch is not: the kernel a library
picks for the CPU (OpenBLAS's SkylakeX or Haswell sgemv, MKL's AVX-512 or AVX2 sgemm)
fixes the order in which each dot product is summed, so an AVX2 and an AVX-512 machine get
actions a few float32 ulps apart, and the closed loop of policy and contact grows that into
a different episode (E1 seed 0 under RL-only: final d2 0.03707 m with OpenBLAS's Haswell
kernels, 0.03637 m with its SkylakeX ones). Training is not affected: the learner keeps
torch and the training episodes act with :class:`esdrl.rl.networks.NumpyActor` (float32
through numpy's BLAS, for speed), so a training run's bits may depend on the CPU's kernels.

Loading does not import torch: the weights are read as numpy arrays
(:func:`esdrl.rl.checkpoint.load_arrays`), their names and shapes checked against the
actor's layout (:func:`actor_shapes`), and :class:`FixedOrderMLP` built from them. An atlas
or reproduce worker that loads policies and runs episodes so starts without torch's
import; :attr:`Policy.actor`, the torch module, is built on first access. Measured side by
side with ``benchmarks/cli_startup.py --work`` (5 interleaved runs, load average 2.7 on 2
cores), medians before / after: a fresh process that loads the shipped push policy and
runs one 20-step ES-DRL episode, 5.9 s / 1.9 s; ``esdrl eval fetch-push --episodes 1``,
11.5 s / 6.6 s.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from esdrl.rl.checkpoint import (
    CheckpointError,
    load_arrays,
    package_versions,
    read_json,
    verify_sha256,
)
from esdrl.rl.fixed_math import fixed_tanh, sum_rows
from esdrl.rl.normalizer import IdentityNormalizer, RunningNormalizer
from esdrl.storage import atomic

if TYPE_CHECKING:
    from esdrl.rl.networks import Actor

__all__ = ["MAX_DIM", "POLICY_FORMAT", "POLICY_FORWARD", "FixedOrderMLP", "Policy",
           "actor_shapes", "fixed_tanh", "load_policy", "policy_file_contents",
           "save_policy"]

POLICY_FORMAT = "esdrl-policy/1"
WEIGHTS, META = "policy.safetensors", "policy.json"
#: The forward pass that computes every loaded policy's actions; a new value means actions
#: may change in their last bits (results from before it are not comparable bit for bit).
POLICY_FORWARD = "fixed-order-float64/1"
#: Largest size (observation, goal, action, hidden width) a policy file may state: checked
#: before anything is allocated (a Fetch policy has 25 + 3 -> 4 and 256-wide layers).
MAX_DIM = 1 << 16
MAX_LAYERS = 64

#: One layer of :class:`FixedOrderMLP`: ``("linear", W, b)`` with W of shape (n_in, n_out),
#: ``("layernorm", gain, bias)`` or ``("relu", _, _)``.
Layer = tuple[str, NDArray[Any], NDArray[Any]]

_KERNEL: list[Any] = []


def _compiled_forward() -> Any:
    """:func:`esdrl.rl.fixed_kernel.forward_rows`, or None where Numba does not import;
    imported on first use (Numba's import costs about 0.4 s)."""
    if not _KERNEL:
        try:
            from esdrl.rl import fixed_kernel
        except ImportError:
            _KERNEL.append(None)
        else:
            _KERNEL.append(fixed_kernel.forward_rows)
    return _KERNEL[0]


class FixedOrderMLP:
    """An MLP of Linear, LayerNorm and ReLU layers ending in tanh, whose float32 output is
    the same bits on every x86-64 CPU.

    Everything is float64, and every step is an IEEE-754 basic operation that numpy applies
    element by element (x * y, x + y, x - y, x / y, sqrt): each is correctly rounded, so
    the SIMD width a CPU uses (SSE, AVX2, AVX-512) cannot change a bit. What a BLAS or torch
    leaves to the CPU's kernel is fixed here: each dot product sum_i h_i W_ij, and
    LayerNorm's mean and variance, are summed by :func:`sum_rows`'s tree, and tanh is
    :func:`fixed_tanh`. The result is rounded to float32 once, at the end: the float64
    network's output to within one float32 ulp. Batch rows are computed independently, so
    a batched call returns the bits of single calls.

    The same operations run compiled by Numba where it is installed
    (:mod:`esdrl.rl.fixed_kernel`: the same bits at about a fifth of the cost); otherwise,
    or with ``compiled=False``, in numpy (:meth:`_pre_tanh`), which is also the tests'
    oracle for the compiled code.

    Args:
        layers: ``("linear", W, b)`` with W of shape (n_in, n_out) (torch's weight,
            transposed), ``("layernorm", gain, bias)``, ``("relu", _, _)``; the last
            is linear.
        ln_eps: LayerNorm's epsilon (torch's default 1e-5).
        compiled: run the Numba kernel where Numba imports (False: numpy always).
    """

    #: Batch rows computed together: bounds the (n_in, rows, n_out) array of products.
    CHUNK = 16

    def __init__(self, layers: Sequence[Layer], *, ln_eps: float = 1e-5,
                 compiled: bool = True) -> None:
        kinds = [k for k, _, _ in layers]
        if not kinds or kinds[-1] != "linear" or set(kinds) - {"linear", "layernorm", "relu"}:
            raise ValueError(f"layers must be linear/layernorm/relu and end in linear, got "
                             f"{kinds}")
        self.layers: list[tuple[str, NDArray[np.float64], NDArray[np.float64]]] = [
            (k, np.ascontiguousarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64))
            for k, w, b in layers
        ]
        self.ln_eps = float(ln_eps)
        self.compiled = compiled
        self.in_dim = int(self.layers[0][1].shape[0])
        self.out_dim = int(self.layers[-1][1].shape[1])
        self._pack()

    def _pack(self) -> None:
        """The layers as :func:`esdrl.rl.fixed_kernel.forward_rows` reads them: one float64
        array of every weight and bias, with each layer's kind, sizes and offset."""
        code = {"linear": 0, "layernorm": 1, "relu": 2}  # fixed_kernel.LINEAR, ...
        kinds: list[int] = []
        dims: list[tuple[int, int]] = []
        offs: list[int] = []
        parts: list[NDArray[np.float64]] = []
        n, at = self.in_dim, 0
        for kind, w, b in self.layers:
            kinds.append(code[kind])
            offs.append(at)
            n_out = int(w.shape[1]) if kind == "linear" else n
            if kind == "linear" and w.shape[0] != n:
                raise ValueError(f"a linear layer takes {w.shape[0]} inputs after a layer "
                                 f"of {n}")
            dims.append((n, n_out))
            if kind != "relu":  # W (n_in, n_out) row major or gamma, then b or beta
                parts += [w.ravel(), b.ravel()]
                at += w.size + b.size
            n = n_out
        self._kinds = np.array(kinds, dtype=np.int64)
        self._dims = np.array(dims, dtype=np.int64).reshape(-1, 2)
        self._offs = np.array(offs, dtype=np.int64)
        self._params = np.ascontiguousarray(np.concatenate(parts), dtype=np.float64)
        self._width = int(max(self._dims.max(), self.in_dim))

    @classmethod
    def from_actor(cls, actor: Actor) -> FixedOrderMLP:
        """The layers of esdrl's :class:`~esdrl.rl.networks.Actor`."""
        from torch import nn

        layers: list[Layer] = []
        eps = 1e-5
        for m in actor.net:
            if isinstance(m, nn.Linear):
                layers.append(("linear", m.weight.detach().numpy().T, m.bias.detach().numpy()))
            elif isinstance(m, nn.LayerNorm):
                eps = float(m.eps)
                layers.append(("layernorm", m.weight.detach().numpy(), m.bias.detach().numpy()))
            elif isinstance(m, nn.ReLU):
                layers.append(("relu", np.zeros(0), np.zeros(0)))
            else:  # pragma: no cover - Actor only builds the three kinds
                raise TypeError(f"unsupported layer {m!r}")
        return cls(layers, ln_eps=eps)

    @classmethod
    def from_weights(cls, weights: dict[str, NDArray[Any]], hidden: Sequence[int],
                     *, ln_eps: float = 1e-5) -> FixedOrderMLP:
        """The layers of an :class:`~esdrl.rl.networks.Actor` with these hidden widths,
        from its ``state_dict`` as numpy arrays (names as :func:`actor_shapes` lists)."""
        layers: list[Layer] = []
        for i in range(len(hidden)):  # net.{3i}: Linear, net.{3i+1}: LayerNorm, then ReLU
            lin, ln = f"net.{3 * i}", f"net.{3 * i + 1}"
            layers += [("linear", weights[f"{lin}.weight"].T, weights[f"{lin}.bias"]),
                       ("layernorm", weights[f"{ln}.weight"], weights[f"{ln}.bias"]),
                       ("relu", np.zeros(0), np.zeros(0))]
        out = f"net.{3 * len(hidden)}"
        layers.append(("linear", weights[f"{out}.weight"].T, weights[f"{out}.bias"]))
        return cls(layers, ln_eps=ln_eps)

    def _pre_tanh(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """The last linear layer's output for states s of shape (rows, n_in), as
        (n_out, rows): units along axis 0, so every sum runs over axis 0."""
        h = np.ascontiguousarray(s.T)
        for kind, w, b in self.layers:
            if kind == "linear":  # h'_j = sum_i h_i W_ij + b_j
                h = sum_rows(h[:, :, None] * w[:, None, :]).T + b[:, None]
            elif kind == "layernorm":  # (h - mean) / sqrt(var + eps) * gain + bias
                n = h.shape[0]
                d = h - sum_rows(h.copy()) / n
                var = sum_rows(d * d) / n
                h = d / np.sqrt(var + self.ln_eps) * w[:, None] + b[:, None]
            else:
                h = np.maximum(h, 0.0)
        return h

    def __call__(self, s: NDArray[Any]) -> NDArray[np.float32]:
        """tanh(MLP(s)) as float32, for one state (n_in,) or a batch (..., n_in)."""
        x = np.asarray(s, dtype=np.float64)
        if x.shape[-1:] != (self.in_dim,):
            raise ValueError(f"state must have {self.in_dim} entries, got shape {x.shape}")
        rows = x.reshape(-1, self.in_dim)
        kernel = _compiled_forward() if self.compiled else None
        if kernel is not None:
            out64 = kernel(np.ascontiguousarray(rows), self._kinds, self._dims, self._offs,
                           self._params, self.ln_eps, self._width)
            out: NDArray[np.float32] = out64.astype(np.float32)
            return out.reshape(*x.shape[:-1], self.out_dim)
        pre = [self._pre_tanh(rows[i:i + self.CHUNK]).T.ravel().tolist()
               for i in range(0, len(rows), self.CHUNK)]
        out = np.array([fixed_tanh(v) for chunk in pre for v in chunk], dtype=np.float64)
        return out.astype(np.float32).reshape(*x.shape[:-1], self.out_dim)


def actor_shapes(n_in: int, n_out: int, hidden: Sequence[int]) -> dict[str, tuple[int, ...]]:
    """The ``state_dict`` names and shapes of ``Actor(n_in, n_out, hidden)``
    (:func:`esdrl.rl.networks.mlp`: Linear, LayerNorm, ReLU per hidden layer, then Linear),
    without building it (nor importing torch)."""
    shapes: dict[str, tuple[int, ...]] = {}
    for i, width in enumerate(hidden):
        shapes[f"net.{3 * i}.weight"], shapes[f"net.{3 * i}.bias"] = (width, n_in), (width,)
        shapes[f"net.{3 * i + 1}.weight"] = shapes[f"net.{3 * i + 1}.bias"] = (width,)
        n_in = width
    k = 3 * len(hidden)
    shapes[f"net.{k}.weight"], shapes[f"net.{k}.bias"] = (n_out, n_in), (n_out,)
    return shapes


class Policy:
    """The frozen actor mu_theta with its input normalisation; no exploration noise.

    Calls, single or batched, run the actor in :class:`FixedOrderMLP` (``mlp``, from
    weights copied at construction): an action is the same bits on every x86-64 CPU, and a
    batched call returns the rows of single calls. ``actor`` may be the torch module or its
    ``state_dict`` as numpy arrays (what :func:`load_policy` passes, so loading needs no
    torch); :attr:`actor` is the torch module either way, built on first access from a
    ``state_dict``. ``benchmarks/policy_forward.py`` times the two forward passes.
    """

    def __init__(
        self,
        actor: Actor | dict[str, NDArray[Any]],
        o_norm: RunningNormalizer,
        g_norm: RunningNormalizer,
        meta: dict[str, Any],
    ) -> None:
        if isinstance(actor, dict):
            self._actor: Actor | None = None
            self._weights = actor
            self.mlp = FixedOrderMLP.from_weights(actor, meta["hidden"])
        else:
            self._actor = actor  # not modified here, nor used by __call__
            self.mlp = FixedOrderMLP.from_actor(actor)
        identity = isinstance(o_norm, IdentityNormalizer)
        self._mean = np.concatenate([o_norm.mean, g_norm.mean]) * (not identity)
        self._std = np.where(identity, 1.0, np.concatenate([o_norm.std, g_norm.std]))
        self._clip = np.inf if identity else o_norm.clip
        self.o_norm, self.g_norm = o_norm, g_norm
        self.meta = meta
        self.env_id: str = meta["env_id"]
        self.obs_dim: int = int(meta["obs_dim"])
        self.goal_dim: int = int(meta["goal_dim"])
        self.act_dim: int = int(meta["act_dim"])

    @property
    def actor(self) -> Actor:
        """The actor as a torch module (frozen); built, and torch imported, on first use
        when the policy was loaded from a file."""
        if self._actor is None:
            import torch

            from esdrl.rl.networks import Actor

            actor = Actor(self.obs_dim + self.goal_dim, self.act_dim,
                          tuple(self.meta["hidden"]))
            actor.load_state_dict({k: torch.from_numpy(np.array(v))
                                   for k, v in self._weights.items()}, strict=True)
            self._actor = actor.requires_grad_(False)
        return self._actor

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

    def __call__(self, obs: dict[str, NDArray[Any]]) -> NDArray[np.float32]:
        """a_t^RL = mu_theta(s_t), in [-1, 1]^act_dim (batched if obs is)."""
        return self.mlp(self.state(obs))


def policy_file_contents(
    actor: Actor,
    o_norm: RunningNormalizer,
    g_norm: RunningNormalizer,
    meta: dict[str, Any],
) -> dict[str, bytes | str]:
    """``policy.safetensors`` and ``policy.json`` (with the weights' sha256), by name."""
    from safetensors.torch import save

    weights = save({k: v.detach().contiguous().cpu() for k, v in actor.state_dict().items()})
    full = {
        "format": POLICY_FORMAT,
        **meta,
        "normalize": not isinstance(o_norm, IdentityNormalizer),
        "o_norm": {k: v.tolist() for k, v in o_norm.state().items()},
        "g_norm": {k: v.tolist() for k, v in g_norm.state().items()},
        "clip_obs": o_norm.clip,
        "versions": package_versions(),
        "weights_sha256": hashlib.sha256(weights).hexdigest(),
    }
    return {WEIGHTS: weights, META: json.dumps(full, indent=1)}


def save_policy(
    run_dir: Path,
    actor: Actor,
    o_norm: RunningNormalizer,
    g_norm: RunningNormalizer,
    meta: dict[str, Any],
) -> None:
    """Write ``policy.safetensors`` and ``policy.json`` (with the weights' sha256), both
    checked before either takes its name (:func:`esdrl.storage.atomic.write_files`)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    files = policy_file_contents(actor, o_norm, g_norm, meta)
    atomic.write_files({run_dir / name: blob for name, blob in files.items()})


def _require(meta: dict[str, Any], key: str, path: Path) -> Any:
    if key not in meta:
        raise CheckpointError(f"{path}: missing key {key!r}")
    return meta[key]


def _size(meta: dict[str, Any], key: str, path: Path) -> int:
    """A size the policy file states: an integer in [1, MAX_DIM], checked before use."""
    v = _require(meta, key, path)
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_DIM:
        raise CheckpointError(f"{path}: {key} must be an integer in [1, {MAX_DIM}], got {v!r}")
    return v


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
    obs_dim, goal_dim, act_dim = (_size(meta, k, meta_path) for k in ("obs_dim", "goal_dim",
                                                                     "act_dim"))
    raw_hidden = _require(meta, "hidden", meta_path)
    if not isinstance(raw_hidden, list) or not 1 <= len(raw_hidden) <= MAX_LAYERS:
        raise CheckpointError(f"{meta_path}: hidden must be a list of 1 to {MAX_LAYERS} layer "
                              f"widths, got {raw_hidden!r}")
    hidden = tuple(_size({"hidden": h}, "hidden", meta_path) for h in raw_hidden)
    task = meta.get("task")
    if task is not None:
        from esdrl.envs import TASKS

        if task not in TASKS:
            raise CheckpointError(f"{meta_path}: task must be one of {sorted(TASKS)}, got "
                                  f"{task!r}")
    clip = meta.get("clip_obs", 5.0)
    if isinstance(clip, bool) or not isinstance(clip, int | float) or not (
            math.isfinite(clip) and clip > 0):
        raise CheckpointError(f"{meta_path}: clip_obs must be a finite number > 0, got "
                              f"{clip!r}")
    clip = float(clip)
    if not isinstance(meta.get("normalize", False), bool):
        raise CheckpointError(f"{meta_path}: normalize must be true or false, got "
                              f"{meta['normalize']!r}")
    # Checksums are not optional: a policy without one is not evaluated unchecked.
    if "weights_sha256" not in meta:
        raise CheckpointError(f"{meta_path}: no weights_sha256 (written by an esdrl from "
                              f"before checksums); run `esdrl migrate {path}` once")
    verify_sha256(path / WEIGHTS, meta["weights_sha256"])
    tensors = load_arrays(path / WEIGHTS)
    expected = actor_shapes(obs_dim + goal_dim, act_dim, hidden)
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != got:
        diff = sorted(set(expected.items()) ^ set(got.items()))[:4]
        raise CheckpointError(
            f"{path / WEIGHTS}: weights do not match an actor for obs {obs_dim} + goal "
            f"{goal_dim} -> action {act_dim}, hidden {hidden}; differing entries: {diff}"
        )
    bad = [k for k, v in tensors.items() if v.dtype.kind != "f"]
    if bad:
        raise CheckpointError(f"{path / WEIGHTS}: weights {bad[:4]} are not real floats "
                              f"({tensors[bad[0]].dtype})")
    bad = [k for k, v in tensors.items() if not np.isfinite(v).all()]
    if bad:
        raise CheckpointError(f"{path / WEIGHTS}: weights {bad[:4]} are not finite")
    # The actor's parameters are float32, as a torch module's load_state_dict makes them.
    weights = {k: v.astype(np.float32) for k, v in tensors.items()}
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
    return Policy(weights, o_norm, g_norm, meta)
