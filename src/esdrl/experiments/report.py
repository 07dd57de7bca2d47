"""``report.md`` and ``report.html``: the answer first, then tables, figures and claims.

The first screen states the question, answers it in three sentences generated from the
numbers, cites the paper, shows one forest plot (each controller's paired difference to
RL-only, per cell) and a headline table (primary metric, success, off-table). Details
follow: the run, every controller against RL-only and one-way ES-DRL, the paper's claims,
the ES settings and sweep, and one section per experiment.

Every claim sentence is generated from the measured numbers with a stated rule, so a claim
of the paper that our measurements do not support is reported as such. Comparisons between
two controllers are *paired* over seeds (the same seed gives the same initial state to
every controller): the difference's mean, 95% Student-t interval and paired t-test, with
Holm's correction within each list of tests (:mod:`esdrl.stats`). Means in the tables are
across seeds with 95% t-intervals cut to the range of their metric; rates carry 95% Wilson
intervals. The report is a template filled from computed numbers, not a place where numbers
are made.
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

from esdrl.envs import SUCCESS_DISTANCE
from esdrl.experiments.labels import LABELS, format_pm, label
from esdrl.experiments.metrics import (
    mean_ci,
    paired_difference,
    paired_records,
    summarize,
    wilson_interval,
)
from esdrl.experiments.specs import Variant
from esdrl.stats import PairedTest, holm

if TYPE_CHECKING:
    from esdrl.experiments.reproduce import ReproduceConfig
    from esdrl.experiments.runner import PolicyRef

__all__ = ["LABELS", "Block", "Comparison", "comparisons", "paired_difference",
           "render_html", "render_markdown", "verdict", "write_report"]

#: E0: ES-DRL is "close to RL" when its mean final d2 is within this of RL's (paired) ...
CLOSE_D2 = 0.02
#: ... and its success rate within this many points of RL's.
CLOSE_SUCCESS = 0.15
#: Family-wise error rate of each list of tests (Holm's correction within the list).
ALPHA = 0.05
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

#: Experiments whose goal moves (tracking cells): primary metric mean d2 over the episode,
#: and "success" is the fraction of steps within the goal distance, not the final d2.
TRACKING = ("E2", "E3")
_MOVING = TRACKING

#: What each metric can take, to cut intervals to: (low, high); None: the cell's horizon.
_RANGE: dict[str, tuple[float, float | None]] = {
    "final_d2": (0.0, math.inf), "min_d2": (0.0, math.inf), "mean_d2": (0.0, math.inf),
    "tracking_error": (0.0, math.inf), "d2_at_t_c": (0.0, math.inf),
    "time_to_goal": (0.0, None), "fraction_within_goal": (0.0, 1.0),
    "contact_losses": (0.0, math.inf),
}


@dataclass(frozen=True)
class Block:
    """One element of the report: heading, paragraph, bullet list, table or image.

    ``lead`` is a paragraph that opens with a bold label: ``(label, text)``.
    """

    kind: str
    content: Any


def _fmt(x: float | None, nd: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _num(x: float) -> str:
    """A setting for display: 4 significant digits (dt 0.359, alpha 0.1, k 300)."""
    return f"{x:.4g}"


_pm = format_pm


def _ci(metric: str, mhn: tuple[float, float, int], nd: int = 3, horizon: int = 0) -> str:
    """A metric's mean and interval, cut to the metric's range (:data:`_RANGE`)."""
    lo, hi = _RANGE.get(metric, (-math.inf, math.inf))
    return _pm(mhn[0], mhn[1], nd, lo, float(horizon) if hi is None else hi)


def _rate(p: tuple[float, float, float, int], n: int) -> str:
    rate, lo, hi, k = p
    if n == 0:
        return "n/a"
    return f"{k}/{n} = {rate:.2f} [{lo:.2f}, {hi:.2f}]"


def _p(p: float, name: str = "p") -> str:
    """``p = 0.012``, or ``p < 0.001``."""
    if not math.isfinite(p):
        return f"{name} n/a"
    return f"{name} < 0.001" if p < 0.001 else f"{name} = {p:.3f}"


def _value(r: Mapping[str, Any], metric: str) -> float:
    v = r.get(metric)
    return math.nan if v is None else float(v)


def verdict(mean: float, half: float, n: int, p_adjusted: float | None = None,
            family: int = 0) -> str:
    """Verdict on a claim "the difference is negative" (lower is better).

    Significance is Holm's adjusted p-value below :data:`ALPHA` when ``p_adjusted`` is
    given (``family`` tests in the list), else the paired 95% interval excluding 0.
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


