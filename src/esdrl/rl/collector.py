"""Training episodes, in the learner's process or in collector processes beside it.

:func:`run_episodes` runs one episode in each of a list of environments in lockstep (one
batched policy forward per step) and returns the episode arrays the replay stores;
:func:`training_envs` makes the environments training episodes run in. The trainer
(:mod:`esdrl.rl.train`) calls both in-process when ``cfg.collectors == 0``; with
``collectors = C >= 1`` a :class:`CollectorPool` runs them in C processes, each owning
``n_envs / C`` of the cycle's environments, so one core simulates while the other learns.

**The pipeline is fixed by the schedule, not by timing.** Let ``E_k`` be cycle k's
episodes, ``L_k`` cycle k's gradient steps and ``P_k`` the policy (actor weights and
normaliser statistics) the learner holds after ``L_k`` (``P_{-1} = P_0`` = the initial
one). The learner, in cycle k, waits for ``E_k``, stores it, updates the normaliser, runs
``L_k`` and publishes ``P_k``; meanwhile the collectors run ``E_{k+1}`` with ``P_{k-1}``:

    learner:    ... | recv E_k, L_k, publish P_k | recv E_{k+1}, L_{k+1}, publish P_{k+1} | ...
    collector:  ... | E_{k+1} with P_{k-1}       | E_{k+2} with P_k                       | ...

So episode ``E_k`` always acts with ``P_{k-2}`` (a one-cycle lag against the in-process
trainer, whose ``E_k`` acts with ``P_{k-1}``), whatever the processes' speeds. ``P_k``
goes to slot ``k mod 2`` of a shared-memory double buffer: the learner writes slot
``k mod 2`` only after receiving ``E_k``, the last episode that read it. Episodes come back
over a pipe and are stored in collector order, each collector's exploration noise comes
from its own generator (:func:`esdrl.rl.seeding.collector_rng_states`) and every episode's
reset seed is the in-process trainer's (:func:`esdrl.rl.seeding.episode_seed`), so a run is
a function of the seed and C alone. A checkpoint holds ``P_{k-1}`` and each collector's
generator state after ``E_k``; ``--resume`` restarts the collectors there and repeats
``E_{k+1}`` exactly.

**Processes.** Collectors start by multiprocessing's *spawn* method (a fresh interpreter:
no fork of a process holding torch's threads; this module and what a collector runs do
not import torch, so a collector's start does not pay for it), so a script that trains
with collectors guards its entry point with ``if __name__ == "__main__":``, as any
spawn-based code must; ``esdrl train`` does.

**Shutdown.** :meth:`CollectorPool.close` (called by the trainer on return, exception,
Ctrl-C and time budget alike) closes the pipes, waits briefly, then terminates and, if
need be, kills each process. A collector ignores SIGINT (Ctrl-C reaches the whole process
group; the learner handles it and stops the collectors itself), and exits on its own when
its pipe closes, so a learner killed with SIGKILL leaves no collector behind.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from esdrl.envs import EPISODE_STEPS
from esdrl.rl.config import TrainConfig
from esdrl.rl.normalizer import IdentityNormalizer, RunningNormalizer
from esdrl.rl.numpy_actor import NumpyActor
from esdrl.rl.seeding import STREAM_TRAIN, episode_seed

if TYPE_CHECKING:
    from esdrl.rl.networks import Actor

__all__ = [
    "CollectorError", "CollectorPool", "PolicyVector", "explore", "run_episodes",
    "space_dims", "training_envs",
]

_JOIN_S = 2.0  # grace before SIGTERM, then before SIGKILL

Act = Callable[[NDArray[Any], NDArray[Any]], NDArray[np.float32]]


class CollectorError(RuntimeError):
    """A collector process failed or died; the message names it and what happened."""


def explore(
    a: NDArray[np.float32], noise_std: float, random_eps: float, rng: np.random.Generator
) -> NDArray[np.float32]:
    """Exploratory actions: a_t = clip(mu(s_t) + epsilon_t), epsilon_t ~ N(0, sigma^2), each
    row replaced by a uniform random action with probability ``random_eps``."""
    a = a + noise_std * rng.standard_normal(a.shape).astype(np.float32)
    a = np.clip(a, -1.0, 1.0)
    if random_eps > 0:
        rand = np.asarray(rng.random(a.shape[0])) < random_eps
        a[rand] = rng.uniform(-1.0, 1.0, (int(rand.sum()), a.shape[1]))
    out: NDArray[np.float32] = a.astype(np.float32)
    return out


def training_envs(cfg: TrainConfig, n: int) -> list[gym.Env[Any, Any]]:
    """The ``n`` environments a run's training episodes act in: ``cfg``'s task, each
    wrapped in ``cfg.randomize``'s domain randomisation if it has one, then in
    ``cfg.grasp_start``'s grasped starts if it has them (outside, so that the grasp settles
    with the episode's drawn block mass)."""
    envs: list[gym.Env[Any, Any]] = [gym.make(cfg.env_id) for _ in range(n)]
    if cfg.randomize is not None:
        from esdrl.envs.randomize import DomainRandomization

        envs = [DomainRandomization(env, cfg.randomize) for env in envs]
    if cfg.grasp_start:
        from esdrl.envs.grasp_start import GraspedStart

        envs = [GraspedStart(env, cfg.grasp_start) for env in envs]
    return envs


