"""``atlas.md``: where each controller beats RL and where it loses: scoreboard and sentences.

The first screen is the answer: the scoreboard (per controller, its significant wins and
losses against RL-only apart for the tuning and the held-out families and by endpoint,
whether it meets "never worse" with Holm over every controller and with Holm over its own
cells and both endpoints, its envelope's size, and what it recovers where RL-only fails),
then one sentence per controller listing the cells (family, severity, rung) where it
differs significantly from RL-only on either endpoint (the metric's paired t-test, the
successes' McNemar exact test) after Holm's correction over every cell and both endpoints,
won and lost, grouped by family; then the envelope: per controller, the cells where it is
significantly worse than another controller (all pairs, both endpoints, Holm over all).
Where the atlas has a domain-randomised rung for a task, the first
screen then compares four arms (ES-DRL and RL-only, each on the top nominal rung and on
the DR rung): where DR beats ES-DRL and where the reverse holds. Then the method, the
rungs, and one table per family.

A template filled from :class:`~esdrl.experiments.atlas.claims.AtlasFindings` (computed
before, from the records), laid out as blocks of the one document model
(:mod:`esdrl.experiments.document`); nothing here is typed in by hand or computed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from esdrl.control import METHOD
from esdrl.experiments.atlas.claims import (
    ARMS,
    QUESTIONS,
    AtlasFindings,
    Breaks,
    EnvelopeCell,
    LawDuel,
    NominalIdentity,
    ScoreRow,
    arm_controller,
    dr_pairs,
    policy_of,
)
from esdrl.experiments.atlas.plan import AtlasPlan
from esdrl.experiments.compare import ALPHA, Comparison
from esdrl.experiments.document import Block, render_markdown
from esdrl.experiments.families import Family
from esdrl.experiments.metrics import Summary
from esdrl.experiments.palette import format_pm, label
from esdrl.rl.ladder import Rung
from esdrl.storage import atomic

__all__ = ["atlas_blocks", "dr_blocks", "dr_sentence", "envelope_sentence", "outcome_sentence",
           "rl_breaks_sentence", "scoreboard_blocks", "write_atlas_md"]


def _cells_text(cells: Sequence[Comparison], rungs: Sequence[str],
                severities: Mapping[str, Sequence[str]]) -> str:
    """``family at sev, sev (rungs; d2 a to b m); ...`` in family and severity order."""
    parts = []
    for fam, sevs in severities.items():
        fc = [c for c in cells if c.where["family"] == fam]
        if not fc:
            continue
        by_sev: list[str] = []
        for sev in sevs:
            pols = [c.where["policy"] for c in fc if c.where["severity"] == sev]
            if not pols:
                continue
            which = "every rung" if set(pols) >= set(rungs) and len(rungs) > 1 else ", ".join(
                p for p in rungs if p in pols)
            by_sev.append(f"{sev} ({which})")
        lo, hi = min(c.mean for c in fc), max(c.mean for c in fc)
        rng = f"{lo:+.3f} m" if math.isclose(lo, hi) else f"{lo:+.3f} to {hi:+.3f} m"
        parts.append(f"{fam} at {', '.join(by_sev)}, {fc[0].metric} {rng}")
    return "; ".join(parts)


def _cells(k: int) -> str:
    return f"{k} cell" + ("" if k == 1 else "s")


def outcome_sentence(
    controller: str, comparisons: Sequence[Comparison], rungs: Mapping[str, Sequence[str]],
    families: Sequence[Family],
) -> str:
    """The atlas's answer for one ES-DRL variant: its significant wins and losses vs RL."""
    mine = [c for c in comparisons if c.a == controller]
    wins = [c for c in mine if c.outcome == "win"]
    losses = [c for c in mine if c.outcome == "loss"]
    sev = {f.name: [s.label for s in f.severities] for f in families}
    task_of = {f.name: f.task for f in families}
    all_rungs = sorted({p for t in rungs.values() for p in t})

    def text(cells: Sequence[Comparison]) -> str:
        parts = []
        for task in dict.fromkeys(task_of.values()):
            tc = [c for c in cells if task_of[c.where["family"]] == task]
            if tc:
                parts.append(_cells_text(tc, list(rungs.get(task, all_rungs)),
                                         {f: s for f, s in sev.items() if task_of[f] == task}))
        return "; ".join(parts)

    name = label(controller)
    n = len(mine)
    if n == 0:
        return f"{name} was not compared with RL-only (no cells)."

    def by_endpoint(cells: Sequence[Comparison], outcome: str) -> str:
        k_m = sum(1 for c in cells if c.metric_outcome == outcome)
        k_s = sum(1 for c in cells if c.success_outcome == outcome)
        return f" ({cells[0].metric} in {k_m}, success in {k_s})" if cells else ""

    s = (f"**{name}** beats RL-only significantly in {len(wins)} of {_cells(n)}"
         + by_endpoint(wins, "win") + (f": {text(wins)}." if wins else "."))
    s += (f" It loses significantly in {_cells(len(losses))}" + by_endpoint(losses, "loss")
          + (f": {text(losses)}." if losses else "."))
    rest = n - len(wins) - len(losses)
    s += f" In the other {_cells(rest)} the difference is not significant."
    return s


