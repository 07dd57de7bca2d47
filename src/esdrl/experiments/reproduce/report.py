"""``report.md`` and ``report.html``: the answer first, then tables, figures and claims.

The first screen states the question, answers it in three sentences, cites the paper,
shows one forest plot (each controller's paired difference to RL-only, per cell) and a
headline table (primary metric, success, off-table). Details follow: the run, every
controller against RL-only and one-way ES-DRL, the paper's claims, the ES settings and
sweep, and one section per experiment.

The report is a template filled from computed findings
(:func:`esdrl.experiments.reproduce.claims.report_findings`: summaries, comparisons,
claims, answer), laid out as blocks of the one document model
(:mod:`esdrl.experiments.document`); it is not a place where numbers are made. Means in
the tables are across seeds with 95% t-intervals cut to the range of their metric; rates
carry 95% Wilson intervals.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from esdrl.control import BASELINE, METHOD
from esdrl.envs import SUCCESS_DISTANCE
from esdrl.experiments.compare import ALPHA, Comparison
from esdrl.experiments.document import Block, render_html, render_markdown
from esdrl.experiments.jobs import PolicyRef
from esdrl.experiments.palette import format_metric, label
from esdrl.experiments.reproduce import figures
from esdrl.experiments.reproduce.claims import (
    METRIC_NAME,
    TRACKING,
    Cell,
    Findings,
    ReadingRow,
    cell_name,
    primary,
)
from esdrl.experiments.reproduce.config import ReproduceConfig, read_sweep_file
from esdrl.experiments.settings import ES_SETTINGS, ES_SETTINGS_VERSION
from esdrl.experiments.specs import Variant
from esdrl.storage import atomic
from esdrl.storage.outdir import portable_path

__all__ = ["PAPER", "QUESTION", "build_blocks", "write_report"]

#: The paper this package reproduces.
PAPER = ("S. Saxena, R. Fierro and A. Scheinker, \"Deep Reinforcement Learning for Robotic "
         "Manipulation under Distribution Shift with Bounded Extremum Seeking\", "
         "arXiv:2604.01142")
QUESTION = (
    "When the Fetch push and pick-and-place tasks shift away from what the DDPG policy was "
    "trained on (friction patches, moving goals, a heavier block, weak or reversed "
    "actuation), does handing control from the policy to bounded extremum seeking at first "
    "contact (ES-DRL) bring the block closer to its goal than the policy alone (RL-only)?"
)


def _num(x: float) -> str:
    """A setting for display: 4 significant digits (dt 0.359, alpha 0.1, k 300)."""
    return f"{x:.4g}"


def _rate(p: tuple[float, float, float, int], n: int) -> str:
    rate, lo, hi, k = p
    if n == 0:
        return "n/a"
    return f"{k}/{n} = {rate:.2f} [{lo:.2f}, {hi:.2f}]"


_TABLE_HEAD = [
    "controller", "n", "success [95% Wilson]", "final d2 (m)", "min d2 (m)",
    "time to goal (steps)", "reached goal", "tracking error (m)", "mean d2 (m)",
    "fraction of steps within 0.05 m", "off table", "contact losses",
]


def _table(cells: Mapping[str, Cell], controllers: Sequence[str],
           tracking: bool = False) -> Block:
    """One experiment cell's table: a row per controller (``cells``: controller -> cell)."""
    rows = []
    for c in controllers:
        if c not in cells:
            continue
        s, h = cells[c].summary, cells[c].horizon
        m = s.means
        rows.append([
            label(c), str(s.n), _rate(s.rates["success"], s.n),
            format_metric("final_d2", m["final_d2"]), format_metric("min_d2", m["min_d2"]),
            format_metric("time_to_goal", m["time_to_goal"], 1, h),
            _rate(s.rates["reached_goal"], s.n),
            format_metric("tracking_error", m["tracking_error"]),
            format_metric("mean_d2", m["mean_d2"]),
            format_metric("fraction_within_goal", m["fraction_within_goal"], 2),
            _rate(s.rates["off_table"], s.n),
            format_metric("contact_losses", m["contact_losses"], 1),
        ])
    head = list(_TABLE_HEAD)
    if tracking:
        # The goal moves: ending near it is not what the cell asks; name it for what it is.
        head[2] = "ends within 0.05 m, on table [95% Wilson]"
    return Block("table", (head, rows))