def _cells(records: Sequence[dict[str, Any]]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    out: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for r in records:
        out.setdefault(r["variant"], {}).setdefault(r["controller"], []).append(r)
    return out


_TABLE_HEAD = [
    "controller", "n", "success [95% Wilson]", "final d2 (m)", "min d2 (m)",
    "time to goal (steps)", "reached goal", "tracking error (m)", "mean d2 (m)",
    "fraction of steps within 0.05 m", "off table", "contact losses",
]


def _horizon(rs: Sequence[Mapping[str, Any]]) -> int:
    return max((int(r["config"]["env"]["horizon"]) for r in rs if "config" in r), default=0)


def _table(by_ctrl: Mapping[str, list[dict[str, Any]]], controllers: Sequence[str],
           tracking: bool = False) -> Block:
    rows = []
    for c in controllers:
        rs = by_ctrl.get(c, [])
        if not rs:
            continue
        s = summarize(rs)
        m = s.means
        h = _horizon(rs)
        rows.append([
            label(c), str(s.n), _rate(s.rates["success"], s.n), _ci("final_d2", m["final_d2"]),
            _ci("min_d2", m["min_d2"]), _ci("time_to_goal", m["time_to_goal"], 1, h),
            _rate(s.rates["reached_goal"], s.n), _ci("tracking_error", m["tracking_error"]),
            _ci("mean_d2", m["mean_d2"]),
            _ci("fraction_within_goal", m["fraction_within_goal"], 2),
            _rate(s.rates["off_table"], s.n), _ci("contact_losses", m["contact_losses"], 1),
        ])
    head = list(_TABLE_HEAD)
    if tracking:
        # The goal moves: ending near it is not what the cell asks; name it for what it is.
        head[2] = "ends within 0.05 m, on table [95% Wilson]"
    return Block("table", (head, rows))


def _primary(experiment: str) -> str:
    """The cell's primary metric: mean d2 where the goal moves, final d2 where it is fixed."""
    return "mean_d2" if experiment in TRACKING else "final_d2"


_METRIC_NAME = {"final_d2": "final d2", "mean_d2": "mean d2", "tracking_error":
                "tracking error"}


def _by_cell(
    records: Sequence[dict[str, Any]]
) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in records:
        by.setdefault((r["experiment"], r["variant"], r["controller"]), []).append(r)
    return by


def _headline(
    records: Sequence[dict[str, Any]], variants: Sequence[Variant], controllers: Sequence[str]
) -> list[Block]:
    """One row per cell, one column per controller: primary metric, success, off-table."""
    by = _by_cell(records)
    rows = []
    for v in variants:
        metric = _primary(v.experiment)
        row = [f"{v.experiment} {v.variant}", _METRIC_NAME[metric]]
        for c in controllers:
            rs = by.get((v.experiment, v.variant, c), [])
            if not rs:
                row.append("-")
                continue
            m = _ci(metric, mean_ci(_value(r, metric) for r in rs))
            if v.experiment in TRACKING:
                f = mean_ci(_value(r, "fraction_within_goal") for r in rs)[0]
                ok = f"{f:.0%} in goal"
            else:
                ok = "{}/{} ok".format(*_success(rs))
            off = sum(bool(r["off_table"]) for r in rs)
            row.append(f"{m}; {ok}; off {off}/{len(rs)}")
        if any((v.experiment, v.variant, c) in by for c in controllers):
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


@dataclass(frozen=True)
class Comparison:
    """One paired test of the comparison table: ``controller - baseline`` in one cell."""

    experiment: str
    variant: str
    controller: str
    baseline: str
    metric: str
    test: PairedTest
    p_holm: float

    @property
    def cell(self) -> str:
        return f"{self.experiment} {self.variant}"

    @property
    def significant(self) -> bool:
        return math.isfinite(self.p_holm) and self.p_holm < ALPHA

    def outcome(self) -> str:
        """"better" / "worse" (significant after Holm) or "n.s."."""
        if not self.significant:
            return "n.s."
        return "better" if self.test.mean < 0 else "worse"


def comparisons(
    records: Sequence[dict[str, Any]], variants: Sequence[Variant],
    controllers: Sequence[str],
) -> list[Comparison]:
    """Every controller but RL-only against RL-only, and every one but those two against
    one-way ES-DRL, per cell, on the cell's primary metric; Holm over all of them."""
    by_exp_var: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        by_exp_var.setdefault((r["experiment"], r["variant"]), []).append(r)
    raw: list[tuple[str, str, str, str, str, PairedTest]] = []
    for v in variants:
        rs = by_exp_var.get((v.experiment, v.variant), [])
        have = {r["controller"] for r in rs}
        metric = _primary(v.experiment)
        for base in ("rl", "es-drl"):
            if base not in have:
                continue
            for c in controllers:
                if c in ("rl", base) or c not in have:
                    continue
                raw.append((v.experiment, v.variant, c, base, metric,
                            paired_records(rs, c, base, metric)))
    adj = holm([t.p for *_, t in raw])
    return [Comparison(e, vv, c, b, m, t, p) for (e, vv, c, b, m, t), p in zip(raw, adj,
                                                                                strict=True)]


def _comparison_blocks(comps: Sequence[Comparison], controllers: Sequence[str]) -> list[Block]:
    cols = [(c, b) for b in ("rl", "es-drl") for c in controllers
            if c not in ("rl", b) and any(x.controller == c and x.baseline == b for x in comps)]
    by = {(x.cell, x.controller, x.baseline): x for x in comps}
    cells = list(dict.fromkeys(x.cell for x in comps))
    rows = []
    for cell in cells:
        row = [cell, _METRIC_NAME[next(x.metric for x in comps if x.cell == cell)]]
        for c, b in cols:
            x = by.get((cell, c, b))
            row.append("-" if x is None else
                       f"{x.test.mean:+.3f} ± {x.test.half:.3f} {x.outcome()}"
                       if math.isfinite(x.test.half) else f"{x.test.mean:+.3f} n/a")
        rows.append(row)
    n_sig = sum(x.significant for x in comps)
    return [
        Block("table", (["cell", "metric"] + [f"{label(c)} − {label(b)}" for c, b in cols],
                        rows)),
        Block("p", (
            "Each entry: the paired difference of the cell's primary metric (m; negative: "
            "the first controller ends closer to the goal), its 95% t-interval, and the "
            f"verdict after Holm's correction over all {len(comps)} tests of this table "
            f"(family-wise error {ALPHA:.0%}): 'better' or 'worse' when the paired t-test's "
            f"Holm-adjusted p-value is below {ALPHA}, 'n.s.' otherwise; {n_sig} of "
            f"{len(comps)} are significant. The interval shown is not adjusted, so an "
            "interval that excludes 0 can still be 'n.s.'."
        )),
    ]


def _answer(comps: Sequence[Comparison], records: Sequence[dict[str, Any]],
            variants: Sequence[Variant], controllers: Sequence[str]) -> str:
    """The answer to :data:`QUESTION` in three sentences, from the comparisons."""
    vs_rl = [x for x in comps if x.baseline == "rl"]
    cells = list(dict.fromkeys(x.cell for x in vs_rl))

    def tally(c: str) -> tuple[list[str], list[str]]:
        xs = [x for x in vs_rl if x.controller == c]
        return ([x.cell for x in xs if x.outcome() == "better"],
                [x.cell for x in xs if x.outcome() == "worse"])

    def names(cs: Sequence[str]) -> str:
        return ", ".join(cs) if cs else "none"

    out = []
    n_seeds = max((x.test.n for x in vs_rl), default=0)
    if any(x.controller == "es-drl" for x in vs_rl):
        better, worse = tally("es-drl")
        n_cells = len({x.cell for x in vs_rl if x.controller == "es-drl"})
        rest = n_cells - len(better) - len(worse)
        lead = ("Yes" if len(better) * 2 > n_cells else "Not shown" if not better and not worse
                else "Mostly no" if len(worse) > len(better) else "Mixed")
        out.append(
            f"{lead}: the paper's one-way ES-DRL ends closer to the goal than RL-only in "
            f"{len(better)} of {n_cells} cells ({names(better)}), farther in {len(worse)} and "
            f"not significantly different in {rest} (the cell's primary metric, paired over "
            f"{n_seeds} seeds, Holm-corrected over {len(comps)} tests)."
        )
    others = [c for c in controllers if c not in ("rl", "es-drl")
              and any(x.controller == c for x in vs_rl)]
    if others:
        parts = []
        for c in others:
            better, worse = tally(c)
            parts.append(f"{label(c)} is better than RL-only in {len(better)} "
                         f"({names(better)}) and worse in {len(worse)}")
        out.append(f"Of the other controllers, over the same {len(cells)} cells: "
                   + "; ".join(parts) + ".")
    by = _by_cell(records)
    heavy = []
    for c in controllers:
        hits = []
        for v in variants:
            rs = by.get((v.experiment, v.variant, c), [])
            off = sum(bool(r["off_table"]) for r in rs)
            if rs and off * 2 > len(rs):
                hits.append(f"{v.experiment} {v.variant} ({off}/{len(rs)})")
        if hits:
            heavy.append(f"{label(c)} in {', '.join(hits)}")
    out.append(
        "Read the distances beside the off-table column: the block leaves the table in more "
        "than half of the episodes for " + "; ".join(heavy) + "." if heavy else
        "No controller drops the block off the table in more than half of the episodes of "
        "any cell."
    )
    return " ".join(out)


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


def _claim(
    records: Sequence[dict[str, Any]], a: str, b: str, metric: str, what: str, exp: str
) -> _Pending | None:
    cs = {r["controller"] for r in records}
    if a not in cs or b not in cs:
        return None
    ma = mean_ci(_value(r, metric) for r in records if r["controller"] == a)
    mb = mean_ci(_value(r, metric) for r in records if r["controller"] == b)
    t = paired_records(records, a, b, metric)
    ra = [r for r in records if r["controller"] == a]
    handed = (f"; {label(a)} handed over to ES in {sum(r['t_c'] is not None for r in ra)}"
              f"/{len(ra)} episodes" if a.startswith("es-drl") else "")
    return _Pending(
        f"{exp}: {label(a)}'s {_METRIC_NAME.get(metric, metric)} is {_ci(metric, ma)} vs "
        f"{label(b)}'s {_ci(metric, mb)} m (paired difference {_pm(t.mean, t.half)} m over "
        f"{t.n} seeds, {_p(t.p)}{handed})", what, t)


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
        f"{exp} (mechanism): after its handoff, one-way ES-DRL takes d2 from "
        f"{_ci('d2_at_t_c', at_tc)} m at t_c to {_ci('final_d2', final)} m at the end "
        f"({len(rs)} episodes with a handoff); its last contact with the block comes a median "
        f"{med:.0f} steps after t_c.{why}"
    )


