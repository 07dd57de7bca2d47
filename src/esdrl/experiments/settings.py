"""The ES settings ``esdrl reproduce`` uses: one per scenario and controller kind, versioned.

Chosen by ``esdrl sweep`` (:mod:`esdrl.experiments.sweep`: one Optuna study per
scenario and kind) on sweep seeds disjoint from the evaluation seeds; the evidence is
committed in ``sweeps/optuna_sweep.json`` (``.csv``, and a figure per scenario), and
``tests/test_experiments.py`` checks that the tables below are that file's choice. One
setting serves every seed of a scenario (never tuned per seed). ``"es-drl"`` is used by
both ES-DRL controllers, ``"es"`` by ES-only; which kind a controller reads is its
``settings_kind`` in :data:`esdrl.control.REGISTRY`. ``"es-goal"`` and ``"es-residual"``
have bound = rho or Delta and start = t0 or t_c. E4 uses the nominal task's setting
(chosen without the shift). Versions 3-4 came from the old fixed grids
(``sweeps/es_sweep.json``, ``sweeps/variants_sweep.json``, kept as history). Bump
:data:`ES_SETTINGS_VERSION` with any change: every ``run.json`` records it. An episode's
key hashes the episode's own setting, not the version, so a new version recomputes
exactly the episodes whose setting changed and reuses every other one.
:func:`settings_sha256` is the content hash that every ``run.json`` records beside the
version (:mod:`esdrl.experiments.provenance`).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from esdrl.control import ControllerParams, controller_spec
from esdrl.control.es_action import REF_DT

__all__ = [
    "ALT_READING_SETTINGS",
    "ES_SETTINGS",
    "ES_SETTINGS_VERSION",
    "SETTINGS_KEYS",
    "SWEEP_FILES",
    "es_params",
    "settings_sha256",
]

def _p(alpha: float, k: float, dt: float, reading: str) -> Mapping[str, Any]:
    return MappingProxyType({"alpha": alpha, "k": k, "dt": dt, "reading": reading})


def _o(alpha: float, k: float, dt: float, bound: float, start: str) -> Mapping[str, Any]:
    return MappingProxyType({"alpha": alpha, "k": k, "dt": dt, "bound": bound, "start": start})


def _r(**kw: Any) -> Mapping[str, Any]:
    """An es-rescue setting (:class:`esdrl.control.RescueParams` fields)."""
    return MappingProxyType(kw)


# es-rescue: the choice of sweeps/rescue/rescue_sweep.json (tuning families, vs RL-only).
_RESCUE_PUSH = _r(
    alpha=1.3390688941145993e-05, k=5.457024548259818, dt=0.35903916041026207, window=30,
    eps=0.005, growth=0.05, recency=5, release=10, trust=0.05, still=0.01, half="goal",
    bound=0.09986575416875448,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)
_RESCUE_PICK_AND_PLACE = _r(
    alpha=0.031052455561138805, k=74.54808713517654, dt=1.4361566416410483, window=30, eps=0.01,
    growth=0.03, recency=10, release=5, trust=0.2, still=0.01, half="action", bound=0.1,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)
_RESCUE_PUSH_FRICTION_PATCHES = _r(
    alpha=2.2929376727007286e-05, k=477.3905932713817, dt=0.7180783208205241, window=20,
    eps=0.005, growth=0.02, recency=50, release=10, trust=0.05, still=0.01, half="goal",
    bound=0.09033870183637283,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)
_RESCUE_PUSH_FRICTION_PATCHES_CIRCLE = _r(
    alpha=0.05816690967022541, k=396.8489459063094, dt=0.7180783208205241, window=10, eps=0.005,
    growth=0.05, recency=10, release=20, trust=0.03, still=0.01, half="action", bound=0.1,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)
_RESCUE_PICK_AND_PLACE_TRACK3D = _r(
    alpha=0.06681252643241749, k=43.3687168069999, dt=1.4361566416410483, window=20, eps=0.005,
    growth=0.05, recency=5, release=10, trust=0.05, still=0.01, half="action", bound=0.1,
    omegas=(1.0, 1.375, 1.75), dither="cos",
)


#: settings kind -> the committed sweep results file (in ``sweeps/``) whose choice it is.
#: The five older kinds were chosen by the version-1 sweep (each key's nominal scenario
#: only); es-rescue by a version-2 sweep judged on every severity of the key's tuning
#: families against RL-only (:mod:`esdrl.experiments.sweep.spaces`).
SWEEP_FILES: Mapping[str, str] = MappingProxyType({
    "es-drl": "optuna_sweep.json", "es": "optuna_sweep.json",
    "es-goal": "optuna_sweep.json", "es-residual": "optuna_sweep.json",
    "es-rescue": "rescue/rescue_sweep.json",
})


SETTINGS_KEYS = (
    "push", "pick-and-place", "push-friction-patches", "push-friction-patches-circle",
    "pick-and-place-track3d",
)

ES_SETTINGS_VERSION = "6"

ES_SETTINGS: Mapping[str, Mapping[str, Mapping[str, Any]]] = MappingProxyType({
    "push": {
        "es-drl": _p(0.19810196189828097, 26.707906128481273, REF_DT, "increment"),
        "es": _p(0.27445162880480983, 942.2120045736993, 2 * REF_DT, "direct"),
        "es-goal": _o(
            0.0020838864124612753, 463.92920051490273, 4 * REF_DT, 0.006417102540954275, "t0"),
        "es-residual": _o(0.01, 100.0, 2 * REF_DT, 0.05, "t0"),
        "es-rescue": _RESCUE_PUSH,
    },
    "pick-and-place": {
        "es-drl": _p(0.9941500758065795, 2.3289565285376717, 4 * REF_DT, "increment"),
        "es": _p(3.0, 100.0, REF_DT, "direct"),
        "es-goal": _o(0.0001, 100.0, REF_DT, 0.015, "t0"),
        "es-residual": _o(0.03, 100.0, 2 * REF_DT, 1.0, "t_c"),
        "es-rescue": _RESCUE_PICK_AND_PLACE,
    },
    "push-friction-patches": {
        "es-drl": _p(0.08518009396431775, 1.809910286573059, REF_DT / 2, "increment"),
        "es": _p(1.5365709548865887, 339.6605485688396, REF_DT / 2, "direct"),
        "es-goal": _o(
            0.0014711690869678, 1.0245958987705899, 2 * REF_DT, 0.012449303631593883, "t_c"),
        "es-residual": _o(
            0.09494205439734306, 904.4315467749908, REF_DT, 0.1557821121358465, "t_c"),
        "es-rescue": _RESCUE_PUSH_FRICTION_PATCHES,
    },
    "push-friction-patches-circle": {
        "es-drl": _p(0.0018938594430157136, 7.1833938466178235, REF_DT, "increment"),
        "es": _p(3.0, 30.0, REF_DT, "direct"),
        "es-goal": _o(
            0.0014706932846897912, 3.08137202857961, REF_DT, 0.010457695115406484, "t_c"),
        "es-residual": _o(
            0.06006941897809394, 8.2512176348277, 4 * REF_DT, 0.16471011168859806, "t0"),
        "es-rescue": _RESCUE_PUSH_FRICTION_PATCHES_CIRCLE,
    },
    "pick-and-place-track3d": {
        "es-drl": _p(0.03385914889904972, 202.09800176839448, REF_DT, "increment"),
        "es": _p(0.1, 300.0, REF_DT, "direct"),
        "es-goal": _o(
            7.038266467711558e-05, 67.35867060870069, 2 * REF_DT, 0.034112989120986675, "t0"),
        "es-residual": _o(
            0.001875441042183899, 207.53027235376416, REF_DT / 4, 0.17924444690243366, "t0"),
        "es-rescue": _RESCUE_PICK_AND_PLACE_TRACK3D,
    },
})

#: The best ES-DRL setting of the *other* reading of eq. es_update per scenario (the same
#: sweep's ``increment`` studies), run beside the default on the evaluation seeds so the
#: report compares both readings.
ALT_READING_SETTINGS: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "push": _p(9.585934571008336, 5.5803516289953485, REF_DT / 4, "direct"),
    "pick-and-place": _p(0.31837297273275067, 67.3292994875695, 2 * REF_DT, "direct"),
    "push-friction-patches": _p(6.546579755868357, 77.57568123143982, REF_DT / 4, "direct"),
    "push-friction-patches-circle": _p(
            7.340969147542464, 4.283763730784549, REF_DT / 2, "direct"),
    "pick-and-place-track3d": _p(0.1997501487092767, 201.5844025341112, REF_DT, "direct"),
})


def es_params(
    settings_key: str, controller: str,
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
) -> ControllerParams | None:
    """The ES parameters of ``controller`` in scenario ``settings_key`` (None for RL-only)."""
    spec = controller_spec(controller)
    if spec.settings_kind is None:
        return None
    table = ES_SETTINGS if settings is None else settings
    if settings_key not in table:
        raise ValueError(f"no ES setting for {settings_key!r}; known: {sorted(table)}")
    if spec.settings_kind not in table[settings_key]:
        raise ValueError(f"no {spec.settings_kind!r} setting for {settings_key!r}; known: "
                         f"{sorted(table[settings_key])}")
    return spec.params_from_dict(table[settings_key][spec.settings_kind])


def _canonical(x: Any) -> Any:
    """Plain JSON values, every number a float (``30`` and ``30.0`` are one setting)."""
    if isinstance(x, Mapping):
        return {str(k): _canonical(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_canonical(v) for v in x]
    if isinstance(x, int | float) and not isinstance(x, bool):
        return float(x)
    return x


def settings_sha256(
    settings: Mapping[str, Mapping[str, Mapping[str, Any]]] | None = None,
    alt_reading: Mapping[str, Mapping[str, Any]] | None = None,
) -> str:
    """sha256 of a settings table's content (default :data:`ES_SETTINGS`) together with the
    other reading's table (default :data:`ALT_READING_SETTINGS`): the two halves of one
    settings version. Numbers compare as floats; key order does not matter."""
    blob = json.dumps({"es_settings": _canonical(ES_SETTINGS if settings is None else settings),
                       "alt_reading": _canonical(ALT_READING_SETTINGS if alt_reading is None
                                                 else alt_reading)},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()