def _headline(findings: Findings, variants: Sequence[Variant],
              controllers: Sequence[str]) -> list[Block]:
    """One row per cell, one column per controller: primary metric, success, off-table."""
    rows = []
    for v in variants:
        metric = primary(v.experiment)
        row = [f"{v.experiment} {v.variant}", METRIC_NAME[metric]]
        for c in controllers:
            cell = findings.cells.get((v.experiment, v.variant, c))
            if cell is None:
                row.append("-")
                continue
            s = cell.summary
            m = format_metric(metric, s.means[metric])
            if v.experiment in TRACKING:
                ok = f"{s.means['fraction_within_goal'][0]:.0%} in goal"
            else:
                ok = f"{s.rates['success'][3]}/{s.n} ok"
            row.append(f"{m}; {ok}; off {s.rates['off_table'][3]}/{s.n}")
        if any((v.experiment, v.variant, c) in findings.cells for c in controllers):
            rows.append(row)
    legend = (
        "Each entry: the cell's primary metric (m; lower is better) as mean ± 95% t-interval "
        "over seeds, or mean [interval] where the interval was cut at 0; then success: "
        f"'k/n ok' where the goal is fixed (final d2 <= {SUCCESS_DISTANCE} m with the block "
        f"on the table), and the mean fraction of steps within {SUCCESS_DISTANCE} m of the "
        f"goal where it moves ({', '.join(TRACKING)}); then how many episodes ended with "
        "the block off the table. An off-table episode counts its remaining steps at its "
        "last d2 in mean d2, so a low mean d2 can sit beside many off-table episodes."
    )
    return [Block("table", (["cell", "primary metric"] + [label(c) for c in controllers],
                            rows)),
            Block("p", legend)]


def _p_holm(p: float) -> str:
    return f"{p:.2g}" if math.isfinite(p) else "n/a"


def _comparison_entry(x: Comparison) -> str:
    """``+0.012 ± 0.010 (p 0.3); 9 vs 20 ok (p 0.01) loss``: both endpoints, the verdict."""
    if not math.isfinite(x.half):
        return f"{x.mean:+.3f} n/a"
    out = f"{x.mean:+.3f} ± {x.half:.3f} (p {_p_holm(x.p_holm)})"
    if x.success_test is not None:
        out += f"; {x.successes[0]} vs {x.successes[1]} ok (p {_p_holm(x.p_holm_success)})"
    return f"{out} {x.outcome}"


def _comparison_blocks(comps: Sequence[Comparison], controllers: Sequence[str]) -> list[Block]:
    cols = [(c, b) for b in (BASELINE, METHOD) for c in controllers
            if c not in (BASELINE, b) and any(x.a == c and x.b == b for x in comps)]
    by = {(cell_name(x), x.a, x.b): x for x in comps}
    cells = list(dict.fromkeys(cell_name(x) for x in comps))
    rows = []
    for cell in cells:
        row = [cell, METRIC_NAME[next(x.metric for x in comps if cell_name(x) == cell)]]
        for c, b in cols:
            x = by.get((cell, c, b))
            row.append("-" if x is None else _comparison_entry(x))
        rows.append(row)
    n_sig = sum(x.significant for x in comps)
    n_tests = sum(1 + (x.success_test is not None) for x in comps)
    return [
        Block("table", (["cell", "metric"] + [f"{label(c)} − {label(b)}" for c, b in cols],
                        rows)),
        Block("p", (
            "Each entry: the paired difference of the cell's primary metric (m; negative: "
            "the first controller ends closer to the goal), its 95% t-interval and the paired "
            "t-test's Holm-adjusted p; where the goal is fixed, then the successes of the "
            "two controllers on the same seeds and McNemar's exact test's Holm-adjusted p "
            "(success is a co-primary endpoint); then the verdict after Holm's correction "
            f"over all {n_tests} tests of this table, both endpoints together (family-wise "
            f"error {ALPHA:.0%}): 'loss' (the first controller is worse) when either "
            f"endpoint's adjusted p is below {ALPHA} in the second controller's favour, "
            "else 'win' (better) when either is in the first's favour, 'none' otherwise; "
            f"{n_sig} of {len(comps)} are significant. The interval shown is not adjusted, "
            "so an interval that excludes 0 can still be 'none'."
        )),
    ]


