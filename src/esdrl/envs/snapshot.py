"""The whole state of an env, taken mid-episode and put back: what a forked episode needs.

:class:`EnvState` captures an env built by :func:`esdrl.experiments.episode.make_env` (any
gym wrapper stack over a MuJoCo env) so that, restored into the same env later, the next
``step`` returns what it would have returned then, bit for bit:

* **MuJoCo's data**: the whole ``mjData`` by ``mj_copyData`` (qpos, qvel, act, the warm
  start, time, the contact sensors' history, every derived quantity the next observation
  reads), into a buffer of its own, and back in place (arrays that view it stay valid).
* **MuJoCo's model**: the arrays a shift can change mid-episode (masses, inertias, friction,
  solver parameters of a patch, equality data: every model array of at most
  :data:`MODEL_ARRAY_MAX` entries), copied and written back in place. Larger arrays (meshes,
  textures, height fields) are taken as constant during an episode: a wrapper that edits
  one cannot fork.
* **Every layer's Python state** (each wrapper's, the goal's, the task's): every attribute
  but the layers themselves, the model and the data, modules, spaces, gym's ``EnvSpec``,
  the renderer and bound methods, deep-copied in one pass (objects two layers share stay
  shared; random generators are copied with their state). An array attribute that is a
  view (of the data, say) is written back in place; any other attribute is rebound.

Why by hand: ``copy.deepcopy`` of a Gymnasium-Robotics env goes through ``EzPickle``, which
builds a new env from its constructor arguments (56 ms here) and keeps none of the
episode's state; copying the whole ``mjModel`` costs 2.3 ms (8.6 MB with the meshes). A
snapshot here is ``mj_copyData`` (18 us) plus the small arrays and the Python state.
"""

from __future__ import annotations

import copy
import types
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["MODEL_ARRAY_MAX", "EnvState", "can_snapshot"]

#: Model arrays of at most this many entries are part of a snapshot (module docstring).
MODEL_ARRAY_MAX = 20_000
_MODEL_FIELDS: dict[int, tuple[mujoco.MjModel, tuple[str, ...]]] = {}


def _chain(env: gym.Env[Any, Any]) -> list[Any]:
    out: list[Any] = []
    e: Any = env
    while True:
        out.append(e)
        nxt = getattr(e, "env", None)
        if not isinstance(e, gym.Wrapper) or nxt is None:
            return out
        e = nxt


def _model_fields(model: mujoco.MjModel) -> tuple[str, ...]:
    hit = _MODEL_FIELDS.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    names = []
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            v = getattr(model, name)
        except Exception:  # a field the bindings cannot read: not state
            continue
        if isinstance(v, np.ndarray) and 0 < v.size <= MODEL_ARRAY_MAX:
            names.append(name)
    _MODEL_FIELDS[id(model)] = (model, tuple(names))
    return tuple(names)


def _structural(v: Any) -> bool:
    """Not episode state: a module, a space, gym's EnvSpec, a renderer, a bound method."""
    return (isinstance(v, types.ModuleType | gym.Space | gym.envs.registration.EnvSpec
                       | types.MethodType | types.BuiltinMethodType | types.FunctionType)
            or "Renderer" in type(v).__name__)


def can_snapshot(env: gym.Env[Any, Any]) -> bool:
    """Whether :class:`EnvState` can capture ``env``: a MuJoCo env (``model`` and ``data``)
    under plain wrappers."""
    base = env.unwrapped
    return isinstance(getattr(base, "model", None), mujoco.MjModel) and isinstance(
        getattr(base, "data", None), mujoco.MjData)


class EnvState:
    """A snapshot of ``env``'s state now; :meth:`restore` puts it back (once)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        if not can_snapshot(env):
            raise ValueError(f"cannot snapshot {env}: not a MuJoCo env with model and data")
        self._chain = _chain(env)
        base: Any = env.unwrapped
        self._model, self._live = base.model, base.data
        memo: dict[int, Any] = {id(o): o for o in self._chain}
        memo[id(self._model)] = self._model
        memo[id(self._live)] = self._live
        attrs: dict[tuple[int, str], Any] = {}
        for i, layer in enumerate(self._chain):
            for k, v in vars(layer).items():
                if id(v) in memo or _structural(v):
                    continue
                attrs[(i, k)] = v
        self._attrs: dict[tuple[int, str], Any] = copy.deepcopy(attrs, memo)
        self._data = mujoco.MjData(self._model)
        mujoco.mj_copyData(self._data, self._model, self._live)
        self._arrays: dict[str, NDArray[Any]] = {
            n: getattr(self._model, n).copy() for n in _model_fields(self._model)}

    def restore(self, env: gym.Env[Any, Any]) -> None:
        """Put the state back into ``env`` (the env it was taken from)."""
        base: Any = env.unwrapped
        if base.model is not self._model or base.data is not self._live:
            raise ValueError("EnvState.restore: not the env the snapshot was taken from")
        mujoco.mj_copyData(self._live, self._model, self._data)
        for n, a in self._arrays.items():
            getattr(self._model, n)[...] = a
        for (i, k), v in self._attrs.items():
            layer = self._chain[i]
            live = vars(layer).get(k)
            if (isinstance(live, np.ndarray) and isinstance(v, np.ndarray)
                    and live.base is not None and live.shape == v.shape
                    and live.dtype == v.dtype):
                live[...] = v  # a view (of the data, say): written through
            else:
                setattr(layer, k, v)
