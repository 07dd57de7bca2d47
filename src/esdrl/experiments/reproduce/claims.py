"""What the reproduction report states, computed from the records before anything renders.

:func:`report_findings` turns the episode records (and the reading comparison's) into
:class:`Findings`: each cell's across-seed summary, every paired comparison of the
comparison table, the paper's claims as sentences with their verdicts, the three-sentence
answer to the report's question, and the reading comparison.
:mod:`esdrl.experiments.reproduce.report` only lays these out.

Every claim sentence is generated from the measured numbers with a stated rule, so a claim
of the paper that our measurements do not support is reported as such. Comparisons between
two controllers are *paired* over seeds (:mod:`esdrl.experiments.compare`), with Holm's
correction within each list of tests: the comparison table (every controller against
RL-only, and every other one against one-way ES-DRL: :data:`esdrl.control.BASELINE` and
:data:`esdrl.control.METHOD`), the paper's claims, and the reading comparison. Which
controller a claim is about is asked of the registry (the baseline, the paper's method,
the controllers with a switch, the re-acquiring ones, those without a policy), never
compared by name.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from esdrl.control import BASELINE, METHOD, REGISTRY, controller_spec
from esdrl.envs.scenario_base import TABLE_X, TABLE_Y
from esdrl.envs.scenarios import SCENARIOS, scenario_config
from esdrl.envs.track3d import Track3DConfig
from esdrl.experiments.compare import (
    ALPHA,
    Comparison,
    holm_adjust,
    paired,
    paired_records,
)
from esdrl.experiments.metrics import Summary, summarize
from esdrl.experiments.palette import format_metric, format_pm, label
from esdrl.experiments.specs import Variant
from esdrl.stats import PairedTest, holm

__all__ = [
    "CLOSE_D2",
    "CLOSE_SUCCESS",
    "METRIC_NAME",
    "TRACKING",
    "Cell",
    "Findings",
    "ReadingRow",
    "cell_name",
    "comparisons",
    "primary",
    "report_findings",
    "track_note",
    "verdict",
]

#: E0: ES-DRL is "close to RL" when its mean final d2 is within this of RL's (paired) ...
CLOSE_D2 = 0.02
#: ... and its success rate within this many points of RL's.
CLOSE_SUCCESS = 0.15
#: Experiments whose goal moves (tracking cells): primary metric mean d2 over the episode,
#: and "success" is the fraction of steps within the goal distance, not the final d2.
TRACKING = ("E2", "E3")
#: A median contact this short after t_c (steps) means ES lost the block right away.
_SHORT_CONTACT = 10

METRIC_NAME = {"final_d2": "final d2", "mean_d2": "mean d2", "tracking_error":
               "tracking error"}

_SWITCHING = tuple(n for n, s in REGISTRY.items() if s.has_switch)
_REACQUIRING = tuple(n for n, s in REGISTRY.items() if s.reacquires)
_POLICY_FREE = tuple(n for n, s in REGISTRY.items() if s.uses_es and not s.needs_policy)


def primary(experiment: str) -> str:
    """The cell's primary metric: mean d2 where the goal moves, final d2 where it is fixed."""
    return "mean_d2" if experiment in TRACKING else "final_d2"


def _value(r: Mapping[str, Any], metric: str) -> float:
    v = r.get(metric)
    return math.nan if v is None else float(v)


def _p(p: float, name: str = "p") -> str:
    """``p = 0.012``, or ``p < 0.001``."""
    if not math.isfinite(p):
        return f"{name} n/a"
    return f"{name} < 0.001" if p < 0.001 else f"{name} = {p:.3f}"


def verdict(mean: float, half: float, n: int, p_adjusted: float | None = None,
            family: int = 0) -> str:
    """Verdict on a claim "the difference is negative" (lower is better).

    Significance is Holm's adjusted p-value below :data:`~esdrl.experiments.compare.ALPHA`
    when ``p_adjusted`` is given (``family`` tests in the list), else the paired 95%
    interval excluding 0.
    """
    if n < 2 or not math.isfinite(half):
        return "cannot be judged (fewer than 2 paired seeds)"
    if p_adjusted is None:
        sig = mean + half < 0 or mean - half > 0
        why = "the paired 95% interval of the difference excludes 0"
        why_not = "the 95% interval includes 0"
    else:
        sig = p_adjusted < ALPHA
        why = f"{_p(p_adjusted, 'Holm-adjusted p')} over {family} tests"
        why_not = why
    if mean < 0 and sig:
        return f"holds ({why})"
    if mean < 0:
        return f"holds in the mean but not significantly ({why_not})"
    if mean > 0 and sig:
        return f"does not hold: the opposite difference is significant ({why})"
    return "does not hold (no improvement in the mean)"


