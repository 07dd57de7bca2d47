"""Where episodes run: :func:`execute` hands jobs to a backend and their records to the store.

:func:`execute` runs the jobs not yet in ``DIR/episodes.jsonl`` (the store,
:mod:`esdrl.experiments.store`: a rerun with the same jobs resumes, losing at most the
episodes in flight), longest first, and returns every job's record in the jobs' order. How
it runs them is one :class:`RunOptions`, which every recipe's config embeds (``reproduce``,
``atlas``, ``sweep``; :class:`~esdrl.experiments.recipe.RecipeConfig`): how many episodes at
once, on which backend, with a progress bar or not. What a run is (its seeds, its horizons)
is the recipe's, in the jobs it hands over.

The *backend* (``RunOptions.backend`` and ``address``; the CLI's ``--backend`` and
``--address``) decides where the episodes run; the store, the resume and the progress bar
are the same on every backend, and so is each episode's record (same seeds, same results):

* ``local`` (the default, no extra dependency): the driver itself with ``jobs=1``, else a
  pool of ``jobs`` spawned worker processes. Workers load each policy and build each env
  once, start without torch (policies load and act in numpy; one torch thread if a
  plugin imports it) and ignore SIGINT: Ctrl-C reaches the driver
  alone, which stops with every finished episode kept. A worker ends with its driver, a
  SIGKILL of the driver included (:func:`esdrl.storage.lifetime.die_with_parent`). A
  worker that dies (SIGKILL, the out-of-memory killer) is noticed at once: its episode
  runs again on a fresh worker, and if that one dies too the run stops with
  :class:`WorkerDied`, one line naming the episode, every finished record kept.
* ``ray`` (``pip install 'esdrl[ray]'``; :mod:`esdrl.experiments.ray_backend`): each
  episode is a Ray task (``num_cpus=1``), at most ``jobs`` in flight, each record
  written to the store as its task finishes (``ray.wait``). Without ``address`` a private
  local Ray instance with ``num_cpus=jobs`` is started and shut down afterwards; with
  ``address`` (``HOST:PORT`` of a ``ray start --head``) the driver joins that cluster; a
  Ray already initialised by the caller is used as it is and left running. A policy
  snapshot travels to the workers by value (its bytes, ``ray.put`` once per policy,
  checked against its sha256 on both ends), never as a driver path, so worker nodes need
  esdrl installed but none of the driver's files. Ctrl-C cancels the outstanding tasks
  (``ray.cancel``) and keeps every finished episode, as on ``local``. A task whose worker
  dies is retried once by Ray; a second death is :class:`WorkerDied`, as on ``local``.
  A recipe that calls
  ``execute`` several times wraps the calls in :func:`backend_session`, so Ray starts once.

What a job is and what its record holds: :mod:`esdrl.experiments.jobs`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from esdrl.experiments.jobs import (
    EpisodeJob,
    WorkerDied,
    died,
    fork_key,
    init_worker,
    run_unit,
)
from esdrl.experiments.store import appender, read_store

__all__ = [
    "BACKENDS",
    "RunOptions",
    "WorkerDied",
    "backend_session",
    "execute",
    "units",
]

BACKENDS = ("local", "ray")
_JOIN_S = 2.0  # how long an idle worker gets to exit before it is terminated


@dataclass(frozen=True)
class RunOptions:
    """How a recipe's episodes run: the options every recipe shares.

    Validated at construction, the one place the backend is checked (an error names the
    field and the value). ``address`` is a machine's, like an absolute path: :meth:`to_dict`
    (what ``run.json`` records) leaves it out.
    """

    jobs: int = 1
    """Episodes at once (worker processes, or Ray tasks); the sweep: worker processes
    sharing its studies."""
    backend: str = "local"
    """Where the episodes run: ``local`` (worker processes) or ``ray`` (Ray tasks)."""
    address: str | None = None
    """Ray cluster to join (``HOST:PORT``; backend ``ray`` only)."""
    progress: bool = True
    """Show a progress bar."""
    share_prefix: bool = True
    """Run the controllers of one (env, seed, policy) together, each forking from the
    policy's episode where it departs from it (:mod:`esdrl.experiments.prefix`; same
    records, fewer steps); False: every episode from reset (the CLI's
    ``--no-share-prefix``)."""

    def __post_init__(self) -> None:
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs!r}")
        if not isinstance(self.share_prefix, bool):
            raise ValueError(f"share_prefix must be true or false, got {self.share_prefix!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if (address := self.address) is None:
            return
        if self.backend != "ray":
            raise ValueError(f"address {address!r} joins a Ray cluster: it needs backend 'ray' "
                             f"(got backend {self.backend!r})")
        host, sep, port = address.rpartition(":")
        if address != "auto" and "://" not in address and not (
                sep and host and port.isdigit() and 0 < int(port) < 65536):
            raise ValueError(f"address must be HOST:PORT of a Ray head (e.g. 10.0.0.1:6379), "
                             f"got {address!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        del d["address"]  # a machine's, like an absolute path
        del d["share_prefix"]  # how, not what: the records are the same (the atlas's run.json
        # says it beside its costs)
        return d


@contextmanager
def backend_session(options: RunOptions) -> Iterator[None]:
    """Keep the options' backend up across several :func:`execute` calls: on ``ray``, the
    Ray that the first call with work starts (or joins) stays up until the block ends,
    instead of one start per call. Nothing on ``local``."""
    if options.backend != "ray":
        yield
        return
    from esdrl.experiments.ray_backend import ray_session

    with ray_session():
        yield


def _progress(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="ep", desc=desc, disable=not enabled, smoothing=0.05)


Unit = tuple[EpisodeJob, ...]


def units(todo: Sequence[EpisodeJob], share_prefix: bool = True) -> list[Unit]:
    """What a worker runs at once: the jobs of one :func:`~esdrl.experiments.jobs.fork_key`
    together (``share_prefix``), every other job alone; longest episodes first, jobs in
    ``todo``'s order within a unit."""
    groups: dict[str, list[EpisodeJob]] = {}
    out: list[list[EpisodeJob]] = []
    for j in todo:
        k = fork_key(j) if share_prefix else None
        if k is None:
            out.append([j])
        elif k in groups:
            groups[k].append(j)
        else:
            groups[k] = [j]
            out.append(groups[k])
    return sorted((tuple(u) for u in out), key=lambda u: -u[0].env.horizon)


