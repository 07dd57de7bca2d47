"""Domain randomisation against ES-DRL: the atlas's four-way comparison, cell by cell.

Where the atlas has a domain-randomised rung (``"kind": "dr"`` in its ``rung.json``) for a
task, every family of that task is compared across four *arms*, all on the same seeds:

========================  ====================================================
arm                       controller and policy
========================  ====================================================
ES-DRL on nominal         ``es-drl`` with the strongest nominal rung (the top)
RL on nominal             ``rl`` with the top
RL on DR                  ``rl`` with the DR rung
ES-DRL on DR              ``es-drl`` with the DR rung
========================  ====================================================

Three paired questions per cell (family, severity), each a paired difference of the
family's metric, arm a minus arm b over seeds (:func:`esdrl.experiments.metrics.paired_records`:
mean, 95% t half-width, paired t-test p; lower d2 is better):

* ``dr-vs-es-drl``: RL on DR - ES-DRL on nominal (retraining under randomisation, or
  adapting at run time?);
* ``es-drl-on-dr``: ES-DRL on DR - RL on DR (does ES still add to a DR policy?);
* ``dr-vs-rl``: RL on DR - RL on nominal (does randomisation make RL robust?).

The p-values of every cell of every question are adjusted together by Holm's method
(:func:`esdrl.stats.holm`, as :mod:`esdrl.experiments.atlas.compare` does for the main
heatmap, but as a family of tests of its own). Arm a *wins* a cell when its adjusted
p < 0.05 and the difference is negative, arm b when positive.

Not the main heatmap (every ES-DRL variant against RL, :mod:`esdrl.experiments.atlas.compare`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from esdrl.experiments.atlas.compare import ALPHA
from esdrl.experiments.atlas.families import Family
from esdrl.experiments.atlas.ladder import Rung, top_nominal
from esdrl.experiments.labels import format_pm
from esdrl.experiments.metrics import paired_records
from esdrl.stats import holm, mean_ci, wilson_interval

__all__ = ["QUESTIONS", "DrComparison", "dr_comparisons", "dr_lines", "dr_sentence"]

#: question -> (arm a, arm b); an arm is (controller, "nominal" | "dr").
QUESTIONS: dict[str, tuple[tuple[str, str], tuple[str, str]]] = {
    "dr-vs-es-drl": (("rl", "dr"), ("es-drl", "nominal")),
    "es-drl-on-dr": (("es-drl", "dr"), ("rl", "dr")),
    "dr-vs-rl": (("rl", "dr"), ("rl", "nominal")),
}
_ARMS = (("es-drl", "nominal"), ("rl", "nominal"), ("rl", "dr"), ("es-drl", "dr"))


@dataclass(frozen=True)
class DrComparison:
    """One cell's paired difference ``metric(a) - metric(b)`` (m) for one question."""

    question: str
    task: str
    family: str
    severity: str
    nominal: str
    """The nominal (top) rung's name."""
    dr: str
    """The DR rung's name."""
    metric: str
    mean: float
    half: float
    n: int
    p: float
    p_holm: float
    successes: tuple[int, int]
    """Successes of arm a and arm b over the paired seeds."""

    @property
    def outcome(self) -> str:
        """``"a"``, ``"b"`` (the significantly better arm) or ``"none"``."""
        if not (math.isfinite(self.p_holm) and self.p_holm < ALPHA):
            return "none"
        return "a" if self.mean < 0 else "b"

    def to_dict(self) -> dict[str, Any]:
        def f(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {"question": self.question, "task": self.task, "family": self.family,
                "severity": self.severity, "nominal": self.nominal, "dr": self.dr,
                "metric": self.metric, "mean_difference": f(self.mean),
                "half_width": f(self.half), "n": self.n, "p": f(self.p),
                "p_holm": f(self.p_holm), "outcome": self.outcome,
                "successes": list(self.successes)}


def _arm(records: Sequence[Mapping[str, Any]], fam: str, sev: str, controller: str,
         policy: str) -> list[Mapping[str, Any]]:
    return [r for r in records if r["family"] == fam and r["severity"] == sev
            and r["controller"] == controller and r["policy"] == policy]


def _pairs(rungs: Mapping[str, Sequence[Rung]]) -> list[tuple[str, Rung, Rung]]:
    """(task, top nominal rung, DR rung) for every DR rung of a task with a nominal one."""
    out = []
    for task, rs in rungs.items():
        top = top_nominal(rs)
        if top is not None:
            out += [(task, top, r) for r in rs if r.kind == "dr"]
    return out


def dr_comparisons(
    records: Sequence[Mapping[str, Any]], families: Sequence[Family],
    rungs: Mapping[str, Sequence[Rung]], *, variant: str = "es-drl",
) -> list[DrComparison]:
    """Every question in every cell with records for both arms, Holm-adjusted together.

    ``variant`` is the ES-DRL controller of the ES-DRL arms."""
    raw: list[tuple[str, str, Family, str, Rung, Rung, Any, tuple[int, int]]] = []
    for task, top, dr in _pairs(rungs):
        name = {"nominal": top.name, "dr": dr.name}
        for fam in (f for f in families if f.task == task):
            for sev in fam.severities:
                for q, (a, b) in QUESTIONS.items():
                    ra = _arm(records, fam.name, sev.label, variant if a[0] == "es-drl"
                              else a[0], name[a[1]])
                    rb = _arm(records, fam.name, sev.label, variant if b[0] == "es-drl"
                              else b[0], name[b[1]])
                    if not ra or not rb:
                        continue
                    # relabel the two arms so the paired test pairs them by seed
                    pair = ([{**r, "controller": "a"} for r in ra]
                            + [{**r, "controller": "b"} for r in rb])
                    t = paired_records(pair, "a", "b", fam.metric)
                    seeds = {r["seed"] for r in ra} & {r["seed"] for r in rb}
                    wins = (sum(1 for r in ra if r["seed"] in seeds and r["success"]),
                            sum(1 for r in rb if r["seed"] in seeds and r["success"]))
                    raw.append((q, task, fam, sev.label, top, dr, t, wins))
    adjusted = holm([x[6].p for x in raw])
    return [
        DrComparison(question=q, task=task, family=fam.name, severity=sev, nominal=top.name,
                     dr=dr.name, metric=fam.metric, mean=t.mean, half=t.half, n=t.n, p=t.p,
                     p_holm=ph, successes=wins)
        for (q, task, fam, sev, top, dr, t, wins), ph in zip(raw, adjusted, strict=True)
    ]


def _where(cells: Sequence[DrComparison], families: Sequence[Family]) -> str:
    """``family at sev, sev (metric a to b m); ...`` in family and severity order."""
    parts = []
    for fam in families:
        fc = [c for c in cells if c.family == fam.name]
        if not fc:
            continue
        order = [s.label for s in fam.severities]
        sevs = sorted({c.severity for c in fc}, key=order.index)
        lo, hi = min(c.mean for c in fc), max(c.mean for c in fc)
        rng = f"{lo:+.3f} m" if math.isclose(lo, hi) else f"{lo:+.3f} to {hi:+.3f} m"
        parts.append(f"{fam.name} at {', '.join(sevs)} ({fc[0].metric} difference {rng})")
    return "; ".join(parts)


def _arm_name(arm: tuple[str, str], top: str, dr: str, variant: str) -> str:
    from esdrl.experiments.labels import label

    c = variant if arm[0] == "es-drl" else arm[0]
    return f"{label(c)} on {top if arm[1] == 'nominal' else dr}"


def dr_sentence(
    question: str, comparisons: Sequence[DrComparison], families: Sequence[Family], *,
    variant: str = "es-drl",
) -> list[str]:
    """One generated sentence per (task, DR rung) for ``question``, from the comparisons."""
    a, b = QUESTIONS[question]
    out = []
    mine = [c for c in comparisons if c.question == question]
    for task, dr in dict.fromkeys((c.task, c.dr) for c in mine):
        cs = [c for c in mine if c.task == task and c.dr == dr]
        top = cs[0].nominal
        na, nb = _arm_name(a, top, dr, variant), _arm_name(b, top, dr, variant)
        wa = [c for c in cs if c.outcome == "a"]
        wb = [c for c in cs if c.outcome == "b"]
        n = len(cs)

        def k(m: int) -> str:
            return f"{m} cell" + ("" if m == 1 else "s")

        s = (f"**{na}** vs **{nb}** ({task}): {na} is significantly better in {len(wa)} of "
             f"{k(n)}" + (f": {_where(wa, families)}." if wa else "."))
        s += (f" {nb} is significantly better in {k(len(wb))}"
              + (f": {_where(wb, families)}." if wb else "."))
        s += f" In the other {k(n - len(wa) - len(wb))} the difference is not significant."
        out.append(s)
    return out


def _cell(rs: Sequence[Mapping[str, Any]], metric: str) -> str:
    if not rs:
        return "n/a"
    k = sum(1 for r in rs if r["success"])
    lo, hi = wilson_interval(k, len(rs))
    m, h, n = mean_ci(math.nan if r.get(metric) is None else float(r[metric]) for r in rs)
    mean = "n/a" if n == 0 else format_pm(m, h, lo=0.0)  # a distance: cut at 0
    return f"{k}/{len(rs)} [{lo:.2f}, {hi:.2f}]; {mean}"


def dr_lines(
    records: Sequence[Mapping[str, Any]], comparisons: Sequence[DrComparison],
    families: Sequence[Family], rungs: Mapping[str, Sequence[Rung]], *,
    variant: str = "es-drl",
) -> list[str]:
    """The first screen's DR bullets, then one table per (task, DR rung) of the four arms."""
    pairs = _pairs(rungs)
    if not pairs:
        return []
    n_tests = sum(1 for c in comparisons if math.isfinite(c.p))
    lines = [f"- {s}" for q in QUESTIONS for s in dr_sentence(q, comparisons, families,
                                                               variant=variant)]
    lines += [
        f"- DR comparisons: paired over seeds, Holm-adjusted together over their {n_tests} "
        f"tests (a family of its own, apart from the heatmap's); DR rungs are trained "
        "under randomised dynamics and measured in distribution on the nominal task.", "",
    ]
    for task, top, dr in pairs:
        ranges = ", ".join(f"{k} {v[0]:g}-{v[1]:g}" for k, v in (dr.randomize or {}).items())
        head = [_arm_name(a, top.name, dr.name, variant) for a in _ARMS]
        lines += [
            f"#### {task}: {dr.name} (DR: {ranges}) against {top.name}", "",
            "Success (Wilson 95%); mean metric (m, 95% t).", "",
            "| family | severity | " + " | ".join(head) + " |",
            "|---|---|" + "---|" * len(head),
        ]
        for fam in (f for f in families if f.task == task):
            for sev in fam.severities:
                row = [fam.name, sev.label]
                for c, kind in _ARMS:
                    ctrl = variant if c == "es-drl" else c
                    pol = top.name if kind == "nominal" else dr.name
                    row.append(_cell(_arm(records, fam.name, sev.label, ctrl, pol),
                                     fam.metric))
                lines.append("| " + " | ".join(row) + " |")
        lines.append("")
    return lines
