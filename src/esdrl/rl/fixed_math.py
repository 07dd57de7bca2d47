"""The fixed-order arithmetic of :class:`esdrl.rl.policy.FixedOrderMLP`: a tanh and a
summation tree whose bits depend on their inputs alone, not on the CPU.

Shared by the numpy forward (:mod:`esdrl.rl.policy`) and the compiled one
(:mod:`esdrl.rl.fixed_kernel`), which repeats these operations in the same order.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["EXPM1_TAYLOR", "INV_LN2", "LN2_HI", "LN2_LO", "fixed_tanh", "sum_rows"]

# expm1 by range reduction y = k ln2 + r, |r| <= ln2/2, with fdlibm's split of ln 2 (k *
# LN2_HI is exact for |k| < 2^20) and the Taylor series of expm1(r) up to r^14/14!, whose
# remainder there is below 1e-19 |r|.
LN2_HI = 6.93147180369123816490e-01
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e00
EXPM1_TAYLOR = tuple(1.0 / math.factorial(k) for k in range(14, 1, -1))  # 1/14!, ..., 1/2!



def fixed_tanh(x: float) -> float:
    """tanh(x) from IEEE-754 basic operations and exact scalings only.

    libm's ``tanh`` is not one function across CPUs (glibc picks an FMA or a non-FMA
    variant at load time) and numpy's is vectorised per ISA; these bits depend on ``x``
    alone. tanh(x) = -m / (2 + m) with m = expm1(-2|x|), signed as x; within 4 float64 ulps
    of libm's (tested).

    >>> fixed_tanh(0.5), fixed_tanh(-30.0)
    (0.46211715726000974, -1.0)
    """
    if x != x:  # NaN passes through, for the controller's finiteness check to catch
        return x
    y = -2.0 * min(abs(x), 20.0)  # tanh(20) rounds to 1 in float64
    k = round(y * INV_LN2)
    r = (y - k * LN2_HI) - k * LN2_LO
    q = 0.0
    for c in EXPM1_TAYLOR:
        q = q * r + c
    m = r + r * r * q  # expm1(r)
    if k:
        m = math.ldexp(m + 1.0, k) - 1.0  # expm1(y) = 2^k (expm1(r) + 1) - 1
    return math.copysign(-m / (2.0 + m), x)


def sum_rows(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sum over axis 0 by a pairwise tree that depends on the row count alone: with n rows
    left, row i += row i + n - n//2 (in place), until one row is left."""
    n = p.shape[0]
    while n > 1:
        k = n // 2
        np.add(p[:k], p[n - k:n], out=p[:k])
        n -= k
    out: NDArray[np.float64] = p[0]
    return out
