"""Put back the two changes of issue 22 that alter numerics, for ``ident.sh`` (``PRE=``).

With this folder first on ``PYTHONPATH``, every Python process (the trainer and its
spawned collectors alike) runs today's esdrl with

* Adam ``foreach=True`` instead of ``fused=True`` (``DDPGAgent.create``), and
* the torch actor under ``inference_mode`` instead of :class:`NumpyActor` for acting, with
  one torch thread in a collector, as the collector had it before,

so the policy of a seed can be compared bit for bit with esdrl before issue 22: whatever
else changed (seeding.py, ``backward(inputs=...)``, ``ddpg_cycle``, the goal normalised
once per minibatch) must then give the same bits.
"""

from __future__ import annotations

import copy
import importlib.abc
import importlib.machinery
import os
import sys
from types import ModuleType
from typing import Any


def _patch() -> None:
    import numpy as np
    import torch
    from torch.nn.utils import vector_to_parameters

    from esdrl.rl.ddpg import DDPGAgent
    from esdrl.rl.networks import Actor

    _create = DDPGAgent.create.__func__  # type: ignore[attr-defined]

    def _create_foreach(cls: type[DDPGAgent], *args: Any, **kw: Any) -> DDPGAgent:
        agent = _create(cls, *args, **kw)
        agent.actor_opt = torch.optim.Adam(agent.actor.parameters(), lr=kw["actor_lr"],
                                           foreach=True)
        agent.critic_opt = torch.optim.Adam(agent.critic.parameters(), lr=kw["critic_lr"],
                                            foreach=True)
        return agent

    DDPGAgent.create = classmethod(_create_foreach)  # type: ignore[method-assign,assignment]

    class TorchActor:
        """NumpyActor's interface on the torch actor, as esdrl acted before."""

        def __init__(self, n_state: int, n_action: int, hidden: Any = (256, 256)) -> None:
            torch.set_num_threads(1)  # only the collector builds one this way
            self.actor = Actor(n_state, n_action, hidden)

        @classmethod
        def of(cls, actor: Actor) -> TorchActor:
            out = cls.__new__(cls)
            out.actor = copy.deepcopy(actor)
            return out

        def load(self, flat: Any) -> None:
            with torch.no_grad():
                vector_to_parameters(torch.from_numpy(np.array(flat)), self.actor.parameters())

        def __call__(self, s: Any) -> Any:
            with torch.inference_mode():
                return self.actor(torch.from_numpy(s)).numpy().astype(np.float32)

    for name in ("esdrl.rl.train", "esdrl.rl.collector"):  # (still being imported)
        sys.modules[name].NumpyActor = TorchActor  # type: ignore[attr-defined]


class _AfterTrain(importlib.abc.MetaPathFinder):
    """Patches once esdrl.rl.train has run (it imports ddpg and collector). Nothing is
    imported at start-up: the subprocesses that MuJoCo's and glfw's imports start run
    this file too, and must not import esdrl themselves."""

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "esdrl.rl.train":
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        run = spec.loader.exec_module  # type: ignore[union-attr]

        def exec_module(module: ModuleType) -> None:
            run(module)
            _patch()

        spec.loader.exec_module = exec_module  # type: ignore[method-assign,union-attr]
        return spec


if os.environ.get("ESDRL_OLD_NUMERICS") == "1":
    sys.meta_path.insert(0, _AfterTrain())
