"""What ``esdrl sweep`` searches, and where: kinds, search spaces, old grids, objective, cells.

One Optuna study per (settings key, kind), where the settings keys are
:data:`esdrl.experiments.settings.SETTINGS_KEYS` and the kinds are :data:`KINDS`: ES-DRL
under each reading of eq. es_update (``direct`` and ``increment``), ES-only (``es``, direct
reading), the policy-in-the-loop variants ``es-goal`` and ``es-residual``, and es-rescue
with each of its ES halves (``rescue-action``, ``rescue-goal``) and the action half with the
approach arm (``rescue-reach``); and the adaptation laws (:data:`ADAPT_KINDS`, below).
Kinds that compete for one
setting (:data:`COMPETING`: the two readings; the two halves) are decided per settings key,
on the same objective: the better one is the setting, the other reading is kept as the
alternative the report runs beside it.

* **Where a setting is judged** (:func:`sweep_cells`): on every severity, the nominal one
  and the shifted ones, of the *tuning* families that use the settings key
  (:class:`TuningCell`: one per distinct env; the split is
  :data:`esdrl.experiments.families.SPLIT`), never on a held-out family and never on an
  evaluation seed. A setting chosen on the nominal task alone is tuned for the regime
  where ES is not needed.
* **Objective** (:func:`objective_value`): with Delta_c the mean over the trial's sweep
  seeds of the paired difference ``metric(kind) - metric(RL-only)`` in cell c (each cell on
  its own metric: final d2 for a fixed goal, mean d2 for a moving one; lower is better),

      value = mean_c Delta_c + LOSS_WEIGHT * mean_c max(Delta_c, 0),

  the mean gain over RL-only with every cell where the kind is worse counted
  :data:`LOSS_WEIGHT` more times: a setting is chosen for helping where RL-only fails
  without costing where it works.
* **Search spaces** (:data:`SPACES`) cover and extend the old grids: alpha, k and the bound
  on log scales, dt one of five values (2.5 to 40 samples per period of the fastest
  dither), the start t0 or t_c, and for es-rescue its trigger's window, progress, growth,
  trust region, recency and release, and for its action half the plant watch (flip
  detector, probation, slow-plant guard; each can be off). Legal limits are kept: the
  direct reading needs dt*sqrt(alpha*max(omega)) <= 1 and es-rescue's action half <= 0.5
  (alpha's upper end shrinks with dt), Delta <= 1, dt*max(omega) < pi.
* **Old grids** (:data:`OLD_GRIDS`, ``--sampler grid``): the fixed grids that chose settings
  versions 3-4, kept as data (their evidence: ``sweeps/history/es_sweep.json`` and
  ``sweeps/history/variants_sweep.json``).
* **Seeds** come in rungs (:data:`DEFAULT_RUNGS`), each rung every cell of the key.
* **Adaptation laws** (:data:`ADAPT_KINDS`: ``adapt-id`` tunes :class:`esdrl.control.adapt.IDParams`
  in ``rl+id``, ``adapt-es-frame`` :class:`esdrl.control.adapt_es.FrameESParams` in
  ``rl+es-frame``, each law under RL-only so the trial shows what the law alone adds). A law
  is set per task (its M0 is the task's), so its study is one per task, under a task key
  of :data:`TASK_KEYS` (``task-push``, ``task-pick-and-place``; :func:`studies` maps the
  named settings keys to their tasks), judged on every severity of every *tuning* family of
  the task, whatever their settings key (:func:`sweep_cells`), with the same objective:
  Delta_c = metric(rl+law) - metric(RL-only) paired per seed, losses weighted
  :data:`LOSS_WEIGHT`. The choice is written under every settings key of the task
  (:func:`task_settings_keys`), as :data:`esdrl.experiments.settings.ADAPT_SETTINGS` is
  keyed (settings key -> law -> the law's parameters): ``adapt_settings`` in the results.
  The spaces: for ID the model (hybrid, similarity, full), the forgetting lambda 0.8-0.98,
  the prior weight p0 0.05-5 (log), u_min, s_min, the guard's engage 0.3-0.8 and release
  0.1-0.25, full_ratio and reset_after; for ES-frame alpha 0.01-2 and k 0.3-30 (log), dt
  one of DTS, the cost (prediction or progress), the sign factors, u_min, the guard's ema,
  engage_error 0.1-0.4, release_error 0.03-0.09 and the counts in a row. Each validation
  holds by construction (every release choice is below every engage choice; dt max(omega)
  < pi for 3 and 5 frequencies in [1, 1.75]), and each law's defaults and its committed
  setting (ADAPT_SETTINGS) are points of its space: a study's first trial runs the
  committed one. The adaptation kinds run only when named (``--kinds``).

Not for running the studies (:mod:`esdrl.experiments.sweep.run`) or writing their results
(:mod:`esdrl.experiments.sweep.export`).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from esdrl.control import AdaptedParams, OffsetESParams, RescueParams
from esdrl.control.adapt import law_spec
from esdrl.control.base import Task
from esdrl.control.es_action import REF_DT, REF_OMEGAS, ESParams
from esdrl.control.es_rescue import MAX_STEP_BOUND
from esdrl.experiments.episode import EnvSpec
from esdrl.experiments.families import atlas_families

if TYPE_CHECKING:
    import optuna

__all__ = [
    "ADAPT_KINDS",
    "COMPETING",
    "DEFAULT_RUNGS",
    "DEFAULT_TRIALS",
    "DTS",
    "KINDS",
    "LOSS_WEIGHT",
    "OBJECTIVE",
    "OLD_GRIDS",
    "READING_KINDS",
    "SPACES",
    "TASK_KEYS",
    "Kind",
    "TuningCell",
    "committed_params",
    "grid_size",
    "objective_value",
    "params_hash",
    "parse_trials",
    "studies",
    "study_keys",
    "study_name",
    "suggest",
    "sweep_cells",
    "task_settings_keys",
]

_OMEGA_MAX = max(REF_OMEGAS)
#: dt values: 40, 20, 10, 5 and 2.5 samples per period of the fastest dither (omega 1.75);
#: the largest keeps dt*max(omega) = 2.51 < pi (BoundedES's limit).
DTS: tuple[float, ...] = (REF_DT / 4, REF_DT / 2, REF_DT, 2 * REF_DT, 4 * REF_DT)

#: The settings keys, each with its tuning families' primary metric (cells of a moving goal
#: use mean d2, fixed goals final d2; :func:`sweep_cells` says which cell uses which).
OBJECTIVE: Mapping[str, str] = {
    "push": "final_d2", "pick-and-place": "final_d2", "push-friction-patches": "final_d2",
    "push-friction-patches-circle": "mean_d2", "pick-and-place-track3d": "mean_d2",
}
#: The study keys of the adaptation kinds: one per task (an adaptation law is set per task:
#: its M0 is the task's), judged on the tuning families of every settings key of the task.
TASK_KEYS: Mapping[str, Task] = {"task-push": "push", "task-pick-and-place": "pick-and-place"}
#: How many times more a cell where the kind is worse than RL-only counts (module docstring).
LOSS_WEIGHT = 4.0


def objective_value(deltas: Sequence[float]) -> float:
    """mean_c Delta_c + LOSS_WEIGHT * mean_c max(Delta_c, 0) over the cells' mean paired
    differences to RL-only (metres; lower is better); NaN if a cell has none.

    >>> round(objective_value([-0.4, 0.0, 0.01, 0.0]), 6)
    -0.0875
    """
    d = [float(x) for x in deltas]
    if not d or any(not math.isfinite(x) for x in d):
        return math.nan
    return sum(d) / len(d) + LOSS_WEIGHT * sum(max(x, 0.0) for x in d) / len(d)


@dataclass(frozen=True)
class Kind:
    """A study's controller: the registry name, the reading (ESParams kinds), the key of
    its entry in a scenario's ES settings, and its name in the results' ``best``. An
    adaptation kind (``law`` set) tunes that law (:data:`esdrl.control.adapt.LAWS`) of a
    composed controller: its setting is ``ADAPT_SETTINGS[key][law]``, one per task."""

    controller: str
    reading: str | None
    settings_kind: str
    label: str
    law: str | None = None


#: kind -> controller. ``direct`` and ``increment`` are ES-DRL under the two readings of
#: eq. es_update; ``es`` is ES-only (direct reading, as the old sweep chose).
KINDS: Mapping[str, Kind] = {
    "direct": Kind("es-drl", "direct", "es-drl", "direct"),
    "increment": Kind("es-drl", "increment", "es-drl", "increment"),
    "es": Kind("es", "direct", "es", "es-only direct"),
    "es-goal": Kind("es-goal", None, "es-goal", "es-goal"),
    "es-residual": Kind("es-residual", None, "es-residual", "es-residual"),
    "rescue-action": Kind("es-rescue", None, "es-rescue", "es-rescue action"),
    "rescue-goal": Kind("es-rescue", None, "es-rescue", "es-rescue goal"),
    "rescue-reach": Kind("es-rescue", None, "es-rescue", "es-rescue action + approach"),
    # The adaptation laws, each tuned under RL-only (their composition with RL-only).
    "adapt-id": Kind("rl+id", None, "id", "RL-only + ID", law="id"),
    "adapt-es-frame": Kind("rl+es-frame", None, "es-frame", "RL-only + ES frame",
                           law="es-frame"),
}
#: The adaptation kinds (:attr:`Kind.law` set): one study per task (:func:`task_key`).
ADAPT_KINDS: tuple[str, ...] = tuple(k for k, v in KINDS.items() if v.law is not None)
#: The two readings of eq. es_update: per settings key the better one is ES-DRL's setting,
#: the other the alternative the report runs beside it.
READING_KINDS = ("direct", "increment")
#: Kinds that compete for one settings kind, decided per settings key by the objective.
COMPETING: Mapping[str, tuple[str, ...]] = {
    "es-drl": READING_KINDS, "es-rescue": ("rescue-action", "rescue-goal", "rescue-reach"),
}

#: es-rescue's plant watch (:mod:`esdrl.control.es_rescue`), searched by both action-half
#: kinds: each part's first choice is off (flip_steps 0, probation 0, slow_gain 0), so the
#: committed settings, chosen before the watch existed, are points of the space
#: (:func:`committed_params` fills them in). Around the prototype's flip detector (3 steps,
#: c 0.3, 1 cm) and probation (10 steps, 3 cm); g_s on the scale of the realised one-step
#: gain, about 0.63 at full gain and 0.06 at gain 0.1.
_RESCUE_WATCH: Mapping[str, tuple[Any, ...]] = {
    "flip_steps": ("choice", (0, 2, 3, 5)), "flip_c": ("choice", (0.1, 0.3, 0.5)),
    "flip_min": ("choice", (0.005, 0.01, 0.02)),
    "probation": ("choice", (0, 5, 10, 20)),
    "probation_rise": ("choice", (0.02, 0.03, 0.05)),
    "slow_gain": ("choice", (0.0, 0.1, 0.2, 0.3)),
}
#: A setting without a field of the watch has it at its default (off).
_WATCH_DEFAULTS: Mapping[str, Any] = {
    name: getattr(RescueParams(), name) for name in _RESCUE_WATCH}

#: The adaptation laws' spaces. Every default of IDParams / FrameESParams is a point of its
#: space (the study's first trial runs the defaults, what the composed
#: controllers run until ADAPT_SETTINGS has an entry). Validity by construction: every
#: release choice is below every engage choice (release < engage, release_error <
#: engage_error), dt is one of :data:`DTS` (dt max(omega) < pi for 3 and 5 frequencies in
#: [1, 1.75]), the rest inside each field's legal range.
_ADAPT_SPACES: Mapping[str, Mapping[str, tuple[Any, ...]]] = {
    # ActuationID (esdrl.control.adapt): which model corrects, the forgetting lambda (memory
    # 1/(1 - lambda): 5-50 counted samples), the prior's weight p0 at M0, the excitation
    # bound u_min, the guard's engage/release on ||Q - I||_2 and its excitation s_min, the
    # full-model switch full_ratio, and the step-change reset (reset_after samples).
    "adapt-id": {"model": ("choice", ("hybrid", "similarity", "full")),
                 "lam": ("choice", (0.8, 0.85, 0.9, 0.95, 0.98)),
                 "p0": ("log", 0.05, 5.0),
                 "u_min": ("choice", (0.1, 0.25, 0.4)),
                 "s_min": ("choice", (0.5, 1.0, 2.0, 4.0)),
                 "engage": ("choice", (0.3, 0.4, 0.6, 0.8)),
                 "release": ("choice", (0.1, 0.15, 0.25)),
                 "full_ratio": ("choice", (0.25, 0.5, 0.75, 1.0)),
                 "reset_after": ("choice", (1, 2, 3, 5))},
    # FrameES (esdrl.control.adapt_es): bounded ES on theta, alpha (frame step dt sqrt(alpha
    # omega) per counted sample) and k on log scales, dt one of DTS, the cost, the sign
    # factors, the excitation bound, and the guard on ebar (engage/release error, its
    # running mean and the counts in a row).
    "adapt-es-frame": {"alpha": ("log", 0.01, 2.0), "k": ("log", 0.3, 30.0),
                       "dt": ("choice", DTS),
                       "cost": ("choice", ("prediction", "progress")),
                       "signs": ("choice", (False, True)),
                       "u_min": ("choice", (0.1, 0.25, 0.4)),
                       "ema": ("choice", (0.5, 0.7, 0.85)),
                       "engage_error": ("choice", (0.1, 0.16, 0.25, 0.4)),
                       "release_error": ("choice", (0.03, 0.0625, 0.09)),
                       "engage_steps": ("choice", (2, 3, 5)),
                       "release_steps": ("choice", (3, 5, 10))},
}
#: kind -> param -> ("log", lo, hi) | ("choice", values). Each range contains the old grid
#: (:data:`OLD_GRIDS`) and extends it, most where the old choice sat on an edge.
SPACES: Mapping[str, Mapping[str, tuple[Any, ...]]] = {
    # direct: alpha sets the dither of the gripper position (old grid 0.1-3).
    "direct": {"alpha": ("log", 0.03, 10.0), "k": ("log", 1.0, 1000.0), "dt": ("choice", DTS)},
    # increment: alpha sets the dither of the action, sqrt(alpha/omega) action units
    # (old grid 0.003-0.1, every choice on the top edge).
    "increment": {"alpha": ("log", 1e-3, 1.0), "k": ("log", 1.0, 1000.0),
                  "dt": ("choice", DTS)},
    # ES-only (old grid alpha 0.1-3, dt 10 samples per period; alpha = 3 chosen 4 times).
    "es": {"alpha": ("log", 0.03, 30.0), "k": ("log", 1.0, 1000.0), "dt": ("choice", DTS)},
    # es-goal: goal dither sqrt(alpha/omega) (old grid 1e-4-1e-3: 0.8-3.2 cm), rho in m.
    "es-goal": {"alpha": ("log", 3e-5, 3e-3), "k": ("log", 1.0, 1000.0), "dt": ("choice", DTS),
                "bound": ("log", 0.005, 0.15), "start": ("choice", ("t0", "t_c"))},
    # es-residual: Delta in action units, legal up to 1 (the residual may then override the
    # whole Cartesian command).
    "es-residual": {"alpha": ("log", 3e-4, 0.1), "k": ("log", 1.0, 1000.0),
                    "dt": ("choice", DTS), "bound": ("log", 0.015, 1.0),
                    "start": ("choice", ("t0", "t_c"))},
    # es-rescue, action half: the direct reading's gripper dither, capped at 0.5 action
    # units a step (MAX_STEP_BOUND); the trigger's thresholds around the prototype's
    # (W 20 steps, eps 5 mm, delta 3 cm, 10 steps of contact recency and release).
    "rescue-action": {"alpha": ("log", 0.03, 3.0), "k": ("log", 1.0, 1000.0),
                      "dt": ("choice", DTS), "window": ("choice", (10, 20, 30)),
                      "eps": ("choice", (0.002, 0.005, 0.01)),
                      "growth": ("choice", (0.02, 0.03, 0.05)),
                      "trust": ("choice", (0.03, 0.05, 0.1, 0.2)),
                      "recency": ("choice", (5, 10, 20)), "release": ("choice", (5, 10, 20)),
                      **_RESCUE_WATCH},
    # es-rescue, action half with the approach arm: ES on d1 before the first switch signal,
    # its own alpha (capped as the action half's) and k.
    "rescue-reach": {"alpha": ("log", 0.03, 3.0), "k": ("log", 1.0, 1000.0),
                     "dt": ("choice", DTS), "window": ("choice", (10, 20, 30)),
                     "eps": ("choice", (0.002, 0.005, 0.01)),
                     "growth": ("choice", (0.02, 0.03, 0.05)),
                     "trust": ("choice", (0.03, 0.05, 0.1, 0.2)),
                     "recency": ("choice", (5, 10, 20)), "release": ("choice", (5, 10, 20)),
                     "reach_alpha": ("log", 0.03, 3.0), "reach_k": ("log", 1.0, 1000.0),
                     **_RESCUE_WATCH},
    # es-rescue, goal half: es-goal's offset (dither sqrt(alpha/omega) m), rho in m.
    "rescue-goal": {"alpha": ("log", 1e-5, 3e-3), "k": ("log", 1.0, 1000.0),
                    "dt": ("choice", DTS), "bound": ("log", 0.02, 0.15),
                    "window": ("choice", (10, 20, 30)),
                    "eps": ("choice", (0.002, 0.005, 0.01)),
                    "growth": ("choice", (0.02, 0.03, 0.05)),
                    "trust": ("choice", (0.03, 0.05, 0.1, 0.2)),
                    "recency": ("choice", (5, 10, 20, 50))},
    **_ADAPT_SPACES,
}

_KS = (3.0, 10.0, 30.0, 100.0, 300.0)
#: The documented old grids (``--sampler grid``), as they were run: ES-DRL per reading
#: (``sweeps/history/es_sweep.json``'s ``grid``), ES-only with the direct alphas and ks at one dt,
#: es-goal and es-residual (the first round of ``sweeps/history/variants_sweep.json``). Three
#: values per numeric axis of the variants, so an interior optimum exists; es-goal alpha:
#: dither amplitude sqrt(alpha/omega) of 1, 1.7, 3.2 cm on the goal; es-residual alpha:
#: 0.03-0.1 action units (1.6-5 mm per step of commanded motion).
OLD_GRIDS: Mapping[str, Mapping[str, tuple[Any, ...]]] = {
    "direct": {"alpha": (0.1, 0.3, 1.0, 3.0), "k": _KS, "dt": (REF_DT, REF_DT / 2)},
    "increment": {"alpha": (0.003, 0.01, 0.03, 0.1), "k": _KS, "dt": (REF_DT, REF_DT / 2)},
    "es": {"alpha": (0.1, 0.3, 1.0, 3.0), "k": _KS, "dt": (REF_DT,)},
    "es-goal": {"alpha": (1e-4, 3e-4, 1e-3), "k": (10.0, 30.0, 100.0),
                "dt": (REF_DT / 2, REF_DT, 2 * REF_DT), "bound": (0.015, 0.045, 0.135),
                "start": ("t0", "t_c")},
    "es-residual": {"alpha": (1e-3, 3e-3, 1e-2), "k": (10.0, 30.0, 100.0),
                    "dt": (REF_DT / 2, REF_DT, 2 * REF_DT), "bound": (0.05, 0.15, 0.45),
                    "start": ("t0", "t_c")},
}

#: Trials per study by settings key (every kind). A trial runs every cell of its key's
#: tuning families (17 of 100 steps for push and pick-and-place, 4 of 250-500 steps for
#: the scenario keys) on each rung's seeds, so a push trial to the last rung costs about
#: 170 episodes.
DEFAULT_TRIALS: Mapping[str, int] = {
    "push": 30, "pick-and-place": 30, "push-friction-patches": 16,
    "push-friction-patches-circle": 16, "pick-and-place-track3d": 16,
    "task-push": 30, "task-pick-and-place": 30,
}
DEFAULT_RUNGS = (3, 10)


def study_name(key: str, kind: str) -> str:
    return f"{key}/{kind}"


def grid_size(kind: str) -> int:
    return math.prod(len(v) for v in OLD_GRIDS[kind].values())


def parse_trials(spec: str) -> dict[str, int]:
    """``"40"`` (every scenario) or ``"push=100,pick-and-place-track3d=20"`` (the rest keep
    :data:`DEFAULT_TRIALS`), or both, comma-separated."""
    out = dict(DEFAULT_TRIALS)
    items = [s.strip() for s in spec.split(",") if s.strip()]
    if not items:
        raise ValueError(f"--trials {spec!r}: expected N or KEY=N,...")
    for item in items:
        key, sep, raw = item.rpartition("=")
        try:
            n = int(raw)
        except ValueError:
            raise ValueError(f"--trials {spec!r}: {raw!r} is not an integer") from None
        if n < 1:
            raise ValueError(f"--trials {spec!r}: {n} must be >= 1")
        if not sep:
            out = dict.fromkeys(out, n)
        elif key not in DEFAULT_TRIALS:
            raise ValueError(f"--trials {spec!r}: unknown scenario {key!r}; known: "
                             f"{','.join(DEFAULT_TRIALS)}")
        else:
            out[key] = n
    return out


@dataclass(frozen=True)
class TuningCell:
    """One distinct env of the tuning families: what the sweep evaluates a setting on."""

    name: str
    """``family/severity`` of its first family (the nominal env is shared by several)."""
    task: Task
    env: EnvSpec
    metric: str


def task_settings_keys(task: str) -> tuple[str, ...]:
    """The settings keys whose families are of ``task`` (every one, tuning or held out): an
    adaptation kind's one choice for the task is written under each of them."""
    return tuple(dict.fromkeys(f.settings_key for f in atlas_families(every=True)
                               if f.task == task))


