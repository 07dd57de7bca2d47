"""What the atlas states, computed from its records before anything renders.

:func:`atlas_findings` turns the atlas records into :class:`AtlasFindings`: the heatmap's
comparisons, the domain-randomisation questions, each cell's summary over seeds and where
RL-only with the strongest rung first breaks. :mod:`esdrl.experiments.atlas.writeup` and
:mod:`esdrl.experiments.atlas.figures` only lay these out; ``run`` writes the comparisons
to ``comparisons.json`` and ``dr_comparisons.json``.

**The heatmap** (:func:`compare_cells`). A cell is (family, severity, policy rung). In each,
every controller but RL-only (:data:`esdrl.control.BASELINE`) is compared with RL-only on
the same seeds on both co-primary endpoints (:mod:`esdrl.experiments.compare`): the paired
difference of the family's metric (t-test) and the paired successes (McNemar's exact test);
a controller that runs no policy (ES-only) runs once per (family, severity) and is paired
with RL-only of each rung. The p-values of both endpoints of every cell of every controller
are adjusted together by Holm's method; a controller is worse in a cell when either
endpoint says so. The heatmap figures show the *ES-DRL variants* (controllers using both
the policy and ES, :attr:`esdrl.control.ControllerSpec.es_with_policy`).

**The scoreboard** (:func:`scoreboard`): per controller, its significant wins and losses
against RL-only, apart for the tuning and the held-out families
(:data:`esdrl.experiments.families.SPLIT`), and by endpoint; whether it meets "never
significantly worse than RL-only in any cell" twice: with the heatmap's Holm over every
controller, and with Holm over *that controller's own* cells and both endpoints
(:func:`own_family`: m = 2 x its cells; the rule a single new controller is held to);
the number of cells of its envelope (below); and, in the cells where RL-only fails (success
in fewer than half of the seeds), how many it wins and how often it succeeds there.

**The envelope** (:func:`compare_pairs`, :func:`envelope`). In every cell, every pair of
controllers (RL-only included) is compared on both endpoints, Holm over every test of
every pair of every cell (2 x cells x pairs). A controller's envelope is the list of cells
where it is significantly worse than *another* controller (not only RL-only), each with the
controllers that beat it there: how far it is from the best of the cell.

**The adaptation laws** (:func:`law_duels`, :func:`nominal_identity`). Where the atlas runs
composed controllers (:func:`esdrl.control.compose`: ``<inner>+<law>``), the envelope's
pairs also say, cell by cell, which of two laws on the same inner controller is
significantly better (identification against ES, ``rl+id`` against ``rl+es-frame``) and
where a law helps or hurts the controller it wraps (``es-rescue+id`` against
``es-rescue``), with the envelope's Holm over every pair. And on each family's nominal
severity (``severities[0]``: no shift of the actuation) the share of a composed controller's
episodes that are its inner controller's bit for bit (the same final, mean and minimum d2 and
the same number of steps, on the same seed and rung), counted once per distinct episode.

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

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from esdrl.control import BASELINE, METHOD, controller_spec
from esdrl.experiments.atlas.rungs import top_nominal
from esdrl.experiments.compare import (
    ENDPOINTS,
    Comparison,
    Endpoint,
    PairSpec,
    holm_adjust,
    paired_all,
)
from esdrl.experiments.families import SPLITS, Family
from esdrl.experiments.metrics import Summary, summarize
from esdrl.rl.ladder import Rung

__all__ = [
    "ARMS",
    "QUESTIONS",
    "AtlasFindings",
    "Breaks",
    "EnvelopeCell",
    "ScoreRow",
    "arm_controller",
    "atlas_findings",
    "compare_cells",
    "compare_pairs",
    "dr_comparisons",
    "dr_pairs",
    "envelope",
    "es_drl_variants",
    "own_family",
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


Cell = tuple[str, str, str]
"""(family, severity, policy rung)."""


def _cell_arms(rows: Sequence[Mapping[str, Any]]
               ) -> tuple[dict[Cell, list[Mapping[str, Any]]],
                          dict[tuple[str, str, str], list[Mapping[str, Any]]], set[str]]:
    """The records by cell (policy rung), the records without a policy by (family,
    severity, controller), and the controllers whose records say they ran without one."""
    cells: dict[Cell, list[Mapping[str, Any]]] = {}
    nopol: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        if r["policy"] == "none":
            nopol.setdefault((r["family"], r["severity"], r["controller"]), []).append(r)
        else:
            cells.setdefault((r["family"], r["severity"], r["policy"]), []).append(r)
    return cells, nopol, {c for (_, _, c) in nopol}


def _arm_in_cell(c: str, cell: Cell, rs: Sequence[Mapping[str, Any]],
                 nopol: Mapping[tuple[str, str, str], list[Mapping[str, Any]]],
                 no_policy: set[str]) -> list[Mapping[str, Any]]:
    """Controller ``c``'s records in ``cell`` (those of its family and severity when it
    runs no policy)."""
    if c in no_policy:
        return nopol.get((cell[0], cell[1], c), [])
    return [r for r in rs if r["controller"] == c]


def compare_cells(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
    metric_of: Mapping[str, str],
) -> list[Comparison]:
    """Every (controller, family, severity, policy) cell against the baseline on both
    endpoints, Holm-adjusted together. ``where`` is ``{"family", "severity", "policy"}``; a
    controller that runs no policy is paired with the baseline of every rung of its
    (family, severity).

    ``rows`` are atlas records (keys family, severity, policy, controller, seed, success
    and the metric); ``metric_of`` maps family -> metric.
    """
    cells, nopol, no_policy = _cell_arms(rows)
    specs: list[PairSpec] = []
    for c in controllers:
        for (fam, sev, pol), rs in cells.items():
            mine = _arm_in_cell(c, (fam, sev, pol), rs, nopol, no_policy)
            base = [r for r in rs if r["controller"] == BASELINE]
            if not mine or not base:
                continue
            specs.append(({"family": fam, "severity": sev, "policy": pol}, c, BASELINE,
                          metric_of[fam], mine, base))
    return holm_adjust(paired_all(specs))


def compare_pairs(
    rows: Sequence[Mapping[str, Any]], controllers: Sequence[str],
    metric_of: Mapping[str, str],
) -> list[Comparison]:
    """Every pair of ``controllers`` (``a`` before ``b`` in their order) in every cell, on
    both endpoints, Holm over all of them (the envelope's family). ``where`` as in
    :func:`compare_cells`."""
    cells, nopol, no_policy = _cell_arms(rows)
    specs: list[PairSpec] = []
    for (fam, sev, pol), rs in cells.items():
        arms = {c: _arm_in_cell(c, (fam, sev, pol), rs, nopol, no_policy)
                for c in controllers}
        for a, b in itertools.combinations(controllers, 2):
            if arms[a] and arms[b]:
                specs.append(({"family": fam, "severity": sev, "policy": pol}, a, b,
                              metric_of[fam], arms[a], arms[b]))
    return holm_adjust(paired_all(specs))


@dataclass(frozen=True)
class EnvelopeCell:
    """A cell where ``controller`` is significantly worse than each of ``worse_than``:
    (other controller, the endpoints that say so, the smallest Holm-adjusted p of those)."""

    controller: str
    family: str
    severity: str
    policy: str
    worse_than: tuple[tuple[str, tuple[Endpoint, ...], float], ...]

    def to_dict(self) -> dict[str, Any]:
        return {"family": self.family, "severity": self.severity, "policy": self.policy,
                "worse_than": [{"controller": c, "endpoints": list(e), "p_holm": p}
                               for c, e, p in self.worse_than]}


def _loser_endpoints(x: Comparison, loser: str) -> tuple[tuple[Endpoint, ...], float]:
    """The endpoints on which ``loser`` (x.a or x.b) is significantly worse, and the
    smallest adjusted p among them."""
    bad = "loss" if loser == x.a else "win"
    ends = tuple(e for e in ENDPOINTS if x.endpoint_outcome(e) == bad)
    ps = [x.p_holm if e == "metric" else x.p_holm_success for e in ends]
    return ends, min(ps, default=float("nan"))


def envelope(pairs: Sequence[Comparison], controllers: Sequence[str]
             ) -> dict[str, list[EnvelopeCell]]:
    """Per controller, the cells where it is significantly worse than another controller
    (``pairs`` from :func:`compare_pairs`, adjusted together), in the cells' order."""
    worse: dict[str, dict[Cell, list[tuple[str, tuple[Endpoint, ...], float]]]] = {
        c: {} for c in controllers}
    for x in pairs:
        cell = (x.where["family"], x.where["severity"], x.where["policy"])
        for loser, winner in ((x.a, x.b), (x.b, x.a)):
            ends, p = _loser_endpoints(x, loser)
            if ends and loser in worse:
                worse[loser].setdefault(cell, []).append((winner, ends, p))
    return {c: [EnvelopeCell(c, *cell, tuple(w)) for cell, w in cs.items()]
            for c, cs in worse.items()}


#: A cell: (family, severity, policy rung).
_CellKey = tuple[str, str, str]


@dataclass(frozen=True)
class LawDuel:
    """``a`` against ``b`` in every cell both ran, from the envelope's pairs (Holm over
    every pair): the cells where ``a`` is significantly better (``a_better``) and worse
    (``b_better``; either endpoint), of ``n_cells``."""

    a: str
    b: str
    a_better: tuple[_CellKey, ...]
    b_better: tuple[_CellKey, ...]
    n_cells: int

    def to_dict(self) -> dict[str, Any]:
        return {"a": self.a, "b": self.b, "n_cells": self.n_cells,
                "a_better": [list(c) for c in self.a_better],
                "b_better": [list(c) for c in self.b_better]}


def law_duels(pairs: Sequence[Comparison], controllers: Sequence[str]) -> list[LawDuel]:
    """For every inner controller with composed ones in ``controllers``: each pair of its
    laws against each other (in ``controllers``' order), then each composed controller
    against its inner one."""
    asked: list[tuple[str, str]] = []
    composed = [c for c in controllers if controller_spec(c).inner is not None]
    for inner in dict.fromkeys(controller_spec(c).inner for c in composed):
        mine = [c for c in composed if controller_spec(c).inner == inner]
        asked += list(itertools.combinations(mine, 2))
        asked += [(c, str(inner)) for c in mine if inner in controllers]
    out = []
    for a, b in asked:
        better: dict[str, list[_CellKey]] = {a: [], b: []}
        n = 0
        for x in pairs:
            if {x.a, x.b} != {a, b}:
                continue
            n += 1
            cell = (x.where["family"], x.where["severity"], x.where["policy"])
            if x.outcome != "none":  # a loss of x.a is a win of x.b, either endpoint
                better[x.b if x.outcome == "loss" else x.a].append(cell)
        out.append(LawDuel(a, b, tuple(better[a]), tuple(better[b]), n))
    return out


@dataclass(frozen=True)
class NominalIdentity:
    """Of ``controller``'s distinct episodes on the families' nominal severities, how many
    (``same``) are ``reference``'s bit for bit (its inner controller's, or RL-only's), of
    ``n``."""

    controller: str
    reference: str
    same: int
    n: int

    @property
    def share(self) -> float:
        return self.same / self.n if self.n else math.nan


_IDENTITY_FIELDS = ("final_d2", "mean_d2", "min_d2", "steps")


def nominal_identity(records: Sequence[Mapping[str, Any]], families: Sequence[Family],
                     controllers: Sequence[str]) -> list[NominalIdentity]:
    """Per composed controller in ``controllers``: its episodes at each family's nominal
    severity against its inner controller's on the same seed and rung (module docstring),
    then against RL-only's where the inner one is not RL-only, each distinct episode (its
    ``config_hash``, rung and seed) counted once."""
    nominal = {f.name: f.severities[0].label for f in families}
    by: dict[tuple[str, str, str, str, int], Mapping[str, Any]] = {}
    for r in records:
        if nominal.get(r["family"]) == r["severity"]:
            by[(r["family"], r["severity"], r["policy"], r["controller"], r["seed"])] = r
    out = []
    for c in controllers:
        inner = controller_spec(c).inner
        if inner is None:
            continue
        for ref in dict.fromkeys((inner, BASELINE)):
            if ref not in controllers:
                continue
            seen: dict[Any, bool] = {}
            for (fam, sev, pol, ctrl, seed), r in by.items():
                base = by.get((fam, sev, pol, ref, seed))
                if ctrl != c or base is None:
                    continue
                # one episode shared by the families whose nominal env is the task's
                key = (r.get("config_hash") or fam, pol, seed)
                seen[key] = all(r.get(k) == base.get(k) for k in _IDENTITY_FIELDS)
            out.append(NominalIdentity(c, ref, sum(seen.values()), len(seen)))
    return out


def own_family(comparisons: Sequence[Comparison], controller: str) -> list[Comparison]:
    """``controller``'s comparisons with RL-only, Holm-adjusted over its own cells and both
    endpoints only (the rule one controller is held to, apart from every other's tests)."""
    return holm_adjust([x for x in comparisons if x.a == controller])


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
    endpoint_wins: Mapping[str, int] | None = None
    """endpoint (``"metric"``, ``"success"``) -> cells that endpoint wins (Holm over every
    controller)."""
    endpoint_losses: Mapping[str, int] | None = None
    own_wins: Mapping[str, int] | None = None
    """split -> wins with Holm over this controller's own cells and both endpoints."""
    own_losses: Mapping[str, int] | None = None
    own_win_families: tuple[str, ...] | None = None
    """The families of the own-Holm wins, in the families' order."""
    envelope: int | None = None
    """Cells where it is significantly worse than another controller (None: not computed)."""

    @property
    def never_worse(self) -> bool:
        """No significant loss against RL-only in any cell (Holm over every controller)."""
        return sum(self.losses.values()) == 0

    @property
    def never_worse_own(self) -> bool | None:
        """No significant loss against RL-only in any cell on either endpoint, Holm over
        this controller's own cells and both endpoints (None: not computed)."""
        return None if self.own_losses is None else sum(self.own_losses.values()) == 0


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
               controllers: Sequence[str],
               envelopes: Mapping[str, Sequence[EnvelopeCell]] | None = None
               ) -> list[ScoreRow]:
    """Per compared controller: wins and losses against RL-only by split and by endpoint,
    the same under Holm over its own cells (:func:`own_family`), its envelope's size
    (``envelopes``: from :func:`envelope`), and what it recovers where RL-only fails."""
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
        ow: dict[str, int] = dict.fromkeys(SPLITS, 0)
        ol: dict[str, int] = dict.fromkeys(SPLITS, 0)
        ew: dict[str, int] = dict.fromkeys(ENDPOINTS, 0)
        el: dict[str, int] = dict.fromkeys(ENDPOINTS, 0)
        won: set[str] = set()
        for x in own_family(mine, c):
            ow[split[x.where["family"]]] += x.outcome == "win"
            ol[split[x.where["family"]]] += x.outcome == "loss"
            if x.outcome == "win":
                won.add(x.where["family"])
        fw = fc = 0
        k_c = k_rl = n_ep = 0
        for x in mine:
            where = (x.where["family"], x.where["severity"], x.where["policy"])
            sp = split[where[0]]
            n[sp] += 1
            w[sp] += x.outcome == "win"
            lo[sp] += x.outcome == "loss"
            for e in ENDPOINTS:
                ew[e] += x.endpoint_outcome(e) == "win"
                el[e] += x.endpoint_outcome(e) == "loss"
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
                            k_rl / n_ep if n_ep else float("nan"),
                            endpoint_wins=ew, endpoint_losses=el, own_wins=ow, own_losses=ol,
                            own_win_families=tuple(f.name for f in families if f.name in won),
                            envelope=None if envelopes is None
                            else len(envelopes.get(c, ()))))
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
    specs: list[PairSpec] = []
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
                    specs.append((
                        {"question": q, "task": task, "family": fam.name,
                         "severity": sev.label, "nominal": top.name, "dr": dr.name},
                        f"{ca} on {name[a[1]]}", f"{cb} on {name[b[1]]}", fam.metric, ra, rb))
    return holm_adjust(paired_all(specs))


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
    pairs: list[Comparison]
    """Every pair of controllers in every cell, both endpoints, Holm over all."""
    envelope: dict[str, list[EnvelopeCell]]
    """controller -> the cells where it is significantly worse than another controller."""
    cells: Mapping[tuple[str, str, str, str], Summary]
    """(family, severity, controller, policy) -> summary over seeds."""
    breaks: list[Breaks]
    """Per task: where RL-only with its strongest nominal rung breaks."""
    n_unstable: int
    n_off_table: int
    duels: list[LawDuel] = field(default_factory=list)
    """The adaptation laws against each other and against their inner controllers."""
    identity: list[NominalIdentity] = field(default_factory=list)
    """Per composed controller: its nominal episodes that are its inner one's, bit for bit."""


