"""Figures of the reproduction report: the paper's Fig. push and Fig. PickAndPlace, d2(t)
bands and the forest plot.

Drawn with matplotlib's Agg canvas (no pyplot, no global backend switch;
:func:`esdrl.experiments.palette.save_figure`) in the one palette, from episode records
(:func:`esdrl.experiments.jobs.run_job`): paths come from each cell's first seed,
bands from every seed. An episode that ended early (block off the table) keeps its last d2
for the rest of the horizon in the bands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Rectangle

from esdrl.envs import SUCCESS_DISTANCE
from esdrl.experiments.palette import color, label, save_figure
from esdrl.stats import mean_band

__all__ = ["ForestRow", "plot_d2_bands", "plot_forest", "plot_pnp_paths", "plot_push_paths"]


def _padded(
    series: Sequence[Sequence[float]], n: int
) -> np.ndarray[Any, np.dtype[np.float64]]:
    """Every series continued at its last value up to ``n`` points (the horizon), as the
    metrics count an episode that ended early."""
    n = max([n, *(len(s) for s in series)])
    out = np.empty((len(series), n))
    for i, s in enumerate(series):
        out[i, : len(s)] = s
        out[i, len(s):] = s[-1]
    return out


def plot_d2_bands(
    records: Sequence[dict[str, Any]], controllers: Sequence[str], title: str, path: Path
) -> Path:
    """Mean d2(t) across seeds with its 95% t-band, one line per controller.

    Every episode spans the horizon: one that ended early (block off the table) keeps its
    last d2 to the end, as in the metrics ``mean_d2`` and ``tracking_error``.
    """
    fig = Figure(figsize=(7.0, 3.6))
    ax = fig.add_subplot()
    for c in controllers:
        rs = [r for r in records if r["controller"] == c]
        if not rs:
            continue
        stride = int(rs[0]["series_stride"])
        horizon = max(int(r["config"]["env"]["horizon"]) for r in rs)
        d2 = _padded([r["d2_series"] for r in rs], horizon // stride + 1)
        t = np.arange(d2.shape[1]) * stride
        mean, half = mean_band(d2)
        ax.plot(t, mean, color=color(c), label=f"{label(c)} (n={len(rs)})", lw=1.5)
        if len(rs) > 1:
            ax.fill_between(t, mean - half, mean + half, color=color(c), alpha=0.2, lw=0)
    ax.axhline(SUCCESS_DISTANCE, color="k", ls=":", lw=1, label="goal tolerance 0.05 m")
    ax.set_xlabel("env step t (0.04 s); early-ended episodes held at their last d2")
    ax.set_ylabel("d2 = |block - goal| (m)")
    ax.set_title(title, fontsize=10)
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)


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
            ax.set_title(f"{title}: {label(c)}", fontsize=8)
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
            ax.plot(block[:, 0], block[:, 1], color=color(c), lw=1.5, label="block")
            ax.plot(*block[0, :2], "o", color=color(c), ms=4)
            k = _switch_index(p.get("beta", []))
            if k is not None and k < len(block):
                ax.plot(*block[k, :2], "x", color="k", ms=6, label="RL -> ES")
            if i == 0 and j == 0:
                ax.legend(fontsize=5, loc="upper left")
            ax.text(0.98, 0.02, f"final d2 {r['final_d2']:.3f} m", transform=ax.transAxes,
                    ha="right", fontsize=6)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_pnp_paths(
    recs: Sequence[dict[str, Any]], controllers: Sequence[str], path: Path
) -> Path:
    """Fig. PickAndPlace: 3D paths and x, y, z(t) of goal and block, a row per controller."""
    fig = Figure(figsize=(12.0, 2.8 * len(controllers)))
    n = len(controllers)
    for i, c in enumerate(controllers):
        r = next((r for r in recs if r["controller"] == c and "paths" in r), None)
        ax3 = fig.add_subplot(n, 4, 4 * i + 1, projection="3d")
        ax3.set_title(label(c), fontsize=8)
        if r is None:
            continue
        p = r["paths"]
        block, goal = np.asarray(p["block"]), np.asarray(p["goal"])
        ax3.plot(goal[:, 0], goal[:, 1], goal[:, 2], "k--", lw=1)
        ax3.plot(block[:, 0], block[:, 1], block[:, 2], color=color(c), lw=1.2)
        ax3.tick_params(labelsize=5)
        t = np.arange(len(block)) * r["series_stride"]
        for a, name in enumerate("xyz"):
            ax = fig.add_subplot(n, 4, 4 * i + 2 + a)
            ax.plot(t, goal[:, a], "k--", lw=1, label="goal")
            ax.plot(t, block[:, a], color=color(c), lw=1.2, label="block")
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
    return save_figure(fig, path)


@dataclass(frozen=True)
class ForestRow:
    """One paired comparison in the forest plot: a controller minus RL-only in one cell."""

    cell: str
    controller: str
    mean: float
    low: float
    high: float
    significant: bool
    metric: str


def plot_forest(rows: Sequence[ForestRow], path: Path, *, linthresh: float = 0.1) -> Path:
    """Forest plot: per cell, each controller's paired difference to RL-only with its 95%
    interval; filled markers are significant after Holm's correction, hollow ones not.

    The x axis is linear within ``+-linthresh`` metres and logarithmic beyond, so a
    difference of 0.9 m and one of 0.01 m are both readable.
    """
    cells = list(dict.fromkeys(r.cell for r in rows))
    ctrls = list(dict.fromkeys(r.controller for r in rows))
    fig = Figure(figsize=(8.0, 1.3 + 0.14 * len(cells) * max(1, len(ctrls))))
    ax = fig.add_subplot()
    step = 0.8 / max(1, len(ctrls))
    for r in rows:
        i = cells.index(r.cell)
        y = len(cells) - 1 - i + 0.4 - step * (ctrls.index(r.controller) + 0.5)
        c = color(r.controller)
        if math.isfinite(r.low) and math.isfinite(r.high):
            ax.plot([r.low, r.high], [y, y], color=c, lw=1.4)
        ax.plot([r.mean], [y], "o", ms=5, color=c, mfc=c if r.significant else "white")
    for i in range(1, len(cells)):
        ax.axhline(i - 0.5, color="0.85", lw=0.6)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xscale("symlog", linthresh=linthresh, linscale=2.0)
    lim = max([linthresh, *(abs(v) for r in rows for v in (r.low, r.high, r.mean)
                            if math.isfinite(v))])
    ticks = [t for t in (0.03, 0.1, 0.3, 1.0, 3.0) if t <= lim * 1.05 or t <= linthresh]
    ticks = sorted({0.0, *ticks, *(-t for t in ticks)})
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    ax.set_xlim(-lim * 1.1, lim * 1.1)
    ax.set_yticks(range(len(cells)))
    ax.set_yticklabels([f"{c} ({next(r.metric for r in rows if r.cell == c)})"
                        for c in reversed(cells)], fontsize=7)
    ax.set_ylim(-0.5, len(cells) - 0.5)
    ax.tick_params(axis="x", labelsize=7)
    ax.set_xlabel(f"controller minus RL-only, paired over seeds (m; linear within "
                  f"±{linthresh:g}, logarithmic beyond); < 0: closer to the goal than RL",
                  fontsize=8)
    handles = [Line2D([], [], color=color(c), marker="o", label=label(c)) for c in ctrls]
    handles += [Line2D([], [], color="k", marker="o", ls="", mfc="k",
                       label="significant (Holm)"),
                Line2D([], [], color="k", marker="o", ls="", mfc="white",
                       label="not significant")]
    ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Each controller against RL-only, per cell: 95% paired intervals",
                 fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)