def _success(rs: Sequence[dict[str, Any]]) -> tuple[int, int]:
    return sum(bool(r["success"]) for r in rs), len(rs)


def _claims(records: Sequence[dict[str, Any]]) -> list[str]:
    by_exp: dict[str, list[dict[str, Any]]] = {}
    for r in records:
        by_exp.setdefault(r["experiment"], []).append(r)
    out: list[str | _Pending] = []

    def add(s: str | _Pending | None) -> None:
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
                f"E0 {r0}: {label(c)}'s final d2 differs from RL's by {_pm(d, h)} m (paired, "
                f"{n} seeds); success {ka}/{na} vs RL {kb}/{nb}. Rule: close if |difference| <= "
                f"{CLOSE_D2} m and success within {CLOSE_SUCCESS:.0%} points. The claim that "
                f"{label(c)} stays close to RL in distribution "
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
    return _resolve(out)


def _sweep_blocks(sweep_file: Path | None) -> list[Block]:
    if sweep_file is None or not sweep_file.is_file():
        return [Block("p", "No sweep results file found; the settings above are as committed.")]
    data = json.loads(sweep_file.read_text())
    pols = "; ".join(f"{t}: epochs {p.get('epochs')}, sha256 {str(p.get('sha256'))[:12]}"
                     for t, p in data.get("policies", {}).items())
    seeds = data.get("seeds") or []
    reading = ", ".join(f"{k}: {v}" for k, v in (data.get("default_reading") or {}).items())
    rl = "; ".join(f"{k}: {_pm(v['mean'], v['half'], lo=0.0)} m ({v['objective']})"
                   for k, v in data.get("rl_baseline", {}).items())
    blocks = [Block("p", (
        f"From `{sweep_file.name}`: {len(seeds)} sweep seeds from {seeds[0] if seeds else '-'} "
        f"(disjoint from the evaluation seeds), objective per scenario as listed, policies "
        f"{pols}; default reading chosen: {reading}. RL-only on the "
        f"sweep seeds, for reference: {rl or 'n/a'}. Best setting of each reading:"
    ))]
    rows = []
    for key, res in data.get("best", {}).items():
        for name, best in res.items():
            if name == "chosen":
                continue
            reading = best["reading"]
            prm = best["params"]
            # Optuna sweeps (esdrl-optuna-sweep/1) mark the choice and add bound / start.
            chosen = best.get("is_chosen",
                              res.get("chosen", {}).get(best["controller"]) == reading)
            rows.append([key, best["controller"], reading, best["objective"],
                         _pm(best["mean"], best["half"], lo=0.0)
                         + (f" (n={best['n']})" if "n" in best else ""),
                         ", ".join([f"{k} {_num(float(prm[k]))}" for k in ("alpha", "k", "dt")]
                                   + ([f"bound {_num(float(prm['bound']))}, {prm['start']}"]
                                      if "bound" in prm else [])),
                         "yes" if chosen else ""])
    blocks.append(Block("table", (
        ["scenario", "controller", "reading", "objective", "mean, 95% CI (m)",
         "parameters", "chosen"], rows)))
    return blocks


