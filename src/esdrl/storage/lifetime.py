"""Worker processes that stop with the process that started them, however it ends.

A driver killed with SIGKILL runs no cleanup: its pool workers would finish the episode at
hand (seconds) and its sweep workers would go on with their trials. :func:`die_with_parent`,
called first thing in a worker, ends the worker when its parent does: on Linux at once,
by ``prctl(PR_SET_PDEATHSIG, SIGKILL)``; elsewhere within half a second, by a daemon thread
that watches the parent's pid. Either way a parent that died before the call is caught by
comparing ``os.getppid()`` with the pid the parent passed down.

Not for Ray's processes: :mod:`esdrl.experiments.ray_backend` has a reaper for those.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

__all__ = ["die_with_parent"]

_PR_SET_PDEATHSIG = 1
_POLL_S = 0.5


def _pdeathsig() -> bool:
    """Ask the Linux kernel to SIGKILL this process when its parent exits."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0)
    except (OSError, AttributeError):  # pragma: no cover - a libc without prctl
        return False


def _watch(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(_POLL_S)
    os._exit(1)


def die_with_parent(parent: int) -> None:
    """End this process when process ``parent`` (the one that started it) ends."""
    armed = _pdeathsig()
    if os.getppid() != parent:  # the parent died before the kernel was asked
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch, args=(parent,), daemon=True,
                         name="esdrl-die-with-parent").start()
