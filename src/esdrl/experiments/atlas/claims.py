"""What the atlas states, computed from its records before anything renders.

:func:`atlas_findings` turns the atlas records into :class:`AtlasFindings`: the heatmap's
comparisons, the domain-randomisation questions, each cell's summary over seeds and where
RL-only with the strongest rung first breaks. :mod:`esdrl.experiments.atlas.writeup` and
:mod:`esdrl.experiments.atlas.figures` only lay these out; ``run`` writes the comparisons
to ``comparisons.json`` and ``dr_comparisons.json``.

**The heatmap** (:func:`compare_cells`). A cell is (family, severity, policy rung). In each,
every controller but RL-only (:data:`esdrl.control.BASELINE`) is compared with RL-only on
the same seeds by the paired difference of the family's metric
(:mod:`esdrl.experiments.compare`); a controller that runs no policy (ES-only) runs once per
(family, severity) and is paired with RL-only of each rung. The p-values of every cell of
every controller are adjusted together by Holm's method. The heatmap figures show the
*ES-DRL variants* (controllers using both the policy and ES,
:attr:`esdrl.control.ControllerSpec.es_with_policy`).

**The scoreboard** (:func:`scoreboard`): per controller, its significant wins and losses
against RL-only, apart for the tuning and the held-out families
(:data:`esdrl.experiments.families.SPLIT`), whether it meets "never significantly worse than
RL-only in any cell", and, in the cells where RL-only fails (success in fewer than half of
the seeds), how many it wins and how often it succeeds there.

**Domain randomisation against ES-DRL** (:func:`dr_comparisons`). Where the atlas has a
domain-randomised rung (``"kind": "dr"`` in its ``rung.json``) for a task, every family of
that task is compared across four *arms*, all on the same seeds:

========================  ====================================================
arm                       controller and policy
========================  ====================================================
ES-DRL on nominal         the paper's ES-DRL with the strongest nominal rung (the top)
RL on nominal             RL-only with the top
RL on DR                  RL-only with the DR rung
ES-DRL on DR              the paper's ES-DRL with the DR rung
========================  ====================================================

Three paired questions per cell (family, severity), each arm a minus arm b (:data:`QUESTIONS`):

* ``dr-vs-es-drl``: RL on DR - ES-DRL on nominal (retraining under randomisation, or
  adapting at run time?);
* ``es-drl-on-dr``: ES-DRL on DR - RL on DR (does ES still add to a DR policy?);
* ``dr-vs-rl``: RL on DR - RL on nominal (does randomisation make RL robust?).

Their p-values are adjusted together by Holm's method, as a family of tests of their own,
apart from the heatmap's. Outcomes are :data:`esdrl.experiments.compare.OUTCOMES`: ``win``
when arm a is significantly better, ``loss`` when arm b is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from esdrl.control import BASELINE, METHOD, controller_spec
from esdrl.experiments.atlas.rungs import top_nominal
from esdrl.experiments.compare import Comparison, holm_adjust, paired
from esdrl.experiments.families import SPLITS, Family
from esdrl.experiments.metrics import Summary, summarize
from esdrl.rl.ladder import Rung

__all__ = [
    "ARMS",
    "QUESTIONS",
    "AtlasFindings",
    "Breaks",
    "ScoreRow",
    "arm_controller",
    "atlas_findings",
    "compare_cells",
    "dr_comparisons",
    "dr_pairs",
    "es_drl_variants",
    "policy_of",
    "rl_breaks",
    "rl_fails",
    "scoreboard",
]

#: An arm: (role, rung kind); the role is ``"method"`` (the ES-DRL variant of the DR
#: screen, by default the paper's :data:`esdrl.control.METHOD`) or ``"baseline"``
#: (:data:`esdrl.control.BASELINE`), the rung kind ``"nominal"`` (the top) or ``"dr"``.
Arm = tuple[str, str]
#: question -> (arm a, arm b).
QUESTIONS: dict[str, tuple[Arm, Arm]] = {
    "dr-vs-es-drl": (("baseline", "dr"), ("method", "nominal")),
    "es-drl-on-dr": (("method", "dr"), ("baseline", "dr")),
    "dr-vs-rl": (("baseline", "dr"), ("baseline", "nominal")),
}
#: The four arms, in the order the DR tables list them.
ARMS: tuple[Arm, ...] = (("method", "nominal"), ("baseline", "nominal"), ("baseline", "dr"),
                         ("method", "dr"))


def es_drl_variants(controllers: Sequence[str]) -> list[str]:
    """The controllers that use both the policy and ES (compared with RL in the atlas)."""
    return [c for c in controllers if controller_spec(c).es_with_policy]


def arm_controller(arm: Arm, variant: str = METHOD) -> str:
    """The controller of ``arm``: ``variant`` for the method's arms, else the baseline."""
    return variant if arm[0] == "method" else BASELINE


