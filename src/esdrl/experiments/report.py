"""``report.md`` and ``report.html``: tables, figures and the paper's claims, from the data.

Every claim sentence is generated from the measured numbers with a stated rule, so a claim
of the paper that our measurements do not support is reported as such. Comparisons between
two controllers are *paired* over seeds (the same seed gives the same initial state to
every controller): the difference's mean and 95% Student-t interval. Means in the tables
are across seeds with 95% t-intervals; rates carry 95% Wilson intervals.
"""

from __future__ import annotations

import html
import itertools
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from esdrl.experiments.metrics import mean_ci, summarize, wilson_interval
from esdrl.experiments.specs import Variant

if TYPE_CHECKING:
    from esdrl.experiments.reproduce import ReproduceConfig
    from esdrl.experiments.runner import PolicyRef

__all__ = ["Block", "paired_difference", "render_html", "render_markdown", "verdict",
           "write_report"]

LABELS = {"rl": "RL-only", "es": "ES-only", "es-drl": "ES-DRL",
          "es-drl-reacquire": "ES-DRL + re-acquire", "es-goal": "ES-goal",
          "es-residual": "ES-residual"}
#: E0: ES-DRL is "close to RL" when its mean final d2 is within this of RL's (paired) ...
CLOSE_D2 = 0.02
#: ... and its success rate within this many points of RL's.
CLOSE_SUCCESS = 0.15


@dataclass(frozen=True)
class Block:
    """One element of the report: heading, paragraph, bullet list, table or image."""

    kind: str
    content: Any


