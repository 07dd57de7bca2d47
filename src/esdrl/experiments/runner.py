"""Run experiment episodes, in worker processes if asked, resumably.

Every finished episode is appended at once, as one JSON line, to ``DIR/episodes.jsonl``.
A rerun with the same arguments reads that file first and skips every episode whose key
(experiment, variant, controller, seed, config hash) is already there, so an interrupted
run loses at most the episodes in flight. The config hash covers everything that can change
an episode's outcome or its metrics: env spec and horizon, controller, ES parameters and
settings version, re-acquisition debounce, the metrics' version and the policy's weights
(sha256 of a snapshot copied into ``DIR/policies/``, so a policy re-exported by a training
run mid-way cannot mix in).

Each record carries ``sha256``, the checksum of the rest of the record; reading the store
checks it, so an edited or damaged record raises :class:`StoreError` naming the file and
line instead of being used (records written before checksums existed have none and are
read as they are). A torn last line (a write cut short by a kill or a full disk) is
dropped before the next record is appended, so it cannot swallow that record.

Where the episodes run is the *backend* (``execute(..., backend=, address=)``; the CLI's
``--backend`` and ``--address``); the store, the resume and the progress bar are the same on
every backend, and so is each episode's record (same seeds, same results):

* ``local`` (the default, no extra dependency): the driver itself with ``n_jobs=1``, else a
  pool of ``n_jobs`` spawned worker processes. Workers load each policy and build each env
  once, run with ``torch.set_num_threads(1)`` and ignore SIGINT: Ctrl-C reaches the driver
  alone, which stops with every finished episode kept.
* ``ray`` (``pip install 'esdrl[ray]'``; :mod:`esdrl.experiments.ray_backend`): each
  episode is a Ray task (``num_cpus=1``), at most ``n_jobs`` in flight, each record
  written to the store as its task finishes (``ray.wait``). Without ``address`` a private
  local Ray instance with ``num_cpus=n_jobs`` is started and shut down afterwards; with
  ``address`` (``HOST:PORT`` of a ``ray start --head``) the driver joins that cluster; a
  Ray already initialised by the caller is used as it is and left running. A policy
  snapshot travels to the workers by value (its bytes, ``ray.put`` once per policy,
  checked against its sha256 on both ends), never as a driver path, so worker nodes need
  esdrl installed but none of the driver's files. Ctrl-C cancels the outstanding tasks
  (``ray.cancel``) and keeps every finished episode, as on ``local``. A recipe that calls
  ``execute`` several times wraps the calls in :func:`backend_session`, so Ray starts once.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import signal
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from esdrl.control import (
    CONTROLLERS,
    ControllerParams,
    controller_spec,
    make_controller,
    switch_signal,
)
from esdrl.control.base import PolicyFn
from esdrl.experiments.episode import EnvSpec, make_env, run_episode
from esdrl.experiments.metrics import METRICS_VERSION, episode_metrics

__all__ = [
    "BACKENDS",
    "EPISODES_FILE",
    "EpisodeJob",
    "PolicyRef",
    "StoreError",
    "backend_session",
    "check_backend",
    "check_run_size",
    "execute",
    "forget_env",
    "policy_digest",
    "policy_files",
    "read_jsonl",
    "run_job",
    "snapshot_policy",
]

EPISODES_FILE = "episodes.jsonl"
BACKENDS = ("local", "ray")
_MAX_SERIES = 500  # d2(t) and paths are kept at most this many points per episode


@dataclass(frozen=True)
class PolicyRef:
    """A policy snapshot: where it is, its weights' sha256 and its training epochs."""

    task: str
    path: str
    sha256: str
    epochs: int | None = None
    source: str = ""

    def to_dict(self) -> dict[str, Any]:
        """What identifies the policy in an episode's config: its content, not its path."""
        return {"task": self.task, "sha256": self.sha256, "epochs": self.epochs}


SB3_ZIP = "sb3.zip"  # a Stable-Baselines3 model inside a snapshot (esdrl.rl.sb3)
_WEIGHTS, _META = "policy.safetensors", "policy.json"


def policy_digest(files: Mapping[str, bytes]) -> str:
    """A snapshot's identity: sha256 of the SB3 zip, or of the weights then the metadata."""
    if SB3_ZIP in files:
        return hashlib.sha256(files[SB3_ZIP]).hexdigest()
    return hashlib.sha256(files[_WEIGHTS] + files[_META]).hexdigest()