def atlas_findings(records: Sequence[Mapping[str, Any]], families: Sequence[Family],
         rungs: Mapping[str, Sequence[Rung]], controllers: Sequence[str]) -> AtlasFindings:
    """The atlas's findings from its records."""
    variants = es_drl_variants(controllers)
    compared = [c for c in controllers if c != BASELINE]
    by: dict[tuple[str, str, str, str], list[Mapping[str, Any]]] = {}
    for r in records:
        by.setdefault((r["family"], r["severity"], r["controller"], r["policy"]), []).append(r)
    cells = {k: summarize(rs) for k, rs in by.items()}
    metric_of = {f.name: f.metric for f in families}
    comparisons = compare_cells(records, compared, metric_of)
    pairs = compare_pairs(records, list(controllers), metric_of)
    env = envelope(pairs, list(controllers))
    return AtlasFindings(
        variants=variants,
        comparisons=comparisons,
        scoreboard=scoreboard(comparisons, families, cells, compared, env),
        dr=dr_comparisons(records, families, rungs),
        pairs=pairs,
        envelope=env,
        cells=cells,
        breaks=[rl_breaks(records, families, top_nominal(rs) or rs[-1])
                for rs in rungs.values() if rs],
        n_unstable=sum(1 for r in records if r.get("unstable")),
        n_off_table=sum(1 for r in records if r.get("off_table")),
        duels=law_duels(pairs, list(controllers)),
        identity=nominal_identity(records, families, list(controllers)),
    )
