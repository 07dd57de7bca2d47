"""Figures of the atlas: each family against severity, and the heatmap of ES-DRL minus RL.

Drawn with matplotlib's Agg canvas (no pyplot) in the one palette
(:mod:`esdrl.experiments.palette`), from the findings (each cell's summary over seeds, the
heatmap's comparisons). Severities sit at equal spacing on the x axis, labelled with their
values (they are not on one numeric scale across families).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from esdrl.control import controller_spec
from esdrl.experiments.atlas.claims import policy_of
from esdrl.experiments.atlas.families import Family
from esdrl.experiments.compare import Comparison
from esdrl.experiments.metrics import Summary
from esdrl.experiments.palette import color, label, save_figure
from esdrl.rl.ladder import Rung

__all__ = ["plot_family", "plot_heatmap"]

_DPI = 100  # many panels: a little smaller than the report's figures


def plot_family(
    cells: Mapping[tuple[str, str, str, str], Summary], fam: Family, rungs: Sequence[Rung],
    controllers: Sequence[str], path: Path,
) -> Path:
    """Success rate (Wilson 95%) and the family's d2 metric (95% t) against severity: one
    column per rung, one line per controller (ES-only, without a policy, in every column)."""
    n = max(1, len(rungs))
    fig = Figure(figsize=(3.2 * n, 5.2))
    x = np.arange(len(fam.severities))
    for j, rung in enumerate(rungs):
        ax_s = fig.add_subplot(2, n, j + 1)
        ax_d = fig.add_subplot(2, n, n + j + 1)
        for c in controllers:
            succ, lo, hi, mean, half = [], [], [], [], []
            for sev in fam.severities:
                cell = cells.get((fam.name, sev.label, c, policy_of(c, rung.name)))
                rate, w_lo, w_hi = cell.rates["success"][:3] if cell else (math.nan,) * 3
                m, h = cell.means[fam.metric][:2] if cell else (math.nan, math.nan)
                succ.append(rate)
                lo.append(w_lo)
                hi.append(w_hi)
                mean.append(m)
                half.append(h if math.isfinite(h) else 0.0)
            # dashed: a controller without a policy, the same line in every column
            col = color(c)
            ls = "-" if controller_spec(c).needs_policy else "--"
            s_arr = np.asarray(succ)
            ax_s.errorbar(x, s_arr, yerr=[s_arr - np.asarray(lo), np.asarray(hi) - s_arr],
                          color=col, ls=ls, marker="o", ms=3, lw=1.2, capsize=2,
                          label=label(c))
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
    return save_figure(fig, path, dpi=_DPI)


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
    mine = [c for c in comparisons if c.where["family"] in names]
    by = {(c.a, c.where["family"], c.where["severity"], c.where["policy"]): c for c in mine}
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
    return save_figure(fig, path, dpi=_DPI)
