"""Per-episode metrics and across-seed summaries (t-intervals, Wilson intervals).

The intervals come from :mod:`esdrl.stats`; this module applies them to episode records.

Index convention: ``d2[0]`` is the block-to-goal distance at reset and ``d2[j]`` the one
after the j-th env step; the action of step ``t`` (t = 0, 1, ...) is chosen from ``d2[t]``
and the info of index ``t``, so the handoff at t_c sees the contact at index t_c and its
effect appears from index t_c + 1 on. "After t_c" means indices ``j > t_c``; controllers
without a switch (RL-only, ES-only, or ES-DRL episodes that never touched the block) use
``j >= 1`` ("after the first step").

Contact losses count True -> False transitions of the task's switch signal (contact for
push, grasp for pick-and-place) after t_c, or after the first contact for controllers
without a switch. An episode that ended early (the block left the table) counts its
remaining steps with its final d2 in ``mean_d2`` and ``tracking_error`` (the block does
not come back), and as outside the goal in ``fraction_within_goal``.

Not for comparing two controllers (:mod:`esdrl.experiments.compare`), plotting or file
formats.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from esdrl.envs import SUCCESS_DISTANCE
from esdrl.stats import mean_ci, student_t_975, wilson_interval

__all__ = [
    "METRICS",
    "METRICS_VERSION",
    "Summary",
    "Trajectory",
    "episode_metrics",
    "mean_ci",
    "student_t_975",
    "summarize",
    "wilson_interval",
]

FloatArray = NDArray[np.float64]

#: Bumped when a metric's definition changes; part of every episode's config hash, so cached
#: episodes are recomputed rather than mixed with differently defined ones. 3: a block held
#: by both fingers is never off the table (:mod:`esdrl.envs.scenario_base`), which also
#: changes when a scenario episode ends.
METRICS_VERSION = 3

#: Per-episode metrics every record carries (see :func:`episode_metrics`).
METRICS = (
    "final_d2",
    "min_d2",
    "time_to_goal",
    "tracking_error",
    "fraction_within_goal",
    "off_table",
    "contact_losses",
    "mean_d2",
    "success",
    "t_c",
    "n_handoffs",
    "first_contact",
    "last_contact",
    "d2_at_t_c",
    "steps",
)


@dataclass(frozen=True)
class Trajectory:
    """What an episode leaves for the metrics.

    Attributes:
        d2: Block-to-goal distances, ``n + 1`` values (index 0 at reset), metres.
        signal: The switch signal (contact or grasp) at each of the ``n + 1`` indices.
        beta: beta_t of each of the ``n`` actions (1 RL, 0 ES).
        off_table: Whether the block left the table during the episode.
        horizon: Steps the episode was meant to last (``n`` is less if it terminated).
        has_switch: Whether the controller has a supervisor (ES-DRL variants).
    """

    d2: FloatArray
    signal: NDArray[np.bool_]
    beta: NDArray[np.int8]
    off_table: bool
    horizon: int
    has_switch: bool

    def __post_init__(self) -> None:
        n = self.d2.size - 1
        if n < 1 or self.signal.size != n + 1 or self.beta.size != n:
            raise ValueError(
                f"Trajectory needs d2 and signal of length n+1 and beta of length n >= 1, "
                f"got {self.d2.size}, {self.signal.size}, {self.beta.size}"
            )


def _handoffs(beta: NDArray[np.int8]) -> list[int]:
    """Steps t where beta goes to 0 (the first action, if ES, counts as no switch)."""
    prev = np.concatenate([[1], beta[:-1]])
    return [int(t) for t in np.flatnonzero((prev == 1) & (beta == 0))]


def episode_metrics(traj: Trajectory, *, delta: float = SUCCESS_DISTANCE) -> dict[str, Any]:
    """The metrics of one episode (module docstring for the conventions).

    ``time_to_goal`` is the first index with ``d2 <= delta`` (NaN if never), in env steps.

    Example:
        >>> tr = Trajectory(d2=np.array([0.3, 0.2, 0.04, 0.06, 0.03]),
        ...                 signal=np.array([False, True, False, True, True]),
        ...                 beta=np.array([1, 0, 0, 0], dtype=np.int8),
        ...                 off_table=False, horizon=4, has_switch=True)
        >>> m = episode_metrics(tr)
        >>> m["t_c"], m["time_to_goal"], m["contact_losses"], m["fraction_within_goal"]
        (1, 2, 1, 0.5)
        >>> round(m["tracking_error"], 4)
        0.0433
    """
    d2 = np.asarray(traj.d2, dtype=np.float64)
    sig = np.asarray(traj.signal, dtype=bool)
    n = d2.size - 1
    handoffs = _handoffs(np.asarray(traj.beta)) if traj.has_switch else []
    t_c = handoffs[0] if handoffs else None
    contacts = np.flatnonzero(sig)
    first_contact = int(contacts[0]) if contacts.size else None
    reached = np.flatnonzero(d2 <= delta)
    after = (t_c if t_c is not None else 0) + 1
    ref = t_c if t_c is not None else first_contact
    if ref is None:
        losses = 0
    else:
        s = sig[ref:]
        losses = int(np.sum(s[:-1] & ~s[1:]))
    # Steps after an early end (block off the table) count with the final d2.
    padded = np.concatenate([d2, np.full(max(traj.horizon - n, 0), d2[-1])])
    final = float(d2[-1])
    return {
        "final_d2": final,
        "min_d2": float(d2.min()),
        "time_to_goal": int(reached[0]) if reached.size else math.nan,
        "tracking_error": float(padded[after:].mean()) if after <= n else math.nan,
        "fraction_within_goal": float(np.sum(d2[1:] <= delta)) / max(traj.horizon, n),
        "off_table": bool(traj.off_table),
        "contact_losses": losses,
        "mean_d2": float(padded[1:].mean()),
        "success": bool(final <= delta and not traj.off_table),
        "t_c": t_c,
        "n_handoffs": len(handoffs),
        "first_contact": first_contact,
        "last_contact": int(contacts[-1]) if contacts.size else None,
        "d2_at_t_c": float(d2[t_c]) if t_c is not None else math.nan,
        "steps": n,
    }


# -- across seeds ---------------------------------------------------------------------------
# The intervals themselves live in esdrl.stats (one implementation, on SciPy); mean_ci,
# student_t_975 and wilson_interval are re-exported here for the callers that import them
# from this module.


@dataclass(frozen=True)
class Summary:
    """Across-seed summary of one (experiment, variant, controller) cell."""

    n: int
    means: dict[str, tuple[float, float, int]]
    """metric -> (mean, 95% t half-width, finite count)."""
    rates: dict[str, tuple[float, float, float, int]]
    """rate -> (proportion, Wilson low, Wilson high, count)."""


_MEAN_METRICS = (
    "final_d2", "min_d2", "time_to_goal", "tracking_error", "fraction_within_goal",
    "contact_losses", "mean_d2", "d2_at_t_c",
)


def _reached(r: Mapping[str, Any]) -> bool:
    t = r.get("time_to_goal")
    return t is not None and math.isfinite(float(t))


#: A record without the field counts as not (a record of another recipe may carry fewer).
_RATE_METRICS: dict[str, Callable[[Mapping[str, Any]], bool]] = {
    "success": lambda r: bool(r.get("success")),
    "reached_goal": _reached,
    "off_table": lambda r: bool(r.get("off_table")),
}


def summarize(records: Sequence[Mapping[str, Any]]) -> Summary:
    """Summary of episode records of one cell (``time_to_goal`` averages reached episodes)."""
    means = {
        m: mean_ci(math.nan if r.get(m) is None else float(r[m]) for r in records)
        for m in _MEAN_METRICS
    }
    rates: dict[str, tuple[float, float, float, int]] = {}
    for name, pred in _RATE_METRICS.items():
        k = sum(1 for r in records if pred(r))
        lo, hi = wilson_interval(k, len(records))
        rates[name] = (k / len(records) if records else math.nan, lo, hi, k)
    return Summary(n=len(records), means=means, rates=rates)
