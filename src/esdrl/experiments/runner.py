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
  SIGKILL of the driver included (:func:`esdrl.storage.lifetime.die_with_parent`).
* ``ray`` (``pip install 'esdrl[ray]'``; :mod:`esdrl.experiments.ray_backend`): each
  episode is a Ray task (``num_cpus=1``), at most ``jobs`` in flight, each record
  written to the store as its task finishes (``ray.wait``). Without ``address`` a private
  local Ray instance with ``num_cpus=jobs`` is started and shut down afterwards; with
  ``address`` (``HOST:PORT`` of a ``ray start --head``) the driver joins that cluster; a
  Ray already initialised by the caller is used as it is and left running. A policy
  snapshot travels to the workers by value (its bytes, ``ray.put`` once per policy,
  checked against its sha256 on both ends), never as a driver path, so worker nodes need
  esdrl installed but none of the driver's files. Ctrl-C cancels the outstanding tasks
  (``ray.cancel``) and keeps every finished episode, as on ``local``. A recipe that calls
  ``execute`` several times wraps the calls in :func:`backend_session`, so Ray starts once.

What a job is and what its record holds: :mod:`esdrl.experiments.jobs`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from esdrl.experiments.jobs import EpisodeJob, init_worker, run_job
from esdrl.experiments.store import appender, read_store

__all__ = [
    "BACKENDS",
    "RunOptions",
    "backend_session",
    "execute",
]

BACKENDS = ("local", "ray")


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

    def __post_init__(self) -> None:
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs!r}")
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
    todo = sorted((j for j, k in zip(jobs, keys, strict=True) if k not in done),
                  key=lambda j: -j.env.horizon)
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
                if todo:
                    from esdrl.experiments.ray_backend import run_on_ray

                    run_on_ray(todo, keep, n_jobs=n_jobs, address=options.address)
            elif n_jobs == 1 or len(todo) <= 1:
                for job in todo:
                    keep(run_job(job))
            else:
                ctx = mp.get_context("spawn")
                with ctx.Pool(min(n_jobs, len(todo)), initializer=init_worker,
                              initargs=(os.getpid(),)) as pool:
                    for rec in _unordered(pool, todo):
                        keep(rec)
        finally:
            bar.close()
    return [done[k] for k in keys], len(todo)


def _unordered(pool: Any, jobs: Iterable[EpisodeJob]) -> Iterator[dict[str, Any]]:
    it: Iterator[dict[str, Any]] = pool.imap_unordered(run_job, list(jobs), chunksize=1)
    yield from it
