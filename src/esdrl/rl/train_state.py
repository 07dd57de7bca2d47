"""A training run's state as its checkpoints hold it (:class:`RunState`, which the trainer
is): writing it, restoring it (``--resume``) and starting a new run from another run's
networks (``--init``). A generation's files (folders, checksums, why a kill leaves a
complete one: :mod:`esdrl.rl.checkpoint`): ``model.safetensors`` (the four networks, both
optimisers' Adam moments, torch's generator and, with collectors, the in-flight episodes'
policy P_{k-1}), ``replay.safetensors`` (the replay buffer) and ``state.json`` (config,
counters, metrics, every generator's state, normalisers, Adam's parameter groups, package
versions, the ``--init`` source).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.numpy import save_file as np_save_file
from safetensors.torch import save_file as torch_save_file

from esdrl.rl.buffer import EpisodeReplay
from esdrl.rl.checkpoint import (
    STATE,
    CheckpointError,
    load_arrays,
    load_tensors,
    package_versions,
    read_json,
    require_checkpoint,
    write_checkpoint,
)
from esdrl.rl.collector import PolicyVector
from esdrl.rl.config import TrainConfig
from esdrl.rl.ddpg import DDPGAgent, UpdateStats
from esdrl.rl.normalizer import RunningNormalizer

__all__ = ["RunState", "init_source"]

MODEL, REPLAY = "model.safetensors", "replay.safetensors"
_COUNTERS = {"epoch": int, "episodes": int, "env_steps": int, "updates": int,
             "cycles": int, "wall_s": float}


def _counters(state: dict[str, Any], path: Path) -> dict[str, Any]:
    """The checkpoint's counters, each checked: integers >= 0 (wall_s a finite float)."""
    c = state.get("counters")
    if not isinstance(c, dict):
        raise CheckpointError(f"{path}: counters must be an object, got {c!r}")
    out: dict[str, Any] = {}
    for key, kind in _COUNTERS.items():
        v = c.get(key)
        ok = (not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)
              and v >= 0 and (kind is float or isinstance(v, int)))
        if not ok:
            what = "an integer >= 0" if kind is int else "a finite number >= 0"
            raise CheckpointError(f"{path}: counters.{key}={v!r}: expected {what}")
        out[key] = kind(v)
    return out


def init_source(source: Path, cfg: TrainConfig) -> tuple[Path, dict[str, Any]]:
    """The last complete checkpoint of run folder ``source`` and its state, checked as a
    start for a run of ``cfg`` (:meth:`RunState.init_from`): same task, widths and normalisation.
    Reads, never writes."""
    ckpt = require_checkpoint(source, "start from")
    state_path = ckpt / STATE
    state = read_json(state_path)
    saved = state.get("config")
    if not isinstance(saved, dict):
        raise CheckpointError(f"{state_path}: config must be an object, got {saved!r}")
    diff = cfg.diff(saved, ("task", "hidden", "normalize", "clip_obs"))
    if diff:
        raise CheckpointError(f"{state_path}: cannot start from a run with another "
                              f"{', '.join(diff)} (source, this run): {diff}")
    return ckpt, state