def _sweep_blocks(sweep_files: Sequence[Path]) -> list[Block]:
    """One paragraph and one table per sweep results file: how it judged settings (by its
    format) and the best setting of each kind, the chosen ones marked."""
    files = [f for f in sweep_files if f.is_file()]
    if not files:
        return [Block("p", "No sweep results file found; the settings above are as committed.")]
    blocks: list[Block] = []
    for sweep_file in files:
        data = read_sweep_file(sweep_file)
        pols = "; ".join(f"{t}: epochs {p.get('epochs')}, sha256 {str(p.get('sha256'))[:12]}"
                         for t, p in data.get("policies", {}).items())
        seeds = data.get("seeds") or []
        obj = data.get("objective") or {}
        head = (f"From `{sweep_file.name}`: {len(seeds)} sweep seeds from "
                f"{seeds[0] if seeds else '-'} (disjoint from the evaluation seeds), "
                f"policies {pols}. ")
        if data.get("format") == "esdrl-optuna-sweep/1":
            head += ("It judged every setting on each settings key's own nominal scenario "
                     "only, by the mean of the key's metric (lower is better); its choices "
                     "are the settings of the kinds listed here.")
        else:
            cells = data.get("cells") or {}
            fams = sorted({c["family"] for cs in cells.values() for c in cs})
            head += (
                "Every setting is judged on every severity of the tuning families of its "
                f"settings key ({', '.join(fams)}; never a held-out family), by the mean over "
                "cells of its paired difference to RL-only plus "
                f"{obj.get('loss_weight', '?')} times the mean over cells of the positive part "
                "(lower is better; negative: better than RL-only). Where kinds compete for one "
                "setting (the two readings of eq. es_update; es-rescue's two halves), the lower "
                "value wins per settings key.")
        blocks.append(Block("p", head + " Best setting of each kind:"))
        rows = []
        for key, res in data.get("best", {}).items():
            for name, best in res.items():
                if name == "chosen":
                    continue
                prm = best["params"]
                rows.append([key, best["controller"], name, _num(float(best["mean"])),
                             str(best.get("worse_cells", "-")), str(best.get("n", "-")),
                             ", ".join(f"{k} {_num(float(v)) if isinstance(v, int | float) else v}"
                                       for k, v in prm.items()
                                       if k not in ("omegas", "dither", "reading", "half")),
                             "yes" if best.get("is_chosen") else ""])
        blocks.append(Block("table", (
            ["settings key", "controller", "kind", "value (m)", "cells worse",
             "seeds", "parameters", "chosen"], rows)))
    return blocks


def _reading_blocks(rows: Sequence[ReadingRow], claims: Sequence[str]) -> list[Block]:
    """ES-DRL under both readings on the evaluation seeds, RL alongside."""
    table = [[r.cell, r.arm, r.reading, format_metric("final_d2", r.summary.means["final_d2"]),
              format_metric("mean_d2", r.summary.means["mean_d2"]),
              _rate(r.summary.rates["success"], r.summary.n)] for r in rows]
    return [
        Block("h3", "Both readings on the evaluation seeds (each with its own swept setting)"),
        Block("table", (["experiment", "controller", "reading", "final d2 (m)",
                         "mean d2 (m)", f"final d2 <= {SUCCESS_DISTANCE} m, on table"], table)),
        Block("ul", list(claims)),
    ]


def _settings_table(cfg: ReproduceConfig) -> Block:
    table = cfg.es_settings or ES_SETTINGS
    rows = []
    for key, kinds in table.items():
        for kind, p in kinds.items():
            bound = p.get("bound")
            rows.append([key, kind, str(p.get("reading", "-")), _num(float(p["alpha"])),
                         _num(float(p["k"])), _num(float(p["dt"])),
                         "-" if bound is None else _num(float(bound)),
                         str(p.get("start", "-"))])
    return Block("table", (["settings key", "controller", "reading", "alpha", "k", "dt",
                            "bound (rho / Delta)", "start"], rows))