def set_randomize_widths(cfg: TrainConfig, envs: Sequence[gym.Env[Any, Any]],
                         first: int) -> None:
    """Before training episodes ``first, first + 1, ...`` in ``envs``: each env's
    randomisation width for its episode (``cfg.randomize_ramp``'s curriculum); no-op without
    a ramp."""
    if not cfg.randomize_ramp:
        return
    for i, env in enumerate(envs):
        try:  # DomainRandomization's, wherever it sits in the wrapper chain
            set_width = env.get_wrapper_attr("set_width")
        except AttributeError:
            raise TypeError(f"training env {i} is not wrapped in DomainRandomization") from None
        set_width(cfg.randomize_width(first + i))


def space_dims(env: gym.Env[Any, Any]) -> tuple[int, int, int]:
    """Sizes of a Fetch task's observation, goal and action."""
    space = env.observation_space
    obs_dim = space["observation"].shape[0]  # type: ignore[index]
    goal_dim = space["desired_goal"].shape[0]  # type: ignore[index]
    act_dim = env.action_space.shape[0]  # type: ignore[index]
    return int(obs_dim), int(goal_dim), int(act_dim)


def run_episodes(
    envs: Sequence[gym.Env[Any, Any]], seeds: Sequence[int], act: Act,
    obs_dim: int, goal_dim: int, act_dim: int,
) -> tuple[dict[str, NDArray[Any]], NDArray[Any]]:
    """One episode in each of ``envs[:len(seeds)]`` (lockstep), reset with ``seeds``.

    Returns the arrays :class:`esdrl.rl.buffer.EpisodeReplay` stores (o, ag: T+1 steps;
    g, a, d1: T steps) and an (n, 2) array of each episode's final success and d2.
    """
    n, t_max = len(seeds), EPISODE_STEPS
    ep = {
        "o": np.zeros((n, t_max + 1, obs_dim), np.float32),
        "ag": np.zeros((n, t_max + 1, goal_dim), np.float32),
        "g": np.zeros((n, t_max, goal_dim), np.float32),
        "a": np.zeros((n, t_max, act_dim), np.float32),
        "d1": np.zeros((n, t_max), np.float32),
    }
    success = np.zeros(n)
    final_d2 = np.zeros(n)
    obs = [env.reset(seed=s)[0] for env, s in zip(envs, seeds, strict=False)]
    for t in range(t_max):
        o = np.stack([x["observation"] for x in obs])
        g = np.stack([x["desired_goal"] for x in obs])
        ep["o"][:, t], ep["ag"][:, t], ep["g"][:, t] = o, [x["achieved_goal"] for x in obs], g
        a = act(o, g)
        ep["a"][:, t] = a
        for i, env in enumerate(envs[:n]):
            obs[i], _, _, _, info = env.step(a[i])
            ep["d1"][i, t] = info["d1"]
            success[i], final_d2[i] = info["is_success"], info["d2"]
    ep["o"][:, t_max] = [x["observation"] for x in obs]
    ep["ag"][:, t_max] = [x["achieved_goal"] for x in obs]
    return ep, np.stack([success, final_d2], axis=1)


