"""``atlas.md``: where each ES-DRL variant beats RL and where it loses, in generated sentences.

The first screen is the answer: one sentence per ES-DRL variant (a controller using both
the policy and ES) listing the cells (family, severity, rung) where its paired difference
from RL-only is significant after Holm's correction over every cell of the heatmap, won and
lost, grouped by family. Where the atlas has a domain-randomised rung for a task, the first
screen then compares four arms (ES-DRL and RL-only, each on the top nominal rung and on
the DR rung; :mod:`esdrl.experiments.atlas.dr`): where DR beats ES-DRL and where the reverse
holds. Then the method, the rungs, and one table per family. Every number comes from the
records; nothing here is typed in by hand.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from esdrl.experiments.atlas.compare import ALPHA, Comparison
from esdrl.experiments.atlas.dr import dr_comparisons, dr_lines
from esdrl.experiments.atlas.families import Family
from esdrl.experiments.atlas.ladder import Rung, top_nominal
from esdrl.experiments.labels import format_pm, label
from esdrl.experiments.metrics import mean_ci, wilson_interval

if TYPE_CHECKING:
    from esdrl.experiments.atlas.run import AtlasConfig

__all__ = ["outcome_sentence", "rl_breaks_sentence", "write_atlas_md"]


def _cells_text(cells: Sequence[Comparison], rungs: Sequence[str],
                severities: Mapping[str, Sequence[str]]) -> str:
    """``family at sev, sev (rungs; d2 a to b m); ...`` in family and severity order."""
    parts = []
    for fam, sevs in severities.items():
        fc = [c for c in cells if c.family == fam]
        if not fc:
            continue
        by_sev: list[str] = []
        for sev in sevs:
            pols = [c.policy for c in fc if c.severity == sev]
            if not pols:
                continue
            which = "every rung" if set(pols) >= set(rungs) and len(rungs) > 1 else ", ".join(
                p for p in rungs if p in pols)
            by_sev.append(f"{sev} ({which})")
        lo, hi = min(c.mean for c in fc), max(c.mean for c in fc)
        rng = f"{lo:+.3f} m" if math.isclose(lo, hi) else f"{lo:+.3f} to {hi:+.3f} m"
        parts.append(f"{fam} at {', '.join(by_sev)}, {fc[0].metric} {rng}")
    return "; ".join(parts)


def outcome_sentence(
    controller: str, comparisons: Sequence[Comparison], rungs: Mapping[str, Sequence[str]],
    families: Sequence[Family],
) -> str:
    """The atlas's answer for one ES-DRL variant: its significant wins and losses vs RL."""
    mine = [c for c in comparisons if c.controller == controller]
    wins = [c for c in mine if c.outcome == "win"]
    losses = [c for c in mine if c.outcome == "loss"]
    sev = {f.name: [s.label for s in f.severities] for f in families}
    task_of = {f.name: f.task for f in families}
    all_rungs = sorted({p for t in rungs.values() for p in t})

    def text(cells: Sequence[Comparison]) -> str:
        parts = []
        for task in dict.fromkeys(task_of.values()):
            tc = [c for c in cells if task_of[c.family] == task]
            if tc:
                parts.append(_cells_text(tc, list(rungs.get(task, all_rungs)),
                                         {f: s for f, s in sev.items() if task_of[f] == task}))
        return "; ".join(parts)

    def cells(k: int) -> str:
        return f"{k} cell" + ("" if k == 1 else "s")

    name = label(controller)
    n = len(mine)
    if n == 0:
        return f"{name} was not compared with RL-only (no cells)."
    s = (f"**{name}** beats RL-only significantly in {len(wins)} of {cells(n)}"
         + (f": {text(wins)}." if wins else "."))
    s += (f" It loses significantly in {cells(len(losses))}"
          + (f": {text(losses)}." if losses else "."))
    rest = n - len(wins) - len(losses)
    s += f" In the other {cells(rest)} the difference is not significant."
    return s