def execute(
    jobs: Sequence[EpisodeJob],
    out_dir: Path,
    options: RunOptions | None = None,
    *,
    desc: str = "episodes",
    on_record: Callable[[dict[str, Any]], None] | None = None,
    on_start: Callable[[int], None] | None = None,
) -> tuple[list[dict[str, Any]], int]:
    """Run the jobs not yet in ``out_dir/episodes.jsonl``; return (records of all jobs, new).

    ``on_start``, if given, is called once with the number of jobs the store already holds,
    before any job runs (a recipe's announcement, without a second read of the store).

    Records come back in the order of ``jobs``; the longest episodes are started first.
    ``options.jobs`` episodes run at once: spawned worker processes on ``backend="local"``,
    Ray tasks on ``backend="ray"`` (a Ray cluster at ``address``, else a local Ray instance
    with ``jobs`` CPUs; see the module docstring); default ``RunOptions()``.
    """
    options = options or RunOptions()
    n_jobs, backend = options.jobs, options.backend
    if backend == "ray":
        from esdrl.experiments.ray_backend import require_ray

        require_ray()  # before any work: a missing extra is one clear error
    done = read_store(out_dir)
    keys = [j.key() for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("duplicate episode jobs (same experiment/variant/controller/seed)")
    todo = [j for j, k in zip(jobs, keys, strict=True) if k not in done]
    work = units(todo, options.share_prefix)
    if on_start is not None:
        on_start(len(jobs) - len(todo))
    bar = _progress(len(todo), options.progress, desc)
    with appender(out_dir, repair=bool(todo)) as append:

        def keep(rec: dict[str, Any]) -> None:
            append(rec)
            done[rec["key"]] = rec
            bar.update(1)
            if on_record is not None:
                on_record(rec)

        try:
            if backend == "ray":
                if work:
                    from esdrl.experiments.ray_backend import run_on_ray

                    run_on_ray(work, keep, n_jobs=n_jobs, address=options.address,
                               out_dir=out_dir)
            elif n_jobs == 1 or len(work) <= 1:
                for unit in work:
                    for rec in run_unit(unit):
                        keep(rec)
            else:
                _run_pool(work, keep, min(n_jobs, len(work)), out_dir)
        finally:
            bar.close()
    return [done[k] for k in keys], len(todo)


def _how(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        return f"killed by {name}" + (", out of memory?" if name == "SIGKILL" else "")
    return f"exit code {exitcode}"


def _worker_main(conn: Connection, driver: int) -> None:
    """A pool worker: run each unit the driver sends, send back its records or its error;
    end when the driver closes the pipe (or dies: :func:`init_worker`)."""
    init_worker(driver)
    while True:
        try:
            unit = conn.recv()
        except (EOFError, OSError):
            return
        try:
            msg: tuple[str, Any] = ("ok", run_unit(unit))
        except Exception as err:  # the driver raises it, as for an episode run in-process
            msg = ("error", err)
        try:
            conn.send(msg)
        except (pickle.PicklingError, TypeError, AttributeError):  # an unpicklable error
            conn.send(("error", RuntimeError(f"{type(msg[1]).__name__}: {msg[1]}")))


@dataclass
class _Worker:
    proc: Any
    conn: Connection
    job: Unit | None = None


def _run_pool(todo: Sequence[Unit], keep: Callable[[dict[str, Any]], None],
              n_workers: int, out_dir: Path) -> None:
    """Run ``todo`` on ``n_workers`` spawned processes, one unit at a time each, in
    order, calling ``keep`` with each record as its unit returns.

    A worker that dies (its pipe closes) is noticed at once: its unit goes back to the
    front of the queue, for a fresh worker; a unit whose worker dies a second time
    stops the run with :class:`WorkerDied` naming its first episode (the finished records
    are kept by ``keep``).
    Any exit (an episode's error, Ctrl-C) ends every worker.
    """
    ctx = mp.get_context("spawn")
    queue = deque(todo)
    tries: dict[str, int] = {}
    workers: list[_Worker] = []

    def start() -> _Worker:
        mine, theirs = ctx.Pipe(duplex=True)
        # SIGINT blocked while the child starts, so a Ctrl-C cannot kill it before it
        # ignores SIGINT (init_worker); the mask survives spawn's fork and exec.
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            proc = ctx.Process(target=_worker_main, args=(theirs, os.getpid()),
                               name="esdrl-episodes", daemon=True)
            proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        theirs.close()
        return _Worker(proc, mine)

    def give(w: _Worker) -> None:
        w.job = queue.popleft() if queue else None
        if w.job is not None:
            try:
                w.conn.send(w.job)
            except OSError:  # died idle; seen as dead by the wait below
                pass

    try:
        for _ in range(n_workers):
            workers.append(start())
            give(workers[-1])
        while any(w.job is not None for w in workers):
            busy = [w for w in workers if w.job is not None]
            ready = wait([w.conn for w in busy])
            for w in busy:
                if w.conn not in ready:
                    continue
                assert w.job is not None
                try:
                    kind, payload = w.conn.recv()
                except (EOFError, OSError):  # the worker died mid-episode
                    w.proc.join()
                    unit, key = w.job, w.job[0].key()
                    tries[key] = tries.get(key, 0) + 1
                    if tries[key] >= 2:
                        raise died(unit[0], _how(w.proc.exitcode), out_dir) from None
                    w.conn.close()
                    workers.remove(w)
                    queue.appendleft(unit)
                    fresh = start()
                    workers.append(fresh)
                    give(fresh)
                    continue
                if kind == "error":
                    raise payload
                for rec in payload:
                    keep(rec)
                give(w)
    finally:
        for w in workers:
            w.conn.close()  # an idle worker's recv ends: it returns
        for w in workers:
            w.proc.join(timeout=_JOIN_S)
            if w.proc.is_alive():  # mid-episode: no need to wait for it
                w.proc.terminate()
                w.proc.join()
