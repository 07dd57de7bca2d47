"""Failpoints: where the kill-at-every-write tests make a write fail (as etcd's gofail).

A failpoint is a call of :func:`fault_point` just before a filesystem operation: each
temporary file's write and each rename of :mod:`esdrl.storage.atomic`, and each write,
rename, unlink, rmdir and mkdir of a checkpoint save (:mod:`esdrl.rl.checkpoint`).
``tests/test_checkpoint.py`` and ``tests/test_atomic.py`` drive them through the environment, in
a forked child:

* ``ESDRL_FAULT_KILL_AT=N``: SIGKILL at the N-th operation (counted from process start or
  :func:`reset_fault_counter`); ``=OP:PART[:K]``: at the K-th (default 1st) ``OP`` on a
  file name containing ``PART``;
* ``ESDRL_FAULT_ENOSPC_AT`` (same forms): ``OSError(ENOSPC)`` there, a full disk;
* ``ESDRL_FAULT_LOG=PATH``: one line per operation appended to PATH (``N OP NAME``).

Nothing triggers unless one of them is set: without them a failpoint returns at once.
"""

from __future__ import annotations

import errno
import os
import signal
from pathlib import Path

__all__ = ["fault_point", "reset_fault_counter"]

_FAULT_OPS = 0
_FAULT_MATCHES: dict[str, int] = {}


def reset_fault_counter() -> None:
    global _FAULT_OPS
    _FAULT_OPS = 0
    _FAULT_MATCHES.clear()


def _fault_hit(spec: str | None, op: str, name: str) -> bool:
    if not spec:
        return False
    if spec.isdigit():
        return int(spec) == _FAULT_OPS
    want_op, _, rest = spec.partition(":")
    part, _, k = rest.partition(":")
    if op != want_op or part not in name:
        return False
    _FAULT_MATCHES[spec] = _FAULT_MATCHES.get(spec, 0) + 1
    return _FAULT_MATCHES[spec] == int(k or 1)


def fault_point(op: str, path: Path) -> None:
    """Mark one filesystem operation (``op`` on ``path``) as a failpoint."""
    global _FAULT_OPS
    env = os.environ
    if not {"ESDRL_FAULT_KILL_AT", "ESDRL_FAULT_ENOSPC_AT", "ESDRL_FAULT_LOG"} & env.keys():
        return
    _FAULT_OPS += 1
    log = env.get("ESDRL_FAULT_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{_FAULT_OPS} {op} {path.name}\n")
    if _fault_hit(env.get("ESDRL_FAULT_KILL_AT"), op, path.name):
        os.kill(os.getpid(), signal.SIGKILL)
    if _fault_hit(env.get("ESDRL_FAULT_ENOSPC_AT"), op, path.name):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
