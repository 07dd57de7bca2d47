"""The paper's dense reward, eq. (reward), for a step and for a relabelled batch::

    r_t = -d1 - d2 + 2 * 1{d2 <= delta},   d1 = |p_ee - p_obj|,  d2 = |p_obj - g|,

with delta = 0.05 m (:data:`SUCCESS_DISTANCE`); an episode step is a success when
d2 <= delta. ``d1`` does not depend on the goal, so hindsight relabelling stays exact: the
step's ``info["d1"]`` carries it and :func:`hindsight_reward` (the tasks'
``compute_reward``) reads it back, batched too, with the same float operations as the
step, so the two agree bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SUCCESS_DISTANCE", "distance", "hindsight_reward", "paper_reward"]

#: delta in eq. (reward): the block is at the goal when d2 <= delta (metres).
SUCCESS_DISTANCE = 0.05


def paper_reward(d1: Any, d2: Any) -> Any:
    """Eq. (reward): ``r = -d1 - d2 + 2 * 1{d2 <= delta}``; scalars or arrays.

    >>> round(float(paper_reward(0.1, 0.04)), 6)
    1.86
    >>> paper_reward(np.array([0.0, 0.2]), np.array([0.06, 0.05])).round(3).tolist()
    [-0.06, 1.75]
    """
    d1 = np.asarray(d1, dtype=np.float64)
    d2 = np.asarray(d2, dtype=np.float64)
    return -d1 - d2 + 2.0 * (d2 <= SUCCESS_DISTANCE)


def distance(a: Any, b: Any) -> Any:
    """Euclidean distance over the last axis, ``sqrt(dx^2 + dy^2 + dz^2)``, written out.

    One formula for the step and for :func:`hindsight_reward`, element-wise in a fixed
    order, so a single transition and a batch give the same bits (``math.dist`` and
    ``np.linalg.norm`` differ from each other by an ULP now and then).
    """
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2])


def _distance3(a: Sequence[float], b: Sequence[float]) -> float:
    """:func:`distance` of two 3-vectors of Python floats: the same float operations in
    the same order (IEEE products, sums and a correctly rounded sqrt), so the same bits."""
    dx, dy, dz = a[0] - b[0], a[1] - b[1], a[2] - b[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def _d1_of(i: Any) -> Any:
    if not isinstance(i, Mapping) or "d1" not in i:
        keys = sorted(i) if isinstance(i, Mapping) else type(i).__name__
        raise ValueError("compute_reward needs info['d1'] (gripper-to-block distance, set by "
                         "step); with Stable-Baselines3 pass HerReplayBuffer(..., "
                         f"copy_info_dict=True); got an info of {keys}")
    return i["d1"]


def _d1_from_info(info: Any, batch_shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Reads d1 from a step's ``info`` dict, a dict of arrays, or a sequence or object
    array (any shape) of info dicts (batched, as HER replay buffers pass them)."""
    if isinstance(info, Mapping):
        raw = _d1_of(info)
    elif isinstance(info, np.ndarray) and info.dtype == object:
        raw = [_d1_of(i) for i in info.ravel()]
    elif isinstance(info, Sequence | np.ndarray):
        raw = [_d1_of(i) for i in info]
    else:
        raise ValueError(f"compute_reward: info must be a dict or a sequence of dicts, got "
                         f"{type(info)}")
    try:
        d1 = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"compute_reward: info['d1'] must be numbers, got {raw!r}") from err
    if not np.all(np.isfinite(d1)):
        raise ValueError(f"compute_reward: info['d1'] must be finite, got {raw!r}")
    if d1.size == math.prod(batch_shape):
        return d1.reshape(batch_shape)
    raise ValueError(f"compute_reward: info['d1'] has shape {d1.shape}, goals have batch "
                     f"shape {batch_shape}")


def hindsight_reward(achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
    """Eq. (reward) for one transition or a batch; d1 comes from ``info["d1"]``.

    ``info`` is the step's info dict, a dict of arrays, or a sequence or object array of
    info dicts (what HER replay buffers pass). Relabelling ``desired_goal`` leaves d1
    unchanged. A float for one transition, an array for a batch.
    """
    ag = np.asarray(achieved_goal, dtype=np.float64)
    dg = np.asarray(desired_goal, dtype=np.float64)
    if ag.shape != dg.shape or ag.shape[-1:] != (3,):
        raise ValueError(f"compute_reward: achieved_goal shape {ag.shape} and desired_goal "
                         f"shape {dg.shape} must be equal, (..., 3)")
    if not (np.isfinite(ag).all() and np.isfinite(dg).all()):
        raise ValueError(f"compute_reward: goals must be finite, got achieved_goal="
                         f"{achieved_goal!r}, desired_goal={desired_goal!r}")
    d2 = distance(ag, dg)
    d1 = _d1_from_info(info, d2.shape)
    r = paper_reward(d1, d2)
    return float(r) if r.ndim == 0 else r