def _fmt(x: float | None, nd: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _pm(m: float, h: float, nd: int = 3) -> str:
    if not math.isfinite(m):
        return "n/a"
    return f"{m:.{nd}f}" if not math.isfinite(h) else f"{m:.{nd}f} ± {h:.{nd}f}"


def _rate(p: tuple[float, float, float, int], n: int) -> str:
    rate, lo, hi, k = p
    if n == 0:
        return "n/a"
    return f"{k}/{n} = {rate:.2f} [{lo:.2f}, {hi:.2f}]"


def _value(r: Mapping[str, Any], metric: str) -> float:
    v = r.get(metric)
    return math.nan if v is None else float(v)


def paired_difference(
    records: Sequence[Mapping[str, Any]], a: str, b: str, metric: str
) -> tuple[float, float, int]:
    """Mean and 95% t half-width of ``metric(a) - metric(b)`` over seeds both have."""
    va = {r["seed"]: _value(r, metric) for r in records if r["controller"] == a}
    vb = {r["seed"]: _value(r, metric) for r in records if r["controller"] == b}
    diffs = [va[s] - vb[s] for s in sorted(set(va) & set(vb))]
    return mean_ci(diffs)


def verdict(mean: float, half: float, n: int) -> str:
    """Verdict on a claim "the difference is negative" (lower is better)."""
    if n < 2 or not math.isfinite(half):
        return "cannot be judged (fewer than 2 paired seeds)"
    if mean + half < 0:
        return "holds (the paired 95% interval of the difference excludes 0)"
    if mean < 0:
        return "holds in the mean but not significantly (the 95% interval includes 0)"
    if mean - half > 0:
        return "does not hold: the opposite difference is significant"
    return "does not hold (no improvement in the mean)"


def _cells(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in records:
        out.setdefault(r["variant"], {}).setdefault(r["controller"], []).append(r)
    return out


_TABLE_HEAD = [
    "controller", "n", "success [95% Wilson]", "final d2 (m)", "min d2 (m)",
    "time to goal (steps)", "reached goal", "tracking error (m)", "mean d2 (m)",
    "within 0.05 m", "off table", "contact losses",
]


def _table(by_ctrl: Mapping[str, list[dict[str, Any]]], controllers: Sequence[str]) -> Block:
    rows = []
    for c in controllers:
        rs = by_ctrl.get(c, [])
        if not rs:
            continue
        s = summarize(rs)
        m = s.means
        rows.append([
            LABELS[c], str(s.n), _rate(s.rates["success"], s.n), _pm(*m["final_d2"][:2]),
            _pm(*m["min_d2"][:2]), _pm(*m["time_to_goal"][:2], nd=1),
            _rate(s.rates["reached_goal"], s.n), _pm(*m["tracking_error"][:2]),
            _pm(*m["mean_d2"][:2]), _pm(*m["fraction_within_goal"][:2], nd=2),
            _rate(s.rates["off_table"], s.n), _pm(*m["contact_losses"][:2], nd=1),
        ])
    return Block("table", (_TABLE_HEAD, rows))


#: Experiments whose goal moves: their primary metric is the mean d2 over the episode.
_MOVING = ("E2", "E3")


def _headline(
    records: Sequence[dict[str, Any]], variants: Sequence[Variant], controllers: Sequence[str]
) -> Block:
    """One row per variant: primary metric (final d2, or mean d2 for moving goals) and
    success rate of every controller."""
    cells = {(r["experiment"], r["variant"], r["controller"]): r for r in records}
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        by.setdefault((r["experiment"], r["variant"], r["controller"]), []).append(r)
    rows = []
    for v in variants:
        metric = "mean_d2" if v.experiment in _MOVING else "final_d2"
        row = [f"{v.experiment} {v.variant}", metric]
        for c in controllers:
            rs = by.get((v.experiment, v.variant, c), [])
            if not rs:
                row.append("-")
                continue
            m, h, _ = mean_ci(_value(r, metric) for r in rs)
            k, n = _success(rs)
            row.append(f"{_pm(m, h)} ({k}/{n})")
        if any((v.experiment, v.variant, c) in cells for c in controllers):
            rows.append(row)
    return Block("table", (["cell", "metric (m)"] + [f"{LABELS[c]} (successes)"
                                                    for c in controllers], rows))


def _claim(
    records: Sequence[dict[str, Any]], a: str, b: str, metric: str, what: str, exp: str
) -> str | None:
    cs = {r["controller"] for r in records}
    if a not in cs or b not in cs:
        return None
    ma, ha, _ = mean_ci(_value(r, metric) for r in records if r["controller"] == a)
    mb, hb, _ = mean_ci(_value(r, metric) for r in records if r["controller"] == b)
    d, h, n = paired_difference(records, a, b, metric)
    ra = [r for r in records if r["controller"] == a]
    handed = (f"; {LABELS[a]} handed over to ES in {sum(r['t_c'] is not None for r in ra)}"
              f"/{len(ra)} episodes" if a.startswith("es-drl") else "")
    return (
        f"{exp}: {LABELS[a]}'s {metric} is {_pm(ma, ha)} vs {LABELS[b]}'s {_pm(mb, hb)} m "
        f"(paired difference {_pm(d, h)} m over {n} seeds{handed}): the claim that {what} "
        f"{verdict(d, h, n)}."
    )


#: A median contact this short after t_c (steps) means ES lost the block right away.
_SHORT_CONTACT = 10


def _mechanism(records: Sequence[dict[str, Any]], exp: str) -> str | None:
    """How far one-way ES-DRL gets after its handoff: d2 at t_c vs at the end, and how long
    it keeps touching the block."""
    rs = [r for r in records if r["controller"] == "es-drl" and r.get("t_c") is not None]
    if len(rs) < 2 or "d2_at_t_c" not in rs[0]:
        return None
    at_tc = mean_ci(_value(r, "d2_at_t_c") for r in rs)
    final = mean_ci(_value(r, "final_d2") for r in rs)
    touch = [float(r["last_contact"]) - float(r["t_c"]) for r in rs
             if r.get("last_contact") is not None]
    med = float(np.median(touch)) if touch else math.nan
    why = (
        " So the first contact is mostly a touch, not a push: once the block is lost, J = d2 "
        "is flat in the gripper position and ES has no gradient to follow back to it (the "
        "re-acquiring supervisor returns control to RL instead)."
        if med <= _SHORT_CONTACT else ""
    )
    return (
        f"{exp} (mechanism): after its handoff, one-way ES-DRL takes d2 from {_pm(*at_tc[:2])} m "
        f"at t_c to {_pm(*final[:2])} m at the end ({len(rs)} episodes with a handoff); its "
        f"last contact with the block comes a median {med:.0f} steps after t_c.{why}"
    )


def _success(rs: Sequence[dict[str, Any]]) -> tuple[int, int]:
    return sum(bool(r["success"]) for r in rs), len(rs)


def _claims(records: Sequence[dict[str, Any]]) -> list[str]:
    by_exp: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_exp.setdefault(r["experiment"], []).append(r)
    out: list[str] = []

    def add(s: str | None) -> None:
        if s:
            out.append(s)

    for r0, c in itertools.product(("push", "pick-and-place"), ("es-drl", "es-drl-reacquire")):
        rs = [r for r in by_exp.get("E0", []) if r["variant"] == r0]
        cs = {r["controller"] for r in rs}
        if {"rl", c} <= cs:
            d, h, n = paired_difference(rs, c, "rl", "final_d2")
            ka, na = _success([r for r in rs if r["controller"] == c])
            kb, nb = _success([r for r in rs if r["controller"] == "rl"])
            close = abs(d) <= CLOSE_D2 and abs(ka / na - kb / nb) <= CLOSE_SUCCESS
            out.append(
                f"E0 {r0}: {LABELS[c]}'s final d2 differs from RL's by {_pm(d, h)} m (paired, "
                f"{n} seeds); success {ka}/{na} vs RL {kb}/{nb}. Rule: close if |difference| <= "
                f"{CLOSE_D2} m and success within {CLOSE_SUCCESS:.0%} points. The claim that "
                f"{LABELS[c]} stays close to RL in distribution "
                f"{'holds' if close else 'does not hold'}."
            )
    e0push = [r for r in by_exp.get("E0", []) if r["variant"] == "push"]
    e1 = by_exp.get("E1", [])
    if e1:
        add(_claim(e1, "es-drl", "rl", "final_d2",
                   "ES-DRL drives the block closer to the goal than RL over friction patches",
                   "E1"))
        rl1 = [r for r in e1 if r["controller"] == "rl"]
        rl0 = [r for r in e0push if r["controller"] == "rl"]
        if rl1 and rl0:
            k1, n1 = _success(rl1)
            k0, n0 = _success(rl0)
            lo0, hi0 = wilson_interval(k0, n0)
            lo1, hi1 = wilson_interval(k1, n1)
            if hi1 < lo0:
                v = "holds (Wilson intervals disjoint)"
            elif k1 / n1 < k0 / n0:
                v = "holds in the rate but not significantly (Wilson intervals overlap)"
            else:
                v = "does not hold"
            out.append(
                f"E1: RL-only succeeds in {k1}/{n1} [{lo1:.2f}, {hi1:.2f}] episodes over the "
                f"patches vs {k0}/{n0} [{lo0:.2f}, {hi0:.2f}] in distribution (E0 push): the "
                f"claim that RL-only degrades on the friction patches {v}."
            )
        add(_mechanism(e1, "E1"))
        es1 = [r for r in e1 if r["controller"] == "es"]
        if es1:
            k, n = _success(es1)
            off = sum(bool(r["off_table"]) for r in es1)
            fails = k / n <= 0.2
            out.append(
                f"E1: ES-only succeeds in {k}/{n} episodes and pushes the block off the table "
                f"in {off}/{n}: the claim that ES-only fails (rule: success <= 20%) "
                f"{'holds' if fails else 'does not hold'}; the claim that it drives the block "
                f"off the table {'holds' if off > n / 2 else 'does not hold'} "
                "(rule: in more than half of the episodes)."
            )
    for exp, metric, what in (
        ("E2", "mean_d2", "ES-DRL tracks the circling goal more closely than RL"),
        ("E3", "mean_d2", "ES-DRL tracks the 3D goal more closely than RL"),
    ):
        rs = by_exp.get(exp, [])
        if rs:
            add(_claim(rs, "es-drl", "rl", metric, what, exp))
            add(_mechanism(rs, exp))
            add(_claim(rs, "es-drl", "rl", "tracking_error",
                       f"{what} after its handoff (tracking error; RL counted from step 1)",
                       exp))
    for exp, metric in (("E1", "final_d2"), ("E2", "mean_d2"), ("E3", "mean_d2")):
        rs = by_exp.get(exp, [])
        if rs:
            add(_claim(rs, "es-drl-reacquire", "es-drl", metric,
                       "re-acquiring contact improves on the one-way switch "
                       "(the paper's future work)", exp))
            add(_claim(rs, "es-drl-reacquire", "rl", metric,
                       "ES-DRL with re-acquisition beats RL-only (not a claim of the paper)",
                       exp))
    for v, cell in sorted(_cells(by_exp.get("E4", [])).items()):
        flat = [r for c in cell.values() for r in c]
        add(_claim(flat, "es-drl", "rl", "final_d2", f"ES-DRL beats RL under {v}", "E4"))
    return out


def _sweep_blocks(sweep_file: Path | None) -> list[Block]:
    if sweep_file is None or not sweep_file.is_file():
        return [Block("p", "No sweep results file found; the settings above are as committed.")]
    data = json.loads(sweep_file.read_text())
    pols = "; ".join(f"{t}: epochs {p.get('epochs')}, sha256 {str(p.get('sha256'))[:12]}"
                     for t, p in data.get("policies", {}).items())
    seeds = data.get("seeds") or []
    rl = "; ".join(f"{k}: {_pm(v['mean'], v['half'])} m ({v['objective']})"
                   for k, v in data.get("rl_baseline", {}).items())
    blocks = [Block("p", (
        f"From `{sweep_file.name}`: {len(seeds)} sweep seeds from {seeds[0] if seeds else '-'} "
        f"(disjoint from the evaluation seeds), objective per scenario as listed, policies "
        f"{pols}; default reading chosen: {data.get('default_reading')}. RL-only on the "
        f"sweep seeds, for reference: {rl or 'n/a'}. Best setting of each reading:"
    ))]
    rows = []
    for key, res in data.get("best", {}).items():
        for name, best in res.items():
            if name == "chosen":
                continue
            reading = best["reading"]
            rows.append([key, best["controller"], reading, best["objective"],
                         _pm(best["mean"], best["half"]),
                         json.dumps({k: best["params"][k] for k in ("alpha", "k", "dt")}),
                         "yes" if res.get("chosen", {}).get(best["controller"]) == reading
                         else ""])
    blocks.append(Block("table", (
        ["scenario", "controller", "reading", "objective", "mean ± 95% CI (m)",
         "alpha, k, dt", "chosen"], rows)))
    return blocks


def _reading_blocks(
    records: Sequence[dict[str, Any]], readings: Sequence[dict[str, Any]]
) -> list[Block]:
    """ES-DRL under both readings on the evaluation seeds, RL alongside."""
    rows = []
    claims = []
    for exp_var in sorted({(r["experiment"], r["variant"]) for r in readings}):
        main = [r for r in records if (r["experiment"], r["variant"]) == exp_var]
        alt = [r for r in readings if (r["experiment"], r["variant"]) == exp_var]
        default = [r for r in main if r["controller"] == "es-drl"]
        rl = [r for r in main if r["controller"] == "rl"]
        for label, rs in (("RL-only", rl), ("ES-DRL, default reading", default),
                          ("ES-DRL, other reading", alt)):
            if not rs:
                continue
            s = summarize(rs)
            es = rs[0]["config"].get("es") or {}
            rows.append([f"{exp_var[0]} {exp_var[1]}", label, str(es.get("reading", "-")),
                         _pm(*s.means["final_d2"][:2]), _pm(*s.means["mean_d2"][:2]),
                         _rate(s.rates["success"], s.n)])
        if default and alt:
            both = [{**r, "controller": "alt"} for r in alt] + default
            d, h, n = paired_difference(both, "es-drl", "alt", "mean_d2")
            claims.append(
                f"{exp_var[0]} {exp_var[1]}: mean d2 of the default reading "
                f"({default[0]['config']['es']['reading']}) minus the other "
                f"({alt[0]['config']['es']['reading']}) = {_pm(d, h)} m over {n} seeds: the "
                f"claim that the default reading tracks better {verdict(d, h, n)}.")
    return [
        Block("h3", "Both readings on the evaluation seeds (each with its own swept setting)"),
        Block("table", (["experiment", "controller", "reading", "final d2 (m)",
                         "mean d2 (m)", "success"], rows)),
        Block("ul", claims),
    ]


def _settings_table(cfg: ReproduceConfig) -> Block:
    from esdrl.experiments.settings import ES_SETTINGS

    table = cfg.es_settings or ES_SETTINGS
    rows = []
    for key, kinds in table.items():
        for kind, p in kinds.items():
            bound = p.get("bound")
            rows.append([key, kind, str(p.get("reading", "-")), f"{float(p['alpha']):.4g}",
                         _fmt(float(p["k"]), 2), _fmt(float(p["dt"]), 4),
                         "-" if bound is None else _fmt(float(bound), 3),
                         str(p.get("start", "-"))])
    return Block("table", (["settings key", "controller", "reading", "alpha", "k", "dt",
                            "bound (rho / Delta)", "start"], rows))


def build_blocks(
    out: Path, records: Sequence[dict[str, Any]], *, variants: Sequence[Variant],
    cfg: ReproduceConfig, policies: Mapping[str, PolicyRef], episodes_wall_s: float,
    new_episodes: int, readings: Sequence[dict[str, Any]] = (),
) -> list[Block]:
    from esdrl.experiments import figures
    from esdrl.experiments.settings import ES_SETTINGS_VERSION

    pol = "; ".join(
        f"{t}: {p.source} (epochs {p.epochs}, sha256 {p.sha256[:12]})" for t, p in policies.items()
    )
    seeds = sorted({r["seed"] for r in records})
    blocks = [
        Block("h1", "ES-DRL reproduction report"),
        Block("p", (
            f"Mode: {'quick' if cfg.quick else 'full'}; {len(records)} episodes "
            f"({new_episodes} computed in this run, the rest resumed), seeds "
            f"{seeds[0] if seeds else '-'}..{seeds[-1] if seeds else '-'} "
            f"({cfg.n_seeds} per cell); {cfg.jobs} worker(s); wall-clock of the episodes "
            f"{episodes_wall_s / 60:.1f} min. Policies: {pol or 'none'}. ES settings version "
            f"{cfg.settings_version} (package: {ES_SETTINGS_VERSION}); re-acquisition after "
            f"{cfg.reacquire_after} contact-free steps."
        )),
        Block("p", (
            "Statistics: means across seeds with 95% Student-t intervals (±half-width); "
            "rates with 95% Wilson intervals; controller comparisons paired over seeds. "
            "time to goal averages the episodes that reached d2 <= 0.05 m (column 'reached "
            "goal' counts them). tracking error = mean d2 after t_c (after step 1 for "
            "controllers without a switch and ES-DRL episodes without contact), so it is "
            "not the same window for every controller; mean d2 (all steps) is. Contact "
            "losses count switch-signal (push: contact, pick-and-place: grasp) True -> False "
            "transitions after t_c or the first contact. success = final d2 <= 0.05 m and "
            "the block on the table. An episode that ends early (block off the table) counts "
            "its remaining steps at its final d2 in mean d2 and tracking error."
        )),
        Block("h2", "Headline: the primary metric of each cell"),
        _headline(records, variants, cfg.controllers),
        Block("h2", "Claims of the paper, checked against these measurements"),
        Block("ul", _claims(records)),
        Block("h2", "ES settings and the two readings of eq. es_update"),
        _settings_table(cfg),
    ]
    sweep = Path(cfg.sweep_file) if cfg.sweep_file else _default_sweep_file()
    blocks += _sweep_blocks(sweep)
    if readings:
        blocks += _reading_blocks(records, readings)
    figdir = out / "figures"
    by_exp: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_exp.setdefault(r["experiment"], []).append(r)
    for exp in sorted(by_exp):
        blocks.append(Block("h2", exp))
        cells = _cells(by_exp[exp])
        for v in [v for v in variants if v.experiment == exp]:
            if v.variant not in cells:
                continue
            blocks.append(Block("h3", f"{exp} {v.variant}: {v.description} "
                                      f"(horizon {v.env.horizon} steps)"))
            blocks.append(_table(cells[v.variant], cfg.controllers))
            if cfg.figures:
                recs = [r for c in cells[v.variant].values() for r in c]
                p = figures.plot_d2_bands(recs, cfg.controllers, f"{exp} {v.variant}: d2(t)",
                                          figdir / f"d2_{exp}_{v.variant}.png")
                blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                            f"{exp} {v.variant}: mean d2(t), 95% t-band")))
    if cfg.figures:
        blocks += _paper_figures(out, by_exp, cfg)
    return blocks