def envelope_sentence(controller: str, cells: Sequence[EnvelopeCell], n_cells: int,
                      families: Sequence[Family], *, listed: int = 20) -> str:
    """Where ``controller`` is significantly worse than another controller: every cell with
    the controllers that beat it (up to ``listed`` cells), else the count per family."""
    name = label(controller)
    if not cells:
        return (f"**{name}** is significantly worse than another controller in none of its "
                f"{_cells(n_cells)}.")
    order = [f.name for f in families]
    cs = sorted(cells, key=lambda e: order.index(e.family) if e.family in order else len(order))
    out = (f"**{name}** is significantly worse than another controller in {len(cs)} of "
           f"{_cells(n_cells)}")
    if len(cs) <= listed:
        parts = [f"{e.family} {e.severity} {e.policy} (than "
                 + ", ".join(f"{label(c)} on {' and '.join(ends)}" for c, ends, _ in e.worse_than)
                 + ")" for e in cs]
    else:
        per = {f: sum(1 for e in cs if e.family == f) for f in dict.fromkeys(e.family for e in cs)}
        parts = [f"{f} {k}" for f, k in per.items()]
    return out + ": " + "; ".join(parts) + "."


def _family_counts(cells: Sequence[tuple[str, str, str]], families: Sequence[Family]) -> str:
    """``family k (split), ...`` in the families' order."""
    split = {f.name: f.split for f in families}
    per = {f.name: sum(1 for c in cells if c[0] == f.name) for f in families}
    return ", ".join(f"{f} {k} ({split[f]})" for f, k in per.items() if k)


def duel_sentence(d: LawDuel, families: Sequence[Family]) -> str:
    """``a`` against ``b``: the cells where each is significantly better, per family."""
    s = (f"**{label(d.a)}** against **{label(d.b)}** ({_cells(d.n_cells)}): better in "
         f"{len(d.a_better)}")
    s += f" ({_family_counts(d.a_better, families)})" if d.a_better else ""
    s += f", worse in {len(d.b_better)}"
    s += f" ({_family_counts(d.b_better, families)})" if d.b_better else ""
    return s + "."


def identity_sentence(x: NominalIdentity) -> str:
    share = f"{x.share:.1%}" if x.n else "n/a"
    return (f"**{label(x.controller)}** on the nominal severities: {x.same} of {x.n} "
            f"distinct episodes ({share}) are {label(x.reference)}'s bit for bit.")


def rl_breaks_sentence(breaks: Breaks) -> str:
    """Where RL-only with the rung first succeeds in fewer than half of the seeds, per
    family of the rung's task (the baseline the ES-DRL variants are measured against)."""
    rung = breaks.rung
    out = f"RL-only with {rung.task}'s strongest rung ({rung.name}) "
    if breaks.broken:
        out += "first succeeds in fewer than half of the seeds at " + "; ".join(
            f"{fam} at {sev} ({k}/{n})" for fam, sev, k, n in breaks.broken) + "."
        if breaks.held:
            out += " It keeps at least half at every severity of " + ", ".join(breaks.held) + "."
    else:
        out += "keeps at least half of its successes at every severity of every family."
    return out


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{x:.0%}"


def _never_worse(ok: bool | None, losses: int) -> str:
    return "n/a" if ok is None else "**yes**" if ok else f"no ({losses} losses)"


def _by_endpoint(counts: Mapping[str, int] | None) -> str:
    return "n/a" if counts is None else f"{counts.get('metric', 0)} / {counts.get('success', 0)}"