def policy_files(ref: PolicyRef) -> dict[str, bytes]:
    """The files of the snapshot ``ref`` names, by name, checked against ``ref.sha256``.

    What a backend ships to machines that cannot read the driver's folder.
    """
    folder = Path(ref.path)
    names = [SB3_ZIP] if (folder / SB3_ZIP).is_file() else [_WEIGHTS, _META]
    files = {n: (folder / n).read_bytes() for n in names}
    if policy_digest(files) != ref.sha256:
        raise ValueError(f"policy snapshot {folder}: its files do not match sha256 "
                         f"{ref.sha256[:12]}... (changed since it was snapshotted); delete the "
                         "folder to snapshot the policy again")
    return files


def snapshot_policy(task: str, src: str | Path, into: Path) -> PolicyRef:
    """Copy the policy in ``src`` (a policy folder or an SB3 ``.zip``) to
    ``into/<task>-<sha12>/`` and describe it."""
    src = Path(src)
    if src.is_file():  # an SB3 zip: its bytes are the identity
        zbytes = src.read_bytes()
        sha = policy_digest({SB3_ZIP: zbytes})
        dst = into / f"{task}-{sha[:12]}"
        if not (dst / SB3_ZIP).is_file():
            dst.mkdir(parents=True, exist_ok=True)
            (dst / SB3_ZIP).write_bytes(zbytes)
        return PolicyRef(task=task, path=str(dst), sha256=sha, source=str(src))
    weights, meta = src / _WEIGHTS, src / _META
    if not (weights.is_file() and meta.is_file()):
        raise FileNotFoundError(f"no policy (policy.json + policy.safetensors) in {src}")
    # Read both files once: a training run may re-export them while we copy.
    wbytes, mbytes = weights.read_bytes(), meta.read_bytes()
    sha = policy_digest({_WEIGHTS: wbytes, _META: mbytes})
    dst = into / f"{task}-{sha[:12]}"
    if not (dst / _META).is_file():
        dst.mkdir(parents=True, exist_ok=True)
        (dst / _WEIGHTS).write_bytes(wbytes)
        (dst / _META).write_bytes(mbytes)
    try:
        epochs = json.loads(mbytes).get("epochs")
    except json.JSONDecodeError:
        epochs = None
    return PolicyRef(task=task, path=str(dst), sha256=sha,
                     epochs=int(epochs) if epochs is not None else None, source=str(src))