def build_blocks(
    out: Path, findings: Findings, records: Sequence[dict[str, Any]], *,
    variants: Sequence[Variant], cfg: ReproduceConfig, policies: Mapping[str, PolicyRef],
    episodes_wall_s: float, new_episodes: int, readings: Sequence[dict[str, Any]] = (),
    new_readings: int = 0,
) -> list[Block]:
    """The report's blocks (and its figures). ``new_episodes`` counts the computed (not
    resumed) ones among ``records``, ``new_readings`` those among ``readings``."""
    pol = "; ".join(
        f"{t}: {portable_path(p.source, out) if p.source else ''} (epochs {p.epochs}, sha256 "
        f"{p.sha256[:12]})" for t, p in policies.items()
    )
    seeds = sorted({r["seed"] for r in records})
    comps = findings.comparisons
    vs_rl = [x for x in comps if x.b == BASELINE]
    blocks = [
        Block("h1", "ES-DRL reproduction report"),
        Block("lead", ("Paper.", f"{PAPER}; this report checks its claims and goes beyond "
                                 "them (E4, re-acquisition).")),
        Block("lead", ("Question.", QUESTION)),
        Block("lead", ("Answer.", findings.answer)),
    ]
    if cfg.figures and vs_rl:
        p = figures.plot_forest(
            [figures.ForestRow(cell_name(x), x.a, x.mean, x.test.low, x.test.high,
                               x.significant, METRIC_NAME[x.metric]) for x in vs_rl],
            out / "figures" / "forest_vs_rl.png")
        blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                    "Each controller minus RL-only on the cell's primary "
                                    "metric, paired over seeds, 95% intervals; filled: "
                                    "significant after Holm's correction")))
    blocks += _media_blocks(out)
    blocks += [Block("h2", "Headline: each cell and controller")]
    blocks += _headline(findings, variants, cfg.controllers)
    blocks += [Block("h2", "Does each controller beat RL-only, and one-way ES-DRL?")]
    blocks += _comparison_blocks(comps, cfg.controllers)
    n_read = len(readings)
    cpu_min = sum(float(r.get("wall_s") or 0.0) for r in [*records, *readings]) / 60
    blocks += [
        Block("h2", "The run"),
        Block("p", (
            f"Mode: {'quick' if cfg.quick else 'full'}; {len(records)} episodes in the tables "
            f"({new_episodes} computed in this run, {len(records) - new_episodes} resumed "
            f"from the store)"
            + (f", plus {n_read} of ES-DRL under the other reading ({new_readings} computed, "
               f"{n_read - new_readings} resumed)" if n_read else "")
            + f"; seeds {seeds[0] if seeds else '-'}..{seeds[-1] if seeds else '-'} "
            f"({cfg.n_seeds} per cell); {cfg.run.jobs} worker(s); wall-clock of this run's "
            f"episodes {episodes_wall_s / 60:.1f} min (each episode's own time, summed over "
            f"all {len(records) + n_read}, computed now or before: {cpu_min:.1f} min). "
            f"Policies: {pol or 'none'}. ES settings "
            f"version {cfg.settings_version} (package: {ES_SETTINGS_VERSION}); "
            f"re-acquisition after {cfg.reacquire_after} contact-free steps."
        )),
        Block("p", (
            "Statistics (SciPy): means across seeds with 95% Student-t intervals (± "
            "half-width), cut to the range the metric can take (distances >= 0, fractions "
            "in [0, 1], times in [0, horizon]) and then shown as [low, high]; rates with 95% "
            "Wilson intervals; controller comparisons paired over seeds (paired t-test), "
            "with Holm's correction for multiple tests within each list: the comparison "
            "table above, the paper's claims, and the reading comparison. time to goal "
            "averages the episodes that reached d2 <= 0.05 m (column 'reached goal' counts "
            "them). tracking error = mean d2 after t_c (after step 1 for controllers without "
            "a switch and ES-DRL episodes without contact), so it is not the same window for "
            "every controller; mean d2 (all steps) is. Contact losses count switch-signal "
            "(push: contact, pick-and-place: grasp) True -> False transitions after t_c or "
            "the first contact. success = final d2 <= 0.05 m and the block on the table; in "
            f"the tracking cells ({', '.join(TRACKING)}) the headline reports the fraction "
            "of steps within 0.05 m instead. An episode that ends early (block off the "
            "table) counts its remaining steps at its final d2 in mean d2, tracking error "
            "and the d2(t) figures (held at its last value up to the horizon)."
        )),
        Block("h2", "Claims of the paper, checked against these measurements"),
        Block("ul", findings.claims),
        Block("h2", "ES settings and the two readings of eq. es_update"),
        _settings_table(cfg),
    ]
    sweeps = [Path(cfg.sweep_file)] if cfg.sweep_file else _default_sweep_files()
    blocks += _sweep_blocks(sweeps)
    if readings:
        blocks += _reading_blocks(findings.reading_rows, findings.reading_claims)
    figdir = out / "figures"
    by_exp: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_exp.setdefault(r["experiment"], []).append(r)
    for exp in sorted(by_exp):
        blocks.append(Block("h2", exp))
        for v in [v for v in variants if v.experiment == exp]:
            cells = {c: cell for (e, vv, c), cell in findings.cells.items()
                     if (e, vv) == (exp, v.variant)}
            if not cells:
                continue
            blocks.append(Block("h3", f"{exp} {v.variant}: {v.description} "
                                      f"(horizon {v.env.horizon} steps)"))
            note = findings.track_notes.get((exp, v.variant))
            if note:
                blocks.append(Block("p", note))
            blocks.append(_table(cells, cfg.controllers, tracking=exp in TRACKING))
            if cfg.figures:
                recs = [r for r in by_exp[exp] if r["variant"] == v.variant]
                p = figures.plot_d2_bands(recs, cfg.controllers, f"{exp} {v.variant}: d2(t)",
                                          figdir / f"d2_{exp}_{v.variant}.png")
                blocks.append(Block("img", (
                    p.relative_to(out).as_posix(),
                    f"{exp} {v.variant}: mean d2(t), 95% t-band; an episode that ended early "
                    "is held at its last d2 up to the horizon")))
    if cfg.figures:
        own = {(v.experiment, v.variant) for v in variants if v.sensitivity_of is None}
        blocks += _paper_figures(out, {e: [r for r in rs if (e, r["variant"]) in own]
                                       for e, rs in by_exp.items()}, cfg)
    return blocks