def studies(keys: Sequence[str], kinds: Sequence[str]) -> list[tuple[str, str]]:
    """The sweep's studies as (study key, kind): an ES kind per settings key of ``keys``;
    an adaptation kind (:data:`ADAPT_KINDS`) once per task of ``keys``' families, under its
    :data:`TASK_KEYS` key (one setting per task)."""
    tasks = [t for key in keys for t in dict.fromkeys(
        f.task for f in atlas_families(every=True) if f.settings_key == key)]
    tkeys = [tk for tk, t in TASK_KEYS.items() if t in tasks]
    tkeys.sort(key=lambda tk: tasks.index(TASK_KEYS[tk]))
    return [(key, kind) for kind in kinds
            for key in (tkeys if KINDS[kind].law is not None else keys)]


def study_keys(keys: Sequence[str], kinds: Sequence[str]) -> list[str]:
    """The study keys of :func:`studies`, each once, in order."""
    return list(dict.fromkeys(key for key, _ in studies(keys, kinds)))


def sweep_cells(keys: Sequence[str], max_horizon: int | None = None,
                families: Sequence[str] | None = None) -> dict[str, list[TuningCell]]:
    """The cells each study key is judged on: the distinct envs, every severity, of its
    tuning families (only those of ``families``, if given): a settings key's own, a task
    key's (:data:`TASK_KEYS`) every tuning family of its task."""
    tuning = [f for f in atlas_families(max_horizon=max_horizon)
              if f.split == "tuning" and (families is None or f.name in families)]
    out = {}
    for key in keys:
        cells: dict[str, TuningCell] = {}
        for f in (f for f in tuning if (f.task == TASK_KEYS[key] if key in TASK_KEYS
                                        else f.settings_key == key)):
            for sev in f.severities:
                ident = repr(sorted(sev.env.to_dict().items()))
                cells.setdefault(ident, TuningCell(f"{f.name}/{sev.label}", f.task, sev.env,
                                                   f.metric))
        if not cells:
            raise ValueError(f"settings key {key!r} has no tuning family "
                             + ("among families " + ",".join(families) if families else
                                "(esdrl.experiments.families.SPLIT)"))
        out[key] = list(cells.values())
    return out


