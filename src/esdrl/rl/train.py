"""The DDPG trainer: episodes, replay, updates, epochs, checkpoints, resume, budget.

One loop serves every preset (:mod:`esdrl.rl.config`). A *cycle* runs one episode in each
of ``n_envs`` lockstep environments, stores them, then makes ``updates_per_cycle``
gradient steps (:func:`esdrl.rl.ddpg.ddpg_cycle`). An *epoch* is ``episodes_per_epoch``
episodes; after each one the trainer evaluates the deterministic policy, appends a row to
``metrics.csv``, exports the policy and writes a checkpoint (what a checkpoint holds, and
how ``--resume`` and ``--init`` read it: :mod:`esdrl.rl.train_state`).

With ``cfg.collectors = C >= 1`` the episodes run in C collector processes one cycle ahead
of the learner (:mod:`esdrl.rl.collector`): cycle k's episodes act with the policy
published after cycle k-2's updates instead of k-1's, fixed by the schedule, so collection
and learning overlap on two cores and the result still depends on nothing but the seed
and C.

Determinism: every episode's reset seed, the exploration noise and the replay sampling
come from generators seeded by ``cfg.seed``; network init from ``torch.manual_seed``. The
same seed on the same machine gives identical weights, and a resumed run continues the
same random streams, so killing and resuming changes nothing but the wall-clock.
"""

from __future__ import annotations

import csv
import io
import math
import signal
import threading
import time
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from numpy.typing import NDArray

from esdrl.envs import EPISODE_STEPS
from esdrl.rl.buffer import EpisodeReplay
from esdrl.rl.checkpoint import (
    CheckpointError,
    checkpoint_candidates,
    remove_leftovers,
    replace_dir,
)
from esdrl.rl.collector import (
    CollectorPool,
    explore,
    run_episodes,
    set_randomize_widths,
    space_dims,
    training_envs,
)
from esdrl.rl.config import TrainConfig, check_max_minutes
from esdrl.rl.ddpg import Batch, DDPGAgent, ddpg_cycle
from esdrl.rl.networks import NumpyActor
from esdrl.rl.normalizer import IdentityNormalizer, RunningNormalizer
from esdrl.rl.policy import Policy, policy_file_contents, save_policy
from esdrl.rl.seeding import (
    STREAM_EVAL_IN_TRAINING,
    STREAM_TRAIN,
    collector_rng_states,
    episode_seed,
    learner_rng,
)
from esdrl.rl.train_state import RunState, init_source
from esdrl.storage import atomic
from esdrl.storage.outdir import claim_output_dir, release_output_dir

__all__ = ["TrainResult", "Trainer", "train"]

METRICS = "metrics.csv"
SNAPSHOTS = "snapshots"
CSV_FIELDS = [
    "epoch", "episodes", "env_steps", "updates", "wall_s", "success_rate",
    "eval_success_rate", "eval_final_d2", "critic_loss", "actor_loss", "q_mean",
]
# Reward range of eq. (reward) on the Fetch table: r in [-(d1 + d2), 2], d1 + d2 < 2 m.
R_MIN, R_MAX = -2.0, 2.0


@dataclass
class TrainResult:
    run_dir: Path
    epochs: int
    env_steps: int
    updates: int
    wall_s: float
    finished: bool
    metrics: list[dict[str, float]] = field(default_factory=list)
    interrupted: bool = False
    """Stopped by SIGINT (Ctrl-C) at a cycle boundary, after writing a checkpoint."""