# -- the policy as flat vectors (what the shared-memory slots hold) ----------------------------
@dataclass(frozen=True)
class PolicyVector:
    """A published policy ``P_k``: the actor's parameters (float32, in ``parameters()``
    order) and the normalisers' mean and std (float64: [o mean, o std, g mean, g std])."""

    actor: NDArray[np.float32]
    norm: NDArray[np.float64]

    @classmethod
    def of(cls, actor: Actor, o_norm: RunningNormalizer, g_norm: RunningNormalizer
           ) -> PolicyVector:
        import torch  # the learner's side; a collector never calls this
        from torch.nn.utils import parameters_to_vector

        with torch.no_grad():
            vec = parameters_to_vector(actor.parameters()).numpy().astype(np.float32)
        norm = np.concatenate([o_norm.mean, o_norm.std, g_norm.mean, g_norm.std])
        return cls(vec, norm.astype(np.float64))


def _load_policy(p: PolicyVector, actor: NumpyActor, o_norm: RunningNormalizer,
                 g_norm: RunningNormalizer) -> None:
    actor.load(p.actor)
    no, ng = o_norm.size, g_norm.size
    o_norm.mean, o_norm.std = p.norm[:no].copy(), p.norm[no:2 * no].copy()
    g_norm.mean = p.norm[2 * no:2 * no + ng].copy()
    g_norm.std = p.norm[2 * no + ng:].copy()


class _Slots:
    """Two shared-memory policy slots (``P_k`` lives in slot ``k mod 2``)."""

    def __init__(self, ctx: Any, n_actor: int, n_norm: int) -> None:
        self.n_actor, self.n_norm = n_actor, n_norm
        self.actor_raw = ctx.RawArray("f", 2 * n_actor)
        self.norm_raw = ctx.RawArray("d", 2 * n_norm)

    def views(self) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        a = np.frombuffer(self.actor_raw, np.float32).reshape(2, self.n_actor)
        b = np.frombuffer(self.norm_raw, np.float64).reshape(2, self.n_norm)
        return a, b