# -- a trial's parameters -------------------------------------------------------------------
def _alpha_max_direct(dt: float) -> float:
    """Largest alpha of the direct reading at ``dt``: dt*sqrt(alpha*max(omega)) <= 1."""
    return 0.999 / (dt * dt * _OMEGA_MAX)


def _alpha_max_rescue(dt: float) -> float:
    """Largest alpha of es-rescue's action half at ``dt``: its step bound <= 0.5."""
    return 0.999 * (MAX_STEP_BOUND / dt) ** 2 / _OMEGA_MAX


Params = ESParams | OffsetESParams | RescueParams | AdaptedParams


def suggest(trial: optuna.Trial, kind: str) -> Params:
    """The trial's ES parameters for ``kind`` (:data:`SPACES`)."""
    space = SPACES[kind]
    vals: dict[str, Any] = {}
    # dt before alpha (alpha's range depends on it), the rest in the space's order.
    for name in [*(["dt"] if "dt" in space else []), *(n for n in space if n != "dt")]:
        spec = space[name]
        if spec[0] == "choice":
            vals[name] = trial.suggest_categorical(name, spec[1])
            continue
        lo, hi = spec[1], spec[2]
        if name == "alpha" and KINDS[kind].reading == "direct":
            hi = min(hi, _alpha_max_direct(vals["dt"]))
        if name in ("alpha", "reach_alpha") and kind in ("rescue-action", "rescue-reach"):
            hi = min(hi, _alpha_max_rescue(vals["dt"]))
        vals[name] = trial.suggest_float(name, lo, hi, log=True)
    return params_of(kind, vals)


