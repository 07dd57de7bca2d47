"""The reaper of a private local Ray: run as a script beside it, it ends what the driver leaves.

:mod:`esdrl.experiments.ray_backend` starts this file (``python -I ray_reaper.py DRIVER TAG
TEMP_DIR``, stdlib only, so it starts in milliseconds and imports nothing of esdrl) before
it starts Ray with the environment variable ``ESDRL_RAY_TAG=TAG``, which every Ray process
inherits. The reaper blocks on its stdin, a pipe from the driver; when the pipe closes,
because the driver shut Ray down or because it was killed (SIGKILL included, which runs no
cleanup in the driver), it SIGKILLs every process of this user whose environment carries
the tag (Ray's GCS and raylet die with the driver already; its dashboard and runtime-env
agents and idle workers would linger for a minute), then removes the session folders under
``TEMP_DIR`` whose driver is gone (and ``TEMP_DIR`` if that empties it), and exits.
"""

from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from pathlib import Path

TAG_VAR = "ESDRL_RAY_TAG"


def tagged(tag: str) -> list[int]:
    """Pids of this user's processes started with ``ESDRL_RAY_TAG=tag`` (Linux ``/proc``)."""
    want = f"{TAG_VAR}={tag}".encode()
    out = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            env = (entry / "environ").read_bytes()
        except OSError:  # gone, or another user's
            continue
        if want in env.split(b"\0"):
            out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_dead_sessions(temp_dir: Path, *, keep: int | None = None) -> list[str]:
    """Remove ``session_<date>_<pid>`` folders whose driver ``pid`` is gone (not ``keep``),
    and a ``session_latest`` link left pointing nowhere; returns the names removed."""
    gone = []
    for d in sorted(temp_dir.glob("session_*")):
        pid = d.name.rsplit("_", 1)[-1]
        if d.is_symlink() or not d.is_dir() or not pid.isdigit():
            continue
        if int(pid) != keep and not alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            gone.append(d.name)
    latest = temp_dir / "session_latest"
    if latest.is_symlink() and not latest.exists():
        latest.unlink()
    return gone


def reap(driver: int, tag: str, temp_dir: Path) -> None:
    for _ in range(20):  # processes Ray starts while being killed are caught next round
        pids = [p for p in tagged(tag) if p not in (os.getpid(), driver)]
        if not pids:
            break
        for p in pids:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.1)
    if not alive(driver):
        remove_dead_sessions(temp_dir)
        try:
            temp_dir.rmdir()  # the last one gone: the folder too
        except OSError:  # another driver's session is still in it
            pass


def _main(argv: list[str]) -> int:
    driver, tag, temp_dir = int(argv[1]), argv[2], Path(argv[3])
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the driver's; we follow it
    sys.stdin.buffer.read()  # until the driver closes the pipe, or dies
    reap(driver, tag, temp_dir)
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv))