def _default_sweep_file() -> Path | None:
    """The committed sweep evidence, shipped as package data (``esdrl/sweeps/``; the
    repository's ``sweeps/`` links there), so installed use finds it from any folder."""
    f = Path(__file__).resolve().parents[1] / "sweeps" / "es_sweep.json"
    return f if f.is_file() else None


def _paper_figures(
    out: Path, by_exp: Mapping[str, list[dict[str, Any]]], cfg: ReproduceConfig
) -> list[Block]:
    from esdrl.experiments import figures

    blocks: list[Block] = []
    rows = [(title, scen, by_exp[e]) for e, title, scen in (
        ("E1", "fixed goal", "push-friction-patches"),
        ("E2", "moving goal", "push-friction-patches-circle")) if e in by_exp]
    if rows:
        blocks.append(Block("h2", "Fig. push: paths over the friction patches (first seed)"))
        p = figures.plot_push_paths(rows, cfg.controllers, out / "figures" / "fig_push.png")
        blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                    "block (colour) and goal (black) paths, gripper in grey; "
                                    "x marks the RL -> ES handoff")))
    if "E3" in by_exp:
        blocks.append(Block("h2", "Fig. PickAndPlace: 3D tracking (first seed)"))
        p = figures.plot_pnp_paths(by_exp["E3"], cfg.controllers,
                                   out / "figures" / "fig_pick_and_place.png")
        blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                    "3D path and x, y, z(t): goal dashed, block in colour; "
                                    "dotted line: handoff")))
    return blocks