# -- the numbers of each cell ---------------------------------------------------------------
@dataclass(frozen=True)
class Cell:
    """One (experiment, variant, controller) cell: its summary over seeds and horizon."""

    summary: Summary
    horizon: int


def _cells(records: Sequence[dict[str, Any]]) -> dict[tuple[str, str, str], Cell]:
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        by.setdefault((r["experiment"], r["variant"], r["controller"]), []).append(r)
    return {k: Cell(summarize(rs), max((int(r["config"]["env"]["horizon"]) for r in rs
                                        if "config" in r), default=0))
            for k, rs in by.items()}


# -- the comparison table -------------------------------------------------------------------
def comparisons(
    records: Sequence[dict[str, Any]], variants: Sequence[Variant],
    controllers: Sequence[str],
) -> list[Comparison]:
    """Every controller but the baseline against the baseline (RL-only), and every one but
    those two against the paper's method (one-way ES-DRL), per cell, on the cell's primary
    metric and, where the goal is fixed (not :data:`TRACKING`), on success (McNemar's exact
    test: :mod:`esdrl.experiments.compare`); Holm over every test of both endpoints.
    ``where`` is ``{"experiment", "variant"}``."""
    by_exp_var: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        by_exp_var.setdefault((r["experiment"], r["variant"]), []).append(r)
    raw: list[Comparison] = []
    for v in variants:
        rs = by_exp_var.get((v.experiment, v.variant), [])
        have = {r["controller"] for r in rs}
        metric = primary(v.experiment)
        for base in (BASELINE, METHOD):
            if base not in have:
                continue
            for c in controllers:
                if c in (BASELINE, base) or c not in have:
                    continue
                raw.append(paired({"experiment": v.experiment, "variant": v.variant}, c, base,
                                  metric, [r for r in rs if r["controller"] == c],
                                  [r for r in rs if r["controller"] == base],
                                  success=v.experiment not in TRACKING))
    return holm_adjust(raw)


def cell_name(c: Comparison) -> str:
    """``E1 friction-fixed``: the cell of a comparison of the table."""
    return f"{c.where['experiment']} {c.where['variant']}"


def _answer(comps: Sequence[Comparison], cells: Mapping[tuple[str, str, str], Cell],
            variants: Sequence[Variant], controllers: Sequence[str]) -> str:
    """The answer to the report's question in three sentences, from the comparisons."""
    vs_rl = [x for x in comps if x.b == BASELINE]
    names_of_cells = list(dict.fromkeys(cell_name(x) for x in vs_rl))

    def tally(c: str) -> tuple[list[str], list[str]]:
        xs = [x for x in vs_rl if x.a == c]
        return ([cell_name(x) for x in xs if x.outcome == "win"],
                [cell_name(x) for x in xs if x.outcome == "loss"])

    def names(cs: Sequence[str]) -> str:
        return ", ".join(cs) if cs else "none"

    out = []
    n_seeds = max((x.n for x in vs_rl), default=0)
    n_tests = sum(1 + (x.success_test is not None) for x in comps)
    if any(x.a == METHOD for x in vs_rl):
        better, worse = tally(METHOD)
        n_cells = len({cell_name(x) for x in vs_rl if x.a == METHOD})
        rest = n_cells - len(better) - len(worse)
        lead = ("Yes" if len(better) * 2 > n_cells else "Not shown" if not better and not worse
                else "Mostly no" if len(worse) > len(better) else "Mixed")
        out.append(
            f"{lead}: the paper's one-way ES-DRL does better than RL-only in "
            f"{len(better)} of {n_cells} cells ({names(better)}), worse in {len(worse)} and "
            f"not significantly different in {rest} (the cell's primary metric and, where "
            f"the goal is fixed, success, paired over {n_seeds} seeds, Holm-corrected over "
            f"{n_tests} tests; worse when either endpoint says so)."
        )
    others = [c for c in controllers if c not in (BASELINE, METHOD)
              and any(x.a == c for x in vs_rl)]
    if others:
        parts = []
        for c in others:
            better, worse = tally(c)
            parts.append(f"{label(c)} is better than RL-only in {len(better)} "
                         f"({names(better)}) and worse in {len(worse)}")
        out.append(f"Of the other controllers, over the same {len(names_of_cells)} cells: "
                   + "; ".join(parts) + ".")
    heavy = []
    for c in controllers:
        hits = []
        for v in variants:
            cell = cells.get((v.experiment, v.variant, c))
            if cell is None:
                continue
            off, n = cell.summary.rates["off_table"][3], cell.summary.n
            if n and off * 2 > n:
                hits.append(f"{v.experiment} {v.variant} ({off}/{n})")
        if hits:
            heavy.append(f"{label(c)} in {', '.join(hits)}")
    out.append(
        "Read the distances beside the off-table column: the block leaves the table in more "
        "than half of the episodes for " + "; ".join(heavy) + "." if heavy else
        "No controller drops the block off the table in more than half of the episodes of "
        "any cell."
    )
    return " ".join(out)