def _reading_blocks(
    records: Sequence[dict[str, Any]], readings: Sequence[dict[str, Any]]
) -> list[Block]:
    """ES-DRL under both readings on the evaluation seeds, RL alongside."""
    rows = []
    claims: list[str | _Pending] = []
    for exp_var in sorted({(r["experiment"], r["variant"]) for r in readings}):
        main = [r for r in records if (r["experiment"], r["variant"]) == exp_var]
        alt = [r for r in readings if (r["experiment"], r["variant"]) == exp_var]
        default = [r for r in main if r["controller"] == "es-drl"]
        rl = [r for r in main if r["controller"] == "rl"]
        for name, rs in (("RL-only", rl), ("ES-DRL, default reading", default),
                         ("ES-DRL, other reading", alt)):
            if not rs:
                continue
            s = summarize(rs)
            es = rs[0]["config"].get("es") or {}
            rows.append([f"{exp_var[0]} {exp_var[1]}", name, str(es.get("reading", "-")),
                         _ci("final_d2", s.means["final_d2"]),
                         _ci("mean_d2", s.means["mean_d2"]), _rate(s.rates["success"], s.n)])
        if default and alt:
            both = [{**r, "controller": "alt"} for r in alt] + default
            t = paired_records(both, "es-drl", "alt", "mean_d2")
            claims.append(_Pending(
                f"{exp_var[0]} {exp_var[1]}: mean d2 of the default reading "
                f"({default[0]['config']['es']['reading']}) minus the other "
                f"({alt[0]['config']['es']['reading']}) = {_pm(t.mean, t.half)} m over {t.n} "
                f"seeds ({_p(t.p)})", "the default reading tracks better", t))
    return [
        Block("h3", "Both readings on the evaluation seeds (each with its own swept setting)"),
        Block("table", (["experiment", "controller", "reading", "final d2 (m)",
                         "mean d2 (m)", f"final d2 <= {SUCCESS_DISTANCE} m, on table"], rows)),
        Block("ul", _resolve(claims)),
    ]


