"""Running mean / standard deviation normaliser with clipping (not in the paper).

The HER baselines normalise observations and goals by running statistics and clip the
result to +-5; Fetch observations mix metres (~1) with per-step velocities (~1e-3), so an
unnormalised input lets the position features dominate the first layer. Statistics are
accumulated in float64 sums so they are exact and order-independent within rounding.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["RunningNormalizer"]


class RunningNormalizer:
    """x -> clip((x - mean) / max(std, eps), -clip, clip), statistics from all data seen."""

    def __init__(self, size: int, *, clip: float = 5.0, eps: float = 1e-2) -> None:
        self.size, self.clip, self.eps = size, float(clip), float(eps)
        self.sum = np.zeros(size)
        self.sumsq = np.zeros(size)
        self.count = 0.0
        self.mean = np.zeros(size)
        self.std = np.ones(size)

    def update(self, x: NDArray[Any]) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, self.size)
        self.sum += x.sum(axis=0)
        self.sumsq += (x * x).sum(axis=0)
        self.count += x.shape[0]
        self._refresh()

    def _refresh(self) -> None:
        self.mean = self.sum / self.count
        var = np.maximum(self.sumsq / self.count - self.mean**2, 0.0)
        self.std = np.maximum(np.sqrt(var), self.eps)

    def __call__(self, x: NDArray[Any]) -> NDArray[np.float32]:
        z = (np.asarray(x, dtype=np.float64) - self.mean) / self.std
        return np.clip(z, -self.clip, self.clip).astype(np.float32)

    def state(self) -> dict[str, NDArray[np.float64]]:
        return {"sum": self.sum, "sumsq": self.sumsq, "count": np.array([self.count])}

    def load_state(self, state: dict[str, NDArray[Any]]) -> None:
        for key in ("sum", "sumsq"):
            if state[key].shape != (self.size,):
                raise ValueError(
                    f"normaliser {key} has shape {state[key].shape}, expected ({self.size},)"
                )
            bad = np.flatnonzero(~np.isfinite(np.asarray(state[key], dtype=np.float64)))
            if bad.size:
                raise ValueError(f"normaliser {key} is not finite at entries {bad.tolist()}")
        count = np.asarray(state["count"], dtype=np.float64).reshape(-1)
        if count.size != 1 or not (np.isfinite(count[0]) and count[0] >= 0):
            raise ValueError(f"normaliser count must be one finite value >= 0, got {count!r}")
        self.sum = np.asarray(state["sum"], dtype=np.float64).copy()
        self.sumsq = np.asarray(state["sumsq"], dtype=np.float64).copy()
        self.count = float(count[0])
        if self.count > 0:
            self._refresh()


class IdentityNormalizer(RunningNormalizer):
    """No normalisation (the paper's preset): returns x as float32."""

    def update(self, x: NDArray[Any]) -> None:
        pass

    def __call__(self, x: NDArray[Any]) -> NDArray[np.float32]:
        return np.asarray(x, dtype=np.float32)