# -- the paper's claims ---------------------------------------------------------------------
@dataclass(frozen=True)
class _Pending:
    """A paired claim waiting for Holm's correction over the list it belongs to."""

    text: str
    what: str
    test: PairedTest

    def render(self, p_adjusted: float, family: int) -> str:
        t = self.test
        return (f"{self.text}: the claim that {self.what} "
                f"{verdict(t.mean, t.half, t.n, p_adjusted, family)}.")


def _resolve(items: Sequence[str | _Pending]) -> list[str]:
    """Claims as sentences, the paired ones judged after Holm's correction over them all."""
    pending = [x for x in items if isinstance(x, _Pending)]
    adj = dict(zip((id(x) for x in pending), holm([x.test.p for x in pending]), strict=True))
    return [x if isinstance(x, str) else x.render(adj[id(x)], len(pending)) for x in items]


Cells = Mapping[tuple[str, str, str], Cell]


def _claim(records: Sequence[dict[str, Any]], cells: Cells, a: str, b: str, metric: str,
           what: str, name: str | None = None) -> _Pending | None:
    """``a`` against ``b`` on ``metric`` in one cell (``records``: the cell's episodes;
    ``name``: how the sentence names the cell, default its experiment)."""
    if not records:
        return None
    exp, variant = records[0]["experiment"], records[0]["variant"]
    ca, cb = cells.get((exp, variant, a)), cells.get((exp, variant, b))
    if ca is None or cb is None:
        return None
    t = paired_records(records, a, b, metric)
    n_tc = sum(r["t_c"] is not None for r in records if r["controller"] == a)
    handed = (f"; {label(a)} handed over to ES in {n_tc}/{ca.summary.n} episodes"
              if controller_spec(a).has_switch else "")
    return _Pending(
        f"{name or exp}: {label(a)}'s {METRIC_NAME.get(metric, metric)} is "
        f"{format_metric(metric, ca.summary.means[metric])} vs {label(b)}'s "
        f"{format_metric(metric, cb.summary.means[metric])} m (paired difference "
        f"{format_pm(t.mean, t.half)} m over {t.n} seeds, {_p(t.p)}{handed})", what, t)


def _mechanism(records: Sequence[dict[str, Any]], exp: str) -> str | None:
    """How far one-way ES-DRL gets after its handoff: d2 at t_c vs at the end, and how long
    it keeps touching the block."""
    rs = [r for r in records if r["controller"] == METHOD and r.get("t_c") is not None]
    if len(rs) < 2 or "d2_at_t_c" not in rs[0]:
        return None
    handed = summarize(rs)  # the episodes with a handoff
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
        f"{exp} (mechanism): after its handoff, one-way ES-DRL takes d2 from "
        f"{format_metric('d2_at_t_c', handed.means['d2_at_t_c'])} m at t_c to "
        f"{format_metric('final_d2', handed.means['final_d2'])} m at the end ({len(rs)} "
        f"episodes with a handoff); its last contact with the block comes a median "
        f"{med:.0f} steps after t_c.{why}"
    )


