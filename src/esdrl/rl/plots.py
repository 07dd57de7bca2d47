"""Training-curve figures: one run in the style of the paper's Fig. ``fetch_sr`` (raw
per-epoch success rate dotted grey, its smoothed trend solid black), and several runs side
by side (success and the critic's mean Q against env steps, for ablations).

Drawn with matplotlib's Agg canvas (``matplotlib.figure.Figure``: no pyplot, no global
backend switch, so a user's notebook backend is left alone, and pyplot's import is not
paid at the end of every training run: 2.6 s of a tiny run's 18.8 s in one profile on a
loaded machine).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from esdrl.storage import atomic

__all__ = ["plot_run_comparison", "plot_training_curve", "smooth"]


def _save_png(fig: Any, path: Path) -> None:
    """Write ``fig`` to ``path`` through the one atomic writer (a reader never sees half a
    PNG; it is read back before it replaces anything)."""
    atomic.write_file(path, lambda p: fig.savefig(p, format="png"))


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
    from matplotlib.figure import Figure

    if not metrics:
        return
    epochs = [int(m["epoch"]) for m in metrics]
    sr = [float(m["success_rate"]) for m in metrics]
    fig = Figure(figsize=(5, 3.2), dpi=120)
    ax = fig.add_subplot()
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
    _save_png(fig, path)


def plot_run_comparison(
    runs: dict[str, Sequence[dict[str, Any]]], path: Path, *, title: str = "",
    window: int = 5, max_steps: float | None = None,
) -> None:
    """Write ``path`` (PNG): per run, the smoothed training success and the mean Q of the
    critic's minibatch estimates against env steps (``metrics.csv`` rows of each run)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.4), dpi=120)
    a_sr, a_q = fig.subplots(1, 2)
    for name, metrics in runs.items():
        rows = [m for m in metrics if max_steps is None or float(m["env_steps"]) <= max_steps]
        if not rows:
            continue
        steps = [float(m["env_steps"]) / 1000 for m in rows]
        (line,) = a_sr.plot(steps, smooth([float(m["success_rate"]) for m in rows], window),
                            label=name)
        a_q.plot(steps, [float(m["q_mean"]) for m in rows], color=line.get_color(), label=name)
    a_sr.set_xlabel("env steps (thousands)")
    a_sr.set_ylabel(f"training success (moving mean of {window} epochs)")
    a_sr.set_ylim(-0.02, 1.02)
    a_q.set_xlabel("env steps (thousands)")
    a_q.set_ylabel("mean Q of the critic's minibatch")
    for ax in (a_sr, a_q):
        ax.grid(alpha=0.3)
    a_sr.legend(fontsize=7, loc="upper left")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    _save_png(fig, path)