@contextmanager
def _sigint_requests_stop(trainer: Trainer) -> Iterator[None]:
    """While training, the first Ctrl-C asks for a stop at the next cycle boundary (the
    trainer then checkpoints and returns); a second one interrupts at once."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if trainer.stop_requested:
            raise KeyboardInterrupt
        trainer.stop_requested = True

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class Trainer(RunState):
    """Holds one run's state; :meth:`run` trains until done or out of time. What a checkpoint
    holds of it, with :meth:`load` and :meth:`init_from`: :class:`.train_state.RunState`.

    With ``cfg.collectors >= 1`` the first :meth:`cycle` starts the collector processes;
    :meth:`run` stops them whenever it returns or raises; who calls :meth:`cycle` directly
    calls :meth:`close` (or uses the trainer as a context manager). ``new_run=True``
    refuses a ``run_dir`` that already holds a run (:func:`train` without ``resume``).
    """

    def __init__(self, cfg: TrainConfig, run_dir: str | Path, *,
                 snapshot_every: int | None = None, new_run: bool = False) -> None:
        if snapshot_every is not None and (
            isinstance(snapshot_every, bool) or not isinstance(snapshot_every, int)
            or snapshot_every < 1
        ):
            raise ValueError(f"snapshot_every must be a positive integer, got {snapshot_every!r}")
        self.cfg = cfg
        # Before any work: refuse a file, "" or a folder esdrl did not write; then hold the
        # folder (one run at a time) until this trainer is gone.
        self.run_dir = claim_output_dir(run_dir, "train")
        self._release_dir = weakref.finalize(self, release_output_dir, self.run_dir)
        if new_run and checkpoint_candidates(self.run_dir):
            self._release_dir()
            raise CheckpointError(f"{self.run_dir} already holds a run; pass resume=True "
                                  "(--resume) or a new directory")
        self.stop_requested = False
        # Export the policy to snapshots/epoch-NNNN/ every N epochs (the policy ladder).
        # Not part of the config: snapshots read the state, they never change training.
        self.snapshot_every = snapshot_every
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)
        # In-training evaluation runs on the nominal task; with domain randomisation or
        # grasped starts the training envs are wrapped and the evaluation gets envs of its
        # own. With collectors the training envs live in the collectors; these only evaluate.
        self.envs: list[gym.Env[Any, Any]]
        if cfg.collectors:
            self.envs = [gym.make(cfg.env_id) for _ in range(cfg.n_envs)]
            self.eval_envs = self.envs
        else:
            self.envs = training_envs(cfg, cfg.n_envs)
            self.eval_envs = (self.envs if cfg.randomize is None and not cfg.grasp_start
                              else [gym.make(cfg.env_id) for _ in range(cfg.n_envs)])
        self.obs_dim, self.goal_dim, self.act_dim = space_dims(self.envs[0])
        self.reward_fn = self.envs[0].unwrapped.compute_reward  # type: ignore[attr-defined]
        n_s = self.obs_dim + self.goal_dim
        self.agent = DDPGAgent.create(
            n_s, self.act_dim, hidden=cfg.hidden, actor_lr=cfg.actor_lr, critic_lr=cfg.critic_lr
        )
        norm = RunningNormalizer if cfg.normalize else IdentityNormalizer
        self.o_norm = norm(self.obs_dim, clip=cfg.clip_obs)
        self.g_norm = norm(self.goal_dim, clip=cfg.clip_obs)
        self.replay = EpisodeReplay(
            capacity_episodes=cfg.buffer_episodes, horizon=EPISODE_STEPS,
            obs_dim=self.obs_dim, goal_dim=self.goal_dim, act_dim=self.act_dim,
        )
        self.rng = learner_rng(cfg.seed)
        self.target_clip = (
            (R_MIN / (1.0 - cfg.gamma), R_MAX / (1.0 - cfg.gamma)) if cfg.target_clip else None
        )
        # counters (all restored on resume)
        self.epoch = 0
        self.episodes = 0
        self.env_steps = 0
        self.updates = 0
        self.cycles = 0
        self.wall_s = 0.0
        self.epoch_successes = []
        self.epoch_stats = []
        self.metrics = []
        self.tblog: Any = None  # an esdrl.rl.tblog.TensorBoardLogger when asked for
        # Overlapped collection (cfg.collectors >= 1; restored on resume): P_{k-1}, the
        # policy the in-flight episodes act with, and each collector's exploration
        # generator after the last received episodes.
        self.pool: CollectorPool | None = None
        self.lagged_policy = self._published = self.published_policy()
        self.collector_rng = collector_rng_states(cfg.seed, cfg.collectors)
        self.init = None  # where the networks started from (init_from); None: a fresh init

    # -- acting ---------------------------------------------------------------------------
    def _rollout(
        self, seeds: list[int], exploring: bool
    ) -> tuple[dict[str, NDArray[Any]], NDArray[Any]]:
        """One episode in each env (lockstep); returns the episode arrays and final d2.
        Exploring episodes run in the training envs, the others in the nominal ones. The
        actor acts in numpy from a copy of its current weights, as in the collectors."""
        envs = self.envs if exploring else self.eval_envs
        mu = NumpyActor.of(self.agent.actor)
        o_norm, g_norm = self.o_norm, self.g_norm

        def act(o: NDArray[Any], g: NDArray[Any]) -> NDArray[np.float32]:
            a = mu(np.concatenate([o_norm(o), g_norm(g)], axis=-1))
            if exploring:
                return explore(a, self.cfg.noise_std, self.cfg.random_eps, self.rng)
            return a

        return run_episodes(envs, seeds, act, self.obs_dim, self.goal_dim, self.act_dim)

    # -- learning -------------------------------------------------------------------------
    def _batch(self) -> Batch:
        cfg = self.cfg
        b = self.replay.sample(cfg.batch_size, self.rng, self.reward_fn, cfg.her_ratio,
                               n_step=cfg.n_step, gamma=cfg.gamma)
        g = self.g_norm(b["g"])  # one goal for s and s'
        return Batch(
            s=torch.from_numpy(np.concatenate([self.o_norm(b["o"]), g], axis=-1)),
            a=torch.from_numpy(b["a"]),
            r=torch.from_numpy(b["r"]),
            s2=torch.from_numpy(np.concatenate([self.o_norm(b["o2"]), g], axis=-1)),
            d=torch.zeros(cfg.batch_size),  # Fetch episodes never terminate
            discount=torch.from_numpy(b["disc"]) if "disc" in b else None,
        )

    def lr_factor(self) -> float:
        """The learning-rate schedule's factor now: 1 for ``constant``; otherwise from 1 to
        ``lr_final`` over ``n_epochs`` of env steps, linearly or by a half cosine."""
        cfg = self.cfg
        if cfg.lr_schedule == "constant":
            return 1.0
        total = cfg.n_epochs * cfg.episodes_per_epoch * EPISODE_STEPS
        x = min(1.0, self.env_steps / total)
        w = 1.0 - x if cfg.lr_schedule == "linear" else 0.5 * (1.0 + math.cos(math.pi * x))
        return cfg.lr_final + (1.0 - cfg.lr_final) * w

    def _learn(self) -> None:
        cfg = self.cfg
        if cfg.lr_schedule != "constant":
            f = self.lr_factor()
            for opt, lr in ((self.agent.actor_opt, cfg.actor_lr),
                            (self.agent.critic_opt, cfg.critic_lr)):
                for group in opt.param_groups:
                    group["lr"] = lr * f
        stats = ddpg_cycle(
            self.agent, (self._batch() for _ in range(cfg.updates_per_cycle)),
            gamma=cfg.gamma, tau=cfg.tau, action_l2=cfg.action_l2,
            target_clip=self.target_clip, target_every=cfg.target_every,
        )
        self.epoch_stats.extend(stats)
        self.updates += len(stats)

    def _start_collectors(self) -> CollectorPool:
        cur = self.published_policy()
        pool = CollectorPool(self.cfg, n_actor=cur.actor.size, n_norm=cur.norm.size)
        self.pool, self._published = pool, cur
        # P_{k-1} runs E_{k+1}, P_k runs E_{k+2} (k = cycles done; P_{-1} = P_0)
        pool.start(self.cycles, self.episodes, self.lagged_policy, cur, self.collector_rng)
        return pool

    def close(self) -> None:
        """Stop the collector processes, if any (a later :meth:`cycle` restarts them)."""
        if self.pool is not None:
            pool, self.pool = self.pool, None
            pool.close()

    def __enter__(self) -> Trainer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def cycle(self) -> None:
        cfg = self.cfg
        if cfg.collectors:
            pool = self.pool or self._start_collectors()
            ep, outcome, self.collector_rng = pool.receive()  # E_k, acted with P_{k-2}
            if len(self.collector_rng) != cfg.collectors:
                raise RuntimeError("collectors returned the wrong number of generator states")
        else:
            seeds = [
                episode_seed(cfg.seed, STREAM_TRAIN, self.episodes + i)
                for i in range(cfg.n_envs)
            ]
            set_randomize_widths(cfg, self.envs, self.episodes)
            ep, outcome = self._rollout(seeds, exploring=True)
        self.replay.add(ep)
        self.o_norm.update(ep["o"])
        self.g_norm.update(np.concatenate([ep["g"].reshape(-1, self.goal_dim),
                                           ep["ag"].reshape(-1, self.goal_dim)]))
        self.episodes += cfg.n_envs
        self.env_steps += cfg.n_envs * EPISODE_STEPS
        self.epoch_successes.extend(outcome[:, 0].tolist())
        self.cycles += 1
        if self.cycles >= cfg.learning_starts:
            self._learn()
        if self.pool is not None:  # P_k, for E_{k+2}; the in-flight E_{k+1} acts with P_{k-1}
            p = self.published_policy()
            self.pool.publish(self.cycles, self.episodes, p)
            self.lagged_policy, self._published = self._published, p

    def evaluate(self, episodes: int, stream: int, *key: int) -> tuple[float, float]:
        """Success rate and mean final d2 of the deterministic policy."""
        if episodes == 0:
            return math.nan, math.nan
        results = []
        n = self.cfg.n_envs
        for start in range(0, episodes, n):
            k = min(n, episodes - start)
            seeds = [episode_seed(self.cfg.seed, stream, *key, start + i) for i in range(k)]
            _, outcome = self._rollout(seeds, exploring=False)
            results.append(outcome)
        res = np.concatenate(results)
        return float(res[:, 0].mean()), float(res[:, 1].mean())

    def end_epoch(self) -> dict[str, float]:
        cfg = self.cfg
        eval_sr, eval_d2 = self.evaluate(cfg.eval_episodes, STREAM_EVAL_IN_TRAINING, self.epoch)
        stats = self.epoch_stats
        row = {
            "epoch": self.epoch + 1,
            "episodes": self.episodes,
            "env_steps": self.env_steps,
            "updates": self.updates,
            "wall_s": round(self.wall_s, 2),
            "success_rate": float(np.mean(self.epoch_successes)),
            "eval_success_rate": eval_sr,
            "eval_final_d2": eval_d2,
            "critic_loss": float(np.mean([s.critic_loss for s in stats])) if stats else math.nan,
            "actor_loss": float(np.mean([s.actor_loss for s in stats])) if stats else math.nan,
            "q_mean": float(np.mean([s.q_mean for s in stats])) if stats else math.nan,
        }
        self.metrics.append(row)
        self.epoch += 1
        self.epoch_successes, self.epoch_stats = [], []
        return row

    # -- persistence ----------------------------------------------------------------------
    def policy_meta(self) -> dict[str, Any]:
        return {
            "env_id": self.cfg.env_id,
            "task": self.cfg.task,
            "obs_dim": self.obs_dim,
            "goal_dim": self.goal_dim,
            "act_dim": self.act_dim,
            "hidden": list(self.cfg.hidden),
            "config": self.cfg.to_dict(),
            "epochs": self.epoch,
            "env_steps": self.env_steps,
            "updates": self.updates,
            "wall_s": round(self.wall_s, 2),
            **({"init": self.init} if self.init is not None else {}),
        }

    def policy(self) -> Policy:
        return Policy(self.agent.actor, self.o_norm, self.g_norm, self.policy_meta())

    def export(self) -> None:
        """Policy export and metrics CSV: all three checked before the first is renamed
        into place (:func:`esdrl.storage.atomic.write_files`)."""
        files: dict[Path, atomic.Content] = {
            self.run_dir / name: blob for name, blob in policy_file_contents(
                self.agent.actor, self.o_norm, self.g_norm, self.policy_meta()).items()}
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(self.metrics)
        files[self.run_dir / METRICS] = buf.getvalue()
        atomic.write_files(files)

    def save(self) -> None:
        """Policy export, metrics CSV and a new checkpoint generation (see
        :mod:`esdrl.rl.checkpoint` for why a kill at any point leaves a complete one)."""
        remove_leftovers(self.run_dir)
        remove_leftovers(self.run_dir / SNAPSHOTS)
        self.export()
        self.save_checkpoint()

    def save_snapshot(self) -> Path:
        """The current policy as ``snapshots/epoch-NNNN/`` (a loadable policy folder)."""
        out = self.run_dir / SNAPSHOTS / f"epoch-{self.epoch:04d}"
        tmp = out.with_name(f".{out.name}.tmp")  # complete before it takes the final name
        remove_leftovers(out.parent)
        save_policy(tmp, self.agent.actor, self.o_norm, self.g_norm, self.policy_meta())
        replace_dir(tmp, out)
        return out

    # -- driver ---------------------------------------------------------------------------
    def run(
        self,
        *,
        max_minutes: float | None = None,
        progress: bool = True,
        stop_after_cycles: int | None = None,
    ) -> TrainResult:
        """Train until ``n_epochs`` or the budget; ``stop_after_cycles`` simulates a kill
        after that many cycles (it checkpoints first, as a budget stop does)."""
        cfg = self.cfg
        total = cfg.n_epochs * cfg.episodes_per_epoch
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, initial=self.episodes, unit="ep", dynamic_ncols=True,
                       desc=f"{cfg.task}/{cfg.preset}")
        start = time.perf_counter()
        wall0 = self.wall_s
        deadline = None if max_minutes is None else start + 60.0 * max_minutes
        last_eval = self.metrics[-1]["eval_success_rate"] if self.metrics else math.nan
        try:
            with _sigint_requests_stop(self):
                stopped_early = self._loop(bar, start, wall0, deadline, stop_after_cycles,
                                           last_eval)
                self.wall_s = wall0 + time.perf_counter() - start
                self.save()
        finally:  # returns, exceptions, Ctrl-C, budget: no collector outlives the run
            self.close()
        if bar is not None:
            bar.close()
        finished = self.epoch >= cfg.n_epochs and not stopped_early
        try:
            from esdrl.rl.plots import plot_training_curve

            plot_training_curve(self.metrics, self.run_dir / "curve.png", title=f"{cfg.env_id}")
        except ImportError:  # pragma: no cover - matplotlib is a dependency
            pass
        return TrainResult(self.run_dir, self.epoch, self.env_steps, self.updates,
                           self.wall_s, finished, self.metrics,
                           interrupted=stopped_early and self.stop_requested)

    def _loop(
        self, bar: Any, start: float, wall0: float, deadline: float | None,
        stop_after_cycles: int | None, last_eval: float,
    ) -> bool:
        """Cycles until done; True if stopped early (budget, simulated kill, Ctrl-C)."""
        cfg = self.cfg
        while self.epoch < cfg.n_epochs:
            out_of_time = deadline is not None and time.perf_counter() >= deadline
            if (out_of_time or self.stop_requested
                    or (stop_after_cycles is not None and stop_after_cycles <= 0)):
                return True
            if stop_after_cycles is not None:
                stop_after_cycles -= 1
            self.cycle()
            self.wall_s = wall0 + time.perf_counter() - start
            if bar is not None:  # live: success so far in this epoch, last epoch's eval
                bar.update(cfg.n_envs)
                bar.set_postfix(epoch=self.epoch + 1, sr=f"{np.mean(self.epoch_successes):.2f}",
                                eval=f"{last_eval:.2f}", refresh=False)
            if len(self.epoch_successes) >= cfg.episodes_per_epoch:
                row = self.end_epoch()
                last_eval = row["eval_success_rate"]
                if self.tblog is not None:
                    self.tblog.log_epoch(row)
                self.wall_s = wall0 + time.perf_counter() - start
                # The snapshot first: a kill before the checkpoint then redoes both.
                if self.snapshot_every and self.epoch % self.snapshot_every == 0:
                    self.save_snapshot()
                self.save()
        return False


def train(
    cfg: TrainConfig,
    run_dir: str | Path,
    *,
    resume: bool = False,
    max_minutes: float | None = None,
    progress: bool = True,
    snapshot_every: int | None = None,
    tensorboard: str | Path | None = None,
    init: str | Path | None = None,
) -> TrainResult:
    """Train (or resume) a run in ``run_dir``; see :class:`Trainer`. ``snapshot_every=N``
    also keeps the policy of every N-th epoch under ``run_dir/snapshots/epoch-NNNN/``;
    ``tensorboard=DIR`` also logs each epoch row to TensorBoard (:mod:`esdrl.rl.tblog`);
    ``init=RUN`` starts a new run from the networks of run folder RUN
    (:meth:`Trainer.init_from`; a resumed run keeps the start it had)."""
    if init is not None and resume:
        raise ValueError(f"init={str(init)!r}: only a new run starts from another run's "
                         "networks; a resumed run continues from its own checkpoint")
    check_max_minutes(max_minutes)
    # A bad source is refused before the output folder is made; it is read once.
    start = None if init is None else init_source(Path(init), cfg)
    trainer = Trainer(cfg, run_dir, snapshot_every=snapshot_every, new_run=not resume)
    try:
        if resume:
            trainer.load()
            trainer.export()  # heals a policy/metrics pair a kill left half-written
        elif init is not None:
            trainer.init_from(init, start)
    except BaseException:  # refused (nothing to resume): a folder the claim made goes
        trainer._release_dir()
        raise
    if tensorboard is not None:
        from esdrl.rl.tblog import TensorBoardLogger

        trainer.tblog = TensorBoardLogger(tensorboard, config=cfg.to_dict())
    try:
        return trainer.run(max_minutes=max_minutes, progress=progress)
    finally:
        if trainer.tblog is not None:
            trainer.tblog.close()
