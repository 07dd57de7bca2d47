""":class:`~esdrl.rl.policy.FixedOrderMLP`'s forward pass compiled by Numba: the same
bits, at about a fifth of the numpy version's cost.

Written by hand because no library computes this: a BLAS or torch leaves each dot
product's summation order to the CPU's kernel, and the point of the fixed-order forward is
that the order is fixed. The numpy version (:meth:`FixedOrderMLP._pre_tanh`) spends most
of its time on array calls: for the 256-wide layers, one product array of 65,536 entries
and eight in-place halvings per layer, and a numpy call per tree level of LayerNorm's two
sums. Measured side by side in ``benchmarks/policy_forward.py``.

The same operations in the same order, so the same bits:

- linear, h'_j = sum_i h_i W_ij + b_j: the products p_ij = h_i W_ij, then the tree of
  :func:`esdrl.rl.fixed_math.sum_rows` over i (with n rows left, row i += row i + n - n//2,
  until one row is left), then + b_j;
- LayerNorm, y_i = (h_i - mu) / sqrt(var + eps) * gamma_i + beta_i, with
  mu = tree(h) / n and var = tree((h - mu)^2) / n;
- ReLU, max(h, 0): NaN passes, -0 becomes +0 (what ``np.maximum(h, 0.0)`` returns);
- tanh by :func:`esdrl.rl.fixed_math.fixed_tanh`'s range reduction and series.

Every step is an IEEE-754 basic operation (x * y, x + y, x - y, x / y, sqrt), correctly
rounded whatever the vector width LLVM picks for the CPU; Numba compiles without
fast-math, so LLVM neither contracts a product and a sum into an FMA nor reorders a sum.
``tests/test_policy.py`` checks the bits against the numpy version and under emulated
CPUs (``NUMBA_CPU_NAME``).

Numba is an optional dependency (``pip install esdrl[fast]``; ``make`` installs it): this
module imports it, and :class:`~esdrl.rl.policy.FixedOrderMLP` imports this module on its
first call, running the numpy version (the same bits) where the import fails. The compiled
code is cached beside this file (or in Numba's cache folder), so a worker process loads
it rather than compiling it.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np

from esdrl.rl.fixed_math import EXPM1_TAYLOR, INV_LN2, LN2_HI, LN2_LO

__all__ = ["BLOCK", "LAYERNORM", "LINEAR", "RELU", "forward_rows"]

#: Layer codes of the packed network (the ``kinds`` array of :func:`forward_rows`).
LINEAR, LAYERNORM, RELU = 0, 1, 2
#: Output columns a linear layer computes together: their (n_in, BLOCK) products stay in
#: the first-level cache (256 x 32 float64: 64 KiB).
BLOCK = 32
_TAYLOR = np.array(EXPM1_TAYLOR, dtype=np.float64)
_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@_jit  # type: ignore[untyped-decorator]
def _tanh(x: float) -> float:  # esdrl.rl.fixed_math.fixed_tanh, operation for operation
    if x != x:
        return x
    y = -2.0 * min(abs(x), 20.0)
    k = np.rint(y * INV_LN2)  # Python's round(): to nearest, ties to even
    r = (y - k * LN2_HI) - k * LN2_LO
    q = 0.0
    for c in _TAYLOR:
        q = q * r + c
    m = r + r * r * q
    if k != 0.0:
        m = math.ldexp(m + 1.0, int(k)) - 1.0
    return math.copysign(-m / (2.0 + m), x)


@_jit  # type: ignore[untyped-decorator]
def _tree_sum(v: Any, n: int) -> float:  # fixed_math.sum_rows on a vector, in place
    while n > 1:
        k = n // 2
        off = n - k
        for i in range(k):
            v[i] = v[i] + v[off + i]
        n -= k
    total: float = v[0]
    return total

@_jit  # type: ignore[untyped-decorator]
def forward_rows(x: Any, kinds: Any, dims: Any, offs: Any, params: Any, ln_eps: float,
                 width: int) -> Any:
    """tanh(MLP(x)) in float64 for rows x of shape (rows, n_in); layer l has kind
    ``kinds[l]`` (:data:`LINEAR`, :data:`LAYERNORM`, :data:`RELU`), sizes
    ``dims[l] = (n_in, n_out)`` and its weights then bias (W row major, shape
    (n_in, n_out); LayerNorm: gamma then beta) at ``params[offs[l]:]``; ``width`` is the
    widest layer."""
    rows, n_out_last = x.shape[0], dims[len(kinds) - 1, 1]
    out = np.empty((rows, n_out_last), dtype=np.float64)
    h = np.empty(width, dtype=np.float64)
    g = np.empty(width, dtype=np.float64)
    t = np.empty(width, dtype=np.float64)
    p = np.empty((width, BLOCK), dtype=np.float64)
    for r in range(rows):
        n = x.shape[1]
        for i in range(n):
            h[i] = x[r, i]
        for layer in range(len(kinds)):
            kind, o = kinds[layer], offs[layer]
            if kind == 0:  # linear: p_ij = h_i W_ij, tree over i, + b_j
                n_in, n_out = dims[layer, 0], dims[layer, 1]
                b = o + n_in * n_out
                k0 = n_in // 2
                off0 = n_in - k0
                for j0 in range(0, n_out, BLOCK):  # columns a block at a time
                    nb = min(BLOCK, n_out - j0)
                    # The tree's first level fused with the products: row i of
                    # p_ij + row i + off of it; with n odd, the middle row alone.
                    for i in range(k0):
                        a, c, dst = h[i], h[off0 + i], p[i]
                        wa = params[o + i * n_out + j0:]
                        wc = params[o + (off0 + i) * n_out + j0:]
                        for jj in range(nb):
                            dst[jj] = a * wa[jj] + c * wc[jj]
                    if off0 > k0:
                        a, ra = h[k0], o + k0 * n_out + j0
                        for jj in range(nb):
                            p[k0, jj] = a * params[ra + jj]
                    m = off0
                    while m > 1:
                        k = m // 2
                        off = m - k
                        for i in range(k):
                            dst, src = p[i], p[off + i]
                            for jj in range(nb):
                                dst[jj] = dst[jj] + src[jj]
                        m -= k
                    for jj in range(nb):
                        g[j0 + jj] = p[0, jj] + params[b + j0 + jj]
                for j in range(n_out):
                    h[j] = g[j]
                n = n_out
            elif kind == 1:  # LayerNorm: (h - mu) / sqrt(var + eps) * gamma + beta
                for i in range(n):
                    t[i] = h[i]
                mu = _tree_sum(t, n) / n
                for i in range(n):
                    g[i] = h[i] - mu
                    t[i] = g[i] * g[i]
                s = math.sqrt(_tree_sum(t, n) / n + ln_eps)
                for i in range(n):
                    h[i] = g[i] / s * params[o + i] + params[o + n + i]
            else:  # ReLU, as np.maximum(h, 0.0)
                for i in range(n):
                    v = h[i]
                    if not (v > 0.0 or v != v):
                        h[i] = 0.0
        for j in range(n):
            out[r, j] = _tanh(h[j])
    return out