def policy_of(controller: str, rung: str) -> str:
    """The ``policy`` field of ``controller``'s records in ``rung``'s column: the rung, or
    ``"none"`` for a controller that runs no policy (it runs once per cell)."""
    return rung if controller_spec(controller).needs_policy else "none"


def _arm(records: Sequence[Mapping[str, Any]], fam: str, sev: str, controller: str,
         policy: str) -> list[Mapping[str, Any]]:
    return [r for r in records if r["family"] == fam and r["severity"] == sev
            and r["controller"] == controller and r["policy"] == policy]


def compare_cells(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
    metric_of: Mapping[str, str],
) -> list[Comparison]:
    """Every (controller, family, severity, policy) cell against the baseline, Holm-adjusted
    together. ``where`` is ``{"family", "severity", "policy"}``; a controller that runs no
    policy is paired with the baseline of every rung of its (family, severity).

    ``rows`` are atlas records (keys family, severity, policy, controller, seed, success
    and the metric); ``metric_of`` maps family -> metric.
    """
    cells: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    nopol: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        if r["policy"] == "none":
            nopol.setdefault((r["family"], r["severity"], r["controller"]), []).append(r)
        else:
            cells.setdefault((r["family"], r["severity"], r["policy"]), []).append(r)
    no_policy = {c for (_, _, c) in nopol}  # its records say it ran without a policy
    raw: list[Comparison] = []
    for c in controllers:
        uses_policy = c not in no_policy
        for (fam, sev, pol), rs in cells.items():
            mine = ([r for r in rs if r["controller"] == c] if uses_policy
                    else nopol.get((fam, sev, c), []))
            base = [r for r in rs if r["controller"] == BASELINE]
            if not mine or not base:
                continue
            raw.append(paired({"family": fam, "severity": sev, "policy": pol}, c, BASELINE,
                              metric_of[fam], mine, base))
    return holm_adjust(raw)


@dataclass(frozen=True)
class ScoreRow:
    """One controller's line of the scoreboard (:func:`scoreboard`)."""

    controller: str
    cells: Mapping[str, int]
    """split -> cells compared with RL-only."""
    wins: Mapping[str, int]
    losses: Mapping[str, int]
    fail_cells: int
    """Cells where RL-only fails (success in fewer than half of the seeds) and this
    controller was compared."""
    fail_wins: int
    """Of those, the ones it wins."""
    fail_success: float
    """Its success rate over the episodes of those cells (NaN without any)."""
    rl_fail_success: float
    """RL-only's success rate over the same episodes."""

    @property
    def never_worse(self) -> bool:
        """No significant loss against RL-only in any cell."""
        return sum(self.losses.values()) == 0


def rl_fails(findings_cells: Mapping[tuple[str, str, str, str], Summary]
             ) -> list[tuple[str, str, str]]:
    """The (family, severity, rung) cells where RL-only succeeds in fewer than half of the
    seeds."""
    out = []
    for (fam, sev, ctrl, pol), s in findings_cells.items():
        if ctrl == BASELINE and s.n and s.rates["success"][3] < s.n / 2:
            out.append((fam, sev, pol))
    return out


def scoreboard(comparisons: Sequence[Comparison], families: Sequence[Family],
               cells: Mapping[tuple[str, str, str, str], Summary],
               controllers: Sequence[str]) -> list[ScoreRow]:
    """Per compared controller: wins and losses against RL-only by split, and what it
    recovers where RL-only fails."""
    split = {f.name: f.split for f in families}
    fails = set(rl_fails(cells))
    out = []
    for c in controllers:
        mine = [x for x in comparisons if x.a == c]
        if not mine:
            continue
        n: dict[str, int] = dict.fromkeys(SPLITS, 0)
        w: dict[str, int] = dict.fromkeys(SPLITS, 0)
        lo: dict[str, int] = dict.fromkeys(SPLITS, 0)
        fw = fc = 0
        k_c = k_rl = n_ep = 0
        for x in mine:
            where = (x.where["family"], x.where["severity"], x.where["policy"])
            sp = split[where[0]]
            n[sp] += 1
            w[sp] += x.outcome == "win"
            lo[sp] += x.outcome == "loss"
            if where in fails:
                fc += 1
                fw += x.outcome == "win"
                mine_s = cells.get((where[0], where[1], c, policy_of(c, where[2])))
                rl_s = cells.get((where[0], where[1], BASELINE, where[2]))
                if mine_s is not None and rl_s is not None:
                    k_c += mine_s.rates["success"][3]
                    k_rl += rl_s.rates["success"][3]
                    n_ep += rl_s.n
        out.append(ScoreRow(c, n, w, lo, fc, fw, k_c / n_ep if n_ep else float("nan"),
                            k_rl / n_ep if n_ep else float("nan")))
    return out


