"""esdrl: deep reinforcement learning with bounded extremum seeking for robust manipulation.

Importing ``esdrl`` registers its Gymnasium environments (``esdrl/FetchPush-v0``, ...)
and loads nothing heavier than Gymnasium: MuJoCo, torch and matplotlib load with the first
thing that needs them. Plugins (your controllers, shift families, scenarios, policy
loaders): :mod:`esdrl.plugins`.

On Linux without a display (no ``DISPLAY``) and with ``MUJOCO_GL`` unset, ``MUJOCO_GL`` is
set to ``egl`` here, before MuJoCo is imported, so that rendering works headless from
Python as it does from the CLI; a value you set is left as it is. :func:`check_mujoco_gl`
says in one line when that value cannot work (every command checks it first, a rollout
also that rendering can work: ``glx`` or ``glfw`` need a display).
"""

from __future__ import annotations

import os
import sys

if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

#: MUJOCO_GL values MuJoCo takes on every platform (``glfw``, its default), by platform
#: the others, and those that turn rendering off (as mujoco/rendering/classic/gl_context.py).
_GL_ANY = ("", "enable", "enabled", "on", "true", "1", "glfw")
_GL_PLATFORM = {"linux": ("glx", "egl", "osmesa"), "win32": ("wgl",), "darwin": ("cgl",)}
_GL_OFF = ("disable", "disabled", "off", "false", "0")
_GL_HEADLESS = ("egl", "osmesa")


def check_mujoco_gl(*, render: bool = False) -> None:
    """A ``ValueError`` naming ``MUJOCO_GL`` unless MuJoCo takes its value on this platform
    (MuJoCo raises at import otherwise); with ``render``, also unless rendering can work:
    not turned off, and on Linux a display (``DISPLAY``) unless ``egl`` or ``osmesa``."""
    raw = os.environ.get("MUJOCO_GL", "")
    value = raw.lower().strip()
    platform = next((p for p in _GL_PLATFORM if sys.platform.startswith(p)), "")
    valid = (*_GL_ANY, *_GL_PLATFORM.get(platform, ()))
    if value not in (*valid, *_GL_OFF):
        named = ("glfw", *_GL_PLATFORM.get(platform, ()))
        raise ValueError(f"MUJOCO_GL={raw!r}: not a value MuJoCo takes here; use one of "
                         f"{', '.join(named)} (or unset it)")
    if not render:
        return
    if value in _GL_OFF:
        raise ValueError(f"MUJOCO_GL={raw!r} turns rendering off; unset it or use "
                         f"{' or '.join(_GL_HEADLESS) if platform == 'linux' else 'glfw'}")
    if (platform == "linux" and value not in _GL_HEADLESS
            and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))):
        raise ValueError(f"MUJOCO_GL={raw!r} needs a display and DISPLAY is unset; set "
                         "MUJOCO_GL=egl (or osmesa) to render without one")


from esdrl import envs as envs  # noqa: E402  (after MUJOCO_GL is set)

__version__ = "0.1.0"
__all__ = ["__version__", "check_mujoco_gl", "envs"]