@dataclass(frozen=True)
class EpisodeJob:
    """Everything one episode needs; picklable for worker processes."""

    experiment: str
    variant: str
    task: str
    env: EnvSpec
    controller: str
    seed: int
    params: ControllerParams | None
    reacquire_after: int | None
    policy: PolicyRef | None
    settings_version: str
    keep_paths: bool = False
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ValueError(f"controller must be one of {CONTROLLERS}, got {self.controller!r}")
        spec = controller_spec(self.controller)
        if spec.needs_policy and self.policy is None:
            raise ValueError(f"controller {self.controller!r} needs a policy")
        if spec.params_type is not None and not isinstance(self.params, spec.params_type):
            raise ValueError(f"controller {self.controller!r} needs ES params of type "
                             f"{spec.params_type.__name__}, got {self.params!r}")

    def config(self) -> dict[str, Any]:
        """The full config of the episode (what the hash covers), JSON-serialisable."""
        spec = controller_spec(self.controller)
        uses_es = spec.params_type is not None
        return {
            "experiment": self.experiment,
            "variant": self.variant,
            "task": self.task,
            "env": self.env.to_dict(),
            "controller": self.controller,
            "es": self.params.to_dict() if uses_es and self.params is not None else None,
            "es_settings_version": self.settings_version if uses_es else None,
            "reacquire_after": self.reacquire_after
            if self.controller == "es-drl-reacquire" else None,
            "switch_signal": switch_signal(self.task),
            "metrics_version": METRICS_VERSION,
            "policy": self.policy.to_dict() if spec.needs_policy and self.policy else None,
            **dict(self.extra),
        }

    def config_hash(self) -> str:
        blob = json.dumps(self.config(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def key(self) -> str:
        return f"{self.experiment}|{self.variant}|{self.controller}|{self.seed}|" + (
            self.config_hash()
        )


# -- worker side ----------------------------------------------------------------------------
_POLICIES: dict[str, PolicyFn] = {}
_ENVS: dict[str, Any] = {}
_INITIALISED = False


def _init_worker() -> None:
    global _INITIALISED
    if _INITIALISED:
        return
    import torch

    torch.set_num_threads(1)
    if mp.parent_process() is not None:  # a pool worker: Ctrl-C is the driver's to handle
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _INITIALISED = True


def _policy(ref: PolicyRef) -> PolicyFn:
    if ref.path not in _POLICIES:
        from esdrl.envs import TASKS
        from esdrl.rl import load_policy, policy_from_sb3

        zip_path = Path(ref.path) / SB3_ZIP
        _POLICIES[ref.path] = (policy_from_sb3(zip_path, task=ref.task) if zip_path.is_file()
                               else load_policy(ref.path, env_id=TASKS[ref.task]))
    return _POLICIES[ref.path]


def _env(spec: EnvSpec) -> Any:
    key = json.dumps(spec.to_dict(), sort_keys=True)
    if key not in _ENVS:
        _ENVS[key] = make_env(spec)
    return _ENVS[key]


def forget_env(spec: EnvSpec) -> None:
    """Drop this process's cached env of ``spec`` (one an interrupted episode left mid-way),
    so the next episode on it starts from a freshly built env."""
    env = _ENVS.pop(json.dumps(spec.to_dict(), sort_keys=True), None)
    if env is not None:
        env.close()


def _clean(v: Any) -> Any:
    """JSON-safe: non-finite floats become None, numpy scalars Python ones."""
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        f = float(v)
        return f if math.isfinite(f) else None
    return v


def _series(x: np.ndarray[Any, Any], stride: int, digits: int = 4) -> list[Any]:
    out: list[Any] = np.round(x[::stride], digits).tolist()
    return out


def run_job(job: EpisodeJob) -> dict[str, Any]:
    """Run one episode and return its record (metrics, config, d2 series, paths)."""
    _init_worker()
    t0 = time.perf_counter()
    spec = controller_spec(job.controller)
    policy = _policy(job.policy) if spec.needs_policy and job.policy else None
    ctrl = make_controller(
        job.controller, task=job.task, policy=policy, params=job.params,
        reacquire_after=job.reacquire_after if job.reacquire_after is not None else 0,
    )
    trace = run_episode(
        _env(job.env), ctrl, seed=job.seed, horizon=job.env.horizon,
        signal_key=switch_signal(job.task), has_switch=spec.has_switch,
        keep_paths=job.keep_paths,
    )
    metrics = {k: _clean(v) for k, v in episode_metrics(trace.trajectory).items()}
    # From the horizon, not the length: episodes cut short share the stride of full ones.
    stride = max(1, math.ceil((job.env.horizon + 1) / _MAX_SERIES))
    rec: dict[str, Any] = {
        "key": job.key(),
        "experiment": job.experiment,
        "variant": job.variant,
        "task": job.task,
        "controller": job.controller,
        "seed": job.seed,
        "config_hash": job.config_hash(),
        **metrics,
        "unstable": trace.unstable,
        "wall_s": round(time.perf_counter() - t0, 4),
        "config": job.config(),
        "series_stride": stride,
        "d2_series": _series(trace.trajectory.d2, stride),
    }
    if job.keep_paths and trace.block is not None and trace.goal is not None:
        rec["paths"] = {
            "block": _series(trace.block, stride),
            "goal": _series(trace.goal, stride),
            "gripper": _series(trace.gripper, stride) if trace.gripper is not None else None,
            "beta": trace.trajectory.beta[::stride].tolist(),
        }
    return rec


# -- driver side ----------------------------------------------------------------------------
class StoreError(ValueError):
    """A record of the results store is damaged or was edited."""


def record_sha256(rec: dict[str, Any]) -> str:
    """Checksum of a record: sha256 of its canonical JSON without the ``sha256`` field."""
    body = {k: v for k, v in rec.items() if k != "sha256"}
    blob = json.dumps(body, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()



def check_run_size(jobs: int, seeds: int | None, max_horizon: int | None) -> None:
    """The size options every recipe on this layer takes (reproduce, atlas), validated once."""
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs!r}")
    if seeds is not None and seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds!r}")
    if max_horizon is not None and max_horizon < 1:
        raise ValueError(f"max_horizon must be >= 1, got {max_horizon!r}")


def check_backend(backend: str, address: str | None) -> None:
    """The backend options (``--backend``, ``--address``), validated once."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if address is not None:
        if backend != "ray":
            raise ValueError(f"address {address!r} is a Ray cluster's; it needs backend "
                             f"'ray', got backend {backend!r}")
        host, sep, port = address.rpartition(":")
        if address != "auto" and "://" not in address and not (
                sep and host and port.isdigit() and 0 < int(port) < 65536):
            raise ValueError(f"address must be HOST:PORT of a Ray head (e.g. 10.0.0.1:6379), "
                             f"got {address!r}")


@contextmanager
def backend_session(backend: str) -> Iterator[None]:
    """Keep a backend up across several :func:`execute` calls: on ``ray``, the Ray that the
    first call with work starts (or joins) stays up until the block ends, instead of one
    start per call. Nothing on ``local``."""
    check_backend(backend, None)
    if backend != "ray":
        yield
        return
    from esdrl.experiments.ray_backend import ray_session

    with ray_session():
        yield


def read_jsonl(path: Path) -> Iterator[dict[str, Any]]:
    """The records of a store, each checked against its ``sha256`` (then dropped).

    An unterminated last line (a write cut short) is skipped; any other line that is not a
    record, or a record whose checksum does not match, raises :class:`StoreError` naming
    ``path`` and the line.
    """
    if not path.is_file():
        return
    with path.open("rb") as f:
        data = f.read()
    lines = data.split(b"\n")
    for i, raw in enumerate(lines, 1):
        torn = i == len(lines)  # after the last newline: complete lines end in "\n"
        if not raw.strip():
            continue
        try:
            rec = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            if torn:
                continue
            raise StoreError(
                f"{path}:{i}: not a JSON record; delete the line to recompute it"
            ) from None
        if not (isinstance(rec, dict) and isinstance(rec.get("key"), str)):
            if torn:
                continue
            raise StoreError(f"{path}:{i}: not an episode record (no 'key')")
        sha = rec.pop("sha256", None)
        if sha is not None and sha != record_sha256(rec):
            raise StoreError(
                f"{path}:{i}: record {rec['key']!r} does not match its sha256 (edited or "
                "corrupt); delete the line to recompute it"
            )
        yield rec


def _drop_torn_tail(path: Path) -> None:
    """Cut an unterminated last line, so the next append starts on a line of its own."""
    if not path.is_file():
        return
    with path.open("rb+") as f:
        size = f.seek(0, os.SEEK_END)
        if size == 0:
            return
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return
        # Scan back to the last newline (records are at most a few hundred kB).
        pos = size
        while pos > 0:
            step = min(1 << 16, pos)
            f.seek(pos - step)
            chunk = f.read(step)
            nl = chunk.rfind(b"\n")
            if nl >= 0:
                f.truncate(pos - step + nl + 1)
                return
            pos -= step
        f.truncate(0)


def _progress(total: int, enabled: bool, desc: str) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="ep", desc=desc, disable=not enabled, smoothing=0.05)


def execute(
    jobs: Sequence[EpisodeJob],
    out_dir: Path,
    *,
    n_jobs: int = 1,
    progress: bool = True,
    desc: str = "episodes",
    on_record: Callable[[dict[str, Any]], None] | None = None,
    backend: str = "local",
    address: str | None = None,
) -> tuple[list[dict[str, Any]], int]:
    """Run the jobs not yet in ``out_dir/episodes.jsonl``; return (records of all jobs, new).

    Records come back in the order of ``jobs``; the longest episodes are started first.
    ``n_jobs`` episodes run at once: spawned worker processes on ``backend="local"``, Ray
    tasks on ``backend="ray"`` (a Ray cluster at ``address``, else a local Ray instance
    with ``n_jobs`` CPUs; see the module docstring).
    """
    if n_jobs < 1:
        raise ValueError(f"n_jobs must be >= 1, got {n_jobs!r}")
    check_backend(backend, address)
    if backend == "ray":
        from esdrl.experiments.ray_backend import require_ray

        require_ray()  # before any work: a missing extra is one clear error
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / EPISODES_FILE
    done = {r["key"]: r for r in read_jsonl(path)}
    keys = [j.key() for j in jobs]
    if len(set(keys)) != len(keys):
        raise ValueError("duplicate episode jobs (same experiment/variant/controller/seed)")
    todo = sorted((j for j, k in zip(jobs, keys, strict=True) if k not in done),
                  key=lambda j: -j.env.horizon)
    bar = _progress(len(todo), progress, desc)
    if todo:
        _drop_torn_tail(path)
    with path.open("a") as f:

        def keep(rec: dict[str, Any]) -> None:
            line = json.dumps({**rec, "sha256": record_sha256(rec)}, separators=(",", ":"))
            f.write(line + "\n")
            f.flush()
            done[rec["key"]] = rec
            bar.update(1)
            if on_record is not None:
                on_record(rec)

        try:
            if backend == "ray":
                if todo:
                    from esdrl.experiments.ray_backend import run_on_ray

                    run_on_ray(todo, keep, n_jobs=n_jobs, address=address)
            elif n_jobs == 1 or len(todo) <= 1:
                for job in todo:
                    keep(run_job(job))
            else:
                ctx = mp.get_context("spawn")
                with ctx.Pool(min(n_jobs, len(todo)), initializer=_init_worker) as pool:
                    for rec in _unordered(pool, todo):
                        keep(rec)
        finally:
            bar.close()
    return [done[k] for k in keys], len(todo)


def _unordered(pool: Any, jobs: Iterable[EpisodeJob]) -> Iterator[dict[str, Any]]:
    it: Iterator[dict[str, Any]] = pool.imap_unordered(run_job, list(jobs), chunksize=1)
    yield from it

