"""The ``ray`` backend of :func:`esdrl.experiments.runner.execute`: episodes as Ray tasks.

Each unit of the runner (an episode, or the episodes that share a prefix) is one task
(``num_cpus=1``) running :func:`~esdrl.experiments.jobs.run_unit` in a Ray worker
process, which keeps its envs and policies between tasks as a pool worker does. The driver
keeps at most ``n_jobs`` tasks in flight, longest first (the order ``execute`` gives),
and hands each record to the store as soon as ``ray.wait`` reports its
task finished. The records are those of the ``local`` backend: the same function runs the
same seeded episode, only in another process.

A job names its policy by a snapshot folder on the driver's disk, which a worker node
cannot read. So the driver reads each snapshot once, checks it against the job's sha256,
and puts its bytes in the object store (``ray.put``); the job goes to the task with its
content-addressed identity unchanged and the bytes' handle beside it, and each worker
process fetches those bytes once, checks the sha256 again, writes them to a folder of its
own in the Ray session's folder (removed with the session) and loads the policy from
there. A worker that computes another episode key than the driver's (an esdrl of another
version on that node) stops the run with an error naming both keys rather than filling
the store with records of other settings.

A private local Ray (no ``address``) ends with the driver however the driver ends: Ray's
GCS and raylet already die with it, and a reaper (:mod:`esdrl.experiments.ray_reaper`, a
stdlib script bound to the driver by a pipe) SIGKILLs the rest, the agents and workers Ray
would leave running for a minute after a SIGKILL, by a tag in their environment. Its
session folder lives under :func:`ray_temp_dir` (not ``/tmp/ray``, which a ``ray start``
of the user's may use) and is removed at shutdown, with that folder once empty; folders that
killed drivers left are removed by the reaper, and before the next start.

Ray is imported only here, and only when the backend is asked for: ``pip install
'esdrl[ray]'`` (the tested Ray in ``constraints.txt``). This module is not a scheduler of its
own: placement, the retry of a task whose worker died (one, then
:class:`~esdrl.experiments.jobs.WorkerDied`) and the cluster itself are Ray's.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

from esdrl.control import controller_spec
from esdrl.experiments.jobs import (
    EpisodeJob,
    PolicyRef,
    died,
    forget_env,
    policy_digest,
    policy_files,
    run_unit,
)
from esdrl.experiments.ray_reaper import TAG_VAR, remove_dead_sessions

__all__ = ["INSTALL_HINT", "BackendError", "ray_session", "ray_temp_dir", "remove_session",
           "require_ray", "run_on_ray"]

INSTALL_HINT = "pip install 'esdrl[ray]'"
_WAIT_S = 1.0  # ray.wait wakes this often, so Ctrl-C is seen within a second
_RETRIES = 1  # runs of a task after its worker died


class BackendError(ValueError):
    """Ray cannot run the episodes as set up: Ray missing, a cluster that cannot be joined,
    a node whose esdrl differs from the driver's. The message says which and what to do."""


def require_ray() -> Any:
    """The ``ray`` module, or a :class:`BackendError` that says how to install it."""
    try:
        import ray
    except ImportError:
        raise BackendError(f"backend 'ray' needs Ray, which is not installed: {INSTALL_HINT}"
                           ) from None
    return ray


# -- worker side ----------------------------------------------------------------------------
_COPIES: dict[str, str] = {}  # policy sha256 -> this process's copy of the snapshot
_COPY_DIR: Path | None = None


def _copy_dir(ray: Any) -> Path:
    """This worker's folder for policy copies, in the Ray session's folder on its node: it
    goes with the session (a private local Ray's is removed at shutdown), where a folder
    of its own would outlive the worker, which Ray ends with SIGKILL."""
    global _COPY_DIR
    if _COPY_DIR is None:
        ctx = ray.get_runtime_context()
        session = Path(ctx.get_temp_dir()) / ctx.get_session_name()
        _COPY_DIR = Path(tempfile.mkdtemp(prefix=f"esdrl-policies-{os.getpid()}-", dir=session))
    return _COPY_DIR


def _local_copy(ref: PolicyRef, files_ref: Any) -> PolicyRef:
    """``ref`` pointing at this worker's own copy of the snapshot (fetched once)."""
    if ref.sha256 not in _COPIES:
        import ray

        files: dict[str, bytes] = ray.get(files_ref)
        if policy_digest(files) != ref.sha256:
            raise ValueError(f"policy {ref.task}-{ref.sha256[:12]}: the bytes received do not "
                             "match its sha256")
        folder = _copy_dir(ray) / f"{ref.task}-{ref.sha256[:12]}"
        folder.mkdir(parents=True, exist_ok=True)
        for name, blob in files.items():
            (folder / name).write_bytes(blob)
        _COPIES[ref.sha256] = str(folder)
    return replace(ref, path=_COPIES[ref.sha256])