def rl_breaks_sentence(
    records: Sequence[Mapping[str, Any]], families: Sequence[Family], rung: Rung,
) -> str:
    """Where RL-only with ``rung`` first succeeds in fewer than half of the seeds, per family
    of the rung's task (the baseline the ES-DRL variants are measured against)."""
    broken, held = [], []
    for fam in (f for f in families if f.task == rung.task):
        first = None
        for sev in fam.severities:
            rs = [r for r in records if r["family"] == fam.name and r["severity"] == sev.label
                  and r["controller"] == "rl" and r["policy"] == rung.name]
            if rs and sum(1 for r in rs if r["success"]) < len(rs) / 2:
                first = (sev.label, sum(1 for r in rs if r["success"]), len(rs))
                break
        if first is None:
            held.append(fam.name)
        else:
            broken.append(f"{fam.name} at {first[0]} ({first[1]}/{first[2]})")
    out = f"RL-only with {rung.task}'s strongest rung ({rung.name}) "
    if broken:
        out += "first succeeds in fewer than half of the seeds at " + "; ".join(broken) + "."
        if held:
            out += " It keeps at least half at every severity of " + ", ".join(held) + "."
    else:
        out += "keeps at least half of its successes at every severity of every family."
    return out


def _rate(k: int, n: int) -> str:
    if n == 0:
        return "n/a"
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} [{lo:.2f}, {hi:.2f}]"


def _mean(rs: Sequence[Mapping[str, Any]], metric: str) -> str:
    m, h, n = mean_ci(math.nan if r.get(metric) is None else float(r[metric]) for r in rs)
    if n == 0:
        return "n/a"
    return format_pm(m, h, lo=0.0)  # a distance: the interval is cut at 0


def _family_table(
    fam: Family, records: Sequence[Mapping[str, Any]], comparisons: Sequence[Comparison],
    rungs: Sequence[Rung], controllers: Sequence[str], variants: Sequence[str],
) -> list[str]:
    head = ["severity", "rung"] + [label(c) for c in controllers] + [
        f"{label(v)} - RL (p Holm)" for v in variants]
    lines = [
        f"### {fam.name}", "",
        f"{fam.description}. Severity: {fam.axis}; horizon "
        f"{fam.severities[0].env.horizon} steps; ES setting of `{fam.settings_key}`; cells "
        f"show success (Wilson 95%) and mean {fam.metric} (m, 95% t); differences are paired.",
        "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head),
    ]
    cmp = {(c.severity, c.policy, c.controller): c for c in comparisons if c.family == fam.name}
    fr = [r for r in records if r["family"] == fam.name]
    for sev in fam.severities:
        for rung in rungs:
            row = [sev.label, rung.name]
            for c in controllers:
                pol = "none" if c == "es" else rung.name
                rs = [r for r in fr if r["severity"] == sev.label and r["controller"] == c
                      and r["policy"] == pol]
                k = sum(1 for r in rs if r["success"])
                row.append(f"{_rate(k, len(rs))}; {_mean(rs, fam.metric)}")
            for v in variants:
                x = cmp.get((sev.label, rung.name, v))
                if x is None or not math.isfinite(x.mean):
                    row.append("n/a")
                    continue
                mark = {"win": " **win**", "loss": " **loss**"}.get(x.outcome, "")
                half = f" ± {x.half:.3f}" if math.isfinite(x.half) else ""
                p = f"{x.p_holm:.2g}" if math.isfinite(x.p_holm) else "n/a"
                row.append(f"{x.mean:+.3f}{half} ({p}){mark}")
            lines.append("| " + " | ".join(row) + " |")
    return lines + [""]


def _history(runs: Sequence[Mapping[str, Any]]) -> str:
    """The runs that computed the episodes (``run.json`` ``runs``), when there were others."""
    done = [r for r in runs if r.get("new_episodes")]
    if not done or (len(done) == 1 and done[0] is runs[-1]):
        return ""
    parts = ", ".join(f"{r['new_episodes']} in {float(r['episodes_wall_s']) / 60:.1f} min with "
                      f"{r.get('jobs', '?')} worker(s)" for r in done)
    return f"; all computed by {len(done)} run(s): {parts}"


