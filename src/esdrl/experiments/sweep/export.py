"""The results of ``esdrl sweep``: every trial, each study's choice, the settings table, figures.

:func:`export` reads the journal and writes one JSON file (:data:`FORMAT`) with every trial
(params, state, value, seeds, per-seed objectives, 95% t-interval), a CSV with one row per
trial and one figure per scenario of the objective against each parameter, to ``results``
(default ``OUT/optuna_sweep``), and ``run.json`` beside them (the run's provenance:
:mod:`esdrl.experiments.provenance`; one sweep's results per folder). The choice of a
study is its best trial among those evaluated on the most seeds (:func:`choose`); kinds
that compete for one setting (the two readings of eq. es_update, es-rescue's two halves)
are decided per settings key by the same objective. :func:`read_results` reads such a file
back, checked by its format tag. A results file that esdrl did not write is never
overwritten (the caller checks, :mod:`esdrl.experiments.sweep.run`).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from esdrl.control import AdaptedParams
from esdrl.experiments.families import SPLIT
from esdrl.experiments.jobs import PolicyRef
from esdrl.experiments.palette import save_figure
from esdrl.experiments.provenance import (
    policy_record,
    portable_source,
    read_run_json,
    write_run_json,
)
from esdrl.experiments.settings import (
    ALT_READING_SETTINGS,
    ES_SETTINGS,
    ES_SETTINGS_VERSION,
    settings_sha256,
)
from esdrl.experiments.specs import sweep_seeds
from esdrl.experiments.sweep.spaces import (
    COMPETING,
    KINDS,
    LOSS_WEIGHT,
    OLD_GRIDS,
    READING_KINDS,
    SPACES,
    TASK_KEYS,
    TuningCell,
    grid_size,
    params_of,
    study_name,
    task_settings_keys,
)
from esdrl.experiments.sweep.study import (
    OBJECTIVE_NAME,
    OptunaSweepConfig,
    finished_trials,
    open_journal,
)
from esdrl.storage import atomic

__all__ = ["FORMAT", "check_run_json", "choose", "export", "numbered_trials",
           "plot_optuna_sweep", "read_results"]

FORMAT = "esdrl-optuna-sweep/2"
#: Earlier formats :func:`read_results` still reads: version 1 judged settings on the
#: nominal cells against a fixed reference (``sweeps/history/optuna_sweep.json``, settings v5).
OLD_FORMATS = ("esdrl-optuna-sweep/1",)
#: Every parameter any kind searches, in a fixed order (the CSV's columns).
_PARAMS: tuple[str, ...] = tuple(dict.fromkeys(p for sp in SPACES.values() for p in sp))


def numbered_trials(trials: Sequence[Any]) -> list[tuple[int, Any, int]]:
    """A study's trials as its numbered sequence: (number, trial, times cut short).

    A trial cut short (a kill, ``--max-minutes``) is queued again with its parameters, and
    the two are one trial here, under the first one's place, in the latest one's state; a
    trial cut while its parameters were being drawn is none (the next trial draws the same
    ones). So a sweep killed N times numbers its trials as the uninterrupted sweep does.
    """
    first: dict[int, int] = {}  # journal number -> journal number of the first attempt
    attempts: dict[int, list[Any]] = {}
    for t in sorted(trials, key=lambda t: t.number):
        r = t.user_attrs.get("retry_of")
        head = first.get(r, t.number) if isinstance(r, int) else t.number
        first[t.number] = head
        attempts.setdefault(head, []).append(t)
    kept = [ts for _, ts in sorted(attempts.items())
            if not (ts[-1].state.name == "FAIL" and ts[-1].user_attrs.get("interrupted"))]
    return [(n, ts[-1], len(ts) - 1) for n, ts in enumerate(kept)]


def _trial_row(key: str, kind: str, t: Any, number: int, cuts: int) -> dict[str, Any]:
    ua = t.user_attrs
    pairs = ua.get("pairs") or []
    value = t.value if t.value is not None else (
        t.intermediate_values[t.last_step] if t.last_step is not None else None)
    return {
        "scenario": key, "kind": kind, "controller": KINDS[kind].controller,
        "reading": KINDS[kind].reading or "-", "number": number, "state": t.state.name,
        # A trial queued again after a cut holds its parameters as fixed ones until it runs.
        **{p: (t.params or t.system_attrs.get("fixed_params") or {}).get(p) for p in _PARAMS},
        "objective": OBJECTIVE_NAME,
        "value": _none_if_nan(value),
        "mean": _none_if_nan(value),
        "n": len(ua.get("seeds") or []),
        "worse_cells": ua.get("worse_cells"),
        "success": ua.get("success"), "off_table": ua.get("off_table"),
        "handoff_rate": ua.get("handoff_rate"),
        "seeds": ua.get("seeds") or [],
        "deltas": {c: _none_if_nan(d) for c, d in (ua.get("deltas") or {}).items()},
        "pairs": [[c, s, _none_if_nan(d)] for c, s, d in pairs],
        "cuts": cuts,
        "committed": ua.get("settings_version") if ua.get("committed") else None,
    }


def _none_if_nan(x: Any) -> Any:
    return x if x is None or (isinstance(x, int | float) and math.isfinite(x)) else None


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def _params_of(kind: str, row: Mapping[str, Any]) -> dict[str, Any]:
    """A study's choice as its settings entry (validated by the parameter type): for an
    adaptation kind its law's parameters, the entry ``ADAPT_SETTINGS[key][law]``."""
    p = params_of(kind, row)
    if isinstance(p, AdaptedParams):
        return dict(p.law_params.to_dict())
    return p.to_dict()


