"""``esdrl calibrate-m0``: the nominal actuation map M0 of a task, from nominal episodes.

The policy (default the task's shipped top policy) runs RL-only on the nominal env from the
calibration seeds s0, s0 + 1, ... (default s0 = :data:`CALIBRATION_FIRST_SEED`, disjoint
from the atlas's evaluation seeds 0..N, the confirmation block at 2,000,000 and the sweep
seeds). Every sample (u_t, d_t) the identification law would count
(:meth:`esdrl.control.adapt.ActuationID.accepts` with the default
:class:`~esdrl.control.adapt.IDParams`) enters a least-squares fit of eq. (plant),
d_t = M0 u_t, row by row: the x and y rows on every counted sample, the z row on those not
pressing into the table,

    M0[i] = argmin_m sum_t (d_{t,i} - m . u_t)^2.

The result goes to ``esdrl/control/m0/<task>.json`` (or ``out``) with its provenance:
policy sha256, seeds, episodes, samples, fit residual, code commit and date, written
atomically; a file there that esdrl did not write is refused, never overwritten.
"""

from __future__ import annotations

import datetime as dt
import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np

from esdrl.control.adapt import (
    DT,
    M0_DIR,
    M0_WRITER,
    ActuationID,
    IDParams,
    m0_record,
    read_m0,
)
from esdrl.control.base import as_action, switch_signal
from esdrl.storage import atomic

__all__ = ["CALIBRATION_FIRST_SEED", "calibrate_m0", "fit_m0", "write_m0"]

#: First seed of the calibration episodes: far from the evaluation seeds (0..N), the
#: confirmation block (2,000,000+) and the sweeps'.
CALIBRATION_FIRST_SEED = 7_000_000


def fit_m0(u: np.ndarray, d: np.ndarray, z_ok: np.ndarray) -> np.ndarray:
    """Row-wise least squares of d = M0 u (module docstring): rows x, y on every sample,
    row z on the samples with ``z_ok``."""
    if len(u) < 3 or int(z_ok.sum()) < 3:
        raise ValueError(f"too few counted samples to fit M0 ({len(u)}, {int(z_ok.sum())} for "
                         "z): run more episodes")
    m = np.empty((3, 3))
    m[:2] = np.linalg.lstsq(u, d[:, :2], rcond=None)[0].T
    m[2] = np.linalg.lstsq(u[z_ok], d[z_ok, 2], rcond=None)[0]
    return m


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent,
                             capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _policy_sha(policy: str | None, task: str) -> tuple[str, str]:
    """(sha256, source) of the policy argument (a shipped name or a folder)."""
    from esdrl.experiments.jobs import policy_digest, read_policy_folder
    from esdrl.rl.pretrained import resolve_policy_source

    src, _ = resolve_policy_source(policy or task)
    if src.is_file():
        import hashlib

        return hashlib.sha256(src.read_bytes()).hexdigest(), str(policy or task)
    return policy_digest(read_policy_folder(src)), str(policy or task)


def calibrate_m0(task: str, *, policy: str | None = None, episodes: int = 20,
                 first_seed: int = CALIBRATION_FIRST_SEED, horizon: int = 50
                 ) -> dict[str, Any]:
    """Run the nominal episodes and fit M0; returns the M0 file's content (not written)."""
    import gymnasium as gym

    from esdrl.envs import TASKS
    from esdrl.rl.loaders import load_policy_arg
    from esdrl.rl.pretrained import pretrained_policy

    switch_signal(task)  # validates the task
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if isinstance(first_seed, bool) or not isinstance(first_seed, int) or first_seed < 0:
        raise ValueError(f"first_seed must be an integer >= 0, got {first_seed!r}")
    pol = load_policy_arg(policy, task=task) if policy else pretrained_policy(task)
    sha, source = _policy_sha(policy, task)
    law = ActuationID(IDParams(), np.eye(3))  # its sample test only
    env = gym.make(TASKS[task])
    us, ds, zs = [], [], []
    seeds = list(range(first_seed, first_seed + episodes))
    try:
        for s in seeds:
            obs, _ = env.reset(seed=s)
            for _ in range(horizon):
                a = as_action(pol(obs))
                p = np.array(obs["observation"][:3], dtype=np.float64)
                obs, _, terminated, truncated, _ = env.step(a)
                q = np.array(obs["observation"][:3], dtype=np.float64)
                counts, pressing = law.accepts(a[:3], p, q)
                if counts:
                    us.append(a[:3])
                    ds.append((q - p) / DT)  # eq. plant
                    zs.append(not pressing)
                if terminated or truncated:
                    break
    finally:
        env.close()
    u, d, z = np.asarray(us), np.asarray(ds), np.asarray(zs, dtype=bool)
    m0 = fit_m0(u, d, z)
    resid = d - u @ m0.T
    resid[~z, 2] = 0.0
    return m0_record(task, m0, {
        "policy": source, "policy_sha256": sha, "env": TASKS[task],
        "seeds": [seeds[0], seeds[-1]], "episodes": episodes, "horizon": horizon,
        "samples": len(u), "samples_z": int(z.sum()),
        "rms_residual": float(np.sqrt(np.mean(np.sum(resid ** 2, axis=1)))),
        "sample_test": IDParams().to_dict(),
        "code_commit": _commit(),
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    })


def write_m0(record: dict[str, Any], out: Path | None = None) -> Path:
    """Write ``record`` to ``out`` (default ``M0_DIR/<task>.json``) atomically; refuses a
    file there that esdrl did not write. Returns the path."""
    path = Path(out) if out is not None else M0_DIR / f"{record['task']}.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            old = None
        if not isinstance(old, dict) or old.get("writer") != M0_WRITER:
            raise ValueError(f"{path} exists and was not written by {M0_WRITER!r}: not "
                             "overwriting it (move it away first)")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.write_json(path, record)
    read_m0(path, str(record["task"]))  # what was written reads back
    return path
