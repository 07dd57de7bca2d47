"""The results of ``esdrl sweep``: every trial, each study's choice, the settings table, figures.

:func:`export` reads the journal and writes one JSON file (:data:`FORMAT`) with every trial
(params, state, value, seeds, per-seed objectives, 95% t-interval), a CSV with one row per
trial and one figure per scenario of the objective against each parameter, to ``results``
(default ``OUT/optuna_sweep``), and ``run.json`` beside them (the run's provenance:
:mod:`esdrl.experiments.provenance`; one sweep's results per folder). The choice of a
study is its best trial among those evaluated on the most seeds (:func:`choose`); the
default ES-DRL reading is the one whose choices win on more scenarios. :func:`read_results`
reads such a file back, checked by its format tag. A results file that esdrl did not
write is never overwritten (the caller checks, :mod:`esdrl.experiments.sweep.run`).
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter

from esdrl.experiments.jobs import PolicyRef
from esdrl.experiments.metrics import mean_ci
from esdrl.experiments.palette import save_figure
from esdrl.experiments.provenance import policy_record, read_run_json, write_run_json
from esdrl.experiments.settings import ES_SETTINGS_VERSION, settings_sha256
from esdrl.experiments.specs import Variant, sweep_seeds
from esdrl.experiments.sweep.spaces import (
    KINDS,
    OBJECTIVE,
    OLD_GRIDS,
    READING_KINDS,
    SPACES,
    TRACK3D_SWEEP_HORIZON,
    grid_size,
    study_name,
)
from esdrl.experiments.sweep.study import OptunaSweepConfig, finished_trials, open_journal
from esdrl.outdir import portable_path

__all__ = ["FORMAT", "check_run_json", "choose", "export", "plot_optuna_sweep", "read_results"]

FORMAT = "esdrl-optuna-sweep/1"
_PARAMS = ("alpha", "k", "dt", "bound", "start")


def _trial_row(key: str, kind: str, t: Any) -> dict[str, Any]:
    ua = t.user_attrs
    values = ua.get("values") or []
    return {
        "scenario": key, "kind": kind, "controller": KINDS[kind].controller,
        "reading": KINDS[kind].reading or "-", "number": t.number, "state": t.state.name,
        **{p: t.params.get(p) for p in _PARAMS},
        "objective": OBJECTIVE[key],
        "value": _none_if_nan(t.value if t.value is not None else (
            t.intermediate_values[t.last_step] if t.last_step is not None else None)),
        "mean": _none_if_nan(mean_ci(values)[0]) if values else None,
        "half": _none_if_nan(ua.get("half")), "n": len(values),
        "success": ua.get("success"), "off_table": ua.get("off_table"),
        "handoff_rate": ua.get("handoff_rate"),
        "seeds": ua.get("seeds") or [], "values": [_none_if_nan(x) for x in values],
        "retry_of": ua.get("retry_of"),
        "interrupted": bool(ua.get("interrupted", False)),
        "committed": ua.get("settings_version") if ua.get("committed") else None,
    }


def _none_if_nan(x: Any) -> Any:
    return x if x is None or (isinstance(x, int | float) and math.isfinite(x)) else None


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def _params_of(kind: str, row: Mapping[str, Any]) -> dict[str, Any]:
    k = KINDS[kind]
    if k.reading is not None:
        return {"alpha": row["alpha"], "k": row["k"], "dt": row["dt"], "reading": k.reading}
    return {p: row[p] for p in _PARAMS}


def choose(rows: Sequence[Mapping[str, Any]], keys: Sequence[str],
           kinds: Sequence[str]) -> dict[str, Any]:
    """The choice per study (best mean among the complete trials with the most seeds), the
    default ES-DRL reading (the one whose choice wins on more scenarios; ties: the lower
    sum of means), the settings table and the other reading's choices."""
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
    readings = [k for k in READING_KINDS if k in kinds]
    wins = dict.fromkeys(readings, 0)
    total = dict.fromkeys(readings, 0.0)
    for key in keys:
        b = {rd: chosen.get(key, {}).get(rd) for rd in readings}
        if readings and all(x is not None for x in b.values()):
            winner = min(readings, key=lambda rd: b[rd]["mean"])  # type: ignore[index]
            wins[winner] += 1
            for rd in readings:
                total[rd] += b[rd]["mean"]  # type: ignore[index]
    default = max(readings, key=lambda rd: (wins[rd], -total[rd], rd == "direct")) \
        if readings else None
    other = next((rd for rd in readings if rd != default), None)
    settings: dict[str, dict[str, Any]] = {}
    alt: dict[str, Any] = {}
    best: dict[str, dict[str, Any]] = {}
    for key, per in chosen.items():
        for kind, row in per.items():
            k = KINDS[kind]
            is_default = kind not in READING_KINDS or kind == default
            if is_default:
                settings.setdefault(key, {})[k.settings_kind] = _params_of(kind, row)
            elif kind == other:
                alt[key] = _params_of(kind, row)
            best.setdefault(key, {})[k.label] = {
                "controller": k.controller, "reading": k.reading or "-", "kind": kind,
                "objective": row["objective"], "mean": row["mean"], "half": row["half"],
                "n": row["n"], "number": row["number"], "params": _params_of(kind, row),
                "is_chosen": is_default,
            }
        best[key]["chosen"] = {"es-drl": default, "es": "direct"}
    return {"default_reading": {"es-drl": default, "es": "direct"}, "settings": settings,
            "alt_reading": alt, "best": best}