def _episode(unit: Sequence[EpisodeJob], policy_bytes: list[Any]) -> list[dict[str, Any]]:
    """The task: one runner unit (an episode, or the episodes of one fork key:
    :func:`~esdrl.experiments.jobs.run_unit`). ``policy_bytes`` is ``[handle]`` or ``[]``;
    the list keeps Ray from fetching the bytes for every task (a worker that has the policy
    skips the fetch). Every job of a unit runs the same policy."""
    if policy_bytes:
        unit = [replace(j, policy=_local_copy(j.policy, policy_bytes[0]))
                if j.policy is not None else j for j in unit]
    try:
        return run_unit(unit)
    except BaseException:  # ray.cancel lands here as KeyboardInterrupt, mid-episode
        forget_env(unit[0].env)  # this worker lives on: its next episode gets a fresh env
        raise


# -- driver side ----------------------------------------------------------------------------
def _check_reachable(address: str) -> None:
    """Fail at once when nothing listens at ``HOST:PORT`` (Ray itself retries for minutes)."""
    if address == "auto" or "://" in address:
        return  # Ray's own forms: the latest local cluster, Ray Client
    host, _, port = address.rpartition(":")  # checked by runner.RunOptions
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=10).close()
    except OSError as err:
        raise BackendError(f"address {address!r}: nothing answers there ({err}); is `ray start "
                           f"--head --port={port}` running on {host}?") from None


_REAPER: subprocess.Popen[bytes] | None = None  # the reaper of the Ray this process started


def ray_temp_dir() -> Path:
    """Where this user's private local Rays keep their session folders (short: Ray's
    sockets live there)."""
    return Path(tempfile.gettempdir()) / f"esdrl-ray-{os.getuid()}"


def _start_local(ray: Any, n_jobs: int, quiet: dict[str, Any]) -> None:
    """A private local Ray that ends with this process, a SIGKILL included: its processes
    carry a tag that :mod:`~esdrl.experiments.ray_reaper` (started first, bound to this
    process by a pipe) kills them by; its session folder lives in :func:`ray_temp_dir`,
    and the folders of drivers that are gone are removed before it starts."""
    global _REAPER
    temp = ray_temp_dir()
    temp.mkdir(parents=True, exist_ok=True)
    remove_dead_sessions(temp)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
    _REAPER = subprocess.Popen(
        [sys.executable, "-I", str(Path(__file__).with_name("ray_reaper.py")),
         str(os.getpid()), tag, str(temp)],
        stdin=subprocess.PIPE, start_new_session=True, close_fds=True)
    os.environ[TAG_VAR] = tag  # inherited by every process Ray starts now
    try:
        ray.init(address="local", num_cpus=n_jobs, _temp_dir=str(temp), **quiet)
    except BaseException:
        _stop_reaper()
        raise
    finally:
        del os.environ[TAG_VAR]


def _stop_reaper() -> None:
    """Let the reaper end what Ray left and wait for it (a few hundred ms at most)."""
    global _REAPER
    reaper, _REAPER = _REAPER, None
    if reaper is None:
        return
    assert reaper.stdin is not None
    reaper.stdin.close()
    try:
        reaper.wait(timeout=10)
    except subprocess.TimeoutExpired:  # pragma: no cover - the reaper only kills and exits
        reaper.kill()


def _shutdown(ray: Any) -> None:
    """Shut down the Ray this module started: its processes, then its session folder."""
    session = None
    if _REAPER is not None:
        try:
            session = Path(ray._private.worker.global_worker.node.get_session_dir_path())
        except AttributeError:  # pragma: no cover - a Ray without this private API
            session = None
    ray.shutdown()
    _stop_reaper()
    if session is not None and session.parent == ray_temp_dir():
        remove_session(session)


def remove_session(session: Path) -> None:
    """Remove a Ray session folder that ended, those of drivers that are gone beside it, and
    their folder if that leaves it empty (another run's Ray may still use it)."""
    shutil.rmtree(session, ignore_errors=True)
    remove_dead_sessions(session.parent)
    try:
        session.parent.rmdir()
    except OSError:  # not empty: another driver's session, or Ray's own files
        pass