def scoreboard_blocks(rows: Sequence[ScoreRow]) -> list[Block]:
    """The scoreboard table and its legend."""
    table = []
    for r in rows:
        cells = [f"{r.wins[sp]} / {r.losses[sp]} of {r.cells[sp]}"
                 for sp in ("tuning", "held-out")]
        own = r.own_losses
        own_w = sum((r.own_wins or {}).values())
        table.append([label(r.controller), *cells,
                      f"{_by_endpoint(r.endpoint_wins)}; {_by_endpoint(r.endpoint_losses)}",
                      _never_worse(r.never_worse, sum(r.losses.values())),
                      _never_worse(r.never_worse_own, sum((own or {}).values()))
                      + ("" if own is None else f"; {own_w} wins"
                         + (f" in {len(r.own_win_families)} families"
                            if r.own_win_families is not None and own_w else "")),
                      "n/a" if r.envelope is None else str(r.envelope),
                      f"{r.fail_wins} of {r.fail_cells}",
                      f"{_pct(r.fail_success)} (RL-only {_pct(r.rl_fail_success)})"])
    return [
        Block("table", (["controller", "tuning families: wins / losses", "held-out families "
                         "(never tuned here): wins / losses",
                         "by endpoint: wins (metric / success); losses (metric / success)",
                         "never worse than RL-only",
                         "never worse, Holm over its own cells and both endpoints",
                         "envelope: cells worse than another controller",
                         "cells where RL-only fails: wins", "success there"], table)),
        Block("p", "Wins and losses: cells (family, severity, rung) where the controller "
                   "differs significantly from RL-only on either of the two co-primary "
                   "endpoints, the family's metric (paired t-test) and success (McNemar's "
                   "exact test on the seeds where only one of the two succeeds), after Holm's "
                   "correction over both endpoints of every cell of every controller; a cell "
                   "is a loss when either endpoint says the controller is worse. 'By "
                   "endpoint' counts each endpoint's verdicts apart (a cell can count on "
                   "both). 'Holm over its own cells' adjusts only that controller's tests "
                   "(both endpoints of its cells), the rule one new controller is held to. "
                   "The envelope: cells where it is significantly worse than some other "
                   "controller, every pair of controllers compared in every cell on both "
                   "endpoints with Holm over all of them (listed below). "
                   "Tuning families are the ones the ES settings "
                   "and the supervisor's parameters were chosen on (on sweep seeds, never on "
                   "these evaluation seeds); held-out families were never used to choose "
                   "anything. RL-only fails in a cell when it succeeds in fewer than half of "
                   "the seeds; 'success there' pools the episodes of those cells."),
    ]


def _rate(s: Summary) -> str:
    if s.n == 0:
        return "n/a"
    _, lo, hi, k = s.rates["success"]
    return f"{k}/{s.n} [{lo:.2f}, {hi:.2f}]"


def _mean(s: Summary, metric: str) -> str:
    m, h, n = s.means[metric]
    if n == 0:
        return "n/a"
    return format_pm(m, h, lo=0.0)  # a distance: the interval is cut at 0


def _cell(s: Summary | None, metric: str) -> str:
    """A DR table's cell: success (Wilson 95%); mean metric (95% t)."""
    if s is None or s.n == 0:
        return "n/a"
    return f"{_rate(s)}; {_mean(s, metric)}"


def _family_table(fam: Family, findings: AtlasFindings, rungs: Sequence[Rung],
                  controllers: Sequence[str]) -> list[Block]:
    variants = [r.controller for r in findings.scoreboard]
    head = ["severity", "rung"] + [label(c) for c in controllers] + [
        f"{label(v)} - RL (p Holm); success vs RL (p Holm)" for v in variants]
    cmp = {(c.where["severity"], c.where["policy"], c.a): c for c in findings.comparisons
           if c.where["family"] == fam.name}
    rows = []
    for sev in fam.severities:
        for rung in rungs:
            row = [sev.label, rung.name]
            for c in controllers:
                s = findings.cells.get((fam.name, sev.label, c, policy_of(c, rung.name)))
                if s is None:
                    row.append("n/a; n/a")
                else:
                    row.append(f"{_rate(s)}; {_mean(s, fam.metric)}")
            for v in variants:
                x = cmp.get((sev.label, rung.name, v))
                if x is None or not math.isfinite(x.mean):
                    row.append("n/a")
                    continue
                mark = {"win": " **win**", "loss": " **loss**"}.get(x.outcome, "")
                half = f" ± {x.half:.3f}" if math.isfinite(x.half) else ""
                p = f"{x.p_holm:.2g}" if math.isfinite(x.p_holm) else "n/a"
                ps = (f"; success {x.successes[0]} vs {x.successes[1]} "
                      f"({x.p_holm_success:.2g})" if math.isfinite(x.p_holm_success) else "")
                row.append(f"{x.mean:+.3f}{half} ({p}){ps}{mark}")
            rows.append(row)
    return [
        Block("h3", f"{fam.name} ({fam.split})"),
        Block("p", f"{fam.description}. Severity: {fam.axis}; horizon "
                   f"{fam.severities[0].env.horizon} steps; ES setting of `{fam.settings_key}`; "
                   f"cells show success (Wilson 95%) and mean {fam.metric} (m, 95% t); "
                   "differences are paired: the metric's (t-test) and the successes on the "
                   "same seeds (McNemar's exact test), each with its Holm-adjusted p."),
        Block("table", (head, rows)),
    ]


