"""Cost of a DDPG update: the learner before issue 22 against each change and as shipped.

Prints, from one run, the time per update (median over interleaved repeats) of

* ``before`` -- the update and optimisers as esdrl had them before issue 22, copied here
  verbatim (Adam ``foreach=True``, the critic's ``requires_grad`` switched off around the
  actor step, the TD targets computed inside every update);
* one row per change alone on top of ``before``: the changes kept, and the ones tried
  that did not pay (marked ``not kept``);
* ``after`` -- what the trainer runs now: :func:`esdrl.rl.ddpg.ddpg_cycle` with
  :meth:`DDPGAgent.create`;

with each one's ratio to ``before``. A timed block is one cycle: the preset's
``updates_per_cycle`` updates on fresh minibatches and its Polyak step(s). Each variant's
block is timed back to back with a block of ``before`` (in alternating order), so the
pair sees the same load from other processes; the ratio is the median of the pairs'
ratios, with its interquartile range. Times are CPU time of this thread
(``time.thread_time``; torch runs on this one thread), the wall-clock ratio beside it.

Every variant and its ``before`` start from the same weights and run the same minibatches;
the ``weights`` column says whether the pair ends with bit-identical actor and critic
weights after all the timed cycles (``exact``) or not (``rounding``: fused Adam rounds
otherwise).

    python benchmarks/update_cost.py [--preset fast] [--threads 1] [--repeats 15]

The nets and minibatches are the preset's (``fast``: 2x256 LayerNorm actor and critic,
batch 256, TD targets clipped, action L2 penalty, Polyak once per cycle).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import nn

import esdrl.envs  # noqa: F401  (the task registry the presets check)
from esdrl.rl import preset
from esdrl.rl.config import TrainConfig
from esdrl.rl.ddpg import Batch, DDPGAgent, UpdateStats, ddpg_cycle, polyak

N_STATE, N_ACTION = 25 + 3, 4  # Fetch: observation + goal, action
R_MIN, R_MAX = -2.0, 2.0


# -- the update before issue 22, verbatim (esdrl.rl.ddpg at commit f278932) -----------------
def update_before(
    agent: DDPGAgent, batch: Batch, *, gamma: float, tau: float, action_l2: float = 0.0,
    target_clip: tuple[float, float] | None = None, update_targets: bool = True,
) -> UpdateStats:
    actor, critic = agent.actor, agent.critic
    with torch.no_grad():
        disc = gamma if batch.discount is None else batch.discount
        y = batch.r + disc * (1.0 - batch.d) * agent.critic_target(
            batch.s2, agent.actor_target(batch.s2)
        )
        if target_clip is not None:
            y = y.clamp(*target_clip)
    q = critic(batch.s, batch.a)
    critic_loss = (q - y).pow(2).mean()
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    agent.critic_opt.step()
    for p in critic.parameters():
        p.requires_grad_(False)
    pi = actor(batch.s)
    actor_loss = -critic(batch.s, pi).mean()
    if action_l2 > 0.0:
        actor_loss = actor_loss + action_l2 * pi.pow(2).mean()
    agent.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward()
    agent.actor_opt.step()
    for p in critic.parameters():
        p.requires_grad_(True)
    if update_targets:
        polyak(agent.actor_target, actor, tau)
        polyak(agent.critic_target, critic, tau)
    return UpdateStats(critic_loss.item(), actor_loss.item(), q.detach().mean().item())


# -- the same update with single changes switched on (each keeps the maths) ----------------
def update_variant(
    agent: DDPGAgent, batch: Batch, *, gamma: float, tau: float, action_l2: float = 0.0,
    target_clip: tuple[float, float] | None = None, update_targets: bool = True,
    y: torch.Tensor | None = None, backward_inputs: bool = False, one_sync: bool = False,
    mse: bool = False, no_done: bool = False,
) -> UpdateStats:
    actor, critic = agent.actor, agent.critic
    if y is None:
        with torch.no_grad():
            disc = gamma if batch.discount is None else batch.discount
            q_next = agent.critic_target(batch.s2, agent.actor_target(batch.s2))
            y = batch.r + disc * (q_next if no_done else (1.0 - batch.d) * q_next)
            if target_clip is not None:
                y = y.clamp(*target_clip)
    q = critic(batch.s, batch.a)
    critic_loss = nn.functional.mse_loss(q, y) if mse else (q - y).pow(2).mean()
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    agent.critic_opt.step()
    if not backward_inputs:
        for p in critic.parameters():
            p.requires_grad_(False)
    pi = actor(batch.s)
    actor_loss = -critic(batch.s, pi).mean()
    if action_l2 > 0.0:
        actor_loss = actor_loss + action_l2 * pi.pow(2).mean()
    agent.actor_opt.zero_grad(set_to_none=True)
    if backward_inputs:
        actor_loss.backward(inputs=list(actor.parameters()))
    else:
        actor_loss.backward()
    agent.actor_opt.step()
    if not backward_inputs:
        for p in critic.parameters():
            p.requires_grad_(True)
    if update_targets:
        polyak(agent.actor_target, actor, tau)
        polyak(agent.critic_target, critic, tau)
    if one_sync:
        stats = torch.stack([critic_loss.detach(), actor_loss.detach(), q.detach().mean()])
        return UpdateStats(*stats.tolist())
    return UpdateStats(critic_loss.item(), actor_loss.item(), q.detach().mean().item())


Cycle = Callable[[DDPGAgent, Sequence[Batch]], None]


def stack_batches(batches: Sequence[Batch]) -> Batch:
    def cat(field: str) -> torch.Tensor:
        return torch.cat([getattr(b, field) for b in batches])

    return Batch(cat("s"), cat("a"), cat("r"), cat("s2"), cat("d"))


def cycles(cfg: TrainConfig) -> dict[str, tuple[str, Callable[[DDPGAgent], DDPGAgent], Cycle]]:
    """name -> (kept?, how to derive the variant's agent from the shipped one, one cycle)."""
    clip = (R_MIN / (1 - cfg.gamma), R_MAX / (1 - cfg.gamma)) if cfg.target_clip else None
    kw: dict[str, Any] = dict(gamma=cfg.gamma, tau=cfg.tau, action_l2=cfg.action_l2,
                              target_clip=clip)
    per_update = cfg.target_every == "update"

    def adam(**options: Any) -> Callable[[DDPGAgent], DDPGAgent]:
        def make(agent: DDPGAgent) -> DDPGAgent:
            a = copy.deepcopy(agent)
            a.actor_opt = torch.optim.Adam(a.actor.parameters(), lr=cfg.actor_lr, **options)
            a.critic_opt = torch.optim.Adam(a.critic.parameters(), lr=cfg.critic_lr, **options)
            return a
        return make

    foreach = adam(foreach=True)

    def inplace_relu(agent: DDPGAgent) -> DDPGAgent:
        a = foreach(agent)
        for net in a.modules().values():
            for m in net.modules():
                if isinstance(m, nn.ReLU):
                    m.inplace = True
        return a

    def loop(step: Callable[..., UpdateStats], **flags: Any) -> Cycle:
        def run(agent: DDPGAgent, batches: Sequence[Batch]) -> None:
            for b in batches:
                step(agent, b, **kw, **flags, update_targets=per_update)
            if not per_update:
                polyak(agent.actor_target, agent.actor, cfg.tau)
                polyak(agent.critic_target, agent.critic, cfg.tau)
        return run

    def targets_in_one_pass(agent: DDPGAgent, batches: Sequence[Batch]) -> None:
        # the target networks are fixed over a cycle: all its TD targets in one pass
        b_all = stack_batches(batches)
        with torch.no_grad():
            y = b_all.r + cfg.gamma * (1.0 - b_all.d) * agent.critic_target(
                b_all.s2, agent.actor_target(b_all.s2))
            if clip is not None:
                y = y.clamp(*clip)
        n = batches[0].r.shape[0]
        for i, b in enumerate(batches):
            update_variant(agent, b, **kw, update_targets=False, y=y[i * n:(i + 1) * n])
        polyak(agent.actor_target, agent.actor, cfg.tau)
        polyak(agent.critic_target, agent.critic, cfg.tau)

    def shipped(agent: DDPGAgent, batches: Sequence[Batch]) -> None:
        ddpg_cycle(agent, batches, **kw, target_every=cfg.target_every)

    out: dict[str, tuple[str, Callable[[DDPGAgent], DDPGAgent], Cycle]] = {
        "before": ("", foreach, loop(update_before)),
        "Adam fused=True": ("kept", adam(fused=True), loop(update_before)),
        "actor backward(inputs=actor params)": (
            "kept", foreach, loop(update_variant, backward_inputs=True)),
    }
    if not per_update:
        out["a cycle's TD targets in one pass"] = ("not kept", foreach, targets_in_one_pass)
    out |= {
        "Adam foreach=False (for-loop)": ("not kept", adam(foreach=False),
                                          loop(update_before)),
        "one sync for the 3 stats": ("not kept", foreach, loop(update_variant, one_sync=True)),
        "F.mse_loss for the critic loss": ("not kept", foreach, loop(update_variant, mse=True)),
        "no (1 - d) (Fetch: d = 0)": ("not kept", foreach, loop(update_variant, no_done=True)),
        "ReLU(inplace=True)": ("not kept", inplace_relu, loop(update_before)),
        "after (ddpg_cycle, as shipped)": ("", lambda a: copy.deepcopy(a), shipped),
    }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--cycles", type=int, default=4, help="distinct cycles of minibatches")
    ap.add_argument("--only", help="comma-separated parts of the variant names to time")
    args = ap.parse_args()
    cfg = preset(args.preset, "push")
    torch.set_num_threads(args.threads)
    n, bs = cfg.updates_per_cycle, cfg.batch_size
    gen = torch.Generator().manual_seed(1)

    def batch() -> Batch:  # normalised states, as the trainer's: clipped to +-5
        return Batch(
            s=(torch.randn(bs, N_STATE, generator=gen) * 2).clamp(-5, 5),
            a=torch.rand(bs, N_ACTION, generator=gen) * 2 - 1,
            r=-torch.rand(bs, generator=gen) * 2,
            s2=(torch.randn(bs, N_STATE, generator=gen) * 2).clamp(-5, 5),
            d=torch.zeros(bs),
        )

    data = [[batch() for _ in range(n)] for _ in range(args.cycles)]
    torch.manual_seed(cfg.seed)
    shipped = DDPGAgent.create(N_STATE, N_ACTION, hidden=cfg.hidden, actor_lr=cfg.actor_lr,
                               critic_lr=cfg.critic_lr)
    variants = cycles(cfg)
    names = [n for n in variants if n != "before"
             and (not args.only or any(part in n for part in args.only.split(",")))]
    make_before, run_before = variants["before"][1], variants["before"][2]
    # Each variant is timed against its own copy of "before", the two blocks back to back
    # (in alternating order), both agents running the same cycles: so each pair's ratio
    # sees the same load, and the pair's weights can be compared at the end.
    pairs = {name: (make_before(shipped), variants[name][1](shipped)) for name in names}
    cpu: dict[str, list[tuple[float, float]]] = {k: [] for k in names}
    wall: dict[str, list[tuple[float, float]]] = {k: [] for k in names}

    def timed(run: Cycle, agent: DDPGAgent, batches: Sequence[Batch]) -> tuple[float, float]:
        t0, w0 = time.thread_time(), time.perf_counter()
        run(agent, batches)
        return (time.thread_time() - t0) / n * 1e3, (time.perf_counter() - w0) / n * 1e3

    for name in names:  # warm-up: allocator, optimiser state
        run_before(pairs[name][0], data[0])
        variants[name][2](pairs[name][1], data[0])
    for rep in range(args.repeats):
        batches = data[rep % args.cycles]
        for name in names:
            ref, agent = pairs[name]
            if rep % 2:
                tv = timed(variants[name][2], agent, batches)
                tb = timed(run_before, ref, batches)
            else:
                tb = timed(run_before, ref, batches)
                tv = timed(variants[name][2], agent, batches)
            cpu[name].append((tb[0], tv[0]))
            wall[name].append((tb[1], tv[1]))

    def same(a: DDPGAgent, b: DDPGAgent) -> bool:
        return all(torch.equal(p, q) for net in ("actor", "critic")
                   for p, q in zip(getattr(a, net).parameters(), getattr(b, net).parameters(),
                                   strict=True))

    def med(xs: Sequence[float]) -> float:
        return statistics.median(xs)

    print(f"DDPG update, preset {cfg.preset}: batch {bs}, hidden {cfg.hidden}, "
          f"{n} updates per cycle, Polyak every {cfg.target_every}; torch {torch.__version__}, "
          f"{args.threads} thread(s); {args.repeats} repeats, each variant's cycle timed back "
          "to back with a cycle of before\n")
    print(f"{'variant':38s} {'CPU ms':>8s} {'before':>7s} {'ratio':>6s} {'IQR':>11s} "
          f"{'wall ms':>8s} {'ratio':>6s}  weights    tried")
    all_before = [b for name in names for b, _ in cpu[name]]
    print(f"{'before':38s} {med(all_before):8.3f} {'':7s} {1:6.3f} {'':11s} "
          f"{med([b for name in names for b, _ in wall[name]]):8.3f} {1:6.3f}")
    for name in names:
        ratios = sorted(v / b for b, v in cpu[name])
        q1, q3 = ratios[len(ratios) // 4], ratios[(3 * len(ratios)) // 4]
        wratio = med([v / b for b, v in wall[name]])
        exact = "exact" if same(*pairs[name]) else "rounding"
        print(f"{name:38s} {med([v for _, v in cpu[name]]):8.3f} "
              f"{med([b for b, _ in cpu[name]]):7.3f} {med(ratios):6.3f} "
              f"{q1:5.3f}-{q3:5.3f} {med([v for _, v in wall[name]]):8.3f} {wratio:6.3f}  "
              f"{exact:9s}  {variants[name][0]}")


if __name__ == "__main__":
    main()