def choose(rows: Sequence[Mapping[str, Any]], keys: Sequence[str],
           kinds: Sequence[str]) -> dict[str, Any]:
    """The choice per study (the best value among the complete trials with the most seeds);
    per settings key, the better of the kinds that compete for one setting
    (:data:`~esdrl.experiments.sweep.spaces.COMPETING`: the ES-DRL reading, es-rescue's
    half); the settings table and the other reading's choices; for the adaptation kinds,
    one choice per task key written under every settings key of the task, as
    :data:`esdrl.experiments.settings.ADAPT_SETTINGS` is keyed (``adapt_settings``)."""
    chosen: dict[str, dict[str, Mapping[str, Any]]] = {}
    for key in keys:
        for kind in kinds:
            cand = [r for r in rows if r["scenario"] == key and r["kind"] == kind
                    and r["state"] == "COMPLETE" and _finite(r["mean"])]
            if not cand:
                continue
            top = max(r["n"] for r in cand)
            chosen.setdefault(key, {})[kind] = min(
                (r for r in cand if r["n"] == top), key=lambda r: (r["mean"], r["number"]))
    settings: dict[str, dict[str, Any]] = {}
    adapt: dict[str, dict[str, Any]] = {}
    alt: dict[str, Any] = {}
    best: dict[str, dict[str, Any]] = {}
    winners: dict[str, dict[str, str]] = {}
    for key, per in chosen.items():
        # Per settings kind: the competing kind with the lower value wins (ties: listed order).
        win: dict[str, str] = {}
        for skind, group in COMPETING.items():
            have = [k for k in group if k in per]
            if have:
                win[skind] = min(have, key=lambda k: (per[k]["mean"], group.index(k)))
        winners[key] = win
        for kind, row in per.items():
            k = KINDS[kind]
            is_chosen = win.get(k.settings_kind, kind) == kind
            if k.law is not None:  # one law setting per task, under each of its keys
                for sk in task_settings_keys(TASK_KEYS[key]):
                    adapt.setdefault(sk, {})[k.law] = _params_of(kind, row)
            elif is_chosen:
                settings.setdefault(key, {})[k.settings_kind] = _params_of(kind, row)
            elif kind in READING_KINDS:
                alt[key] = _params_of(kind, row)
            best.setdefault(key, {})[k.label] = {
                "controller": k.controller, "reading": k.reading or "-", "kind": kind,
                "objective": row["objective"], "mean": row["mean"], "n": row["n"],
                "worse_cells": row.get("worse_cells"), "number": row["number"],
                "params": _params_of(kind, row), "is_chosen": is_chosen,
            }
        best[key]["chosen"] = dict(win)
    return {"chosen": winners, "settings": settings, "alt_reading": alt,
            "adapt_settings": adapt, "best": best}


