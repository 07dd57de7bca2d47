"""Training configuration and presets.

:class:`TrainConfig` holds every knob of the trainer, validated once at construction.
Presets are configurations of the one trainer, never copies of it:

* ``paper`` -- DDPG exactly as the paper states it (Table ``ddpg_params``): dense reward,
  no relabelling, no normalisation, gamma 0.99, learning rates 1e-4, |D| = 1e6, batch 256,
  tau 0.005, exploration N(0, 0.1), one gradient step per environment step.
* ``fast`` -- the same networks and the same dense reward, plus the departures below,
  each there because the paper's recipe alone learns slowly (HER paper, section 4.4: DDPG
  with a shaped reward and no relabelling solved neither Fetch task):

  - hindsight relabelling ("future", k = 4, so 80% of a batch) through the task's own
    ``compute_reward`` -- the paper's reward is goal-conditioned, so relabelling is exact;
  - observation and goal normalisation by running statistics, clipped to +-5;
  - gamma 0.98, learning rates 1e-3, an action L2 penalty of 1.0 and 30% uniformly random
    exploratory actions on top of N(0, 0.2) noise (the HER baselines' Fetch settings);
  - TD targets clipped to the returns' range [r_min, r_max] / (1 - gamma);
  - an update-to-data ratio of 0.4 (40 updates per cycle of 2 episodes) and one Polyak
    step of tau = 0.05 per cycle: the learner costs ~6 ms per update here and the
    simulator ~0.7 ms per step, so one update per step would spend 90% of the wall-clock
    in the learner.
* ``fast-overlap`` -- ``fast`` with one collector process (``collectors=1``): the
  episodes run in a second process one cycle ahead of the learner, so simulation and
  gradient steps overlap on two cores. Each cycle's episodes act with the policy of two
  cycles back instead of one (fixed by the schedule, so runs stay reproducible and
  ``--resume`` exact; :mod:`esdrl.rl.collector`). Any preset takes
  ``--set collectors=C`` (C dividing ``n_envs``); ``collectors=0`` is the in-process loop.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

from esdrl.envs import TASKS
from esdrl.rl.seeding import SEED_MAX

__all__ = ["PRESETS", "TrainConfig", "preset"]


@dataclass(frozen=True)
class TrainConfig:
    """Every setting of a training run (written beside its results)."""

    task: str = "push"
    """``push`` or ``pick-and-place``."""
    preset: str = "custom"
    """Name of the preset this config came from (informational)."""
    seed: int = 0
    """Seeds network init, exploration, replay sampling and every episode's reset."""
    n_epochs: int = 200
    """Epochs to train; an epoch is ``episodes_per_epoch`` episodes."""
    episodes_per_epoch: int = 100
    """The paper's epoch: 100 episodes, success rate logged per epoch."""
    n_envs: int = 1
    """Environments stepped in lockstep (one batched policy forward per step)."""
    updates_per_cycle: int = 50
    """Gradient steps after each cycle (one episode in each of the ``n_envs`` envs)."""
    batch_size: int = 256
    """Minibatch size N."""
    gamma: float = 0.99
    """Discount factor."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor mu."""
    critic_lr: float = 1e-4
    """Adam learning rate of the critic Q."""
    tau: float = 0.005
    """Polyak coefficient of the target networks."""
    target_every: Literal["update", "cycle"] = "update"
    """Apply the Polyak step after every gradient step, or once per cycle."""
    noise_std: float = 0.1
    """Std of the Gaussian exploration noise epsilon_t."""
    random_eps: float = 0.0
    """Probability of a uniformly random action instead of mu(s) + epsilon."""
    buffer_episodes: int = 20_000
    """Replay capacity in episodes (20,000 x 50 steps = the paper's 1e6 transitions)."""
    her_ratio: float = 0.0
    """Fraction of each minibatch relabelled with a future achieved goal (0: no HER)."""
    normalize: bool = False
    """Normalise observation and goal by running mean/std, clipped to +-``clip_obs``."""
    clip_obs: float = 5.0
    """Normalised observations and goals are clipped to +-this (with ``normalize``)."""
    action_l2: float = 0.0
    """Weight of the mean squared action in the actor loss."""
    target_clip: bool = False
    """Clip TD targets to [r_min, r_max] / (1 - gamma) of the paper's reward."""
    learning_starts: int = 1
    """Cycles collected before the first gradient step."""
    eval_episodes: int = 10
    """Deterministic test episodes after each epoch (seeds disjoint from training)."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and the critic (comma-separated on the CLI)."""
    torch_threads: int = 1
    """Threads for torch; 1 is as fast as 2 at batch 256 here and leaves a core free."""
    randomize: str | None = None
    """Domain randomisation of the training episodes, ``friction=LO:HI,mass=LO:HI,gain=LO:HI``
    (any subset; :mod:`esdrl.envs.randomize`), stored in canonical form; None: none. The
    in-training evaluation always runs on the nominal task."""
    randomize_ramp: int = 0
    """A curriculum for ``randomize``: training episode e draws its values with the ranges
    narrowed in log space to ``w = min(1, e / randomize_ramp)`` of their width about the
    nominal value 1 (``exp(w * U(ln LO, ln HI))``: episode 0 is the nominal task, episode
    ``randomize_ramp`` on the full ranges); 0: the full ranges from the first episode."""
    grasp_start: float = 0.0
    """Fraction of the training episodes (pick-and-place only) that start with the block
    held in the closed gripper (:class:`esdrl.envs.grasp_start.GraspedStart`); evaluation
    always starts as stock. 0: every episode starts as stock."""
    n_step: int = 1
    """TD targets over n-step returns, truncated at the time limit and uncorrected for the
    behaviour policy (:meth:`esdrl.rl.buffer.EpisodeReplay.sample`); 1: the one-step
    target of the paper."""
    lr_schedule: Literal["constant", "linear", "cosine"] = "constant"
    """Both learning rates over the run: constant, or decayed linearly / by a half cosine
    from ``actor_lr`` / ``critic_lr`` to ``lr_final`` times them at ``n_epochs``, by env
    steps done (so a resumed run continues the same schedule)."""
    lr_final: float = 0.1
    """Final learning rate of a decaying schedule, as a fraction of the initial one."""
    collectors: int = 0
    """Collector processes running the episodes beside the learner, one cycle ahead of it
    (each owns ``n_envs / collectors`` envs; :mod:`esdrl.rl.collector`); 0: collect in the
    learner's process between its updates. Results depend on the seed and this number."""

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"TrainConfig.{name}={getattr(self, name)!r}: {why}")

        if self.task not in TASKS:
            raise bad("task", f"unknown task; known: {sorted(TASKS)}")
        for name in ("n_epochs", "episodes_per_epoch", "n_envs", "batch_size",
                     "buffer_episodes", "learning_starts", "torch_threads", "n_step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise bad(name, "must be an integer >= 1")
        for name in ("updates_per_cycle", "eval_episodes", "seed", "collectors",
                     "randomize_ramp"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise bad(name, "must be an integer >= 0")
        if self.seed > SEED_MAX:
            raise bad("seed", f"must be an integer in [0, {SEED_MAX}]")
        if self.collectors and self.n_envs % self.collectors:
            raise bad("collectors", f"must divide n_envs={self.n_envs}")
        if self.episodes_per_epoch % self.n_envs:
            raise bad("episodes_per_epoch", f"must be a multiple of n_envs={self.n_envs}")
        if not (0.0 <= self.gamma < 1.0):
            raise bad("gamma", "must lie in [0, 1)")
        for name in ("actor_lr", "critic_lr", "clip_obs"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise bad(name, "must be finite and > 0")
        if not (0.0 < self.tau <= 1.0):
            raise bad("tau", "must lie in (0, 1]")
        for name in ("random_eps", "her_ratio"):
            if not (0.0 <= getattr(self, name) <= 1.0):
                raise bad(name, "must lie in [0, 1]")
        for name in ("noise_std", "action_l2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise bad(name, "must be finite and >= 0")
        if self.lr_schedule not in ("constant", "linear", "cosine"):
            raise bad("lr_schedule", "must be 'constant', 'linear' or 'cosine'")
        if not (math.isfinite(self.lr_final) and 0.0 <= self.lr_final <= 1.0):
            raise bad("lr_final", "must lie in [0, 1]")
        if self.target_every not in ("update", "cycle"):
            raise bad("target_every", "must be 'update' or 'cycle'")
        if not self.hidden or any((not isinstance(h, int)) or h < 1 for h in self.hidden):
            raise bad("hidden", "must be a non-empty tuple of positive integers")
        if self.randomize is not None:
            from esdrl.envs.randomize import parse_randomize

            try:
                spec = parse_randomize(self.randomize).spec()
            except ValueError as err:
                raise bad("randomize", str(err)) from None
            object.__setattr__(self, "randomize", spec)
        elif self.randomize_ramp:
            raise bad("randomize_ramp", "needs randomize (there are no ranges to widen)")
        g = self.grasp_start
        if isinstance(g, bool) or not isinstance(g, int | float) or not (
            math.isfinite(g) and 0.0 <= g <= 1.0
        ):
            raise bad("grasp_start", "must be a number in [0, 1]")
        if g and self.task != "pick-and-place":
            raise bad("grasp_start", f"only pick-and-place has a grasp (task={self.task!r})")

    def randomize_width(self, episode: int) -> float:
        """The width of the randomisation ranges for training episode ``episode`` (0-based):
        ``min(1, episode / randomize_ramp)``, 1 without a ramp (``randomize_ramp``)."""
        if not self.randomize_ramp:
            return 1.0
        return min(1.0, episode / self.randomize_ramp)

    @property
    def env_id(self) -> str:
        return TASKS[self.task]

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def field_docs(cls) -> dict[str, str]:
        """Each field's docstring (the string literal under it in this file), one line."""
        import ast
        from pathlib import Path

        tree = ast.parse(Path(__file__).read_text())
        node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls.__name__)
        docs: dict[str, str] = {}
        for a, b in zip(node.body, node.body[1:], strict=False):
            if (isinstance(a, ast.AnnAssign) and isinstance(a.target, ast.Name)
                    and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)
                    and isinstance(b.value.value, str)):
                docs[a.target.id] = " ".join(b.value.value.split())
        return docs

    def diff(self, saved: dict[str, Any], keys: Iterable[str]) -> dict[str, tuple[Any, Any]]:
        """``keys`` on which ``saved`` (a config as :meth:`to_dict` wrote it: a checkpoint's)
        differs from this one, as (saved, this). A field newer than ``saved`` counts as its
        default (what that run used)."""
        default, mine = TrainConfig().to_dict(), self.to_dict()
        return {k: (saved.get(k, default.get(k)), mine[k]) for k in keys
                if saved.get(k, default.get(k)) != mine[k]}

    def replace(self, **changes: Any) -> TrainConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(
        n_envs=1, updates_per_cycle=50, batch_size=256, gamma=0.99, actor_lr=1e-4,
        critic_lr=1e-4, tau=0.005, target_every="update", noise_std=0.1, random_eps=0.0,
        her_ratio=0.0, normalize=False, action_l2=0.0, target_clip=False,
    ),
    "fast": dict(
        n_envs=2, updates_per_cycle=40, batch_size=256, gamma=0.98, actor_lr=1e-3,
        critic_lr=1e-3, tau=0.05, target_every="cycle", noise_std=0.2, random_eps=0.3,
        her_ratio=0.8, normalize=True, action_l2=1.0, target_clip=True,
    ),
}
PRESETS["fast-overlap"] = {**PRESETS["fast"], "collectors": 1}


def preset(name: str, task: str = "push", **overrides: Any) -> TrainConfig:
    """The named preset for ``task``, with keyword overrides."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known: {sorted(PRESETS)}")
    return TrainConfig(task=task, preset=name, **{**PRESETS[name], **overrides})


def check_max_minutes(value: object) -> float | None:
    """A training budget in minutes: None (no budget) or a finite number > 0; else a
    ``ValueError`` naming ``max_minutes`` and the value. Torch-free, so that ``esdrl train``
    refuses a bad budget before torch loads."""
    if value is not None and not (
        not isinstance(value, bool) and isinstance(value, int | float)
        and math.isfinite(value) and value > 0
    ):
        raise ValueError(f"max_minutes={value!r}: must be a finite number > 0")
    return None if value is None else float(value)
