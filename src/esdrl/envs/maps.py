"""Top-down maps of the scenarios (the paper's Fig. push, left), for documentation and checks.

Each map shows the table top with its friction patches (the colours of the rendered
patches), the verified reach box, the gripper's and the block's start (nominal footprint and
the region of block centres the seeded offset can give) and the goal: the fixed point with
its 0.05 m success radius, or the path over the scenario's horizon with g(0) marked. A
second panel plots the goal's x, y, z against the step index t.

Drawn from the validated scenario parameters alone (no simulation is built), with
matplotlib's Agg canvas (no pyplot, no global backend switch). ``esdrl scenarios --out DIR``
writes one map per scenario.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from esdrl.envs.reward import SUCCESS_DISTANCE
from esdrl.envs.scenarios import (
    BLOCK_HALF_SIZE,
    PATCH_RGBA,
    REACH,
    TABLE_TOP_Z,
    TABLE_X,
    TABLE_Y,
    TRAINING_MU,
    FrictionPatchesConfig,
    resolve_scenario,
    scenario_config,
)
from esdrl.storage import atomic

__all__ = ["plot_scenario_map"]

_STOCK_RGBA = (0.93, 0.93, 0.93, 1.0)
_REST_Z = TABLE_TOP_Z + BLOCK_HALF_SIZE


def plot_scenario_map(name: str, path: str | os.PathLike[str], **overrides: Any) -> Path:
    """Writes the scenario's top-down map as a PNG to ``path`` and returns the path.

    ``overrides`` are scenario parameters (as for :func:`esdrl.envs.make_scenario`) and
    optionally ``max_episode_steps`` (the horizon the goal path is drawn over).
    """
    scen = resolve_scenario(name)
    steps = int(overrides.pop("max_episode_steps", scen.max_episode_steps))
    cfg = scenario_config(name, **overrides)
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    ax, ax_t = fig.subplots(1, 2, width_ratios=[1.25, 1.0])

    # Table top and its patches.
    bands: list[tuple[float, float, float, tuple[float, ...]]] = []
    if isinstance(cfg, FrictionPatchesConfig):
        e = cfg.edges
        if e[0] > TABLE_X[0]:
            bands.append((TABLE_X[0], e[0], TRAINING_MU, _STOCK_RGBA))
        bands += [
            (lo, hi, mu, PATCH_RGBA[i % len(PATCH_RGBA)])
            for i, (lo, hi, mu) in enumerate(zip(e, e[1:], cfg.mu, strict=False))
        ]
        if e[-1] < TABLE_X[1]:
            bands.append((e[-1], TABLE_X[1], TRAINING_MU, _STOCK_RGBA))
    else:
        bands.append((TABLE_X[0], TABLE_X[1], TRAINING_MU, _STOCK_RGBA))
    depth = TABLE_Y[1] - TABLE_Y[0]
    for lo, hi, mu, rgba in bands:
        ax.add_patch(Rectangle((lo, TABLE_Y[0]), hi - lo, depth, facecolor=rgba[:3],
                               alpha=0.55, edgecolor="0.3", lw=0.8))
        ax.text((lo + hi) / 2, TABLE_Y[0] + 0.02, f"μ = {mu:g}", ha="center", va="bottom",
                fontsize=9, weight="bold")
    ax.add_patch(Rectangle((TABLE_X[0], TABLE_Y[0]), TABLE_X[1] - TABLE_X[0], depth,
                           fill=False, edgecolor="k", lw=1.5, label="table top (z = 0.40)"))
    ax.add_patch(Rectangle(REACH.lo[:2], REACH.hi[0] - REACH.lo[0], REACH.hi[1] - REACH.lo[1],
                           fill=False, edgecolor="0.35", ls=":", lw=1.2,
                           label=f"verified reach (z {REACH.lo[2]:.2f}-{REACH.hi[2]:.2f})"))

    # Starts.
    gx0, gy0 = scen.gripper_start_xy
    ax.plot(gx0, gy0, marker="P", ms=9, color="0.15", ls="none", label="gripper start")
    (bx, by), n, h = cfg.start_xy, cfg.start_noise, BLOCK_HALF_SIZE
    ax.add_patch(Rectangle((bx - h, by - h), 2 * h, 2 * h, facecolor="0.2", alpha=0.6,
                           label="block at nominal start"))
    ax.add_patch(Rectangle((bx - n - h, by - n - h), 2 * (n + h), 2 * (n + h), fill=False,
                           edgecolor="0.2", ls="--", lw=1.0,
                           label=f"block footprint, start +-{n:g} m"))

    # Goal.
    t = np.arange(steps + 1)
    g = np.array([cfg.goal_at(float(k), _REST_Z) for k in t])
    if cfg.moving:
        ax.plot(g[:, 0], g[:, 1], color="crimson", lw=1.6, label=f"goal path, t = 0..{steps}")
        ax.plot(*g[0, :2], marker="o", ms=7, color="crimson", ls="none", label="goal g(0)")
        j = min(steps - 1, max(0, steps // 24))  # direction of travel, early in the path
        if steps >= 2:
            ax.annotate("", xy=tuple(g[j + 1, :2]), xytext=tuple(g[j, :2]),
                        arrowprops={"arrowstyle": "-|>", "color": "crimson",
                                    "mutation_scale": 18})
    else:
        ax.plot(*g[0, :2], marker="*", ms=14, color="crimson", ls="none", label="goal")
        ax.add_patch(Circle(tuple(g[0, :2]), SUCCESS_DISTANCE, fill=False, edgecolor="crimson",
                            ls="--", label=f"success radius {SUCCESS_DISTANCE} m"))
    ax.text(0.96, 0.75, "robot side", ha="center", va="center", rotation=90, fontsize=9,
            color="0.3")
    ax.set_xlim(0.94, 1.62)
    ax.set_ylim(TABLE_Y[0] - 0.05, TABLE_Y[1] + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m), away from the robot")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{scen.name}: top view")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)

    for i, (label, color) in enumerate((("x", "C0"), ("y", "C1"), ("z", "C2"))):
        ax_t.plot(t, g[:, i], color=color, label=f"goal {label}")
    ax_t.set_xlabel("step t (0.04 s)")
    ax_t.set_ylabel("goal coordinate (m)")
    ax_t.set_title(f"goal vs t (horizon {steps} steps)")
    ax_t.legend(fontsize=8)
    ax_t.grid(alpha=0.3)

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_file(out, lambda p: fig.savefig(p, dpi=110))
    return out
