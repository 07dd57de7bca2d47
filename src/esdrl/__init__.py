"""esdrl: deep reinforcement learning with bounded extremum seeking for robust manipulation.

Importing ``esdrl`` registers its Gymnasium environments (``esdrl/FetchPush-v0``, ...).
"""

from __future__ import annotations

from esdrl import envs as envs

__version__ = "0.1.0"
__all__ = ["__version__", "envs"]