def _settings_table(cfg: ReproduceConfig) -> Block:
    from esdrl.experiments.settings import ES_SETTINGS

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
    out: Path, records: Sequence[dict[str, Any]], *, variants: Sequence[Variant],
    cfg: ReproduceConfig, policies: Mapping[str, PolicyRef], episodes_wall_s: float,
    new_episodes: int, readings: Sequence[dict[str, Any]] = (), new_readings: int = 0,
) -> list[Block]:
    """The report's blocks. ``new_episodes`` counts the computed (not resumed) ones among
    ``records``, ``new_readings`` those among ``readings``."""
    from esdrl.experiments import figures
    from esdrl.experiments.settings import ES_SETTINGS_VERSION

    pol = "; ".join(
        f"{t}: {p.source} (epochs {p.epochs}, sha256 {p.sha256[:12]})" for t, p in policies.items()
    )
    seeds = sorted({r["seed"] for r in records})
    comps = comparisons(records, variants, cfg.controllers)
    n_rl = sum(x.baseline == "rl" for x in comps)
    blocks = [
        Block("h1", "ES-DRL reproduction report"),
        Block("lead", ("Paper.", f"{PAPER}; this report checks its claims and goes beyond "
                                 "them (E4, re-acquisition).")),
        Block("lead", ("Question.", QUESTION)),
        Block("lead", ("Answer.", _answer(comps, records, variants, cfg.controllers))),
    ]
    if cfg.figures and n_rl:
        p = figures.plot_forest(
            [figures.ForestRow(x.cell, x.controller, x.test.mean, x.test.low, x.test.high,
                               x.significant, _METRIC_NAME[x.metric])
             for x in comps if x.baseline == "rl"],
            out / "figures" / "forest_vs_rl.png")
        blocks.append(Block("img", (p.relative_to(out).as_posix(),
                                    "Each controller minus RL-only on the cell's primary "
                                    "metric, paired over seeds, 95% intervals; filled: "
                                    "significant after Holm's correction")))
    blocks += _media_blocks(out)
    blocks += [Block("h2", "Headline: each cell and controller")]
    blocks += _headline(records, variants, cfg.controllers)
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
            f"({cfg.n_seeds} per cell); {cfg.jobs} worker(s); wall-clock of this run's "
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
            blocks.append(_table(cells[v.variant], cfg.controllers,
                                 tracking=exp in TRACKING))
            if cfg.figures:
                recs = [r for c in cells[v.variant].values() for r in c]
                p = figures.plot_d2_bands(recs, cfg.controllers, f"{exp} {v.variant}: d2(t)",
                                          figdir / f"d2_{exp}_{v.variant}.png")
                blocks.append(Block("img", (
                    p.relative_to(out).as_posix(),
                    f"{exp} {v.variant}: mean d2(t), 95% t-band; an episode that ended early "
                    "is held at its last d2 up to the horizon")))
    if cfg.figures:
        blocks += _paper_figures(out, by_exp, cfg)
    return blocks


