"""Display names and colours of the controllers in tables and figures.

A controller registered in :data:`esdrl.control.CONTROLLERS` without an entry here is shown
under its registry name and a colour of its own, so adding one needs no change here.
"""

from __future__ import annotations

from esdrl.control import CONTROLLERS

__all__ = ["COLORS", "LABELS", "color", "label"]

LABELS = {"rl": "RL-only", "es": "ES-only", "es-drl": "ES-DRL",
          "es-drl-reacquire": "ES-DRL + re-acquire", "es-goal": "ES-goal",
          "es-residual": "ES-residual"}
COLORS = {"rl": "#1f77b4", "es": "#7f7f7f", "es-drl": "#d62728", "es-drl-reacquire": "#2ca02c",
          "es-goal": "#9467bd", "es-residual": "#ff7f0e"}
# For controllers without a colour above: matplotlib's tab10 minus the six used there.
_SPARE = ("#8c564b", "#e377c2", "#bcbd22", "#17becf")


def label(controller: str) -> str:
    """The display name of a controller (its registry name if it has none)."""
    return LABELS.get(controller, controller)


def color(controller: str) -> str:
    """A colour per controller, stable across figures of one run."""
    if controller in COLORS:
        return COLORS[controller]
    others = [c for c in CONTROLLERS if c not in COLORS]
    i = others.index(controller) if controller in others else len(others)
    return _SPARE[i % len(_SPARE)]