def export(
    out: Path, cfg: OptunaSweepConfig, results: Path, *, cells: Mapping[str, Sequence[TuningCell]],
    policies: Mapping[str, PolicyRef], baseline: Mapping[str, Any],
    run: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``results``.json (every trial, the choices), .csv (one row per trial) and
    ``results``_<scenario>.png (objective against each parameter, one row per kind)."""
    import optuna

    journal = open_journal(out)
    rows: list[dict[str, Any]] = []
    studies: dict[str, Any] = {}
    for key, kind in cfg.studies():
        name = study_name(key, kind)
        study = optuna.load_study(study_name=name, storage=journal)
        trials = study.get_trials(deepcopy=False)
        rs = [_trial_row(key, kind, t, n, cuts) for n, t, cuts in numbered_trials(trials)]
        rows += rs
        states = [r["state"] for r in rs]
        budget = cfg.budget(key, kind)
        studies[name] = {
            "scenario": key, "kind": kind, "budget": budget,
            "rungs": list(cfg.rungs),
            **{s.lower(): states.count(s) for s in ("COMPLETE", "PRUNED", "FAIL",
                                                    "RUNNING", "WAITING")},
            "finished": finished_trials(trials) >= budget,
        }
    keys = cfg.study_keys()
    summary = choose(rows, keys, cfg.kinds)
    for st in studies.values():
        c = summary["best"].get(st["scenario"], {}).get(KINDS[st["kind"]].label)
        st["choice"] = c["number"] if c else None
        if c:
            c["vs_committed"] = _vs_committed(
                [r for r in rows if (r["scenario"], r["kind"]) == (st["scenario"], st["kind"])],
                c["number"])
    top = max((r for s in studies.values() for r in s["rungs"]), default=1)
    summary = {
        "format": FORMAT,
        **summary,
        "sampler": cfg.sampler, "seed": cfg.seed,
        "trials_budget": {k: cfg.budget(k, "direct") for k in keys}
        if cfg.sampler == "tpe" else {kind: grid_size(kind) for kind in cfg.kinds},
        "reduction_factor": cfg.reduction_factor, "n_startup_trials": cfg.n_startup_trials,
        "spaces": {k: {p: list(s) if s[0] == "log" else ["choice", list(s[1])]
                       for p, s in SPACES[k].items()} for k in cfg.kinds},
        "old_grids": {k: {p: list(v) for p, v in OLD_GRIDS[k].items()} for k in cfg.kinds
                      if k in OLD_GRIDS},
        "objective": {"name": OBJECTIVE_NAME, "loss_weight": LOSS_WEIGHT},
        "cells": {k: [{"name": c.name, "metric": c.metric, "horizon": c.env.horizon,
                       "family": c.name.split("/")[0]} for c in cs] for k, cs in cells.items()},
        "split": dict(SPLIT),
        "seeds": sweep_seeds(top),
        "policies": {t: policy_record(p, results.parent) for t, p in policies.items()},
        "rl_baseline": dict(baseline),
        "run": dict(run or {}),
        "wall_s": (run or {}).get("wall_s"),
        "studies": studies,
        "trials": rows,
    }
    results.parent.mkdir(parents=True, exist_ok=True)
    fields = [f for f in rows[0] if f not in ("seeds", "pairs", "deltas")] if rows else []
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    w.writerows(sorted(rows, key=lambda r: (r["scenario"], r["kind"], r["number"])))
    atomic.write_files({results.with_suffix(".json"): json.dumps(summary, indent=1),
                        results.with_suffix(".csv"): buf.getvalue()})
    for key in keys:
        plot_optuna_sweep([r for r in rows if r["scenario"] == key], summary["best"].get(key, {}),
                          key, results.parent / f"{results.name}_{key}.png")
    _write_run_json(results, cfg, summary, policies)
    return summary


def _write_run_json(results: Path, cfg: OptunaSweepConfig, summary: Mapping[str, Any],
                    policies: Mapping[str, PolicyRef]) -> None:
    """``run.json`` beside the results: what they were computed with. The settings it
    records are the ones it *chose*: with the shipped version once they are the shipped
    table (export again after committing them), else none. A sweep of some kinds only
    chooses those: the table it leads to is the shipped one with its choices put in."""
    table = {key: {**per, **summary["settings"].get(key, {})}
             for key, per in ES_SETTINGS.items()}
    alt = {**ALT_READING_SETTINGS, **summary["alt_reading"]}
    chosen = settings_sha256(table, alt)
    config = cfg.to_dict()
    for k in ("policy_push", "policy_pnp"):
        if config.get(k):
            config[k] = portable_source(config[k], results.parent)
    write_run_json(results.parent, {
        "results": results.with_suffix(".json").name, "config": config,
        "seeds": summary["seeds"], "run": summary["run"],
    }, policies=policies,
        settings_version=ES_SETTINGS_VERSION if chosen == settings_sha256() else None,
        settings_hash=chosen, settings_role="chosen")


def check_run_json(results: Path) -> None:
    """Refuse a results folder whose ``run.json`` describes something else than these
    results (another run's, or another sweep's results file in the same folder)."""
    old = read_run_json(results.parent)
    if (results.parent / "run.json").exists() and (
            old is None or old.get("results") != results.with_suffix(".json").name):
        raise ValueError(f"--results {str(results)!r}: {results.parent.name or '.'}/run.json "
                         "exists and describes another run; choose another folder")


def _vs_committed(rows: Sequence[Mapping[str, Any]], choice: int) -> dict[str, Any] | None:
    """The choice against the committed setting (the study's first trial, if it was run
    on all seeds): paired difference choice - committed over their common (cell, seed)
    episodes, its 95% t-interval and the paired t-test's p-value (one study, no
    multiplicity correction)."""
    from esdrl.stats import paired_test

    old = next((r for r in rows if r["committed"] and r["state"] == "COMPLETE"), None)
    new = next(r for r in rows if r["number"] == choice)
    if old is None:
        return None
    a = {(c, s): d for c, s, d in new["pairs"]}
    b = {(c, s): d for c, s, d in old["pairs"]}
    common = sorted(set(a) & set(b))
    t = paired_test([math.nan if a[x] is None else a[x] for x in common],
                    [math.nan if b[x] is None else b[x] for x in common])
    return {"trial": old["number"], "settings_version": old["committed"],
            "params": {p: old[p] for p in _PARAMS if old[p] is not None},
            "value": old["mean"], "n": old["n"],
            "diff": _none_if_nan(t.mean), "diff_half": _none_if_nan(t.half),
            "p": _none_if_nan(t.p), "same": old["number"] == choice}


def read_results(path: str | Path) -> dict[str, Any]:
    """A results file written by :func:`export` (checked by its format tag)."""
    p = Path(path)
    data = json.loads(p.read_text())
    if not isinstance(data, dict) or data.get("format") not in (FORMAT, *OLD_FORMATS):
        raise ValueError(f"{p}: not an esdrl sweep results file (format {FORMAT!r})")
    return data


def plot_optuna_sweep(
    rows: Sequence[dict[str, Any]], best: dict[str, Any], scenario: str, path: Path
) -> Path:
    """Objective against each parameter, one row of panels per study (kind) of one scenario.

    ``rows`` are the sweep's trial rows (:func:`export`):
    trials that reached the most seeds are filled, pruned ones (fewer seeds) hollow, the
    choice a red star; alpha, k and the bound on log axes, the objective too when positive.
    An adaptation law's row shows each parameter of its space.
    """
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    # An adaptation law's row: its own parameters (it has no bound, start, window).
    es_params: tuple[str, ...] = ("alpha", "k", "dt", "bound", "start", "window", "trust")
    cols = {k: tuple(SPACES[k]) if KINDS[k].law is not None else es_params for k in kinds}
    ncols = max((len(c) for c in cols.values()), default=len(es_params))
    fig = Figure(figsize=(3.0 * ncols, 2.4 * max(1, len(kinds))))
    for i, kind in enumerate(kinds):
        rs = [r for r in rows if r["kind"] == kind and r["mean"] is not None
              and math.isfinite(r["mean"])]
        top = max((r["n"] for r in rs), default=0)
        chosen = next((b for b in best.values()
                       if isinstance(b, dict) and b.get("kind") == kind), None)
        for j, p in enumerate(cols[kind]):
            ax = fig.add_subplot(len(kinds), ncols, i * ncols + j + 1)
            xs = [r[p] for r in rs if r[p] is not None]
            if not xs:
                ax.axis("off")
                continue
            # A parameter of names (start, an ID model, an ES-frame cost): one tick each.
            cat = p == "start" or any(isinstance(x, str) for x in xs)
            starts = sorted({str(x) for x in xs}) if cat else []

            def pos(x: Any, cat: bool = cat, starts: list[str] = starts) -> float:
                return float(starts.index(str(x))) if cat else float(x)

            for full in (False, True):
                sel = [r for r in rs if r[p] is not None and (r["n"] == top) == full]
                ax.scatter([pos(r[p]) for r in sel], [r["mean"] for r in sel], s=14,
                           facecolors="C0" if full else "none", edgecolors="C0",
                           alpha=0.8 if full else 0.5,
                           label=f"{top} seeds" if full else "pruned (fewer seeds)")
            if chosen is not None and chosen["params"].get(p) is not None:
                ax.scatter([pos(chosen["params"][p])], [chosen["mean"]], marker="*", s=120,
                           color="red", zorder=5, label="choice")
            if p in ("alpha", "k", "bound", "p0"):
                ax.set_xscale("log")
            if cat:
                ax.set_xticks(range(len(starts)), starts)
                ax.set_xlim(-0.5, len(starts) - 0.5)
            ax.axhline(0.0, color="0.6", lw=0.6)  # RL-only
            ax.set_xlabel(p, fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel(f"{kind}\nvalue vs RL-only (m)", fontsize=8)
            if i == 0 and j == 0:
                ax.legend(fontsize=6, loc="best")
    fig.suptitle(f"esdrl sweep (Optuna): {scenario}", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
