"""Episode replay buffer, preallocated, with optional hindsight relabelling (HER).

Transitions are stored by episode (all Fetch episodes have the same length T), which makes
the "future" relabelling strategy of Andrychowicz et al. (2017) a few index operations:
with probability ``her_ratio`` a sampled transition's goal is replaced by an achieved goal
of a later step of the same episode, and its reward is recomputed through the task's
``compute_reward``. For the paper's reward that needs the gripper-to-block distance d1 of
the next state, which the buffer stores (it does not depend on the goal).

With ``her_ratio = 0`` this is a plain uniform replay buffer of capacity
``capacity_episodes * T`` transitions (the paper's |D| = 1e6 is 20,000 episodes of 50).
Arrays are float32 and allocated once; memory is about 0.55 kB per transition.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["EpisodeReplay", "RewardFn"]

#: compute_reward(achieved_goal, desired_goal, info) batched, as the Fetch tasks define it.
RewardFn = Callable[[NDArray[Any], NDArray[Any], dict[str, Any]], Any]


class EpisodeReplay:
    """Ring buffer of whole episodes of length ``horizon``."""

    FIELDS = ("o", "ag", "g", "a", "d1")

    def __init__(
        self, *, capacity_episodes: int, horizon: int, obs_dim: int, goal_dim: int, act_dim: int
    ) -> None:
        if capacity_episodes < 1 or horizon < 1:
            raise ValueError(
                f"capacity_episodes and horizon must be >= 1, got {capacity_episodes}, {horizon}"
            )
        n, t = capacity_episodes, horizon
        self.capacity, self.horizon = n, t
        self.o = np.zeros((n, t + 1, obs_dim), np.float32)
        self.ag = np.zeros((n, t + 1, goal_dim), np.float32)
        self.g = np.zeros((n, t, goal_dim), np.float32)
        self.a = np.zeros((n, t, act_dim), np.float32)
        self.d1 = np.zeros((n, t), np.float32)  # d1 after each step (reward's reach term)
        self.size = 0  # episodes stored
        self.next = 0  # slot the next episode goes to
        self.episodes_added = 0

    def add(self, episode: dict[str, NDArray[Any]]) -> None:
        """Store episodes: arrays with a leading batch axis (n_episodes, ...)."""
        k = episode["a"].shape[0]
        for j in range(k):
            i = self.next
            for f in self.FIELDS:
                getattr(self, f)[i] = episode[f][j]
            self.next = (i + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)
            self.episodes_added += 1

    def sample(
        self,
        batch_size: int,
        rng: np.random.Generator,
        reward_fn: RewardFn,
        her_ratio: float = 0.0,
        n_step: int = 1,
        gamma: float = 1.0,
    ) -> dict[str, NDArray[np.float32]]:
        """Uniform transitions; a ``her_ratio`` fraction relabelled with a future goal.

        With ``n_step = n > 1`` each sample carries an n-step return instead of one reward:
        ``r = sum_{j<m} gamma^j r(ag_{t+j+1}, g, d1_{t+j})`` with ``m = min(n, T - t)``
        (truncated at the time limit, where the episode is cut, not ended), ``o2`` is
        ``o_{t+m}`` and ``disc = gamma^m`` the bootstrap's discount, so the TD target is
        ``r + disc * Q'(s_{t+m}, mu'(s_{t+m}))``. Every reward is recomputed for the
        (possibly relabelled) goal g, so relabelling stays exact. The return is
        uncorrected for the behaviour policy (as in D4PG and Rainbow).
        """
        if n_step < 1:
            raise ValueError(f"n_step must be >= 1, got {n_step}")
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        t_max = self.horizon
        ep = rng.integers(0, self.size, size=batch_size)
        t = rng.integers(0, t_max, size=batch_size)
        g = self.g[ep, t].copy()
        if her_ratio > 0.0:
            relabel = rng.random(batch_size) < her_ratio
            # "future": an achieved goal at a step t' in (t, T], uniformly
            future = t + 1 + (rng.random(batch_size) * (t_max - t)).astype(np.int64)
            g[relabel] = self.ag[ep[relabel], future[relabel]]
        if n_step > 1:
            return self._n_step(ep, t, g, reward_fn, n_step, gamma)
        ag2 = self.ag[ep, t + 1]
        d1 = self.d1[ep, t]
        r = np.asarray(reward_fn(ag2, g, {"d1": d1}), dtype=np.float32)
        return {
            "o": self.o[ep, t],
            "g": g,
            "a": self.a[ep, t],
            "r": r,
            "o2": self.o[ep, t + 1],
        }

    def _n_step(
        self,
        ep: NDArray[np.int64],
        t: NDArray[np.int64],
        g: NDArray[np.float32],
        reward_fn: RewardFn,
        n: int,
        gamma: float,
    ) -> dict[str, NDArray[np.float32]]:
        b = ep.shape[0]
        m = np.minimum(n, self.horizon - t)  # steps summed, >= 1
        j = np.arange(n)
        valid = j[None, :] < m[:, None]  # (B, n)
        tj = np.minimum(t[:, None] + j[None, :], self.horizon - 1)  # step t+j, clipped
        ag2 = self.ag[ep[:, None], tj + 1].reshape(b * n, -1)
        d1 = self.d1[ep[:, None], tj].reshape(b * n)
        gj = np.repeat(g, n, axis=0)
        r = np.asarray(reward_fn(ag2, gj, {"d1": d1}), dtype=np.float64).reshape(b, n)
        ret = (r * valid * gamma ** j[None, :]).sum(axis=1)
        return {
            "o": self.o[ep, t],
            "g": g,
            "a": self.a[ep, t],
            "r": ret.astype(np.float32),
            "o2": self.o[ep, t + m],
            "disc": (gamma ** m).astype(np.float32),
        }

    # -- persistence (plain arrays; written with safetensors by the checkpoint code) ------
    def state_arrays(self) -> dict[str, NDArray[Any]]:
        """The stored part of the buffer, oldest-first independent: slots [0, size)."""
        return {f: getattr(self, f)[: self.size] for f in self.FIELDS}

    def state_meta(self) -> dict[str, int]:
        return {"size": self.size, "next": self.next, "episodes_added": self.episodes_added}

    def load_state(self, arrays: dict[str, NDArray[Any]], meta: dict[str, int]) -> None:
        size = int(meta["size"])
        if not 0 <= size <= self.capacity:
            raise ValueError(f"replay state has size {size}, capacity is {self.capacity}")
        for f in self.FIELDS:
            src, dst = arrays[f], getattr(self, f)
            if src.shape != (size, *dst.shape[1:]):
                raise ValueError(
                    f"replay field {f!r} has shape {src.shape}, expected {(size, *dst.shape[1:])}"
                )
            dst[:size] = src
        self.size, self.next = size, int(meta["next"])
        self.episodes_added = int(meta["episodes_added"])
