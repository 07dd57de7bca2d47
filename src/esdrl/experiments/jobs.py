"""What an episode is: the job that names it, the policy snapshot it runs, and running it.

An :class:`EpisodeJob` is plain, picklable data: experiment, variant, task, env spec,
controller, seed, ES parameters, re-acquisition debounce, policy and settings version. Its
:meth:`~EpisodeJob.config` is everything that can change the episode's outcome or its
metrics (env spec and horizon, controller and its revision, ES parameters, debounce, the
metrics' version, the policy's weights and forward pass, and the revision or source digest
of every plugin's code it runs: env, wrappers, controller), and its key (experiment,
variant, controller, seed, hash of that config) is what the store resumes by. The settings
version is not in it: an episode is its own setting, so a new settings version recomputes
exactly the episodes whose setting changed (the version labels the run, in ``run.json``).

A policy enters a job as a :class:`PolicyRef`: a snapshot copied into ``DIR/policies/``
and named by the sha256 of its files (:func:`snapshot_policy`), so a policy re-exported by
a training run mid-way cannot mix in, and a backend can ship the bytes to machines that
cannot read the driver's folder (:func:`policy_files`).

:func:`run_job` runs one job in the calling process and returns its record; a worker
process keeps each policy and env it has loaded (:func:`forget_env` drops a spoiled env).
Where jobs run, and where records go, is not this module's business:
:mod:`esdrl.experiments.runner` and :mod:`esdrl.experiments.store`.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import signal
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from esdrl.control import (
    REGISTRY,
    ControllerParams,
    ControllerSpec,
    controller_spec,
    info_needs,
    make_controller,
    switch_signal,
)
from esdrl.control.base import PolicyFn
from esdrl.experiments.episode import EnvSpec, EpisodeTrace, make_env, run_episode
from esdrl.experiments.metrics import METRICS_VERSION, episode_metrics
from esdrl.storage import atomic
from esdrl.storage.lifetime import die_with_parent

__all__ = [
    "LOADER_FILE",
    "SB3_ZIP",
    "EpisodeJob",
    "PolicyRef",
    "WorkerDied",
    "episode_key",
    "forget_env",
    "fork_key",
    "hash_config",
    "init_worker",
    "policy_digest",
    "policy_files",
    "read_policy_folder",
    "rekeyed",
    "run_group",
    "run_job",
    "run_unit",
    "snapshot_policy",
]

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
#: A policy a registered loader makes from its argument (``module:function``, a plugin's):
#: JSON naming the loader, the argument and digests of the code and file behind it
#: (:func:`esdrl.experiments.policies.snapshot_policy_arg`).
LOADER_FILE = "policy-loader.json"
_WEIGHTS, _META = "policy.safetensors", "policy.json"


def policy_digest(files: Mapping[str, bytes]) -> str:
    """A snapshot's identity: sha256 of the SB3 zip, of the loader record, or of the
    weights then the metadata."""
    for single in (SB3_ZIP, LOADER_FILE):
        if single in files:
            return hashlib.sha256(files[single]).hexdigest()
    return hashlib.sha256(files[_WEIGHTS] + files[_META]).hexdigest()


def read_policy_folder(folder: Path) -> dict[str, bytes]:
    """The files that identify the policy in ``folder`` (a policy folder, or a snapshot
    holding an SB3 zip or a loader record), by name: what :func:`policy_digest` hashes."""
    names = next(([n] for n in (SB3_ZIP, LOADER_FILE) if (folder / n).is_file()),
                 [_WEIGHTS, _META])
    return {n: (folder / n).read_bytes() for n in names}


def policy_files(ref: PolicyRef) -> dict[str, bytes]:
    """The files of the snapshot ``ref`` names, by name, checked against ``ref.sha256``.

    What a backend ships to machines that cannot read the driver's folder.
    """
    folder = Path(ref.path)
    files = read_policy_folder(folder)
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
            atomic.write_file(dst / SB3_ZIP, zbytes)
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
        atomic.write_files({dst / _WEIGHTS: wbytes, dst / _META: mbytes})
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
        if self.controller not in REGISTRY:
            controller_spec(self.controller)  # the error that lists the known ones
        spec = controller_spec(self.controller)
        if spec.needs_policy and self.policy is None:
            raise ValueError(f"controller {self.controller!r} needs a policy")
        if spec.params_type is not None and not isinstance(self.params, spec.params_type):
            raise ValueError(f"controller {self.controller!r} needs ES params of type "
                             f"{spec.params_type.__name__}, got {self.params!r}")

    def config(self) -> dict[str, Any]:
        """The full config of the episode (what the hash covers), JSON-serialisable."""
        spec = controller_spec(self.controller)
        takes_params = spec.takes_params
        runs_policy = spec.needs_policy and self.policy is not None
        if runs_policy:
            # The forward pass is part of what an episode computes: a new one is new episodes.
            from esdrl.rl.policy import POLICY_FORWARD
        return {
            "experiment": self.experiment,
            "variant": self.variant,
            "task": self.task,
            "env": self.env.to_dict(),
            "controller": self.controller,
            # The setting itself, not the settings table's version: a new version recomputes
            # the episodes whose setting changed, and no others.
            "es": self.params.to_dict() if takes_params and self.params is not None else None,
            "controller_revision": spec.revision if spec.revision is not None else 1,
            "reacquire_after": self.reacquire_after if spec.reacquires else None,
            "switch_signal": switch_signal(self.task),
            "metrics_version": METRICS_VERSION,
            "policy": self.policy.to_dict() if runs_policy and self.policy else None,
            "policy_forward": POLICY_FORWARD if runs_policy else None,
            **self._code_revisions(spec),
            **self._controller_data(spec),
            **dict(self.extra),
        }

    def _controller_data(self, spec: ControllerSpec) -> dict[str, Any]:
        """``{"controller_data": ...}``: what a composed controller's law reads besides its
        parameters (its calibration, e.g. M0: :meth:`ControllerSpec.key_data`), so a new
        calibration recomputes its episodes; empty, so absent, for every other controller,
        whose keys stay what they were."""
        data = spec.key_data(self.task)
        return {} if data is None else {"controller_data": data}

    def _code_revisions(self, spec: ControllerSpec) -> dict[str, Any]:
        """``{"code": {component: revision}}`` for the code of the episode that is not the
        package's (a plugin's env, wrappers, controller: :func:`esdrl.plugins.code_revision`);
        empty, so absent from the config, for the package's own episodes, whose keys stay
        what they were."""
        from esdrl.envs.registry import code_revisions
        from esdrl.plugins import code_revision

        code = code_revisions(self.env.name, [w for w, _ in self.env.wrappers])
        # a composed controller runs its inner one's code too (a plugin's: its digest)
        specs = [spec] if spec.inner is None else [spec, controller_spec(spec.inner)]
        for s in specs:
            if s.revision is None:
                r = code_revision(s.build, what=f"controller {s.name!r}")
                if r is not None:
                    code[f"controller {s.name}"] = r
        return {"code": code} if code else {}

    def config_hash(self) -> str:
        return hash_config(self.config())

    def key(self) -> str:
        return episode_key(self.experiment, self.variant, self.controller, self.seed,
                           self.config_hash())


def hash_config(config: Mapping[str, Any]) -> str:
    """The hash of an episode's config that its key ends with (16 hex digits)."""
    blob = json.dumps(config, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def episode_key(experiment: str, variant: str, controller: str, seed: int,
                config_hash: str) -> str:
    """What the store resumes by: experiment, variant, controller, seed and config hash."""
    return f"{experiment}|{variant}|{controller}|{seed}|{config_hash}"


def rekeyed(record: Mapping[str, Any]) -> dict[str, Any] | None:
    """The record an older esdrl wrote, with the config and key this esdrl gives the same
    episode; None when it has them already (``esdrl migrate``).

    Keys written before they became version-free hashed ``es_settings_version`` (the
    settings table's version) and no ``controller_revision``: the episode is the same (the
    version never entered what an episode computes, its setting is in ``es``), so the
    version is dropped and the revision every controller had then, 1, added. A later
    settings version then reuses the record wherever the episode's setting is unchanged.
    """
    cfg = record.get("config")
    if not isinstance(cfg, Mapping) or "es_settings_version" not in cfg:
        return None
    new_cfg = {k: v for k, v in cfg.items() if k != "es_settings_version"}
    new_cfg["controller_revision"] = 1
    h = hash_config(new_cfg)
    return {**record, "config": new_cfg, "config_hash": h,
            "key": episode_key(str(record["experiment"]), str(record["variant"]),
                               str(record["controller"]), int(record["seed"]), h)}


class WorkerDied(ChildProcessError):
    """A process running an episode died (SIGKILL, the kernel's out-of-memory killer, a
    crash) on the episode's second try, or a Ray task's worker did. The message names the
    episode and how its worker ended; the records finished before are in the store."""


def died(job: EpisodeJob, how: str, out_dir: Path) -> WorkerDied:
    """The one-line error for ``job``, whose worker died again (``how``)."""
    return WorkerDied(f"episode {job.key()}: its worker process died running it twice "
                      f"({how}); the finished episodes are kept in "
                      f"{out_dir / 'episodes.jsonl'}: rerun the same command to resume")


# -- running one job (in whichever process runs it) -----------------------------------------
_POLICIES: dict[str, PolicyFn] = {}
_ENVS: dict[str, Any] = {}
_INITIALISED = False


def init_worker(driver: int | None = None) -> None:
    """Set up a process that runs episodes: the plugins loaded (:mod:`esdrl.plugins`), one
    torch thread if torch is loaded (policies load and act in numpy, so episodes do not
    import it); in a pool worker (``driver``: the pid of the process that started it),
    Ctrl-C is ignored (the driver alone handles it and stops with every finished episode
    kept) and the worker ends when the driver does, a SIGKILL included
    (:func:`esdrl.storage.lifetime.die_with_parent`)."""
    global _INITIALISED
    if driver is not None:
        die_with_parent(driver)
    if _INITIALISED:
        return
    from esdrl.plugins import load_plugins

    load_plugins()  # the driver's (inherited ESDRL_PLUGINS) and the installed ones

    if "torch" in sys.modules:  # imported by a plugin or by the process that runs us
        sys.modules["torch"].set_num_threads(1)
    if mp.parent_process() is not None:  # a pool worker: Ctrl-C is the driver's to handle
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _INITIALISED = True


def _policy(ref: PolicyRef) -> PolicyFn:
    if ref.path not in _POLICIES:
        from esdrl.envs import TASKS
        from esdrl.rl import load_policy, policy_from_sb3

        folder = Path(ref.path)
        if (folder / LOADER_FILE).is_file():
            _POLICIES[ref.path] = _loader_policy(ref)
        elif (folder / SB3_ZIP).is_file():
            _POLICIES[ref.path] = policy_from_sb3(folder / SB3_ZIP, task=ref.task)
        else:
            _POLICIES[ref.path] = load_policy(folder, env_id=TASKS[ref.task])
    return _POLICIES[ref.path]


def _loader_policy(ref: PolicyRef) -> PolicyFn:
    """The policy a loader record names, made by that loader (registered in this process
    too: the plugins are loaded by :func:`init_worker`)."""
    from esdrl.rl.loaders import LOADERS

    files = policy_files(ref)  # the record the driver wrote, unchanged
    record = json.loads(files[LOADER_FILE])
    name, argument = record["loader"], record["argument"]
    if name not in LOADERS:
        raise ValueError(f"policy {argument!r}: loader {name!r} is not registered in this "
                         "worker (load the plugin that registers it: --plugin or "
                         "ESDRL_PLUGINS)")
    return LOADERS[name].load(argument, ref.task)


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
    """Run one episode from reset and return its record (metrics, config, d2 series, paths)."""
    init_worker()
    t0 = time.perf_counter()
    spec = controller_spec(job.controller)
    policy = _policy(job.policy) if spec.needs_policy and job.policy else None
    ctrl = _controller(job, policy)
    trace = run_episode(
        _env(job.env), ctrl, seed=job.seed, horizon=job.env.horizon,
        signal_key=switch_signal(job.task), has_switch=spec.has_switch,
        keep_paths=job.keep_paths, needs=info_needs(job.controller, job.task),
    )
    return _record(job, trace, time.perf_counter() - t0)


def _controller(job: EpisodeJob, policy: PolicyFn | None) -> Any:
    return make_controller(
        job.controller, task=job.task, policy=policy, params=job.params,
        reacquire_after=job.reacquire_after if job.reacquire_after is not None else 0,
    )


def fork_key(job: EpisodeJob) -> str | None:
    """What the jobs that can share a prefix have in common (env, seed, task, policy,
    paths kept), or None for a job that runs from reset alone: a controller without a
    policy, or one whose spec does not say it ``forks``
    (:mod:`esdrl.experiments.prefix`)."""
    spec = controller_spec(job.controller)
    if not (spec.needs_policy and spec.forks and job.policy is not None):
        return None
    return json.dumps([job.env.to_dict(), job.seed, job.task, job.policy.sha256,
                       job.keep_paths], sort_keys=True)


def run_unit(unit: Sequence[EpisodeJob]) -> list[dict[str, Any]]:
    """The records of a runner's unit, in its order: one job from reset, or a group of one
    fork key (:func:`run_group`)."""
    return run_group(unit) if len(unit) > 1 else [run_job(unit[0])]


def run_group(group: Sequence[EpisodeJob]) -> list[dict[str, Any]]:
    """Run jobs of one :func:`fork_key` together, each branch forking from the policy's
    episode (:func:`esdrl.experiments.prefix.run_shared`), and return their records in
    ``group``'s order: each the record :func:`run_job` gives, but for ``wall_s``. The
    policy's own episode (the baseline, RL-only) runs as the trunk whether or not it is
    in ``group``; a group of one job is :func:`run_job`."""
    from esdrl.control import BASELINE
    from esdrl.control.rl import RLController
    from esdrl.experiments.prefix import Branch, SharedForward, run_shared

    if len(group) == 1:
        return [run_job(group[0])]
    init_worker()
    keys = {fork_key(j) for j in group}
    if len(keys) != 1 or None in keys:
        raise ValueError("run_group: the jobs must share one fork key (env, seed, task, "
                         "policy) and fork")
    first = group[0]
    assert first.policy is not None
    policy = _policy(first.policy)
    shared = SharedForward(policy) if _pure(policy) else policy
    trunk_job = next((j for j in group if j.controller == BASELINE), None)
    branches = {id(j): Branch(_controller(j, shared), controller_spec(j.controller).has_switch,
                              info_needs(j.controller, j.task))
                for j in group if j is not trunk_job}
    trace, trunk_s = run_shared(
        _env(first.env), RLController(shared), [branches[id(j)] for j in group
                                                 if j is not trunk_job],
        seed=first.seed, horizon=first.env.horizon, signal_key=switch_signal(first.task),
        keep_paths=first.keep_paths, trunk_needed=trunk_job is not None,
    )
    out: list[dict[str, Any]] = []
    for j in group:
        if j is trunk_job:
            assert trace is not None
            out.append(_record(j, trace, trunk_s))
        else:
            b = branches[id(j)]
            assert b.trace is not None
            out.append(_record(j, b.trace, b.wall_s))
    return out


def _pure(policy: PolicyFn) -> bool:
    """The policy is a pure function of the observation (esdrl's, or a Stable-Baselines3
    actor read by esdrl), so one forward pass serves every caller of a step."""
    from esdrl.rl.policy import Policy
    from esdrl.rl.sb3 import SB3Policy

    return isinstance(policy, Policy | SB3Policy)


def _record(job: EpisodeJob, trace: EpisodeTrace, wall_s: float) -> dict[str, Any]:
    """The record of ``job``'s episode, whose trace is ``trace``."""
    metrics = {k: _clean(v) for k, v in episode_metrics(trace.trajectory).items()}
    # From the horizon, not the length: episodes cut short share the stride of full ones.
    stride = max(1, math.ceil((job.env.horizon + 1) / _MAX_SERIES))
    config = job.config()  # once: the key and its hash are made from it
    h = hash_config(config)
    rec: dict[str, Any] = {
        "key": episode_key(job.experiment, job.variant, job.controller, job.seed, h),
        "experiment": job.experiment,
        "variant": job.variant,
        "task": job.task,
        "controller": job.controller,
        "seed": job.seed,
        "config_hash": h,
        **metrics,
        "unstable": trace.unstable,
        "wall_s": round(wall_s, 4),
        "config": config,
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
