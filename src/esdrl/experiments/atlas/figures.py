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
from esdrl.experiments.compare import Comparison
from esdrl.experiments.families import Family
from esdrl.experiments.metrics import Summary
from esdrl.experiments.palette import color, label, png_bytes, save_figure
from esdrl.rl.ladder import Rung

__all__ = ["family_figure", "family_png", "heatmap_figure", "heatmap_png", "plot_family",
           "plot_heatmap"]

_DPI = 100  # many panels: a little smaller than the report's figures


def plot_family(
    cells: Mapping[tuple[str, str, str, str], Summary], fam: Family, rungs: Sequence[Rung],
    controllers: Sequence[str], path: Path,
) -> Path:
    """Success rate (Wilson 95%) and the family's d2 metric (95% t) against severity: one
    column per rung, one line per controller (ES-only, without a policy, in every column).
    Written to ``path`` (:func:`family_figure`, saved)."""
    return save_figure(family_figure(cells, fam, rungs, controllers), path, dpi=_DPI)


def family_png(
    cells: Mapping[tuple[str, str, str, str], Summary], fam: Family, rungs: Sequence[Rung],
    controllers: Sequence[str],
) -> bytes:
    """The bytes :func:`plot_family` writes (for a worker process: the parent writes them)."""
    return png_bytes(family_figure(cells, fam, rungs, controllers), dpi=_DPI)


def family_figure(
    cells: Mapping[tuple[str, str, str, str], Summary], fam: Family, rungs: Sequence[Rung],
    controllers: Sequence[str],
) -> Figure:
    """:func:`plot_family`'s figure, drawn (laid out) but not saved."""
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
    return fig


#: Text sizes of the heatmap (points at the saved size): legible when the figure is shown
#: at 100%; rows are spaced for them.
_HEAT_PT, _ROW_IN, _COL_IN = 9, 0.2, 0.32


def _mark_color(rgba: Sequence[float]) -> str:
    """Black on light cells, white on dark ones (relative luminance, ITU-R BT.709)."""
    r, g, b = rgba[:3]
    return "k" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45 else "w"


def plot_heatmap(
    comparisons: Sequence[Comparison], families: Sequence[Family], rungs: Sequence[Rung],
    variants: Sequence[str], path: Path, *, n_tests: int | None = None,
) -> Path:
    """:func:`heatmap_figure` written to ``path``."""
    return save_figure(heatmap_figure(comparisons, families, rungs, variants,
                                      n_tests=n_tests), path, dpi=_DPI)


def heatmap_png(
    comparisons: Sequence[Comparison], families: Sequence[Family], rungs: Sequence[Rung],
    variants: Sequence[str], *, n_tests: int | None = None,
) -> bytes:
    """The bytes :func:`plot_heatmap` writes (for a worker process: the parent writes them)."""
    return png_bytes(heatmap_figure(comparisons, families, rungs, variants, n_tests=n_tests),
                     dpi=_DPI)


def heatmap_figure(
    comparisons: Sequence[Comparison], families: Sequence[Family], rungs: Sequence[Rung],
    variants: Sequence[str], *, n_tests: int | None = None,
) -> Figure:
    """Paired difference (variant - RL) of each cell's metric for one task's families:
    rows family x severity, columns the task's rungs (weakest left), one panel per ES-DRL
    variant, one colour bar for all. Blue: the variant's d2 is lower (better). ``*``:
    significant on either endpoint (the metric's paired t-test, success's McNemar test)
    after Holm's correction over ``n_tests`` tests (both endpoints of every cell of every
    heatmap of the atlas), drawn black on light cells and white on dark ones. Labels are
    :data:`_HEAT_PT` points at the saved size."""
    row_keys = [(f.name, s.label) for f in families for s in f.severities]
    cols = [r.name for r in rungs]
    names = {f.name for f in families}
    mine = [c for c in comparisons if c.where["family"] in names]
    by = {(c.a, c.where["family"], c.where["severity"], c.where["policy"]): c for c in mine}
    finite = [abs(c.mean) for c in mine if math.isfinite(c.mean)]
    vmax = max(finite) if finite and max(finite) > 0 else 1.0
    label_in = 0.075 * max((len(f"{f} {s}") for f, s in row_keys), default=10)
    width = label_in + (_COL_IN * len(cols) + 0.5) * len(variants) + 1.3
    height = 2.2 + _ROW_IN * len(row_keys)
    fig = Figure(figsize=(width, height), layout="constrained")
    axes = fig.subplots(1, len(variants), squeeze=False, sharey=True)[0]
    im = None
    for ax, v in zip(axes, variants, strict=True):
        grid = np.full((len(row_keys), len(cols)), np.nan)
        marks = []
        for i, (fam, sev) in enumerate(row_keys):
            for j, rung in enumerate(cols):
                c = by.get((v, fam, sev, rung))
                if c is None:
                    continue
                grid[i, j] = c.mean
                if c.significant:
                    marks.append((i, j, c.mean))
        im = ax.imshow(grid, cmap="RdBu_r", vmin=-vmax, vmax=vmax, aspect="auto",
                       interpolation="nearest")
        for i, j, m in marks:
            ax.text(j, i, "*", ha="center", va="center", fontsize=_HEAT_PT + 3,
                    fontweight="bold", color=_mark_color(im.cmap(im.norm(m))))
        ax.set_xticks(range(len(cols)), cols, rotation=90, fontsize=_HEAT_PT)
        ax.set_yticks(range(len(row_keys)), [f"{f} {s}" for f, s in row_keys],
                      fontsize=_HEAT_PT)
        ax.tick_params(axis="y", labelleft=ax is axes[0])
        ax.set_title(f"{label(v)}\n- RL-only", fontsize=_HEAT_PT)
    if im is not None:
        fig.colorbar(im, ax=list(axes), fraction=0.05, pad=0.02, aspect=40).set_label(
            "paired difference of the family's d2 metric (m); blue: better than RL-only",
            fontsize=_HEAT_PT)
        im.colorbar.ax.tick_params(labelsize=_HEAT_PT)  # type: ignore[union-attr]
    n = f" {n_tests}" if n_tests is not None else ""
    fig.suptitle(f"{families[0].task if families else ''}: * significant on d2 (paired t) "
                 f"or success (McNemar), Holm-corrected over all{n} tests of the atlas (5%)",
                 fontsize=_HEAT_PT)
    return fig