def _default_sweep_files() -> list[Path]:
    """The committed sweep evidence, shipped as package data (``esdrl/sweeps/``; the
    repository's ``sweeps/`` links there), so installed use finds it from any folder: the
    Optuna sweeps that chose the shipped settings
    (:func:`esdrl.experiments.settings.sweep_files`)."""
    from esdrl.experiments.settings import sweep_files

    d = Path(__file__).resolve().parents[2] / "sweeps"
    return [d / f for f in sweep_files()]


def _paper_figures(
    out: Path, by_exp: Mapping[str, list[dict[str, Any]]], cfg: ReproduceConfig
) -> list[Block]:
    blocks: list[Block] = []
    rows = [(title, scen, by_exp[e]) for e, title, scen in (
        ("E1", "fixed goal", "push-friction-patches"),
        ("E2", "moving goal", "push-friction-patches-circle")) if by_exp.get(e)]
    if rows:
        blocks.append(Block("h2", "Fig. push: paths over the friction patches (first seed)"))
        p = figures.plot_push_paths(rows, cfg.controllers, out / "figures" / "fig_push.png")
        blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                    "block (colour) and goal (black) paths, gripper in grey; "
                                    "x marks the RL -> ES handoff")))
    if by_exp.get("E3"):
        blocks.append(Block("h2", "Fig. PickAndPlace: 3D tracking (first seed)"))
        p = figures.plot_pnp_paths(by_exp["E3"], cfg.controllers,
                                   out / "figures" / "fig_pick_and_place.png")
        blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                    "3D path and x, y, z(t): goal dashed, block in colour; "
                                    "dotted line: handoff")))
    return blocks


def _media_blocks(out: Path) -> list[Block]:
    """Rollout GIFs the output folder holds (``media/*.gif``, written by ``esdrl rollout``
    or ``make media``), shown as they are: the report never renders video itself."""
    gifs = sorted((out / "media").glob("*.gif")) if (out / "media").is_dir() else []
    if not gifs:
        return []
    blocks = [Block("h2", "Watch it"), Block("p", (
        "One seed (0) of each cell, the controllers side by side, the mode (RL or ES) and d2 "
        "on every frame; made by `esdrl rollout CELL --controller ... --video media/NAME.gif`"
        " (`make media` for the committed report)."))]
    blocks += [Block("img", (g.relative_to(out).as_posix(), g.stem)) for g in gifs]
    return blocks


def write_report(
    out: Path, findings: Findings, records: Sequence[dict[str, Any]], *,
    variants: Sequence[Variant], cfg: ReproduceConfig, policies: Mapping[str, PolicyRef],
    episodes_wall_s: float, new_episodes: int, readings: Sequence[dict[str, Any]] = (),
    new_readings: int = 0,
) -> list[Block]:
    """Write ``report.md``, ``report.html`` and the figures; return the blocks."""
    blocks = build_blocks(out, findings, records, variants=variants, cfg=cfg,
                          policies=policies, episodes_wall_s=episodes_wall_s,
                          new_episodes=new_episodes, readings=readings,
                          new_readings=new_readings)
    atomic.write_files({out / "report.md": render_markdown(blocks),
                        out / "report.html": render_html(blocks)})
    return blocks