def _claims(records: Sequence[dict[str, Any]], cells: Cells) -> list[str]:
    """The paper's claims (and ours beyond it), each a sentence with its rule and verdict;
    the paired ones Holm-corrected over the list."""
    by_exp = _by_variant_of_exp(records)
    out: list[str | _Pending] = []

    def add(s: str | _Pending | None) -> None:
        if s:
            out.append(s)

    for r0, c in itertools.product(("push", "pick-and-place"), _SWITCHING):
        ca, cb = cells.get(("E0", r0, c)), cells.get(("E0", r0, BASELINE))
        if ca is not None and cb is not None:
            t = paired_records(by_exp["E0"][r0], c, BASELINE, "final_d2")
            ka, na = ca.summary.rates["success"][3], ca.summary.n
            kb, nb = cb.summary.rates["success"][3], cb.summary.n
            close = abs(t.mean) <= CLOSE_D2 and abs(ka / na - kb / nb) <= CLOSE_SUCCESS
            out.append(
                f"E0 {r0}: {label(c)}'s final d2 differs from RL's by {format_pm(t.mean, t.half)}"
                f" m (paired, {t.n} seeds); success {ka}/{na} vs RL {kb}/{nb}. Rule: close if "
                f"|difference| <= {CLOSE_D2} m and success within {CLOSE_SUCCESS:.0%} points. "
                f"The claim that {label(c)} stays close to RL in distribution "
                f"{'holds' if close else 'does not hold'}."
            )
    for variant, e1 in by_exp.get("E1", {}).items():
        add(_claim(e1, cells, METHOD, BASELINE, "final_d2",
                   "ES-DRL drives the block closer to the goal than RL over friction patches"))
        rl1, rl0 = cells.get(("E1", variant, BASELINE)), cells.get(("E0", "push", BASELINE))
        if rl1 is not None and rl0 is not None:
            _, lo1, hi1, k1 = rl1.summary.rates["success"]
            _, lo0, hi0, k0 = rl0.summary.rates["success"]
            n1, n0 = rl1.summary.n, rl0.summary.n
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
        for c in _POLICY_FREE:
            es1 = cells.get(("E1", variant, c))
            if es1 is not None:
                k, n = es1.summary.rates["success"][3], es1.summary.n
                off = es1.summary.rates["off_table"][3]
                fails = k / n <= 0.2
                out.append(
                    f"E1: {label(c)} succeeds in {k}/{n} episodes and pushes the block off the "
                    f"table in {off}/{n}: the claim that {label(c)} fails (rule: success <= "
                    f"20%) {'holds' if fails else 'does not hold'}; the claim that it drives "
                    f"the block off the table {'holds' if off > n / 2 else 'does not hold'} "
                    "(rule: in more than half of the episodes)."
                )
    for exp, metric, what in (
        ("E2", "mean_d2", "ES-DRL tracks the circling goal more closely than RL"),
        ("E3", "mean_d2", "ES-DRL tracks the 3D goal more closely than RL"),
    ):
        for variant, rs in by_exp.get(exp, {}).items():
            name = _name(by_exp, exp, variant)
            add(_claim(rs, cells, METHOD, BASELINE, metric, what, name))
            add(_mechanism(rs, name))
            add(_claim(rs, cells, METHOD, BASELINE, "tracking_error",
                       f"{what} after its handoff (tracking error; RL counted from step 1)",
                       name))
    for exp, metric in (("E1", "final_d2"), ("E2", "mean_d2"), ("E3", "mean_d2")):
        for variant, rs in by_exp.get(exp, {}).items():
            name = _name(by_exp, exp, variant)
            for c in _REACQUIRING:
                add(_claim(rs, cells, c, METHOD, metric,
                           "re-acquiring contact improves on the one-way switch "
                           "(the paper's future work)", name))
                add(_claim(rs, cells, c, BASELINE, metric,
                           "ES-DRL with re-acquisition beats RL-only (not a claim of the paper)",
                           name))
    for v, rs in sorted(by_exp.get("E4", {}).items()):
        add(_claim(rs, cells, METHOD, BASELINE, "final_d2", f"ES-DRL beats RL under {v}"))
    return _resolve(out)


def _name(by_exp: Mapping[str, Mapping[str, Any]], exp: str, variant: str) -> str:
    """How a claim names a cell: its experiment, with the variant where there are several."""
    return exp if len(by_exp.get(exp, {})) <= 1 else f"{exp} {variant}"


