"""A plugin whose wrapper SIGKILLs the process running its episode, as the kernel's
out-of-memory killer would: the first ``times`` resets of an episode on it kill their
worker (counted by files in ``marker``, a folder), later ones run.

Used by tests/test_runner.py: ``EnvSpec(..., wrappers=(("KillWorker", {"marker": DIR,
"times": 1}),))``.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import gymnasium as gym

from esdrl.envs import register_wrapper


class KillWorker(gym.Wrapper[Any, Any, Any, Any]):
    def __init__(self, env: gym.Env[Any, Any], marker: str, times: int) -> None:
        super().__init__(env)
        self.marker, self.times = Path(marker), int(times)

    def reset(self, **kwargs: Any) -> Any:
        self.marker.mkdir(parents=True, exist_ok=True)
        killed = len(list(self.marker.iterdir()))
        if killed < self.times:
            (self.marker / f"kill-{killed}-{os.getpid()}").touch()
            os.kill(os.getpid(), signal.SIGKILL)
        return self.env.reset(**kwargs)


register_wrapper("KillWorker", KillWorker)
