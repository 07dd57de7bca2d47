"""What every figure and table of the experiments shares: names, colours, intervals, saving.

One palette for the report, the atlas and the sweep: a controller's display name
(:func:`label`) and colour (:func:`color`), the ``label`` and ``color`` of its
:class:`~esdrl.control.ControllerSpec` in :data:`esdrl.control.REGISTRY`. A controller
whose spec gives none (a plugin's) shows its registry name and a spare colour of its own,
the same in every figure, so adding one needs no change here.
:func:`format_pm` is the one way an interval is printed, :func:`save_figure` the one way a
figure is written (matplotlib's Agg canvas, no pyplot, no global backend switch).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from esdrl.control import REGISTRY
from esdrl.stats import clip_interval
from esdrl.storage import atomic

__all__ = ["METRIC_RANGE", "color", "format_metric", "format_pm", "label", "png_bytes",
           "save_figure"]

# For controllers without a colour: matplotlib's tab10 minus the seven the package's use.
_SPARE = ("#8c564b", "#e377c2", "#bcbd22")


def label(controller: str) -> str:
    """The display name of a controller (its registry name if it has none)."""
    spec = REGISTRY.get(controller)
    return spec.label if spec is not None and spec.label else controller


def color(controller: str) -> str:
    """A colour per controller, stable across figures of one run."""
    spec = REGISTRY.get(controller)
    if spec is not None and spec.color:
        return spec.color
    others = [c for c, s in REGISTRY.items() if not s.color]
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


#: What each metric can take, to cut intervals to: (low, high); None: the cell's horizon.
METRIC_RANGE: dict[str, tuple[float, float | None]] = {
    "final_d2": (0.0, math.inf), "min_d2": (0.0, math.inf), "mean_d2": (0.0, math.inf),
    "tracking_error": (0.0, math.inf), "d2_at_t_c": (0.0, math.inf),
    "time_to_goal": (0.0, None), "fraction_within_goal": (0.0, 1.0),
    "contact_losses": (0.0, math.inf),
}


def format_metric(metric: str, mhn: tuple[float, float, int], nd: int = 3,
                  horizon: int = 0) -> str:
    """A metric's mean and interval ``(mean, half-width, n)``, cut to the metric's range
    (:data:`METRIC_RANGE`; a time to ``[0, horizon]``).

    >>> format_metric("fraction_within_goal", (0.9, 0.2, 5), 2)
    '0.90 [0.70, 1.00]'
    """
    lo, hi = METRIC_RANGE.get(metric, (-math.inf, math.inf))
    return format_pm(mhn[0], mhn[1], nd, lo, float(horizon) if hi is None else hi)


def save_figure(fig: Figure, path: Path, *, dpi: int = 110) -> Path:
    """Write ``fig`` to ``path`` (its folder made if needed) on an Agg canvas, through
    :func:`esdrl.storage.atomic.write_file` (whole and re-read, or not at all); returns ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    atomic.write_file(path, lambda p: fig.savefig(p, dpi=dpi))
    return path


def png_bytes(fig: Figure, *, dpi: int = 110) -> bytes:
    """The PNG :func:`save_figure` writes, as bytes (the same canvas and call, to memory):
    what a worker process draws and hands back for its parent to write."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    return buf.getvalue()