def render_markdown(blocks: Sequence[Block]) -> str:
    lines: list[str] = []
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            lines += ["#" * int(b.kind[1]) + " " + str(b.content), ""]
        elif b.kind == "p":
            lines += [str(b.content), ""]
        elif b.kind == "ul":
            lines += [f"- {item}" for item in b.content] + [""]
        elif b.kind == "table":
            head, rows = b.content
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|" + "|".join("---" for _ in head) + "|")
            lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
            lines.append("")
        elif b.kind == "img":
            src, cap = b.content
            lines += [f"![{cap}]({src})", ""]
    return "\n".join(lines)


def render_html(blocks: Sequence[Block]) -> str:
    e: Callable[[Any], str] = lambda s: html.escape(str(s))  # noqa: E731
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>ES-DRL report</title>",
             "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
             "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #aaa;"
             "padding:2px 6px}img{max-width:100%}</style></head><body>"]
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            parts.append(f"<{b.kind}>{e(b.content)}</{b.kind}>")
        elif b.kind == "p":
            parts.append(f"<p>{e(b.content)}</p>")
        elif b.kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{e(i)}</li>" for i in b.content) + "</ul>")
        elif b.kind == "table":
            head, rows = b.content
            parts.append("<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in head) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in row) + "</tr>"
                      for row in rows]
            parts.append("</table>")
        elif b.kind == "img":
            src, cap = b.content
            parts.append(f"<figure><img src='{e(src)}' alt='{e(cap)}'>"
                         f"<figcaption>{e(cap)}</figcaption></figure>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(
    out: Path, records: Sequence[dict[str, Any]], *, variants: Sequence[Variant],
    cfg: ReproduceConfig, policies: Mapping[str, PolicyRef], episodes_wall_s: float,
    new_episodes: int, readings: Sequence[dict[str, Any]] = (),
) -> list[Block]:
    """Write ``report.md``, ``report.html`` and the figures; return the blocks."""
    blocks = build_blocks(out, records, variants=variants, cfg=cfg, policies=policies,
                          episodes_wall_s=episodes_wall_s, new_episodes=new_episodes,
                          readings=readings)
    (out / "report.md").write_text(render_markdown(blocks))
    (out / "report.html").write_text(render_html(blocks))
    return blocks