def write_atlas_md(
    path: Path, *, records: Sequence[Mapping[str, Any]], comparisons: Sequence[Comparison],
    families: Sequence[Family], rungs: Mapping[str, Sequence[Rung]], cfg: AtlasConfig,
    figures: Sequence[Path], n_episodes: int, episodes_wall_s: float, new_episodes: int,
    runs: Sequence[Mapping[str, Any]] = (),
) -> Path:
    """Write ``atlas.md`` (answer first, then method, rungs, tables and figures)."""
    from esdrl.experiments.atlas.run import es_drl_variants

    variants = es_drl_variants(cfg.controllers)
    names = {t: [r.name for r in rs] for t, rs in rungs.items()}
    n_tests = sum(1 for c in comparisons if math.isfinite(c.p))
    lines = [
        "# Robustness atlas: where does ES-DRL beat RL?", "",
        f"{'Quick' if cfg.quick else 'Full'} run: {len(families)} shift families x "
        f"{sum(len(f.severities) for f in families)} severities x {len(cfg.controllers)} "
        f"controllers x policy rungs x {cfg.n_seeds} seeds = {len(records)} records from "
        f"{n_episodes} distinct episodes ({new_episodes} computed in this run, "
        f"{episodes_wall_s / 60:.1f} min with {cfg.jobs} worker(s){_history(runs)}). "
        f"A cell is (family, "
        f"severity, rung); significant = Holm-adjusted paired p < {ALPHA:g} over all "
        f"{n_tests} cells of the heatmap.", "",
        "## The answer", "",
    ]
    if variants:
        lines += [f"- {outcome_sentence(v, comparisons, names, families)}" for v in variants]
    else:
        lines.append("- No ES-DRL variant was run (controllers using both policy and ES).")
    lines += [f"- {rl_breaks_sentence(records, families, top_nominal(rs) or rs[-1])}"
              for rs in rungs.values() if rs]
    dr = dr_comparisons(records, families, rungs)
    if dr:
        lines += ["", "### Domain randomisation against ES-DRL", ""]
        lines += dr_lines(records, dr, families, rungs)
    if cfg.n_seeds < 5:
        lines.append(f"- With {cfg.n_seeds} seeds per cell hardly any difference can survive "
                     "Holm's correction: this run checks the machinery; the full run's "
                     "20 seeds give the answer.")
    lines += [
        "", "## Method", "",
        "Every registered controller runs every family at every severity with every policy "
        "rung (ES-only, which uses no policy, once per family and severity) on the same "
        f"evaluation seeds 0..{cfg.n_seeds - 1}. ES parameters are the nominal scenario's "
        "(chosen by the sweep without the shift) at every severity. Success = final d2 <= "
        "0.05 m with the block on the table. Each ES-DRL variant (a controller that uses "
        "both the policy and ES) is compared with RL-only in every cell by the paired "
        "difference of the family's metric (final d2 for a fixed goal, mean d2 for a moving "
        "one; lower is better), with a 95% Student-t interval over seeds; its two-sided "
        "p-value is the paired t-test's. The p-values of all cells of all variants are "
        "adjusted together by Holm's step-down method (family-wise error 5%): a win is a "
        "negative difference with adjusted p < 0.05, a loss a positive one. Unstable "
        f"episodes (simulation warnings): {sum(1 for r in records if r.get('unstable'))}; "
        f"blocks off the table: {sum(1 for r in records if r.get('off_table'))} of "
        f"{len(records)} records.", "",
        "## Policy rungs", "",
        "| task | rung | kind | in-distribution success (95% CI, episodes) | training env steps |",
        "|---|---|---|---|---|",
    ]
    for t, rs in rungs.items():
        for r in rs:
            if r.success is None:
                succ = "not measured (no rung.json)"
            else:
                ci = r.success_ci95 or (math.nan, math.nan)
                succ = f"{r.success:.3f} [{ci[0]:.3f}, {ci[1]:.3f}], {r.episodes}"
            kind = r.kind if r.randomize is None else "dr: " + ", ".join(
                f"{k} {v[0]:g}-{v[1]:g}" for k, v in r.randomize.items())
            lines.append(f"| {t} | {r.name} | {kind} | {succ} | "
                         f"{r.env_steps if r.env_steps is not None else 'n/a'} |")
    lines += ["", "## Families", ""]
    for fam in families:
        lines += _family_table(fam, records, comparisons, rungs[fam.task], cfg.controllers,
                               variants)
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{p.stem}]({p.as_posix()})" for p in figures]
        lines.append("")
    path.write_text("\n".join(lines))
    return path