def _connect(ray: Any, n_jobs: int, address: str | None) -> None:
    quiet = {"logging_level": logging.WARNING, "include_dashboard": False}
    if address is None:  # "local": a private instance even if a `ray start` one runs here
        _start_local(ray, n_jobs, quiet)
        return
    _check_reachable(address)
    try:
        ray.init(address=address, **quiet)
    except (ConnectionError, ValueError, RuntimeError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BackendError(f"address {address!r}: cannot join that Ray cluster ({first})"
                           ) from None


_SESSIONS = 0  # open ray_session blocks: a Ray started inside one lives until they end
_STARTED = False  # this module started (or joined) the Ray that is up now


@contextmanager
def _ray_up(n_jobs: int, address: str | None) -> Iterator[Any]:
    """Ray for one run: the caller's if already initialised (left running), else the
    cluster at ``address`` or a local instance with ``n_jobs`` CPUs, shut down after the run
    unless a :func:`ray_session` keeps it. Yields the ``ray`` module."""
    global _STARTED
    ray = require_ray()
    if not ray.is_initialized():
        _connect(ray, n_jobs, address)
        _STARTED = True
    try:
        yield ray
    finally:
        if _STARTED and _SESSIONS == 0:
            _shutdown(ray)
            _STARTED = False


@contextmanager
def ray_session() -> Iterator[None]:
    """Keep the Ray that the runs inside the block start up until the block ends (several
    ``execute`` calls, one Ray start). Starts nothing itself: a block whose episodes are all
    in the store never starts Ray."""
    global _SESSIONS, _STARTED
    require_ray()
    _SESSIONS += 1
    try:
        yield
    finally:
        _SESSIONS -= 1
        if _SESSIONS == 0 and _STARTED:
            import ray

            _shutdown(ray)
            _STARTED = False


def run_on_ray(
    todo: Sequence[Sequence[EpisodeJob]],
    keep: Callable[[dict[str, Any]], None],
    *,
    n_jobs: int,
    address: str | None = None,
    out_dir: Path = Path("."),
) -> None:
    """Run ``todo`` (the runner's units) as Ray tasks, ``n_jobs`` at a time, calling
    ``keep`` with each record as its unit finishes. Any exception (Ctrl-C included)
    cancels the outstanding tasks first. A task whose worker dies is run once more; a
    second death is :class:`~esdrl.experiments.jobs.WorkerDied` naming the unit's first
    episode and ``out_dir`` (the store that keeps the finished records).

    Uses the Ray the caller initialised, if any (and leaves it running); else joins
    ``address`` or starts a local instance with ``n_jobs`` CPUs, and shuts it down after
    (after the enclosing :func:`ray_session`, if any).
    """
    with _ray_up(n_jobs, address) as ray:
        _stream(ray, todo, keep, n_jobs, out_dir)


def _worker_lost(ray: Any) -> tuple[type[BaseException], ...]:
    """Ray's errors for a task whose process or node died (not the episode's own error)."""
    names = ("WorkerCrashedError", "NodeDiedError", "OutOfMemoryError", "LocalRayletDiedError")
    return tuple(c for n in names if (c := getattr(ray.exceptions, n, None)) is not None)


def _stream(ray: Any, todo: Sequence[Sequence[EpisodeJob]],
            keep: Callable[[dict[str, Any]], None], n_jobs: int, out_dir: Path) -> None:
    pending: dict[Any, list[str]] = {}  # task's result handle -> the keys it must return
    try:
        # A task whose worker dies (SIGKILL, out of memory, its node lost) runs once more;
        # a second death is WorkerDied (Ray's default is 3 retries, not 1 as on local).
        task = ray.remote(num_cpus=1, max_retries=_RETRIES)(_episode)
        jobs: dict[Any, EpisodeJob] = {}
        shipped: dict[str, Any] = {}  # policy sha256 -> handle of its bytes
        queue = iter(todo)
        more = True
        while True:
            while more and len(pending) < n_jobs:
                unit = next(queue, None)
                if unit is None:
                    more = False
                    break
                job = unit[0]
                payload = []
                if job.policy is not None and any(
                        controller_spec(j.controller).needs_policy for j in unit):
                    sha = job.policy.sha256
                    if sha not in shipped:
                        shipped[sha] = ray.put(policy_files(job.policy))
                    payload = [shipped[sha]]
                handle = task.remote(list(unit), payload)
                pending[handle], jobs[handle] = [j.key() for j in unit], job
            if not pending:
                break
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=_WAIT_S)
            for handle in ready:
                want, job = pending.pop(handle), jobs.pop(handle)
                try:
                    recs: list[dict[str, Any]] = ray.get(handle)
                except _worker_lost(ray) as err:
                    how = f"Ray: {type(err).__name__}"
                    raise died(job, how, out_dir) from None
                except ray.exceptions.RayTaskError as err:
                    if "failed to import on the worker" in str(err.cause):
                        raise BackendError(
                            "a Ray worker cannot import esdrl's ray backend: install this "
                            f"esdrl on every node ({INSTALL_HINT}, same version)") from err
                    # The episode's own error, as the local backend raises it (the CLI's
                    # one-line message); Ray's report with the worker's traceback is its cause.
                    if isinstance(err.cause, Exception):
                        raise err.cause from err
                    raise
                got = [r.get("key") for r in recs] if isinstance(recs, list) else [recs]
                if got != want:
                    raise BackendError(
                        f"a Ray worker returned episodes {got!r} for {want!r}: that node "
                        "runs another esdrl (install the same version on every node)")
                for rec in recs:
                    keep(rec)
    except BaseException:
        for handle in pending:
            ray.cancel(handle)
        raise