def params_of(kind: str, vals: Mapping[str, Any]) -> Params:
    """The parameters of ``kind`` from a trial's (or a results row's) values."""
    reading = KINDS[kind].reading
    law = KINDS[kind].law
    if law is not None:  # the law's own fields; the rest at their defaults (RL-only inside)
        return AdaptedParams(inner=None, law=law, law_params=law_spec(law).params_type.from_dict(
            {p: vals[p] for p in SPACES[kind]}))
    if reading is not None:
        return ESParams.from_dict({"alpha": vals["alpha"], "k": vals["k"], "dt": vals["dt"],
                                   "reading": reading})
    if KINDS[kind].controller == "es-rescue":
        half = "goal" if kind == "rescue-goal" else "action"
        # A row or trial from before the plant watch has its fields absent or None: off.
        return RescueParams.from_dict({"half": half, **{
            p: _WATCH_DEFAULTS[p] if p in _WATCH_DEFAULTS and vals.get(p) is None else vals[p]
            for p in SPACES[kind]}})
    return OffsetESParams(alpha=vals["alpha"], k=vals["k"], dt=vals["dt"],
                          bound=vals["bound"], start=vals["start"])


def params_hash(p: Params) -> str:
    """A short content hash of a trial's parameters (its episode folder's name)."""
    blob = json.dumps(p.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def committed_params(key: str, kind: str) -> dict[str, Any] | None:
    """The committed setting of ``kind`` in scenario ``key``, as the study's params; None
    when the committed table has none of this kind (a new kind, or the other half)."""
    from esdrl.experiments.settings import ADAPT_SETTINGS, ALT_READING_SETTINGS, ES_SETTINGS

    k = KINDS[kind]
    if k.law is not None:
        if key not in TASK_KEYS:
            return None
        # The task's committed entry (every settings key of the task has the same one), else
        # the law's defaults: what the composed controllers run until ADAPT_SETTINGS has one.
        have = [ADAPT_SETTINGS[sk][k.law] for sk in task_settings_keys(TASK_KEYS[key])
                if k.law in ADAPT_SETTINGS.get(sk, {})]
        a = dict(have[0]) if have else law_spec(k.law).params_type().to_dict()
        if any(p not in a for p in SPACES[kind]):
            return None
        return {p: a[p] for p in SPACES[kind]}
    d = ES_SETTINGS.get(key, {}).get(k.settings_kind)
    if d is None:
        return None
    if k.reading is not None and d.get("reading") != k.reading:
        d = ALT_READING_SETTINGS.get(key, {})
    if k.reading is not None and d.get("reading") != k.reading:
        return None
    if k.controller == "es-rescue" and (
            d.get("half") != ("goal" if kind == "rescue-goal" else "action")
            or (float(d.get("reach_alpha", 0.0)) > 0.0) != (kind == "rescue-reach")):
        return None
    # A setting from before es-rescue's plant watch has it off.
    d = {**{p: v for p, v in _WATCH_DEFAULTS.items() if p in SPACES[kind]}, **d}
    if any(p not in d for p in SPACES[kind]):
        return None
    return {p: d[p] for p in SPACES[kind]}