def dr_pairs(rungs: Mapping[str, Sequence[Rung]]) -> list[tuple[str, Rung, Rung]]:
    """(task, top nominal rung, DR rung) for every DR rung of a task with a nominal one."""
    out = []
    for task, rs in rungs.items():
        top = top_nominal(rs)
        if top is not None:
            out += [(task, top, r) for r in rs if r.kind == "dr"]
    return out


def dr_comparisons(
    records: Sequence[Mapping[str, Any]], families: Sequence[Family],
    rungs: Mapping[str, Sequence[Rung]], *, variant: str = METHOD,
) -> list[Comparison]:
    """Every question in every cell with records for both arms, Holm-adjusted together.

    ``variant`` is the ES-DRL controller of the method's arms. ``where`` is ``{"question",
    "task", "family", "severity", "nominal", "dr"}``; ``a`` and ``b`` name the arms."""
    raw: list[Comparison] = []
    for task, top, dr in dr_pairs(rungs):
        name = {"nominal": top.name, "dr": dr.name}
        for fam in (f for f in families if f.task == task):
            for sev in fam.severities:
                for q, (a, b) in QUESTIONS.items():
                    ca, cb = arm_controller(a, variant), arm_controller(b, variant)
                    ra = _arm(records, fam.name, sev.label, ca, name[a[1]])
                    rb = _arm(records, fam.name, sev.label, cb, name[b[1]])
                    if not ra or not rb:
                        continue
                    raw.append(paired(
                        {"question": q, "task": task, "family": fam.name,
                         "severity": sev.label, "nominal": top.name, "dr": dr.name},
                        f"{ca} on {name[a[1]]}", f"{cb} on {name[b[1]]}", fam.metric, ra, rb))
    return holm_adjust(raw)


@dataclass(frozen=True)
class Breaks:
    """Where RL-only with ``rung`` first succeeds in fewer than half of the seeds, per
    family of the rung's task: ``broken`` (family, severity, successes, episodes) and the
    families where it ``held`` at every severity."""

    rung: Rung
    broken: list[tuple[str, str, int, int]]
    held: list[str]


def rl_breaks(records: Sequence[Mapping[str, Any]], families: Sequence[Family],
              rung: Rung) -> Breaks:
    """Where the baseline with ``rung`` breaks (the reference the variants are measured
    against)."""
    broken, held = [], []
    for fam in (f for f in families if f.task == rung.task):
        first = None
        for sev in fam.severities:
            rs = _arm(records, fam.name, sev.label, BASELINE, rung.name)
            k = sum(1 for r in rs if r["success"])
            if rs and k < len(rs) / 2:
                first = (fam.name, sev.label, k, len(rs))
                break
        if first is None:
            held.append(fam.name)
        else:
            broken.append(first)
    return Breaks(rung=rung, broken=broken, held=held)


@dataclass(frozen=True)
class AtlasFindings:
    """Everything the atlas states, computed; ``atlas.md`` and the figures lay it out."""

    variants: list[str]
    """The ES-DRL variants (the heatmap figures' rows)."""
    comparisons: list[Comparison]
    """Every controller but RL-only against RL-only in every cell, Holm over all."""
    scoreboard: list[ScoreRow]
    """Per compared controller: wins and losses by split, what it recovers where RL fails."""
    dr: list[Comparison]
    """The DR questions, Holm over them (empty without a DR rung)."""
    cells: Mapping[tuple[str, str, str, str], Summary]
    """(family, severity, controller, policy) -> summary over seeds."""
    breaks: list[Breaks]
    """Per task: where RL-only with its strongest nominal rung breaks."""
    n_unstable: int
    n_off_table: int


def atlas_findings(records: Sequence[Mapping[str, Any]], families: Sequence[Family],
         rungs: Mapping[str, Sequence[Rung]], controllers: Sequence[str]) -> AtlasFindings:
    """The atlas's findings from its records."""
    variants = es_drl_variants(controllers)
    compared = [c for c in controllers if c != BASELINE]
    by: dict[tuple[str, str, str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        by.setdefault((r["family"], r["severity"], r["controller"], r["policy"]), []).append(r)
    cells = {k: summarize(rs) for k, rs in by.items()}
    comparisons = compare_cells(records, compared, {f.name: f.metric for f in families})
    return AtlasFindings(
        variants=variants,
        comparisons=comparisons,
        scoreboard=scoreboard(comparisons, families, cells, compared),
        dr=dr_comparisons(records, families, rungs),
        cells=cells,
        breaks=[rl_breaks(records, families, top_nominal(rs) or rs[-1])
                for rs in rungs.values() if rs],
        n_unstable=sum(1 for r in records if r.get("unstable")),
        n_off_table=sum(1 for r in records if r.get("off_table")),
    )