def track_note(v: Variant) -> str | None:
    """Where a pick-and-place track's goal leaves the table top, from the track itself
    (:meth:`~esdrl.envs.track3d.Track3DConfig.steps_beyond_table`) over the cell's horizon;
    None for a cell of another scenario."""
    cfg = scenario_config(v.env.name, **dict(v.env.kwargs)) if v.env.name in SCENARIOS else None
    if not isinstance(cfg, Track3DConfig):
        return None
    h = v.env.horizon
    beyond = cfg.steps_beyond_table(h)
    xs = [cfg.goal_at(t)[0] for t in range(1, h + 1)]
    table = (f"the table top (x {TABLE_X[0]:g}-{TABLE_X[1]:g} m, y {TABLE_Y[0]:g}-"
             f"{TABLE_Y[1]:g} m)")
    if not beyond:
        return (f"The goal stays over {table} at all {h} steps (x {min(xs):.4f}-"
                f"{max(xs):.4f} m).")
    near = sum(cfg.goal_at(t)[0] < TABLE_X[0] for t in beyond)
    which = ("all of them beyond its near edge" if near == len(beyond)
             else f"{near} of them beyond its near edge")
    return (
        f"The goal lies outside {table} at {len(beyond)} of the {h} steps "
        f"({len(beyond) / h:.1%}), {which} (x down to {min(xs):.4f} m): a block held at the "
        "goal there is over the floor. It counts as off the table only once it is let go "
        "(neither held by both fingers nor lifted 1 cm above its rest height) or falls more "
        "than 3 cm below the table top; a held block never does."
    )


def _by_variant_of_exp(records: Sequence[dict[str, Any]]
                       ) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """experiment -> variant -> records, in the records' order."""
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in records:
        out.setdefault(r["experiment"], {}).setdefault(r["variant"], []).append(r)
    return out


# -- the two readings -----------------------------------------------------------------------
@dataclass(frozen=True)
class ReadingRow:
    """One row of the reading table: a cell, an arm (RL-only, the default and the other
    reading of ES-DRL), its reading of eq. es_update and its summary."""

    cell: str
    arm: str
    reading: str
    summary: Summary


def _readings(records: Sequence[dict[str, Any]], readings: Sequence[dict[str, Any]]
              ) -> tuple[list[ReadingRow], list[str]]:
    """ES-DRL under both readings on the evaluation seeds, RL alongside; the claims that
    the default reading tracks better (Holm over the cells)."""
    rows: list[ReadingRow] = []
    claims: list[str | _Pending] = []
    for exp_var in sorted({(r["experiment"], r["variant"]) for r in readings}):
        cell = f"{exp_var[0]} {exp_var[1]}"
        main = [r for r in records if (r["experiment"], r["variant"]) == exp_var]
        alt = [r for r in readings if (r["experiment"], r["variant"]) == exp_var]
        default = [r for r in main if r["controller"] == METHOD]
        rl = [r for r in main if r["controller"] == BASELINE]
        for name, rs in (("RL-only", rl), ("ES-DRL, default reading", default),
                         ("ES-DRL, other reading", alt)):
            if not rs:
                continue
            es = rs[0]["config"].get("es") or {}
            rows.append(ReadingRow(cell, name, str(es.get("reading", "-")), summarize(rs)))
        if default and alt:
            t = paired({}, "default", "other", "mean_d2", default, alt).test
            claims.append(_Pending(
                f"{cell}: mean d2 of the default reading "
                f"({default[0]['config']['es']['reading']}) minus the other "
                f"({alt[0]['config']['es']['reading']}) = {format_pm(t.mean, t.half)} m over "
                f"{t.n} seeds ({_p(t.p)})", "the default reading tracks better", t))
    return rows, _resolve(claims)


# -- all of it ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Findings:
    """Everything the report states, computed; the report only lays it out."""

    cells: Mapping[tuple[str, str, str], Cell]
    """(experiment, variant, controller) -> summary over seeds."""
    comparisons: list[Comparison]
    """The comparison table (against the baseline and the paper's method), Holm-adjusted."""
    answer: str
    claims: list[str]
    reading_rows: list[ReadingRow]
    reading_claims: list[str]
    track_notes: Mapping[tuple[str, str], str]
    """(experiment, variant) -> where its moving goal leaves the table (:func:`track_note`)."""


def report_findings(records: Sequence[dict[str, Any]], variants: Sequence[Variant],
         controllers: Sequence[str], readings: Sequence[dict[str, Any]] = ()) -> Findings:
    """The report's findings from the episode records (and the other reading's)."""
    cells = _cells(records)
    comps = comparisons(records, variants, controllers)
    rows, reading_claims = _readings(records, readings) if readings else ([], [])
    return Findings(cells=cells, comparisons=comps,
                    answer=_answer(comps, cells, variants, controllers),
                    claims=_claims(records, cells), reading_rows=rows,
                    reading_claims=reading_claims,
                    track_notes={(v.experiment, v.variant): note for v in variants
                                 if (note := track_note(v)) is not None})
