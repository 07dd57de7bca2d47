"""esdrl: deep reinforcement learning with bounded extremum seeking for robust manipulation.

Importing ``esdrl`` registers its Gymnasium environments (``esdrl/FetchPush-v0``, ...)
and loads nothing heavier than Gymnasium: MuJoCo, torch and matplotlib load with the first
thing that needs them. Plugins (your controllers, shift families, scenarios, policy
loaders): :mod:`esdrl.plugins`.

On Linux without a display (no ``DISPLAY``) and with ``MUJOCO_GL`` unset, ``MUJOCO_GL`` is
set to ``egl`` here, before MuJoCo is imported, so that rendering works headless from
Python as it does from the CLI; a value you set is left as it is.
"""

from __future__ import annotations

import os
import sys

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from esdrl import envs as envs

__version__ = "0.1.0"
__all__ = ["__version__", "envs"]