# -- the collector process -----------------------------------------------------------------------
def _collector_main(
    index: int, cfg: TrainConfig, env_offset: int, n_envs: int,
    conn: Connection, slots: _Slots, rng_state: dict[str, Any],
) -> None:
    """A collector: for each ``("go", first_episode, slot)`` message, run one episode in
    each of its envs with the policy in ``slot`` and send the episodes back."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the learner handles Ctrl-C
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        envs = training_envs(cfg, n_envs)
        obs_dim, goal_dim, act_dim = space_dims(envs[0])
        actor = NumpyActor(obs_dim + goal_dim, act_dim, cfg.hidden)
        norm = RunningNormalizer if cfg.normalize else IdentityNormalizer
        o_norm, g_norm = norm(obs_dim, clip=cfg.clip_obs), norm(goal_dim, clip=cfg.clip_obs)
        rng = np.random.default_rng()
        rng.bit_generator.state = rng_state
        actor_slots, norm_slots = slots.views()

        def act(o: NDArray[Any], g: NDArray[Any]) -> NDArray[np.float32]:
            a = actor(np.concatenate([o_norm(o), g_norm(g)], axis=-1))
            return explore(a, cfg.noise_std, cfg.random_eps, rng)

        while True:
            _, first, slot = conn.recv()
            _load_policy(PolicyVector(actor_slots[slot].copy(), norm_slots[slot].copy()),
                         actor, o_norm, g_norm)
            seeds = [episode_seed(cfg.seed, STREAM_TRAIN, first + env_offset + i)
                     for i in range(n_envs)]
            set_randomize_widths(cfg, envs, first + env_offset)
            ep, outcome = run_episodes(envs, seeds, act, obs_dim, goal_dim, act_dim)
            conn.send(("ep", ep, outcome, rng.bit_generator.state))
    except (EOFError, BrokenPipeError, ConnectionResetError):
        return  # the learner closed the pipe (or died): nothing left to do
    except BaseException:
        try:
            conn.send(("error", f"collector {index}: {traceback.format_exc()}"))
        except OSError:
            pass


class CollectorPool:
    """C collector processes running the cycles' episodes one cycle ahead of the learner.

    ``start`` takes ``P_{k-1}``, ``P_k`` and the collectors' generator states after
    ``E_k`` (k = cycles done) and sets ``E_{k+1}`` and ``E_{k+2}`` going; then each
    :meth:`receive` returns the next cycle's episodes and each :meth:`publish` hands over
    the policy for the cycle after next. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, cfg: TrainConfig, *, n_actor: int, n_norm: int) -> None:
        if cfg.collectors < 1:  # (TrainConfig saw that they divide n_envs)
            raise ValueError(f"collectors={cfg.collectors!r}: must be >= 1")
        self.cfg, self.collectors, self.n_envs = cfg, cfg.collectors, cfg.n_envs
        self.ctx = mp.get_context("spawn")  # no fork of a process holding torch threads
        self.slots = _Slots(self.ctx, n_actor, n_norm)
        self.procs: list[Any] = []
        self.conns: list[Connection] = []

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs if p.pid is not None]

    def _write(self, slot: int, p: PolicyVector) -> None:
        a, b = self.slots.views()
        a[slot], b[slot] = p.actor, p.norm

    def start(self, cycles: int, episodes: int, prev: PolicyVector, cur: PolicyVector,
              rng_states: Sequence[dict[str, Any]]) -> None:
        """Start the collectors after ``cycles`` cycles (``episodes`` episodes) done."""
        if len(rng_states) != self.collectors:
            raise ValueError(f"{len(rng_states)} generator states for {self.collectors} "
                             "collectors")
        self._write((cycles - 1) % 2, prev)
        self._write(cycles % 2, cur)
        per = self.n_envs // self.collectors
        # Children start with SIGINT blocked, so a Ctrl-C while they import cannot kill
        # them before they ignore it (the signal mask survives fork and exec).
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            for j in range(self.collectors):
                mine, theirs = self.ctx.Pipe(duplex=True)
                proc = self.ctx.Process(
                    target=_collector_main, name=f"esdrl-collector-{j}", daemon=True,
                    args=(j, self.cfg, j * per, per, theirs, self.slots, rng_states[j]),
                )
                proc.start()
                theirs.close()
                self.procs.append(proc)
                self.conns.append(mine)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        self._go(episodes, (cycles - 1) % 2)
        self._go(episodes + self.n_envs, cycles % 2)

    def _go(self, first: int, slot: int) -> None:
        for conn in self.conns:
            conn.send(("go", first, slot))

    def publish(self, cycles: int, episodes: int, p: PolicyVector) -> None:
        """After cycle ``cycles`` (``episodes`` episodes stored): ``p`` = ``P_cycles`` runs
        ``E_{cycles+2}``, whose first episode has index ``episodes + n_envs``."""
        self._write(cycles % 2, p)
        self._go(episodes + self.n_envs, cycles % 2)

    def receive(self) -> tuple[dict[str, NDArray[Any]], NDArray[Any], list[dict[str, Any]]]:
        """The next cycle's episodes (collector order), outcomes and generator states."""
        eps, outcomes, states = [], [], []
        for j, (conn, proc) in enumerate(zip(self.conns, self.procs, strict=True)):
            try:
                msg = conn.recv()
            except (EOFError, ConnectionResetError):
                proc.join(_JOIN_S)
                raise CollectorError(
                    f"collector {j} (pid {proc.pid}) exited unexpectedly (exit code "
                    f"{proc.exitcode}); collectors start by multiprocessing's spawn method, so "
                    "a script that trains with collectors must guard its entry point with "
                    "`if __name__ == '__main__':`"
                ) from None
            if msg[0] == "error":
                raise CollectorError(msg[1])
            _, ep, outcome, state = msg
            eps.append(ep)
            outcomes.append(outcome)
            states.append(state)
        ep = {k: np.concatenate([e[k] for e in eps]) for k in eps[0]}
        return ep, np.concatenate(outcomes), states

    def close(self) -> None:
        """Stop every collector: close the pipes (a collector exits when its next send
        fails, after at most the episode it is running), wait, then SIGTERM, then SIGKILL."""
        for conn in self.conns:
            conn.close()
        for proc in self.procs:
            proc.join(_JOIN_S)
            if proc.is_alive():
                proc.terminate()
                proc.join(_JOIN_S)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for proc in self.procs:
            proc.close()
        self.procs, self.conns = [], []

    def __enter__(self) -> CollectorPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
