"""What a run records about itself: ``run.json``, written by one function for every recipe.

``reproduce``, ``atlas`` and ``sweep`` each describe their run (config, policies or rungs,
seeds, counts, wall-clock) and hand it to :func:`write_run_json`, the one place where the
fields every run carries are added:

* ``provenance``: what the run's numbers depend on in the package, each comparable with
  what the package ships now (:func:`stale_fields`):

  - ``esdrl_version``: the package version;
  - ``es_settings_version`` and ``es_settings_sha256``: the ES settings the run's episodes
    used (for a sweep, ``es_settings_role`` ``"chosen"``: the table it chose, with the
    shipped version if that is the shipped table, else None), and the content hash of
    that table with the other reading's (:func:`esdrl.experiments.settings.settings_sha256`);
  - ``episode_definition_sha256``: :func:`episode_definition_sha256`, which changes exactly
    when the keys of the episodes (what the store resumes by) change their meaning;
  - ``policies``: every policy the run used: name, task, sha256, epochs and source (a
    shipped one as ``esdrl:policies/...``).
* ``machine``: :func:`esdrl.experiments.machine.provenance` (CPU, BLAS, library versions, OS).

:func:`policy_record` is how any output names a policy snapshot: its content (task, sha256,
epochs) and its source, named portably (:func:`esdrl.storage.outdir.portable_path`: package data by
its place in the package, anything else relative to the folder the output is in).

:func:`check_one_evidence_base` is what the recipes call before they render: records that
mix metrics versions, policy forward passes, two policies in one role (a task's policy in
``reproduce``, a rung in the atlas), or two ES settings of one controller in one cell are
refused, not rendered. Records computed under another settings version whose setting is
unchanged are the same episodes (their keys hash the setting, not the version) and mix.

Not for the episodes themselves (:mod:`esdrl.experiments.store`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from dataclasses import fields
from pathlib import Path
from typing import Any

import esdrl
from esdrl.control import controller_spec
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.jobs import EpisodeJob, PolicyRef, policy_digest, read_policy_folder
from esdrl.experiments.metrics import METRICS_VERSION
from esdrl.experiments.settings import ES_SETTINGS_VERSION, settings_sha256
from esdrl.storage import atomic
from esdrl.storage.outdir import portable_path

__all__ = [
    "EPISODE_FORMAT",
    "PROVENANCE_FORMAT",
    "RUN_FILE",
    "check_one_evidence_base",
    "episode_definition_sha256",
    "policy_record",
    "portable_source",
    "read_run_json",
    "shipped_provenance",
    "stale_fields",
    "write_run_json",
]

RUN_FILE = "run.json"
PROVENANCE_FORMAT = "esdrl-provenance/1"
#: Bump when what an episode computes changes in a way its config cannot show (the probe
#: jobs' configs below see the config's keys, EnvSpec's fields, the metrics' version and
#: the policy forward pass). Part of :func:`episode_definition_sha256`.
EPISODE_FORMAT = 1

#: The probe jobs: one per shape of an episode config (policy only, ES only, both, with
#: re-acquisition, the offset parameters). A fixed list: a controller added to the registry
#: does not change the keys of the others' episodes, so it does not change the hash.
_PROBE_CONTROLLERS = ("rl", "es", "es-drl", "es-drl-reacquire", "es-goal", "es-residual")
_PROBE_PARAMS: Mapping[str, Mapping[str, Any]] = {
    "es-drl": {"alpha": 0.5, "k": 5.0, "dt": 0.25, "reading": "direct"},
    "es": {"alpha": 0.5, "k": 5.0, "dt": 0.25, "reading": "direct"},
    "es-goal": {"alpha": 0.001, "k": 5.0, "dt": 0.25, "bound": 0.01, "start": "t0"},
    "es-residual": {"alpha": 0.001, "k": 5.0, "dt": 0.25, "bound": 0.01, "start": "t_c"},
}


def _probe_jobs() -> list[EpisodeJob]:
    env = EnvSpec("probe", kwargs={"probe": 1.0}, wrappers=(("Probe", {"probe": 1.0}),),
                  horizon=10)
    policy = PolicyRef(task="push", path="", sha256="0" * 64, epochs=0)
    jobs = []
    for c in _PROBE_CONTROLLERS:
        spec = controller_spec(c)
        kind = spec.settings_kind
        params = (spec.params_from_dict(_PROBE_PARAMS[kind])
                  if spec.params_type is not None and kind is not None else None)
        jobs.append(EpisodeJob(
            experiment="probe", variant="probe", task="push", env=env, controller=c, seed=0,
            params=params, reacquire_after=10 if spec.reacquires else None,
            policy=policy if spec.needs_policy else None, settings_version="probe"))
    return jobs


def episode_definition_sha256() -> str:
    """sha256 of what an episode's key means: the configs and keys of fixed probe jobs (so
    the config's keys, the metrics' version and the policy forward pass), the fields of
    :class:`~esdrl.experiments.episode.EnvSpec`, :class:`~esdrl.experiments.jobs.EpisodeJob`
    and :class:`~esdrl.experiments.jobs.PolicyRef`, and :data:`EPISODE_FORMAT`."""
    jobs = _probe_jobs()
    blob = json.dumps({
        "format": EPISODE_FORMAT,
        "metrics_version": METRICS_VERSION,
        "fields": {cls.__name__: [f.name for f in fields(cls)]
                   for cls in (EnvSpec, EpisodeJob, PolicyRef)},
        "configs": [j.config() for j in jobs],
        "keys": [j.key() for j in jobs],
    }, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def policy_record(ref: PolicyRef, relative_to: Path) -> dict[str, Any]:
    """A policy snapshot as outputs in ``relative_to`` name it."""
    return {**ref.to_dict(), "source": portable_source(ref.source, relative_to)}


def portable_source(source: str, relative_to: Path) -> str:
    """A policy argument as outputs in ``relative_to`` name it: a path portably
    (:func:`~esdrl.storage.outdir.portable_path`), anything else (a shipped name,
    ``module:function``, a plugin loader's argument) as given."""
    if not source or not Path(source).exists():
        return source
    return portable_path(source, relative_to)


def shipped_provenance() -> dict[str, Any]:
    """What this package ships now, as the ``provenance`` block names it (no policies:
    those are checked one by one, :func:`stale_fields`)."""
    return {
        "esdrl_version": esdrl.__version__,
        "es_settings_version": ES_SETTINGS_VERSION,
        "es_settings_sha256": settings_sha256(),
        "episode_definition_sha256": episode_definition_sha256(),
    }


def write_run_json(
    out: Path, info: Mapping[str, Any], *, policies: Mapping[str, PolicyRef],
    settings_version: str | None, settings_hash: str, settings_role: str = "used",
) -> Path:
    """Write ``out/run.json``: the run's own description (``config`` first), as given, then
    ``provenance`` and ``machine`` (module docstring).

    ``policies``: every policy the run used, by name (task or rung); ``settings_version``
    and ``settings_hash``: the ES settings it used (``settings_role="chosen"``: the table
    a sweep chose; its version is None unless it is the shipped table).
    """
    from esdrl.experiments.machine import provenance

    if settings_role not in ("used", "chosen"):
        raise ValueError(f"settings_role must be 'used' or 'chosen', got {settings_role!r}")
    block = {
        "format": PROVENANCE_FORMAT,
        **shipped_provenance(),
        "es_settings_version": settings_version,
        "es_settings_sha256": settings_hash,
        "es_settings_role": settings_role,
        "policies": [{"name": name, **policy_record(ref, out)}
                     for name, ref in policies.items()],
    }
    path = out / RUN_FILE
    atomic.write_json(path, {**dict(info), "provenance": block, "machine": provenance()})
    return path


def read_run_json(out: Path) -> dict[str, Any] | None:
    """The ``run.json`` an earlier run left in ``out``, if it is readable JSON object."""
    path = out / RUN_FILE
    if not path.is_file():
        return None
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return old if isinstance(old, dict) else None


def _package_folder(source: str) -> Path | None:
    """The package folder a portable ``esdrl:<path>`` names (None for anything else)."""
    if not source.startswith("esdrl:"):
        return None
    root = Path(esdrl.__file__).resolve().parent
    p = (root / source[len("esdrl:"):]).resolve()
    return p if p.is_relative_to(root) and p.is_dir() else None


def _short(v: Any) -> str:
    s = str(v)
    return s[:12] + "..." if len(s) == 64 and all(c in "0123456789abcdef" for c in s) else s


def stale_fields(run: Mapping[str, Any] | None) -> list[str]:
    """Where a ``run.json`` (as read) differs from what this package ships now: one line
    per field, ``field: recorded X, package ships Y``; empty when it is current.

    Compared: the package version, the ES settings version and content hash, the episode
    definition, and each policy's sha256 against the shipped policy its source names (a
    policy that is not package data cannot be current). ``machine`` must be there (any
    machine will do).
    """
    if run is None:
        return ["run.json: missing or not a JSON object"]
    block = run.get("provenance")
    if not isinstance(block, Mapping) or block.get("format") != PROVENANCE_FORMAT:
        return [f"provenance: missing (no {PROVENANCE_FORMAT!r} block; written before "
                "run.json recorded it)"]
    out = []
    for key, now in shipped_provenance().items():
        if block.get(key) != now:
            out.append(f"provenance.{key}: recorded {_short(block.get(key))}, package ships "
                       f"{_short(now)}")
    pols = block.get("policies")
    if not isinstance(pols, list):
        out.append("provenance.policies: missing")
        pols = []
    for i, p in enumerate(pols):
        where = f"provenance.policies[{i}]"
        if not isinstance(p, Mapping):
            out.append(f"{where}: not an object")
            continue
        where = f"provenance.policies[{p.get('name', i)}]"
        folder = _package_folder(str(p.get("source", "")))
        if folder is None:
            out.append(f"{where}.source: {p.get('source')!r} is not a policy shipped with the "
                       "package")
            continue
        try:
            now = policy_digest(read_policy_folder(folder))
        except OSError:
            out.append(f"{where}.source: {p.get('source')} holds no policy")
            continue
        if p.get("sha256") != now:
            out.append(f"{where}.sha256: recorded {_short(p.get('sha256'))}, package ships "
                       f"{_short(now)} at {p.get('source')}")
    if not isinstance(run.get("machine"), Mapping):
        out.append("machine: missing")
    return out


def check_one_evidence_base(records: Iterable[tuple[str, Mapping[str, Any]]]) -> None:
    """Refuse to render records that are not one evidence base: ``records`` are (role,
    episode config) pairs, the role naming the policy slot (a task, or a rung; a caller
    that runs one controller under two settings on purpose gives each its own role).
    Raises a one-line ValueError when they mix metrics versions or policy forward passes,
    hold two policies in one role, or two ES settings of one controller in one cell of one
    role (records of different settings versions mix freely where the setting is the same:
    an episode's key is its own setting, :mod:`esdrl.experiments.jobs`)."""
    metrics: set[Any] = set()
    forwards: set[Any] = set()
    by_role: dict[str, set[str]] = {}
    settings: dict[tuple[str, str, str, str], set[str]] = {}
    for role, cfg in records:
        metrics.add(cfg.get("metrics_version"))
        pol = cfg.get("policy")
        if isinstance(pol, Mapping):
            by_role.setdefault(role, set()).add(str(pol.get("sha256")))
            forwards.add(json.dumps(cfg.get("policy_forward"), sort_keys=True))
        if cfg.get("es") is not None:
            cell = (role, str(cfg.get("experiment")), str(cfg.get("variant")),
                    str(cfg.get("controller")))
            settings.setdefault(cell, set()).add(json.dumps(cfg["es"], sort_keys=True))
    problems = []
    if len(metrics) > 1:
        problems.append(f"metrics versions {sorted(map(str, metrics))}")
    if len(forwards) > 1:
        problems.append(f"{len(forwards)} policy forward passes")
    problems += [f"policies {sorted(_short(s) for s in shas)} as {role}"
                 for role, shas in sorted(by_role.items()) if len(shas) > 1]
    problems += [f"{len(es)} ES settings of {c} in {e}/{v} as {role}"
                 for (role, e, v, c), es in sorted(settings.items()) if len(es) > 1]
    if problems:
        raise ValueError("the records to render mix " + "; ".join(problems) + ": refusing "
                         "to write one document from them (run into a new folder)")