# -- the domain-randomisation screen --------------------------------------------------------
def _where(cells: Sequence[Comparison], families: Sequence[Family]) -> str:
    """``family at sev, sev (metric a to b m); ...`` in family and severity order."""
    parts = []
    for fam in families:
        fc = [c for c in cells if c.where["family"] == fam.name]
        if not fc:
            continue
        order = [s.label for s in fam.severities]
        sevs = sorted({c.where["severity"] for c in fc}, key=order.index)
        lo, hi = min(c.mean for c in fc), max(c.mean for c in fc)
        rng = f"{lo:+.3f} m" if math.isclose(lo, hi) else f"{lo:+.3f} to {hi:+.3f} m"
        parts.append(f"{fam.name} at {', '.join(sevs)} ({fc[0].metric} difference {rng})")
    return "; ".join(parts)


def _arm_name(arm: tuple[str, str], top: str, dr: str, variant: str) -> str:
    return f"{label(arm_controller(arm, variant))} on {top if arm[1] == 'nominal' else dr}"


def dr_sentence(
    question: str, comparisons: Sequence[Comparison], families: Sequence[Family], *,
    variant: str = METHOD,
) -> list[str]:
    """One generated sentence per (task, DR rung) for ``question``, from the comparisons
    (``variant``: the ES-DRL controller of the method's arms)."""
    a, b = QUESTIONS[question]
    v = variant
    out = []
    mine = [c for c in comparisons if c.where["question"] == question]
    for task, dr in dict.fromkeys((c.where["task"], c.where["dr"]) for c in mine):
        cs = [c for c in mine if c.where["task"] == task and c.where["dr"] == dr]
        top = cs[0].where["nominal"]
        na, nb = _arm_name(a, top, dr, v), _arm_name(b, top, dr, v)
        wa = [c for c in cs if c.outcome == "win"]
        wb = [c for c in cs if c.outcome == "loss"]
        n = len(cs)
        s = (f"**{na}** vs **{nb}** ({task}): {na} is significantly better in {len(wa)} of "
             f"{_cells(n)}" + (f": {_where(wa, families)}." if wa else "."))
        s += (f" {nb} is significantly better in {_cells(len(wb))}"
              + (f": {_where(wb, families)}." if wb else "."))
        s += f" In the other {_cells(n - len(wa) - len(wb))} the difference is not significant."
        out.append(s)
    return out


def dr_blocks(findings: AtlasFindings, families: Sequence[Family],
              rungs: Mapping[str, Sequence[Rung]], *, variant: str = METHOD) -> list[Block]:
    """The first screen's DR bullets, then one table per (task, DR rung) of the four arms."""
    pairs = dr_pairs(rungs)
    if not pairs:
        return []
    v = variant
    n_tests = sum(1 for c in findings.dr if math.isfinite(c.p))
    bullets = [s for q in QUESTIONS for s in dr_sentence(q, findings.dr, families, variant=v)]
    bullets.append(
        f"DR comparisons: paired over seeds, Holm-adjusted together over their {n_tests} "
        f"tests (a family of its own, apart from the heatmap's); DR rungs are trained "
        "under randomised dynamics and measured in distribution on the nominal task.")
    blocks = [Block("ul", bullets)]
    for task, top, dr in pairs:
        ranges = ", ".join(f"{k} {lo:g}-{hi:g}" for k, (lo, hi) in (dr.randomize or {}).items())
        head = ["family", "severity"] + [_arm_name(a, top.name, dr.name, v) for a in ARMS]
        rows = []
        for fam in (f for f in families if f.task == task):
            for sev in fam.severities:
                row = [fam.name, sev.label]
                for a in ARMS:
                    pol = top.name if a[1] == "nominal" else dr.name
                    row.append(_cell(findings.cells.get(
                        (fam.name, sev.label, arm_controller(a, v), pol)), fam.metric))
                rows.append(row)
        blocks += [
            Block("h4", f"{task}: {dr.name} (DR: {ranges}) against {top.name}"),
            Block("p", "Success (Wilson 95%); mean metric (m, 95% t)."),
            Block("table", (head, rows)),
        ]
    return blocks