class RunState:
    """What a checkpoint holds of a training run, and the methods that write and read it.
    :class:`esdrl.rl.train.Trainer` is one: it sets every attribute below."""

    cfg: TrainConfig
    run_dir: Path
    agent: DDPGAgent
    o_norm: RunningNormalizer
    g_norm: RunningNormalizer
    replay: EpisodeReplay
    rng: np.random.Generator
    epoch: int
    episodes: int
    env_steps: int
    updates: int
    cycles: int
    wall_s: float
    epoch_successes: list[float]
    epoch_stats: list[UpdateStats]
    metrics: list[dict[str, float]]
    lagged_policy: PolicyVector
    """P_{k-1}: the policy the in-flight episodes act with (with collectors)."""
    collector_rng: list[dict[str, Any]]
    """Each collector's exploration generator after the last received episodes."""
    init: dict[str, Any] | None
    """Where the networks started from (:meth:`init_from`); None: a fresh init."""

    def published_policy(self) -> PolicyVector:
        """The policy the learner holds now, as the collectors receive it."""
        return PolicyVector.of(self.agent.actor, self.o_norm, self.g_norm)

    def save_checkpoint(self) -> None:
        """Write this state as a new checkpoint generation of ``run_dir``."""
        tensors: dict[str, torch.Tensor] = {}
        for name, module in self.agent.modules().items():
            for k, v in module.state_dict().items():
                tensors[f"{name}.{k}"] = v
        opt_groups = {}
        for name, opt in self.agent.optimizers().items():
            sd = opt.state_dict()
            for idx, st in sd["state"].items():
                for k, v in st.items():
                    tensors[f"{name}.{idx}.{k}"] = torch.as_tensor(v)
            opt_groups[name] = sd["param_groups"]
        tensors["torch_rng"] = torch.get_rng_state()
        if self.cfg.collectors:  # P_{k-1}: what the in-flight episodes act with
            tensors["lagged_policy.actor"] = torch.from_numpy(self.lagged_policy.actor)
            tensors["lagged_policy.norm"] = torch.from_numpy(self.lagged_policy.norm)
        tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
        arrays = {k: np.ascontiguousarray(v) for k, v in self.replay.state_arrays().items()}
        state = {
            "config": self.cfg.to_dict(),
            "env_id": self.cfg.env_id,
            "counters": {
                "epoch": self.epoch, "episodes": self.episodes, "env_steps": self.env_steps,
                "updates": self.updates, "cycles": self.cycles, "wall_s": self.wall_s,
            },
            "epoch_successes": self.epoch_successes,
            "epoch_stats": [list(s) for s in self.epoch_stats],
            "metrics": self.metrics,
            "rng": self.rng.bit_generator.state,
            "replay": self.replay.state_meta(),
            "o_norm": {k: v.tolist() for k, v in self.o_norm.state().items()},
            "g_norm": {k: v.tolist() for k, v in self.g_norm.state().items()},
            "opt_groups": opt_groups,
            "versions": package_versions(),
        }
        if self.cfg.collectors:
            state["collector_rng"] = self.collector_rng
        if self.init is not None:
            state["init"] = self.init
        write_checkpoint(self.run_dir, {
            MODEL: lambda p: torch_save_file(tensors, str(p)),
            REPLAY: lambda p: np_save_file(arrays, str(p)),
        }, state)

    def _load_learner(self, tensors: dict[str, torch.Tensor], state: dict[str, Any],
                      opt_groups: dict[str, Any] | None) -> None:
        """The four networks and both optimisers' state from checkpoint tensors, the
        normalisers from its state; the optimisers' parameter groups from ``opt_groups``,
        or this run's own if None."""
        self.o_norm.load_state({k: np.asarray(v) for k, v in state["o_norm"].items()})
        self.g_norm.load_state({k: np.asarray(v) for k, v in state["g_norm"].items()})
        for name, module in self.agent.modules().items():
            prefix = f"{name}."
            module.load_state_dict(
                {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
            )
        for name, opt in self.agent.optimizers().items():
            st: dict[int, dict[str, torch.Tensor]] = {}
            prefix = f"{name}."
            for k, v in tensors.items():
                if k.startswith(prefix):
                    idx, key = k[len(prefix):].split(".", 1)
                    st.setdefault(int(idx), {})[key] = v
            groups = (opt.state_dict()["param_groups"] if opt_groups is None
                      else opt_groups[name])
            opt.load_state_dict({"state": st, "param_groups": groups})

    def load(self) -> None:
        """Restore the last complete checkpoint of ``run_dir`` (``--resume``)."""
        ckpt = require_checkpoint(self.run_dir, "resume from")
        state_path = ckpt / STATE
        state = read_json(state_path)
        files = state.get("files") or {}
        saved = state.get("config", {})
        # n_epochs may grow between sittings (train longer); everything else must match.
        diff = self.cfg.diff(saved, [k for k in self.cfg.to_dict() if k != "n_epochs"])
        if diff:
            raise CheckpointError(f"{ckpt}: checkpoint config differs from this run's (saved, "
                                  f"given): {diff}")
        tensors = load_tensors(ckpt / MODEL, files.get(MODEL))
        c = _counters(state, state_path)
        try:
            # The groups come from the checkpoint, foreach/fused included: a run begun with
            # foreach Adam (esdrl before fused) goes on with it, exactly.
            self._load_learner(tensors, state, state["opt_groups"])
            torch.set_rng_state(tensors["torch_rng"])
            self.replay.load_state(load_arrays(ckpt / REPLAY, files.get(REPLAY)), state["replay"])
            self.epoch, self.episodes, self.env_steps = c["epoch"], c["episodes"], c["env_steps"]
            self.updates, self.cycles, self.wall_s = c["updates"], c["cycles"], c["wall_s"]
            self.epoch_successes = list(state["epoch_successes"])
            self.epoch_stats = [UpdateStats(*s) for s in state["epoch_stats"]]
            self.metrics = list(state["metrics"])
            self.rng.bit_generator.state = state["rng"]
            init = state.get("init")
            if init is not None and not isinstance(init, dict):
                raise ValueError(f"init must be an object, got {init!r}")
            self.init = init
            if self.cfg.collectors:
                lagged = PolicyVector(
                    tensors["lagged_policy.actor"].numpy().astype(np.float32),
                    tensors["lagged_policy.norm"].numpy().astype(np.float64),
                )
                expected = self.lagged_policy.actor.shape, self.lagged_policy.norm.shape
                got = lagged.actor.shape, lagged.norm.shape
                if got != expected:
                    raise ValueError(f"lagged policy has shapes {got}, expected {expected}")
                self.lagged_policy = lagged
                rng_states = list(state["collector_rng"])
                if len(rng_states) != self.cfg.collectors:
                    raise ValueError(f"{len(rng_states)} collector generator states for "
                                     f"collectors={self.cfg.collectors}")
                for rs in rng_states:  # a generator refuses a malformed state here
                    np.random.default_rng().bit_generator.state = rs
                self.collector_rng = rng_states
        except (KeyError, ValueError, RuntimeError, TypeError) as err:
            raise CheckpointError(
                f"{state_path}: checkpoint is incomplete or corrupt ({err})"
            ) from None

    def init_from(self, source: str | Path,
                  checked: tuple[Path, dict[str, Any]] | None = None) -> None:
        """Start this (new) run from the networks of run folder ``source``'s last
        checkpoint: fine-tuning, e.g. with domain randomisation on a nominally trained run.

        Taken: actor, critic, both target networks, both optimisers' Adam moments (this
        run's learning rates and Adam flags kept) and the normaliser statistics. Not
        taken: the replay buffer, the counters and the random streams, which start afresh
        from this run's seed. The source must have this run's task, widths and
        normalisation (:func:`init_source`; ``checked``: what it returned, if the caller has
        it). The policy and checkpoints record the source by its folder name and the sha256
        of its weights (``"init"``), never by a machine's path.
        """
        src = Path(source)
        if self.cycles or self.episodes:
            raise ValueError(f"init_from({str(source)!r}): this run has already begun")
        ckpt, state = checked or init_source(src, self.cfg)
        state_path = ckpt / STATE
        saved = state["config"]
        files = state.get("files") or {}
        tensors = load_tensors(ckpt / MODEL, files.get(MODEL))
        counters = _counters(state, state_path)
        try:
            self._load_learner(tensors, state, None)  # this run's learning rates, Adam flags
        except (KeyError, ValueError, RuntimeError, TypeError, AttributeError) as err:
            raise CheckpointError(
                f"{state_path}: checkpoint is incomplete or corrupt ({err})"
            ) from None
        # The collectors' first episodes act with the loaded policy, not the fresh init.
        self.lagged_policy = self.published_policy()
        self.init = {
            "run": src.resolve().name,
            "checkpoint": ckpt.name,
            "model_sha256": files.get(MODEL),
            "epochs": counters["epoch"],
            "env_steps": counters["env_steps"],
            "updates": counters["updates"],
            "randomize": saved.get("randomize"),
        }
