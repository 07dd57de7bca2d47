"""The actor's forward pass in numpy (:class:`NumpyActor`), without importing torch.

Training episodes act with it, in the trainer's process and in the collector processes
(:mod:`esdrl.rl.collector`). It is kept apart from :mod:`esdrl.rl.networks` so that a
collector, a fresh interpreter started by multiprocessing's spawn method, imports numpy,
MuJoCo and the environments but not torch, at every start and resume:
``python -X importtime -c "import esdrl.rl.collector"`` took 2.35-2.38 s with torch and
0.28-0.47 s without, on the project machine.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # an esdrl.rl.networks.Actor (not imported: networks imports this module)
    from torch import nn

__all__ = ["NumpyActor"]


class NumpyActor:
    """mu(s) of an :class:`Actor` computed in numpy from a copy of its parameters.

    What the episodes of training act with, in the collectors and in the trainer's own
    process: at one state per lockstep env, torch's per-op dispatch costs more than the
    arithmetic (``benchmarks/actor_cost.py``). The layers of :func:`mlp` in float32:
    Linear, then LayerNorm (biased variance, ``eps`` inside the square root), then ReLU per
    hidden layer, a linear output and tanh. Equal to :meth:`Actor.forward` to float32
    rounding, not bit for bit (``tests/test_ddpg.py``); like torch's, its matmuls go through
    a BLAS whose kernel depends on the CPU. Loaded policies use
    :class:`esdrl.rl.policy.FixedOrderMLP` instead (the same bits on every x86-64 CPU).
    """

    def __init__(self, n_state: int, n_action: int, hidden: Sequence[int] = (256, 256),
                 *, eps: float = 1e-5) -> None:
        self.n_state, self.n_action, self.hidden = n_state, n_action, tuple(hidden)
        self.eps = eps
        # Actor.parameters() order, each (shape as torch stores it, is a Linear weight):
        # per hidden layer Linear weight and bias, LayerNorm weight and bias; then the
        # output layer's weight and bias.
        widths = [n_state, *self.hidden]
        self._spec: list[tuple[tuple[int, ...], bool]] = []
        for n_in, width in itertools.pairwise(widths):
            self._spec += [((width, n_in), True), ((width,), False), ((width,), False),
                           ((width,), False)]
        self._spec += [((n_action, widths[-1]), True), ((n_action,), False)]
        self.size = sum(math.prod(shape) for shape, _ in self._spec)
        self._params: list[NDArray[np.float32]] = []
        self.load(np.zeros(self.size, np.float32))

    @classmethod
    def of(cls, actor: nn.Module) -> NumpyActor:
        """A numpy copy of ``actor`` (later changes to ``actor`` do not reach it)."""
        import torch
        from torch import nn
        from torch.nn.utils import parameters_to_vector

        layers = list(actor.modules())
        linear = [m for m in layers if isinstance(m, nn.Linear)]
        norms = [m for m in layers if isinstance(m, nn.LayerNorm)]
        out = cls(linear[0].in_features, linear[-1].out_features,
                  [m.out_features for m in linear[:-1]],
                  eps=norms[0].eps if norms else 1e-5)
        with torch.no_grad():
            out.load(parameters_to_vector(actor.parameters()).numpy())
        return out

    def load(self, flat: NDArray[np.float32]) -> None:
        """Take the parameters from one flat float32 vector in ``Actor.parameters()``
        order (what ``torch.nn.utils.parameters_to_vector`` returns); they are copied."""
        flat = np.asarray(flat, dtype=np.float32)
        if flat.shape != (self.size,):
            raise ValueError(f"actor parameters have shape {flat.shape}, expected "
                             f"({self.size},) for {self.n_state} -> {list(self.hidden)} -> "
                             f"{self.n_action}")
        params: list[NDArray[np.float32]] = []
        i = 0
        for shape, is_weight in self._spec:
            x = flat[i:i + math.prod(shape)].reshape(shape)
            i += x.size
            # a Linear weight W is stored (out, in); keep W^T contiguous for h @ W^T
            params.append(np.ascontiguousarray(x.T if is_weight else x))
        self._params = params

    def __call__(self, s: NDArray[np.float32]) -> NDArray[np.float32]:
        """a = mu(s) in [-1, 1]^n_action for states s of shape (..., n_state)."""
        h = np.asarray(s, dtype=np.float32)
        p = self._params
        for j in range(len(self.hidden)):
            w, b, gain, shift = p[4 * j:4 * j + 4]
            h = h @ w + b
            h = h - h.mean(axis=-1, keepdims=True)  # LayerNorm, then ReLU
            h = h / np.sqrt((h * h).mean(axis=-1, keepdims=True) + self.eps) * gain + shift
            np.maximum(h, 0.0, out=h)
        out: NDArray[np.float32] = np.tanh(h @ p[-2] + p[-1])
        return out