# -- the document ---------------------------------------------------------------------------
def _history(runs: Sequence[Mapping[str, Any]]) -> str:
    """The runs that computed the episodes (``run.json`` ``runs``), when there were others,
    and the episodes taken from a published atlas.csv (``--reuse``)."""
    reused = "".join(f"; {r['reused_episodes']} taken from {r['reused_from']} (the same "
                     "episode definitions, by config hash)"
                     for r in runs if r.get("reused_episodes"))
    done = [r for r in runs if r.get("new_episodes")]
    if not done or (len(done) == 1 and done[0] is runs[-1]):
        return reused
    parts = ", ".join(f"{r['new_episodes']} in {float(r['episodes_wall_s']) / 60:.1f} min with "
                      f"{r.get('jobs', '?')} worker(s)" for r in done)
    return f"; all computed by {len(done)} run(s): {parts}{reused}"


def atlas_blocks(
    findings: AtlasFindings, plan: AtlasPlan, *, jobs: int, figures: Sequence[Path],
    n_records: int, episodes_wall_s: float, new_episodes: int,
    runs: Sequence[Mapping[str, Any]] = (),
) -> list[Block]:
    """The atlas's blocks: answer first, then method, rungs, tables and figures (``jobs``:
    the worker processes of this run)."""
    families, rungs, seeds = plan.families, plan.rungs, plan.seeds
    names = {t: [r.name for r in rs] for t, rs in rungs.items()}
    n_tests = (sum(1 for c in findings.comparisons if math.isfinite(c.p))
               + sum(1 for c in findings.comparisons if math.isfinite(c.p_success)))
    answer = [outcome_sentence(r.controller, findings.comparisons, names, families)
              for r in findings.scoreboard] or [
        "No controller but RL-only was run."]
    n_cells = {c: len({(x.where["family"], x.where["severity"], x.where["policy"])
                       for x in findings.pairs if c in (x.a, x.b)})
               for c in findings.envelope}
    n_pair_tests = (sum(1 for c in findings.pairs if math.isfinite(c.p))
                    + sum(1 for c in findings.pairs if math.isfinite(c.p_success)))
    env = [envelope_sentence(c, cells, n_cells[c], families)
           for c, cells in findings.envelope.items() if n_cells[c]]
    answer += [rl_breaks_sentence(b) for b in findings.breaks]
    dr = dr_blocks(findings, families, rungs) if findings.dr else []
    note = ([f"With {len(seeds)} seeds per cell hardly any difference can survive Holm's "
             "correction: this run checks the machinery; the full run's 20 seeds give the "
             "answer."] if len(seeds) < 5 else [])
    blocks = [
        Block("h1", "Robustness atlas: where does ES help the policy, and where does it hurt?"),
        Block("p",
              f"{'Quick' if plan.quick else 'Full'} run: {len(families)} shift families x "
              f"{sum(len(f.severities) for f in families)} severities x "
              f"{len(plan.controllers)} controllers x policy rungs x {len(seeds)} seeds "
              f"({seeds[0]}..{seeds[-1]}) = "
              f"{n_records} records from {len(plan.jobs)} distinct episodes ({new_episodes} "
              f"computed in this run, {episodes_wall_s / 60:.1f} min with {jobs} "
              f"worker(s){_history(runs)}). A cell is (family, severity, rung); significant "
              f"= Holm-adjusted paired p < {ALPHA:g} over all {n_tests} tests of the heatmap "
              "(both endpoints, the metric and success, of every cell)."
              + (f" The shifts ran on {plan.env}." if plan.env is not None else "")),
        Block("h2", "Scoreboard"),
        *scoreboard_blocks(findings.scoreboard),
        Block("h2", "The answer"),
    ]
    if dr:
        blocks += [Block("ul", answer), Block("h3", "Domain randomisation against ES-DRL"),
                   *dr]
        if note:
            blocks.append(Block("ul", note))
    else:
        blocks.append(Block("ul", answer + note))
    if env:
        blocks += [
            Block("h2", "Envelope: where each controller is worse than another"),
            Block("p", f"Every pair of controllers compared in every cell on both endpoints, "
                       f"Holm over all {n_pair_tests} tests ({len(findings.pairs)} pairs of "
                       "arms); a controller is worse than another in a cell when either "
                       "endpoint says so. Cells: family severity rung."),
            Block("ul", env),
        ]
    if findings.duels or findings.identity:
        blocks += [
            Block("h2", "Adaptation: the laws against each other and what they wrap"),
            Block("p", "From the envelope's pairs (every pair of controllers in every cell, "
                       "both endpoints, Holm over all): where one law on the same inner "
                       "controller is significantly better than the other, and where a "
                       "law helps or hurts the controller it wraps. Then, on each family's "
                       "nominal severity (no shift of the actuation), how many of a "
                       "composed controller's episodes are its inner controller's and "
                       "RL-only's bit for bit (the same final, mean and minimum d2 and "
                       "steps; each distinct episode once)."),
            Block("ul", [duel_sentence(d, families) for d in findings.duels]
                  + [identity_sentence(x) for x in findings.identity]),
        ]
    blocks += [
        Block("h2", "Method"),
        Block("p",
              "Every registered controller runs every family at every severity with every "
              "policy rung (ES-only, which uses no policy, once per family and severity) on "
              f"the same evaluation seeds {seeds[0]}..{seeds[-1]}. ES parameters are the family's "
              "settings key's, one setting for every severity, chosen by the sweep on sweep "
              "seeds of the tuning families (every severity) and never on a held-out family. "
              "Every episode runs under the workspace guard. Success "
              "= final d2 <= 0.05 m with the block on the table. Each controller but RL-only "
              "is compared with RL-only in every "
              "cell on two co-primary endpoints: the paired difference of the family's "
              "metric (final d2 for a fixed goal, mean d2 for a moving one; lower is "
              "better), with a 95% Student-t interval over seeds and the paired t-test's "
              "two-sided p-value, and success, by McNemar's exact test on the seeds where "
              "exactly one of the two succeeds (two-sided binomial test of those against "
              "1/2). The p-values of both endpoints of all cells of all controllers are "
              "adjusted together by Holm's step-down method (family-wise error 5%): a cell "
              "is a loss when either endpoint has adjusted p < 0.05 in RL-only's favour "
              "(a positive metric difference, or more seeds where only RL-only succeeds), "
              "else a win when either has it in the controller's favour. Unstable "
              f"episodes (simulation warnings): {findings.n_unstable}; blocks off the table: "
              f"{findings.n_off_table} of {n_records} records."),
        Block("h2", "Policy rungs"),
    ]
    rows = []
    for t, rs in rungs.items():
        for r in rs:
            if r.success is None:
                succ = "not measured (no rung.json)"
            else:
                ci = r.success_ci95 or (math.nan, math.nan)
                succ = f"{r.success:.3f} [{ci[0]:.3f}, {ci[1]:.3f}], {r.episodes}"
            kind = r.kind if r.randomize is None else "dr: " + ", ".join(
                f"{k} {lo:g}-{hi:g}" for k, (lo, hi) in r.randomize.items())
            rows.append([t, r.name, kind, succ,
                         f"{r.env_steps if r.env_steps is not None else 'n/a'}"])
    blocks.append(Block("table", (["task", "rung", "kind",
                                   "in-distribution success (95% CI, episodes)",
                                   "training env steps"], rows)))
    blocks.append(Block("h2", "Families"))
    for fam in families:
        blocks += _family_table(fam, findings, rungs[fam.task], plan.controllers)
    if figures:
        blocks += [Block("h2", "Figures"),
                   Block("imgs", [(p.as_posix(), p.stem) for p in figures])]
    return blocks


def write_atlas_md(path: Path, findings: AtlasFindings, plan: AtlasPlan, **layout: Any) -> Path:
    """Write ``atlas.md`` from the findings and the plan (``layout``: :func:`atlas_blocks`'s
    keywords)."""
    atomic.write_file(path, render_markdown(atlas_blocks(findings, plan, **layout)))
    return path
