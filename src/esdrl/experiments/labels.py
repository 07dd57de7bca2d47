"""Display names and colours of the controllers, and the one way intervals are printed.

A controller registered in :data:`esdrl.control.CONTROLLERS` without an entry here is shown
under its registry name and a colour of its own, so adding one needs no change here.
"""

from __future__ import annotations

import math

from esdrl.control import CONTROLLERS
from esdrl.stats import clip_interval

__all__ = ["COLORS", "LABELS", "color", "format_pm", "label"]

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


def format_pm(m: float, h: float, nd: int = 3, lo: float = -math.inf,
              hi: float = math.inf) -> str:
    """``m ± h``, or ``m [low, high]`` when the interval had to be cut to ``[lo, hi]``.

    ``[lo, hi]`` is the range the metric can take (a distance is >= 0, a fraction lies in
    [0, 1]), so a wide interval is never printed reaching outside it.

    >>> format_pm(0.232, 0.9, lo=0.0)
    '0.232 [0.000, 1.132]'
    """
    if not math.isfinite(m):
        return "n/a"
    if not math.isfinite(h):
        return f"{m:.{nd}f}"
    a, b = clip_interval(m - h, m + h, lo, hi)
    if a == m - h and b == m + h:
        return f"{m:.{nd}f} ± {h:.{nd}f}"
    return f"{m:.{nd}f} [{a:.{nd}f}, {b:.{nd}f}]"
