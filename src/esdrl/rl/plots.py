"""Training-curve figure in the style of the paper's Fig. ``fetch_sr``.

Raw per-epoch success rate dotted grey, its smoothed trend solid black.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_training_curve", "smooth"]


def smooth(y: Sequence[float], window: int = 5) -> np.ndarray:
    """Trailing moving average (shorter windows at the start), NaN-safe."""
    arr = np.asarray(y, dtype=np.float64)
    out = np.empty_like(arr)
    for i in range(len(arr)):
        seg = arr[max(0, i - window + 1) : i + 1]
        seg = seg[np.isfinite(seg)]
        out[i] = seg.mean() if seg.size else np.nan
    return out


def plot_training_curve(
    metrics: Sequence[dict[str, Any]], path: Path, *, title: str = "", window: int = 5
) -> None:
    """Write ``path`` (PNG): training success (and evaluation success) per epoch."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not metrics:
        return
    epochs = [int(m["epoch"]) for m in metrics]
    sr = [float(m["success_rate"]) for m in metrics]
    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot(epochs, sr, ":", color="0.55", label="success rate (raw)")
    ax.plot(epochs, smooth(sr, window), "-", color="black", label="smoothed")
    ev = [float(m.get("eval_success_rate", np.nan)) for m in metrics]
    if np.isfinite(ev).any():
        ax.plot(epochs, smooth(ev, window), "-", color="tab:blue", alpha=0.6, lw=1,
                label="deterministic eval (smoothed)")
    ax.set_xlabel("epoch (100 episodes)")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
