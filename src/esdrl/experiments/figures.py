"""Figures of the experiments: the paper's Fig. push and Fig. PickAndPlace, and d2(t) bands.

Drawn with matplotlib's Agg canvas (no pyplot, no global backend switch) from episode
records (:func:`esdrl.experiments.runner.run_job`): paths come from each cell's first seed,
bands from every seed. An episode that ended early (block off the table) keeps its last d2
for the rest of the horizon in the bands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from esdrl.envs import SUCCESS_DISTANCE
from esdrl.experiments.metrics import student_t_975

__all__ = ["COLORS", "plot_d2_bands", "plot_pnp_paths", "plot_push_paths"]

COLORS = {"rl": "#1f77b4", "es": "#7f7f7f", "es-drl": "#d62728", "es-drl-reacquire": "#2ca02c",
          "es-goal": "#9467bd", "es-residual": "#ff7f0e"}
LABELS = {"rl": "RL-only", "es": "ES-only", "es-drl": "ES-DRL",
          "es-drl-reacquire": "ES-DRL + re-acquire", "es-goal": "ES-goal",
          "es-residual": "ES-residual"}


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


def _padded(series: Sequence[Sequence[float]]) -> np.ndarray[Any, np.dtype[np.float64]]:
    n = max(len(s) for s in series)
    out = np.empty((len(series), n))
    for i, s in enumerate(series):
        out[i, : len(s)] = s
        out[i, len(s):] = s[-1]
    return out


def plot_d2_bands(
    records: Sequence[dict[str, Any]], controllers: Sequence[str], title: str, path: Path
) -> Path:
    """Mean d2(t) across seeds with its 95% t-band, one line per controller."""
    fig = Figure(figsize=(7.0, 3.6))
    ax = fig.add_subplot()
    for c in controllers:
        rs = [r for r in records if r["controller"] == c]
        if not rs:
            continue
        d2 = _padded([r["d2_series"] for r in rs])
        t = np.arange(d2.shape[1]) * rs[0]["series_stride"]
        mean = d2.mean(axis=0)
        ax.plot(t, mean, color=COLORS[c], label=f"{LABELS[c]} (n={len(rs)})", lw=1.5)
        if len(rs) > 1:
            half = student_t_975(len(rs) - 1) * d2.std(axis=0, ddof=1) / math.sqrt(len(rs))
            ax.fill_between(t, mean - half, mean + half, color=COLORS[c], alpha=0.2, lw=0)
    ax.axhline(SUCCESS_DISTANCE, color="k", ls=":", lw=1, label="goal tolerance 0.05 m")
    ax.set_xlabel("env step t (0.04 s)")
    ax.set_ylabel("d2 = |block - goal| (m)")
    ax.set_title(title, fontsize=10)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def _patch_map(ax: Any, scenario: str) -> None:
    from esdrl.envs.scenarios import PATCH_RGBA, TABLE_X, TABLE_Y, scenario_config

    cfg: Any = scenario_config(scenario)
    ax.add_patch(Rectangle((TABLE_X[0], TABLE_Y[0]), TABLE_X[1] - TABLE_X[0],
                           TABLE_Y[1] - TABLE_Y[0], fc="#eeeeee", ec="k", lw=1))
    for i, (lo, hi, mu) in enumerate(zip(cfg.edges, cfg.edges[1:], cfg.mu, strict=False)):
        rgba = PATCH_RGBA[i % len(PATCH_RGBA)]
        ax.add_patch(Rectangle((lo, TABLE_Y[0]), hi - lo, TABLE_Y[1] - TABLE_Y[0],
                               fc=rgba[:3], alpha=0.35, lw=0))
        ax.text((lo + hi) / 2, TABLE_Y[0] + 0.02, f"mu={mu:g}", ha="center", fontsize=6)
    ax.set_xlim(TABLE_X[0] - 0.05, TABLE_X[1] + 0.05)
    ax.set_ylim(TABLE_Y[0] - 0.05, TABLE_Y[1] + 0.05)
    ax.set_aspect("equal")


def _switch_index(beta: Sequence[int]) -> int | None:
    for i, b in enumerate(beta):
        if b == 0 and (i == 0 or beta[i - 1] == 1):
            return i if i > 0 else None
    return None


def plot_push_paths(
    rows: Sequence[tuple[str, str, Sequence[dict[str, Any]]]],
    controllers: Sequence[str], path: Path,
) -> Path:
    """Fig. push: xy paths of block and goal over the patch map; a panel per controller.

    ``rows`` holds (row title, scenario name, records with paths) per row (fixed, moving).
    """
    fig = Figure(figsize=(3.0 * len(controllers), 3.2 * len(rows)))
    for i, (title, scenario, recs) in enumerate(rows):
        for j, c in enumerate(controllers):
            ax = fig.add_subplot(len(rows), len(controllers), i * len(controllers) + j + 1)
            _patch_map(ax, scenario)
            r = next((r for r in recs if r["controller"] == c and "paths" in r), None)
            ax.set_title(f"{title}: {LABELS[c]}", fontsize=8)
            ax.tick_params(labelsize=6)
            if r is None:
                continue
            p = r["paths"]
            block, goal = np.asarray(p["block"]), np.asarray(p["goal"])
            if p.get("gripper") is not None:
                g = np.asarray(p["gripper"])
                ax.plot(g[:, 0], g[:, 1], color="0.5", lw=0.5, label="gripper")
            if np.ptp(goal[:, :2], axis=0).max() < 1e-6:
                ax.add_patch(Circle(tuple(goal[0, :2]), SUCCESS_DISTANCE, fill=False, ls=":"))
                ax.plot(*goal[0, :2], "k*", ms=8, label="goal")
            else:
                ax.plot(goal[:, 0], goal[:, 1], "k--", lw=1, label="goal")
            ax.plot(block[:, 0], block[:, 1], color=COLORS[c], lw=1.5, label="block")
            ax.plot(*block[0, :2], "o", color=COLORS[c], ms=4)
            k = _switch_index(p.get("beta", []))
            if k is not None and k < len(block):
                ax.plot(*block[k, :2], "x", color="k", ms=6, label="RL -> ES")
            if i == 0 and j == 0:
                ax.legend(fontsize=5, loc="upper left")
            ax.text(0.98, 0.02, f"final d2 {r['final_d2']:.3f} m", transform=ax.transAxes,
                    ha="right", fontsize=6)
    fig.tight_layout()
    return _save(fig, path)


def plot_pnp_paths(
    recs: Sequence[dict[str, Any]], controllers: Sequence[str], path: Path
) -> Path:
    """Fig. PickAndPlace: 3D paths and x, y, z(t) of goal and block, a row per controller."""
    fig = Figure(figsize=(12.0, 2.8 * len(controllers)))
    n = len(controllers)
    for i, c in enumerate(controllers):
        r = next((r for r in recs if r["controller"] == c and "paths" in r), None)
        ax3 = fig.add_subplot(n, 4, 4 * i + 1, projection="3d")
        ax3.set_title(LABELS[c], fontsize=8)
        if r is None:
            continue
        p = r["paths"]
        block, goal = np.asarray(p["block"]), np.asarray(p["goal"])
        ax3.plot(goal[:, 0], goal[:, 1], goal[:, 2], "k--", lw=1)
        ax3.plot(block[:, 0], block[:, 1], block[:, 2], color=COLORS[c], lw=1.2)
        ax3.tick_params(labelsize=5)
        t = np.arange(len(block)) * r["series_stride"]
        for a, name in enumerate("xyz"):
            ax = fig.add_subplot(n, 4, 4 * i + 2 + a)
            ax.plot(t, goal[:, a], "k--", lw=1, label="goal")
            ax.plot(t, block[:, a], color=COLORS[c], lw=1.2, label="block")
            k = _switch_index(p.get("beta", []))
            if k is not None:
                ax.axvline(k * r["series_stride"], color="k", lw=0.5, ls=":")
            ax.set_ylabel(f"{name} (m)", fontsize=7)
            ax.tick_params(labelsize=6)
            if i == n - 1:
                ax.set_xlabel("env step t", fontsize=7)
            if i == 0 and a == 0:
                ax.legend(fontsize=6)
    fig.tight_layout()
    return _save(fig, path)
