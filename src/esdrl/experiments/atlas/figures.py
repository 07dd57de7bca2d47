"""Figures of the atlas: each family against severity, and the heatmap of ES-DRL minus RL.

Drawn with matplotlib's Agg canvas (no pyplot). Severities sit at equal spacing on the x
axis, labelled with their values (they are not on one numeric scale across families).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from esdrl.experiments.atlas.compare import Comparison
from esdrl.experiments.atlas.families import Family
from esdrl.experiments.atlas.ladder import Rung
from esdrl.experiments.figures import COLORS
from esdrl.experiments.labels import label
from esdrl.experiments.metrics import mean_ci, wilson_interval

__all__ = ["color", "plot_family", "plot_heatmap"]

_EXTRA = ("#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf", "#ff7f0e")


def color(controller: str, controllers: Sequence[str]) -> str:
    """The report's colour of a controller; registered newcomers get the next free one."""
    if controller in COLORS:
        return COLORS[controller]
    new = [c for c in controllers if c not in COLORS]
    return _EXTRA[new.index(controller) % len(_EXTRA)] if controller in new else "k"


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=100)
    return path


def plot_family(
    records: Sequence[Mapping[str, Any]], fam: Family, rungs: Sequence[Rung],
    controllers: Sequence[str], path: Path,
) -> Path:
    """Success rate (Wilson 95%) and the family's d2 metric (95% t) against severity: one
    column per rung, one line per controller (ES-only, without a policy, in every column)."""
    n = max(1, len(rungs))
    fig = Figure(figsize=(3.2 * n, 5.2))
    x = np.arange(len(fam.severities))
    fr = [r for r in records if r["family"] == fam.name]
    for j, rung in enumerate(rungs):
        ax_s = fig.add_subplot(2, n, j + 1)
        ax_d = fig.add_subplot(2, n, n + j + 1)
        for c in controllers:
            pol = "none" if c == "es" else rung.name
            succ, lo, hi, mean, half = [], [], [], [], []
            for sev in fam.severities:
                rs = [r for r in fr if r["severity"] == sev.label and r["controller"] == c
                      and r["policy"] == pol]
                k = sum(1 for r in rs if r["success"])
                w = wilson_interval(k, len(rs))
                succ.append(k / len(rs) if rs else math.nan)
                lo.append(w[0])
                hi.append(w[1])
                m, h, _ = mean_ci(math.nan if r.get(fam.metric) is None else
                                  float(r[fam.metric]) for r in rs)
                mean.append(m)
                half.append(h if math.isfinite(h) else 0.0)
            col, ls = color(c, controllers), "--" if c == "es" else "-"
            s = np.asarray(succ)
            ax_s.errorbar(x, s, yerr=[s - np.asarray(lo), np.asarray(hi) - s], color=col,
                          ls=ls, marker="o", ms=3, lw=1.2, capsize=2, label=label(c))
            ax_d.errorbar(x, mean, yerr=half, color=col, ls=ls, marker="o", ms=3, lw=1.2,
                          capsize=2)
        succ_txt = "" if rung.success is None else f" ({rung.success:.0%} in distribution)"
        ax_s.set_title(f"{rung.name}{succ_txt}", fontsize=8)
        ax_s.set_ylim(-0.05, 1.05)
        for ax in (ax_s, ax_d):
            ax.set_xticks(x, [s.label for s in fam.severities], fontsize=7)
            ax.tick_params(labelsize=7)
        ax_d.set_xlabel(fam.axis, fontsize=7)
        ax_d.set_ylim(bottom=0)
        if j == 0:
            ax_s.set_ylabel("success rate", fontsize=8)
            ax_d.set_ylabel(f"{fam.metric} (m)", fontsize=8)
            ax_s.legend(fontsize=6, loc="best")
    fig.suptitle(f"{fam.name}: {fam.description}", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_heatmap(
    comparisons: Sequence[Comparison], families: Sequence[Family], rungs: Sequence[Rung],
    variants: Sequence[str], path: Path, *, n_tests: int | None = None,
) -> Path:
    """Paired difference (variant - RL) of each cell's metric for one task's families:
    rows family x severity, columns the task's rungs (weakest left), one panel per ES-DRL
    variant. Blue: the variant's d2 is lower (better). ``*``: significant after Holm's
    correction over ``n_tests`` cells (every cell of every heatmap of the atlas)."""
    row_keys = [(f.name, s.label) for f in families for s in f.severities]
    cols = [r.name for r in rungs]
    names = {f.name for f in families}
    mine = [c for c in comparisons if c.family in names]
    by = {(c.controller, c.family, c.severity, c.policy): c for c in mine}
    finite = [abs(c.mean) for c in mine if math.isfinite(c.mean)]
    vmax = max(finite) if finite and max(finite) > 0 else 1.0
    fig = Figure(figsize=(2.4 + (0.45 * len(cols) + 1.3) * len(variants),
                          1.4 + 0.17 * len(row_keys)))
    for k, v in enumerate(variants):
        ax = fig.add_subplot(1, len(variants), k + 1)
        grid = np.full((len(row_keys), len(cols)), np.nan)
        for i, (fam, sev) in enumerate(row_keys):
            for j, rung in enumerate(cols):
                c = by.get((v, fam, sev, rung))
                if c is None:
                    continue
                grid[i, j] = c.mean
                if c.significant:
                    ax.text(j, i, "*", ha="center", va="center", fontsize=8, color="k")
        im = ax.imshow(grid, cmap="RdBu_r", vmin=-vmax, vmax=vmax, aspect="auto",
                       interpolation="nearest")
        ax.set_xticks(range(len(cols)), cols, rotation=90, fontsize=6)
        ax.set_yticks(range(len(row_keys)),
                      [f"{f} {s}" for f, s in row_keys] if k == 0 else [], fontsize=6)
        ax.set_title(f"{label(v)} - RL-only", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.08, pad=0.02).set_label(
            "paired difference of d2 metric (m)", fontsize=6)
    n = f" {n_tests}" if n_tests is not None else ""
    fig.suptitle(f"{families[0].task if families else ''}: * significant, paired t, "
                 f"Holm-corrected over all{n} cells of the atlas (5%)", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
