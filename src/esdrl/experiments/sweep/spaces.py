"""What ``esdrl sweep`` searches: the studies' kinds, search spaces, old grids and objective.

One Optuna study per (scenario, kind), where the scenarios are
:data:`esdrl.experiments.settings.SETTINGS_KEYS` and the kinds are :data:`KINDS`: ES-DRL
under each reading of eq. es_update (``direct``, the default, and ``increment``, the
alternative reading), ES-only (``es``, direct reading) and the policy-in-the-loop variants
``es-goal`` and ``es-residual``.

* **Search spaces** (:data:`SPACES`) cover and extend the old grids: alpha, k and the bound
  on log scales, dt one of five values (2.5 to 40 samples per period of the fastest
  dither), the start t0 or t_c. Legal limits are kept: the direct reading needs
  dt*sqrt(alpha*max(omega)) <= 1 (alpha's upper end shrinks with dt), Delta <= 1,
  dt*max(omega) < pi.
* **Old grids** (:data:`OLD_GRIDS`, ``--sampler grid``): the fixed grids that chose settings
  versions 3-4, kept as data (their evidence: ``sweeps/es_sweep.json`` and
  ``sweeps/variants_sweep.json``).
* **Objective** (:data:`OBJECTIVE`): the mean final d2 for fixed goals (``push``,
  ``pick-and-place``, ``push-friction-patches``) and the mean d2 over the episode for
  moving goals; lower is better. Each scenario is swept on its experiment's env
  (:func:`sweep_variants`), E3's shortened to :data:`TRACK3D_SWEEP_HORIZON` steps.
* **Seeds** come in rungs (:data:`DEFAULT_RUNGS`, x :func:`seed_multiplier` for the 50-step
  scenarios).

Not for running the studies (:mod:`esdrl.experiments.sweep.run`) or writing their results
(:mod:`esdrl.experiments.sweep.export`).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from esdrl.control import OffsetESParams
from esdrl.control.es_action import REF_DT, REF_OMEGAS, ESParams
from esdrl.experiments.specs import Variant, experiment_variants

if TYPE_CHECKING:
    import optuna

__all__ = [
    "DEFAULT_RUNGS",
    "DEFAULT_TRIALS",
    "DTS",
    "KINDS",
    "OBJECTIVE",
    "OLD_GRIDS",
    "READING_KINDS",
    "SPACES",
    "TRACK3D_SWEEP_HORIZON",
    "Kind",
    "committed_params",
    "grid_size",
    "params_hash",
    "parse_trials",
    "seed_multiplier",
    "study_name",
    "suggest",
    "sweep_variants",
]

_OMEGA_MAX = max(REF_OMEGAS)
#: dt values: 40, 20, 10, 5 and 2.5 samples per period of the fastest dither (omega 1.75);
#: the largest keeps dt*max(omega) = 2.51 < pi (BoundedES's limit).
DTS: tuple[float, ...] = (REF_DT / 4, REF_DT / 2, REF_DT, 2 * REF_DT, 4 * REF_DT)

#: settings key -> the metric minimised.
OBJECTIVE: Mapping[str, str] = {
    "push": "final_d2", "pick-and-place": "final_d2", "push-friction-patches": "final_d2",
    "push-friction-patches-circle": "mean_d2", "pick-and-place-track3d": "mean_d2",
}
#: Horizon of the 3D-tracking sweep: two xy periods and the goal's rise to its top (the
#: full 2000 steps would make the sweep's cost dominated by one scenario).
TRACK3D_SWEEP_HORIZON = 1000


@dataclass(frozen=True)
class Kind:
    """A study's controller: the registry name, the reading (ESParams kinds), the key of
    its entry in a scenario's ES settings, and its name in the results' ``best``."""

    controller: str
    reading: str | None
    settings_kind: str
    label: str


#: kind -> controller. ``direct`` and ``increment`` are ES-DRL under the two readings of
#: eq. es_update; ``es`` is ES-only (direct reading, as the old sweep chose).
KINDS: Mapping[str, Kind] = {
    "direct": Kind("es-drl", "direct", "es-drl", "direct"),
    "increment": Kind("es-drl", "increment", "es-drl", "increment"),
    "es": Kind("es", "direct", "es", "es-only direct"),
    "es-goal": Kind("es-goal", None, "es-goal", "es-goal"),
    "es-residual": Kind("es-residual", None, "es-residual", "es-residual"),
}
#: The kinds that compete for one setting, as the two readings of eq. es_update: the one
#: whose choices win on more scenarios is the default, the other the alternative.
READING_KINDS = ("direct", "increment")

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
}

_KS = (3.0, 10.0, 30.0, 100.0, 300.0)
#: The documented old grids (``--sampler grid``), as they were run: ES-DRL per reading
#: (``sweeps/es_sweep.json``'s ``grid``), ES-only with the direct alphas and ks at one dt,
#: es-goal and es-residual (the first round of ``sweeps/variants_sweep.json``). Three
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

#: Trials per study by scenario (every kind), sized for about 20 min on 2 cores with the
#: default rungs (a trial runs ~6.5 episodes on average, 13 on the 50-step scenarios): a
#: 50-step trial costs ~0.8 CPU-s, an E1 / E2 trial ~3 s, an E3 trial (1000 steps) ~5.5 s.
DEFAULT_TRIALS: Mapping[str, int] = {
    "push": 80, "pick-and-place": 80, "push-friction-patches": 30,
    "push-friction-patches-circle": 30, "pick-and-place-track3d": 24,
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
        elif key not in OBJECTIVE:
            raise ValueError(f"--trials {spec!r}: unknown scenario {key!r}; known: "
                             f"{','.join(OBJECTIVE)}")
        else:
            out[key] = n
    return out


def seed_multiplier(horizon: int) -> int:
    """More seeds per rung for short episodes (E0's 50 steps: x2), capped at 2."""
    return max(1, min(2, 400 // max(horizon, 1)))


def sweep_variants(keys: Sequence[str], max_horizon: int | None = None) -> list[Variant]:
    """The variant each settings key is swept on (E0 push/pnp, E1, E2, E3 shortened)."""
    out = []
    for v in experiment_variants(("E0", "E1", "E2", "E3"), max_horizon=max_horizon):
        if v.settings_key not in keys or v.sensitivity_of is not None:
            continue  # a sensitivity variant (E3 inset) uses its cell's setting
        if v.settings_key == "pick-and-place-track3d":
            h = min(TRACK3D_SWEEP_HORIZON, v.env.horizon)
            v = replace(v, env=replace(v.env, horizon=h))
        out.append(v)
    return out


# -- a trial's parameters -------------------------------------------------------------------
def _alpha_max_direct(dt: float) -> float:
    """Largest alpha of the direct reading at ``dt``: dt*sqrt(alpha*max(omega)) <= 1."""
    return 0.999 / (dt * dt * _OMEGA_MAX)


def suggest(trial: optuna.Trial, kind: str) -> ESParams | OffsetESParams:
    """The trial's ES parameters for ``kind`` (:data:`SPACES`)."""
    space = SPACES[kind]
    vals: dict[str, Any] = {}
    for name in ("dt", "start", "alpha", "k", "bound"):  # dt before alpha: alpha's range
        if name not in space:
            continue
        spec = space[name]
        if spec[0] == "choice":
            vals[name] = trial.suggest_categorical(name, spec[1])
            continue
        lo, hi = spec[1], spec[2]
        if name == "alpha" and KINDS[kind].reading == "direct":
            hi = min(hi, _alpha_max_direct(vals["dt"]))
        vals[name] = trial.suggest_float(name, lo, hi, log=True)
    reading = KINDS[kind].reading
    if reading is not None:
        return ESParams.from_dict({"alpha": vals["alpha"], "k": vals["k"], "dt": vals["dt"],
                                   "reading": reading})
    return OffsetESParams(alpha=vals["alpha"], k=vals["k"], dt=vals["dt"],
                          bound=vals["bound"], start=vals["start"])


def params_hash(p: ESParams | OffsetESParams) -> str:
    """A short content hash of a trial's parameters (its episode folder's name)."""
    blob = json.dumps(p.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def committed_params(key: str, kind: str) -> dict[str, Any]:
    """The committed setting of ``kind`` in scenario ``key``, as the study's params."""
    from esdrl.experiments.settings import ALT_READING_SETTINGS, ES_SETTINGS

    k = KINDS[kind]
    d = ES_SETTINGS[key][k.settings_kind]
    if k.reading is not None and d.get("reading") != k.reading:
        d = ALT_READING_SETTINGS[key]
    if k.reading is not None and d.get("reading") != k.reading:
        raise ValueError(f"no committed {k.reading!r} setting for {key!r}")
    return {p: d[p] for p in SPACES[kind]}