def export(
    out: Path, cfg: OptunaSweepConfig, results: Path, *, variants: Mapping[str, Variant],
    policies: Mapping[str, PolicyRef], baseline: Mapping[str, Any],
    run: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``results``.json (every trial, the choices), .csv (one row per trial) and
    ``results``_<scenario>.png (objective against each parameter, one row per kind)."""
    import optuna

    journal = open_journal(out)
    rows: list[dict[str, Any]] = []
    studies: dict[str, Any] = {}
    for key in cfg.keys:
        for kind in cfg.kinds:
            name = study_name(key, kind)
            study = optuna.load_study(study_name=name, storage=journal)
            trials = study.get_trials(deepcopy=False)
            rs = [_trial_row(key, kind, t) for t in trials]
            rows += rs
            states = [t.state.name for t in trials]
            budget = cfg.budget(key, kind)
            studies[name] = {
                "scenario": key, "kind": kind, "budget": budget,
                "rungs": list(cfg.rungs_for(variants[key].env.horizon)),
                **{s.lower(): states.count(s) for s in ("COMPLETE", "PRUNED", "FAIL",
                                                        "RUNNING", "WAITING")},
                "finished": finished_trials(trials) >= budget,
            }
    summary = choose(rows, cfg.keys, cfg.kinds)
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
        "trials_budget": {k: cfg.budget(k, "direct") for k in cfg.keys}
        if cfg.sampler == "tpe" else {kind: grid_size(kind) for kind in cfg.kinds},
        "reduction_factor": cfg.reduction_factor, "n_startup_trials": cfg.n_startup_trials,
        "spaces": {k: {p: list(s) if s[0] == "log" else ["choice", list(s[1])]
                       for p, s in SPACES[k].items()} for k in cfg.kinds},
        "old_grids": {k: {p: list(v) for p, v in OLD_GRIDS[k].items()} for k in cfg.kinds},
        "objective": {k: OBJECTIVE[k] for k in cfg.keys},
        "horizons": {k: v.env.horizon for k, v in variants.items()},
        "track3d_horizon": TRACK3D_SWEEP_HORIZON,
        "seeds": sweep_seeds(top),
        "policies": {t: policy_record(p, results.parent) for t, p in policies.items()},
        "rl_baseline": dict(baseline),
        "run": dict(run or {}),
        "wall_s": (run or {}).get("wall_s"),
        "studies": studies,
        "trials": rows,
    }
    results.parent.mkdir(parents=True, exist_ok=True)
    tmp = results.parent / f".{results.name}.json.tmp{os.getpid()}"
    tmp.write_text(json.dumps(summary, indent=1))
    os.replace(tmp, results.with_suffix(".json"))
    fields = [f for f in rows[0] if f not in ("seeds", "values")] if rows else []
    with results.with_suffix(".csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(sorted(rows, key=lambda r: (r["scenario"], r["kind"], r["number"])))
    for key in cfg.keys:
        plot_optuna_sweep([r for r in rows if r["scenario"] == key], summary["best"].get(key, {}),
                          key, results.parent / f"{results.name}_{key}.png")
    _write_run_json(results, cfg, summary, policies)
    return summary


def _write_run_json(results: Path, cfg: OptunaSweepConfig, summary: Mapping[str, Any],
                    policies: Mapping[str, PolicyRef]) -> None:
    """``run.json`` beside the results: what they were computed with. The settings it
    records are the ones it *chose*: with the shipped version once they are the shipped
    table (export again after committing them), else none."""
    chosen = settings_sha256(summary["settings"], summary["alt_reading"])
    config = cfg.to_dict()
    for k in ("policy_push", "policy_pnp"):
        if config.get(k):
            config[k] = portable_path(config[k], results.parent)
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
    on all seeds): paired difference choice - committed over their common seeds, its 95%
    t-interval and the paired t-test's p-value (one study, no multiplicity correction)."""
    from esdrl.stats import paired_test

    old = next((r for r in rows if r["committed"] and r["state"] == "COMPLETE"), None)
    new = next(r for r in rows if r["number"] == choice)
    if old is None:
        return None
    common = sorted(set(old["seeds"]) & set(new["seeds"]))
    a = dict(zip(new["seeds"], new["values"], strict=True))
    b = dict(zip(old["seeds"], old["values"], strict=True))
    t = paired_test([math.nan if a[s] is None else a[s] for s in common],
                    [math.nan if b[s] is None else b[s] for s in common])
    return {"trial": old["number"], "settings_version": old["committed"],
            "params": {p: old[p] for p in _PARAMS if old[p] is not None},
            "mean": old["mean"], "half": old["half"], "n": old["n"],
            "diff": _none_if_nan(t.mean), "diff_half": _none_if_nan(t.half),
            "p": _none_if_nan(t.p), "same": old["number"] == choice}


def read_results(path: str | Path) -> dict[str, Any]:
    """A results file written by :func:`export` (checked by its format tag)."""
    p = Path(path)
    data = json.loads(p.read_text())
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{p}: not an esdrl sweep results file (format {FORMAT!r})")
    return data


def plot_optuna_sweep(
    rows: Sequence[dict[str, Any]], best: dict[str, Any], scenario: str, path: Path
) -> Path:
    """Objective against each parameter, one row of panels per study (kind) of one scenario.

    ``rows`` are the sweep's trial rows (:func:`export`):
    trials that reached the most seeds are filled, pruned ones (fewer seeds) hollow, the
    choice a red star; alpha, k and the bound on log axes, the objective too when positive.
    """
    params = ("alpha", "k", "dt", "bound", "start")
    kinds = list(dict.fromkeys(r["kind"] for r in rows))
    fig = Figure(figsize=(3.0 * len(params), 2.4 * max(1, len(kinds))))
    for i, kind in enumerate(kinds):
        rs = [r for r in rows if r["kind"] == kind and r["mean"] is not None
              and math.isfinite(r["mean"])]
        top = max((r["n"] for r in rs), default=0)
        chosen = next((b for b in best.values()
                       if isinstance(b, dict) and b.get("kind") == kind), None)
        for j, p in enumerate(params):
            ax = fig.add_subplot(len(kinds), len(params), i * len(params) + j + 1)
            xs = [r[p] for r in rs if r[p] is not None]
            if not xs:
                ax.axis("off")
                continue
            starts = sorted({str(x) for x in xs}) if p == "start" else []

            def pos(x: Any, p: str = p, starts: list[str] = starts) -> float:
                return float(starts.index(str(x))) if p == "start" else float(x)

            for full in (False, True):
                sel = [r for r in rs if r[p] is not None and (r["n"] == top) == full]
                ax.scatter([pos(r[p]) for r in sel], [r["mean"] for r in sel], s=14,
                           facecolors="C0" if full else "none", edgecolors="C0",
                           alpha=0.8 if full else 0.5,
                           label=f"{top} seeds" if full else "pruned (fewer seeds)")
            if chosen is not None and chosen["params"].get(p) is not None:
                ax.scatter([pos(chosen["params"][p])], [chosen["mean"]], marker="*", s=120,
                           color="red", zorder=5, label="choice")
            if p in ("alpha", "k", "bound"):
                ax.set_xscale("log")
            if p == "start":
                ax.set_xticks(range(len(starts)), starts)
                ax.set_xlim(-0.5, len(starts) - 0.5)
            if all(r["mean"] > 0 for r in rs):
                ax.set_yscale("log")
                lo, hi = min(r["mean"] for r in rs), max(r["mean"] for r in rs)
                if hi > 10 * lo:  # decades labelled; within one decade the minor ticks are
                    ax.yaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel(p, fontsize=8)
            ax.tick_params(labelsize=7)
            if j == 0:
                ax.set_ylabel(f"{kind}\n{rs[0]['objective'] if rs else ''} (m)", fontsize=8)
            if i == 0 and j == 0:
                ax.legend(fontsize=6, loc="best")
    fig.suptitle(f"esdrl sweep (Optuna): {scenario}", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)