def _default_sweep_file() -> Path | None:
    """The committed sweep evidence, shipped as package data (``esdrl/sweeps/``; the
    repository's ``sweeps/`` links there), so installed use finds it from any folder: the
    Optuna sweep's ``optuna_sweep.json``, else the old grid's ``es_sweep.json``."""
    d = Path(__file__).resolve().parents[1] / "sweeps"
    return next((f for f in (d / "optuna_sweep.json", d / "es_sweep.json") if f.is_file()),
                None)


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


def render_markdown(blocks: Sequence[Block]) -> str:
    lines: list[str] = []
    for b in blocks:
        if b.kind in ("h1", "h2", "h3"):
            lines += ["#" * int(b.kind[1]) + " " + str(b.content), ""]
        elif b.kind == "p":
            lines += [str(b.content), ""]
        elif b.kind == "lead":
            lines += [f"**{b.content[0]}** {b.content[1]}", ""]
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
        elif b.kind == "lead":
            parts.append(f"<p><b>{e(b.content[0])}</b> {e(b.content[1])}</p>")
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
    new_episodes: int, readings: Sequence[dict[str, Any]] = (), new_readings: int = 0,
) -> list[Block]:
    """Write ``report.md``, ``report.html`` and the figures; return the blocks."""
    blocks = build_blocks(out, records, variants=variants, cfg=cfg, policies=policies,
                          episodes_wall_s=episodes_wall_s, new_episodes=new_episodes,
                          readings=readings, new_readings=new_readings)
    (out / "report.md").write_text(render_markdown(blocks))
    (out / "report.html").write_text(render_html(blocks))
    return blocks

